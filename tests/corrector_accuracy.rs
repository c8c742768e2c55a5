//! The corrector's claims on simulated instances (paper §VI-A noise model): the robust
//! corrector beats Naive and the non-robust corrector under 20% outliers, certified instances
//! are accurate, and the candidate grid gives the brute-force result at a fraction of the cost.

mod common;

use certipose::certificate::{certify, CertificateParams};
use certipose::corrector::{correct, naive_pose, CorrectorParams};
use certipose::math::Pose;
use certipose::nn::{nearest_one_brute, NnMethod};
use certipose::synth::instance::{simulate_instance, SimulationParams};

/// Outcome of one method over a set of instances.
#[derive(Default)]
struct Tally {
    accurate: u32,
    sum_normalized: f32,
}

impl Tally {
    fn add(&mut self, adds: f32, diameter: f32) {
        self.accurate += (adds < 0.05 * diameter) as u32;
        self.sum_normalized += adds / diameter;
    }
}

struct Outcome {
    total: u32,
    naive: Tally,
    non_robust: Tally,
    robust: Tally,
    certified: u32,
    certified_accurate: u32,
}

fn run(sim: &SimulationParams, cert: &CertificateParams, per_model: u64, seed: u64) -> Outcome {
    let lib = common::bundled_models();
    let robust = CorrectorParams::default();
    let non_robust = CorrectorParams::non_robust();
    let mut o = Outcome {
        total: 0,
        naive: Tally::default(),
        non_robust: Tally::default(),
        robust: Tally::default(),
        certified: 0,
        certified_accurate: 0,
    };
    for (mi, model) in lib.models.iter().enumerate() {
        for s in 0..per_model {
            let inst = simulate_instance(model, mi, sim, seed + 1000 * mi as u64 + s);
            let obs = &inst.observation;
            let r = correct(model, &obs.points, &inst.keypoints, &robust).unwrap();
            let nr = correct(model, &obs.points, &inst.keypoints, &non_robust).unwrap();
            let e_robust = model.add_s(&r.pose, &inst.truth);
            o.robust.add(e_robust, model.diameter);
            o.naive.add(
                model.add_s(&naive_pose(model, &inst.keypoints), &inst.truth),
                model.diameter,
            );
            o.non_robust
                .add(model.add_s(&nr.pose, &inst.truth), model.diameter);
            if certify(model, &obs.camera, &obs.mask, &obs.points, &r.pose, cert).oc {
                o.certified += 1;
                o.certified_accurate += (e_robust < 0.05 * model.diameter) as u32;
            }
            o.total += 1;
        }
    }
    let t = o.total as f32;
    let pct = |k: u32| 100.0 * k as f32 / t;
    println!(
        "σ = {}, outliers {:.0}%, {} instances: ADD-S accuracy@0.05D naive {:.1}%, non-robust {:.1}%, robust {:.1}%; \
         mean ADD-S/D naive {:.4}, non-robust {:.4}, robust {:.4}; certified {:.1}%, of which {:.1}% accurate",
        sim.sigma,
        100.0 * sim.outlier_rate,
        o.total,
        pct(o.naive.accurate),
        pct(o.non_robust.accurate),
        pct(o.robust.accurate),
        o.naive.sum_normalized / t,
        o.non_robust.sum_normalized / t,
        o.robust.sum_normalized / t,
        pct(o.certified),
        100.0 * o.certified_accurate as f32 / o.certified.max(1) as f32
    );
    o
}

#[test]
fn robust_corrector_beats_naive_and_non_robust_under_outliers() {
    // σ = 0.3, f = 0.8, 20% outliers, 1 mm noise. With 20% outliers at most 80% of the points
    // can be explained, so the default p = 0.9 cannot certify anything (by design: p = 0.9
    // assumes ≤ 10% outliers); p is a per-object setting, here 0.75 for the known rate.
    let sim = SimulationParams::default();
    let cert = CertificateParams {
        p_3d: 0.75,
        ..Default::default()
    };
    let o = run(&sim, &cert, 30, 0);
    assert!(o.total >= 100);
    assert!(
        o.robust.accurate >= o.naive.accurate,
        "robust {} vs naive {}",
        o.robust.accurate,
        o.naive.accurate
    );
    assert!(
        o.robust.sum_normalized < 0.8 * o.naive.sum_normalized,
        "mean ADD-S robust {} vs naive {}",
        o.robust.sum_normalized,
        o.naive.sum_normalized
    );
    assert!(o.robust.accurate >= o.non_robust.accurate + o.total / 10);
    assert!(o.certified >= 10, "only {} certified", o.certified);
    assert!(o.certified_accurate as f32 >= 0.9 * o.certified as f32);

    // At σ = 0.6 Naive fails often and the robust corrector does not.
    let o = run(&SimulationParams { sigma: 0.6, ..sim }, &cert, 15, 50_000);
    assert!(
        o.robust.accurate >= o.naive.accurate + o.total / 5,
        "robust {} vs naive {}",
        o.robust.accurate,
        o.naive.accurate
    );
}

#[test]
fn certified_estimates_are_accurate_with_default_thresholds() {
    let sim = SimulationParams {
        sigma: 0.4,
        outlier_rate: 0.05,
        ..Default::default()
    };
    let o = run(&sim, &CertificateParams::default(), 25, 90_000);
    assert!(o.certified >= 8, "only {} certified", o.certified);
    assert!(o.certified_accurate as f32 >= 0.95 * o.certified as f32);
}

#[test]
fn candidate_grid_gives_the_brute_force_correction() {
    let lib = common::bundled_models();
    let sim = SimulationParams::default();
    // Setting S1: n = 1000, m = 1000, exactly 100 iterations.
    let grid = CorrectorParams {
        tolerance: 0.0,
        ..Default::default()
    };
    let brute = CorrectorParams {
        nn: NnMethod::Brute,
        ..grid
    };
    let (mut pairs_grid, mut pairs_brute, mut n) = (0u64, 0u64, 0u64);
    for (mi, model) in lib.models.iter().enumerate() {
        assert!(model.grid().is_some(), "model {} has no grid", model.id);
        for s in 0..3 {
            let inst = simulate_instance(model, mi, &sim, 77 + s);
            let a = correct(model, &inst.observation.points, &inst.keypoints, &grid).unwrap();
            let b = correct(model, &inst.observation.points, &inst.keypoints, &brute).unwrap();
            assert_eq!(a.iterations, 100);
            assert_eq!(a.keypoints, b.keypoints, "model {} seed {s}", model.id);
            assert_eq!(a.objective, b.objective);
            // The inlier fraction is that of the returned pose: points within c̄·D of the
            // posed samples (up to points that rounding puts on the other side of c̄).
            let points = &inst.observation.points;
            let within = points
                .iter()
                .filter(|x| {
                    let q = a.pose.inverse_transform_point(**x) / model.diameter;
                    let nn = nearest_one_brute(&model.samples_normalized, q, &mut 0);
                    nn.distance_sq < grid.c_bar * grid.c_bar
                })
                .count();
            let expected = within as f32 / points.len() as f32;
            assert!(
                (a.inlier_fraction - expected).abs() <= 0.01 && expected > 0.5,
                "inlier fraction {} vs {expected}",
                a.inlier_fraction
            );
            pairs_grid += a.pairs;
            pairs_brute += b.pairs;
            n += 1;
        }
    }
    println!(
        "distance evaluations per instance (n ≈ 1000, m = 1000, 100 iterations): grid {}, brute force {}",
        pairs_grid / n,
        pairs_brute / n
    );
    assert!(
        pairs_grid / n <= 1_000_000,
        "grid used {} pairs per instance",
        pairs_grid / n
    );
}

/// A correction's bits: keypoints, pose, objective, iterations, inlier fraction, and its
/// flags.
fn correction_bits(c: &certipose::corrector::Correction) -> (Vec<u32>, bool, bool) {
    let mut v: Vec<u32> = c
        .keypoints
        .iter()
        .flat_map(|k| k.to_array())
        .map(f32::to_bits)
        .collect();
    v.extend(c.pose.rotation.to_cols_array().map(f32::to_bits));
    v.extend(c.pose.translation.to_array().map(f32::to_bits));
    v.extend([
        c.objective.to_bits(),
        c.iterations,
        c.inlier_fraction.to_bits(),
    ]);
    (v, c.converged, c.diverged)
}

/// The corrector compiled for each instruction set (`math::isa`) returns the baseline's bits:
/// keypoints, pose, objective, iterations and pair counts, with the grid and with brute force,
/// robust and not, at the baseline, AVX2 + FMA and AVX-512. A path this CPU lacks falls back to
/// the baseline; on a CPU without AVX2 every run takes the baseline and the test says so. The
/// pair counts are compared with the eight-lane loop's search memory off: with it, a query
/// answered from memory counts one distance instead of its list (the next test compares the
/// corrections with and without it).
#[test]
fn every_instruction_set_gives_the_same_correction_bits() {
    use certipose::corrector::{correct_on, correct_remembering};
    use certipose::math::isa::{detected, Isa};
    let lib = common::bundled_models();
    let sim = SimulationParams {
        outlier_rate: 0.3,
        ..SimulationParams::default()
    };
    if detected() == Isa::Baseline {
        println!("this CPU (or CERTIPOSE_SIMD) runs the baseline only: every run is the same code");
    }
    let bits = correction_bits;
    for params in [
        CorrectorParams::default(),
        CorrectorParams {
            nn: NnMethod::Brute,
            max_iterations: 20,
            ..Default::default()
        },
        CorrectorParams::non_robust(),
    ] {
        for (mi, model) in lib.models.iter().enumerate() {
            for s in 0..2 {
                let inst = simulate_instance(model, mi, &sim, 300 + s);
                let (x, y) = (&inst.observation.points, &inst.keypoints);
                let a = correct_on(Isa::Baseline, model, x, y, &params).unwrap();
                assert!(a.iterations > 0);
                // Each falls back to the baseline where this CPU lacks it.
                for isa in [Isa::Avx2Fma, Isa::Avx512] {
                    let b = correct_on(isa, model, x, y, &params).unwrap();
                    assert_eq!(
                        bits(&a),
                        bits(&b),
                        "{isa:?}: model {} seed {s} {params:?}",
                        model.id
                    );
                    let (c, _) = correct_remembering(isa, model, x, y, &params, false).unwrap();
                    assert_eq!(
                        (bits(&a), a.pairs),
                        (bits(&c), c.pairs),
                        "{isa:?}, no memory"
                    );
                }
            }
        }
    }
}

/// The eight-lane loop's search memory (`corrector::search_memory`) changes no correction:
/// keypoints, pose, objective, iterations, inlier fraction and flags are the bits of the same
/// loop searching every query, on every bundled model, on the simulated views, on the bench's
/// S1 clouds (whole-surface points, 20% outliers in a cube), and on adversarial ones: every
/// point an outlier, every point outside the grid, all keypoints at one point, keypoints far
/// off (long moves), clouds shorter than a block or not a whole number of blocks, points
/// duplicated (ties between equal queries), points on the model's samples (distance 0). And
/// it is used: on the simulated views and S1 most queries are answered from it. Runs the
/// AVX2 path where the CPU has AVX2 + FMA (also on a CPU with AVX-512, whose own loop does not
/// remember); elsewhere the two runs are the same code and the test says so.
#[test]
fn the_search_memory_changes_no_correction() {
    use certipose::corrector::correct_remembering;
    use certipose::math::isa::Isa;
    use certipose::math::Rng;
    use certipose::synth::instance::synth_instance;
    use glam::Vec3;
    let avx2 = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
    if !avx2 {
        println!("no AVX2 + FMA: the eight-lane loop does not run, both runs search");
    }
    let lib = common::bundled_models();
    let bits = correction_bits;
    let mut rng = Rng::new(77);
    let (mut answered, mut searched) = (0u64, 0u64);
    for (mi, model) in lib.models.iter().enumerate() {
        let d = model.diameter;
        let view = simulate_instance(model, mi, &SimulationParams::default(), 40 + mi as u64);
        let (pose, s1_points, s1_keypoints) = synth_instance(model, &mut rng, 1000, 0.2, 0.05);
        let x = view.observation.points.clone();
        let y = view.keypoints.clone();
        let centre = pose.translation;
        let mut cases: Vec<(&str, Vec<Vec3>, Vec<Vec3>, bool)> = vec![
            ("view", x.clone(), y.clone(), true),
            ("S1", s1_points.clone(), s1_keypoints.clone(), true),
            (
                "all outliers",
                (0..500).map(|_| centre + rng.in_cube(3.0 * d)).collect(),
                s1_keypoints.clone(),
                false,
            ),
            (
                "outside the grid",
                (0..300)
                    .map(|_| centre + Vec3::splat(5.0 * d) + rng.in_cube(d))
                    .collect(),
                s1_keypoints.clone(),
                false,
            ),
            ("one keypoint", x.clone(), vec![y[0]; y.len()], false),
            (
                "keypoints far off",
                x.clone(),
                y.iter().map(|k| *k + rng.in_cube(2.0 * d)).collect(),
                false,
            ),
            ("shorter than a block", x[..7].to_vec(), y.clone(), false),
            ("blocks and a tail", x[..203].to_vec(), y.clone(), false),
            (
                "duplicated points",
                x.iter().flat_map(|p| [*p, *p]).take(600).collect(),
                y.clone(),
                false,
            ),
            (
                "on the samples",
                model
                    .dense_samples
                    .iter()
                    .map(|p| pose.transform_point(*p))
                    .collect(),
                s1_keypoints.clone(),
                false,
            ),
        ];
        cases.retain(|(_, p, _, _)| !p.is_empty());
        for (what, points, keypoints, counted) in &cases {
            for params in [CorrectorParams::default(), certipose::bench::s1_params()] {
                let run = |remember| {
                    correct_remembering(Isa::Avx2Fma, model, points, keypoints, &params, remember)
                        .unwrap()
                };
                let ((searching, none), (remembering, counts)) = (run(false), run(true));
                assert_eq!(none, [0, 0]);
                assert_eq!(
                    bits(&searching),
                    bits(&remembering),
                    "model {} {what} {params:?}",
                    model.id
                );
                if *counted {
                    answered += counts[0];
                    searched += counts[1];
                }
            }
        }
    }
    if avx2 {
        let share = answered as f64 / (answered + searched) as f64;
        println!(
            "answered from memory: {:.1}% of {} queries",
            100.0 * share,
            answered + searched
        );
        assert!(share > 0.6, "{answered} answered, {searched} searched");
    }
}

#[test]
fn true_poses_of_clean_clouds_are_certified() {
    let lib = common::bundled_models();
    let sim = SimulationParams {
        outlier_rate: 0.0,
        ..Default::default()
    };
    for (mi, model) in lib.models.iter().enumerate() {
        for s in 0..5 {
            let inst = simulate_instance(model, mi, &sim, 300 + s);
            let o = &inst.observation;
            let c = certify(
                model,
                &o.camera,
                &o.mask,
                &o.points,
                &inst.truth,
                &CertificateParams::default(),
            );
            assert!(
                c.oc,
                "model {} view {s}: true pose not certified: {c:?}",
                model.id
            );
        }
    }
}

#[test]
fn ensemble_losses_vanish_at_the_truth_and_grow_with_error() {
    use certipose::ensemble::{loss_self, loss_sup};
    use certipose::math::Pose;
    let lib = common::bundled_models();
    let model = &lib.models[3];
    let sim = SimulationParams {
        outlier_rate: 0.0,
        point_noise_mm: 0.0,
        ..Default::default()
    };
    let inst = simulate_instance(model, 3, &sim, 5);
    let t = inst.truth;
    let off = Pose::new(
        t.rotation,
        t.translation + glam::Vec3::ONE.normalize() * 0.1 * model.diameter,
    );
    assert!(loss_sup(model, &t, &t) < 1e-10);
    let sup = loss_sup(model, &off, &t);
    // Shifting by 0.1·D moves every sample by 0.1 (normalized): the chamfer is at most 2·0.1².
    assert!(sup > 0.0 && sup <= 2.0 * 0.1f32.powi(2) + 1e-6, "{sup}");
    let at_truth = loss_self(model, &inst.observation.points, &t, 0.1);
    // Not 0: the 1000 dense samples are ~0.02·D apart, so even exact points sit between them.
    assert!(at_truth < 1e-3, "{at_truth}");
    let shifted = loss_self(model, &inst.observation.points, &off, 0.1);
    assert!(shifted > 3.0 * at_truth, "{shifted} vs {at_truth}");
    // Symmetric, and far poses (beyond the grid's radius) are exact too: a shift by 0.5·D
    // moves every sample by 0.5, so the chamfer is at most 2·0.5².
    assert!((loss_sup(model, &t, &off) - sup).abs() <= 1e-6);
    let far = Pose::new(
        t.rotation,
        t.translation + glam::Vec3::X * 0.5 * model.diameter,
    );
    let far_sup = loss_sup(model, &far, &t);
    assert!(
        far_sup > 10.0 * sup && far_sup <= 2.0 * 0.25 + 1e-5,
        "{far_sup}"
    );
}

/// `per_model` simulated views of every model (seeds `seed + 100·model + view`) as one
/// correction batch, with each instance's true pose and model index.
fn simulated_batch(
    lib: &certipose::model::ModelLibrary,
    sim: &SimulationParams,
    seed: u64,
    per_model: u64,
) -> (certipose::batch::CorrectionBatch, Vec<Pose>, Vec<usize>) {
    let mut batch = certipose::batch::CorrectionBatch::new();
    let (mut truth, mut model) = (Vec::new(), Vec::new());
    for (mi, m) in lib.models.iter().enumerate() {
        for s in 0..per_model {
            let inst = simulate_instance(m, mi, sim, seed + 100 * mi as u64 + s);
            batch
                .push(lib, mi, &inst.observation.points, &inst.keypoints)
                .unwrap();
            truth.push(inst.truth);
            model.push(mi);
        }
    }
    (batch, truth, model)
}

/// Beyond the paper: at σ = 1.2 with 5% outliers the multi-start corrector (13 starts, run to
/// convergence, TLS refinement) is more often accurate than the robust corrector with the
/// code's stopping rule and than Naive + ICP, and its mean error is lower.
#[test]
fn multistart_beats_robust_and_icp_at_high_noise() {
    use certipose::backend::CpuBackend;
    use certipose::corrector::{icp, IcpParams};
    use certipose::multistart::{correct_multistart, MultistartParams};
    let lib = common::bundled_models();
    let sim = SimulationParams {
        sigma: 1.2,
        outlier_rate: 0.05,
        max_points: 500,
        ..Default::default()
    };
    let (batch, truth, _) = simulated_batch(&lib, &sim, 7000, 10);
    let base = vec![CorrectorParams::default(); lib.models.len()];
    let ms = correct_multistart(
        &CpuBackend,
        &lib,
        &base,
        &MultistartParams::default(),
        &batch,
    )
    .unwrap();
    let (mut t_ms, mut t_robust, mut t_icp) =
        (Tally::default(), Tally::default(), Tally::default());
    for i in 0..batch.len() {
        let m = &lib.models[batch.model[i] as usize];
        let (points, kp) = (batch.points_of(i), batch.keypoints_of(i));
        let robust = correct(m, points, kp, &CorrectorParams::default()).unwrap();
        let icp_pose = icp(m, points, naive_pose(m, kp), &IcpParams::default());
        t_ms.add(m.add_s(&ms[i].pose, &truth[i]), m.diameter);
        t_robust.add(m.add_s(&robust.pose, &truth[i]), m.diameter);
        t_icp.add(m.add_s(&icp_pose, &truth[i]), m.diameter);
    }
    let n = batch.len() as f32;
    println!(
        "σ = 1.2, {n} instances: accuracy@0.05D multistart {}, robust {}, ICP {}; mean ADD-S/D {:.4}, {:.4}, {:.4}",
        t_ms.accurate, t_robust.accurate, t_icp.accurate,
        t_ms.sum_normalized / n, t_robust.sum_normalized / n, t_icp.sum_normalized / n
    );
    assert!(t_ms.accurate > t_robust.accurate && t_ms.accurate > t_icp.accurate);
    assert!(t_ms.accurate as f32 >= 0.85 * n);
    assert!(
        t_ms.sum_normalized < t_robust.sum_normalized && t_ms.sum_normalized < t_icp.sum_normalized
    );
}

#[test]
fn naive_pose_inverts_keypoints_from_pose() {
    use certipose::corrector::keypoints_from_pose;
    use certipose::math::{Pose, Rng};
    let lib = common::bundled_models();
    let mut rng = Rng::new(21);
    for model in &lib.models {
        for _ in 0..10 {
            let truth = Pose::new(rng.rotation(), rng.in_cube(200.0) + glam::Vec3::Z * 800.0);
            let y = keypoints_from_pose(model, &truth);
            assert_eq!(y.len(), model.keypoints.len());
            for (b, y) in model.keypoints.iter().zip(&y) {
                assert!((truth.transform_point(*b) - *y).length() < 1e-3);
            }
            let naive = naive_pose(model, &y);
            assert!(naive.rotation_angle_to(&truth) < 1e-4, "model {}", model.id);
            assert!(
                (naive.translation - truth.translation).length() < 1e-3 * model.diameter,
                "model {}",
                model.id
            );
        }
    }
}

/// A check that knows the truth: passes poses within 0.05·D ADD-S of it, scores by closeness.
struct Oracle<'a> {
    lib: &'a certipose::model::ModelLibrary,
    model: Vec<usize>,
    truth: Vec<Pose>,
    /// `Some(b)`: pass (or fail) everything, score everything alike.
    always: Option<bool>,
    /// Fail exactly these poses (one per instance), pass the others.
    reject: Option<Vec<Pose>>,
    calls: std::cell::Cell<usize>,
}

impl certipose::multistart::PoseCheck for Oracle<'_> {
    fn check(&self, candidates: &[(usize, Pose)]) -> certipose::Result<Vec<bool>> {
        self.calls.set(self.calls.get() + 1);
        Ok(candidates
            .iter()
            .map(|(i, p)| {
                let m = &self.lib.models[self.model[*i]];
                if let Some(r) = &self.reject {
                    return r[*i] != *p;
                }
                self.always
                    .unwrap_or(m.add_s(p, &self.truth[*i]) < 0.05 * m.diameter)
            })
            .collect())
    }

    fn score(&self, candidates: &[(usize, Pose)], _eps: f32) -> certipose::Result<Vec<f32>> {
        Ok(candidates
            .iter()
            .map(|(i, p)| {
                let m = &self.lib.models[self.model[*i]];
                match self.always {
                    Some(_) => 0.5,
                    None => 1.0 / (1.0 + m.add_s(p, &self.truth[*i]) / m.diameter),
                }
            })
            .collect())
    }

    /// Where the check passes, the score (`always`: all alike).
    fn agreement(&self, candidates: &[(usize, Pose)]) -> certipose::Result<Vec<Option<f32>>> {
        let passed = self.check(candidates)?;
        let scores = self.score(candidates, 0.0)?;
        Ok(passed
            .into_iter()
            .zip(scores)
            .map(|(ok, s)| ok.then_some(s))
            .collect())
    }
}

/// The multi-start corrector's pose check: a winner that passes is kept as it is; one that
/// fails is replaced by an alternate that passes; with a check that passes (or fails)
/// everything the poses are those of the unchecked corrector. (Simulated full views rarely
/// have a wrong basin that fits better than the truth, so whether alternates fix real
/// failures is measured on synth views: docs/RESULTS.md.)
#[test]
fn multistart_check_replaces_only_failing_winners() {
    use certipose::backend::CpuBackend;
    use certipose::multistart::{correct_multistart, correct_multistart_checked, MultistartParams};
    let lib = common::bundled_models();
    let sim = SimulationParams {
        sigma: 2.0,
        outlier_rate: 0.1,
        max_points: 400,
        ..Default::default()
    };
    let (batch, truth, model) = simulated_batch(&lib, &sim, 9100, 8);
    let base = vec![CorrectorParams::default(); lib.models.len()];
    // The near-symmetric turns are the last stage: off here, tested below.
    let params = MultistartParams {
        cascade: false,
        turns: 0.0,
        ..Default::default()
    };
    let plain = correct_multistart(&CpuBackend, &lib, &base, &params, &batch).unwrap();
    let oracle = |always, reject| Oracle {
        lib: &lib,
        model: model.clone(),
        truth: truth.clone(),
        always,
        reject,
        calls: Default::default(),
    };
    for always in [true, false] {
        let check = oracle(Some(always), None);
        let same =
            correct_multistart_checked(&CpuBackend, &lib, &base, &params, &batch, Some(&check))
                .unwrap();
        for (a, b) in plain.iter().zip(&same) {
            assert_eq!(a.pose, b.pose, "always {always}");
            assert_eq!(a.objective, b.objective);
            // Failing winners cost their alternates' work; passing ones cost nothing more.
            if always {
                assert_eq!(a.iterations, b.iterations);
            } else {
                assert!(b.iterations > a.iterations);
            }
        }
        assert_eq!(check.calls.get(), if always { 1 } else { 2 });
    }
    // The cascade: ỹ's own result where it passes; the full search where it fails.
    let cascade = MultistartParams {
        turns: 0.0,
        ..Default::default()
    };
    assert!(cascade.cascade && !cascade.tls_from_start);
    let alone = MultistartParams {
        angles_deg: Vec::new(),
        ..params.clone()
    };
    let only_y = correct_multistart(&CpuBackend, &lib, &base, &alone, &batch).unwrap();
    for (always, expect, calls) in [(true, &only_y, 1), (false, &plain, 3)] {
        let check = oracle(Some(always), None);
        let got =
            correct_multistart_checked(&CpuBackend, &lib, &base, &cascade, &batch, Some(&check))
                .unwrap();
        for (a, b) in expect.iter().zip(&got) {
            assert_eq!(a.pose, b.pose, "cascade, always {always}");
        }
        assert_eq!(check.calls.get(), calls);
    }
    // With `tls_from_start`, ỹ's own result rejected: the TLS refinement from ỹ's own pose
    // passes and is kept, with only its TLS steps added (no full search); without it the
    // search runs.
    let with_tls = MultistartParams {
        tls_from_start: true,
        ..cascade.clone()
    };
    let check = oracle(None, Some(only_y.iter().map(|c| c.pose).collect()));
    let got = correct_multistart_checked(&CpuBackend, &lib, &base, &with_tls, &batch, Some(&check))
        .unwrap();
    assert_eq!(check.calls.get(), 2);
    for (a, b) in only_y.iter().zip(&got) {
        assert_ne!(a.pose, b.pose);
        assert!(b.iterations > a.iterations);
        assert!(b.iterations <= a.iterations + cascade.tls_iterations);
    }
    let check = oracle(None, Some(only_y.iter().map(|c| c.pose).collect()));
    let searched =
        correct_multistart_checked(&CpuBackend, &lib, &base, &cascade, &batch, Some(&check))
            .unwrap();
    assert!(check.calls.get() >= 2);
    for (a, b) in only_y.iter().zip(&searched) {
        assert!(b.iterations > a.iterations + cascade.tls_iterations);
    }
    // Every winner rejected: each instance takes an alternate (another basin) when it has one.
    let winners: Vec<Pose> = plain.iter().map(|c| c.pose).collect();
    let check = oracle(None, Some(winners.clone()));
    let other = correct_multistart_checked(&CpuBackend, &lib, &base, &params, &batch, Some(&check))
        .unwrap();
    let moved = other
        .iter()
        .zip(&winners)
        .filter(|(c, w)| c.pose != **w)
        .count();
    assert!(
        moved * 10 >= batch.len() * 9,
        "{moved} of {} replaced",
        batch.len()
    );
    let check = oracle(None, None);
    let checked =
        correct_multistart_checked(&CpuBackend, &lib, &base, &params, &batch, Some(&check))
            .unwrap();
    let accurate = |c: &certipose::corrector::Correction, i: usize| {
        let m = &lib.models[model[i]];
        m.add_s(&c.pose, &truth[i]) < 0.05 * m.diameter
    };
    let (mut failed, mut fixed) = (0, 0);
    for i in 0..batch.len() {
        if accurate(&plain[i], i) {
            assert_eq!(
                plain[i].pose, checked[i].pose,
                "instance {i}: a passing winner stays"
            );
        } else {
            failed += 1;
            fixed += accurate(&checked[i], i) as usize;
        }
    }
    println!(
        "multistart check: {failed} of {} winners inaccurate, {fixed} fixed by alternates",
        batch.len()
    );
    assert!(
        failed >= 2,
        "the set should be hard enough to test the alternates"
    );
}

/// The TLS refinement's point-to-plane step reaches a pose off by 2° and 0.01·D within a few
/// steps, where the point-to-point step (pairs with the 4000 certificate samples) is still
/// further off after the same number; both keep the truth where it is.
#[test]
fn tls_point_to_plane_converges_faster_than_point_to_point() {
    use certipose::corrector::refine::{tls_step, tls_step_plane};
    use glam::{Mat3, Vec3};
    let lib = common::bundled_models();
    for model in &lib.models {
        let d = model.diameter;
        let truth = Pose::new(
            Mat3::from_euler(glam::EulerRot::XYZ, 0.3, -0.5, 0.8),
            Vec3::new(20.0, -10.0, 4.0 * d),
        );
        // Observed: the dense samples (not the certificate samples) posed by the truth.
        let points: Vec<Vec3> = model
            .dense_samples
            .iter()
            .map(|p| truth.transform_point(*p))
            .collect();
        let index = model.certificate_index();
        let run = |plane: bool, start: Pose, steps: usize| {
            let mut pose = start;
            for _ in 0..steps {
                let nearest: Vec<_> = points
                    .iter()
                    .map(|x| {
                        let y = pose.inverse_transform_point(*x) / d;
                        index.nearest_one_exact(y, &mut 0)
                    })
                    .collect();
                let (next, _) = if plane {
                    tls_step_plane(model, &points, &nearest, 0.03, &pose)
                } else {
                    tls_step(model, &points, &nearest, 0.03)
                };
                pose = next.expect("enough pairs");
            }
            model.add_s(&pose, &truth) / d
        };
        let off = Pose::new(
            truth.rotation * Mat3::from_axis_angle(Vec3::new(1.0, 1.0, 0.0).normalize(), 0.035),
            truth.translation + Vec3::new(0.01 * d, 0.0, 0.0),
        );
        let start = model.add_s(&off, &truth) / d;
        let (plane, point) = (run(true, off, 4), run(false, off, 4));
        println!(
            "obj {}: start {start:.4}·D, after 4 steps point-to-plane {plane:.5}·D, point-to-point {point:.5}·D",
            model.id
        );
        assert!(
            plane < 0.2 * start && plane < 0.002,
            "obj {}: {plane}",
            model.id
        );
        assert!(plane < point, "obj {}: {plane} vs {point}", model.id);
        assert!(
            run(true, truth, 2) < 0.002,
            "obj {}: the truth moved",
            model.id
        );
    }
}

/// The clean, lightly noisy views the ICP tests start from (no outliers, 0.5 mm noise).
fn icp_views() -> SimulationParams {
    SimulationParams {
        outlier_rate: 0.0,
        point_noise_mm: 0.5,
        max_points: 600,
        ..Default::default()
    }
}

/// Mean distance of `points` to `model`'s certificate samples at `pose`, in diameters: what
/// ICP minimises, measured on samples denser than its own.
fn surface_distance(model: &certipose::model::CadModel, pose: &Pose, points: &[glam::Vec3]) -> f32 {
    let index = model.certificate_index();
    let sum: f32 = points
        .iter()
        .map(|x| {
            let q = pose.inverse_transform_point(*x) / model.diameter;
            index.nearest_one_exact(q, &mut 0).distance_sq.sqrt()
        })
        .sum();
    sum / points.len() as f32
}

/// Naive + ICP on its own: from poses 3° and 0.02·D off, ICP of clean surface points plus 30%
/// points moved 0.08·D toward the camera (beyond the 0.05·D correspondence distance, within
/// the grid's search radius) brings the clean points closer to the model. Over 3 views of each
/// bundled model, the excess of their mean distance to the posed model's (certificate)
/// samples over its value at the true pose falls to under 0.75 of the start's (0.71 measured:
/// 0.0050·D → 0.0036·D per view). An ICP that finds no correspondence (points not in the
/// model's normalised frame) keeps 1.0; one that lets the far points in is pulled toward the
/// camera. The distance to the surface, not the pose error, is what ICP can fix: on the can, a
/// shift along its axis is not observable from the side. On two views of the L bracket it ends
/// worse than it started: points moved along their rays by 0.08·D still lie within 0.05·D of
/// its thin arms (ICP onto the 1,000 corrector samples, before, measured 0.58 here but fell
/// behind Open3D on `benches/icp_open3d.py`'s sets). The comparisons with the other correctors
/// above hold even for an ICP that never moves.
#[test]
fn icp_refines_a_nearby_pose_and_leaves_far_points_out() {
    use certipose::corrector::{icp, IcpParams};
    use certipose::math::Rng;
    let lib = common::bundled_models();
    let sim = icp_views();
    let mut rng = Rng::new(11);
    let mut excess = (0f32, 0f32);
    for (mi, model) in lib.models.iter().enumerate() {
        let d = model.diameter;
        let residual = |pose: &Pose, points: &[glam::Vec3]| surface_distance(model, pose, points);
        for s in 0..3 {
            let inst = simulate_instance(model, mi, &sim, 500 + 10 * mi as u64 + s);
            let clean = &inst.observation.points;
            let points: Vec<glam::Vec3> = clean
                .iter()
                .enumerate()
                .map(|(i, x)| {
                    if i % 10 < 3 {
                        *x - 0.08 * d * x.normalize()
                    } else {
                        *x
                    }
                })
                .collect();
            let init = Pose::new(
                glam::Mat3::from_axis_angle(rng.unit_vector(), 3f32.to_radians())
                    * inst.truth.rotation,
                inst.truth.translation + rng.unit_vector() * 0.02 * d,
            );
            let refined = icp(model, &points, init, &IcpParams::default());
            let (before, after, truth) = (
                residual(&init, clean),
                residual(&refined, clean),
                residual(&inst.truth, clean),
            );
            // What the samples' spacing leaves at the truth is no error of ICP's.
            excess.0 += before - truth;
            excess.1 += after - truth;
            println!(
                "model {} view {s}: clean points' distance to the model {before:.4}·D -> {after:.4}·D (at the truth {truth:.4}·D)",
                model.id
            );
        }
    }
    assert!(
        excess.1 < 0.75 * excess.0,
        "excess distance summed over the views: {:.4}·D -> {:.4}·D",
        excess.0,
        excess.1
    );
}

/// Point-to-plane ICP at the default distance, and point-to-point at the paper's 0.3·D (whose
/// nearest samples come from the k-d tree: beyond the candidate grid's radius), each bring clean
/// views 3° and 0.02·D off nearer the model: the summed excess distance over 3 views of every
/// bundled model falls below half the start's.
#[test]
fn icp_point_to_plane_and_beyond_the_grid_radius_refine() {
    use certipose::corrector::{icp, IcpEstimation, IcpParams};
    use certipose::math::Rng;
    let lib = common::bundled_models();
    let sim = icp_views();
    let settings = [
        IcpParams {
            estimation: IcpEstimation::PointToPlane,
            ..Default::default()
        },
        IcpParams {
            max_correspondence: 0.3,
            ..Default::default()
        },
    ];
    for params in settings {
        let mut rng = Rng::new(13);
        let (mut before, mut after) = (0f32, 0f32);
        for (mi, model) in lib.models.iter().enumerate() {
            let d = model.diameter;
            for s in 0..3 {
                let inst = simulate_instance(model, mi, &sim, 900 + 10 * mi as u64 + s);
                let points = &inst.observation.points;
                let init = Pose::new(
                    glam::Mat3::from_axis_angle(rng.unit_vector(), 3f32.to_radians())
                        * inst.truth.rotation,
                    inst.truth.translation + rng.unit_vector() * 0.02 * d,
                );
                let truth = surface_distance(model, &inst.truth, points);
                before += surface_distance(model, &init, points) - truth;
                after +=
                    surface_distance(model, &icp(model, points, init, &params), points) - truth;
            }
        }
        println!("{params:?}: excess distance {before:.4}·D -> {after:.4}·D");
        assert!(
            after < 0.5 * before,
            "{params:?}: {before:.4}·D -> {after:.4}·D"
        );
    }
}

/// ICP stops on its rules, not before: from 0.04·D off (no outliers), 30 iterations bring the
/// clean points nearer the model than one does, summed over views of every bundled model
/// (a rule that stopped after the first step would tie); and with no point within the
/// correspondence distance (the cloud moved 3·D) it returns its start unchanged.
#[test]
fn icp_iterates_while_the_pose_moves_and_keeps_its_start_without_correspondences() {
    use certipose::corrector::{icp, IcpParams};
    use certipose::math::Rng;
    let lib = common::bundled_models();
    let sim = icp_views();
    let mut rng = Rng::new(12);
    let (mut one, mut thirty) = (0f32, 0f32);
    for (mi, model) in lib.models.iter().enumerate() {
        let d = model.diameter;
        let residual = |pose: &Pose, points: &[glam::Vec3]| surface_distance(model, pose, points);
        for s in 0..3 {
            let inst = simulate_instance(model, mi, &sim, 700 + 10 * mi as u64 + s);
            let points = &inst.observation.points;
            let init = Pose::new(
                inst.truth.rotation,
                inst.truth.translation + rng.unit_vector() * 0.04 * d,
            );
            let run = |iterations| {
                let p = IcpParams {
                    iterations,
                    ..Default::default()
                };
                residual(&icp(model, points, init, &p), points) - residual(&inst.truth, points)
            };
            one += run(1);
            thirty += run(30);

            // Every point 3·D away: no correspondence, the start comes back as it was.
            let far: Vec<glam::Vec3> = points
                .iter()
                .map(|x| *x + glam::Vec3::X * 3.0 * d)
                .collect();
            assert_eq!(icp(model, &far, init, &IcpParams::default()), init);
        }
    }
    println!("excess distance after 1 iteration {one:.4}·D, after 30 {thirty:.4}·D");
    assert!(
        thirty < 0.8 * one,
        "1 iteration {one:.4}·D, 30 iterations {thirty:.4}·D"
    );
}

/// Views of bundled model `id` with depth noise of `sigma_mm` along the viewing rays (a depth
/// sensor's) and the true keypoints as ỹ: the batch, the model index and the true poses.
fn views_with_depth_noise(
    lib: &certipose::model::ModelLibrary,
    id: u32,
    sigma_mm: f32,
    views: u64,
) -> (certipose::batch::CorrectionBatch, usize, Vec<Pose>) {
    dense_views_with_depth_noise(lib, id, sigma_mm, views, 1000)
}

/// [`views_with_depth_noise`] with at most `max_points` points per view.
fn dense_views_with_depth_noise(
    lib: &certipose::model::ModelLibrary,
    id: u32,
    sigma_mm: f32,
    views: u64,
    max_points: usize,
) -> (certipose::batch::CorrectionBatch, usize, Vec<Pose>) {
    let mi = lib
        .models
        .iter()
        .position(|m| m.id == id)
        .expect("a bundled model");
    let sim = SimulationParams {
        sigma: 0.0,
        outlier_rate: 0.0,
        point_noise_mm: 0.0,
        max_points,
        ..Default::default()
    };
    let mut batch = certipose::batch::CorrectionBatch::new();
    let mut truth = Vec::new();
    let mut rng = certipose::math::Rng::new(91);
    for s in 0..views {
        let inst = simulate_instance(&lib.models[mi], mi, &sim, 9100 + s);
        let points: Vec<glam::Vec3> = inst
            .observation
            .points
            .iter()
            .map(|x| *x + x.normalize() * sigma_mm * rng.normal())
            .collect();
        batch.push(lib, mi, &points, &inst.keypoints).unwrap();
        truth.push(inst.truth);
    }
    (batch, mi, truth)
}

/// Multistart's results on `batch` with `params`: ADD-S / D, and the shift of the model's
/// centre along the viewing ray / D (signed: + away from the camera).
fn errors_from_truth(
    lib: &certipose::model::ModelLibrary,
    views: &(certipose::batch::CorrectionBatch, usize, Vec<Pose>),
    params: &certipose::multistart::MultistartParams,
) -> (Vec<f32>, Vec<f32>) {
    use certipose::backend::CpuBackend;
    let base = vec![CorrectorParams::default(); lib.models.len()];
    let out = certipose::multistart::correct_multistart(&CpuBackend, lib, &base, params, &views.0)
        .unwrap();
    errors_of(lib, views, &out)
}

/// [`errors_from_truth`] of corrections already made.
fn errors_of(
    lib: &certipose::model::ModelLibrary,
    (_, mi, truth): &(certipose::batch::CorrectionBatch, usize, Vec<Pose>),
    out: &[certipose::corrector::Correction],
) -> (Vec<f32>, Vec<f32>) {
    let model = &lib.models[*mi];
    out.iter()
        .zip(truth)
        .map(|(c, t)| {
            let along = (c.pose.translation - t.translation).dot(t.translation.normalize());
            (
                model.add_s(&c.pose, t) / model.diameter,
                along / model.diameter,
            )
        })
        .unzip()
}

fn mean(e: &[f32]) -> f32 {
    e.iter().sum::<f32>() / e.len() as f32
}

/// The TLS refinement leaves points unpaired whose nearest sample faces away from the camera.
/// On the bundled mug (walls 3–6 mm thick) with 3 mm of depth noise along the viewing rays,
/// started from the true keypoints, pairing them with the inside of the wall pulls the result
/// toward the camera; left unpaired, the result stays closer on most views and on average.
#[test]
fn tls_refinement_ignores_the_far_side_of_thin_walls() {
    use certipose::multistart::MultistartParams;
    let lib = common::bundled_models();
    let views = views_with_depth_noise(&lib, 3, 3.0, 16);
    let (gated, gated_along) = errors_from_truth(&lib, &views, &MultistartParams::default());
    let (all, all_along) = errors_from_truth(
        &lib,
        &views,
        &MultistartParams {
            tls_back_facing: 1.0,
            ..Default::default()
        },
    );
    let closer = gated.iter().zip(&all).filter(|(g, a)| g < a).count();
    println!(
        "mug, 3 mm depth noise, from the truth: mean ADD-S/D {:.4} unpaired, {:.4} paired; closer on {closer} of {}; mean shift along the view {:.4}·D, {:.4}·D",
        mean(&gated),
        mean(&all),
        gated.len(),
        mean(&gated_along),
        mean(&all_along)
    );
    // Measured: −0.0062·D against −0.0171·D (toward the camera), ADD-S 0.0134 against 0.0182.
    assert!(
        mean(&gated_along).abs() < 0.5 * mean(&all_along).abs(),
        "{gated_along:?} vs {all_along:?}"
    );
    assert!(mean(&gated) < 0.9 * mean(&all), "{gated:?} vs {all:?}");
    assert!(closer >= 10, "{gated:?} vs {all:?}");
}

/// Only points off a back-facing sample along its normal are unpaired: on the bundled box with
/// a handle (1 mm of depth noise along the rays, from the true keypoints), unpairing also the
/// points beside its back faces' edges (`tls_back_facing_along` = 0) ends further from the
/// truth than the default.
#[test]
fn tls_refinement_keeps_points_beside_back_face_edges() {
    use certipose::multistart::MultistartParams;
    let lib = common::bundled_models();
    let views = views_with_depth_noise(&lib, 2, 1.0, 16);
    let (default, _) = errors_from_truth(&lib, &views, &MultistartParams::default());
    let (every, _) = errors_from_truth(
        &lib,
        &views,
        &MultistartParams {
            tls_back_facing_along: 0.0,
            ..Default::default()
        },
    );
    let (paired, _) = errors_from_truth(
        &lib,
        &views,
        &MultistartParams {
            tls_back_facing: 1.0,
            ..Default::default()
        },
    );
    println!(
        "box with handle, 1 mm depth noise, from the truth: mean ADD-S/D {:.5} default, {:.5} every back-facing pair dropped, {:.5} all paired",
        mean(&default),
        mean(&every),
        mean(&paired)
    );
    // Measured: 0.00116 against 0.00145 (pairing every point: 0.00096).
    assert!(
        mean(&default) < 0.9 * mean(&every),
        "{default:?} vs {every:?}"
    );
}

/// The converge stage and the TLS refinement run on strided subsamples (`refine_points` =
/// 2000, `tls_points` = 4000): on dense views (up to 12,000 points, as 640×480 images give)
/// of the box with a handle and the mug, 1 mm of depth noise, started from the truth, the
/// results stay as close to the truth as with every point, for less than 60% of the distance
/// evaluations.
#[test]
fn subsampled_converge_and_refinement_keep_the_accuracy_of_all_points() {
    use certipose::backend::CpuBackend;
    use certipose::multistart::{correct_multistart, MultistartParams};
    let lib = common::bundled_models();
    let base = vec![CorrectorParams::default(); lib.models.len()];
    let every = MultistartParams {
        refine_points: 0,
        tls_points: 0,
        ..Default::default()
    };
    for id in [2, 3] {
        let views = dense_views_with_depth_noise(&lib, id, 1.0, 8, 12_000);
        assert!(
            views.0.points_of(0).len() > 6000,
            "{}",
            views.0.points_of(0).len()
        );
        let run = |p: &MultistartParams| {
            let out = correct_multistart(&CpuBackend, &lib, &base, p, &views.0).unwrap();
            let pairs: u64 = out.iter().map(|c| c.pairs).sum();
            (errors_of(&lib, &views, &out).0, pairs)
        };
        let (sub, sub_pairs) = run(&MultistartParams::default());
        let (all, all_pairs) = run(&every);
        println!(
            "model {id}: mean ADD-S/D {:.5} subsampled, {:.5} all points; distance evaluations {sub_pairs} against {all_pairs}",
            mean(&sub),
            mean(&all)
        );
        assert!(
            mean(&sub) <= 1.1 * mean(&all) + 5e-4,
            "model {id}: {sub:?} vs {all:?}"
        );
        assert!(
            sub_pairs * 10 < all_pairs * 6,
            "model {id}: {sub_pairs} vs {all_pairs}"
        );
    }
}

/// The multi-start corrector's near-symmetric turns: started from the truth turned by 90°
/// about the model's z axis, the bundled mug's results stay turned without them (the
/// objective and a check at 0.05·D ADD-S barely tell) and come back to the truth with them,
/// the check choosing by its agreement; the models without near-symmetries keep their poses
/// bit for bit; a check that rates every candidate alike keeps every result, its turns'
/// work added.
#[test]
fn multistart_turns_let_the_check_choose_among_near_symmetric_poses() {
    use certipose::backend::CpuBackend;
    use certipose::corrector::keypoints_from_pose;
    use certipose::model::turns::near_symmetries;
    use certipose::multistart::{correct_multistart_checked, MultistartParams};
    let lib = common::bundled_models();
    let sim = SimulationParams {
        sigma: 0.0,
        outlier_rate: 0.0,
        max_points: 400,
        ..Default::default()
    };
    let (mut batch, truth, model) = simulated_batch(&lib, &sim, 9300, 4);
    let quarter = glam::Mat3::from_rotation_z(std::f32::consts::FRAC_PI_2);
    let mut turned = certipose::batch::CorrectionBatch::new();
    for (i, (t, &m)) in truth.iter().zip(&model).enumerate() {
        let start = Pose::new(t.rotation * quarter, t.translation);
        turned
            .push(
                &lib,
                m,
                batch.points_of(i),
                &keypoints_from_pose(&lib.models[m], &start),
            )
            .unwrap();
    }
    std::mem::swap(&mut batch, &mut turned);
    let base = vec![CorrectorParams::default(); lib.models.len()];
    // The oracle's agreement 1/(1 + ADD-S/D) separates the truth from its turns by about
    // 0.02, under the default margin: no margin first, the default margin last.
    let off = MultistartParams::default();
    assert_eq!(off.turns, 0.0, "off by default");
    let on = MultistartParams {
        turns: 0.03,
        turn_margin: 0.0,
        ..off.clone()
    };
    let oracle = |always| Oracle {
        lib: &lib,
        model: model.clone(),
        truth: truth.clone(),
        always,
        reject: None,
        calls: Default::default(),
    };
    let run = |p: &MultistartParams, always| {
        correct_multistart_checked(&CpuBackend, &lib, &base, p, &batch, Some(&oracle(always)))
            .unwrap()
    };
    let (without, with) = (run(&off, None), run(&on, None));
    let mug = lib.models.iter().position(|m| m.id == 3).unwrap();
    let mut back = 0;
    for i in 0..batch.len() {
        let m = &lib.models[model[i]];
        let turns = near_symmetries(m, on.turns);
        if model[i] == mug {
            assert!(
                without[i].pose.rotation_angle_to(&truth[i]).to_degrees() > 45.0,
                "instance {i} came back without turns"
            );
            back += (with[i].pose.rotation_angle_to(&truth[i]).to_degrees() < 10.0) as usize;
            assert!(with[i].iterations > without[i].iterations);
        } else if turns.is_empty() {
            assert_eq!(with[i].pose, without[i].pose, "model {}", m.id);
            assert_eq!(with[i].iterations, without[i].iterations);
        }
    }
    assert_eq!(back, 4, "every mug instance back at the truth");
    // A check that rates all candidates alike, or a margin above what separates them: the
    // results stay, the turns cost their work.
    let margin = MultistartParams {
        turn_margin: 0.03,
        ..on.clone()
    };
    for (p, always) in [(&on, Some(true)), (&margin, None)] {
        let (a_off, a_on) = (run(&off, always), run(p, always));
        for (i, (a, b)) in a_off.iter().zip(&a_on).enumerate() {
            assert_eq!(a.pose, b.pose, "instance {i}");
            let turns = !near_symmetries(&lib.models[model[i]], on.turns).is_empty();
            assert_eq!(b.iterations > a.iterations, turns);
        }
    }
}

/// On the CPU, `correction::correct` runs the multi-start corrector one instance per task
/// (each through its own stages) where the driver batches every instance's stages: the same
/// poses, iterations and pair counts as the batched driver with one depth check over all the
/// instances, its alternates and near-symmetric turns included, on rendered views of every
/// bundled model with keypoints noisy enough (σ = 2.5) that some results fail the check.
#[test]
fn multistart_one_instance_per_task_gives_the_batched_results() {
    use std::sync::Arc;

    use certipose::backend::CpuBackend;
    use certipose::batch::CorrectionBatch;
    use certipose::certificate::CertificateKind;
    use certipose::correction::{self, DepthCheck, Instance, Settings, View};
    use certipose::corrector::{IcpParams, Method};
    use certipose::multistart::{correct_multistart_checked, MultistartParams};
    use certipose::scene::DepthMap;
    use certipose::synth::instance::{corrupt_view, default_camera, render_depth, render_view};
    let lib = common::bundled_models();
    let sim = SimulationParams {
        sigma: 2.5,
        point_noise_mm: 1.0,
        max_points: 300,
        ..Default::default()
    };
    let camera = default_camera();
    let mut cases = Vec::new();
    for (mi, m) in lib.models.iter().enumerate() {
        for s in 0..3 {
            let view = render_view(m, mi, &sim, 7100 + 10 * mi as u64 + s);
            let inst = corrupt_view(&view, m, &sim, 7200 + s);
            let depth = DepthMap {
                width: camera.width,
                height: camera.height,
                mm: render_depth(m, &view.truth, &camera),
            };
            let v = View {
                camera,
                mask: inst.observation.mask.clone(),
                depth: Arc::new(depth),
            };
            cases.push((mi, inst.observation.points, inst.keypoints, v));
        }
    }
    let instances: Vec<Instance> = cases
        .iter()
        .map(|(mi, points, keypoints, v)| Instance {
            model: *mi,
            points,
            keypoints,
            view: Some(v),
        })
        .collect();
    let corrector = vec![CorrectorParams::default(); lib.models.len()];
    let certificate = vec![
        CertificateParams {
            kind: CertificateKind::Depth,
            ..Default::default()
        };
        lib.models.len()
    ];
    let multistart = MultistartParams {
        turns: 0.03,
        ..Default::default()
    };
    let settings = Settings {
        method: Method::Multistart,
        corrector: &corrector,
        certificate: &certificate,
        multistart: &multistart,
        icp: &IcpParams::default(),
    };
    let per_task = correction::correct(&CpuBackend, &lib, &settings, &instances).unwrap();
    let mut batch = CorrectionBatch::new();
    for p in &instances {
        batch.push(&lib, p.model, p.points, p.keypoints).unwrap();
    }
    let check = DepthCheck::new(&instances, &lib, &CpuBackend, &certificate).unwrap();
    let batched = correct_multistart_checked(
        &CpuBackend,
        &lib,
        &corrector,
        &multistart,
        &batch,
        Some(&check),
    )
    .unwrap();
    assert_eq!(per_task.len(), instances.len());
    let passed = certipose::multistart::PoseCheck::check(
        &check,
        &batched
            .iter()
            .enumerate()
            .map(|(i, c)| (i, c.pose))
            .collect::<Vec<_>>(),
    )
    .unwrap();
    // Both kinds: results that pass, and winners that failed it and ran their alternates.
    let n_passed = passed.iter().filter(|p| **p).count();
    assert!(
        n_passed > 0 && n_passed < passed.len(),
        "{n_passed} of {} pass",
        passed.len()
    );
    for (i, (a, b)) in per_task.iter().zip(&batched).enumerate() {
        assert_eq!(a.pose, b.pose, "instance {i}");
        assert_eq!(a.keypoints, b.keypoints, "instance {i}");
        assert_eq!(
            (a.iterations, a.pairs),
            (b.iterations, b.pairs),
            "instance {i}"
        );
        assert_eq!(a.objective.to_bits(), b.objective.to_bits(), "instance {i}");
    }

    // A batch where one instance has no view runs unchecked, one per task as batched.
    let mut mixed = instances.clone();
    mixed[0].view = None;
    let per_task = correction::correct(&CpuBackend, &lib, &settings, &mixed).unwrap();
    let unchecked =
        correct_multistart_checked(&CpuBackend, &lib, &corrector, &multistart, &batch, None)
            .unwrap();
    assert!(
        unchecked
            .iter()
            .zip(&batched)
            .any(|(u, c)| u.pose != c.pose),
        "the check changes no pose: the mixed case would not tell the two apart"
    );
    for (i, (a, b)) in per_task.iter().zip(&unchecked).enumerate() {
        assert_eq!(a.pose, b.pose, "mixed, instance {i}");
        assert_eq!(
            (a.iterations, a.pairs),
            (b.iterations, b.pairs),
            "mixed, instance {i}"
        );
    }
}
