//! `certipose demo`: synth → correct (every method) → certify → eval on the bundled models,
//! printed as one comparison table. Runs the GPU and the CPU backend where a GPU adapter
//! exists, the CPU alone (saying so) otherwise.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;

use certipose::backend::{Backend, BackendKind};
use certipose::bop::MaskSource;
use certipose::certificate::CertificateKind;
use certipose::corrector::Method;
use certipose::evaluation::{evaluate, EvalOptions, Metrics};
use certipose::pipeline::{run as run_pipeline, Mode, ParamsConfig, RunOptions, Silent};
use certipose::synth::{
    keypoint_estimator_stem, pose_estimator_stem, synthesize, SynthOptions, DETECTED_MASKS,
};
use certipose::Result;

use super::backend::make_backend;
use super::common::{bundled_models, load_library};

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Folder for the dataset and outputs (kept); default: a temporary folder, removed after.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Scenes to synthesize.
    #[arg(long, default_value_t = 4)]
    pub scenes: u32,
    /// Images per scene.
    #[arg(long, default_value_t = 4)]
    pub images: u32,
    /// Keypoint noise σ of the estimators (fraction of the diameter).
    #[arg(long, default_value_t = 0.6)]
    pub sigma: f32,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Mask folder to correct against: mask_detected (segmentation errors, outliers),
    /// mask_visib or mask.
    #[arg(long, default_value = DETECTED_MASKS)]
    pub masks: String,
}

fn pct(x: f32) -> String {
    format!("{:.1}", 100.0 * x)
}

fn opt_pct(x: Option<Option<f32>>) -> String {
    x.flatten().map(pct).unwrap_or_else(|| "-".into())
}

pub fn run(args: DemoArgs) -> Result<()> {
    let t0 = Instant::now();
    let (root, temporary) = match &args.out {
        Some(p) => (p.clone(), false),
        None => (
            std::env::temp_dir().join(format!("certipose-demo-{}", std::process::id())),
            true,
        ),
    };
    let result = demo(&args, &root);
    if temporary {
        let _ = std::fs::remove_dir_all(&root);
    }
    result?;
    say!("demo finished in {:.1} s", t0.elapsed().as_secs_f32());
    Ok(())
}

fn demo(args: &DemoArgs, root: &std::path::Path) -> Result<()> {
    let models_dir = bundled_models();
    let library = load_library(&models_dir)?;
    let dataset = root.join("dataset");
    let synth = SynthOptions {
        scenes: args.scenes,
        images: args.images,
        seed: args.seed,
        sigmas: vec![args.sigma],
        ..SynthOptions::default()
    };
    let t = Instant::now();
    let s = synthesize(&library, &models_dir, &dataset, &synth)?;
    say!(
        "synthesized {} images ({}×{}), {} instances, {} with predictions, σ = {} ({:.1} s): {}",
        s.images,
        synth.width,
        synth.height,
        s.instances,
        s.predicted,
        args.sigma,
        t.elapsed().as_secs_f32(),
        dataset.display()
    );
    let pred = dataset.join("predictions");
    let kp_csv = pred.join(format!("{}.csv", keypoint_estimator_stem(args.sigma)));
    let kp_json = pred.join(format!(
        "{}.keypoints.json",
        keypoint_estimator_stem(args.sigma)
    ));
    let pose_csv = pred.join(format!("{}.csv", pose_estimator_stem(args.sigma)));

    let mut backends: Vec<Box<dyn Backend>> = Vec::new();
    match make_backend(BackendKind::Gpu) {
        Ok(b) => backends.push(b),
        Err(e) => say!("{e}: comparing on the CPU only"),
    }
    backends.push(make_backend(BackendKind::Cpu)?);
    say!("CPU: {}", backends.last().expect("cpu").name());
    say!("masks: {}; estimators: keypoints (σ = {}) and biased pose-only; ADD-S of the keypoint estimator unless noted\n", args.masks, args.sigma);

    let eval = |results: PathBuf, certificates: Option<PathBuf>| -> Result<Metrics> {
        let opts = EvalOptions {
            dataset: dataset.clone(),
            split: synth.split.clone(),
            results,
            certificates,
            bop19: None,
        };
        Ok(evaluate(&opts, &library)?.overall)
    };
    say!(
        "{:<30} {:<4} {:>5} {:>11} {:>8} {:>10} {:>9} {:>9} {:>11} {:>7}",
        "method",
        "on",
        "n",
        "ADD-S<.05D",
        "AUC@.1D",
        "certified",
        "acc|cert",
        "cert|acc",
        "acc|uncert",
        "time s"
    );
    let line = |name: &str, on: &str, m: &Metrics, time: Option<f64>| {
        // Recall of the certificate: P(certified | accurate).
        let recall = match (m.certified_fraction, m.adds_acc_005d_certified) {
            (Some(c), Some(Some(p))) if m.adds_acc_005d > 0.0 => {
                Some(Some(c * p / m.adds_acc_005d))
            }
            (Some(_), Some(None)) if m.adds_acc_005d > 0.0 => Some(Some(0.0)),
            _ => None,
        };
        say!(
            "{:<30} {:<4} {:>5} {:>11} {:>8} {:>10} {:>9} {:>9} {:>11} {:>7}",
            name,
            on,
            m.n,
            pct(m.adds_acc_005d),
            pct(m.auc_01d),
            m.certified_fraction.map(pct).unwrap_or_else(|| "-".into()),
            opt_pct(m.adds_acc_005d_certified),
            opt_pct(recall),
            opt_pct(m.adds_acc_005d_uncertified),
            time.map(|t| format!("{t:.2}"))
                .unwrap_or_else(|| "-".into())
        );
    };
    for backend in &backends {
        let on = match backend.kind() {
            BackendKind::Gpu => "gpu",
            BackendKind::Cpu => "cpu",
        };
        let base = |mode: Mode, name: &str| RunOptions {
            dataset: dataset.clone(),
            split: synth.split.clone(),
            masks: MaskSource::Folder(args.masks.clone()),
            predictions: vec![kp_csv.clone(), pose_csv.clone()],
            keypoints: vec![Some(kp_json.clone()), None],
            mode,
            shard: None,
            config: ParamsConfig::default(),
            out: root.join(format!("{on}_{name}")),
            max_points: None,
            seed: 0,
            images_per_batch: 16,
            certificate: None,
            resume: false,
        };
        let raw = run_pipeline(
            &base(Mode::Certify, "raw"),
            &library,
            backend.as_ref(),
            &mut Silent,
        )?;
        let raw_out = root.join(format!("{on}_raw"));
        line(
            "raw keypoint estimator",
            on,
            &eval(kp_csv.clone(), Some(raw_out.join("certificates.jsonl")))?,
            Some(raw.compute_s),
        );
        line(
            "raw pose-only estimator",
            on,
            &eval(pose_csv.clone(), Some(raw_out.join("certificates.jsonl")))?,
            None,
        );
        for (method, name) in [
            (Method::Naive, "naive"),
            (Method::Icp, "naive + ICP"),
            (Method::Nonrobust, "non-robust corrector"),
            (Method::Robust, "robust corrector"),
            (Method::Multistart, "multistart corrector"),
        ] {
            if method == Method::Nonrobust
                && backend.kind() == BackendKind::Gpu
                && backend.is_software()
            {
                // Brute force on a software rasterizer takes ~40 s of the demo's minute.
                say!("{name:<30} {on:<4} skipped on a software adapter (brute-force NN; `certipose correct --method nonrobust --backend gpu` runs it)");
                continue;
            }
            let opts = base(Mode::Correct(method), Mode::Correct(method).name());
            let s = match run_pipeline(&opts, &library, backend.as_ref(), &mut Silent) {
                Ok(s) => s,
                // A software GPU (lavapipe) caps shader loops: the non-robust corrector's
                // brute-force NN does not fit. Say so and keep going; the CPU rows follow.
                Err(certipose::Error::Gpu(reason)) if backend.kind() == BackendKind::Gpu => {
                    let short = reason.split(". ").next().unwrap_or(&reason).to_string();
                    say!("{name:<30} {on:<4} not run on this adapter: {short}");
                    continue;
                }
                Err(e) => return Err(e),
            };
            let certs = Some(opts.out.join("certificates.jsonl"));
            line(
                name,
                on,
                &eval(opts.out.join("corrected_0.csv"), certs.clone())?,
                Some(s.compute_s),
            );
            if matches!(method, Method::Robust | Method::Multistart) {
                line(
                    if method == Method::Robust {
                        "robust, ensemble of 2"
                    } else {
                        "multistart, ensemble of 2"
                    },
                    on,
                    &eval(opts.out.join("ensemble.csv"), certs)?,
                    Some(s.compute_s),
                );
            }
            if method == Method::Multistart {
                // The same corrected poses under the depth certificate (beyond the paper).
                let mut depth = base(Mode::Certify, "multistart_depth");
                depth.predictions = vec![
                    opts.out.join("corrected_0.csv"),
                    opts.out.join("corrected_1.csv"),
                ];
                depth.certificate = Some(CertificateKind::Depth);
                let d = run_pipeline(&depth, &library, backend.as_ref(), &mut Silent)?;
                line(
                    "multistart, depth certificate",
                    on,
                    &eval(
                        opts.out.join("corrected_0.csv"),
                        Some(depth.out.join("certificates.jsonl")),
                    )?,
                    Some(d.compute_s),
                );
            }
        }
    }
    open3d_peer(&dataset, &kp_json, &args.masks, root);
    say!("\ntime: correction + certification of both estimators, file I/O excluded (raw and depth-certificate rows: certification only, shared by the two estimators; cert|acc: certified among the accurate; each ensemble shares its corrector's run; multistart is beyond the paper, docs/RESULTS.md); Naive and ICP run on the CPU in every row");
    Ok(())
}

/// The peer rows: `benches/icp_open3d.py` (Open3D's point-to-point `registration_icp` and
/// certipose's ICP, both from the Naive poses, on the keypoint estimator's estimates) where
/// `python3` can import `open3d` and `certipose`; one line saying how to get them otherwise.
fn open3d_peer(dataset: &Path, kp_json: &Path, masks: &str, root: &Path) {
    let script = bundled_models().join("../../benches/icp_open3d.py");
    let ready = std::process::Command::new("python3")
        .args(["-c", "import open3d, certipose"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !(ready && script.is_file()) {
        say!("\nOpen3D peer rows: `pip install open3d` (and the certipose package), then `python3 benches/icp_open3d.py DATASET --keypoints KP.json` (docs/RESULTS.md)");
        return;
    }
    let json = root.join("open3d_peer.json");
    let run = std::process::Command::new("python3")
        .arg(&script)
        .arg(dataset)
        .arg("--keypoints")
        .arg(kp_json)
        .args([
            "--masks",
            masks,
            "--fractions",
            "0.05",
            "--directions",
            "points",
            "--json",
        ])
        .arg(&json)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .output();
    let rows = run
        .ok()
        .filter(|o| o.status.success())
        .and_then(|_| std::fs::read(&json).ok())
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok());
    let Some(rows) = rows else {
        say!("\nOpen3D peer rows: benches/icp_open3d.py failed (run it by hand to see why)");
        return;
    };
    say!(
        "\npeer (benches/icp_open3d.py, {} instances with one estimate, from the Naive poses, CPU):",
        rows["estimates"]
    );
    for r in rows["rows"].as_array().into_iter().flatten() {
        say!(
            "{:<48} ADD-S<.05D {:>5} AUC@.1D {:>5} time {:>6.2} s",
            r["method"].as_str().unwrap_or("?"),
            pct(r["accuracy"].as_f64().unwrap_or(f64::NAN) as f32),
            pct(r["auc"].as_f64().unwrap_or(f64::NAN) as f32),
            r["seconds"].as_f64().unwrap_or(f64::NAN)
        );
    }
}
