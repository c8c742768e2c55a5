//! The engine benchmark behind `certipose bench` (docs/ARCHITECTURE.md §11, issue 3): times the corrector
//! and the certificates on the chosen backends for setting S1 — n = 1000 observed points (20%
//! outliers), m = 1000 dense samples, N = 12 keypoints, exactly 100 iterations (tolerance 0),
//! c̄ = 0.1 — at the chosen batch sizes, and the 2D + 3D certificates at 640×480 on the bundled
//! mug (obj_000003, 13,312 triangles). The mug is loaded with N = 12 farthest-point keypoints
//! (its keypoints file has 11) so S1 runs on one mesh. Benchmarks report; they assert nothing.
//! CPU rows carry their roofline ([`roofline`]): work per second against what the machine allows.

pub mod roofline;

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use crate::backend::{make_backend, Backend, BackendKind};
use crate::batch::{CertificateBatch, CorrectionBatch};
use crate::certificate::cert3d::explained_points_in;
use crate::certificate::CertificateParams;
use crate::corrector::CorrectorParams;
use crate::error::{Error, Result};
use crate::math::{Pose, Rng};
use crate::model::{load_mesh, load_models_dir, CadModel, CadModelOptions, ModelLibrary};
use crate::nn::NnMethod;
use crate::synth::instance::{default_camera, silhouette_mask, synth_instance, SimulationParams};
use crate::synth::training_batch::{simulated_batch, SimulatedEstimator};
use crate::training::{training_step, TrainingBatch, TrainingParams};

/// Options of `certipose bench` (the command line's defaults are in `src/cli/bench.rs`).
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Backends to time.
    pub backend: Vec<BackendKind>,
    /// Batch sizes (instances per call).
    pub batches: Vec<usize>,
    /// Write the rows as JSON to this file.
    pub json: Option<PathBuf>,
    /// Fewer repetitions and at most 64 instances per batch (smoke test).
    pub quick: bool,
    /// Folder with the bundled models.
    pub models: PathBuf,
    /// Seed of the synthetic instances.
    pub seed: u64,
    /// Observations per training step (× 2 estimators); empty for none.
    pub training_batches: Vec<usize>,
}

/// One timed configuration (docs/ARCHITECTURE.md §11 field names; extra keys are welcome).
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub backend: String,
    pub adapter: String,
    /// `corrector` or `certificates`.
    pub kernel: String,
    pub batch: usize,
    pub instances_per_s: f64,
    pub ms_per_batch: f64,
    pub pairs_per_instance: f64,
    /// Nearest-neighbour method of the corrector rows: `grid` (S1) or `brute` (reference).
    pub nn: String,
    /// Brute-force rows: rotation angle between the brute-force and the grid result.
    pub rotation_vs_grid_rad: Option<f64>,
    /// This row's time over the CPU row of the same kernel and batch (GPU rows), if timed.
    pub gpu_cpu_ratio: Option<f64>,
    /// `training_step` rows: whole steps per second (a step = `batch` observations × 2
    /// estimators: correct, certify, loss terms, gradients).
    pub steps_per_s: Option<f64>,
    /// Nearest-neighbour queries per instance (corrector: points × objective evaluations;
    /// 3D certificate: points).
    pub queries_per_instance: Option<f64>,
    /// CPU corrector and certificate rows: work per second and the fraction of the roofline.
    pub roofline: Option<roofline::Roofline>,
    /// GPU rows where the adapter has timestamp queries: the device's own time per kernel
    /// over one more batch, and their sum in ms (the rest of `ms_per_batch` is uploads,
    /// readbacks and scheduling).
    pub gpu_kernels: Option<Vec<crate::gpu::profiler::KernelTime>>,
    pub gpu_kernel_ms: Option<f64>,
}

/// Image size of the certificate setting.
pub const IMAGE: (u32, u32) = (640, 480);

/// The bench library: the bundled mug with 12 farthest-point keypoints.
pub fn bench_library(models: &Path) -> Result<ModelLibrary> {
    let bundled = load_models_dir(models, &CadModelOptions::default())?;
    let mug = bundled.get(3).ok_or_else(|| {
        Error::invalid(
            models.display().to_string(),
            "obj_id",
            "no obj_000003 (mug)",
        )
    })?;
    let path = models.join("obj_000003.ply");
    let model = CadModel::new(
        3,
        load_mesh(&path)?,
        CadModelOptions {
            diameter: Some(mug.diameter),
            ..Default::default()
        },
        &path.display().to_string(),
    )?;
    Ok(ModelLibrary::new(vec![model]))
}

/// S1 corrector parameters: exactly 100 iterations (tolerance 0), c̄ = 0.1.
pub fn s1_params() -> CorrectorParams {
    CorrectorParams {
        tolerance: 0.0,
        max_iterations: 100,
        c_bar: 0.1,
        ..Default::default()
    }
}

/// `count` S1 correction instances and the matching certificate instances (certifying a
/// slightly perturbed true pose).
pub fn s1_batches(
    library: &ModelLibrary,
    count: usize,
    seed: u64,
) -> Result<(CorrectionBatch, CertificateBatch)> {
    let model = &library.models[0];
    let camera = default_camera();
    let mut rng = Rng::new(seed);
    let mut corr = CorrectionBatch::new();
    let mut cert = CertificateBatch::new();
    for _ in 0..count {
        let (pose, points, keypoints) = synth_instance(model, &mut rng, 1000, 0.2, 0.05);
        corr.push(library, 0, &points, &keypoints)?;
        let mask = silhouette_mask(model, &camera, &pose);
        let perturbed = Pose::new(
            glam::Mat3::from_axis_angle(rng.unit_vector(), 0.02) * pose.rotation,
            pose.translation + rng.in_cube(2.0),
        );
        cert.push(0, perturbed, camera, mask, &points);
    }
    Ok((corr, cert))
}

fn time<T>(reps: usize, mut f: impl FnMut() -> Result<T>) -> Result<(f64, T)> {
    let mut out = f()?; // warm-up (pipeline caches, model upload)
    let start = Instant::now();
    for _ in 0..reps {
        out = f()?;
    }
    Ok((start.elapsed().as_secs_f64() * 1e3 / reps as f64, out))
}

/// Runs the benchmark and returns its rows and, when the CPU was timed, the machine its
/// roofline rows are held against (printing nothing).
pub fn run(opts: &BenchOptions) -> Result<(Vec<BenchRow>, Option<roofline::Machine>)> {
    let library = bench_library(&opts.models)?;
    let params = [s1_params()];
    let cert_params = [CertificateParams::default()];
    let batches: Vec<usize> = opts
        .batches
        .iter()
        .map(|&b| if opts.quick { b.min(64) } else { b })
        .collect();
    let max_batch = batches.iter().copied().max().unwrap_or(1).max(1);
    let (corr_all, cert_all) = s1_batches(&library, max_batch, opts.seed)?;
    let mut rows = Vec::new();
    for kind in &opts.backend {
        let backend: Box<dyn Backend> = make_backend(*kind)?;
        for &b in &batches {
            let (corr, cert) = take(&library, &corr_all, &cert_all, b)?;
            let reps = if opts.quick || b * 100 > 10_000 { 1 } else { 3 };
            let (ms, out) = time(reps, || backend.correct(&library, &params, &corr))?;
            let pairs = out.iter().map(|c| c.pairs as f64).sum::<f64>() / b as f64;
            let queries = out
                .iter()
                .enumerate()
                .map(|(i, c)| ((c.iterations + 1) as usize * corr.points_of(i).len()) as f64)
                .sum::<f64>()
                / b as f64;
            let mut r = row(&*backend, *kind, "corrector", b, ms, pairs);
            r.queries_per_instance = Some(queries);
            profile(&*backend, &mut r, || {
                backend.correct(&library, &params, &corr)
            })?;
            rows.push(r);
            let (ms, _) = time(reps, || backend.certify(&library, &cert_params, &cert))?;
            // Distance evaluations of the 3D certificate, in the grid both backends search
            // (the finest exact within ε3D).
            let mut p = 0u64;
            for i in 0..cert.len() {
                let m = &library.models[cert.model[i] as usize];
                let eps = cert_params[0].eps_3d;
                explained_points_in(
                    m.certificate_index_within(eps),
                    m.diameter,
                    cert.points_of(i),
                    &cert.poses[i],
                    eps,
                    &mut p,
                );
            }
            let mut r = row(&*backend, *kind, "certificates", b, ms, p as f64 / b as f64);
            r.queries_per_instance = Some(
                (0..cert.len())
                    .map(|i| cert.points_of(i).len())
                    .sum::<usize>() as f64
                    / b as f64,
            );
            profile(&*backend, &mut r, || {
                backend.certify(&library, &cert_params, &cert)
            })?;
            rows.push(r);
        }
        if !opts.quick {
            // The brute-force reference at batch 1: the same corrected pose at ~1e8 distance
            // evaluations instead of the grid's ~3e5.
            let (corr, _) = take(&library, &corr_all, &cert_all, 1)?;
            let brute = [CorrectorParams {
                nn: NnMethod::Brute,
                ..s1_params()
            }];
            let (ms, out) = match time(1, || backend.correct(&library, &brute, &corr)) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("{}: brute-force corrector skipped: {e}", backend.name());
                    continue;
                }
            };
            let grid = backend.correct(&library, &params, &corr)?;
            let mut r = row(&*backend, *kind, "corrector", 1, ms, out[0].pairs as f64);
            r.nn = "brute".into();
            r.rotation_vs_grid_rad = Some(out[0].pose.rotation_angle_to(&grid[0].pose) as f64);
            rows.push(r);
        }
    }
    rows.extend(training_rows(opts)?);
    let cpu: Vec<BenchRow> = rows
        .iter()
        .filter(|r| r.backend == "cpu")
        .cloned()
        .collect();
    for r in rows.iter_mut().filter(|r| r.backend == "gpu") {
        r.gpu_cpu_ratio = cpu
            .iter()
            .find(|c| c.kernel == r.kernel && c.batch == r.batch && c.nn == r.nn)
            .map(|c| r.instances_per_s / c.instances_per_s);
    }
    let machine = opts
        .backend
        .contains(&BackendKind::Cpu)
        .then(roofline::Machine::measure);
    if let Some(m) = &machine {
        for r in rows.iter_mut().filter(|r| r.backend == "cpu") {
            if let Some(q) = r.queries_per_instance {
                r.roofline = Some(m.roofline(r.instances_per_s, r.pairs_per_instance, q));
            }
        }
    }
    if let Some(path) = &opts.json {
        let json = serde_json::to_vec_pretty(&rows)
            .map_err(|e| Error::invalid(path.display().to_string(), "rows", e.to_string()))?;
        crate::io::write_atomic(path, &json)?;
    }
    Ok((rows, machine))
}

fn row(
    backend: &dyn Backend,
    kind: BackendKind,
    kernel: &str,
    batch: usize,
    ms: f64,
    pairs: f64,
) -> BenchRow {
    BenchRow {
        backend: match kind {
            BackendKind::Gpu => "gpu".into(),
            BackendKind::Cpu => "cpu".into(),
        },
        adapter: backend.name(),
        kernel: kernel.into(),
        batch,
        instances_per_s: batch as f64 / (ms / 1e3),
        ms_per_batch: ms,
        pairs_per_instance: pairs,
        nn: "grid".into(),
        rotation_vs_grid_rad: None,
        gpu_cpu_ratio: None,
        steps_per_s: None,
        queries_per_instance: None,
        roofline: None,
        gpu_kernels: None,
        gpu_kernel_ms: None,
    }
}

/// The device time per kernel of one more call of `f` (GPU rows with timestamp queries).
fn profile<T>(
    backend: &dyn Backend,
    r: &mut BenchRow,
    f: impl FnOnce() -> Result<T>,
) -> Result<()> {
    if backend.start_profile() {
        let out = f();
        let kernels = backend.finish_profile()?;
        out?;
        r.gpu_kernel_ms = Some(kernels.iter().map(|k| k.ms).sum());
        r.gpu_kernels = Some(kernels);
    }
    Ok(())
}

/// The first `b` instances of both batches.
fn take(
    library: &ModelLibrary,
    corr: &CorrectionBatch,
    cert: &CertificateBatch,
    b: usize,
) -> Result<(CorrectionBatch, CertificateBatch)> {
    let mut c = CorrectionBatch::new();
    let mut k = CertificateBatch::new();
    for i in 0..b {
        c.push(
            library,
            corr.model[i] as usize,
            corr.points_of(i),
            corr.keypoints_of(i),
        )?;
        k.push(
            cert.model[i] as usize,
            cert.poses[i],
            cert.cameras[i],
            cert.masks[i].clone(),
            cert.points_of(i),
        );
    }
    Ok((c, k))
}

/// The training-step setting: `b` views of the mug (n = 1000 points, 5% outliers, so that
/// most estimates certify and every loss term runs) with a keypoint estimator (σ = 0.05) and a
/// pose-only estimator (σ = 0.3), straight-through rule, λ = 1, the corrector at its defaults.
pub fn training_batch(library: &ModelLibrary, b: usize, seed: u64) -> Result<TrainingBatch> {
    let sim = SimulationParams {
        outlier_rate: 0.05,
        max_points: 1000,
        ..Default::default()
    };
    let estimators = [
        SimulatedEstimator {
            pose_only: false,
            sigma: 0.05,
        },
        SimulatedEstimator {
            pose_only: true,
            sigma: 0.3,
        },
    ];
    Ok(simulated_batch(library, b, &estimators, &sim, seed)?.0)
}

fn training_rows(opts: &BenchOptions) -> Result<Vec<BenchRow>> {
    let mut rows = Vec::new();
    if opts.training_batches.is_empty() {
        return Ok(rows);
    }
    let library = bench_library(&opts.models)?;
    let corrector = [CorrectorParams::default()];
    let certificate = [CertificateParams::default()];
    let params = TrainingParams::default();
    let sizes: Vec<usize> = opts
        .training_batches
        .iter()
        .map(|&b| if opts.quick { b.min(64) } else { b })
        .collect();
    let all = training_batch(
        &library,
        sizes.iter().copied().max().unwrap_or(1),
        opts.seed,
    )?;
    for kind in &opts.backend {
        let backend: Box<dyn Backend> = make_backend(*kind)?;
        for &b in &sizes {
            let batch = all.take(b);
            let reps = if opts.quick || b > 100 { 1 } else { 5 };
            let run = || {
                training_step(
                    &*backend,
                    &library,
                    &corrector,
                    &certificate,
                    &batch,
                    &params,
                )
            };
            let (ms, step) = time(reps, run)?;
            let mut r = row(
                &*backend,
                *kind,
                "training_step",
                b,
                ms,
                step.pairs as f64 / b as f64,
            );
            r.steps_per_s = Some(1e3 / ms);
            profile(&*backend, &mut r, run)?;
            rows.push(r);
        }
    }
    Ok(rows)
}

/// Prints the roofline of the CPU rows: work per second and its fraction of what the machine
/// allows (docs/PERFORMANCE.md).
pub fn print_roofline(rows: &[BenchRow], machine: &roofline::Machine) {
    println!("{}", machine.describe());
    println!(
        "{:<13} {:>6} {:>14} {:>12} {:>12} {:>9} {:>10} {:>8} {:>9}",
        "kernel",
        "batch",
        "instances/s",
        "queries/s",
        "evals/s",
        "GFLOP/s",
        "G gathers/s",
        "bound",
        "fraction"
    );
    for r in rows {
        let Some(f) = &r.roofline else { continue };
        println!(
            "{:<13} {:>6} {:>14.1} {:>12.3e} {:>12.3e} {:>9.2} {:>10.3} {:>8} {:>8.1}%",
            r.kernel,
            r.batch,
            r.instances_per_s,
            f.queries_per_s,
            f.evals_per_s,
            f.gflops,
            f.ggathers,
            f.bound,
            100.0 * f.fraction
        );
    }
}

/// Prints the rows as a table.
pub fn print_table(rows: &[BenchRow]) {
    println!(
        "{:<8} {:<13} {:>6} {:>14} {:>12} {:>12} {:>12} {:>9}  {:<28} adapter",
        "backend",
        "kernel",
        "batch",
        "instances/s",
        "ms/batch",
        "kernel ms",
        "pairs/inst",
        "GPU/CPU",
        "nn"
    );
    for r in rows {
        println!(
            "{:<8} {:<13} {:>6} {:>14.1} {:>12.3} {:>12} {:>12.0} {:>9}  {:<28} {}",
            r.backend,
            r.kernel,
            r.batch,
            r.instances_per_s,
            r.ms_per_batch,
            r.gpu_kernel_ms
                .map(|x| format!("{x:.3}"))
                .unwrap_or_else(|| "-".into()),
            r.pairs_per_instance,
            r.gpu_cpu_ratio
                .map(|x| format!("{x:.2}"))
                .unwrap_or_else(|| "-".into()),
            match r.rotation_vs_grid_rad {
                Some(a) => format!("{} (vs grid {a:.1e} rad)", r.nn),
                None => r.nn.clone(),
            },
            r.adapter
        );
    }
}
