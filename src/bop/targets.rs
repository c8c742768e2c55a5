//! The BOP evaluation targets: `test_targets_bop19.json` (a list of `{"scene_id", "im_id",
//! "obj_id", "inst_count"}`, in the dataset folder) and the visible fractions of
//! `scene_gt_info.json` (`{im_id: [{"visib_fract": f, ...}, ...]}`) that pick which of an
//! image's instances the targets count.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;
use serde_json::Value;

use super::layout::parse_im_key;
use crate::error::{Error, Result};

/// One target: `inst_count` instances of `obj_id` to localise in an image.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Deserialize)]
pub struct Target {
    pub scene_id: u32,
    pub im_id: u32,
    pub obj_id: u32,
    pub inst_count: u32,
}

/// The file name bop_toolkit's BOP19 evaluation reads from the dataset folder.
pub const TARGETS_FILE: &str = "test_targets_bop19.json";

/// Reads a targets file.
pub fn read_targets(path: &Path) -> Result<Vec<Target>> {
    let raw: Vec<Value> = crate::io::parse_json(path, &crate::io::read(path)?)?;
    raw.into_iter()
        .enumerate()
        .map(|(i, v)| {
            serde_json::from_value(v)
                .map_err(|e| Error::parse(path, format!("[{i}]"), e.to_string()))
        })
        .collect()
}

/// Reads `scene_gt_info.json`: per image, the `visib_fract` of each instance in
/// `scene_gt.json` order.
pub fn read_visib_fract(path: &Path) -> Result<BTreeMap<u32, Vec<f64>>> {
    let raw: BTreeMap<String, Vec<Value>> = crate::io::parse_json(path, &crate::io::read(path)?)?;
    let mut out = BTreeMap::new();
    for (key, list) in raw {
        let im = parse_im_key(path, &key)?;
        let fr = list
            .iter()
            .enumerate()
            .map(|(i, e)| {
                e.get("visib_fract")
                    .and_then(Value::as_f64)
                    .filter(|f| f.is_finite())
                    .ok_or_else(|| {
                        Error::parse(
                            path,
                            format!("{key}[{i}].visib_fract"),
                            "missing or not a finite number",
                        )
                    })
            })
            .collect::<Result<Vec<_>>>()?;
        out.insert(im, fr);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_and_visible_fractions_parse_and_name_bad_fields() {
        let dir = std::env::temp_dir().join(format!("certipose_targets_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let t = dir.join(TARGETS_FILE);
        std::fs::write(
            &t,
            r#"[{"im_id": 3, "inst_count": 2, "obj_id": 5, "scene_id": 1}]"#,
        )
        .unwrap();
        assert_eq!(
            read_targets(&t).unwrap(),
            vec![Target {
                scene_id: 1,
                im_id: 3,
                obj_id: 5,
                inst_count: 2
            }]
        );
        std::fs::write(&t, r#"[{"im_id": 3, "obj_id": 5, "scene_id": 1}]"#).unwrap();
        let e = read_targets(&t).unwrap_err().to_string();
        assert!(e.contains("[0]") && e.contains("inst_count"), "{e}");
        let g = dir.join("scene_gt_info.json");
        std::fs::write(&g, r#"{"0": [{"visib_fract": 0.5}, {"visib_fract": 1}]}"#).unwrap();
        assert_eq!(read_visib_fract(&g).unwrap()[&0], vec![0.5, 1.0]);
        std::fs::write(&g, r#"{"0": [{"px_count_all": 3}]}"#).unwrap();
        let e = read_visib_fract(&g).unwrap_err().to_string();
        assert!(e.contains("0[0].visib_fract"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
