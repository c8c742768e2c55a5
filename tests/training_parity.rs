//! The training step on the GPU against its CPU twin: the loss-term kernel on random and
//! adversarial terms (all-outlier clouds, empty clouds, supervisors far away so the exact
//! search falls back to brute force), bit-identical GPU reruns, and whole training steps
//! (K = 3, keypoint and pose estimators, mirrored keypoints whose Kabsch fits are reflected).
//! Runs on lavapipe; skips without an adapter unless CERTIPOSE_REQUIRE_GPU=1.

mod gpu_support;

use certipose::backend::{Backend, CpuBackend};
use certipose::batch::Csr;
use certipose::certificate::CertificateParams;
use certipose::corrector::CorrectorParams;
use certipose::ensemble::terms::{LossTerm, LossTermBatch, Queries, TermValue, Wrt};
use certipose::math::{kabsch, Pose, Rng};
use certipose::synth::instance::SimulationParams;
use certipose::synth::training_batch::{simulated_batch, SimulatedEstimator};
use certipose::training::{training_step, EstimateInput, GradientRule, TrainingParams};
use glam::{Mat3, Vec3};
use gpu_support::{close, compare, gpu_backend, instances, library, Twist};

fn mat_close(a: Mat3, b: Mat3, eps: f32) -> bool {
    let (a, b) = (a.to_cols_array(), b.to_cols_array());
    let scale = a.iter().chain(&b).fold(0.0f32, |m, x| m.max(x.abs()));
    a.iter()
        .zip(&b)
        .all(|(x, y)| (x - y).abs() <= eps * scale.max(1e-6))
}

fn vec_close(a: Vec3, b: Vec3, eps: f32) -> bool {
    (a - b).abs().max_element() <= eps * a.abs().max(b.abs()).max_element().max(1e-6)
}

fn term_close(g: &TermValue, c: &TermValue) -> bool {
    close(g.value, c.value, 1e-4)
        && vec_close(g.g_t, c.g_t, 1e-3)
        && mat_close(g.g_r, c.g_r, 1e-3)
        && g.pairs == c.pairs
}

fn loss_terms_match_cpu_and_are_deterministic() {
    let Some(gpu) = gpu_backend() else { return };
    let lib = library();
    let inst = instances(&lib, 24, 300, 0.2, 11);
    let mut rng = Rng::new(5);
    let mut batch = LossTermBatch {
        terms: Vec::new(),
        points: Csr::default(),
    };
    let mut outliers = 0;
    for (i, it) in inst.iter().enumerate() {
        if it.twist == Twist::AllOutliers {
            outliers += 1;
        }
        let row = batch.points.len() as u32;
        batch.points.push(&it.points);
        let d = lib.models[it.model].diameter;
        // A nearby estimate (grid answers) and a far one (exact search falls back to brute).
        let near = Pose::new(
            Mat3::from_axis_angle(rng.unit_vector(), 0.05) * it.pose.rotation,
            it.pose.translation + rng.in_cube(0.02 * d),
        );
        let far = Pose::new(
            Mat3::from_axis_angle(rng.unit_vector(), 1.5) * it.pose.rotation,
            it.pose.translation + Vec3::new(0.6 * d, 0.0, 0.0),
        );
        let other = if i % 2 == 0 { near } else { far };
        let m = it.model as u32;
        let term = |queries, source, search, truncation, wrt| LossTerm {
            model: m,
            queries,
            source,
            search,
            truncation,
            wrt,
        };
        let pts = Queries::Points { row };
        batch.terms.extend([
            term(pts, Pose::IDENTITY, it.pose, 0.1, Wrt::Search),
            term(pts, Pose::IDENTITY, other, f32::INFINITY, Wrt::Search),
            term(Queries::Samples, other, it.pose, f32::INFINITY, Wrt::Source),
            term(Queries::Samples, it.pose, other, f32::INFINITY, Wrt::Search),
            term(Queries::Samples, other, it.pose, 0.05, Wrt::Source),
        ]);
    }
    // An observation without points: value and derivative 0.
    let row = batch.points.len() as u32;
    batch.points.push(&[]);
    batch.terms.push(LossTerm {
        model: 0,
        queries: Queries::Points { row },
        source: Pose::IDENTITY,
        search: inst[0].pose,
        truncation: 0.1,
        wrt: Wrt::Search,
    });
    assert!(outliers >= 2);
    let cpu = CpuBackend.loss_terms(&lib, &batch).unwrap();
    let g1 = gpu.loss_terms(&lib, &batch).unwrap();
    let g2 = gpu.loss_terms(&lib, &batch).unwrap();
    compare("loss terms", &g1, &cpu, term_close).assert_all();
    assert_eq!(g1, g2, "two GPU runs differ");
    let last = g1.last().unwrap();
    assert_eq!(
        (last.value, last.g_t, last.g_r),
        (0.0, Vec3::ZERO, Mat3::ZERO)
    );
    // The far terms did need the brute-force fallback: more pairs than any grid list.
    assert!(cpu.iter().any(|v| v.pairs > 300 * 1000));
}

fn training_step_matches_cpu_with_reflected_fits() {
    let Some(gpu) = gpu_backend() else { return };
    let lib = library();
    let sim = SimulationParams {
        outlier_rate: 0.05,
        max_points: 250,
        ..Default::default()
    };
    let est = |pose_only, sigma| SimulatedEstimator { pose_only, sigma };
    let (mut batch, truths) = simulated_batch(
        &lib,
        8,
        &[est(false, 0.05), est(true, 0.3), est(false, 0.05)],
        &sim,
        21,
    )
    .unwrap();
    // Estimator 2 sees mirrored keypoints on every other observation.
    for (o, truth) in truths.iter().enumerate().filter(|(o, _)| o % 2 == 0) {
        if let EstimateInput::Keypoints(k) = &mut batch.estimates[2][o] {
            k.iter_mut()
                .for_each(|p| p.x = 2.0 * truth.translation.x - p.x);
        }
    }
    let cert = vec![CertificateParams::default(); lib.models.len()];
    for (name, corrector) in [
        ("corrector at its defaults", CorrectorParams::default()),
        (
            "corrector frozen",
            CorrectorParams {
                max_iterations: 0,
                ..Default::default()
            },
        ),
    ] {
        let corrector = vec![corrector; lib.models.len()];
        let params = TrainingParams {
            rule: GradientRule::StraightThrough,
            weight: 1.0,
            ..Default::default()
        };
        let c = training_step(&CpuBackend, &lib, &corrector, &cert, &batch, &params).unwrap();
        let g = training_step(&gpu, &lib, &corrector, &cert, &batch, &params).unwrap();
        let mut reflected = 0;
        let mut certified = 0;
        let mut worst = 0.0f32;
        for k in 0..batch.estimators() {
            for o in 0..batch.len() {
                let (ge, ce) = (&g.estimates[k][o], &c.estimates[k][o]);
                let model = &lib.models[batch.model[o] as usize];
                let y: Vec<Vec3> = ce
                    .correction
                    .keypoints
                    .iter()
                    .map(|p| *p / model.diameter)
                    .collect();
                reflected += kabsch(&model.keypoints_normalized, &y).is_reflected() as usize;
                certified += ce.certificate.oc as usize;
                let what = format!("{name}: estimator {k}, observation {o}");
                assert_eq!(ge.certificate.oc, ce.certificate.oc, "{what}: certificate");
                assert!(
                    close(ge.loss, ce.loss, 2e-3),
                    "{what}: loss {} vs {}",
                    ge.loss,
                    ce.loss
                );
                let scale = ce
                    .grad_keypoints
                    .iter()
                    .map(|v| v.abs().max_element())
                    .fold(0.0f32, f32::max);
                let diff = ge
                    .grad_keypoints
                    .iter()
                    .zip(&ce.grad_keypoints)
                    .map(|(a, b)| (*a - *b).abs().max_element())
                    .fold(0.0f32, f32::max);
                worst = worst.max(diff / scale.max(1e-6));
                assert!(
                    diff <= 2e-2 * scale + 2e-6,
                    "{what}: gradient differs by {diff:.3e} (max |g| {scale:.3e})"
                );
                assert_eq!(ge.grad_pose.is_some(), ce.grad_pose.is_some());
            }
        }
        eprintln!(
            "{name}: {certified} certified, {reflected} reflected fits; worst GPU–CPU gradient \
             difference {worst:.2e} of max |g|"
        );
        assert!(certified >= 6, "{name}: only {certified} certified");
        // Under the running corrector the mirrored estimates start from reflected fits (the
        // corrector's reflection branch) and end unmirrored; frozen, their fits stay reflected
        // (the training VJP's reflection branch).
        if corrector[0].max_iterations == 0 {
            assert!(reflected >= 2, "{name}: only {reflected} reflected fits");
        }
    }
}

gpu_test_main!(
    gpu: [
        loss_terms_match_cpu_and_are_deterministic,
        training_step_matches_cpu_with_reflected_fits,
    ]
);
