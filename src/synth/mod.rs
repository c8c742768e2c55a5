//! A synthetic BOP-format dataset from a folder of models, for demos and tests: scenes with
//! several objects that occlude each other on a table plane, depth by ray casting (obvhs) with
//! sensor noise and missing depth, `mask/` (full silhouettes), `mask_visib/` (visible parts),
//! `mask_detected/` (visible masks with segmentation errors, so back-projected clouds contain
//! real outliers) and two estimators' predictions per noise level σ (docs/ARCHITECTURE.md §11 formats).
//! The depth sensor ([`Sensor`]) and the segmentation model ([`Detector`]) are options, so a
//! "sim" dataset (ideal depth, perfect masks) and a "real" one (structured-light depth,
//! bleeding masks) differ on purpose (docs/ARCHITECTURE.md §14); `synth_info.json` records both and each
//! detected mask's wrong-pixel fraction. Everything is a pure function of the options and the
//! seed.

pub mod bleeding;
pub mod depth_image;
pub mod detect;
pub mod estimators;
mod info;
pub mod instance;
pub mod layout;
pub mod render;
pub mod sensor;
pub mod structured_light;
pub mod tof;
pub mod training_batch;
pub mod write;

pub use detect::Detector;
pub use sensor::Sensor;
pub use structured_light::StructuredLight;
pub use write::{detections_file, rendered_view, synthesize, SynthSummary};

/// The dataset-root file with the sensor and detector settings and mask statistics.
pub const SYNTH_INFO: &str = "synth_info.json";

/// The folder of the synthetic detector's masks.
pub const DETECTED_MASKS: &str = "mask_detected";

/// What to synthesize.
#[derive(Clone, Debug)]
pub struct SynthOptions {
    pub scenes: u32,
    /// Images (camera viewpoints) per scene.
    pub images: u32,
    /// Object instances per scene (models are used in turn, then repeated at random).
    pub objects: u32,
    pub seed: u64,
    pub width: u32,
    pub height: u32,
    /// Focal length in pixels (fx = fy).
    pub focal: f32,
    /// Keypoint noise levels σ (fractions of D), one pair of estimators each.
    pub sigmas: Vec<f32>,
    /// Split folder name.
    pub split: String,
    /// Depth unit of the PNGs in mm.
    pub depth_scale: f32,
    /// Instances less visible than this get no predictions (a detector would miss them).
    pub min_visib_fract: f32,
    /// Depth sensor model.
    pub sensor: Sensor,
    /// Segmentation model of `mask_detected/`.
    pub detector: Detector,
    /// Objects upright (model +z up) with a random yaw instead of a random orientation.
    pub upright: bool,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions {
            scenes: 2,
            images: 4,
            objects: 5,
            seed: 0,
            width: 320,
            height: 240,
            focal: 300.0,
            sigmas: vec![0.3],
            split: "test".into(),
            depth_scale: 0.1,
            min_visib_fract: 0.3,
            sensor: Sensor::Default,
            detector: Detector::Default,
            upright: false,
        }
    }
}

/// File stem of the keypoint estimator's predictions at `sigma` (in `predictions/`).
pub fn keypoint_estimator_stem(sigma: f32) -> String {
    format!("kp_s{sigma:.2}")
}

/// File stem of the biased pose-only estimator's predictions at `sigma`.
pub fn pose_estimator_stem(sigma: f32) -> String {
    format!("pose_s{sigma:.2}")
}
