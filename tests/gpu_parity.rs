//! GPU vs CPU on seeded instances of every bundled model, including adversarial ones
//! (collinear and coincident keypoints, all-outlier clouds, poses behind the camera, empty
//! masks), and GPU vs GPU bit for bit. Runs on lavapipe; skips without an adapter unless
//! CERTIPOSE_REQUIRE_GPU=1.

mod gpu_support;

use certipose::backend::cpu::nearest_cpu;
use certipose::backend::{Backend, CpuBackend};
use certipose::batch::{CertificateBatch, CorrectionBatch};
use certipose::batch::{NnBatch, Samples};
use certipose::certificate::cert3d::explained_points_in;
use certipose::certificate::{rasterize_silhouette, CertificateParams};
use certipose::corrector::CorrectorParams;
use certipose::gpu::certificate::certify;
use certipose::gpu::models::GpuModels;
use certipose::gpu::nn::nearest;
use certipose::model::cad::FINE_GRID_RADIUS;
use certipose::nn::NnMethod;
use certipose::scene::MaskRegion;
use certipose::synth::instance::default_camera;
use gpu_support::{close, compare, gpu, gpu_backend, instances, library, Twist};

const COUNT: usize = 66;
/// Points per instance: keeps every test under ~1e8 distance evaluations per backend (the
/// non-robust run, brute force: 66 × 6 evaluations × 240 points × 1000 samples ≈ 9.5e7).
const POINTS: usize = 240;

fn correction_batch(
    lib: &certipose::model::ModelLibrary,
    inst: &[gpu_support::Instance],
) -> CorrectionBatch {
    let mut b = CorrectionBatch::new();
    for i in inst {
        b.push(lib, i.model, &i.points, &i.keypoints).unwrap();
    }
    b
}

fn corrector_matches_cpu_and_is_deterministic() {
    let Some(gpu) = gpu_backend() else { return };
    let lib = library();
    let inst = instances(&lib, COUNT, POINTS, 0.2, 7);
    let batch = correction_batch(&lib, &inst);
    for (name, base) in [
        ("robust", CorrectorParams::default()),
        (
            "robust, 100 steps, relative stop",
            CorrectorParams {
                tolerance: 0.0,
                stop: certipose::corrector::StopRule::Relative,
                ..Default::default()
            },
        ),
        (
            "non-robust",
            CorrectorParams {
                max_iterations: 5,
                ..CorrectorParams::non_robust()
            },
        ),
    ] {
        let params = vec![base; lib.models.len()];
        let g = gpu.correct(&lib, &params, &batch).unwrap();
        let c = CpuBackend.correct(&lib, &params, &batch).unwrap();
        let diam: Vec<f32> = inst.iter().map(|i| lib.models[i.model].diameter).collect();
        let rot: Vec<(f32, usize)> = g
            .iter()
            .zip(&c)
            .enumerate()
            .map(|(i, (a, b))| (a.pose.rotation_angle_to(&b.pose), i))
            .collect();
        // 100 steps without a stopping rule amplify f32 rounding differences (FMA
        // contraction, sqrt) through changing nearest-neighbour assignments: there a few
        // instances may drift apart by a little more than 1e-3 rad, never far.
        let long_run = name.contains("100 steps");
        let rotations = compare(
            &format!("{name} rotation (rad)"),
            &rot,
            &vec![(0.0, 0); rot.len()],
            |a, _| a.0 <= 1e-3,
        );
        if long_run {
            rotations.assert_fraction(0.95);
            assert!(rot.iter().all(|r| r.0 <= 2e-2), "{name}: {rot:?}");
        } else {
            rotations.assert_all();
        }
        let tr: Vec<f32> = g
            .iter()
            .zip(&c)
            .zip(&diam)
            .map(|((a, b), d)| (a.pose.translation - b.pose.translation).length() / d)
            .collect();
        compare(
            &format!("{name} translation / D"),
            &tr,
            &vec![0.0; tr.len()],
            |a, _| *a <= 1e-3,
        )
        .assert_all();
        let obj_g: Vec<f32> = g.iter().map(|x| x.objective).collect();
        let obj_c: Vec<f32> = c.iter().map(|x| x.objective).collect();
        compare(&format!("{name} objective"), &obj_g, &obj_c, |a, b| {
            close(*a, *b, 1e-3)
        })
        .assert_all();
        assert!(g
            .iter()
            .all(|x| x.pose.rotation.is_finite() && x.pose.translation.is_finite()));
        // The CPU's work without its search memory (which answers most queries with one
        // distance and would make the counts differ): the same searches as the kernel's.
        let pairs_g: u64 = g.iter().map(|x| x.pairs).sum();
        let pairs_c: u64 = (0..batch.len())
            .map(|i| {
                let m = batch.model[i] as usize;
                certipose::corrector::correct_remembering(
                    certipose::math::isa::detected(),
                    &lib.models[m],
                    batch.points_of(i),
                    batch.keypoints_of(i),
                    &params[m],
                    false,
                )
                .unwrap()
                .0
                .pairs
            })
            .sum();
        assert!(
            pairs_g.abs_diff(pairs_c) * 100 <= pairs_c,
            "{name}: distance evaluations gpu {pairs_g} vs cpu {pairs_c}"
        );

        let again = gpu.correct(&lib, &params, &batch).unwrap();
        let bits = |v: &[certipose::corrector::Correction]| -> Vec<Vec<u32>> {
            v.iter()
                .map(|x| {
                    let mut b: Vec<u32> = x
                        .pose
                        .rotation
                        .to_cols_array()
                        .iter()
                        .map(|f| f.to_bits())
                        .collect();
                    b.extend(x.pose.translation.to_array().iter().map(|f| f.to_bits()));
                    b.extend(
                        x.keypoints
                            .iter()
                            .flat_map(|k| k.to_array())
                            .map(|f| f.to_bits()),
                    );
                    b.push(x.objective.to_bits());
                    b.push(x.iterations);
                    b
                })
                .collect()
        };
        compare(
            &format!("{name} run to run"),
            &bits(&again),
            &bits(&g),
            |a, b| a == b,
        )
        .assert_all();
    }
}

fn certificate_batch(inst: &[gpu_support::Instance], jitter: bool) -> CertificateBatch {
    let camera = default_camera();
    let mut b = CertificateBatch::new();
    for (k, i) in inst.iter().enumerate() {
        let mut pose = i.pose;
        if jitter && k % 2 == 1 {
            pose.translation.x += 4.0;
        }
        b.push(i.model, pose, camera, i.mask.clone(), &i.points);
    }
    b
}

/// The 3D certificate kernel searches the grid the CPU twin searches: the fine one at the
/// default ε3D (0.04 ≤ `FINE_GRID_RADIUS`), the 0.1·D one above it. Its distance evaluations
/// per batch match the CPU's in that grid (to 1%: a point on a cell face may fall on either
/// side after the GPU's rounding) and not the other grid's, with the same counts of explained
/// points (95% of instances exactly).
fn grids_like_the_cpu(
    ctx: &certipose::gpu::GpuContext,
    models: &GpuModels,
    lib: &certipose::model::ModelLibrary,
    batch: &CertificateBatch,
) {
    for eps in [0.04f32, 0.08] {
        let params = vec![
            CertificateParams {
                eps_3d: eps,
                ..CertificateParams::default()
            };
            lib.models.len()
        ];
        let out = certify(ctx, models, lib, &params, batch, false).unwrap();
        // Distance evaluations in the grid the CPU twin searches at this ε3D, and in the
        // 0.1·D grid.
        let (mut searched, mut coarse) = (0u64, 0u64);
        let mut explained = Vec::new();
        for i in 0..batch.len() {
            let m = &lib.models[batch.model[i] as usize];
            let (points, pose) = (batch.points_of(i), &batch.poses[i]);
            explained.push(explained_points_in(
                m.certificate_index_within(eps),
                m.diameter,
                points,
                pose,
                eps,
                &mut searched,
            ));
            explained_points_in(
                m.certificate_index(),
                m.diameter,
                points,
                pose,
                eps,
                &mut coarse,
            );
        }
        let gpu: u64 = out.pairs.iter().sum();
        eprintln!(
            "ε3D {eps}: GPU {gpu} distance evaluations, CPU {searched} (0.1·D grid {coarse})"
        );
        if eps <= FINE_GRID_RADIUS {
            assert!(
                searched * 10 < coarse * 9,
                "the grids do not differ here: {searched} vs {coarse}"
            );
        } else {
            assert_eq!(searched, coarse);
        }
        assert!(
            gpu.abs_diff(searched) * 100 <= searched,
            "ε3D {eps}: GPU {gpu} evaluations, CPU {searched} in the grid it searches"
        );
        let close = out
            .certificates
            .iter()
            .zip(&explained)
            .filter(|(c, &e)| params[0].decide_3d(e, c.points).0 == c.frac3d)
            .count();
        assert!(
            close * 100 >= batch.len() * 95,
            "ε3D {eps}: {close} of {} explained counts agree",
            batch.len()
        );
    }
}

fn certificates_and_silhouettes_match_cpu() {
    let Some(ctx) = gpu() else { return };
    let lib = library();
    let inst = instances(&lib, COUNT, POINTS, 0.05, 11);
    assert!(inst.iter().any(|i| i.twist == Twist::EmptyMask));
    assert!(inst.iter().any(|i| i.twist == Twist::BehindCamera));
    let batch = certificate_batch(&inst, true);
    let params = vec![CertificateParams::default(); lib.models.len()];
    let models = GpuModels::new(&ctx.device, &lib).unwrap();
    let out = certify(&ctx, &models, &lib, &params, &batch, true).unwrap();
    let cpu = CpuBackend.certify(&lib, &params, &batch).unwrap();
    let p = params[0];
    compare("certificate decisions", &out.certificates, &cpu, |a, b| {
        let near3 = (a.frac3d - p.p_3d).abs() <= 1e-4 || (b.frac3d - p.p_3d).abs() <= 1e-4;
        let near2 = (a.ratio2d - p.tau_2d).abs() <= 1e-4 || (b.ratio2d - p.tau_2d).abs() <= 1e-4;
        (a.oc3d == b.oc3d || near3)
            && (a.oc2d == b.oc2d || near2)
            && a.points == b.points
            && a.mask_pixels == b.mask_pixels
    })
    .assert_all();
    compare("frac3d", &out.certificates, &cpu, |a, b| {
        (a.frac3d - b.frac3d).abs() <= 0.01
    })
    .assert_all();
    compare("ratio2d", &out.certificates, &cpu, |a, b| {
        (a.ratio2d - b.ratio2d).abs() <= 0.01
    })
    .assert_all();
    assert!(
        cpu.iter().any(|c| c.oc) && cpu.iter().any(|c| !c.oc),
        "decisions are not all alike"
    );
    // Poses moved off by 0.07·D: many points then lie between the two grids' radii, where the
    // fine grid's lists are shorter (near the surface both grids' lists are the same).
    let mut off = CertificateBatch::new();
    for (k, i) in inst.iter().enumerate() {
        let mut pose = batch.poses[k];
        pose.translation.x += 0.07 * lib.models[i.model].diameter;
        off.push(i.model, pose, default_camera(), i.mask.clone(), &i.points);
    }
    grids_like_the_cpu(&ctx, &models, &lib, &off);

    // Silhouettes pixel by pixel against the CPU rasterizer on the same regions.
    let camera = default_camera();
    let (mut total, mut differ) = (0u64, 0u64);
    for (k, i) in inst.iter().enumerate() {
        let m = &lib.models[i.model];
        let mut cpu_sil = MaskRegion::empty(i.mask.u0, i.mask.v0, i.mask.width, i.mask.height);
        rasterize_silhouette(&m.mesh, &batch.poses[k], &camera, &mut cpu_sil);
        let g = &out.silhouettes[k];
        let d: u32 = g
            .bits
            .iter()
            .zip(&cpu_sil.bits)
            .map(|(a, b)| (a ^ b).count_ones())
            .sum();
        total += (i.mask.width * i.mask.height) as u64;
        differ += d as u64;
        let n = (i.mask.width * i.mask.height).max(1);
        assert!(
            d as f64 <= 1e-3 * n as f64,
            "instance {k} ({:?}): {d} of {n} silhouette pixels differ",
            i.twist
        );
        if i.twist == Twist::BehindCamera {
            assert_eq!(g.count(), 0, "a pose behind the camera renders nothing");
        }
    }
    assert!(total > 10_000, "{total}");
    eprintln!("silhouettes: {differ} of {total} pixels differ");

    let again = certify(&ctx, &models, &lib, &params, &batch, true).unwrap();
    compare(
        "silhouettes run to run",
        &again.silhouettes,
        &out.silhouettes,
        |a, b| a == b,
    )
    .assert_all();
    compare(
        "certificates run to run",
        &again.certificates,
        &out.certificates,
        |a, b| a == b,
    )
    .assert_all();
}

fn batched_nearest_neighbours_match_cpu() {
    let Some(ctx) = gpu() else { return };
    let lib = library();
    let inst = instances(&lib, 64, 200, 0.2, 3);
    let mut batch = NnBatch::new();
    for (k, i) in inst.iter().enumerate() {
        let (max_dist, method) = match k % 3 {
            0 => (f32::INFINITY, NnMethod::Brute),
            1 => (0.1, NnMethod::Auto),
            _ => (0.04, NnMethod::Auto),
        };
        batch.push(i.model, i.pose, max_dist, method, &i.points);
    }
    let models = GpuModels::new(&ctx.device, &lib).unwrap();
    for samples in [Samples::Corrector, Samples::Certificate] {
        let g = nearest(&ctx, &models, &lib, &batch, samples).unwrap();
        let mut c = Vec::new();
        let mut radius = Vec::new();
        for i in 0..batch.len() {
            for r in nearest_cpu(&lib, &batch, samples, i) {
                c.push(r);
                radius.push(batch.max_dist[i]);
            }
        }
        let gd: Vec<(f32, f32)> = g
            .iter()
            .zip(&radius)
            .map(|(x, r)| (x.0.distance_sq, *r))
            .collect();
        let cd: Vec<(f32, f32)> = c
            .iter()
            .zip(&radius)
            .map(|(x, r)| (x.0.distance_sq, *r))
            .collect();
        // Within the exactness radius the distances agree; beyond it both are beyond it.
        compare(&format!("{samples:?} nn distance²"), &gd, &cd, |a, b| {
            let r2 = a.1 * a.1;
            if b.0 <= r2 {
                close(a.0, b.0, 1e-4)
            } else {
                a.0 > r2 * (1.0 - 1e-4)
            }
        })
        .assert_all();
        let gi: Vec<u32> = g.iter().map(|x| x.0.item).collect();
        let ci: Vec<u32> = c.iter().map(|x| x.0.item).collect();
        compare(&format!("{samples:?} nn item"), &gi, &ci, |a, b| a == b).assert_fraction(0.995);
        let gp: Vec<u64> = g.iter().map(|x| x.1).collect();
        let cp: Vec<u64> = c.iter().map(|x| x.1).collect();
        compare(&format!("{samples:?} nn pairs"), &gp, &cp, |a, b| a == b).assert_fraction(0.995);
        let brute: u64 = gp.iter().step_by(1).sum();
        assert!(brute > 0);
    }
}

/// A brute-force corrector run longer than lavapipe's shader loop cap (1000 points × 1000
/// samples × 31 evaluations ≈ 3.1e7 loop iterations per workgroup): on a software adapter the
/// kernel is split into segments that save and restore their state, and must still match the
/// CPU and itself bit for bit.
fn segmented_brute_force_corrector_matches_cpu() {
    let Some(gpu) = gpu_backend() else { return };
    let lib = library();
    let inst = instances(&lib, 2, 1000, 0.2, 11);
    let batch = correction_batch(&lib, &inst);
    let params = vec![
        CorrectorParams {
            max_iterations: 30,
            tolerance: 0.0,
            ..CorrectorParams::non_robust()
        };
        lib.models.len()
    ];
    let g = gpu.correct(&lib, &params, &batch).unwrap();
    let c = CpuBackend.correct(&lib, &params, &batch).unwrap();
    for (i, (a, b)) in g.iter().zip(&c).enumerate() {
        assert_eq!(a.iterations, 30, "instance {i}");
        assert_eq!(a.pairs, b.pairs, "instance {i}");
        let angle = a.pose.rotation_angle_to(&b.pose);
        assert!(angle <= 1e-3, "instance {i}: {angle} rad");
        let d = lib.models[inst[i].model].diameter;
        assert!(
            (a.pose.translation - b.pose.translation).length() <= 1e-3 * d,
            "instance {i}"
        );
    }
    let again = gpu.correct(&lib, &params, &batch).unwrap();
    assert_eq!(again, g);
}

fn corrector_iterations_keypoints_and_stopping_rules_match_cpu_with_mirrored_estimates() {
    let Some(gpu) = gpu_backend() else { return };
    let lib = library();
    let mut inst = instances(&lib, 36, POINTS, 0.2, 17);
    // Every third instance: keypoints mirrored through the plane x = t_x, so the first Kabsch
    // fits have d = −1 (the shader's reflection branch of the gradient).
    let mut mirrored = 0;
    for (i, it) in inst.iter_mut().enumerate() {
        if i % 3 == 1 && it.twist == Twist::None {
            let tx = it.pose.translation.x;
            it.keypoints.iter_mut().for_each(|k| k.x = 2.0 * tx - k.x);
            mirrored += 1;
        }
    }
    assert!(mirrored >= 6);
    let batch = correction_batch(&lib, &inst);
    for (name, base) in [
        ("absolute stop", CorrectorParams::default()),
        (
            "relative stop",
            CorrectorParams {
                tolerance: 1e-3,
                stop: certipose::corrector::StopRule::Relative,
                ..Default::default()
            },
        ),
    ] {
        let params = vec![base; lib.models.len()];
        let g = gpu.correct(&lib, &params, &batch).unwrap();
        let c = CpuBackend.correct(&lib, &params, &batch).unwrap();
        let iters = compare(
            &format!("{name}: iterations and convergence"),
            &g.iter()
                .map(|x| (x.iterations, x.converged))
                .collect::<Vec<_>>(),
            &c.iter()
                .map(|x| (x.iterations, x.converged))
                .collect::<Vec<_>>(),
            |a, b| a.0.abs_diff(b.0) <= 1 && a.1 == b.1,
        );
        iters.assert_fraction(0.97);
        let same = g
            .iter()
            .zip(&c)
            .filter(|(a, b)| a.iterations == b.iterations)
            .count();
        assert!(
            same * 10 >= g.len() * 9,
            "{name}: only {same} identical iteration counts"
        );
        let kp: Vec<f32> = g
            .iter()
            .zip(&c)
            .zip(&inst)
            .map(|((a, b), i)| {
                a.keypoints
                    .iter()
                    .zip(&b.keypoints)
                    .map(|(x, y)| (*x - *y).length())
                    .fold(0.0f32, f32::max)
                    / lib.models[i.model].diameter
            })
            .collect();
        compare(
            &format!("{name}: corrected keypoints / D"),
            &kp,
            &vec![0.0; kp.len()],
            |a, _| *a <= 1e-3,
        )
        .assert_fraction(0.97);
        let rot: Vec<f32> = g
            .iter()
            .zip(&c)
            .map(|(a, b)| a.pose.rotation_angle_to(&b.pose))
            .collect();
        compare(
            &format!("{name}: rotation (rad)"),
            &rot,
            &vec![0.0; rot.len()],
            |a, _| *a <= 1e-3,
        )
        .assert_fraction(0.97);
        // The stopping rule fired for most instances on both backends (not a max-iterations run).
        assert!(
            c.iter().filter(|x| x.converged).count() * 2 >= c.len(),
            "{name}"
        );
    }
}

/// The multi-start corrector drives the backend's corrector and nearest-neighbour batches
/// through the same host code on both backends: the GPU's poses must match the CPU's, on
/// instances including the adversarial ones, and be bit-identical from run to run.
fn multistart_corrector_matches_cpu() {
    use certipose::multistart::{correct_multistart, MultistartParams};
    let Some(gpu) = gpu_backend() else { return };
    let lib = library();
    // 12 instances × 13 starts × 200 points × ≤ 60 iterations plus the converge and TLS
    // stages: ~2e7 distance evaluations through the grid.
    let inst = instances(&lib, 12, 200, 0.05, 41);
    let batch = correction_batch(&lib, &inst);
    let base = vec![CorrectorParams::default(); lib.models.len()];
    let params = MultistartParams {
        probe_points: 120,
        ..Default::default()
    };
    let g = correct_multistart(&gpu, &lib, &base, &params, &batch).unwrap();
    let c = correct_multistart(&CpuBackend, &lib, &base, &params, &batch).unwrap();
    let again = correct_multistart(&gpu, &lib, &base, &params, &batch).unwrap();
    assert_eq!(g, again, "GPU multistart is not deterministic");
    let err: Vec<(f32, f32)> = g
        .iter()
        .zip(&c)
        .zip(&inst)
        .map(|((a, b), i)| {
            let d = lib.models[i.model].diameter;
            (
                (a.pose.translation - b.pose.translation).length() / d,
                a.pose.rotation_angle_to(&b.pose),
            )
        })
        .collect();
    // The starts' winners may differ where two objectives tie within f32 noise (then the two
    // backends refine different, equally good minima): require close agreement on most
    // instances, and the same number of accurate poses (ADD-S < 0.05·D against the truth)
    // within one.
    compare("multistart pose (t/D, rad)", &err, &err, |a, _| {
        a.0 < 2e-3 && a.1 < 2e-3
    })
    .assert_fraction(0.75);
    let accurate = |out: &[certipose::corrector::Correction]| {
        out.iter()
            .zip(&inst)
            .filter(|(o, i)| {
                let m = &lib.models[i.model];
                i.twist == gpu_support::Twist::None && m.add_s(&o.pose, &i.pose) < 0.05 * m.diameter
            })
            .count() as i64
    };
    let (ag, ac) = (accurate(&g), accurate(&c));
    assert!(
        (ag - ac).abs() <= 1 && ag >= 4,
        "accurate: gpu {ag}, cpu {ac}"
    );
    for (a, b) in g.iter().zip(&c) {
        assert_eq!(a.keypoints.len(), b.keypoints.len());
        assert!(a.iterations > 13, "every start counts its iterations");
    }
}

/// The divergence rule flags the same instances on both backends: none at the default step, all
/// at lr 0.5 (NaN or F ≈ 1e13), and under the test's step sizes in between the same set; the
/// rule sees the kernel's F at Δ = 0 exactly as the CPU loop's. `correction::correct` then keeps
/// the input pose of a diverged instance.
fn divergence_is_flagged_alike_on_both_backends() {
    use certipose::correction::{correct, Instance, Settings};
    use certipose::corrector::{IcpParams, Method};
    use certipose::multistart::MultistartParams;
    let Some(gpu) = gpu_backend() else { return };
    let lib = library();
    let inst = instances(&lib, 24, 160, 0.2, 11);
    let batch = correction_batch(&lib, &inst);
    let mut flagged = Vec::new();
    for lr in [0.1f32, 0.2, 0.5] {
        let params = vec![
            CorrectorParams {
                lr,
                ..Default::default()
            };
            lib.models.len()
        ];
        let g = gpu.correct(&lib, &params, &batch).unwrap();
        let c = CpuBackend.correct(&lib, &params, &batch).unwrap();
        let fg: Vec<bool> = g.iter().map(|x| x.diverged).collect();
        let fc: Vec<bool> = c.iter().map(|x| x.diverged).collect();
        assert_eq!(fg, fc, "lr {lr}: the backends flag different instances");
        flagged.push(fc.iter().filter(|&&d| d).count());
    }
    assert_eq!(flagged[0], 0, "the default step never diverges here");
    assert_eq!(
        flagged[2],
        inst.len(),
        "lr 0.5 diverges everywhere: {flagged:?}"
    );

    // Through the one correction path, robust and multistart alike: flagged, input pose kept.
    let params = vec![
        CorrectorParams {
            lr: 0.5,
            ..Default::default()
        };
        lib.models.len()
    ];
    let certs = vec![CertificateParams::default(); lib.models.len()];
    let instances: Vec<Instance> = inst
        .iter()
        .map(|i| Instance {
            model: i.model,
            points: &i.points,
            keypoints: &i.keypoints,
            view: None,
        })
        .collect();
    for method in [Method::Robust, Method::Multistart] {
        let settings = Settings {
            method,
            corrector: &params,
            certificate: &certs,
            multistart: &MultistartParams::default(),
            icp: &IcpParams::default(),
        };
        for backend in [&gpu as &dyn Backend, &CpuBackend] {
            let out = correct(backend, &lib, &settings, &instances).unwrap();
            for (o, i) in out.iter().zip(&inst) {
                assert!(o.diverged, "{method:?} on {}", backend.name());
                assert_eq!(o.keypoints, i.keypoints);
                let naive = certipose::corrector::naive_pose(&lib.models[i.model], &i.keypoints);
                assert_eq!(o.pose, naive);
            }
        }
    }
}

gpu_test_main!(
    gpu: [
        divergence_is_flagged_alike_on_both_backends,
        corrector_matches_cpu_and_is_deterministic,
        certificates_and_silhouettes_match_cpu,
        batched_nearest_neighbours_match_cpu,
        segmented_brute_force_corrector_matches_cpu,
        corrector_iterations_keypoints_and_stopping_rules_match_cpu_with_mirrored_estimates,
        multistart_corrector_matches_cpu,
    ]
);
