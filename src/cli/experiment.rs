//! `certipose experiment corrector`: the paper's corrector experiments (Fig. 5) re-measured on
//! simulated views of the bundled models; CSV, SVG plots, overlays and a markdown summary.

use certipose::experiment::{run_corrector_experiment, CorrectorExperiment};

/// Which experiment to run.
#[derive(Debug, clap::Subcommand)]
pub enum ExperimentArgs {
    /// σ sweep (ADD-S and fraction certified for Naive, Naive + ICP, robust) and outlier-rate
    /// sweep (no corrector, non-robust, robust); writes instances.csv, sigma_sweep.csv,
    /// outlier_sweep.csv, *.svg plots, overlay PNGs and summary.md into --out.
    Corrector(CorrectorExperiment),
}

pub fn run(args: ExperimentArgs) -> certipose::Result<()> {
    match args {
        ExperimentArgs::Corrector(opts) => {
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
