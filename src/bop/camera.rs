//! `scene_camera.json`: per image `cam_K` (row-major 3×3, pixels) and `depth_scale` (depth PNG
//! value × depth_scale = mm). A missing `depth_scale` means 1.0, as bop_toolkit assumes; a
//! missing or malformed `cam_K` is an error naming the image key and the field.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::Value;

use super::layout::parse_im_key;
use crate::error::{Error, Result};

/// Intrinsics of one image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageCamera {
    /// `cam_K`, row-major.
    pub k: [f32; 9],
    /// mm per depth unit.
    pub depth_scale: f32,
}

fn numbers(path: &Path, field: &str, v: &Value, n: usize) -> Result<Vec<f32>> {
    let arr = v
        .as_array()
        .ok_or_else(|| Error::parse(path, field, format!("expected a list of {n} numbers")))?;
    if arr.len() != n {
        return Err(Error::parse(
            path,
            field,
            format!("expected {n} numbers, found {}", arr.len()),
        ));
    }
    arr.iter()
        .map(|x| {
            x.as_f64()
                .map(|f| f as f32)
                .filter(|f| f.is_finite())
                .ok_or_else(|| Error::parse(path, field, "expected finite numbers"))
        })
        .collect()
}

/// Reads `scene_camera.json` into a map from image id.
pub fn read_scene_camera(path: &Path) -> Result<BTreeMap<u32, ImageCamera>> {
    parse_scene_camera(path, &crate::io::read(path)?)
}

/// Parses `scene_camera.json` content `bytes`; `path` names the file in errors.
pub fn parse_scene_camera(path: &Path, bytes: &[u8]) -> Result<BTreeMap<u32, ImageCamera>> {
    let raw: BTreeMap<String, Value> = crate::io::parse_json(path, bytes)?;
    let mut out = BTreeMap::new();
    for (key, entry) in raw {
        let im = parse_im_key(path, &key)?;
        let k_field = format!("{key}.cam_K");
        let k = entry
            .get("cam_K")
            .ok_or_else(|| Error::parse(path, &k_field, "missing"))?;
        let k: [f32; 9] = numbers(path, &k_field, k, 9)?
            .try_into()
            .expect("9 numbers");
        crate::scene::Camera::check_k(&k, None).map_err(|e| Error::parse(path, &k_field, e))?;
        let depth_scale = match entry.get("depth_scale") {
            None => 1.0,
            Some(v) => v
                .as_f64()
                .map(|f| f as f32)
                .filter(|f| f.is_finite() && *f > 0.0)
                .ok_or_else(|| {
                    Error::parse(
                        path,
                        format!("{key}.depth_scale"),
                        "expected a positive number",
                    )
                })?,
        };
        out.insert(im, ImageCamera { k, depth_scale });
    }
    Ok(out)
}

/// Writes `scene_camera.json` atomically.
pub fn write_scene_camera(path: &Path, cameras: &BTreeMap<u32, ImageCamera>) -> Result<()> {
    let map: serde_json::Map<String, Value> = cameras
        .iter()
        .map(|(im, c)| {
            (
                im.to_string(),
                serde_json::json!({"cam_K": c.k, "depth_scale": c.depth_scale}),
            )
        })
        .collect();
    let text = serde_json::to_string_pretty(&Value::Object(map)).expect("serialisable");
    crate::io::write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(k: &str) -> Result<BTreeMap<u32, ImageCamera>> {
        let text = format!("{{\"0\": {{\"cam_K\": {k}, \"depth_scale\": 1.0}}}}");
        parse_scene_camera(Path::new("scene_camera.json"), text.as_bytes())
    }

    /// The rule of `Camera::check_k`, the same one Python's `K` gets: a pinhole matrix with
    /// positive focal lengths (before, a skewed or projective K passed here and not there).
    #[test]
    fn camera_matrices_are_checked_by_the_one_rule() {
        assert!(parse("[500, 0, 320, 0, 500, 240, 0, 0, 1]").is_ok());
        for (k, why) in [
            (
                "[500, 3, 320, 0, 500, 240, 0, 0, 1]",
                "not a pinhole matrix",
            ),
            (
                "[500, 0, 320, 0, 500, 240, 0.1, 0, 1]",
                "not a pinhole matrix",
            ),
            (
                "[500, 0, 320, 0, 500, 240, 0, 0, 2]",
                "not a pinhole matrix",
            ),
            ("[-500, 0, 320, 0, 500, 240, 0, 0, 1]", "fx, fy > 0"),
        ] {
            let e = parse(k).unwrap_err().to_string();
            assert!(
                e.starts_with("scene_camera.json: 0.cam_K: ") && e.contains(why),
                "{k}: {e}"
            );
        }
        let inside = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0];
        assert!(crate::scene::Camera::check_k(&inside, Some((640, 480))).is_ok());
        let e = crate::scene::Camera::check_k(&inside, Some((160, 120))).unwrap_err();
        assert!(
            e.contains("principal point (320, 240) lies outside the 160×120"),
            "{e}"
        );
    }
}
