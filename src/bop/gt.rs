//! `scene_gt.json`: per image a list of instances `{obj_id, cam_R_m2c, cam_t_m2c}`. The list
//! position is the instance's `gt_index`, which names its mask files. Inference only needs
//! `obj_id`; poses are parsed (and validated) only when asked for, for evaluation.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::Value;

use super::layout::parse_im_key;
use crate::error::{Error, Result};
use crate::math::Pose;

/// One annotated object instance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GtInstance {
    pub obj_id: u32,
    /// Ground-truth pose (model → camera, mm), when read with poses.
    pub pose: Option<Pose>,
}

fn floats<const N: usize>(path: &Path, field: &str, v: Option<&Value>) -> Result<[f32; N]> {
    let arr = v.and_then(|v| v.as_array()).ok_or_else(|| {
        Error::parse(path, field, format!("missing or not a list of {N} numbers"))
    })?;
    if arr.len() != N {
        return Err(Error::parse(
            path,
            field,
            format!("expected {N} numbers, found {}", arr.len()),
        ));
    }
    let mut out = [0.0f32; N];
    for (o, x) in out.iter_mut().zip(arr) {
        *o = x
            .as_f64()
            .ok_or_else(|| Error::parse(path, field, "expected numbers"))? as f32;
    }
    Ok(out)
}

/// Reads `scene_gt.json`; with `with_poses` the poses are parsed and validated too.
pub fn read_scene_gt(path: &Path, with_poses: bool) -> Result<BTreeMap<u32, Vec<GtInstance>>> {
    parse_scene_gt(path, &crate::io::read(path)?, with_poses)
}

/// Parses `scene_gt.json` content `bytes` (as [`read_scene_gt`]); `path` names the file in
/// errors.
pub fn parse_scene_gt(
    path: &Path,
    bytes: &[u8],
    with_poses: bool,
) -> Result<BTreeMap<u32, Vec<GtInstance>>> {
    let raw: BTreeMap<String, Vec<Value>> = crate::io::parse_json(path, bytes)?;
    let mut out = BTreeMap::new();
    for (key, list) in raw {
        let im = parse_im_key(path, &key)?;
        let mut instances = Vec::with_capacity(list.len());
        for (i, entry) in list.iter().enumerate() {
            let field = format!("{key}[{i}].obj_id");
            let obj_id = entry
                .get("obj_id")
                .and_then(|v| v.as_u64())
                .and_then(|v| u32::try_from(v).ok())
                .ok_or_else(|| {
                    Error::parse(path, &field, "missing or not a non-negative integer")
                })?;
            let pose = if with_poses {
                let r_field = format!("{key}[{i}].cam_R_m2c");
                let t_field = format!("{key}[{i}].cam_t_m2c");
                let r = floats::<9>(path, &r_field, entry.get("cam_R_m2c"))?;
                let t = floats::<3>(path, &t_field, entry.get("cam_t_m2c"))?;
                let pose = Pose::from_row_major(r, t);
                pose.validate(&format!("{}: {key}[{i}]", path.display()))?;
                Some(pose)
            } else {
                None
            };
            instances.push(GtInstance { obj_id, pose });
        }
        out.insert(im, instances);
    }
    Ok(out)
}

/// Writes `scene_gt.json` atomically (every instance must carry a pose).
pub fn write_scene_gt(path: &Path, gt: &BTreeMap<u32, Vec<GtInstance>>) -> Result<()> {
    let map: serde_json::Map<String, Value> = gt
        .iter()
        .map(|(im, list)| {
            let entries: Vec<Value> = list
                .iter()
                .map(|g| {
                    let p = g.pose.unwrap_or_default();
                    serde_json::json!({
                        "cam_R_m2c": p.rotation_row_major(),
                        "cam_t_m2c": p.translation.to_array(),
                        "obj_id": g.obj_id,
                    })
                })
                .collect();
            (im.to_string(), Value::Array(entries))
        })
        .collect();
    let text = serde_json::to_string_pretty(&Value::Object(map)).expect("serialisable");
    crate::io::write_atomic(path, text.as_bytes())
}
