//! Argument parsing (clap derive) and dispatch, one file per subcommand. The subcommands are
//! thin: the work lives in the library (`certipose::synth`, `pipeline`, `evaluation`).

/// `println!` that stops quietly when stdout is closed (`certipose correct ... | head -1`)
/// instead of panicking.
macro_rules! say {
    () => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout());
    }};
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

mod backend;
mod bench;
mod certify;
mod choices;
mod common;
mod correct;
mod demo;
mod eval;
mod experiment;
mod merge;
mod noise;
mod render;
mod synth;

use clap::{Parser, Subcommand};

/// Correct object pose estimates against depth data and certify which are observably correct
/// (Talak et al., "A Correct-and-Certify Approach to Self-Supervise Object Pose Estimators via
/// Ensemble Self-Training", RSS 2023).
///
/// Datasets are in BOP format (scene_camera.json, uint16 depth PNGs, mask folders,
/// scene_gt.json, models/), estimates in BOP results CSVs (scene_id,im_id,obj_id,score,R,t,time;
/// mm). Start with `certipose demo`.
#[derive(Debug, Parser)]
#[command(name = "certipose", version, about, long_about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Synthesize a small dataset from the bundled models, correct it with every method
    /// (Naive, Naive + ICP, non-robust, robust, ensemble), certify, evaluate, and print a
    /// comparison table.
    Demo(demo::DemoArgs),
    /// Write a synthetic BOP-format dataset (depth, masks with and without segmentation
    /// errors, ground truth) and two estimators' predictions at chosen keypoint-noise levels.
    Synth(synth::SynthArgs),
    /// Correct estimates against depth, certify them, and pick the ensemble output:
    /// writes corrected_<k>.csv, ensemble.csv, certificates.jsonl and summary.json.
    Correct(correct::CorrectArgs),
    /// Score the certificates of given poses without correcting them (headless):
    /// writes certificates.jsonl and summary.json.
    Certify(certify::CertifyArgs),
    /// Evaluate a BOP results file against the ground truth: ADD-S accuracy at 0.05·D,
    /// AUC at 0.1·D and at 100 mm, per object and overall.
    Eval(eval::EvalArgs),
    /// Merge the output folders of `correct --shard i/N` (or `certify --shard`) runs into
    /// the output one unsharded run would have written.
    Merge(merge::MergeArgs),
    /// Estimate the depth sensor's noise σ_z(z) = c + b·z + a·z² from a dataset's depth images
    /// alone (no labels, no models): what the depth certificate's `auto` noise uses.
    Noise(noise::NoiseArgs),
    /// Overlay pictures of chosen estimates of a `correct` run (depth, mask, silhouettes
    /// before and after correction, inlier and outlier points) as PNG.
    Render(render::RenderArgs),
    /// Re-measure the paper's experiments on simulated data, with plots.
    #[command(subcommand)]
    Experiment(experiment::ExperimentArgs),
    /// Time the corrector (setting S1) and the certificates on the GPU and CPU backends at
    /// several batch sizes; prints a table and optionally writes JSON rows.
    Bench(bench::BenchArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> certipose::Result<()> {
    match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Noise(a) => noise::run(a),
        Command::Correct(a) => correct::run(a),
        Command::Certify(a) => certify::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Merge(a) => merge::run(a),
        Command::Experiment(a) => experiment::run(a),
        Command::Render(a) => render::run(a),
        Command::Bench(o) => bench::run(o),
    }
}
