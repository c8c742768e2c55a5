//! The sensor and detector options of `certipose synth` (`--sensor`, `--detector`): ideal depth
//! is the rendered depth up to quantization, structured-light noise grows as a·z², flying pixels
//! lie between the surfaces they join, perfect masks are the visible masks, bleeding masks are
//! as wrong as documented and reach into neighbours, every option is deterministic in the
//! seed, and the default options write exactly what they wrote before the options existed.

mod cli;
mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use certipose::bop::read_depth;
use certipose::math::Rng;
use certipose::synth::render::BACKGROUND;
use certipose::synth::sensor::{sense, EDGE_JUMP_MM};
use certipose::synth::{
    rendered_view, synthesize, Detector, Sensor, StructuredLight, SynthOptions, SYNTH_INFO,
};
use cli::{s, synth, TempDir};

/// Every file of a dataset by relative path.
fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(root, root, &mut out);
    out
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn info(ds: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(ds.join(SYNTH_INFO)).unwrap()).unwrap()
}

fn mask(path: &Path) -> Vec<bool> {
    image::open(path)
        .unwrap()
        .to_luma8()
        .pixels()
        .map(|p| p.0[0] > 0)
        .collect()
}

fn small_options() -> SynthOptions {
    SynthOptions {
        scenes: 1,
        images: 2,
        objects: 4,
        width: 128,
        height: 96,
        focal: 120.0,
        seed: 5,
        ..SynthOptions::default()
    }
}

/// FNV-1a hashes of the files (all but the copied models/) that
/// `synth --scenes 1 --images 2 --objects 4 --width 96 --height 72 --focal 90 --seed 7
/// --sigmas 0.1,0.3` wrote before `--sensor` and `--detector` existed (commit ae564c7).
const BEFORE_OPTIONS: &[(&str, u64)] = &[
    ("predictions/kp_s0.10.csv", 0x179d1f888a78e00d),
    ("predictions/kp_s0.10.keypoints.json", 0x17dda2bd7a928f98),
    ("predictions/kp_s0.30.csv", 0x5a1073181c3b7dc6),
    ("predictions/kp_s0.30.keypoints.json", 0x7e83d500974f6ef5),
    ("predictions/pose_s0.10.csv", 0x6734510b80304302),
    ("predictions/pose_s0.30.csv", 0x2e8f4402502046e9),
    ("test/000001/depth/000000.png", 0xe7d473e637d460a2),
    ("test/000001/depth/000001.png", 0x975060954503868a),
    ("test/000001/mask/000000_000000.png", 0x019a67d4c07af44e),
    ("test/000001/mask/000000_000001.png", 0x62988f12064c4b5f),
    ("test/000001/mask/000000_000002.png", 0xf733c58dcdcf29b2),
    ("test/000001/mask/000000_000003.png", 0xa06b91e79239ea52),
    ("test/000001/mask/000001_000000.png", 0x5e6a1982a501eea6),
    ("test/000001/mask/000001_000001.png", 0xa18bf1fcb7622def),
    ("test/000001/mask/000001_000002.png", 0xf5a17ce806fa011a),
    ("test/000001/mask/000001_000003.png", 0x4b63e8bd8c4eb2e2),
    (
        "test/000001/mask_detected/000000_000000.png",
        0xf4808210267af459,
    ),
    (
        "test/000001/mask_detected/000000_000001.png",
        0xf9788c87d3f1cf30,
    ),
    (
        "test/000001/mask_detected/000000_000002.png",
        0x6efb840ad3e003b6,
    ),
    (
        "test/000001/mask_detected/000000_000003.png",
        0x117a4f64b74cbaf4,
    ),
    (
        "test/000001/mask_detected/000001_000000.png",
        0xcb6c7f60a1ac8fff,
    ),
    (
        "test/000001/mask_detected/000001_000001.png",
        0xe2b03c5f8b9db1c5,
    ),
    (
        "test/000001/mask_detected/000001_000002.png",
        0xdd9123c1ae801105,
    ),
    (
        "test/000001/mask_detected/000001_000003.png",
        0x4b63e8bd8c4eb2e2,
    ),
    (
        "test/000001/mask_visib/000000_000000.png",
        0x5977ffcb2b5d34a8,
    ),
    (
        "test/000001/mask_visib/000000_000001.png",
        0x62988f12064c4b5f,
    ),
    (
        "test/000001/mask_visib/000000_000002.png",
        0xf733c58dcdcf29b2,
    ),
    (
        "test/000001/mask_visib/000000_000003.png",
        0xecf7d8c8d55c0420,
    ),
    (
        "test/000001/mask_visib/000001_000000.png",
        0xfea7dbc57d64dd0f,
    ),
    (
        "test/000001/mask_visib/000001_000001.png",
        0x6b3d60380b969e95,
    ),
    (
        "test/000001/mask_visib/000001_000002.png",
        0xf5a17ce806fa011a,
    ),
    (
        "test/000001/mask_visib/000001_000003.png",
        0x4b63e8bd8c4eb2e2,
    ),
    ("test/000001/scene_camera.json", 0xee90d259b3a246a0),
    ("test/000001/scene_gt.json", 0x5b542bc27d1004dc),
    ("test/000001/scene_gt_info.json", 0x493ac4fbb8263cd6),
];

#[test]
fn default_options_write_what_they_wrote_before() {
    let dir = TempDir::new("synth-golden");
    let ds = synth(
        dir.path(),
        &[
            "--scenes",
            "1",
            "--images",
            "2",
            "--objects",
            "4",
            "--width",
            "96",
            "--height",
            "72",
            "--focal",
            "90",
            "--seed",
            "7",
            "--sigmas",
            "0.1,0.3",
        ],
    );
    let written = files(&ds);
    for (path, hash) in BEFORE_OPTIONS {
        let bytes = written
            .get(Path::new(path))
            .unwrap_or_else(|| panic!("{path} not written"));
        assert_eq!(fnv1a(bytes), *hash, "{path} differs from before");
    }
    // The only new files are synth_info.json and the detector masks as RLE detections.
    let new: Vec<_> = written
        .keys()
        .filter(|p| !p.starts_with("models"))
        .filter(|p| {
            !BEFORE_OPTIONS
                .iter()
                .any(|(q, _)| Path::new(q) == p.as_path())
        })
        .collect();
    assert_eq!(
        new,
        vec![Path::new("detections_test.json"), Path::new(SYNTH_INFO)]
    );
    let info = info(&ds);
    assert_eq!(info["sensor"]["model"], "default");
    assert_eq!(info["detector"]["model"], "default");
}

#[test]
fn every_option_is_deterministic_in_the_seed() {
    for (sensor, detector) in [("ideal", "perfect"), ("structured-light", "bleeding")] {
        let run = |name: &str, seed: &str| {
            let dir = TempDir::new(&format!("synth-seed-{sensor}-{name}"));
            let ds = synth(
                dir.path(),
                &[
                    "--scenes",
                    "1",
                    "--images",
                    "2",
                    "--width",
                    "96",
                    "--height",
                    "72",
                    "--focal",
                    "90",
                    "--seed",
                    seed,
                    "--sensor",
                    sensor,
                    "--detector",
                    detector,
                ],
            );
            (files(&ds), dir)
        };
        let (a, _da) = run("a", "11");
        let (b, _db) = run("b", "11");
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
        for (k, v) in &a {
            assert!(v == &b[k], "{sensor}/{detector}: {} differs", k.display());
        }
        let (c, _dc) = run("c", "12");
        let gt = Path::new("test/000001/scene_gt.json");
        assert_ne!(
            a[gt], c[gt],
            "{sensor}/{detector}: seeds 11 and 12 give one scene"
        );
        let depth = Path::new("test/000001/depth/000000.png");
        assert_ne!(a[depth], c[depth]);
    }
}

#[test]
fn ideal_depth_is_the_rendered_depth_quantized() {
    let library = common::bundled_models();
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models");
    let dir = TempDir::new("synth-ideal");
    let opts = SynthOptions {
        sensor: Sensor::Ideal,
        detector: Detector::Perfect,
        ..small_options()
    };
    synthesize(&library, &models, dir.path(), &opts).unwrap();
    let mut objects = 0;
    for im_id in 0..opts.images {
        let view = rendered_view(&library, &opts, 1, im_id);
        let png =
            read_depth(&dir.path().join(format!("test/000001/depth/{im_id:06}.png"))).unwrap();
        for (i, (&z, &d)) in view.depth.iter().zip(&png.values).enumerate() {
            if z <= 0.0 {
                assert_eq!(d, 0, "pixel {i}: no surface but depth {d}");
                continue;
            }
            let err = (d as f32 * opts.depth_scale - z).abs();
            assert!(
                err <= 0.5 * opts.depth_scale + 1e-3,
                "pixel {i}: rendered {z} mm, written {d}"
            );
        }
        objects += view.visible.iter().filter(|&&l| l != BACKGROUND).count();
    }
    assert!(objects > 500, "objects cover only {objects} pixels");
    let info = info(dir.path());
    assert_eq!(info["summary"]["depth_missing_fract"], 0.0);
    assert_eq!(info["summary"]["mean_wrong_fract"], 0.0);
}

/// A pinhole camera over a `w`×`h` image (f = 600 px, centred).
fn camera(w: u32, h: u32) -> certipose::scene::Camera {
    certipose::scene::Camera {
        fx: 600.0,
        fy: 600.0,
        cx: w as f32 / 2.0,
        cy: h as f32 / 2.0,
        width: w,
        height: h,
    }
}

/// Standard deviation of the sensed depth of a fronto-parallel plane at `z` mm.
fn plane_noise_std(p: &StructuredLight, z: f32, seed: u64) -> (f64, f64) {
    let (w, h, scale) = (100u32, 100u32, 0.1f32);
    let depth = vec![z; (w * h) as usize];
    let labels = vec![BACKGROUND; (w * h) as usize];
    let sensed = sense(
        &Sensor::StructuredLight(*p),
        &depth,
        &labels,
        &camera(w, h),
        scale,
        &mut Rng::new(seed),
    );
    let errs: Vec<f64> = sensed
        .values
        .iter()
        .filter(|&&d| d > 0)
        .map(|&d| (d as f32 * scale - z) as f64)
        .collect();
    let n = errs.len() as f64;
    let mean = errs.iter().sum::<f64>() / n;
    let var = errs.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / (n - 1.0);
    (var.sqrt(), 1.0 - n / (w * h) as f64)
}

#[test]
fn structured_light_noise_grows_as_a_z_squared() {
    for a in [6e-6f32, 2e-5] {
        let p = StructuredLight {
            depth_noise_a: a,
            ..StructuredLight::default()
        };
        let (near, dropped) = plane_noise_std(&p, 500.0, 1);
        let (far, _) = plane_noise_std(&p, 1000.0, 2);
        for (z, std) in [(500.0f64, near), (1000.0, far)] {
            let expected = a as f64 * z * z;
            assert!(
                std > expected / 1.1 && std < expected * 1.1,
                "a = {a}: std {std} mm at {z} mm, expected {expected}"
            );
        }
        assert!(far / near > 3.5 && far / near < 4.5, "{near} → {far}");
        assert!((dropped - 0.02).abs() < 0.006, "dropouts {dropped}");
    }
    // The default a: σ ≈ 1.5 mm at 0.5 m and 6 mm at 1 m.
    let (near, _) = plane_noise_std(&StructuredLight::default(), 500.0, 3);
    let (far, _) = plane_noise_std(&StructuredLight::default(), 1000.0, 4);
    eprintln!("structured light, default a: σ = {near:.2} mm at 500 mm, {far:.2} mm at 1000 mm");
    assert!((near - 1.5).abs() < 0.15 && (far - 6.0).abs() < 0.6);
}

#[test]
fn flying_pixels_lie_between_foreground_and_background() {
    // An object (label 0) at 500 mm in the left half, the table at 800 mm in the right half.
    let (w, h) = (64usize, 64usize);
    let mut depth = vec![800.0f32; w * h];
    let mut labels = vec![BACKGROUND; w * h];
    for v in 0..h {
        for u in 0..w / 2 {
            depth[v * w + u] = 500.0;
            labels[v * w + u] = 0;
        }
    }
    let p = StructuredLight::default();
    let sensed = sense(
        &Sensor::StructuredLight(p),
        &depth,
        &labels,
        &camera(w as u32, h as u32),
        0.1,
        &mut Rng::new(9),
    );
    let mut flying = 0;
    let mut edge = [0usize; 2];
    for v in 0..h {
        for u in 0..w {
            let d = sensed.values[v * w + u] as f32 * 0.1;
            if u == w / 2 - 1 || u == w / 2 {
                edge[(d > 0.0) as usize] += 1;
            }
            if d > 500.0 + EDGE_JUMP_MM && d < 800.0 - EDGE_JUMP_MM {
                assert!(
                    u == w / 2 - 1 || u == w / 2,
                    "flying pixel away from the edge: {u}"
                );
                // t in [0.15, 0.85] plus at most ~5σ of noise.
                assert!(d > 545.0 - 15.0 && d < 755.0 + 20.0, "{d}");
                flying += 1;
            }
        }
    }
    assert_eq!(flying, sensed.flying);
    // 2·64 edge pixels: ~15 % flying, the object side's others all missing (edge + band),
    // the table side's 10 % kept.
    assert!((8..=35).contains(&flying), "{flying} flying pixels");
    assert!(edge[0] > 90, "only {} edge pixels missing", edge[0]);
}

#[test]
fn structured_light_datasets_have_flying_pixels_between_the_rendered_surfaces() {
    let library = common::bundled_models();
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models");
    let dir = TempDir::new("synth-flying");
    let opts = SynthOptions {
        sensor: Sensor::StructuredLight(StructuredLight::default()),
        images: 1,
        ..small_options()
    };
    synthesize(&library, &models, dir.path(), &opts).unwrap();
    let view = rendered_view(&library, &opts, 1, 0);
    let png = read_depth(&dir.path().join("test/000001/depth/000000.png")).unwrap();
    let (w, h) = (opts.width as usize, opts.height as usize);
    let mut between = 0;
    for v in 1..h - 1 {
        for u in 1..w - 1 {
            let (z, d) = (view.depth[v * w + u], png.values[v * w + u] as f32 * 0.1);
            if z <= 0.0 || d <= 0.0 {
                continue;
            }
            let sigma = 6e-6 * z * z;
            if (d - z).abs() <= 5.0 * sigma + 0.1 {
                continue;
            }
            // Far from its own surface: a flying pixel, between its neighbourhood's surfaces.
            let near_far = (v - 1..=v + 1)
                .flat_map(|vv| (u - 1..=u + 1).map(move |uu| vv * w + uu))
                .map(|j| view.depth[j])
                .filter(|z| *z > 0.0)
                .fold((f32::INFINITY, 0.0f32), |(n, f), z| (n.min(z), f.max(z)));
            assert!(
                d > near_far.0 - 5.0 * sigma && d < near_far.1 + 5.0 * sigma,
                "({u}, {v}): {d} mm outside [{}, {}]",
                near_far.0,
                near_far.1
            );
            assert!(near_far.1 - near_far.0 > EDGE_JUMP_MM);
            between += 1;
        }
    }
    let flying = info(dir.path())["images"][0]["px_count_flying"]
        .as_u64()
        .unwrap();
    eprintln!("{between} of {flying} flying pixels far from their own surface");
    assert!(flying >= 5, "{flying} flying pixels");
    // Flying pixels near their own surface are indistinguishable from noise.
    assert!(
        between as u64 <= flying && between as u64 >= flying / 2,
        "{between} of {flying}"
    );
}

#[test]
fn perfect_masks_are_the_visible_masks() {
    let dir = TempDir::new("synth-perfect");
    let ds = synth(
        dir.path(),
        &[
            "--scenes",
            "1",
            "--images",
            "2",
            "--width",
            "96",
            "--height",
            "72",
            "--focal",
            "90",
            "--detector",
            "perfect",
        ],
    );
    let all = files(&ds);
    let detected: Vec<_> = all
        .keys()
        .filter(|p| p.to_str().unwrap().contains("/mask_detected/"))
        .collect();
    assert_eq!(detected.len(), 10);
    for p in detected {
        let visib = PathBuf::from(p.to_str().unwrap().replace("mask_detected", "mask_visib"));
        assert!(
            all[p] == all[&visib],
            "{} differs from mask_visib",
            p.display()
        );
    }
    let info = info(&ds);
    assert_eq!(info["detector"]["model"], "perfect");
    for i in info["instances"].as_array().unwrap() {
        assert_eq!(i["px_count_wrong"], 0, "{i}");
    }
}

#[test]
fn bleeding_masks_are_as_wrong_as_documented_and_reach_into_neighbours() {
    let dir = TempDir::new("synth-bleeding");
    let ds = synth(
        dir.path(),
        &[
            "--scenes",
            "2",
            "--images",
            "2",
            "--seed",
            "3",
            "--detector",
            "bleeding",
        ],
    );
    let info = info(&ds);
    let (mut wrong, mut n, mut into_others, mut missed) = (0.0, 0, 0, 0);
    for i in info["instances"].as_array().unwrap() {
        if !i["predicted"].as_bool().unwrap() {
            continue;
        }
        let (scene, im, g) = (
            i["scene_id"].as_u64().unwrap(),
            i["im_id"].as_u64().unwrap(),
            i["gt_index"].as_u64().unwrap(),
        );
        let dir = ds.join(format!("test/{scene:06}"));
        let name = format!("{im:06}_{g:06}.png");
        let det = mask(&dir.join("mask_detected").join(&name));
        let vis = mask(&dir.join("mask_visib").join(&name));
        // Visible pixels of the other instances of the image.
        let mut others = vec![false; vis.len()];
        for e in std::fs::read_dir(dir.join("mask_visib")).unwrap().flatten() {
            let f = e.file_name().into_string().unwrap();
            if f.starts_with(&format!("{im:06}_")) && f != name {
                for (o, m) in others.iter_mut().zip(mask(&e.path())) {
                    *o |= m;
                }
            }
        }
        let sym = det.iter().zip(&vis).filter(|(d, v)| d != v).count();
        let n_vis = vis.iter().filter(|v| **v).count();
        assert_eq!(i["px_count_wrong"], sym, "{i}");
        assert_eq!(i["px_count_visib"], n_vis);
        wrong += sym as f64 / n_vis as f64;
        n += 1;
        into_others += det.iter().zip(&others).any(|(d, o)| *d && *o) as usize;
        missed += det.iter().zip(&vis).any(|(d, v)| *v && !*d) as usize;
    }
    let mean = wrong / n as f64;
    eprintln!(
        "bleeding: {n} instances, mean wrong-pixel fraction {mean:.3}, \
         {into_others} reach into other instances, {missed} miss visible pixels"
    );
    // Documented: about 0.75–0.85 at 320×240 (f = 300 px).
    assert!(
        (0.5..=1.0).contains(&mean),
        "mean wrong-pixel fraction {mean}"
    );
    let recorded = info["summary"]["mean_wrong_fract_predicted"]
        .as_f64()
        .unwrap();
    assert!((recorded - mean).abs() < 1e-9);
    assert!(n >= 10 && into_others * 4 >= n * 3, "{into_others} of {n}");
    assert!(missed * 2 >= n, "{missed} of {n} miss visible pixels");
}

#[test]
fn depth_noise_a_applies_only_to_structured_light() {
    let dir = TempDir::new("synth-noise-a");
    let out = cli::certipose(&[
        "synth",
        "--out",
        s(&dir.path().join("ds")),
        "--sensor",
        "ideal",
        "--depth-noise-a",
        "1e-5",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("--depth-noise-a") && stderr.contains("structured-light"));
    assert!(!dir.path().join("ds").exists());
}

#[test]
fn leaky_masks_are_milder_than_bleeding_and_upright_objects_share_the_up_axis() {
    let dir = TempDir::new("synth-leaky");
    let args = |detector: &'static str, out: &'static str| {
        [
            "--scenes",
            "2",
            "--images",
            "2",
            "--seed",
            "3",
            "--detector",
            detector,
            "--upright",
            "--split",
            out,
        ]
    };
    let ds = synth(dir.path(), &args("leaky", "test"));
    let leaky = info(&ds)["summary"]["mean_wrong_fract_predicted"]
        .as_f64()
        .unwrap();
    let strong_dir = TempDir::new("synth-leaky-strong");
    let strong_ds = synth(strong_dir.path(), &args("bleeding", "test"));
    let strong = info(&strong_ds)["summary"]["mean_wrong_fract_predicted"]
        .as_f64()
        .unwrap();
    assert!(
        leaky > 0.05 && leaky < 0.6 * strong,
        "leaky {leaky} vs bleeding {strong}"
    );
    assert_eq!(info(&ds)["upright"], true);
    // Upright: every object's model +z is the table's up axis, the same camera-frame direction
    // for all instances of an image.
    let mut images = 0;
    for scene in ["000001", "000002"] {
        let gt: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(ds.join("test").join(scene).join("scene_gt.json")).unwrap(),
        )
        .unwrap();
        for (_, instances) in gt.as_object().unwrap() {
            let ups: Vec<[f64; 3]> = instances
                .as_array()
                .unwrap()
                .iter()
                .map(|i| {
                    let r: Vec<f64> = i["cam_R_m2c"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().unwrap())
                        .collect();
                    [r[2], r[5], r[8]]
                })
                .collect();
            assert!(ups.len() >= 2);
            for u in &ups[1..] {
                let d: f64 = (0..3).map(|a| (u[a] - ups[0][a]).abs()).sum();
                assert!(d < 1e-4, "up axes differ: {u:?} vs {:?}", ups[0]);
            }
            images += 1;
        }
    }
    assert_eq!(images, 4);
}
