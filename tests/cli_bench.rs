//! `certipose bench` on the CPU at the smallest size: the corrector and certificate rows and,
//! with `--training-batches 0`, no training-step row (a 0 there means none, not a row of zero
//! observations).

mod cli;

use cli::{certipose_ok, s, TempDir};

#[test]
fn bench_with_no_training_batches_prints_no_training_row() {
    let dir = TempDir::new("bench_rows");
    let json = dir.path().join("rows.json");
    let out = certipose_ok(&[
        "bench",
        "--backend",
        "cpu",
        "--quick",
        "--batches",
        "1",
        "--training-batches",
        "0",
        "--json",
        s(&json),
    ]);
    let kernels: Vec<&str> = out
        .lines()
        .filter(|l| l.starts_with("cpu "))
        .filter_map(|l| l.split_whitespace().nth(1))
        .collect();
    assert!(
        kernels.contains(&"corrector") && kernels.contains(&"certificates"),
        "{out}"
    );
    assert!(!kernels.contains(&"training_step"), "{out}");
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).expect("rows as JSON");
    let text = rows.to_string();
    assert!(
        text.contains("corrector") && !text.contains("training_step"),
        "{text}"
    );
}
