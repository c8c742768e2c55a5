//! Detected keypoints of an estimator: a JSON list of `{scene_id, im_id, obj_id, keypoints}`
//! (camera frame, mm), one entry per row of the estimator's results CSV, in the same order.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::results::ResultRow;
use crate::error::{Error, Result};

/// Keypoints of one estimate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeypointEntry {
    pub scene_id: u32,
    pub im_id: u32,
    pub obj_id: u32,
    pub keypoints: Vec<[f32; 3]>,
}

/// Reads a keypoints file and checks it lines up with `rows` (count and ids per row).
pub fn read_keypoint_entries(path: &Path, rows: &[ResultRow]) -> Result<Vec<KeypointEntry>> {
    parse_keypoint_entries(path, &crate::io::read(path)?, rows)
}

/// Parses keypoints file content `bytes` (as [`read_keypoint_entries`]); `path` names it in
/// errors.
pub fn parse_keypoint_entries(
    path: &Path,
    bytes: &[u8],
    rows: &[ResultRow],
) -> Result<Vec<KeypointEntry>> {
    let entries: Vec<KeypointEntry> = crate::io::parse_json(path, bytes)?;
    if entries.len() != rows.len() {
        return Err(Error::parse(
            path,
            "entries",
            format!(
                "{} entries but the predictions have {} rows (one per row, same order)",
                entries.len(),
                rows.len()
            ),
        ));
    }
    for (i, (e, r)) in entries.iter().zip(rows).enumerate() {
        if (e.scene_id, e.im_id, e.obj_id) != (r.scene_id, r.im_id, r.obj_id) {
            return Err(Error::parse(
                path,
                format!("[{i}]"),
                format!(
                    "is scene {} image {} object {} but predictions row {i} is scene {} image {} object {}",
                    e.scene_id, e.im_id, e.obj_id, r.scene_id, r.im_id, r.obj_id
                ),
            ));
        }
    }
    Ok(entries)
}

/// Writes a keypoints file atomically.
pub fn write_keypoint_entries(path: &Path, entries: &[KeypointEntry]) -> Result<()> {
    let text = serde_json::to_string(entries).expect("serialisable");
    crate::io::write_atomic(path, text.as_bytes())
}
