//! Bad input at the command line (docs/ARCHITECTURE.md §11): each case exits non-zero with one line
//! `error: …` naming the file and the field and leaves no output file, or — for one bad
//! estimate — succeeds with a `skipped` record giving the reason. Never a panic.

mod cli;

use std::path::{Path, PathBuf};
use std::process::Output;

use cli::{certipose, s, tiny_dataset, TempDir};

fn kp_csv(ds: &Path) -> PathBuf {
    ds.join("predictions/kp_s0.30.csv")
}

fn kp_json(ds: &Path) -> PathBuf {
    ds.join("predictions/kp_s0.30.keypoints.json")
}

fn scene(ds: &Path) -> PathBuf {
    ds.join("test/000001")
}

/// `correct` on the tiny dataset with `predictions` into `dir/out`.
fn correct(dir: &Path, ds: &Path, predictions: &Path) -> Output {
    let out = dir.join("out");
    certipose(&[
        "correct",
        "--dataset",
        s(ds),
        "--predictions",
        s(predictions),
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        s(&out),
    ])
}

/// Asserts a one-line error containing every needle, exit code 1, and no output written.
fn assert_error(dir: &Path, out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.starts_with("note:")).collect();
    assert_eq!(lines.len(), 1, "expected one line: {stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    for n in needles {
        assert!(lines[0].contains(n), "{n:?} missing from: {}", lines[0]);
    }
    let outputs = dir.join("out");
    let written: Vec<_> = std::fs::read_dir(&outputs)
        .map(|d| d.flatten().collect())
        .unwrap_or_default();
    assert!(written.is_empty(), "output left behind: {written:?}");
}

/// Runs `correct` expecting success; returns the certificate record of estimate `row`.
fn skipped_reason(dir: &Path, ds: &Path, predictions: &Path, row: usize) -> String {
    let out = correct(dir, ds, predictions);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("out/certificates.jsonl")).unwrap();
    let records: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let rec = records
        .iter()
        .find(|r| r["row"] == row)
        .expect("record of the row");
    // The other estimates are still processed.
    assert!(records.iter().any(|r| r["skipped"].is_null()), "{text}");
    rec["skipped"]
        .as_str()
        .unwrap_or_else(|| panic!("row {row} not skipped: {rec}"))
        .to_string()
}

/// Rewrites data row `row` of a results CSV with `edit(columns)`.
fn edit_row(path: &Path, row: usize, edit: impl Fn(&mut Vec<String>)) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut cols: Vec<String> = lines[row + 1].split(',').map(String::from).collect();
    edit(&mut cols);
    lines[row + 1] = cols.join(",");
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

#[test]
fn unreadable_depth_png() {
    let dir = TempDir::new("unreadable-png");
    let ds = tiny_dataset(dir.path());
    std::fs::write(scene(&ds).join("depth/000000.png"), b"not a png at all").unwrap();
    let out = correct(dir.path(), &ds, &kp_csv(&ds));
    assert_error(
        dir.path(),
        &out,
        &["depth/000000.png", "png", "cannot decode"],
    );
}

#[test]
fn eight_bit_depth() {
    let dir = TempDir::new("8bit");
    let ds = tiny_dataset(dir.path());
    // A mask is an 8-bit PNG of the right size.
    std::fs::copy(
        scene(&ds).join("mask/000000_000000.png"),
        scene(&ds).join("depth/000000.png"),
    )
    .unwrap();
    let out = correct(dir.path(), &ds, &kp_csv(&ds));
    assert_error(
        dir.path(),
        &out,
        &["depth/000000.png", "bit depth", "16-bit"],
    );
}

#[test]
fn missing_cam_k() {
    let dir = TempDir::new("cam-k");
    let ds = tiny_dataset(dir.path());
    let path = scene(&ds).join("scene_camera.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    v["0"].as_object_mut().unwrap().remove("cam_K");
    std::fs::write(&path, v.to_string()).unwrap();
    let out = correct(dir.path(), &ds, &kp_csv(&ds));
    assert_error(
        dir.path(),
        &out,
        &["scene_camera.json", "0.cam_K", "missing"],
    );
}

#[test]
fn nan_rotation_skips_that_estimate() {
    let dir = TempDir::new("nan-r");
    let ds = tiny_dataset(dir.path());
    edit_row(&kp_csv(&ds), 0, |c| c[4] = "NaN 0 0 0 1 0 0 0 1".into());
    let reason = skipped_reason(dir.path(), &ds, &kp_csv(&ds), 0);
    assert!(
        reason.contains("kp_s0.30.csv: row 0: R") && reason.contains("NaN"),
        "{reason}"
    );
}

#[test]
fn non_orthonormal_rotation_skips_that_estimate() {
    let dir = TempDir::new("non-orthonormal");
    let ds = tiny_dataset(dir.path());
    edit_row(&kp_csv(&ds), 0, |c| c[4] = "2 0 0 0 1 0 0 0 1".into());
    let reason = skipped_reason(dir.path(), &ds, &kp_csv(&ds), 0);
    assert!(
        reason.contains("row 0: R") && reason.contains("not orthonormal"),
        "{reason}"
    );
}

#[test]
fn unknown_obj_id() {
    let dir = TempDir::new("obj-id");
    let ds = tiny_dataset(dir.path());
    edit_row(&kp_csv(&ds), 0, |c| c[2] = "99".into());
    let out = correct(dir.path(), &ds, &kp_csv(&ds));
    assert_error(
        dir.path(),
        &out,
        &["kp_s0.30.csv", "row 0: obj_id", "unknown obj_id 99"],
    );
}

#[test]
fn mask_size_differs_from_depth() {
    let dir = TempDir::new("mask-size");
    let ds = tiny_dataset(dir.path());
    image::GrayImage::new(10, 10)
        .save(scene(&ds).join("mask_visib/000000_000000.png"))
        .unwrap();
    let out = correct(dir.path(), &ds, &kp_csv(&ds));
    assert_error(
        dir.path(),
        &out,
        &["mask_visib/000000_000000.png", "size", "10×10"],
    );
}

#[test]
fn empty_mask_skips_that_estimate() {
    let dir = TempDir::new("empty-mask");
    let ds = tiny_dataset(dir.path());
    let mask = scene(&ds).join("mask_visib/000000_000000.png");
    let (w, h) = image::image_dimensions(&mask).unwrap();
    image::GrayImage::new(w, h).save(&mask).unwrap();
    // Row 0 is the instance with gt_index 0 (synth writes rows in instance order).
    let reason = skipped_reason(dir.path(), &ds, &kp_csv(&ds), 0);
    assert!(reason.contains("000000_000000.png is empty"), "{reason}");
}

#[test]
fn truncated_ply() {
    let dir = TempDir::new("ply");
    let ds = tiny_dataset(dir.path());
    let ply = ds.join("models/obj_000001.ply");
    let bytes = std::fs::read(&ply).unwrap();
    std::fs::write(&ply, &bytes[..bytes.len() / 2]).unwrap();
    let out = correct(dir.path(), &ds, &kp_csv(&ds));
    assert_error(dir.path(), &out, &["obj_000001.ply"]);
}

/// A PNG header (16-bit grayscale) claiming `width × height` pixels, with no pixel data.
fn png_header(width: u32, height: u32) -> Vec<u8> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Sixteen);
    drop(encoder.write_header().unwrap());
    out
}

#[test]
fn depth_png_claiming_100000_by_100000_pixels() {
    let dir = TempDir::new("huge-depth");
    let ds = tiny_dataset(dir.path());
    std::fs::write(
        scene(&ds).join("depth/000000.png"),
        png_header(100_000, 100_000),
    )
    .unwrap();
    let out = correct(dir.path(), &ds, &kp_csv(&ds));
    assert_error(
        dir.path(),
        &out,
        &["depth/000000.png", "size", "100000×100000 is more than the"],
    );
}

#[test]
fn mask_png_claiming_100000_by_100000_pixels() {
    let dir = TempDir::new("huge-mask");
    let ds = tiny_dataset(dir.path());
    std::fs::write(
        scene(&ds).join("mask_visib/000000_000000.png"),
        png_header(100_000, 100_000),
    )
    .unwrap();
    let out = correct(dir.path(), &ds, &kp_csv(&ds));
    assert_error(
        dir.path(),
        &out,
        &[
            "mask_visib/000000_000000.png",
            "size",
            "mask is 100000×100000",
        ],
    );
}

#[test]
fn ply_claiming_a_trillion_vertices() {
    let dir = TempDir::new("huge-ply");
    let ds = tiny_dataset(dir.path());
    std::fs::write(
        ds.join("models/obj_000001.ply"),
        "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\n\
         property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\n\
         end_header\n",
    )
    .unwrap();
    let out = correct(dir.path(), &ds, &kp_csv(&ds));
    assert_error(
        dir.path(),
        &out,
        &[
            "obj_000001.ply",
            "element vertex",
            "count 1000000000000 is more than the file can hold",
        ],
    );
}

#[test]
fn missing_predictions_file() {
    let dir = TempDir::new("missing");
    let ds = tiny_dataset(dir.path());
    let out = correct(dir.path(), &ds, &ds.join("predictions/nope.csv"));
    assert_error(dir.path(), &out, &["nope.csv", "No such file"]);
}

#[test]
fn missing_depth_file() {
    let dir = TempDir::new("missing-depth");
    let ds = tiny_dataset(dir.path());
    std::fs::remove_file(scene(&ds).join("depth/000000.png")).unwrap();
    let out = correct(dir.path(), &ds, &kp_csv(&ds));
    assert_error(dir.path(), &out, &["depth/000000.png", "No such file"]);
}

#[test]
fn directory_where_a_file_should_be() {
    let dir = TempDir::new("dir");
    let ds = tiny_dataset(dir.path());
    let out = correct(dir.path(), &ds, &ds.join("predictions"));
    assert_error(dir.path(), &out, &["predictions", "is a directory"]);
}

#[test]
fn keypoints_not_lining_up_with_rows() {
    let dir = TempDir::new("kp-rows");
    let ds = tiny_dataset(dir.path());
    let mut v: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(kp_json(&ds)).unwrap()).unwrap();
    v.pop();
    std::fs::write(kp_json(&ds), serde_json::to_string(&v).unwrap()).unwrap();
    let out = certipose(&[
        "correct",
        "--dataset",
        s(&ds),
        "--predictions",
        s(&kp_csv(&ds)),
        "--keypoints",
        s(&kp_json(&ds)),
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        s(&dir.path().join("out")),
    ]);
    assert_error(dir.path(), &out, &["kp_s0.30.keypoints.json", "entries"]);
}

#[test]
fn gpu_backend_unavailable_is_a_clear_error() {
    // No adapter is named like this, on any machine: `--backend gpu` must then fail with one
    // line that says so and points to the CPU, whether or not a GPU exists.
    let dir = TempDir::new("gpu");
    let ds = tiny_dataset(dir.path());
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_certipose"))
        .args([
            "correct",
            "--dataset",
            s(&ds),
            "--predictions",
            s(&kp_csv(&ds)),
            "--backend",
            "gpu",
            "--quiet",
            "--out",
            s(&dir.path().join("out")),
        ])
        .env("WGPU_ADAPTER_NAME", "certipose-no-such-adapter")
        .output()
        .expect("binary runs");
    assert_error(
        dir.path(),
        &out,
        &["GPU", "certipose-no-such-adapter", "--backend cpu"],
    );
}

#[test]
fn eval_with_bad_ground_truth_pose() {
    let dir = TempDir::new("eval-gt");
    let ds = tiny_dataset(dir.path());
    let path = scene(&ds).join("scene_gt.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    v["0"][0]["cam_R_m2c"] = serde_json::json!([1, 0, 0, 0, 1, 0, 0, 0, 5]);
    std::fs::write(&path, v.to_string()).unwrap();
    let out = certipose(&["eval", "--dataset", s(&ds), "--results", s(&kp_csv(&ds))]);
    assert_error(
        dir.path(),
        &out,
        &["scene_gt.json", "0[0]", "R", "not orthonormal"],
    );
}

#[test]
fn eval_bop19_with_bad_targets_or_symmetries() {
    let dir = TempDir::new("eval-bop19");
    let ds = tiny_dataset(dir.path());
    let targets = dir.path().join("targets.json");
    std::fs::write(&targets, r#"[{"scene_id": 1, "im_id": 0, "obj_id": 1}]"#).unwrap();
    let errors = dir.path().join("out").join("errors.jsonl");
    let results = kp_csv(&ds);
    let base = [
        "eval",
        "--dataset",
        s(&ds),
        "--results",
        s(&results),
        "--bop19",
    ];
    let mut args = base.to_vec();
    args.extend([
        "--backend",
        "cpu",
        "--targets",
        s(&targets),
        "--bop19-errors",
        s(&errors),
    ]);
    let out = certipose(&args);
    assert_error(dir.path(), &out, &["targets.json", "[0]", "inst_count"]);
    let info = ds.join("models").join("models_info.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&info).unwrap()).unwrap();
    v["1"]["symmetries_discrete"] = serde_json::json!([[1, 0, 0]]);
    std::fs::write(&info, v.to_string()).unwrap();
    let mut args = base.to_vec();
    args.extend(["--backend", "cpu", "--bop19-errors", s(&errors)]);
    let out = certipose(&args);
    assert_error(
        dir.path(),
        &out,
        &["models_info.json", "1.symmetries_discrete[0]"],
    );
    // --targets needs --bop19.
    let out = certipose(&[
        "eval",
        "--dataset",
        s(&ds),
        "--results",
        s(&kp_csv(&ds)),
        "--targets",
        s(&targets),
    ]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn synth_with_negative_depth_noise() {
    let dir = TempDir::new("synth-noise");
    let out = certipose(&[
        "synth",
        "--out",
        s(&dir.path().join("out")),
        "--sensor",
        "structured-light",
        "--depth-noise-a",
        "-1e-6",
    ]);
    assert_error(
        dir.path(),
        &out,
        &["synth", "depth_noise_a", "non-negative", "-0.000001"],
    );
}

#[test]
fn synth_with_unknown_sensor_or_detector() {
    for (option, value) in [("--sensor", "sonar"), ("--detector", "oracle")] {
        let dir = TempDir::new("synth-names");
        let out = certipose(&["synth", "--out", s(&dir.path().join("out")), option, value]);
        // clap's message: the bad value, the option and the possible values.
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && !stderr.contains("panicked"),
            "{stderr}"
        );
        let first = stderr.lines().next().unwrap_or_default();
        assert!(
            first.starts_with("error: invalid value")
                && first.contains(value)
                && first.contains(option),
            "{stderr}"
        );
        assert!(stderr.contains("possible values"), "{stderr}");
        assert!(!dir.path().join("out").exists());
    }
}
