//! `certipose experiment corrector`: the paper's corrector experiments (Fig. 5) re-measured on
//! simulated views of the bundled models; CSV, SVG plots, overlays and a markdown summary.

use std::path::PathBuf;

use certipose::experiment::{run_corrector_experiment, CorrectorExperiment};

/// Options of the corrector experiment.
#[derive(Clone, Debug, clap::Args)]
pub struct CorrectorArgs {
    /// BOP models folder.
    #[arg(long, default_value = "assets/models")]
    pub models: PathBuf,
    /// Output folder (CSV, SVG plots, overlays, summary.md).
    #[arg(long, default_value = "out/experiment-corrector")]
    pub out: PathBuf,
    /// Views per model; every setting runs on every view.
    #[arg(long, default_value_t = 100)]
    pub instances: usize,
    /// Keypoint noise levels σ of sweep (a)/(b).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1.0"
    )]
    pub sigmas: Vec<f32>,
    /// Outlier rate of the points during the σ sweep (a realistic segmentation; the default
    /// certificate thresholds assume ≤ 10%).
    #[arg(long, default_value_t = 0.05)]
    pub sigma_sweep_outliers: f32,
    /// Outlier rates of sweep (c).
    #[arg(long, value_delimiter = ',', default_value = "0,0.1,0.2,0.3,0.4,0.5")]
    pub outlier_rates: Vec<f32>,
    /// σ of sweep (c).
    #[arg(long, default_value_t = 0.4)]
    pub outlier_sigma: f32,
    /// TLS threshold c̄ of the robust corrector and ICP correspondence distance, fractions of
    /// D (paper §VI-A uses 0.3 for both).
    #[arg(long, default_value_t = 0.3)]
    pub c_bar: f32,
    /// Seed of the views and the noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Overlay pictures to write (first views of each model at the σ closest to 0.6).
    #[arg(long, default_value_t = 2)]
    pub overlays: usize,
}

impl From<CorrectorArgs> for CorrectorExperiment {
    fn from(a: CorrectorArgs) -> Self {
        CorrectorExperiment {
            models: a.models,
            out: a.out,
            instances: a.instances,
            sigmas: a.sigmas,
            sigma_sweep_outliers: a.sigma_sweep_outliers,
            outlier_rates: a.outlier_rates,
            outlier_sigma: a.outlier_sigma,
            c_bar: a.c_bar,
            seed: a.seed,
            overlays: a.overlays,
        }
    }
}

/// Which experiment to run.
#[derive(Debug, clap::Subcommand)]
pub enum ExperimentArgs {
    /// σ sweep (ADD-S and fraction certified for Naive, Naive + ICP, robust) and outlier-rate
    /// sweep (no corrector, non-robust, robust); writes instances.csv, sigma_sweep.csv,
    /// outlier_sweep.csv, *.svg plots, overlay PNGs and summary.md into --out.
    Corrector(CorrectorArgs),
}

pub fn run(args: ExperimentArgs) -> certipose::Result<()> {
    match args {
        ExperimentArgs::Corrector(args) => {
            let opts = CorrectorExperiment::from(args);
            let s = run_corrector_experiment(&opts)?;
            say!(
                "{}",
                std::fs::read_to_string(opts.out.join("summary.md")).unwrap_or_default()
            );
            say!(
                "wrote {} ({} runs, {:.0} s)",
                opts.out.display(),
                s.records.len(),
                s.seconds
            );
            Ok(())
        }
    }
}
