//! `--detections` (COCO RLE detector output) as the mask source of `correct`, `certify` and
//! `render`: `synth` writes its detector masks both as PNGs (mask_detected/) and as
//! detections_<split>.json; the two give byte-identical outputs, in both RLE forms, with
//! `scene_gt.json` removed for the detections runs (it is not read). `--det-score-min` drops
//! detections with a skip reason naming it; a broken detections file is a one-line error
//! naming the entry, with no output files.

mod cli;

use std::path::{Path, PathBuf};

use certipose::bop::{read_detections, write_detections, Detection, RleForm};
use cli::{certipose, certipose_ok, s, synth, TempDir};

fn dataset(dir: &Path) -> PathBuf {
    synth(
        dir,
        &[
            "--scenes", "2", "--images", "2", "--width", "160", "--height", "120", "--focal", "150",
        ],
    )
}

fn run(cmd: &str, ds: &Path, masks: &[&str], out: &Path, extra: &[&str]) -> String {
    let pred = ds.join("predictions");
    let kp_csv = pred.join("kp_s0.30.csv");
    let kp_json = pred.join("kp_s0.30.keypoints.json");
    let pose_csv = pred.join("pose_s0.30.csv");
    let mut args = vec![cmd, "--dataset", s(ds), "--predictions", s(&kp_csv)];
    if cmd == "correct" {
        args.extend_from_slice(&["--keypoints", s(&kp_json)]);
    }
    args.extend_from_slice(&["--predictions", s(&pose_csv)]);
    args.extend_from_slice(masks);
    args.extend_from_slice(&["--backend", "cpu", "--quiet", "--out", s(out)]);
    args.extend_from_slice(extra);
    certipose_ok(&args);
    std::fs::read_to_string(out.join("certificates.jsonl")).unwrap()
}

/// Moves every scene_gt.json away (restored by the returned guard's drop).
struct HiddenGt(Vec<PathBuf>);

impl HiddenGt {
    fn new(ds: &Path) -> Self {
        let mut moved = Vec::new();
        for e in std::fs::read_dir(ds.join("test")).unwrap() {
            let p = e.unwrap().path().join("scene_gt.json");
            if p.exists() {
                std::fs::rename(&p, p.with_extension("hidden")).unwrap();
                moved.push(p);
            }
        }
        assert!(!moved.is_empty());
        HiddenGt(moved)
    }
}

impl Drop for HiddenGt {
    fn drop(&mut self) {
        for p in &self.0 {
            let _ = std::fs::rename(p.with_extension("hidden"), p);
        }
    }
}

#[test]
fn detections_give_the_same_outputs_as_the_png_masks() {
    let dir = TempDir::new("detections-same");
    let ds = dataset(dir.path());
    let det = ds.join("detections_test.json");
    let png = dir.path().join("png");
    let png_cert = dir.path().join("png_cert");
    let from_png = run("correct", &ds, &["--masks", "mask_detected"], &png, &[]);
    let certify_png = run(
        "certify",
        &ds,
        &["--masks", "mask_detected"],
        &png_cert,
        &[],
    );
    assert!(from_png.lines().count() > 10);
    assert!(from_png.contains("\"oc\":true") && from_png.contains("\"oc\":false"));

    // The same masks written with uncompressed counts.
    let list = dir.path().join("detections_list.json");
    let set = read_detections(&det).unwrap();
    let all: Vec<Detection> = set.images.values().flatten().cloned().collect();
    write_detections(&list, &all, RleForm::Uncompressed).unwrap();
    assert!(std::fs::read_to_string(&list)
        .unwrap()
        .contains("\"counts\":["));
    assert!(std::fs::read_to_string(&det)
        .unwrap()
        .contains("\"counts\":\""));

    let _hidden = HiddenGt::new(&ds);
    for (name, file) in [("compressed", &det), ("list", &list)] {
        let out = dir.path().join(name);
        let got = run("correct", &ds, &["--detections", s(file)], &out, &[]);
        assert_eq!(got, from_png, "{name}: certificates.jsonl differs");
        for f in ["corrected_0.csv", "corrected_1.csv", "ensemble.csv"] {
            assert_eq!(
                std::fs::read(out.join(f)).unwrap(),
                std::fs::read(png.join(f)).unwrap(),
                "{name}: {f}"
            );
        }
        let out = dir.path().join(format!("{name}_cert"));
        let got = run("certify", &ds, &["--detections", s(file)], &out, &[]);
        assert_eq!(got, certify_png, "{name}: certify differs");
    }

    // render reads the same source.
    let renders = dir.path().join("renders");
    let stdout = certipose_ok(&[
        "render",
        "--dataset",
        s(&ds),
        "--detections",
        s(&det),
        "--predictions",
        s(&ds.join("predictions/kp_s0.30.csv")),
        "--certificates",
        s(&dir.path().join("compressed/certificates.jsonl")),
        "--first",
        "2",
        "--out",
        s(&renders),
    ]);
    assert_eq!(stdout.lines().count(), 2, "{stdout}");
    assert_eq!(std::fs::read_dir(&renders).unwrap().count(), 2);
}

#[test]
fn det_score_min_drops_detections_with_a_reason() {
    let dir = TempDir::new("detections-score");
    let ds = dataset(dir.path());
    let det = ds.join("detections_test.json");
    let set = read_detections(&det).unwrap();
    let scores: Vec<f32> = set.images.values().flatten().map(|d| d.score).collect();
    let min = 0.85;
    let dropped = scores.iter().filter(|&&x| x < min).count();
    assert!(dropped > 0 && dropped < scores.len(), "{scores:?}");
    let out = dir.path().join("out");
    let text = run(
        "correct",
        &ds,
        &["--detections", s(&det)],
        &out,
        &["--det-score-min", "0.85"],
    );
    let records: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // Every processed estimate was matched to a detection scoring ≥ min.
    for r in records.iter().filter(|r| r["skipped"].is_null()) {
        let key = (
            r["scene_id"].as_u64().unwrap() as u32,
            r["im_id"].as_u64().unwrap() as u32,
        );
        let g = r["gt_index"].as_u64().unwrap() as usize;
        assert!(set.images[&key][g].score >= min, "{r}");
    }
    let reasons: Vec<&str> = records
        .iter()
        .filter_map(|r| r["skipped"].as_str())
        .collect();
    assert!(!reasons.is_empty());
    for reason in reasons {
        assert!(
            reason.starts_with("no detection of obj_id")
                && reason.ends_with("with score ≥ 0.85 in this image"),
            "{reason}"
        );
    }
}

#[test]
fn broken_detections_are_one_line_errors_without_outputs() {
    let dir = TempDir::new("detections-bad");
    let ds = dataset(dir.path());
    let pred = ds.join("predictions/kp_s0.30.csv");
    let text = std::fs::read_to_string(ds.join("detections_test.json")).unwrap();
    let cases = [
        (
            // A run list that overflows the image it claims.
            text.replacen(
                "\"counts\":\"",
                "\"counts\":[4294967295,4294967295],\"x\":\"",
                1,
            ),
            "[0].segmentation.counts: counts sum to 8589934590 but the image has 19200 pixels",
        ),
        (
            text.replacen("\"size\":[120,160]", "\"size\":[100000,100000]", 1),
            "[0].segmentation.counts: counts sum to 19200 but the image has 10000000000 pixels",
        ),
        (
            text.replacen("\"category_id\":", "\"category\":", 1),
            "detections: missing field `category_id`",
        ),
        ("{}".to_string(), "detections: invalid type: map"),
    ];
    for (i, (content, expected)) in cases.iter().enumerate() {
        let file = dir.path().join(format!("bad{i}.json"));
        std::fs::write(&file, content).unwrap();
        let out = dir.path().join(format!("out{i}"));
        let o = certipose(&[
            "correct",
            "--dataset",
            s(&ds),
            "--detections",
            s(&file),
            "--predictions",
            s(&pred),
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            s(&out),
        ]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "case {i}");
        assert_eq!(stderr.trim().lines().count(), 1, "case {i}: {stderr}");
        assert!(
            stderr.contains(s(&file)) && stderr.contains(expected),
            "case {i}: {stderr}"
        );
        assert!(!out.exists(), "case {i}: outputs written");
    }
    // Detections of the wrong image size are caught when their image is loaded.
    let small = dir.path().join("small.json");
    let set = read_detections(&ds.join("detections_test.json")).unwrap();
    let mut all: Vec<Detection> = set.images.values().flatten().cloned().collect();
    all[0].mask = certipose::bop::rle::Rle {
        height: 10,
        width: 10,
        counts: vec![100],
    };
    write_detections(&small, &all, RleForm::Compressed).unwrap();
    let o = certipose(&[
        "correct",
        "--dataset",
        s(&ds),
        "--detections",
        s(&small),
        "--predictions",
        s(&pred),
        "--quiet",
        "--backend",
        "cpu",
        "--out",
        s(&dir.path().join("small_out")),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("detection 0: segmentation: size is [10, 10] (height, width) but the depth image is 160×120"),
        "{stderr}"
    );
    // --masks and --detections exclude each other.
    let o = certipose(&[
        "correct",
        "--dataset",
        s(&ds),
        "--masks",
        "mask",
        "--detections",
        s(&small),
        "--predictions",
        s(&pred),
        "--out",
        s(&dir.path().join("x")),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot be used with"));
}
