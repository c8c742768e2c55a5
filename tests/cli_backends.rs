//! `correct` and `certify` with `--backend gpu` write the same files as with `--backend cpu`:
//! identical certificate decisions, rows and skip reasons; poses, fractions and ratios within
//! the corrector's parity tolerances. Without an adapter the GPU run must fail with one clear
//! line (and, under CERTIPOSE_REQUIRE_GPU=1, the test fails instead of skipping).

mod cli;
mod gpu_support;

use std::path::Path;

use cli::{certipose, s, synth, TempDir};
use serde_json::Value;

fn lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn f(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or(f64::NAN)
}

fn floats(v: &Value, key: &str) -> Vec<f64> {
    v[key]
        .as_array()
        .map(|a| a.iter().map(|x| x.as_f64().unwrap()).collect())
        .unwrap_or_default()
}

/// Runs `args` + `--backend <b> --out dir/<b>` for both backends; `None` when there is no GPU.
fn both(dir: &Path, args: &[&str]) -> Option<(std::path::PathBuf, std::path::PathBuf)> {
    let mut outs = Vec::new();
    for b in ["cpu", "gpu"] {
        let out = dir.join(b);
        let mut a = args.to_vec();
        a.extend_from_slice(&["--backend", b, "--quiet", "--out", s(&out)]);
        let run = certipose(&a);
        let stderr = String::from_utf8_lossy(&run.stderr).to_string();
        if !run.status.success() {
            assert_eq!(b, "gpu", "the CPU run failed: {stderr}");
            let lines: Vec<&str> = stderr.lines().filter(|l| !l.starts_with("note:")).collect();
            assert!(
                lines.len() == 1
                    && lines[0].starts_with("error: ")
                    && lines[0].contains("--backend cpu"),
                "{stderr}"
            );
            if std::env::var("CERTIPOSE_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("CERTIPOSE_REQUIRE_GPU=1 but the GPU run failed: {stderr}");
            }
            eprintln!("skipping the GPU comparison: {}", lines[0]);
            assert!(!out.exists(), "a failed run left {}", out.display());
            return None;
        }
        outs.push(out);
    }
    Some((outs.remove(0), outs.remove(0)))
}

fn compare_certificates(cpu: &Path, gpu: &Path, corrected: bool) -> usize {
    let (c, g) = (
        lines(&cpu.join("certificates.jsonl")),
        lines(&gpu.join("certificates.jsonl")),
    );
    assert_eq!(c.len(), g.len());
    let mut processed = 0;
    for (a, b) in c.iter().zip(&g) {
        for key in [
            "scene_id",
            "im_id",
            "obj_id",
            "estimator",
            "row",
            "skipped",
            "oc",
            "oc3d",
            "oc2d",
            "points",
            "mask_pixels",
        ] {
            assert_eq!(a[key], b[key], "{key}: cpu {a} vs gpu {b}");
        }
        if !a["skipped"].is_null() {
            continue;
        }
        processed += 1;
        assert!(
            (f(a, "frac3d") - f(b, "frac3d")).abs() <= 2e-3,
            "frac3d: {a} vs {b}"
        );
        assert!(
            (f(a, "ratio2d") - f(b, "ratio2d")).abs() <= 2e-3,
            "ratio2d: {a} vs {b}"
        );
        if corrected {
            assert!(
                (a["iterations"].as_i64().unwrap() - b["iterations"].as_i64().unwrap()).abs() <= 1,
                "iterations: {a} vs {b}"
            );
            let (oa, ob) = (f(a, "objective"), f(b, "objective"));
            assert!(
                (oa - ob).abs() <= 1e-3 * oa.abs().max(1e-3),
                "objective: {a} vs {b}"
            );
        }
        assert_eq!(floats(a, "R").len(), 9, "{a}");
        assert_eq!(floats(a, "t").len(), 3, "{a}");
        for (x, y) in floats(a, "R").iter().zip(floats(b, "R")) {
            assert!((x - y).abs() <= 2e-3, "R: {a} vs {b}");
        }
        for (x, y) in floats(a, "t").iter().zip(floats(b, "t")) {
            assert!((x - y).abs() <= 0.5, "t (mm): {a} vs {b}");
        }
    }
    processed
}

fn correct_and_certify_write_the_same_files_on_both_backends() {
    let dir = TempDir::new("backends");
    let ds = synth(
        dir.path(),
        &[
            "--scenes", "1", "--images", "2", "--width", "160", "--height", "120", "--focal", "150",
        ],
    );
    let p = ds.join("predictions");
    let kp = p.join("kp_s0.30.csv");
    let kpj = p.join("kp_s0.30.keypoints.json");
    let pose = p.join("pose_s0.30.csv");
    let correct_args = [
        "correct",
        "--dataset",
        s(&ds),
        "--masks",
        "mask_detected",
        "--predictions",
        s(&kp),
        "--keypoints",
        s(&kpj),
        "--predictions",
        s(&pose),
        "--method",
        "robust",
    ];
    let Some((cpu, gpu)) = both(&dir.path().join("correct"), &correct_args) else {
        return;
    };
    let processed = compare_certificates(&cpu, &gpu, true);
    assert!(processed >= 8, "only {processed} estimates processed");
    for file in ["corrected_0.csv", "corrected_1.csv", "ensemble.csv"] {
        let (c, g) = (
            std::fs::read_to_string(cpu.join(file)).unwrap(),
            std::fs::read_to_string(gpu.join(file)).unwrap(),
        );
        assert_eq!(c.lines().count(), g.lines().count(), "{file}");
        for (a, b) in c.lines().zip(g.lines()).skip(1) {
            let (a, b): (Vec<&str>, Vec<&str>) = (a.split(',').collect(), b.split(',').collect());
            assert_eq!(a[..4], b[..4], "{file}: row keys");
        }
    }
    let certify_args = [
        "certify",
        "--dataset",
        s(&ds),
        "--masks",
        "mask_detected",
        "--predictions",
        s(&pose),
    ];
    let (cpu, gpu) =
        both(&dir.path().join("certify"), &certify_args).expect("the GPU ran for correct");
    assert!(compare_certificates(&cpu, &gpu, false) >= 4);
}

/// `--method multistart` with its depth check (and the cascade) on both backends: the same
/// instances processed, and poses and decisions that agree on nearly all of them (a start can
/// win on one backend and lose on the other when objectives differ in the last bits).
fn multistart_with_its_depth_check_agrees_on_both_backends() {
    let dir = TempDir::new("backends_ms");
    let ds = synth(
        dir.path(),
        &[
            "--scenes", "1", "--images", "3", "--width", "160", "--height", "120", "--focal",
            "150", "--sigmas", "0.8",
        ],
    );
    let p = ds.join("predictions");
    let (kp, kpj) = (p.join("kp_s0.80.csv"), p.join("kp_s0.80.keypoints.json"));
    let args = [
        "correct",
        "--dataset",
        s(&ds),
        "--masks",
        "mask_detected",
        "--predictions",
        s(&kp),
        "--keypoints",
        s(&kpj),
        "--method",
        "multistart",
        "--certificate",
        "depth",
    ];
    let Some((cpu, gpu)) = both(&dir.path().join("correct"), &args) else {
        return;
    };
    let (c, g) = (
        lines(&cpu.join("certificates.jsonl")),
        lines(&gpu.join("certificates.jsonl")),
    );
    assert_eq!(c.len(), g.len());
    let (mut processed, mut agree) = (0, 0);
    for (a, b) in c.iter().zip(&g) {
        assert_eq!(a["skipped"], b["skipped"]);
        if !a["skipped"].is_null() {
            continue;
        }
        processed += 1;
        let close = floats(a, "R")
            .iter()
            .zip(floats(b, "R"))
            .all(|(x, y)| (x - y).abs() <= 2e-3)
            && floats(a, "t")
                .iter()
                .zip(floats(b, "t"))
                .all(|(x, y)| (x - y).abs() <= 0.5);
        agree += (close && a["oc"] == b["oc"]) as usize;
    }
    assert!(processed >= 8, "only {processed} estimates processed");
    assert!(agree * 10 >= processed * 9, "{agree} of {processed} agree");
}

gpu_test_main!(gpu: [
    correct_and_certify_write_the_same_files_on_both_backends,
    multistart_with_its_depth_check_agrees_on_both_backends,
]);
