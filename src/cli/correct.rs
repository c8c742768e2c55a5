//! `certipose correct`: correct, certify, ensemble.

use std::path::PathBuf;

use clap::Args;

use certipose::backend::BackendKind;
use certipose::certificate::CertificateKind;
use certipose::corrector::Method;
use certipose::pipeline::{reporter, run as run_pipeline, Mode, ParamsConfig, RunOptions, Shard};
use certipose::Result;

use super::backend::choose_backend;
use super::common::{load_library, optional_path, DatasetArgs, MaskArgs};

/// Options shared by `correct` and `certify`.
#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    #[command(flatten)]
    pub masks: MaskArgs,
    /// An estimator's BOP results CSV; repeat for an ensemble (preference order).
    #[arg(long, value_name = "CSV", required = true)]
    pub predictions: Vec<PathBuf>,
    /// gpu or cpu; default: the GPU when available, else the CPU.
    #[arg(long, value_parser = super::choices::backend())]
    pub backend: Option<BackendKind>,
    /// Process only shard i of N (0-based), a deterministic subset of the images; merge the
    /// shards' outputs with `certipose merge`.
    #[arg(long, value_name = "i/N")]
    pub shard: Option<Shard>,
    /// JSON file with per-object corrector and certificate parameters
    /// ({"default": {"corrector": {...}, "certificate": {...}}, "objects": {"<obj_id>": {...}}}).
    #[arg(long, value_name = "JSON")]
    pub config: Option<PathBuf>,
    /// Keep at most N observed points per instance (seeded subsample); default: all.
    #[arg(long, value_name = "N")]
    pub max_points: Option<usize>,
    /// Seed of the point subsample.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Images per backend batch.
    #[arg(long, default_value_t = 16)]
    pub batch_images: usize,
    /// paper (3D + 2D certificate, docs/ARCHITECTURE.md §6) or depth (beyond the paper: the posed model's
    /// rendered depth against the observed depth, robust to mask errors; docs/RESULTS.md).
    /// Default: the config's, else paper.
    #[arg(long, value_parser = super::choices::certificate())]
    pub certificate: Option<CertificateKind>,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Continue an interrupted run of this command into the same --out: the batches its
    /// journal (certificates.jsonl.partial) holds are kept, the rest computed; the outputs are
    /// byte-identical to an uninterrupted run's. A journal of different options or inputs is an
    /// error; without a journal the run starts afresh.
    #[arg(long)]
    pub resume: bool,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Args)]
pub struct CorrectArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// Detected keypoints of the estimators, in --predictions order ("none" for a pose-only
    /// estimator; missing trailing ones are pose-only: keypoints = pose · model keypoints).
    #[arg(long, value_name = "JSON", value_parser = optional_path)]
    pub keypoints: Vec<Option<PathBuf>>,
    /// robust (TLS corrector, the authors' schedule), nonrobust (ρ = z²), naive (Kabsch of the
    /// keypoints), icp (naive + point-to-point ICP), or multistart (beyond the paper: the robust
    /// corrector from ỹ and, where the depth image contradicts ỹ's result, from 12 more
    /// starting hypotheses; the best converged, refined by point-to-plane truncated least
    /// squares, and replaced by the next hypotheses that agree with the depth image when it
    /// does not; about 2.5–4× robust's time, see docs/RESULTS.md).
    #[arg(long, value_parser = super::choices::method(), default_value = "robust")]
    pub method: Method,
}

/// Builds the pipeline options of a `correct`/`certify` command line.
pub fn options(run: &RunArgs, keypoints: Vec<Option<PathBuf>>, mode: Mode) -> Result<RunOptions> {
    let config = match &run.config {
        Some(p) => ParamsConfig::load(p)?,
        None => ParamsConfig::default(),
    };
    Ok(RunOptions {
        dataset: run.dataset.dataset.clone(),
        split: run.dataset.split.clone(),
        masks: run.masks.source()?,
        predictions: run.predictions.clone(),
        keypoints,
        mode,
        shard: run.shard,
        config,
        out: run.out.clone(),
        max_points: run.max_points,
        seed: run.seed,
        images_per_batch: run.batch_images,
        certificate: run.certificate,
        resume: run.resume,
    })
}

/// Runs `correct` or `certify` and prints the summary.
pub fn execute(run: &RunArgs, keypoints: Vec<Option<PathBuf>>, mode: Mode) -> Result<()> {
    let opts = options(run, keypoints, mode)?;
    if let Some(path) = &run.config {
        let kind = run
            .certificate
            .unwrap_or_else(|| opts.config.default_kind());
        let depth_check = matches!(mode, Mode::Correct(Method::Multistart));
        if let Some((keys, why)) = opts.config.unused_by_certificate(kind, depth_check) {
            eprintln!(
                "warning: {}: certificate {} ignored by the {} certificate ({why})",
                path.display(),
                keys.join(", "),
                kind.name()
            );
        }
    }
    if let (Mode::Correct(method), Some(path)) = (mode, &run.config) {
        if let Some((keys, why)) = opts.config.unused_by(method) {
            eprintln!(
                "warning: {}: corrector {} ignored by --method {} ({why})",
                path.display(),
                keys.join(", "),
                method.name()
            );
        }
    }
    let journal = certipose::pipeline::journal::journal_path(&opts.out);
    if !opts.resume && journal.exists() {
        eprintln!(
            "warning: {}: an interrupted run's journal, discarded (pass --resume to continue it)",
            journal.display()
        );
    }
    let library = load_library(&run.dataset.models_dir())?;
    let backend = choose_backend(run.backend)?;
    let mut progress = reporter(run.quiet);
    let s = run_pipeline(&opts, &library, backend.as_ref(), progress.as_mut()).inspect_err(|_| {
        if journal.exists() {
            eprintln!(
                "note: {} keeps the batches done before the error: fix the input and rerun with --resume to continue",
                journal.display()
            );
        }
    })?;
    if let Some(n) = s.resumed_images {
        say!("resumed: {n} of {} images were done", s.images);
    }
    if let Some(noise) = &s.depth_noise {
        say!("{}", noise.describe());
    }
    say!(
        "{}: {} estimates from {} estimator(s) in {} images on {}: {} certified, {} skipped; {:.2} s compute, {:.2} s total",
        s.mode, s.estimates, s.estimators, s.images, s.backend, s.certified, s.skipped, s.compute_s, s.total_s
    );
    let t = &s.seconds;
    say!(
        "time: {:.2} s reading images ({:.2} s of it not overlapped), {:.2} s correcting, {:.2} s certifying, {:.2} s writing outputs",
        t.read_s, t.wait_s, t.correct_s, t.certify_s, s.write_s
    );
    if s.diverged > 0 {
        eprintln!(
            "warning: the corrector diverged on {} estimate(s) (skipped, input pose kept): lower lr",
            s.diverged
        );
    }
    if matches!(mode, Mode::Correct(_)) {
        say!(
            "ensemble: {} observations, {} certified",
            s.ensemble,
            s.ensemble_certified
        );
    }
    for p in &s.outputs {
        say!("  {}", p.display());
    }
    Ok(())
}

pub fn run(args: CorrectArgs) -> Result<()> {
    execute(&args.run, args.keypoints, Mode::Correct(args.method))
}
