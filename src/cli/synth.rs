//! `certipose synth`: a synthetic BOP dataset with two estimators' predictions.

use std::path::PathBuf;

use clap::Args;

use certipose::synth::{synthesize, SynthOptions};
use certipose::Result;

use super::common::{bundled_models, load_library};

#[derive(Debug, Args)]
pub struct SynthArgs {
    /// Models folder (BOP models/ layout); default: the bundled assets/models.
    #[arg(long, value_name = "DIR")]
    pub models: Option<PathBuf>,
    /// Output dataset folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Number of scenes (object arrangements).
    #[arg(long, default_value_t = 2)]
    pub scenes: u32,
    /// Images (viewpoints) per scene.
    #[arg(long, default_value_t = 4)]
    pub images: u32,
    /// Object instances per scene (every model once, then random repeats).
    #[arg(long, default_value_t = 5)]
    pub objects: u32,
    /// Random seed; equal seeds give identical datasets.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Keypoint noise levels σ (fractions of the diameter), comma-separated; one keypoint
    /// estimator (predictions/kp_s<σ>.csv + .keypoints.json) and one biased pose-only
    /// estimator (predictions/pose_s<σ>.csv) each.
    #[arg(long, value_delimiter = ',', default_value = "0.3")]
    pub sigmas: Vec<f32>,
    /// Image width in pixels.
    #[arg(long, default_value_t = 320)]
    pub width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = 240)]
    pub height: u32,
    /// Focal length in pixels.
    #[arg(long, default_value_t = 300.0)]
    pub focal: f32,
    /// Split folder name.
    #[arg(long, default_value = "test")]
    pub split: String,
}

impl SynthArgs {
    pub fn options(&self) -> SynthOptions {
        SynthOptions {
            scenes: self.scenes,
            images: self.images,
            objects: self.objects,
            seed: self.seed,
            width: self.width,
            height: self.height,
            focal: self.focal,
            sigmas: self.sigmas.clone(),
            split: self.split.clone(),
            ..SynthOptions::default()
        }
    }
}

pub fn run(args: SynthArgs) -> Result<()> {
    let models = args.models.clone().unwrap_or_else(bundled_models);
    let library = load_library(&models)?;
    let summary = synthesize(&library, &models, &args.out, &args.options())?;
    println!(
        "wrote {}: {} images, {} instances, {} with predictions",
        args.out.display(),
        summary.images,
        summary.instances,
        summary.predicted
    );
    for (kp, kpj, pose) in &summary.predictions {
        println!(
            "  {}\n  {}\n  {}",
            kp.display(),
            kpj.display(),
            pose.display()
        );
    }
    Ok(())
}
