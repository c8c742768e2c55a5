//! The depth certificate's `auto` noise through the command line: on `synth` sensors whose
//! noise is known (structured light σ = a·z², the time-of-flight-like sensor whose noise also
//! grows with the incidence angle), `certipose noise` recovers σ_z(z), and `certify
//! --certificate depth` with default parameters passes the ground-truth poses where a flat
//! tolerance (the noise set to 0 in `--config`, which wins over `auto`) does not; images too
//! small for an estimate fall back to ε·D and say so.

mod cli;

use std::path::{Path, PathBuf};

use cli::{certipose_ok, s, synth, TempDir};
use serde_json::Value;

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The ground-truth poses of `ds/test` as a BOP results CSV.
fn gt_csv(ds: &Path) -> PathBuf {
    let mut rows = vec!["scene_id,im_id,obj_id,score,R,t,time".to_string()];
    let mut scenes: Vec<PathBuf> = std::fs::read_dir(ds.join("test"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    scenes.sort();
    for dir in scenes {
        let scene: u32 = dir.file_name().unwrap().to_str().unwrap().parse().unwrap();
        let gt = read_json(&dir.join("scene_gt.json"));
        let mut ims: Vec<(u32, &Vec<Value>)> = gt
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, v)| (k.parse().unwrap(), v.as_array().unwrap()))
            .collect();
        ims.sort_by_key(|(k, _)| *k);
        for (im, insts) in ims {
            for g in insts {
                let join = |k: &str| {
                    g[k].as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().unwrap().to_string())
                        .collect::<Vec<_>>()
                        .join(" ")
                };
                rows.push(format!(
                    "{scene},{im},{},1,{},{},-1",
                    g["obj_id"],
                    join("cam_R_m2c"),
                    join("cam_t_m2c")
                ));
            }
        }
    }
    let path = ds.join("gt.csv");
    std::fs::write(&path, rows.join("\n") + "\n").unwrap();
    path
}

/// `(certified, estimates, summary)` of the depth certificate of the ground truth.
fn certify_gt(ds: &Path, out: &Path, masks: &str, config: Option<&Path>) -> (usize, usize, Value) {
    let csv = gt_csv(ds);
    let mut args = vec![
        "certify",
        "--dataset",
        s(ds),
        "--masks",
        masks,
        "--predictions",
        s(&csv),
        "--certificate",
        "depth",
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        s(out),
    ];
    if let Some(c) = config {
        args.extend_from_slice(&["--config", s(c)]);
    }
    certipose_ok(&args);
    let recs: Vec<Value> = std::fs::read_to_string(out.join("certificates.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let certified = recs.iter().filter(|r| r["oc"] == true).count();
    (certified, recs.len(), read_json(&out.join("summary.json")))
}

fn dataset(dir: &Path, extra: &[&str]) -> PathBuf {
    let mut args = vec![
        "--scenes",
        "2",
        "--images",
        "2",
        "--width",
        "320",
        "--height",
        "240",
        "--focal",
        "300",
        "--detector",
        "leaky",
        "--seed",
        "5",
    ];
    args.extend_from_slice(extra);
    synth(dir, &args)
}

#[test]
fn structured_light_noise_is_recovered_and_certifies_the_truth() {
    let dir = TempDir::new("noise_sl");
    let a = 1.2e-5f64;
    let ds = dataset(
        dir.path(),
        &["--sensor", "structured-light", "--depth-noise-a", "1.2e-5"],
    );
    let json = dir.path().join("noise.json");
    certipose_ok(&["noise", "--dataset", s(&ds), "--json", s(&json)]);
    let report = read_json(&json);
    assert_eq!(report["source"], "auto", "{report}");
    let m = &report["model"];
    let sigma = |z: f64| {
        m["c"].as_f64().unwrap() + m["b"].as_f64().unwrap() * z + m["a"].as_f64().unwrap() * z * z
    };
    let bins = report["estimate"]["bins"].as_array().unwrap();
    assert!(bins.len() >= 3, "{report}");
    for b in bins {
        let z = b["z_mm"].as_f64().unwrap();
        let truth = a * z * z;
        assert!(
            (sigma(z) / truth - 1.0).abs() < 0.25,
            "σ({z}) = {} against {truth}",
            sigma(z)
        );
    }
    for masks in ["mask_visib", "mask_detected"] {
        let (auto, n, summary) =
            certify_gt(&ds, &dir.path().join(format!("auto_{masks}")), masks, None);
        assert_eq!(summary["depth_noise"]["source"], "auto");
        assert!(
            auto * 10 >= n * 9,
            "{masks}: {auto}/{n} ground-truth poses certified"
        );
        // An explicit noise in --config wins over `auto`: with none, far views fail.
        let flat = dir.path().join("flat.json");
        std::fs::write(
            &flat,
            r#"{"default": {"certificate": {"depth_noise_a": 0}}}"#,
        )
        .unwrap();
        let (fixed, _, summary) = certify_gt(
            &ds,
            &dir.path().join(format!("flat_{masks}")),
            masks,
            Some(&flat),
        );
        assert!(summary["depth_noise"].is_null(), "{summary}");
        assert!(
            fixed * 2 < auto,
            "{masks}: flat tolerance {fixed}/{n}, auto {auto}/{n}"
        );
    }
}

#[test]
fn incidence_dependent_noise_still_certifies_the_truth() {
    let dir = TempDir::new("noise_tof");
    let ds = dataset(dir.path(), &["--sensor", "tof"]);
    for masks in ["mask_visib", "mask_detected"] {
        let (auto, n, summary) =
            certify_gt(&ds, &dir.path().join(format!("auto_{masks}")), masks, None);
        let model = &summary["depth_noise"]["model"];
        // Head-on 0.5 + 3e-6·z² mm, more at grazing angles: the estimate lies above it.
        let sigma_800 = model["c"].as_f64().unwrap()
            + model["b"].as_f64().unwrap() * 800.0
            + model["a"].as_f64().unwrap() * 640000.0;
        assert!(
            (2.42..6.0).contains(&sigma_800),
            "σ(800) = {sigma_800}: {summary}"
        );
        assert!(auto * 10 >= n * 9, "{masks}: {auto}/{n} certified");
    }
}

#[test]
fn too_little_depth_falls_back_to_the_flat_tolerance_and_says_why() {
    let dir = TempDir::new("noise_small");
    let ds = synth(
        dir.path(),
        &[
            "--scenes", "1", "--images", "1", "--width", "48", "--height", "36", "--focal", "45",
        ],
    );
    let (_, _, summary) = certify_gt(&ds, &dir.path().join("out"), "mask_visib", None);
    let noise = &summary["depth_noise"];
    assert_eq!(noise["source"], "fallback", "{summary}");
    assert!(
        noise["reason"].as_str().unwrap().contains("patches"),
        "{noise}"
    );
    assert_eq!(noise["model"]["a"], 0.0);
    let out = certipose_ok(&["noise", "--dataset", s(&ds)]);
    assert!(
        out.contains("no estimate") && out.contains("--config"),
        "{out}"
    );
}
