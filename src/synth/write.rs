//! Writes a synthetic dataset in BOP layout (see the module docs of [`crate::synth`]):
//!
//! ```text
//! OUT/models/                       copy of the input models folder
//! OUT/<split>/<scene:06>/           scene_camera.json, scene_gt.json, scene_gt_info.json,
//!                                   depth/, mask/, mask_visib/, mask_detected/
//! OUT/detections_<split>.json       mask_detected/ as COCO RLE detections (`--detections`)
//! OUT/predictions/kp_s<σ>.csv       keypoint estimator (+ kp_s<σ>.keypoints.json)
//! OUT/predictions/pose_s<σ>.csv     biased pose-only estimator
//! OUT/synth_info.json               sensor and detector settings, mask and depth statistics
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::json;

use super::detect::detect;
use super::estimators::{biased_pose_estimate, keypoint_estimate};
use super::info::{synth_info, DepthStats, MaskStats};
use super::layout::{place_objects, random_camera, Placed};
use super::render::{render_view, View};
use super::sensor::{sense, Sensor};
use super::{
    keypoint_estimator_stem, pose_estimator_stem, SynthOptions, DETECTED_MASKS, SYNTH_INFO,
};
use crate::bop::{
    write_depth, write_detections, write_keypoint_entries, write_mask, write_results,
    write_scene_camera, write_scene_gt, DepthImage, Detection, GtInstance, ImageCamera,
    KeypointEntry, ResultRow, RleForm, SceneDir,
};
use crate::error::{Error, Result};
use crate::math::{Pose, Rng};
use crate::model::{CadModel, ModelLibrary};
use crate::scene::{Camera, MaskRegion};

/// What was written.
#[derive(Clone, Debug, Default)]
pub struct SynthSummary {
    pub images: usize,
    pub instances: usize,
    /// Instances with predictions (visible enough).
    pub predicted: usize,
    /// Prediction files written: (keypoint CSV, keypoint JSON, pose CSV) per σ.
    pub predictions: Vec<(PathBuf, PathBuf, PathBuf)>,
    /// Mean of |M_det Δ M_visib| / |M_visib| over the instances with a visible mask.
    pub mean_wrong_fract: Option<f64>,
}

fn stream(tag: u64, a: u64, b: u64, c: u64) -> u64 {
    tag.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ a.wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ b.wrapping_mul(0x1656_67B1_9E37_79F9).rotate_left(21)
        ^ c.wrapping_mul(0x27D4_EB2F_1656_67C5).rotate_left(42)
}

fn copy_models(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).map_err(|e| Error::io(to, e))?;
    let entries = std::fs::read_dir(from).map_err(|e| Error::io(from, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(from, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if entry.path().is_file() && (name.starts_with("obj_") || name == "models_info.json") {
            let bytes = crate::io::read(&entry.path())?;
            crate::io::write_atomic(&to.join(&name), &bytes)?;
        }
    }
    Ok(())
}

fn intrinsics(opts: &SynthOptions) -> [f32; 9] {
    let (w, h) = (opts.width, opts.height);
    [
        opts.focal,
        0.0,
        (w as f32 - 1.0) * 0.5,
        0.0,
        opts.focal,
        (h as f32 - 1.0) * 0.5,
        0.0,
        0.0,
        1.0,
    ]
}

fn scene_objects(models: &[CadModel], opts: &SynthOptions, scene_id: u32) -> Vec<Placed> {
    let mut layout_rng = Rng::derive(opts.seed, stream(1, scene_id as u64, 0, 0));
    place_objects(models, opts.objects, opts.upright, &mut layout_rng)
}

/// The model → camera poses of `objects` in image `im_id` and the rendered view.
fn image_view(
    models: &[CadModel],
    objects: &[Placed],
    opts: &SynthOptions,
    camera: &Camera,
    scene_id: u32,
    im_id: u32,
) -> (Vec<Pose>, View) {
    let mut cam_rng = Rng::derive(opts.seed, stream(2, scene_id as u64, im_id as u64, 0));
    let world_to_cam = random_camera(&mut cam_rng);
    let poses: Vec<_> = objects
        .iter()
        .map(|o| world_to_cam.compose(&o.world))
        .collect();
    let view = render_view(models, objects, &poses, &world_to_cam, camera);
    (poses, view)
}

/// The noise-free view (true depth, visible instances, full silhouettes) that `synthesize`
/// renders for image `im_id` of scene `scene_id` (1-based) before the sensor and detector.
pub fn rendered_view(
    library: &ModelLibrary,
    opts: &SynthOptions,
    scene_id: u32,
    im_id: u32,
) -> View {
    let camera = Camera::from_k(intrinsics(opts), opts.width, opts.height);
    let objects = scene_objects(&library.models, opts, scene_id);
    image_view(&library.models, &objects, opts, &camera, scene_id, im_id).1
}

fn check_sensor(sensor: &Sensor) -> Result<()> {
    let Sensor::StructuredLight(p) = sensor else {
        return Ok(());
    };
    if !(p.depth_noise_a.is_finite() && p.depth_noise_a >= 0.0) {
        return Err(Error::invalid(
            "synth",
            "depth_noise_a",
            format!(
                "must be finite and non-negative (1/mm), got {}",
                p.depth_noise_a
            ),
        ));
    }
    let prob = |x: f32| (0.0..=1.0).contains(&x);
    if !(prob(p.dropout) && prob(p.flying) && prob(p.edge_drop) && p.flying + p.edge_drop <= 1.0) {
        return Err(Error::invalid(
            "synth",
            "sensor",
            "structured-light probabilities must lie in [0, 1], flying + edge_drop ≤ 1",
        ));
    }
    Ok(())
}

/// The detections file of `split` at the dataset root.
pub fn detections_file(split: &str) -> String {
    format!("detections_{split}.json")
}

/// The synthetic detector's score of a mask: its IoU with the visible mask (what a real
/// detector's score estimates), 0 for an empty mask. Every instance gets a detection, empty
/// ones too, so a detection's index in its image equals the instance's `scene_gt.json` index.
fn detection_score(detected: &[bool], visible: &[bool]) -> f32 {
    let (mut inter, mut union) = (0u32, 0u32);
    for (&d, &v) in detected.iter().zip(visible) {
        inter += (d && v) as u32;
        union += (d || v) as u32;
    }
    if inter == 0 {
        0.0
    } else {
        inter as f32 / union as f32
    }
}

/// Synthesizes a dataset from `library` (loaded from `models_dir`) into `out`.
pub fn synthesize(
    library: &ModelLibrary,
    models_dir: &Path,
    out: &Path,
    opts: &SynthOptions,
) -> Result<SynthSummary> {
    if opts.width == 0
        || opts.height == 0
        || opts.scenes == 0
        || opts.images == 0
        || opts.objects == 0
    {
        return Err(Error::invalid(
            "synth",
            "options",
            "scenes, images, objects and the image size must be positive",
        ));
    }
    if opts.objects as usize >= super::render::BACKGROUND as usize {
        return Err(Error::invalid(
            "synth",
            "objects",
            "too many objects per scene",
        ));
    }
    if let Some(s) = opts.sigmas.iter().find(|s| !(s.is_finite() && **s >= 0.0)) {
        return Err(Error::invalid(
            "synth",
            "sigmas",
            format!("noise levels must be finite and non-negative, got {s}"),
        ));
    }
    check_sensor(&opts.sensor)?;
    copy_models(models_dir, &out.join("models"))?;
    let models = &library.models;
    let (w, h) = (opts.width, opts.height);
    let k = intrinsics(opts);
    let camera = Camera::from_k(k, w, h);
    let mut summary = SynthSummary::default();
    let mut kp_rows: Vec<Vec<(ResultRow, KeypointEntry)>> = vec![Vec::new(); opts.sigmas.len()];
    let mut pose_rows: Vec<Vec<ResultRow>> = vec![Vec::new(); opts.sigmas.len()];
    let mut mask_stats = Vec::new();
    let mut depth_stats = Vec::new();
    let mut detections = Vec::new();
    for scene_id in 1..=opts.scenes {
        let scene = SceneDir::new(out, &opts.split, scene_id);
        let objects = scene_objects(models, opts, scene_id);
        let mut cameras = BTreeMap::new();
        let mut gts = BTreeMap::new();
        let mut infos = serde_json::Map::new();
        for im_id in 0..opts.images {
            let (poses, view) = image_view(models, &objects, opts, &camera, scene_id, im_id);
            let mut sensor_rng =
                Rng::derive(opts.seed, stream(3, scene_id as u64, im_id as u64, 0));
            let sensed = sense(
                &opts.sensor,
                &view.depth,
                &view.visible,
                &camera,
                opts.depth_scale,
                &mut sensor_rng,
            );
            depth_stats.push(DepthStats {
                scene_id,
                im_id,
                px_rendered: view.depth.iter().filter(|z| **z > 0.0).count(),
                px_missing: sensed.missing,
                px_flying: sensed.flying,
            });
            write_depth(
                &scene.depth(im_id),
                &DepthImage {
                    width: w,
                    height: h,
                    values: sensed.values,
                },
            )?;
            cameras.insert(
                im_id,
                ImageCamera {
                    k,
                    depth_scale: opts.depth_scale,
                },
            );
            let mut gt = Vec::new();
            let mut info = Vec::new();
            for (g, (o, pose)) in objects.iter().zip(&poses).enumerate() {
                let visible: Vec<bool> = view.visible.iter().map(|&v| v as usize == g).collect();
                let full = &view.full[g];
                write_mask(&scene.mask("mask", im_id, g), w, h, full)?;
                write_mask(&scene.mask("mask_visib", im_id, g), w, h, &visible)?;
                let mut det_rng = Rng::derive(
                    opts.seed,
                    stream(4, scene_id as u64, im_id as u64, g as u64),
                );
                let detected = detect(opts.detector, &view.visible, g as u16, w, h, &mut det_rng);
                write_mask(&scene.mask(DETECTED_MASKS, im_id, g), w, h, &detected)?;
                detections.push(Detection::from_region(
                    scene_id,
                    im_id,
                    models[o.model].id,
                    detection_score(&detected, &visible),
                    &MaskRegion::from_full(&detected, w, h),
                    w,
                    h,
                ));
                let n_all = full.iter().filter(|x| **x).count();
                let n_vis = visible.iter().filter(|x| **x).count();
                let fract = if n_all == 0 {
                    0.0
                } else {
                    n_vis as f32 / n_all as f32
                };
                info.push(
                    json!({"px_count_all": n_all, "px_count_visib": n_vis, "visib_fract": fract}),
                );
                let model = &models[o.model];
                gt.push(GtInstance {
                    obj_id: model.id,
                    pose: Some(*pose),
                });
                summary.instances += 1;
                let predicted = fract >= opts.min_visib_fract && n_vis >= 30;
                let (px_visib, px_detected, px_wrong, px_other_instances) =
                    MaskStats::measure(&detected, &view.visible, g as u16);
                mask_stats.push(MaskStats {
                    scene_id,
                    im_id,
                    gt_index: g,
                    obj_id: model.id,
                    px_visib,
                    px_detected,
                    px_wrong,
                    px_other_instances,
                    predicted,
                });
                if !predicted {
                    continue;
                }
                summary.predicted += 1;
                for (s, &sigma) in opts.sigmas.iter().enumerate() {
                    let base = ResultRow {
                        scene_id,
                        im_id,
                        obj_id: model.id,
                        score: 1.0,
                        r: [0.0; 9],
                        t: [0.0; 3],
                        time: -1.0,
                    };
                    let mut kp_rng = Rng::derive(
                        opts.seed,
                        stream(5 + 2 * s as u64, scene_id as u64, im_id as u64, g as u64),
                    );
                    let (y, kp_pose) = keypoint_estimate(model, pose, sigma, &mut kp_rng);
                    let entry = KeypointEntry {
                        scene_id,
                        im_id,
                        obj_id: model.id,
                        keypoints: y.iter().map(|p| p.to_array()).collect(),
                    };
                    kp_rows[s].push((base.with_pose(&kp_pose), entry));
                    let mut pose_rng = Rng::derive(
                        opts.seed,
                        stream(6 + 2 * s as u64, scene_id as u64, im_id as u64, g as u64),
                    );
                    let biased = biased_pose_estimate(model, pose, sigma, &mut pose_rng);
                    pose_rows[s].push(base.with_pose(&biased));
                }
            }
            gts.insert(im_id, gt);
            infos.insert(im_id.to_string(), serde_json::Value::Array(info));
            summary.images += 1;
        }
        write_scene_camera(&scene.scene_camera(), &cameras)?;
        write_scene_gt(&scene.scene_gt(), &gts)?;
        let info_text =
            serde_json::to_string_pretty(&serde_json::Value::Object(infos)).expect("serialisable");
        crate::io::write_atomic(&scene.scene_gt_info(), info_text.as_bytes())?;
    }
    let pred_dir = out.join("predictions");
    for (s, &sigma) in opts.sigmas.iter().enumerate() {
        let kp_csv = pred_dir.join(format!("{}.csv", keypoint_estimator_stem(sigma)));
        let kp_json = pred_dir.join(format!("{}.keypoints.json", keypoint_estimator_stem(sigma)));
        let pose_csv = pred_dir.join(format!("{}.csv", pose_estimator_stem(sigma)));
        let (rows, entries): (Vec<ResultRow>, Vec<KeypointEntry>) =
            kp_rows[s].iter().cloned().unzip();
        write_results(&kp_csv, &rows)?;
        write_keypoint_entries(&kp_json, &entries)?;
        write_results(&pose_csv, &pose_rows[s])?;
        summary.predictions.push((kp_csv, kp_json, pose_csv));
    }
    write_detections(
        &out.join(detections_file(&opts.split)),
        &detections,
        RleForm::Compressed,
    )?;
    let info = synth_info(opts, &mask_stats, &depth_stats);
    summary.mean_wrong_fract = info["summary"]["mean_wrong_fract"].as_f64();
    let text = serde_json::to_string_pretty(&info).expect("serialisable");
    crate::io::write_atomic(&out.join(SYNTH_INFO), text.as_bytes())?;
    Ok(summary)
}
