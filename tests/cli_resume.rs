//! `--resume`: a run killed between batches, continued, writes outputs byte-identical to an
//! uninterrupted run's, also when the kill left a torn line; a journal of other options is
//! refused; and while the journal is there, `eval` and `merge` refuse the folder instead of
//! reading outputs that are not the run's.

mod cli;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use cli::{certipose, s, synth, TempDir};

const JOURNAL: &str = "certificates.jsonl.partial";

/// The files of a `correct` output folder that must not depend on interruption (everything but
/// summary.json, whose timings and paths differ; its counts are compared apart).
fn outputs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().unwrap() != "summary.json" {
                let name = p.strip_prefix(dir).unwrap().display().to_string();
                files.push((name, std::fs::read(&p).unwrap()));
            }
        }
    }
    files.sort();
    files
}

fn counts(dir: &Path) -> serde_json::Value {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    let keep = [
        "estimates",
        "skipped",
        "certified",
        "ensemble",
        "ensemble_certified",
        "images",
    ];
    keep.iter().map(|k| (k.to_string(), v[k].clone())).collect()
}

/// Runs the binary with owned arguments.
fn run(args: &[String]) -> std::process::Output {
    certipose(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

fn batch_markers(journal: &Path) -> usize {
    std::fs::read_to_string(journal)
        .map(|t| t.lines().filter(|l| l.starts_with("{\"batch\"")).count())
        .unwrap_or(0)
}

#[test]
fn a_killed_run_resumes_to_the_uninterrupted_outputs() {
    let dir = TempDir::new("resume");
    let ds = synth(
        dir.path(),
        &[
            "--scenes",
            "2",
            "--images",
            "4",
            "--objects",
            "3",
            "--width",
            "160",
            "--height",
            "120",
            "--focal",
            "150",
        ],
    );
    let kp = ds.join("predictions/kp_s0.30.csv");
    let kp_json = ds.join("predictions/kp_s0.30.keypoints.json");
    let pose = ds.join("predictions/pose_s0.30.csv");
    let args = |out: &Path| -> Vec<String> {
        [
            "correct",
            "--dataset",
            s(&ds),
            "--predictions",
            s(&kp),
            "--predictions",
            s(&pose),
            "--keypoints",
            s(&kp_json),
            "--certificate",
            "depth",
            "--backend",
            "cpu",
            "--batch-images",
            "1",
            "--quiet",
            "--out",
            s(out),
        ]
        .map(String::from)
        .to_vec()
    };
    let full = dir.path().join("full");
    let a = args(&full);
    let res = run(&a);
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    assert!(
        !full.join(JOURNAL).exists(),
        "a finished run removes its journal"
    );

    // Killed after two of the eight batches (the hook pauses after each one).
    let killed = dir.path().join("killed");
    let a = args(&killed);
    let mut child = Command::new(env!("CARGO_BIN_EXE_certipose"))
        .args(&a)
        .env("CERTIPOSE_TEST_BATCH_PAUSE_MS", "400")
        .spawn()
        .unwrap();
    let journal = killed.join(JOURNAL);
    let start = Instant::now();
    while batch_markers(&journal) < 2 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it was killed"
        );
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no batch finished in 2 minutes"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let done = batch_markers(&journal);
    assert!((2..8).contains(&done), "{done} batches done when killed");
    assert!(!killed.join("certificates.jsonl").exists());
    assert!(!killed.join("ensemble.csv").exists());
    // A kill mid-write: a torn record after the last complete batch.
    let mut text = std::fs::read(&journal).unwrap();
    text.extend_from_slice(b"{\"scene_id\":1,\"im_id\":3,\"obj");
    std::fs::write(&journal, text).unwrap();

    // Nothing reads the folder as complete meanwhile.
    let res = certipose(&[
        "eval",
        "--dataset",
        s(&ds),
        "--results",
        s(&killed.join("corrected_0.csv")),
    ]);
    assert!(!res.status.success());
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(err.contains(JOURNAL) && err.contains("--resume"), "{err}");
    let res = certipose(&["merge", "--out", s(&dir.path().join("m")), s(&killed)]);
    assert!(!res.status.success());
    assert!(String::from_utf8_lossy(&res.stderr).contains(JOURNAL));

    // Another method is another run: its journal is not continued.
    let mut other = a.clone();
    other.extend(["--method", "naive", "--resume"].map(String::from));
    let res = run(&other);
    assert!(!res.status.success());
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(err.contains("another run"), "{err}");

    let mut resume = a.clone();
    resume.push("--resume".into());
    let res = run(&resume);
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let said = String::from_utf8_lossy(&res.stdout);
    assert!(
        said.contains(&format!("resumed: {done} of 8 images")),
        "{said}"
    );
    assert!(!journal.exists());
    let (want, got) = (outputs(&full), outputs(&killed));
    assert_eq!(
        want.iter().map(|f| &f.0).collect::<Vec<_>>(),
        got.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for ((name, w), (_, g)) in want.iter().zip(&got) {
        assert!(w == g, "{name} differs after resuming");
    }
    assert_eq!(counts(&full), counts(&killed));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(killed.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["resumed_images"], done);
}

#[test]
fn an_input_error_after_some_batches_keeps_them_for_resume() {
    let dir = TempDir::new("resume-error");
    let ds = synth(
        dir.path(),
        &[
            "--scenes",
            "2",
            "--images",
            "2",
            "--objects",
            "2",
            "--width",
            "128",
            "--height",
            "96",
            "--focal",
            "120",
        ],
    );
    let pose = ds.join("predictions/pose_s0.30.csv");
    let args = |out: &Path, extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = [
            "certify",
            "--dataset",
            s(&ds),
            "--predictions",
            s(&pose),
            "--backend",
            "cpu",
            "--batch-images",
            "1",
            "--quiet",
            "--out",
            s(out),
        ]
        .map(String::from)
        .to_vec();
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    let full = dir.path().join("full");
    assert!(run(&args(&full, &[])).status.success());

    // The last image (scene 2, image 1) cannot be read: three batches are done before it.
    let depth = ds.join("test/000002/depth/000001.png");
    let good = std::fs::read(&depth).unwrap();
    std::fs::write(&depth, b"not a png").unwrap();
    let out = dir.path().join("out");
    let res = run(&args(&out, &[]));
    assert_eq!(res.status.code(), Some(1));
    let err = String::from_utf8_lossy(&res.stderr);
    assert!(
        err.contains("000001.png") && err.contains("--resume"),
        "{err}"
    );
    assert_eq!(batch_markers(&out.join(JOURNAL)), 3);
    assert!(!out.join("certificates.jsonl").exists());

    std::fs::write(&depth, good).unwrap();
    let res = run(&args(&out, &["--resume"]));
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    assert!(String::from_utf8_lossy(&res.stdout).contains("resumed: 3 of 4 images"));
    assert_eq!(outputs(&full), outputs(&out));

    // An error before any batch is done leaves nothing behind.
    std::fs::write(ds.join("test/000001/depth/000000.png"), b"not a png").unwrap();
    let early = dir.path().join("early");
    assert_eq!(run(&args(&early, &[])).status.code(), Some(1));
    assert!(!early.join(JOURNAL).exists());
}
