//! `certipose noise`: the depth sensor's noise σ_z(z) estimated from a dataset's depth images,
//! as `correct` and `certify` estimate it for the depth certificate's `auto` noise.

use std::path::PathBuf;

use certipose::bop::layout::list_scenes;
use certipose::bop::{MaskSource, SceneFiles};
use certipose::pipeline::noise::estimate_run_noise;
use certipose::Result;
use clap::Args;

#[derive(Debug, Args)]
pub struct NoiseArgs {
    /// BOP dataset folder (holding the split folder).
    #[arg(long, value_name = "DIR")]
    pub dataset: PathBuf,
    /// Split folder inside the dataset.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Also write the estimate (model, bins, patches) as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// Estimates the noise over the split's images (8 of them, evenly spread, as a run does).
pub fn run(args: NoiseArgs) -> Result<()> {
    let mut images = Vec::new();
    let cameras_only = MaskSource::Detections {
        set: Default::default(),
        score_min: 0.0,
    };
    for scene_id in list_scenes(&args.dataset, &args.split)? {
        let files =
            SceneFiles::load_for(&args.dataset, &args.split, scene_id, &cameras_only, false)?;
        images.extend(files.cameras.keys().map(|&im| (scene_id, im)));
    }
    let report = estimate_run_noise(&args.dataset, &args.split, &cameras_only, &images)?;
    say!("{}", report.describe());
    if let Some(e) = &report.estimate {
        say!("  z mm     σ mm   patches   model σ mm");
        for b in &e.bins {
            say!(
                "  {:>6.0}  {:>6.3}  {:>8}   {:>6.3}",
                b.z_mm,
                b.sigma_mm,
                b.patches,
                report.model.sigma(b.z_mm)
            );
        }
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report).expect("serialisable");
        certipose::io::write_atomic(path, text.as_bytes())?;
    }
    Ok(())
}
