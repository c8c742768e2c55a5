//! `certipose render` draws overlay PNGs of a `correct` run's estimates, named by row and
//! certificate, and reports a bad row with a one-line error.

mod cli;

use cli::{certipose, certipose_ok, s, tiny_dataset, TempDir};

#[test]
fn render_writes_overlays_of_corrected_estimates() {
    let dir = TempDir::new("render");
    let ds = tiny_dataset(dir.path());
    let out = dir.path().join("out");
    let kp = ds.join("predictions/kp_s0.30.csv");
    certipose_ok(&[
        "correct",
        "--dataset",
        s(&ds),
        "--predictions",
        s(&kp),
        "--keypoints",
        s(&ds.join("predictions/kp_s0.30.keypoints.json")),
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        s(&out),
    ]);
    let pics = dir.path().join("pics");
    let certs = out.join("certificates.jsonl");
    let printed = certipose_ok(&[
        "render",
        "--dataset",
        s(&ds),
        "--predictions",
        s(&kp),
        "--certificates",
        s(&certs),
        "--out",
        s(&pics),
    ]);
    let written: Vec<_> = std::fs::read_dir(&pics)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(!written.is_empty());
    assert_eq!(printed.lines().count(), written.len());
    for p in &written {
        let img = image::open(p).unwrap().to_rgb8();
        let (w, h) = img.dimensions();
        assert!(w >= 64 && h >= 48);
        // Both silhouette outlines are drawn: red (before) and cyan (after) pixels exist.
        let has = |c: [u8; 3]| img.pixels().any(|px| px.0 == c);
        assert!(has([230, 40, 40]) && has([40, 220, 255]), "{}", p.display());
    }
    let bad = certipose(&[
        "render",
        "--dataset",
        s(&ds),
        "--predictions",
        s(&kp),
        "--certificates",
        s(&certs),
        "--rows",
        "999",
        "--out",
        s(&pics),
    ]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("certificates.jsonl") && err.contains("rows"),
        "{err}"
    );
}
