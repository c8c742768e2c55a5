//! `load_observations`: every annotated instance of a BOP split as an observation (points,
//! full-image mask, K, obj_id), read and back-projected by the engine's BOP readers with the
//! GIL released. The Python wrapper is `certipose.bop.load_observations`.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use certipose::bop::layout::list_scenes;
use certipose::bop::observed_points;
use certipose::bop::{MaskSource, SceneReader};
use certipose::math::Pose;
use glam::Vec3;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use crate::convert::array;
use crate::errors::{to_py, value_error};

/// One loaded observation.
struct Loaded {
    key: (u32, u32, usize),
    obj_id: u32,
    points: Vec<Vec3>,
    mask: Vec<bool>,
    width: u32,
    height: u32,
    k: [f32; 9],
    gt: Option<Pose>,
    /// Index of the image's depth in the loader's list.
    image: usize,
}

/// The obj_ids of the meshes `obj_XXXXXX.ply|obj` in `dir`, or `None` when there is no such
/// folder.
fn model_ids(dir: &Path) -> Option<HashSet<u32>> {
    let entries = std::fs::read_dir(dir).ok()?;
    Some(
        entries
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().to_ascii_lowercase();
                (name.ends_with(".ply") || name.ends_with(".obj"))
                    .then(|| certipose::model::library::parse_obj_id(&name))?
            })
            .collect(),
    )
}

type Skipped = ((u32, u32, usize), u32, String);

/// One image's observed depth, mm, row-major.
type Depth = (u32, u32, Vec<f32>);

#[allow(clippy::type_complexity)]
fn load(
    dataset: &Path,
    split: &str,
    masks: &MaskSource,
    max_points: Option<usize>,
    seed: u64,
    obj_ids: Option<HashSet<u32>>,
    scenes: Option<Vec<u32>>,
    with_gt: bool,
) -> certipose::Result<(Vec<Loaded>, Vec<Skipped>, Vec<Depth>)> {
    let wanted_ids = obj_ids.or_else(|| model_ids(&dataset.join("models")));
    let scene_ids = match scenes {
        Some(s) => s,
        None => list_scenes(dataset, split)?,
    };
    let mut out = Vec::new();
    let mut skipped = Vec::new();
    let mut depths: Vec<Depth> = Vec::new();
    let mut reader = SceneReader::new(dataset, split, masks).with_poses(with_gt);
    for scene_id in scene_ids {
        let im_ids: Vec<u32> = match masks.image_ids(scene_id) {
            Some(ids) => ids,
            None => reader.scene(scene_id)?.gt.keys().copied().collect(),
        };
        for im_id in im_ids {
            let image_ids: Vec<u32> = match masks {
                MaskSource::Folder(_) => reader
                    .scene(scene_id)?
                    .instances(im_id)?
                    .iter()
                    .map(|g| g.obj_id)
                    .collect(),
                MaskSource::Detections { set, .. } => set.images[&(scene_id, im_id)]
                    .iter()
                    .map(|d| d.obj_id)
                    .collect(),
            };
            let wanted: HashSet<u32> = image_ids
                .into_iter()
                .filter(|id| wanted_ids.as_ref().is_none_or(|w| w.contains(id)))
                .collect();
            if wanted.is_empty() {
                continue;
            }
            let image = reader.image(scene_id, im_id, &wanted)?;
            let image_index = depths.len();
            let mut used = false;
            for (g, (inst, mask)) in image.instances.iter().zip(&image.masks).enumerate() {
                let Some(mask) = mask else { continue };
                let key = (scene_id, im_id, g);
                if mask.count() == 0 {
                    skipped.push((
                        key,
                        inst.obj_id,
                        format!("{} is empty", masks.mask_name(im_id, g)),
                    ));
                    continue;
                }
                let points = observed_points(
                    &image.camera,
                    mask,
                    &image.depth,
                    image.depth_scale,
                    max_points,
                    certipose::bop::points::subsample_seed(seed, scene_id, im_id, g),
                );
                if points.is_empty() {
                    skipped.push((
                        key,
                        inst.obj_id,
                        format!("no depth under {}", masks.mask_name(im_id, g)),
                    ));
                    continue;
                }
                let (w, h) = (image.camera.width, image.camera.height);
                let mut full = vec![false; w as usize * h as usize];
                for (u, v) in mask.pixels() {
                    full[(v * w + u) as usize] = true;
                }
                out.push(Loaded {
                    key,
                    obj_id: inst.obj_id,
                    points,
                    mask: full,
                    width: w,
                    height: h,
                    k: image.camera.k(),
                    gt: inst.pose,
                    image: image_index,
                });
                used = true;
            }
            if used {
                let d = image.depth_mm();
                depths.push((d.width, d.height, d.mm));
            }
        }
    }
    Ok((out, skipped, depths))
}

/// Loads every annotated instance of `dataset/split` (see `certipose.bop.load_observations`).
#[pyfunction]
#[pyo3(signature = (dataset, split = "test", masks = "mask_visib", max_points = None, seed = 0,
                    obj_ids = None, scenes = None, with_gt = false, detections = None,
                    det_score_min = 0.0))]
pub fn load_observations<'py>(
    py: Python<'py>,
    dataset: PathBuf,
    split: &str,
    masks: &str,
    max_points: Option<i64>,
    seed: u64,
    obj_ids: Option<Vec<u32>>,
    scenes: Option<Vec<u32>>,
    with_gt: bool,
    detections: Option<PathBuf>,
    det_score_min: f32,
) -> PyResult<Bound<'py, PyDict>> {
    let max_points = match max_points {
        Some(n) if n < 1 => {
            return Err(value_error(format!(
                "max_points: must be at least 1 (or None: every point), got {n}"
            )))
        }
        n => n.map(|n| n as usize),
    };
    if let (Some(ids), Some(known)) = (&obj_ids, model_ids(&dataset.join("models"))) {
        if let Some(id) = ids.iter().find(|id| !known.contains(id)) {
            return Err(value_error(format!(
                "obj_ids: obj_id {id} has no model in {}",
                dataset.join("models").display()
            )));
        }
    }
    let ids = obj_ids.map(|v| v.into_iter().collect());
    let (obs, skipped, depths) = py
        .detach(|| {
            let source = match &detections {
                Some(p) => {
                    if with_gt {
                        return Err(certipose::Error::invalid(
                            "load_observations",
                            "with_gt",
                            "ground truth comes with scene_gt.json instances, not with detections",
                        ));
                    }
                    MaskSource::detections(p, det_score_min)?
                }
                None => MaskSource::Folder(masks.to_string()),
            };
            load(
                &dataset, split, &source, max_points, seed, ids, scenes, with_gt,
            )
        })
        .map_err(to_py)?;
    let b = obs.len();
    let d = PyDict::new(py);
    let points = obs
        .iter()
        .map(|o| {
            let data = o.points.iter().flat_map(|p| p.to_array()).collect();
            array(py, data, &[o.points.len(), 3])
        })
        .collect::<PyResult<Vec<_>>>()?;
    d.set_item("points", PyList::new(py, points)?)?;
    let mask_arrays = obs
        .iter()
        .map(|o| array(py, o.mask.clone(), &[o.height as usize, o.width as usize]))
        .collect::<PyResult<Vec<_>>>()?;
    d.set_item("masks", PyList::new(py, mask_arrays)?)?;
    let depth_arrays = depths
        .iter()
        .map(|(w, h, mm)| array(py, mm.clone(), &[*h as usize, *w as usize]))
        .collect::<PyResult<Vec<_>>>()?;
    let per_obs: Vec<_> = obs.iter().map(|o| depth_arrays[o.image].clone()).collect();
    d.set_item("depth", PyList::new(py, per_obs)?)?;
    d.set_item(
        "K",
        array(py, obs.iter().flat_map(|o| o.k).collect(), &[b, 3, 3])?,
    )?;
    d.set_item(
        "obj_ids",
        array(py, obs.iter().map(|o| o.obj_id as i64).collect(), &[b])?,
    )?;
    let keys = obs
        .iter()
        .map(|o| PyTuple::new(py, [o.key.0 as usize, o.key.1 as usize, o.key.2]))
        .collect::<PyResult<Vec<_>>>()?;
    d.set_item("keys", PyList::new(py, keys)?)?;
    let skipped_rows = skipped
        .iter()
        .map(|(k, obj_id, reason)| {
            let t = PyDict::new(py);
            t.set_item("key", (k.0, k.1, k.2))?;
            t.set_item("obj_id", obj_id)?;
            t.set_item("reason", reason)?;
            Ok(t)
        })
        .collect::<PyResult<Vec<_>>>()?;
    d.set_item("skipped", PyList::new(py, skipped_rows)?)?;
    if with_gt {
        let poses: Vec<Pose> = obs.iter().map(|o| o.gt.unwrap_or_default()).collect();
        d.set_item(
            "gt_R",
            array(
                py,
                poses.iter().flat_map(|p| p.rotation_row_major()).collect(),
                &[b, 3, 3],
            )?,
        )?;
        d.set_item(
            "gt_t",
            array(
                py,
                poses
                    .iter()
                    .flat_map(|p| p.translation.to_array())
                    .collect(),
                &[b, 3],
            )?,
        )?;
    }
    Ok(d)
}
