//! `synth_info.json` at the dataset root: the sensor and detector settings, per image the
//! depth statistics and per instance how wrong its detected mask is
//! (|M_det Δ M_visib| / |M_visib|, `null` for an empty visible mask), as the self-training
//! experiment (docs/ARCHITECTURE.md §14) reports them.

use serde_json::{json, Value};

use super::detect::Detector;
use super::sensor::{Sensor, EDGE_JUMP_MM};
use super::structured_light::FLYING_T;
use super::SynthOptions;

/// Per-instance mask statistics.
#[derive(Clone, Debug)]
pub struct MaskStats {
    pub scene_id: u32,
    pub im_id: u32,
    pub gt_index: usize,
    pub obj_id: u32,
    pub px_visib: usize,
    pub px_detected: usize,
    /// |M_det Δ M_visib|.
    pub px_wrong: usize,
    /// Detected pixels that are visible pixels of other instances.
    pub px_other_instances: usize,
    /// Whether the instance got predictions.
    pub predicted: bool,
}

impl MaskStats {
    /// Compares a detected mask with the visible one; `labels` are the visible instances.
    pub fn measure(detected: &[bool], labels: &[u16], g: u16) -> (usize, usize, usize, usize) {
        let (mut vis, mut det, mut wrong, mut other) = (0, 0, 0, 0);
        for (&d, &l) in detected.iter().zip(labels) {
            let v = l == g;
            vis += v as usize;
            det += d as usize;
            wrong += (d != v) as usize;
            other += (d && !v && l != super::render::BACKGROUND) as usize;
        }
        (vis, det, wrong, other)
    }

    fn wrong_fract(&self) -> Option<f64> {
        (self.px_visib > 0).then(|| self.px_wrong as f64 / self.px_visib as f64)
    }
}

/// Per-image depth statistics.
#[derive(Clone, Debug)]
pub struct DepthStats {
    pub scene_id: u32,
    pub im_id: u32,
    /// Pixels with rendered depth.
    pub px_rendered: usize,
    pub px_missing: usize,
    pub px_flying: usize,
}

fn sensor_json(sensor: &Sensor, depth_scale: f32) -> Value {
    match sensor {
        Sensor::Default => json!({
            "model": "default", "depth_scale": depth_scale,
            "sigma_mm": "0.5 + 0.001 z", "dropout": 0.01,
            "edge_jump_mm": EDGE_JUMP_MM, "edge_drop": 0.5,
        }),
        Sensor::Ideal => json!({"model": "ideal", "depth_scale": depth_scale}),
        Sensor::StructuredLight(p) => json!({
            "model": "structured-light", "depth_scale": depth_scale,
            "sigma_mm": "a z^2", "depth_noise_a": p.depth_noise_a, "dropout": p.dropout,
            "edge_jump_mm": EDGE_JUMP_MM, "flying": p.flying, "flying_t": [FLYING_T.0, FLYING_T.1],
            "edge_drop": p.edge_drop, "background_band_px": 1,
        }),
        Sensor::Tof(p) => json!({
            "model": "tof", "depth_scale": depth_scale, "quantization_mm": 1.0,
            "sigma_mm": "(c + a z^2)(1 + k tan^2 theta)", "noise_c": p.noise_c,
            "noise_a": p.noise_a, "incidence_k": p.incidence_k,
            "max_incidence_deg": p.max_incidence_deg, "dropout": p.dropout,
            "edge_jump_mm": EDGE_JUMP_MM, "edge_drop": p.edge_drop, "flying": p.flying,
        }),
    }
}

fn detector_json(detector: Detector) -> Value {
    match detector {
        Detector::Default => json!({
            "model": "default", "dilation_px": [0, 1, 2], "dilation_p": [0.4, 0.4, 0.2],
            "blobs": [0, 1, 2], "blobs_p": [0.5, 0.35, 0.15], "blob_radius_px": [2, 5],
        }),
        Detector::Perfect => json!({"model": "perfect"}),
        Detector::Bleeding | Detector::Leaky => {
            let b = detector.bleeding().expect("a bleeding detector");
            json!({
                "model": detector.name(),
                "dilation_px": [b.dilation_px.0, b.dilation_px.1],
                "neighbour_bleed_p": b.neighbour_bleed,
                "neighbour_extra_px": [b.neighbour_extra_px.0, b.neighbour_extra_px.1],
                "erase": ["none", "one disk", "two disks", "band"],
                "erase_p": [0.15, 0.30, 0.25, 0.30],
                "erased_fraction": [b.erased_fraction.0, b.erased_fraction.1],
            })
        }
    }
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// The `synth_info.json` document.
pub fn synth_info(opts: &SynthOptions, masks: &[MaskStats], depth: &[DepthStats]) -> Value {
    let instances: Vec<Value> = masks
        .iter()
        .map(|m| {
            json!({
                "scene_id": m.scene_id, "im_id": m.im_id, "gt_index": m.gt_index,
                "obj_id": m.obj_id, "predicted": m.predicted,
                "px_count_visib": m.px_visib, "px_count_detected": m.px_detected,
                "px_count_wrong": m.px_wrong, "px_count_other_instances": m.px_other_instances,
                "wrong_fract": m.wrong_fract(),
            })
        })
        .collect();
    let images: Vec<Value> = depth
        .iter()
        .map(|d| {
            json!({
                "scene_id": d.scene_id, "im_id": d.im_id, "px_count_rendered": d.px_rendered,
                "px_count_missing": d.px_missing, "px_count_flying": d.px_flying,
            })
        })
        .collect();
    let rendered: usize = depth.iter().map(|d| d.px_rendered).sum();
    let missing: usize = depth.iter().map(|d| d.px_missing).sum();
    let flying: usize = depth.iter().map(|d| d.px_flying).sum();
    json!({
        "seed": opts.seed,
        "split": opts.split,
        "sensor": sensor_json(&opts.sensor, opts.depth_scale),
        "detector": detector_json(opts.detector),
        "upright": opts.upright,
        "summary": {
            "mean_wrong_fract": mean(masks.iter().filter_map(MaskStats::wrong_fract)),
            "mean_wrong_fract_predicted": mean(
                masks.iter().filter(|m| m.predicted).filter_map(MaskStats::wrong_fract)
            ),
            "depth_missing_fract": if rendered > 0 { missing as f64 / rendered as f64 } else { 0.0 },
            "depth_flying_fract": if rendered > 0 { flying as f64 / rendered as f64 } else { 0.0 },
        },
        "images": images,
        "instances": instances,
    })
}
