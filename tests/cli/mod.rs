//! Helpers for the tests that run the `certipose` binary on tiny synthetic datasets.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A fresh folder under the system temp dir, removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("certipose-cli-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs the binary with `args`.
pub fn certipose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_certipose"))
        .args(args)
        .output()
        .expect("binary runs")
}

/// Runs the binary and asserts success, returning stdout.
pub fn certipose_ok(args: &[&str]) -> String {
    let out = certipose(args);
    assert!(
        out.status.success(),
        "certipose {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `synth` into `dir/ds` with the given extra arguments; returns the dataset path.
pub fn synth(dir: &Path, extra: &[&str]) -> PathBuf {
    let ds = dir.join("ds");
    let mut args = vec!["synth", "--out", s(&ds)];
    args.extend_from_slice(extra);
    certipose_ok(&args);
    ds
}

/// A one-image, two-object dataset of 96×72 pixels at σ = 0.3.
pub fn tiny_dataset(dir: &Path) -> PathBuf {
    synth(
        dir,
        &[
            "--scenes",
            "1",
            "--images",
            "1",
            "--objects",
            "2",
            "--width",
            "128",
            "--height",
            "96",
            "--focal",
            "120",
        ],
    )
}
