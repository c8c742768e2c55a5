//! `correct` writes the certified ensemble outputs as BOP ground truth (pseudo-labels): one
//! entry per observation with a certified estimate, the first certified in estimator order.

mod cli;

use std::collections::BTreeMap;

use cli::{certipose_ok, s, tiny_dataset, TempDir};

#[test]
fn pseudo_labels_are_the_certified_ensemble_outputs() {
    let dir = TempDir::new("pseudo");
    let ds = tiny_dataset(dir.path());
    let out = dir.path().join("out");
    let kp = ds.join("predictions/kp_s0.30.csv");
    let pose = ds.join("predictions/pose_s0.30.csv");
    certipose_ok(&[
        "correct",
        "--dataset",
        s(&ds),
        "--predictions",
        s(&kp),
        "--predictions",
        s(&pose),
        "--keypoints",
        s(&ds.join("predictions/kp_s0.30.keypoints.json")),
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        s(&out),
    ]);
    let text = std::fs::read_to_string(out.join("certificates.jsonl")).unwrap();
    let mut expected: BTreeMap<(u64, u64, u64), serde_json::Value> = BTreeMap::new();
    for line in text.lines() {
        let r: serde_json::Value = serde_json::from_str(line).unwrap();
        if r["oc"] == true {
            let key = (
                r["scene_id"].as_u64().unwrap(),
                r["im_id"].as_u64().unwrap(),
                r["gt_index"].as_u64().unwrap(),
            );
            expected.entry(key).or_insert(r); // records are in estimator order
        }
    }
    assert!(
        !expected.is_empty(),
        "nothing certified in the tiny dataset"
    );
    let mut found = 0;
    for entry in std::fs::read_dir(out.join("pseudo_labels")).unwrap() {
        let scene_dir = entry.unwrap().path();
        let scene_id: u64 = scene_dir
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .parse()
            .unwrap();
        let gt: BTreeMap<String, Vec<serde_json::Value>> = serde_json::from_str(
            &std::fs::read_to_string(scene_dir.join("scene_gt.json")).unwrap(),
        )
        .unwrap();
        for (im, labels) in gt {
            for l in labels {
                let key = (
                    scene_id,
                    im.parse().unwrap(),
                    l["certificate"]["gt_index"].as_u64().unwrap(),
                );
                let r = &expected[&key];
                assert_eq!(l["cam_R_m2c"], r["R"]);
                assert_eq!(l["cam_t_m2c"], r["t"]);
                assert_eq!(l["obj_id"], r["obj_id"]);
                assert_eq!(l["certificate"]["estimator"], r["estimator"]);
                found += 1;
            }
        }
    }
    assert_eq!(found, expected.len());
}
