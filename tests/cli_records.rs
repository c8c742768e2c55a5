//! `certificates.jsonl` names each certificate's values by its kind: the paper's `frac3d`,
//! `oc3d`, `ratio2d`, `oc2d`, the depth certificate's `depth_agreement`, `oc_depth`,
//! `mask_agreement`, `oc_mask` (before, the depth certificate's values sat under the paper's
//! names and silently meant other things). Files in the old form still read, so `eval` and
//! `merge` take runs written before the change.

mod cli;

use certipose::pipeline::records::read_records;
use certipose::pipeline::CertificateValues;
use cli::{certipose_ok, s, synth, TempDir};
use serde_json::Value;

fn lines(path: &std::path::Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn each_certificate_kind_writes_its_own_names_and_old_files_still_read() {
    let dir = TempDir::new("records");
    let ds = synth(
        dir.path(),
        &[
            "--scenes", "1", "--images", "2", "--width", "192", "--height", "144", "--focal", "180",
        ],
    );
    let pred = ds.join("predictions/pose_s0.30.csv");
    // `certify` with certificate `kind` (and `extra` options) into DIR/<name>: its stderr.
    let certify = |kind: &str, extra: &[&str], name: &str| {
        let out = dir.path().join(name);
        let mut args = vec![
            "certify",
            "--dataset",
            s(&ds),
            "--masks",
            "mask_visib",
            "--predictions",
            s(&pred),
            "--certificate",
            kind,
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            s(&out),
        ];
        args.extend_from_slice(extra);
        let res = cli::certipose(&args);
        assert!(
            res.status.success(),
            "{}",
            String::from_utf8_lossy(&res.stderr)
        );
        String::from_utf8(res.stderr).unwrap()
    };
    certify("paper", &[], "paper");
    certify("depth", &[], "depth");
    let (paper, depth) = (dir.path().join("paper"), dir.path().join("depth"));

    // A config shared by both kinds: the other kind's thresholds are named on stderr, once.
    let config = dir.path().join("config.json");
    std::fs::write(
        &config,
        r#"{"default": {"certificate": {"p_3d": 0.8, "depth_k": 3.0}}}"#,
    )
    .unwrap();
    let warned = |kind: &str| certify(kind, &["--config", s(&config)], &format!("cfg_{kind}"));
    let (w_paper, w_depth) = (warned("paper"), warned("depth"));
    assert!(
        w_paper.contains("certificate depth_k ignored by the paper certificate"),
        "{w_paper}"
    );
    assert!(
        w_depth.contains("certificate p_3d ignored by the depth certificate"),
        "{w_depth}"
    );
    let p = lines(&paper.join("certificates.jsonl"));
    let d = lines(&depth.join("certificates.jsonl"));
    assert_eq!(p.len(), d.len());
    let done: Vec<usize> = (0..p.len())
        .filter(|&i| p[i]["skipped"].is_null())
        .collect();
    assert!(done.len() >= 4);
    for &i in &done {
        for k in ["frac3d", "oc3d", "ratio2d", "oc2d"] {
            assert!(p[i].get(k).is_some(), "paper record lacks {k}: {}", p[i]);
            assert!(d[i].get(k).is_none(), "depth record has {k}: {}", d[i]);
        }
        for k in ["depth_agreement", "oc_depth", "mask_agreement", "oc_mask"] {
            assert!(d[i].get(k).is_some(), "depth record lacks {k}: {}", d[i]);
            assert!(p[i].get(k).is_none(), "paper record has {k}: {}", p[i]);
        }
        let a = d[i]["depth_agreement"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&a));
    }
    // The records read back as their kind.
    let back = read_records(&depth.join("certificates.jsonl")).unwrap();
    assert!(matches!(
        back[done[0]].values,
        CertificateValues::Depth { .. }
    ));

    // The old form: the depth run's values under the paper's names. It reads (the same
    // verdicts), and `merge` takes a run written in it.
    let old = dir.path().join("old");
    std::fs::create_dir_all(&old).unwrap();
    for entry in std::fs::read_dir(&depth).unwrap() {
        let e = entry.unwrap();
        if e.file_type().unwrap().is_file() {
            std::fs::copy(e.path(), old.join(e.file_name())).unwrap();
        }
    }
    let renamed: String = std::fs::read_to_string(depth.join("certificates.jsonl"))
        .unwrap()
        .replace("\"depth_agreement\"", "\"frac3d\"")
        .replace("\"oc_depth\"", "\"oc3d\"")
        .replace("\"mask_agreement\"", "\"ratio2d\"")
        .replace("\"oc_mask\"", "\"oc2d\"");
    std::fs::write(old.join("certificates.jsonl"), renamed).unwrap();
    let old_records = read_records(&old.join("certificates.jsonl")).unwrap();
    assert_eq!(old_records.len(), back.len());
    assert!(matches!(
        old_records[done[0]].values,
        CertificateValues::Paper { .. }
    ));
    assert_eq!(
        old_records.iter().map(|r| r.oc).collect::<Vec<_>>(),
        back.iter().map(|r| r.oc).collect::<Vec<_>>()
    );
    let merged = dir.path().join("merged");
    certipose_ok(&["merge", "--out", s(&merged), s(&old)]);
    assert_eq!(
        std::fs::read_to_string(merged.join("certificates.jsonl")).unwrap(),
        std::fs::read_to_string(old.join("certificates.jsonl")).unwrap(),
        "merge of one run in the old form is that run"
    );
}
