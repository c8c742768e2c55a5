//! synth → correct → eval through the binary on a small dataset: the robust corrector must
//! beat the raw keypoint estimator on ADD-S accuracy, and certified estimates must be more
//! accurate than uncertified ones. Also: sharded runs merged equal one unsharded run, and
//! synth is deterministic.

mod cli;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use cli::{certipose_ok, s, synth, TempDir};

fn overall(json: &Path) -> serde_json::Value {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    v["overall"].clone()
}

fn eval(ds: &Path, results: &Path, certificates: Option<&Path>, json: &Path) -> serde_json::Value {
    let mut args = vec![
        "eval",
        "--dataset",
        s(ds),
        "--results",
        s(results),
        "--json",
        s(json),
    ];
    if let Some(c) = certificates {
        args.extend(["--certificates", s(c)]);
    }
    certipose_ok(&args);
    overall(json)
}

fn correct(ds: &Path, out: &Path, extra: &[&str]) {
    let kp = ds.join("predictions/kp_s0.80.csv");
    let pose = ds.join("predictions/pose_s0.80.csv");
    let kp_json = ds.join("predictions/kp_s0.80.keypoints.json");
    let mut args = vec![
        "correct",
        "--dataset",
        s(ds),
        "--masks",
        "mask_detected",
        "--predictions",
        s(&kp),
        "--predictions",
        s(&pose),
        "--keypoints",
        s(&kp_json),
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    certipose_ok(&args);
}

#[test]
fn robust_corrector_improves_accuracy_and_certificates_select_accurate_estimates() {
    let dir = TempDir::new("e2e");
    let ds = synth(
        dir.path(),
        &[
            "--scenes", "2", "--images", "4", "--sigmas", "0.8", "--seed", "3",
        ],
    );
    let out = dir.path().join("out");
    correct(&ds, &out, &[]);
    let certs = out.join("certificates.jsonl");
    let raw = eval(
        &ds,
        &ds.join("predictions/kp_s0.80.csv"),
        None,
        &dir.path().join("raw.json"),
    );
    let robust = eval(
        &ds,
        &out.join("corrected_0.csv"),
        Some(&certs),
        &dir.path().join("robust.json"),
    );
    let n = robust["n"].as_u64().unwrap();
    assert!(n >= 30, "{robust}");
    // The JSON shape of docs/ARCHITECTURE.md §11: overall and per object, the same keys.
    let full: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("robust.json")).unwrap())
            .unwrap();
    let per_object = full["per_object"].as_object().unwrap();
    assert_eq!(per_object.len(), 4, "{full}");
    for m in per_object.values().chain([&full["overall"]]) {
        for key in [
            "n",
            "adds_acc_005d",
            "auc_01d",
            "auc_100mm",
            "certified_fraction",
            "adds_acc_005d_certified",
        ] {
            assert!(m.get(key).is_some(), "{key} missing: {m}");
        }
    }
    let per_object_n: u64 = per_object.values().map(|m| m["n"].as_u64().unwrap()).sum();
    assert_eq!(per_object_n, n);
    assert_eq!(raw["n"], robust["n"]);
    let raw_acc = raw["adds_acc_005d"].as_f64().unwrap();
    let acc = robust["adds_acc_005d"].as_f64().unwrap();
    assert!(acc > raw_acc + 0.2, "robust {acc} vs raw {raw_acc}");
    assert!(robust["auc_01d"].as_f64().unwrap() > raw["auc_01d"].as_f64().unwrap());
    let certified = robust["certified_fraction"].as_f64().unwrap() * n as f64;
    assert!(certified >= 2.0, "{robust}");
    let acc_cert = robust["adds_acc_005d_certified"].as_f64().unwrap();
    let acc_uncert = robust["adds_acc_005d_uncertified"].as_f64().unwrap();
    assert!(
        acc_cert > acc_uncert,
        "certified {acc_cert} vs uncertified {acc_uncert}"
    );
    // The ensemble has one row per observation and is at least as accurate as estimator 0.
    let ens = eval(
        &ds,
        &out.join("ensemble.csv"),
        Some(&certs),
        &dir.path().join("ens.json"),
    );
    assert_eq!(ens["n"], robust["n"]);
    assert!(
        ens["adds_acc_005d"].as_f64().unwrap() >= acc - 1e-6,
        "{ens}"
    );
    // Every estimate of both estimators has a certificate record with the required keys.
    let text = std::fs::read_to_string(&certs).unwrap();
    let records: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len() as u64, 2 * n);
    for key in [
        "scene_id",
        "im_id",
        "obj_id",
        "estimator",
        "frac3d",
        "oc3d",
        "ratio2d",
        "oc2d",
        "oc",
        "objective",
        "iterations",
        "skipped",
    ] {
        assert!(records.iter().all(|r| r.get(key).is_some()), "{key}");
    }
}

fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn merged_shards_equal_an_unsharded_run() {
    let dir = TempDir::new("shards");
    let ds = synth(
        dir.path(),
        &[
            "--scenes", "2", "--images", "3", "--sigmas", "0.8", "--seed", "4",
        ],
    );
    let whole = dir.path().join("whole");
    correct(&ds, &whole, &[]);
    let mut shard_dirs = Vec::new();
    for i in 0..3 {
        let d = dir.path().join(format!("shard{i}"));
        correct(&ds, &d, &["--shard", &format!("{i}/3")]);
        shard_dirs.push(d);
    }
    let merged = dir.path().join("merged");
    let mut args = vec!["merge", "--out", s(&merged)];
    args.extend(shard_dirs.iter().map(|d| s(d)));
    certipose_ok(&args);
    let (a, b) = (files(&whole), files(&merged));
    for name in [
        "corrected_0.csv",
        "corrected_1.csv",
        "ensemble.csv",
        "certificates.jsonl",
    ] {
        let name = PathBuf::from(name);
        assert_eq!(
            String::from_utf8_lossy(&a[&name]),
            String::from_utf8_lossy(&b[&name]),
            "{}",
            name.display()
        );
    }
    // Overlapping shards are refused.
    let twice = certipose_ok_or_err(&[
        "merge",
        "--out",
        s(&dir.path().join("bad")),
        s(&shard_dirs[0]),
        s(&shard_dirs[0]),
    ]);
    assert!(twice.contains("two shards"), "{twice}");
}

fn certipose_ok_or_err(args: &[&str]) -> String {
    let out = cli::certipose(args);
    assert!(!out.status.success());
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn synth_is_deterministic() {
    let a = TempDir::new("det-a");
    let b = TempDir::new("det-b");
    let args = [
        "--scenes", "1", "--images", "2", "--width", "128", "--height", "96", "--focal", "120",
        "--seed", "7",
    ];
    let fa = files(&synth(a.path(), &args));
    let fb = files(&synth(b.path(), &args));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (k, v) in &fa {
        assert!(v == &fb[k], "{} differs", k.display());
    }
    let c = TempDir::new("det-c");
    let fc = files(&synth(
        c.path(),
        &[
            "--scenes", "1", "--images", "2", "--width", "128", "--height", "96", "--focal", "120",
            "--seed", "8",
        ],
    ));
    assert_ne!(
        fa[Path::new("predictions/kp_s0.30.csv")],
        fc[Path::new("predictions/kp_s0.30.csv")]
    );
}

/// Ground-truth poses written as a results file, rows in instance order.
fn ground_truth_csv(ds: &Path, out: &Path) -> Vec<(u32, u32, usize)> {
    let mut rows = vec!["scene_id,im_id,obj_id,score,R,t,time".to_string()];
    let mut keys = Vec::new();
    let mut scenes: Vec<PathBuf> = std::fs::read_dir(ds.join("test"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    scenes.sort();
    for sc in scenes {
        let scene_id: u32 = sc.file_name().unwrap().to_str().unwrap().parse().unwrap();
        let gt: BTreeMap<u32, Vec<serde_json::Value>> =
            serde_json::from_str(&std::fs::read_to_string(sc.join("scene_gt.json")).unwrap())
                .unwrap();
        for (im, list) in gt {
            for (g, e) in list.iter().enumerate() {
                let join = |v: &serde_json::Value| {
                    v.as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.to_string())
                        .collect::<Vec<_>>()
                        .join(" ")
                };
                rows.push(format!(
                    "{scene_id},{im},{},1,{},{},-1",
                    e["obj_id"],
                    join(&e["cam_R_m2c"]),
                    join(&e["cam_t_m2c"])
                ));
                keys.push((scene_id, im, g));
            }
        }
    }
    std::fs::write(out, rows.join("\n") + "\n").unwrap();
    keys
}

#[test]
fn ground_truth_poses_match_their_own_instances_and_cover_their_masks() {
    // Scenes 1 and 3 of seed 1 hold a duplicated object that occludes its twin, where the
    // projected translation alone swaps the two instances.
    let dir = TempDir::new("gt-match");
    let ds = synth(
        dir.path(),
        &["--scenes", "3", "--images", "4", "--seed", "1"],
    );
    let csv = dir.path().join("gt.csv");
    let keys = ground_truth_csv(&ds, &csv);
    let out = dir.path().join("out");
    certipose_ok(&[
        "certify",
        "--dataset",
        s(&ds),
        "--predictions",
        s(&csv),
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        s(&out),
    ]);
    let text = std::fs::read_to_string(out.join("certificates.jsonl")).unwrap();
    let records: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), keys.len());
    for (rec, (scene, im, g)) in records.iter().zip(&keys) {
        assert_eq!(
            (
                rec["scene_id"].as_u64().unwrap() as u32,
                rec["im_id"].as_u64().unwrap() as u32
            ),
            (*scene, *im)
        );
        if rec["skipped"].is_null() {
            assert_eq!(rec["gt_index"].as_u64().unwrap() as usize, *g, "{rec}");
            // A visible mask lies inside the full silhouette at the true pose.
            assert!(rec["ratio2d"].as_f64().unwrap() > 0.97, "{rec}");
        } else {
            // Only fully occluded instances are skipped (empty visible mask).
            assert!(
                rec["skipped"].as_str().unwrap().contains("is empty"),
                "{rec}"
            );
        }
    }
}
