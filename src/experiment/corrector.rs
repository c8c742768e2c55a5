//! `certipose experiment corrector`: the paper's corrector experiments (§VI-A/B, Fig. 5) on
//! simulated views of the bundled models.
//!
//! - (a)/(b) σ sweep with f = 0.8: normalized ADD-S (mean, std) and fraction certified for
//!   Naive, Naive + ICP, the robust corrector and (beyond the paper) `multistart`, and ADD-S of
//!   the certified instances;
//! - (c) outlier-rate sweep at σ = 0.4: normalized ADD-S for no corrector (Naive), the
//!   non-robust and the robust corrector.
//!
//! Every view (pose, visible surface) is rendered once and corrupted at every setting, so the
//! settings are compared on the same views. Outputs: `instances.csv` (every run),
//! `sigma_sweep.csv`, `outlier_sweep.csv`, SVG plots, overlay PNGs and `summary.md`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use super::overlay::{write_overlay, Overlay};
use super::plot::{line_plot, Series};
use super::stats::mean_std;
use glam::Vec3;

use crate::backend::CpuBackend;
use crate::certificate::{certify, CertificateParams};
use crate::correction::{self, Instance, Settings};
use crate::corrector::{correct, naive_pose, CorrectorParams, IcpParams, Method};
use crate::error::{Error, Result};
use crate::math::Pose;
use crate::model::{load_models_dir, CadModel, CadModelOptions, ModelLibrary};
use crate::multistart::MultistartParams;
use crate::synth::instance::{
    corrupt_view, render_depth, render_view, SimulatedInstance, SimulationParams,
};

/// Options of the corrector experiment (the command line's defaults are in
/// `src/cli/experiment.rs`).
#[derive(Clone, Debug)]
pub struct CorrectorExperiment {
    /// BOP models folder.
    pub models: PathBuf,
    /// Output folder (CSV, SVG plots, overlays, summary.md).
    pub out: PathBuf,
    /// Views per model; every setting runs on every view.
    pub instances: usize,
    /// Keypoint noise levels σ of sweep (a)/(b).
    pub sigmas: Vec<f32>,
    /// Outlier rate of the points during the σ sweep (a realistic segmentation; the default
    /// certificate thresholds assume ≤ 10%).
    pub sigma_sweep_outliers: f32,
    /// Outlier rates of sweep (c).
    pub outlier_rates: Vec<f32>,
    /// σ of sweep (c).
    pub outlier_sigma: f32,
    /// TLS threshold c̄ of the robust corrector and ICP correspondence distance, fractions of
    /// D (paper §VI-A uses 0.3 for both).
    pub c_bar: f32,
    /// Seed of the views and the noise.
    pub seed: u64,
    /// Overlay pictures to write (first views of each model at the σ closest to 0.6).
    pub overlays: usize,
}

/// One method on one corrupted instance.
#[derive(Clone, Debug)]
pub struct Record {
    pub sweep: &'static str,
    pub model: u32,
    pub view: usize,
    pub value: f32,
    pub method: &'static str,
    /// ADD-S / D.
    pub adds: f32,
    pub certified: bool,
}

/// Aggregate of one (sweep, setting, method) over all models.
#[derive(Clone, Debug)]
pub struct Aggregate {
    pub sweep: &'static str,
    pub value: f32,
    pub method: &'static str,
    pub n: usize,
    pub adds_mean: f32,
    pub adds_std: f32,
    pub certified_fraction: f32,
    /// Mean ADD-S / D over certified instances (NaN when none).
    pub adds_certified_mean: f32,
}

/// What a run produced.
pub struct ExperimentSummary {
    pub records: Vec<Record>,
    pub aggregates: Vec<Aggregate>,
    pub overlays: Vec<PathBuf>,
    pub seconds: f32,
}

impl ExperimentSummary {
    /// The aggregate for (sweep, value, method), matching `value` to 1e-6.
    pub fn get(&self, sweep: &str, value: f32, method: &str) -> Option<&Aggregate> {
        self.aggregates
            .iter()
            .find(|a| a.sweep == sweep && a.method == method && (a.value - value).abs() < 1e-6)
    }
}

pub const NAIVE: &str = "naive";
pub const NAIVE_ICP: &str = "naive+icp";
pub const ROBUST: &str = "robust";
/// The robust corrector with a schedule that converges: momentum 0.9, 300 iterations, no
/// early stop (the code's defaults stop after 3–27 iterations, docs/ARCHITECTURE.md §5).
pub const ROBUST_TUNED: &str = "robust (γ 0.9, 300 it)";
/// Beyond the paper: `--method multistart` ([`crate::multistart`]).
pub const MULTISTART: &str = "multistart";
pub const NON_ROBUST: &str = "non-robust";
pub const SIGMA_SWEEP: &str = "sigma";
pub const OUTLIER_SWEEP: &str = "outliers";

struct Setup {
    robust: CorrectorParams,
    multistart: MultistartParams,
    robust_tuned: CorrectorParams,
    non_robust: CorrectorParams,
    icp: IcpParams,
    cert: CertificateParams,
}

fn seed_of(base: u64, model: u32, view: usize) -> u64 {
    base.wrapping_mul(0x9E37_79B9) ^ ((model as u64) << 32) ^ view as u64
}

fn score(
    model: &CadModel,
    inst: &SimulatedInstance,
    pose: &Pose,
    cert: &CertificateParams,
) -> (f32, bool) {
    let obs = &inst.observation;
    let adds = model.add_s(pose, &inst.truth) / model.diameter;
    let oc = certify(model, &obs.camera, &obs.mask, &obs.points, pose, cert).oc;
    (adds, oc)
}

/// One instance through the engine's one correction path ([`crate::correction::correct`],
/// CPU twin, no depth check): `None` when it cannot be corrected (too few points).
fn corrected(
    lib: &ModelLibrary,
    mi: usize,
    setup: &Setup,
    method: Method,
    params: &CorrectorParams,
    points: &[Vec3],
    keypoints: &[Vec3],
) -> Option<Pose> {
    let n = lib.models.len();
    let settings = Settings {
        method,
        corrector: &vec![*params; n],
        certificate: &vec![setup.cert; n],
        multistart: &setup.multistart,
        icp: &setup.icp,
    };
    let one = Instance {
        model: mi,
        points,
        keypoints,
        view: None,
    };
    correction::correct(&CpuBackend, lib, &settings, &[one])
        .ok()
        .map(|c| c[0].pose)
}

fn run_view(
    lib: &ModelLibrary,
    mi: usize,
    view_index: usize,
    opts: &CorrectorExperiment,
    setup: &Setup,
) -> Vec<Record> {
    let model = &lib.models[mi];
    let base = SimulationParams::default();
    let seed = seed_of(opts.seed, model.id, view_index);
    let view = render_view(model, mi, &base, seed);
    let mut out = Vec::new();
    let mut push = |sweep, value, method, (adds, certified): (f32, bool)| {
        out.push(Record {
            sweep,
            model: model.id,
            view: view_index,
            value,
            method,
            adds,
            certified,
        })
    };
    for (k, &sigma) in opts.sigmas.iter().enumerate() {
        let sim = SimulationParams {
            sigma,
            outlier_rate: opts.sigma_sweep_outliers,
            ..base
        };
        let inst = corrupt_view(&view, model, &sim, seed ^ (k as u64 + 1) << 48);
        let pts = &inst.observation.points;
        let runs = [
            (NAIVE, Method::Naive, &setup.robust),
            (NAIVE_ICP, Method::Icp, &setup.robust),
            (ROBUST, Method::Robust, &setup.robust),
            (ROBUST_TUNED, Method::Robust, &setup.robust_tuned),
            (MULTISTART, Method::Multistart, &setup.robust),
        ];
        for (name, method, params) in runs {
            if let Some(pose) = corrected(lib, mi, setup, method, params, pts, &inst.keypoints) {
                push(
                    SIGMA_SWEEP,
                    sigma,
                    name,
                    score(model, &inst, &pose, &setup.cert),
                );
            }
        }
    }
    for (k, &rate) in opts.outlier_rates.iter().enumerate() {
        let sim = SimulationParams {
            sigma: opts.outlier_sigma,
            outlier_rate: rate,
            ..base
        };
        let inst = corrupt_view(&view, model, &sim, seed ^ (k as u64 + 101) << 48);
        let pts = &inst.observation.points;
        let runs = [
            (NAIVE, Method::Naive, &setup.robust),
            (NON_ROBUST, Method::Nonrobust, &setup.non_robust),
            (ROBUST, Method::Robust, &setup.robust),
        ];
        for (name, method, params) in runs {
            if let Some(pose) = corrected(lib, mi, setup, method, params, pts, &inst.keypoints) {
                push(
                    OUTLIER_SWEEP,
                    rate,
                    name,
                    score(model, &inst, &pose, &setup.cert),
                );
            }
        }
    }
    out
}

fn aggregate(records: &[Record]) -> Vec<Aggregate> {
    let mut keys: Vec<(&'static str, f32, &'static str)> = Vec::new();
    for r in records {
        if !keys
            .iter()
            .any(|k| k.0 == r.sweep && k.1 == r.value && k.2 == r.method)
        {
            keys.push((r.sweep, r.value, r.method));
        }
    }
    keys.iter()
        .map(|&(sweep, value, method)| {
            let sel: Vec<&Record> = records
                .iter()
                .filter(|r| r.sweep == sweep && r.value == value && r.method == method)
                .collect();
            let adds: Vec<f32> = sel.iter().map(|r| r.adds).collect();
            let cert: Vec<f32> = sel.iter().filter(|r| r.certified).map(|r| r.adds).collect();
            let (adds_mean, adds_std) = mean_std(&adds);
            Aggregate {
                sweep,
                value,
                method,
                n: sel.len(),
                adds_mean,
                adds_std,
                certified_fraction: cert.len() as f32 / sel.len().max(1) as f32,
                adds_certified_mean: mean_std(&cert).0,
            }
        })
        .collect()
}

fn write_csv(path: &Path, header: &str, rows: impl Iterator<Item = String>) -> Result<()> {
    let mut s = String::from(header);
    s.push('\n');
    for r in rows {
        s.push_str(&r);
        s.push('\n');
    }
    crate::io::write_atomic(path, s.as_bytes())
}

fn series(
    aggs: &[Aggregate],
    sweep: &str,
    method: &str,
    f: impl Fn(&Aggregate) -> (f32, Option<f32>),
) -> Vec<(f32, f32, Option<f32>)> {
    aggs.iter()
        .filter(|a| a.sweep == sweep && a.method == method)
        .map(|a| {
            let (y, e) = f(a);
            (a.value, y, e)
        })
        .collect()
}

/// Runs the experiment and writes its outputs into `opts.out`.
pub fn run_corrector_experiment(opts: &CorrectorExperiment) -> Result<ExperimentSummary> {
    let start = Instant::now();
    if opts.instances == 0 {
        return Err(Error::invalid("--instances", "value", "must be at least 1"));
    }
    let options = CadModelOptions {
        grid_radius: opts.c_bar.max(crate::model::cad::DEFAULT_GRID_RADIUS),
        ..Default::default()
    };
    let lib = load_models_dir(&opts.models, &options)?;
    let robust = CorrectorParams {
        c_bar: opts.c_bar,
        ..Default::default()
    };
    robust.validate("--c-bar")?;
    let setup = Setup {
        robust,
        multistart: MultistartParams::default(),
        robust_tuned: CorrectorParams {
            tolerance: 0.0,
            momentum: 0.9,
            max_iterations: 300,
            ..robust
        },
        non_robust: CorrectorParams {
            c_bar: opts.c_bar,
            ..CorrectorParams::non_robust()
        },
        icp: IcpParams {
            max_correspondence: opts.c_bar,
            ..Default::default()
        },
        cert: CertificateParams::default(),
    };
    let jobs: Vec<(usize, usize)> = (0..lib.models.len())
        .flat_map(|m| (0..opts.instances).map(move |v| (m, v)))
        .collect();
    let bar = ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} views, {elapsed} (eta {eta})")
            .expect("valid template"),
    );
    bar.set_message("corrector experiment");
    let mut records: Vec<Record> = jobs
        .par_iter()
        .flat_map_iter(|&(m, v)| {
            let r = run_view(&lib, m, v, opts, &setup);
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    records.sort_by(|a, b| (a.sweep, a.model, a.view).cmp(&(b.sweep, b.model, b.view)));
    let aggregates = aggregate(&records);

    let out = &opts.out;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    write_csv(
        &out.join("instances.csv"),
        "sweep,obj_id,view,value,method,adds_over_d,certified",
        records.iter().map(|r| {
            format!(
                "{},{},{},{},{},{:.6},{}",
                r.sweep, r.model, r.view, r.value, r.method, r.adds, r.certified as u8
            )
        }),
    )?;
    for (sweep, file) in [
        (SIGMA_SWEEP, "sigma_sweep.csv"),
        (OUTLIER_SWEEP, "outlier_sweep.csv"),
    ] {
        write_csv(
            &out.join(file),
            "value,method,n,adds_over_d_mean,adds_over_d_std,certified_fraction,adds_over_d_certified_mean",
            aggregates.iter().filter(|a| a.sweep == sweep).map(|a| {
                format!(
                    "{},{},{},{:.6},{:.6},{:.4},{:.6}",
                    a.value, a.method, a.n, a.adds_mean, a.adds_std, a.certified_fraction, a.adds_certified_mean
                )
            }),
        )?;
    }
    let mean_err = |a: &Aggregate| (a.adds_mean, Some(a.adds_std));
    let mut adds_series: Vec<Series> = [NAIVE, NAIVE_ICP, ROBUST, ROBUST_TUNED, MULTISTART]
        .iter()
        .map(|m| Series {
            name: m.to_string(),
            points: series(&aggregates, SIGMA_SWEEP, m, mean_err),
            dashed: false,
        })
        .collect();
    adds_series.push(Series {
        name: "robust, certified only".into(),
        points: series(&aggregates, SIGMA_SWEEP, ROBUST, |a| {
            (a.adds_certified_mean, None)
        }),
        dashed: true,
    });
    line_plot(
        &out.join("sigma_adds.svg"),
        "(a) ADD-S vs keypoint noise",
        "σ",
        "ADD-S / D",
        &adds_series,
    )?;
    let cert_series: Vec<Series> = [NAIVE, NAIVE_ICP, ROBUST, ROBUST_TUNED, MULTISTART]
        .iter()
        .map(|m| Series {
            name: m.to_string(),
            points: series(&aggregates, SIGMA_SWEEP, m, |a| {
                (a.certified_fraction, None)
            }),
            dashed: false,
        })
        .collect();
    line_plot(
        &out.join("sigma_certified.svg"),
        "(b) fraction observably correct",
        "σ",
        "fraction certified",
        &cert_series,
    )?;
    let outlier_series: Vec<Series> = [NAIVE, NON_ROBUST, ROBUST]
        .iter()
        .map(|m| Series {
            name: if *m == NAIVE {
                "no corrector".into()
            } else {
                m.to_string()
            },
            points: series(&aggregates, OUTLIER_SWEEP, m, mean_err),
            dashed: false,
        })
        .collect();
    line_plot(
        &out.join("outliers_adds.svg"),
        "(c) ADD-S vs outlier rate (σ = 0.4)",
        "outlier rate",
        "ADD-S / D",
        &outlier_series,
    )?;

    let overlays = write_overlays(&lib.models, opts, &setup)?;
    let seconds = start.elapsed().as_secs_f32();
    let summary = ExperimentSummary {
        records,
        aggregates,
        overlays,
        seconds,
    };
    crate::io::write_atomic(
        &out.join("summary.md"),
        summary_markdown(&summary, opts).as_bytes(),
    )?;
    Ok(summary)
}

fn write_overlays(
    models: &[CadModel],
    opts: &CorrectorExperiment,
    setup: &Setup,
) -> Result<Vec<PathBuf>> {
    let Some(&sigma) = opts
        .sigmas
        .iter()
        .min_by(|a, b| (*a - 0.6).abs().total_cmp(&(*b - 0.6).abs()))
    else {
        return Ok(Vec::new());
    };
    let mut paths = Vec::new();
    for (mi, model) in models.iter().enumerate() {
        for v in 0..opts.overlays.min(opts.instances) {
            let seed = seed_of(opts.seed, model.id, v);
            let sim = SimulationParams {
                sigma,
                outlier_rate: 0.2,
                ..Default::default()
            };
            let view = render_view(model, mi, &sim, seed);
            let inst = corrupt_view(&view, model, &sim, seed ^ 0xABCD << 40);
            let naive = naive_pose(model, &inst.keypoints);
            let after = correct(
                model,
                &inst.observation.points,
                &inst.keypoints,
                &setup.robust,
            )?
            .pose;
            let depth = render_depth(model, &inst.truth, &inst.observation.camera);
            let path = opts.out.join(format!(
                "overlay_obj{:06}_view{v}_sigma{sigma}.png",
                model.id
            ));
            write_overlay(
                &path,
                &Overlay {
                    camera: &inst.observation.camera,
                    depth: Some(&depth),
                    mask: &inst.observation.mask,
                    points: &inst.observation.points,
                    model,
                    before: &naive,
                    after: &after,
                    inlier_radius_mm: setup.cert.eps_3d * model.diameter,
                },
            )?;
            paths.push(path);
        }
    }
    Ok(paths)
}

fn summary_markdown(s: &ExperimentSummary, opts: &CorrectorExperiment) -> String {
    let mut md = String::new();
    let models = s
        .records
        .iter()
        .map(|r| r.model)
        .collect::<std::collections::BTreeSet<_>>();
    let _ = writeln!(
        md,
        "# Corrector experiment\n\n{} models × {} views per setting, c̄ = ICP distance = {}·D, {:.0}% outliers in the σ sweep, σ = {} in the outlier sweep, seed {}; {:.0} s.\n",
        models.len(),
        opts.instances,
        opts.c_bar,
        100.0 * opts.sigma_sweep_outliers,
        opts.outlier_sigma,
        opts.seed,
        s.seconds
    );
    let _ = writeln!(md, "## (a)/(b) keypoint noise σ (f = 0.8)\n");
    let _ = writeln!(
        md,
        "| σ | method | ADD-S/D mean ± std | certified | ADD-S/D of certified |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    for a in s.aggregates.iter().filter(|a| a.sweep == SIGMA_SWEEP) {
        let _ = writeln!(
            md,
            "| {} | {} | {:.4} ± {:.4} | {:.1}% | {} |",
            a.value,
            a.method,
            a.adds_mean,
            a.adds_std,
            100.0 * a.certified_fraction,
            if a.adds_certified_mean.is_nan() {
                "–".into()
            } else {
                format!("{:.4}", a.adds_certified_mean)
            }
        );
    }
    let _ = writeln!(md, "\n## (c) outlier rate (σ = {})\n", opts.outlier_sigma);
    let _ = writeln!(md, "| outlier rate | method | ADD-S/D mean ± std |");
    let _ = writeln!(md, "|---|---|---|");
    for a in s.aggregates.iter().filter(|a| a.sweep == OUTLIER_SWEEP) {
        let name = if a.method == NAIVE {
            "no corrector"
        } else {
            a.method
        };
        let _ = writeln!(
            md,
            "| {} | {} | {:.4} ± {:.4} |",
            a.value, name, a.adds_mean, a.adds_std
        );
    }
    let _ = writeln!(
        md,
        "\nPlots: `sigma_adds.svg`, `sigma_certified.svg`, `outliers_adds.svg`. Overlays:"
    );
    for p in &s.overlays {
        let _ = writeln!(
            md,
            "- `{}`",
            p.file_name()
                .map(|n| n.to_string_lossy())
                .unwrap_or_default()
        );
    }
    md
}
