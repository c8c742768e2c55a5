//! BOP19 errors and average recalls against values bop_toolkit itself computed
//! (`tests/bop19/make_expected.py`: bop_toolkit_lib's `pose_error`, `pose_matching` and `score`,
//! with Open3D's ray caster behind VSD). The dataset is remade by `certipose synth` with the
//! script's arguments; the estimates (`results.csv`, 1,452 rows; 571 evaluated, in
//! 1,024 pairs with a ground truth) and the targets are the script's files.
//!
//! Bounds: MSSD and MSPD per estimate to 1e-4 relative (both sides compute in f64; certipose
//! reads f32 poses, bop_toolkit the same text as f64); VSD per estimate and τ within 0.005
//! (the two renderers may disagree on pixels a triangle edge passes through: measured 0.0010
//! at most, on 5 of 1,024 pairs); AR_VSD within 0.01, AR_MSSD and AR_MSPD within 0.002.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use certipose::backend::CpuBackend;
use certipose::bop::read_results;
use certipose::evaluation::{evaluate_bop19, Bop19Options};
use certipose::model::{load_models_dir, CadModelOptions};
use serde_json::Value;

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bop19")
}

/// `certipose synth --out dir ARGS`.
fn synth(dir: &Path, args: &[String]) {
    let status = Command::new(env!("CARGO_BIN_EXE_certipose"))
        .args(["synth", "--out"])
        .arg(dir)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
}

/// BOP19 of the results file `results` against `dataset` (its models), on the CPU.
fn bop19(
    dataset: &Path,
    results: &Path,
    opts: &Bop19Options,
) -> certipose::evaluation::Bop19Report {
    let models = dataset.join("models");
    let library = load_models_dir(&models, &CadModelOptions::default()).unwrap();
    let rows = read_results(results).unwrap();
    evaluate_bop19(
        dataset,
        "test",
        &models,
        results,
        &rows,
        &library,
        &CpuBackend,
        opts,
    )
    .unwrap()
}

#[test]
fn bop19_errors_and_recalls_equal_bop_toolkits() {
    let dir = data_dir();
    let expected: Value =
        serde_json::from_slice(&std::fs::read(dir.join("expected.json")).unwrap()).unwrap();
    let tmp = std::env::temp_dir().join(format!("certipose_bop19_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let synth_args: Vec<String> = expected["synth"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    synth(&tmp, &synth_args);
    let opts = Bop19Options {
        targets: Some(dir.join("test_targets_bop19.json")),
        ..Default::default()
    };
    let report = bop19(&tmp, &dir.join("results.csv"), &opts);
    std::fs::remove_dir_all(&tmp).unwrap();

    assert_eq!(
        report.estimates as u64,
        expected["estimates_evaluated"].as_u64().unwrap()
    );
    let exp_errors = expected["errors"].as_array().unwrap();
    assert_eq!(report.errors.len(), exp_errors.len());
    let mine: std::collections::HashMap<(usize, usize), _> = report
        .errors
        .iter()
        .map(|e| ((e.row, e.gt_id), e))
        .collect();
    let (mut worst_ms, mut worst_mp, mut worst_vsd) = (0.0f64, 0.0f64, 0.0f64);
    let mut symmetric_near = 0;
    for e in exp_errors {
        let e = e.as_array().unwrap();
        let key = (
            e[0].as_u64().unwrap() as usize,
            e[1].as_u64().unwrap() as usize,
        );
        let m = mine
            .get(&key)
            .unwrap_or_else(|| panic!("row {} gt {} not evaluated", key.0, key.1));
        match e[2].as_f64() {
            None => assert!(
                m.mssd.is_infinite(),
                "row {}: MSSD {} where bop_toolkit has ∞",
                key.0,
                m.mssd
            ),
            Some(ms) => {
                worst_ms = worst_ms.max((m.mssd - ms).abs() / ms.max(1e-9));
                // A can turned about its axis (or a box by 180°) is correct under its symmetry.
                if m.obj_id <= 2 && ms < 5.0 {
                    symmetric_near += 1;
                }
            }
        }
        let mp = e[3].as_f64().unwrap();
        worst_mp = worst_mp.max((m.mspd - mp).abs() / mp.max(1e-9));
        for (t, v) in e[4..].iter().enumerate() {
            worst_vsd = worst_vsd.max((m.vsd[t] - v.as_f64().unwrap()).abs());
        }
    }
    assert!(worst_ms <= 1e-4, "MSSD off by {worst_ms:e} relative");
    assert!(worst_mp <= 1e-4, "MSPD off by {worst_mp:e} relative");
    assert!(worst_vsd <= 0.005, "VSD off by {worst_vsd}");
    assert!(
        symmetric_near > 50,
        "only {symmetric_near} near-symmetric estimates with a small MSSD"
    );

    let check = |got: &certipose::evaluation::bop19::Recalls, exp: &Value, what: &str| {
        for (key, tol, value) in [
            ("ar_vsd", 0.01, got.ar_vsd),
            ("ar_mssd", 0.002, got.ar_mssd),
            ("ar_mspd", 0.002, got.ar_mspd),
            ("ar", 0.005, got.ar),
        ] {
            let want = exp[key].as_f64().unwrap();
            assert!(
                (value - want).abs() <= tol,
                "{what} {key}: {value} vs bop_toolkit {want}"
            );
        }
    };
    check(&report.overall, &expected["overall"], "overall");
    for (obj, exp) in expected["per_object"].as_object().unwrap() {
        check(&report.per_object[obj], exp, &format!("object {obj}"));
    }
}

#[test]
fn without_a_targets_file_every_visible_instance_is_a_target() {
    // The bundled synth set has no test_targets_bop19.json: targets come from scene_gt.json and
    // scene_gt_info.json. Ground-truth poses as estimates recall every valid target under every
    // threshold but VSD's smallest τ at most.
    let tmp = std::env::temp_dir().join(format!("certipose_bop19_gt_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    synth(
        &tmp,
        &["--scenes".into(), "1".into(), "--images".into(), "3".into()],
    );
    let mut text = String::from("scene_id,im_id,obj_id,score,R,t,time\n");
    let gt: Value =
        serde_json::from_slice(&std::fs::read(tmp.join("test/000001/scene_gt.json")).unwrap())
            .unwrap();
    let info: Value =
        serde_json::from_slice(&std::fs::read(tmp.join("test/000001/scene_gt_info.json")).unwrap())
            .unwrap();
    let mut visible = 0;
    for (im, list) in gt.as_object().unwrap() {
        for (g, inst) in list.as_array().unwrap().iter().enumerate() {
            let nums = |k: &str| {
                inst[k]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.to_string())
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            text += &format!(
                "1,{im},{},1,{},{},-1\n",
                inst["obj_id"],
                nums("cam_R_m2c"),
                nums("cam_t_m2c")
            );
            if info[im][g]["visib_fract"].as_f64().unwrap() >= 0.1 {
                visible += 1;
            }
        }
    }
    let results = tmp.join("gt.csv");
    std::fs::write(&results, text).unwrap();
    let report = bop19(&tmp, &results, &Bop19Options::default());
    std::fs::remove_dir_all(&tmp).unwrap();
    assert_eq!(report.overall.targets, visible);
    assert!(report.targets_source.contains("scene_gt.json"));
    // Means of ten recalls of 1 each (summed in f64).
    assert!(
        (report.overall.ar_mssd - 1.0).abs() < 1e-12,
        "{}",
        report.overall.ar_mssd
    );
    assert!(
        (report.overall.ar_mspd - 1.0).abs() < 1e-12,
        "{}",
        report.overall.ar_mspd
    );
    assert!(report.overall.ar_vsd > 0.9, "{}", report.overall.ar_vsd);
}
