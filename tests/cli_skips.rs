//! Per-estimate skips and run options of `certipose correct`, through the command line: a
//! mirrored rotation, a wrong keypoint count, an object missing from its image and a mask with
//! no depth under it are each skipped with their reason (keeping the input pose in
//! corrected_<k>.csv) while the other estimates are processed; `--max-points` caps the points;
//! a dataset stored at another `depth_scale` (same millimetres) gives the same certificates;
//! `--config` sets corrector and certificate parameters per object, and a misspelt key is a
//! one-line error naming the file.

mod cli;

use std::path::{Path, PathBuf};

use certipose::bop::{read_depth, read_mask, write_depth};
use cli::{certipose_ok, s, synth, TempDir};
use serde_json::Value;

fn dataset(dir: &Path) -> PathBuf {
    synth(
        dir,
        &[
            "--scenes", "1", "--images", "2", "--width", "160", "--height", "120", "--focal", "150",
        ],
    )
}

fn correct(
    ds: &Path,
    csv: &Path,
    keypoints: Option<&Path>,
    out: &Path,
    extra: &[&str],
) -> Vec<Value> {
    let mut args = vec!["correct", "--dataset", s(ds), "--predictions", s(csv)];
    if let Some(k) = keypoints {
        args.extend_from_slice(&["--keypoints", s(k)]);
    }
    args.extend_from_slice(&["--backend", "cpu", "--quiet", "--out", s(out)]);
    args.extend_from_slice(extra);
    certipose_ok(&args);
    std::fs::read_to_string(out.join("certificates.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The CSV's lines with line `row + 1` (after the header) replaced by `edit(fields)`.
fn edit_row(csv: &Path, row: usize, edit: impl Fn(&mut Vec<String>)) -> String {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut f: Vec<String> = lines[row + 1].split(',').map(String::from).collect();
    edit(&mut f);
    lines[row + 1] = f.join(",");
    lines.join("\n") + "\n"
}

fn skipped(records: &[Value]) -> Vec<(u64, String)> {
    records
        .iter()
        .filter(|r| !r["skipped"].is_null())
        .map(|r| {
            (
                r["row"].as_u64().unwrap(),
                r["skipped"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

#[test]
fn bad_estimates_are_skipped_with_their_reason_and_keep_their_pose() {
    let dir = TempDir::new("skips");
    let ds = dataset(dir.path());
    let p = ds.join("predictions");
    let pose_csv = p.join("pose_s0.30.csv");
    // Row 0: a mirrored rotation (−R: orthonormal, det −1).
    let text = std::fs::read_to_string(&pose_csv).unwrap();
    let rows = text.lines().count() - 1;
    assert!(rows >= 6);
    let mirrored = edit_row(&pose_csv, 0, |f| {
        f[4] = f[4]
            .split(' ')
            .map(|x| format!("{}", -x.parse::<f64>().unwrap()))
            .collect::<Vec<_>>()
            .join(" ");
    });
    let csv = dir.path().join("mirrored.csv");
    std::fs::write(&csv, &mirrored).unwrap();
    let recs = correct(&ds, &csv, None, &dir.path().join("m"), &[]);
    let sk = skipped(&recs);
    assert_eq!(sk.len(), 1, "{sk:?}");
    assert_eq!(sk[0].0, 0);
    assert!(sk[0].1.contains("det < 0"), "{}", sk[0].1);
    let out = std::fs::read_to_string(dir.path().join("m/corrected_0.csv")).unwrap();
    assert_eq!(
        out.lines().nth(1).unwrap().split(',').nth(4),
        mirrored.lines().nth(1).unwrap().split(',').nth(4),
        "the skipped row keeps its input rotation"
    );
    assert!(recs.iter().filter(|r| r["skipped"].is_null()).count() == rows - 1);

    // An object of the library that the image does not show (a dataset of 2 of the 4 models).
    let two = TempDir::new("skips-two");
    let ds2 = synth(
        two.path(),
        &[
            "--scenes",
            "1",
            "--images",
            "1",
            "--objects",
            "2",
            "--width",
            "160",
            "--height",
            "120",
            "--focal",
            "150",
        ],
    );
    let csv2 = ds2.join("predictions/pose_s0.30.csv");
    let moved = edit_row(&csv2, 0, |f| f[2] = "3".into());
    let csv = two.path().join("absent.csv");
    std::fs::write(&csv, moved).unwrap();
    let sk = skipped(&correct(&ds2, &csv, None, &two.path().join("a"), &[]));
    assert_eq!(sk.len(), 1, "{sk:?}");
    assert!(sk[0].1.contains("no instance of obj_id 3"), "{}", sk[0].1);

    // A keypoint entry with one keypoint too few.
    let kp_csv = p.join("kp_s0.30.csv");
    let kp_json = p.join("kp_s0.30.keypoints.json");
    let mut entries: Value =
        serde_json::from_str(&std::fs::read_to_string(&kp_json).unwrap()).unwrap();
    entries[1]["keypoints"].as_array_mut().unwrap().pop();
    let short = dir.path().join("short.keypoints.json");
    std::fs::write(&short, entries.to_string()).unwrap();
    let sk = skipped(&correct(
        &ds,
        &kp_csv,
        Some(&short),
        &dir.path().join("k"),
        &[],
    ));
    assert_eq!(sk.len(), 1, "{sk:?}");
    assert_eq!(sk[0].0, 1);
    assert!(sk[0].1.contains("keypoints"), "{}", sk[0].1);

    // No depth under one instance's mask: zero the depth there.
    let depth_path = ds.join("test/000001/depth/000000.png");
    let mut depth = read_depth(&depth_path).unwrap();
    let gt: Value = serde_json::from_str(
        &std::fs::read_to_string(ds.join("test/000001/scene_gt.json")).unwrap(),
    )
    .unwrap();
    let gt0 = gt["0"].as_array().unwrap();
    let obj0: u64 = text
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(2)
        .unwrap()
        .parse()
        .unwrap();
    let g = gt0
        .iter()
        .position(|i| i["obj_id"].as_u64() == Some(obj0))
        .unwrap();
    let mask = read_mask(
        &ds.join(format!("test/000001/mask_visib/000000_{g:06}.png")),
        depth.width,
        depth.height,
    )
    .unwrap();
    for (u, v) in mask.pixels() {
        depth.values[(v * depth.width + u) as usize] = 0;
    }
    write_depth(&depth_path, &depth).unwrap();
    let recs = correct(
        &ds,
        &pose_csv,
        None,
        &dir.path().join("d"),
        &["--masks", "mask_visib"],
    );
    let sk = skipped(&recs);
    assert!(
        sk.iter().any(|(r, why)| *r == 0 && why.contains("depth")),
        "{sk:?}"
    );
}

#[test]
fn max_points_caps_the_cloud_and_depth_scale_is_applied() {
    let dir = TempDir::new("options");
    let ds = dataset(dir.path());
    let csv = ds.join("predictions/pose_s0.30.csv");
    let all = correct(&ds, &csv, None, &dir.path().join("all"), &[]);
    let capped = correct(
        &ds,
        &csv,
        None,
        &dir.path().join("capped"),
        &["--max-points", "50"],
    );
    let mut fewer = 0;
    for (a, c) in all.iter().zip(&capped) {
        let (na, nc) = (a["points"].as_u64().unwrap(), c["points"].as_u64().unwrap());
        assert_eq!(nc, na.min(50), "{a} vs {c}");
        fewer += (na > 50) as usize;
    }
    assert!(fewer >= 4);

    // The same millimetres stored at depth_scale 0.2 instead of 0.1: values halved (rounded to
    // even values first so nothing is lost), scene_camera.json says 0.2.
    let scene = ds.join("test/000001");
    for im in ["000000", "000001"] {
        let path = scene.join(format!("depth/{im}.png"));
        let mut d = read_depth(&path).unwrap();
        d.values.iter_mut().for_each(|v| *v &= !1);
        write_depth(&path, &d).unwrap();
    }
    let even = correct(&ds, &csv, None, &dir.path().join("even"), &[]);
    for im in ["000000", "000001"] {
        let path = scene.join(format!("depth/{im}.png"));
        let mut d = read_depth(&path).unwrap();
        d.values.iter_mut().for_each(|v| *v /= 2);
        write_depth(&path, &d).unwrap();
    }
    let cam_path = scene.join("scene_camera.json");
    let mut cam: Value =
        serde_json::from_str(&std::fs::read_to_string(&cam_path).unwrap()).unwrap();
    for (_, c) in cam.as_object_mut().unwrap() {
        c["depth_scale"] = Value::from(0.2);
    }
    std::fs::write(&cam_path, cam.to_string()).unwrap();
    let scaled = correct(&ds, &csv, None, &dir.path().join("scaled"), &[]);
    for (a, b) in even.iter().zip(&scaled) {
        for key in ["points", "oc", "oc3d", "oc2d", "skipped"] {
            assert_eq!(a[key], b[key], "{key}: {a} vs {b}");
        }
        let (fa, fb) = (
            a["frac3d"].as_f64().unwrap_or(0.0),
            b["frac3d"].as_f64().unwrap_or(0.0),
        );
        assert!((fa - fb).abs() < 1e-4, "{a} vs {b}");
    }
    // And a wrong depth_scale is not silently accepted: at 0.1 the halved depths put the
    // cloud at half the distance, and the certificates change.
    for (_, c) in cam.as_object_mut().unwrap() {
        c["depth_scale"] = Value::from(0.1);
    }
    std::fs::write(&cam_path, cam.to_string()).unwrap();
    let wrong = correct(&ds, &csv, None, &dir.path().join("wrong"), &[]);
    let changed = even
        .iter()
        .zip(&wrong)
        .filter(|(a, b)| a["frac3d"] != b["frac3d"])
        .count();
    assert!(
        changed >= even.len() / 2,
        "{changed} of {} changed",
        even.len()
    );
}

#[test]
fn config_sets_parameters_per_object() {
    let dir = TempDir::new("config");
    let ds = dataset(dir.path());
    let csv = ds.join("predictions/pose_s0.30.csv");
    let config = dir.path().join("params.json");
    // Object 2's corrector frozen, everything else at its defaults; object 3's certificate
    // impossible to pass.
    std::fs::write(
        &config,
        r#"{"default": {"corrector": {"max_iterations": 100}},
            "objects": {"2": {"corrector": {"max_iterations": 0}}, "3": {"certificate": {"p_3d": 1.0, "tau_2d": 1.0}}}}"#,
    )
    .unwrap();
    let recs = correct(
        &ds,
        &csv,
        None,
        &dir.path().join("c"),
        &["--config", s(&config)],
    );
    let (mut frozen, mut moved) = (0, 0);
    for r in recs.iter().filter(|r| r["skipped"].is_null()) {
        let it = r["iterations"].as_u64().unwrap();
        match r["obj_id"].as_u64().unwrap() {
            2 => {
                assert_eq!(it, 0, "{r}");
                frozen += 1;
            }
            3 => assert_eq!(r["oc"], false, "{r}"),
            _ => moved += (it > 0) as usize,
        }
    }
    assert!(frozen >= 2 && moved >= 2, "{frozen} frozen, {moved} moved");
    std::fs::write(
        &config,
        r#"{"default": {"corrector": {"max_iterationz": 0}}}"#,
    )
    .unwrap();
    let out = cli::certipose(&[
        "correct",
        "--dataset",
        s(&ds),
        "--predictions",
        s(&csv),
        "--config",
        s(&config),
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        s(&dir.path().join("bad")),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert!(
        lines.len() == 1 && lines[0].contains("params.json") && lines[0].contains("max_iterationz"),
        "{stderr}"
    );
    assert!(!dir.path().join("bad").exists());
}
