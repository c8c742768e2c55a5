//! `certipose eval --json` computes the values it reports: per object and overall, n, ADD-S
//! accuracy@0.05·D, AUC@0.1·D and AUC@100 mm equal the metrics of the ADD-S errors computed
//! here from scene_gt.json for estimates rotated and shifted away from the truth by known
//! amounts (errors spread over 0–100 mm), grouped by object.

mod cli;
mod common;

use std::collections::BTreeMap;

use certipose::math::{Pose, Rng};
use certipose::metrics::{accuracy, auc_vocap};
use cli::{certipose_ok, s, synth, TempDir};
use glam::Mat3;
use serde_json::Value;

#[test]
fn eval_reports_the_metrics_of_the_errors() {
    let dir = TempDir::new("eval-values");
    let ds = synth(
        dir.path(),
        &[
            "--scenes", "2", "--images", "2", "--width", "160", "--height", "120", "--focal", "150",
        ],
    );
    let lib = common::bundled_models();
    let mut rng = Rng::new(9);
    let mut csv = String::from("scene_id,im_id,obj_id,score,R,t,time\n");
    let mut errors: BTreeMap<u32, (Vec<f32>, Vec<f32>)> = BTreeMap::new();
    for scene in [1u32, 2] {
        let gt: Value = serde_json::from_str(
            &std::fs::read_to_string(ds.join(format!("test/{scene:06}/scene_gt.json"))).unwrap(),
        )
        .unwrap();
        for (im, instances) in gt.as_object().unwrap() {
            for inst in instances.as_array().unwrap() {
                let obj = inst["obj_id"].as_u64().unwrap() as u32;
                let nums = |k: &str| -> Vec<f32> {
                    inst[k]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().unwrap() as f32)
                        .collect()
                };
                let truth = Pose::from_row_major(
                    nums("cam_R_m2c").try_into().unwrap(),
                    nums("cam_t_m2c").try_into().unwrap(),
                );
                let angle = rng.range(0.0, 0.6);
                let est = Pose::new(
                    Mat3::from_axis_angle(rng.unit_vector(), angle) * truth.rotation,
                    truth.translation + rng.in_cube(15.0),
                );
                // What the CSV will hold, read back as the engine reads it.
                let r: Vec<String> = est
                    .rotation_row_major()
                    .iter()
                    .map(|x| format!("{x}"))
                    .collect();
                let t: Vec<String> = est
                    .translation
                    .to_array()
                    .iter()
                    .map(|x| format!("{x}"))
                    .collect();
                csv.push_str(&format!(
                    "{scene},{im},{obj},1,{},{},-1\n",
                    r.join(" "),
                    t.join(" ")
                ));
                let model = lib.get(obj).unwrap();
                // Duplicated objects: eval matches the truth nearest the estimate's translation,
                // which the small shift keeps at this instance.
                let e = errors.entry(obj).or_default();
                e.0.push(model.add_s(&est, &truth));
                e.1.push(model.diameter);
            }
        }
    }
    let results = dir.path().join("est.csv");
    std::fs::write(&results, csv).unwrap();
    let json = dir.path().join("eval.json");
    certipose_ok(&[
        "eval",
        "--dataset",
        s(&ds),
        "--results",
        s(&results),
        "--json",
        s(&json),
    ]);
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let check = |got: &Value, err: &[f32], diam: &[f32], what: &str| {
        let norm: Vec<f32> = err.iter().zip(diam).map(|(e, d)| e / d).collect();
        assert_eq!(got["n"].as_u64().unwrap() as usize, err.len(), "{what}");
        for (key, want) in [
            ("adds_acc_005d", accuracy(&norm, 0.05)),
            ("auc_01d", auc_vocap(&norm, 0.1)),
            ("auc_100mm", auc_vocap(err, 100.0)),
        ] {
            let g = got[key].as_f64().unwrap() as f32;
            assert!((g - want).abs() <= 1e-5, "{what} {key}: eval {g} vs {want}");
        }
    };
    let (mut all_e, mut all_d) = (Vec::new(), Vec::new());
    for (obj, (e, d)) in &errors {
        check(
            &report["per_object"][obj.to_string()],
            e,
            d,
            &format!("obj {obj}"),
        );
        all_e.extend_from_slice(e);
        all_d.extend_from_slice(d);
    }
    check(&report["overall"], &all_e, &all_d, "overall");
    // The errors span the AUC@100 mm range: neither all tiny nor all beyond it.
    let under = all_e.iter().filter(|e| **e < 100.0).count();
    assert!(under > 0 && all_e.iter().any(|e| *e > 20.0), "{all_e:?}");
    assert_eq!(
        report["per_object"].as_object().unwrap().len(),
        errors.len()
    );
}
