//! Both keypoint files on arbitrary bytes: a model's `obj_XXXXXX.keypoints.json`
//! (`model::keypoints::parse_keypoints`) and an estimator's detected keypoints
//! (`bop::keypoints::parse_keypoint_entries`), the latter checked against rows that line up
//! with the entries (when they deserialise) so its matching code runs too.
#![no_main]

use std::path::Path;

use certipose::bop::keypoints::{parse_keypoint_entries, KeypointEntry};
use certipose::bop::ResultRow;
use certipose::model::keypoints::parse_keypoints;
use certipose_fuzz::{check, PATH};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = Path::new(PATH);
    check(&parse_keypoints(path, data));
    let entries: Vec<KeypointEntry> = serde_json::from_slice(data).unwrap_or_default();
    let rows: Vec<ResultRow> = entries
        .iter()
        .map(|e| ResultRow {
            scene_id: e.scene_id,
            im_id: e.im_id,
            obj_id: e.obj_id,
            score: 1.0,
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            t: [0.0, 0.0, 500.0],
            time: -1.0,
        })
        .collect();
    let parsed = parse_keypoint_entries(path, data, &rows);
    check(&parsed);
    if !rows.is_empty() {
        assert_eq!(
            parsed.expect("entries that deserialise line up").len(),
            rows.len()
        );
    }
});
