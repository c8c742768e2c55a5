//! Property test of `--config` (docs/ARCHITECTURE.md §20): config files drawn from the whole
//! allowed space and from just outside it (out-of-range numbers, wrong types, unknown keys and
//! obj_ids). Inside: the file resolves and every value arrives as written. Outside: one error
//! naming the file and the key. Never a panic. Prints the counts (`--nocapture`).

use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};

use certipose::math::Rng;
use certipose::model::{load_models_dir, CadModelOptions};
use certipose::pipeline::ParamsConfig;
use serde_json::{json, Value};

/// (section, key, a draw of an allowed value) of the drawn parameters.
type Key = (&'static str, &'static str, fn(&mut Rng) -> Value);

fn keys() -> Vec<Key> {
    fn unit(r: &mut Rng) -> Value {
        json!(r.f32())
    }
    fn pos(r: &mut Rng) -> Value {
        json!(r.range(1e-3, 2.0))
    }
    fn iters(r: &mut Rng) -> Value {
        json!(r.below(300))
    }
    fn points(r: &mut Rng) -> Value {
        json!(3 + r.below(500))
    }
    fn frac(r: &mut Rng) -> Value {
        json!(r.range(0.0, 0.99))
    }
    vec![
        ("corrector", "kappa", pos),
        ("corrector", "lr", pos),
        ("corrector", "c_bar", pos),
        ("corrector", "momentum", frac),
        ("corrector", "max_iterations", iters),
        ("certificate", "eps_3d", pos),
        ("certificate", "p_3d", unit),
        ("certificate", "tau_2d", unit),
        ("certificate", "depth_noise_a", pos),
        ("multistart", "probe_points", points),
        ("multistart", "tls_c", pos),
    ]
}

fn outside(section: &str, key: &str) -> Vec<Value> {
    let mut v = vec![json!("fast"), json!([1, 2]), json!(true)];
    match key {
        "p_3d" | "tau_2d" => v.extend([json!(1.5), json!(-0.1)]),
        "momentum" => v.extend([json!(1.0), json!(-0.5)]),
        "max_iterations" => v.extend([json!(-1), json!(2.5)]),
        "probe_points" => v.extend([json!(2), json!(-3)]),
        _ => v.extend([json!(0.0), json!(-1.0)]),
    }
    if section == "certificate" && key == "depth_noise_a" {
        v.retain(|x| x != &json!(0.0));
    }
    v
}

#[test]
fn drawn_configs_resolve_inside_and_name_the_key_outside() {
    let lib = load_models_dir(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models"),
        &CadModelOptions::default(),
    )
    .unwrap();
    let dir = std::env::temp_dir().join(format!("certipose-config-prop-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let keys = keys();
    let mut rng = Rng::new(20261218);
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for case in 0..600 {
        let mut file = json!({"default": {"corrector": {}, "certificate": {}}, "multistart": {}});
        let mut set: Vec<(&str, &str, Value)> = Vec::new();
        for _ in 0..1 + rng.below(4) {
            let (section, key, inside) = keys[rng.below(keys.len())];
            let value = inside(&mut rng);
            set.push((section, key, value));
        }
        // One in two files has exactly one defect.
        let defect = rng.below(2) == 0;
        let mut expect: Option<String> = None;
        let mut kind = "inside: resolved";
        if defect {
            match rng.below(3) {
                0 => {
                    let (section, key, _) = set[rng.below(set.len())];
                    let bad = outside(section, key);
                    let bad = bad[rng.below(bad.len())].clone();
                    kind = if bad.is_number() {
                        "outside: out of range"
                    } else {
                        "outside: wrong type"
                    };
                    set.retain(|(s, k, _)| (*s, *k) != (section, key));
                    set.push((section, key, bad));
                    expect = Some(key.to_string());
                }
                1 => {
                    set.push(("corrector", "learning_rate", json!(0.1)));
                    expect = Some("learning_rate".into());
                    kind = "outside: unknown key";
                }
                _ => {
                    file["objects"] = json!({"99": {"corrector": {"lr": 0.1}}});
                    expect = Some("objects.99".into());
                    kind = "outside: unknown obj_id";
                }
            }
        }
        // A key drawn twice keeps its last value, as in the file.
        let mut last: BTreeMap<(&str, &str), Value> = BTreeMap::new();
        for (section, key, value) in &set {
            last.insert((section, key), value.clone());
        }
        for ((section, key), value) in &last {
            let target = if *section == "multistart" {
                &mut file["multistart"]
            } else {
                &mut file["default"][*section]
            };
            target[*key] = value.clone();
        }
        let path = dir.join(format!("config_{case}.json"));
        std::fs::write(&path, serde_json::to_string(&file).unwrap()).unwrap();
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            let config = ParamsConfig::load(&path)?;
            let (corr, cert) = config.resolve(&lib)?;
            let ms = config.multistart()?;
            Ok::<_, certipose::Error>((corr, cert, ms))
        }));
        let Ok(result) = outcome else {
            panic!("case {case}: panicked on {file}");
        };
        match (result, &expect) {
            (Ok((corr, cert, ms)), None) => {
                for ((section, key), value) in &last {
                    let got = match *section {
                        "corrector" => serde_json::to_value(corr[0]).unwrap()[*key].clone(),
                        "certificate" => serde_json::to_value(cert[0]).unwrap()[*key].clone(),
                        _ => serde_json::to_value(&ms).unwrap()[*key].clone(),
                    };
                    let (a, b) = (got.as_f64().unwrap(), value.as_f64().unwrap());
                    assert!(
                        (a - b).abs() <= 1e-6 * b.abs().max(1.0),
                        "case {case}: {key} {a} vs {b}"
                    );
                }
                *counts.entry(kind).or_default() += 1;
            }
            (Err(e), Some(key)) => {
                let msg = e.to_string();
                assert!(!msg.contains('\n'), "case {case}: {msg}");
                assert!(
                    msg.contains(key.as_str()),
                    "case {case}: error names not {key}: {msg}"
                );
                assert!(
                    msg.contains(&path.display().to_string()),
                    "case {case}: {msg}"
                );
                *counts.entry(kind).or_default() += 1;
            }
            (Ok(_), Some(key)) => panic!("case {case}: accepted a defect in {key}: {file}"),
            (Err(e), None) => panic!("case {case}: rejected a valid config {file}: {e}"),
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!("config property test: 600 cases, {counts:?}, 0 panics");
    assert_eq!(counts.len(), 5, "every kind of case drawn: {counts:?}");
}
