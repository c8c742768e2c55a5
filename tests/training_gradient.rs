//! The training step's gradients (docs/ARCHITECTURE.md §12) against central finite differences of an
//! independent f64 reference: nalgebra's SVD for Kabsch, brute-force f64 nearest neighbours
//! (true minima, not frozen assignments), the certificates and the corrector's Δ frozen at the
//! step's values.
//!
//! Covered: keypoint and pose-only estimators (≥ 20 estimates of each kind), K = 1, 2 and 3,
//! certified and uncertified mixes (an uncertified estimate gets no L_self and supervises
//! nobody), reflected Kabsch fits (d = −1), and the implicit rule's closed form.

mod common;

use certipose::backend::CpuBackend;
use certipose::certificate::CertificateParams;
use certipose::corrector::CorrectorParams;
use certipose::math::kabsch;
use certipose::model::ModelLibrary;
use certipose::synth::instance::SimulationParams;
use certipose::synth::training_batch::{simulated_batch, SimulatedEstimator};
use certipose::training::{
    training_step, EstimateInput, GradientRule, PseudoLabelPick, TrainingBatch, TrainingParams,
    TrainingStep,
};
use glam::{Mat3, Vec3};
use nalgebra::{Matrix3, Vector3};

type V = Vector3<f64>;
type M = Matrix3<f64>;

fn v64(v: Vec3) -> V {
    V::new(v.x as f64, v.y as f64, v.z as f64)
}

fn m64(m: Mat3) -> M {
    M::from_fn(|r, c| m.col(c)[r] as f64)
}

/// f64 Kabsch with nalgebra's SVD.
fn kabsch64(b: &[V], y: &[V]) -> (M, V) {
    let n = b.len() as f64;
    let bm = b.iter().sum::<V>() / n;
    let ym = y.iter().sum::<V>() / n;
    let mut m = M::zeros();
    for (bk, yk) in b.iter().zip(y) {
        m += (yk - ym) * (bk - bm).transpose();
    }
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let d = (u * vt).determinant().signum();
    let r = u * M::from_diagonal(&V::new(1.0, 1.0, d)) * vt;
    (r, ym - r * bm)
}

fn nn_sq<'a>(from: &'a [V], to: &'a [V]) -> impl Iterator<Item = f64> + 'a {
    from.iter().map(move |p| {
        to.iter()
            .map(|c| (p - c).norm_squared())
            .fold(f64::INFINITY, f64::min)
    })
}

/// One model in f64, D-normalized.
struct Ref64 {
    b: Vec<V>,
    samples: Vec<V>,
    d: f64,
    c2: f64,
}

impl Ref64 {
    fn new(lib: &ModelLibrary, m: usize, c_bar: f32) -> Self {
        let model = &lib.models[m];
        Ref64 {
            b: model.keypoints_normalized.iter().map(|p| v64(*p)).collect(),
            samples: model.samples_normalized.iter().map(|p| v64(*p)).collect(),
            d: model.diameter as f64,
            c2: (c_bar as f64).powi(2),
        }
    }

    fn posed(&self, (r, t): &(M, V)) -> Vec<V> {
        self.samples.iter().map(|c| r * c + t).collect()
    }

    fn l_self(&self, pose: &(M, V), points: &[V]) -> f64 {
        let posed = self.posed(pose);
        nn_sq(points, &posed).map(|d| d.min(self.c2)).sum::<f64>() / points.len() as f64
    }

    fn l_sup(&self, a: &(M, V), b: &(M, V)) -> f64 {
        let (pa, pb) = (self.posed(a), self.posed(b));
        let m = self.samples.len() as f64;
        nn_sq(&pa, &pb).sum::<f64>() / m + nn_sq(&pb, &pa).sum::<f64>() / m
    }
}

/// The terms of estimator k's share that depend on its output, as a function of ỹ (mm),
/// with Δ_k, the certificates and the other corrected poses frozen.
struct Frozen<'a> {
    r: &'a Ref64,
    delta: Vec<V>,
    certified: bool,
    points: Vec<V>,
    targets: Vec<(M, V)>,
}

impl Frozen<'_> {
    fn terms(&self, y_tilde: &[V]) -> f64 {
        let y: Vec<V> = y_tilde
            .iter()
            .zip(&self.delta)
            .map(|(a, d)| (a + d) / self.r.d)
            .collect();
        let pose = kabsch64(&self.r.b, &y);
        let mut l = 0.0;
        if self.certified {
            l += self.r.l_self(&pose, &self.points);
        }
        for t in &self.targets {
            l += self.r.l_sup(&pose, t);
        }
        l
    }
}

/// Max |analytic − fd| over the entries, and max |fd|. The engine sums in f32: where the
/// gradient nearly cancels (|g| ≲ 1e-4 /mm, an estimate next to its supervisor) its absolute
/// error stays ~1e-6 /mm, hence the absolute floor of the check.
#[derive(Default)]
struct Err {
    diff: f64,
    scale: f64,
}

impl Err {
    fn add(&mut self, analytic: f64, fd: f64) {
        self.diff = self.diff.max((analytic - fd).abs());
        self.scale = self.scale.max(fd.abs());
    }

    fn relative(&self) -> f64 {
        self.diff / self.scale.max(1e-12)
    }
}

fn central(f: impl Fn(f64) -> f64, h: f64) -> f64 {
    (f(h) - f(-h)) / (2.0 * h)
}

#[derive(Default)]
struct Tally {
    keypoint: usize,
    pose: usize,
    certified: usize,
    uncertified: usize,
    supervised: usize,
    reflected: usize,
    /// Estimates with a pseudo-label term (ν > 0 and a certified estimate of the observation).
    pseudo: usize,
    worst: f64,
}

/// Checks every estimate of `step` on `batch` against finite differences.
fn check(
    lib: &ModelLibrary,
    batch: &TrainingBatch,
    step: &TrainingStep,
    corrector: &[CorrectorParams],
    params: &TrainingParams,
    tally: &mut Tally,
) {
    let (weight, nu) = (params.weight, params.pseudo_label);
    let big_k = batch.estimators();
    for o in 0..batch.len() {
        let m = batch.model[o] as usize;
        let model = &lib.models[m];
        let r = Ref64::new(lib, m, corrector[m].c_bar);
        let points: Vec<V> = batch.points_of(o).iter().map(|p| v64(*p) / r.d).collect();
        let pose64 = |k: usize| {
            let p = step.estimates[k][o].correction.pose;
            (m64(p.rotation), v64(p.translation) / r.d)
        };
        // The pseudo-label: the first certified estimate's corrected keypoints (mm), frozen.
        let pseudo: Option<Vec<V>> = (0..big_k)
            .find(|&k| step.estimates[k][o].certificate.oc)
            .map(|k| {
                let c = &step.estimates[k][o].correction.keypoints;
                c.iter().map(|p| v64(*p)).collect()
            });
        for k in 0..big_k {
            let e = &step.estimates[k][o];
            let oc = e.certificate.oc;
            let targets: Vec<(M, V)> = (0..big_k)
                .filter(|&k2| k2 != k && step.estimates[k2][o].certificate.oc)
                .map(pose64)
                .collect();
            let frozen = Frozen {
                r: &r,
                delta: e.delta.iter().map(|d| v64(*d)).collect(),
                certified: oc,
                points: points.clone(),
                targets,
            };
            if oc {
                tally.certified += 1;
            } else {
                tally.uncertified += 1;
                assert_eq!(e.loss_self, 0.0, "uncertified estimate got L_self");
            }
            if !frozen.targets.is_empty() {
                tally.supervised += 1;
            }
            let y_hat: Vec<Vec3> = e
                .correction
                .keypoints
                .iter()
                .map(|p| *p / model.diameter)
                .collect();
            if kabsch(&model.keypoints_normalized, &y_hat).is_reflected() {
                tally.reflected += 1;
            }
            let input = &batch.estimates[k][o];
            let y_tilde: Vec<V> = input.keypoints(model).iter().map(|p| v64(*p)).collect();
            // Values: the shares against the reference.
            let terms_ref = frozen.terms(&y_tilde);
            let terms = (e.loss_self + e.loss_sup) as f64;
            assert!(
                (terms - terms_ref).abs() <= 1e-3 * terms_ref.max(1e-3),
                "obs {o} estimator {k}: terms {terms} vs reference {terms_ref}"
            );
            let nd2 = model.keypoints.len() as f64 * r.d * r.d;
            let delta_sq: f64 = frozen.delta.iter().map(|d| d.norm_squared()).sum();
            let corr_ref = weight as f64 * delta_sq / nd2;
            assert!((e.loss_correction as f64 - corr_ref).abs() <= 1e-4 * corr_ref.max(1e-6));

            // Gradient with respect to ỹ: FD of the frozen terms + the correction term by FD
            // of λ‖y* − ỹ‖²/(N·D²) with the corrected keypoints y* frozen.
            let y_star: Vec<V> = y_tilde
                .iter()
                .zip(&frozen.delta)
                .map(|(a, d)| a + d)
                .collect();
            let pull = |yt: &[V], to: &[V]| {
                yt.iter()
                    .zip(to)
                    .map(|(a, s)| (s - a).norm_squared())
                    .sum::<f64>()
                    / nd2
            };
            // ... and the pseudo-label term ν‖ŷ* − ỹ‖²/(N·D²) with ŷ* frozen (none without a
            // certified estimate).
            let correction = |yt: &[V]| {
                weight as f64 * pull(yt, &y_star)
                    + pseudo.as_ref().map_or(0.0, |t| nu as f64 * pull(yt, t))
            };
            let pseudo_ref = pseudo
                .as_ref()
                .map_or(0.0, |t| nu as f64 * pull(&y_tilde, t));
            assert!(
                (e.loss_pseudo as f64 - pseudo_ref).abs() <= 1e-4 * pseudo_ref.max(1e-6),
                "obs {o} estimator {k}: pseudo-label term {} vs {pseudo_ref}",
                e.loss_pseudo
            );
            if nu > 0.0 && pseudo.is_some() {
                tally.pseudo += 1;
            }
            let h = 1e-6 * r.d;
            let fd_total = |perturb: &dyn Fn(&mut Vec<V>, f64)| {
                central(
                    |s| {
                        let mut yt = y_tilde.clone();
                        perturb(&mut yt, s);
                        frozen.terms(&yt) + correction(&yt)
                    },
                    h,
                )
            };
            let mut err = Err::default();
            match (input, e.grad_pose) {
                (EstimateInput::Keypoints(_), None) => {
                    tally.keypoint += 1;
                    for j in 0..y_tilde.len() {
                        for a in 0..3 {
                            let fd = fd_total(&|yt, s| yt[j][a] += s);
                            err.add(e.grad_keypoints[j][a] as f64, fd);
                        }
                    }
                }
                (EstimateInput::Pose(p), Some((gr, gt))) => {
                    tally.pose += 1;
                    let b_mm: Vec<V> = model.keypoints.iter().map(|b| v64(*b)).collect();
                    let (r0, t0) = (m64(p.rotation), v64(p.translation));
                    let from_pose =
                        |rr: &M, tt: &V| -> Vec<V> { b_mm.iter().map(|b| rr * b + tt).collect() };
                    let fd_pose = |dr: M, dt: V, h: f64| {
                        central(
                            |s| {
                                let yt = from_pose(&(r0 + dr * s), &(t0 + dt * s));
                                frozen.terms(&yt) + correction(&yt)
                            },
                            h,
                        )
                    };
                    for a in 0..3 {
                        let mut dt = V::zeros();
                        dt[a] = 1.0;
                        err.add(gt[a] as f64, fd_pose(M::zeros(), dt, h));
                        for c in 0..3 {
                            let mut dr = M::zeros();
                            dr[(a, c)] = 1.0;
                            err.add(gr.col(c)[a] as f64, fd_pose(dr, V::zeros(), 1e-6));
                        }
                    }
                }
                _ => panic!("pose-only estimate without a pose gradient, or the reverse"),
            }
            tally.worst = tally.worst.max(err.relative());

            assert!(
                err.diff <= 2e-3 * err.scale + 2e-6,
                "obs {o} estimator {k} (oc {oc}, {} targets): max |analytic − fd| = {:.3e}, \
                 max |fd| = {:.3e}",
                frozen.targets.len(),
                err.diff,
                err.scale
            );
        }
    }
}

fn sim() -> SimulationParams {
    SimulationParams {
        outlier_rate: 0.05,
        max_points: 250,
        ..Default::default()
    }
}

fn kp(sigma: f32) -> SimulatedEstimator {
    SimulatedEstimator {
        pose_only: false,
        sigma,
    }
}

fn pose(sigma: f32) -> SimulatedEstimator {
    SimulatedEstimator {
        pose_only: true,
        sigma,
    }
}

#[test]
fn straight_through_gradients_match_finite_differences() {
    let lib = common::bundled_models();
    let cert = vec![CertificateParams::default(); lib.models.len()];
    let params = TrainingParams {
        rule: GradientRule::StraightThrough,
        weight: 1.0,
        ..Default::default()
    };
    let mut tally = Tally::default();
    // K = 1, 2, 3 with the corrector at its defaults: good and bad estimators of both kinds.
    let corrector = vec![CorrectorParams::default(); lib.models.len()];
    let ensembles: [&[SimulatedEstimator]; 3] = [
        &[kp(0.05)],
        &[kp(0.05), pose(0.5)],
        &[pose(0.05), kp(0.1), kp(0.9)],
    ];
    for (seed, estimators) in ensembles.iter().enumerate() {
        let (batch, _) = simulated_batch(&lib, 8, estimators, &sim(), 100 + seed as u64).unwrap();
        let step = training_step(&CpuBackend, &lib, &corrector, &cert, &batch, &params).unwrap();
        check(&lib, &batch, &step, &corrector, &params, &mut tally);
        // With the pseudo-label term, alone (λ = 0) and beside the correction term.
        for (weight, pseudo_label) in [(0.0, 1.0), (0.5, 0.7)] {
            let with = TrainingParams {
                weight,
                pseudo_label,
                ..params
            };
            let step = training_step(&CpuBackend, &lib, &corrector, &cert, &batch, &with).unwrap();
            check(&lib, &batch, &step, &corrector, &with, &mut tally);
        }
    }
    // Reflected fits: with the corrector frozen (Δ = 0), mirrored keypoints stay mirrored and
    // their Kabsch fit has d = −1; the certified first estimator supervises them.
    let frozen = vec![
        CorrectorParams {
            max_iterations: 0,
            ..Default::default()
        };
        lib.models.len()
    ];
    let (mut batch, truths) = simulated_batch(&lib, 8, &[pose(0.01), kp(0.05)], &sim(), 7).unwrap();
    for (o, truth) in truths.iter().enumerate() {
        if let EstimateInput::Keypoints(k) = &mut batch.estimates[1][o] {
            for p in k.iter_mut() {
                p.x = 2.0 * truth.translation.x - p.x;
            }
        }
    }
    let step = training_step(&CpuBackend, &lib, &frozen, &cert, &batch, &params).unwrap();
    check(&lib, &batch, &step, &frozen, &params, &mut tally);

    eprintln!(
        "straight-through: {} keypoint and {} pose estimates, {} certified, {} uncertified, \
         {} supervised, {} reflected; worst relative error {:.2e}",
        tally.keypoint,
        tally.pose,
        tally.certified,
        tally.uncertified,
        tally.supervised,
        tally.reflected,
        tally.worst
    );
    assert!(tally.keypoint >= 20 && tally.pose >= 20);
    assert!(tally.certified >= 10 && tally.uncertified >= 10);
    assert!(tally.supervised >= 10);
    assert!(
        tally.pseudo >= 20,
        "only {} pseudo-label terms",
        tally.pseudo
    );
    assert!(
        tally.reflected >= 6,
        "only {} reflected fits",
        tally.reflected
    );
}

/// Naive, ICP and multistart choose (a start, ICP's pairs) without a derivative: their
/// gradient is taken at the pose they return with that choice held fixed (Δ frozen at
/// ŷ − ỹ, ŷ the model's keypoints at the pose), which is what the finite differences of
/// [`check`] measure; and each method's poses are its own, not the robust corrector's.
#[test]
fn methods_without_a_derivative_take_the_gradient_at_their_pose() {
    use certipose::corrector::Method;
    let lib = common::bundled_models();
    let cert = vec![CertificateParams::default(); lib.models.len()];
    let corrector = vec![CorrectorParams::default(); lib.models.len()];
    let (batch, _) = simulated_batch(&lib, 6, &[kp(0.1), pose(0.3)], &sim(), 41).unwrap();
    let robust = training_step(
        &CpuBackend,
        &lib,
        &corrector,
        &cert,
        &batch,
        &TrainingParams::default(),
    )
    .unwrap();
    let mut tally = Tally::default();
    for method in [Method::Naive, Method::Icp, Method::Multistart] {
        let params = TrainingParams {
            method,
            ..Default::default()
        };
        let step = training_step(&CpuBackend, &lib, &corrector, &cert, &batch, &params).unwrap();
        check(&lib, &batch, &step, &corrector, &params, &mut tally);
        let moved = (0..batch.len())
            .filter(|&o| {
                step.estimates[0][o].correction.pose != robust.estimates[0][o].correction.pose
            })
            .count();
        assert!(
            moved > 0,
            "{method:?} returned the robust corrector's poses"
        );
    }
    eprintln!(
        "naive / icp / multistart: {} keypoint and {} pose estimates checked, {} certified; \
         worst relative error {:.2e}",
        tally.keypoint, tally.pose, tally.certified, tally.worst
    );
    assert!(tally.keypoint >= 18 && tally.pose >= 18 && tally.certified >= 6);
}

#[test]
fn implicit_rule_is_the_closed_form_and_ignores_the_terms() {
    let lib = common::bundled_models();
    let cert = vec![CertificateParams::default(); lib.models.len()];
    let corrector = vec![CorrectorParams::default(); lib.models.len()];
    let (batch, _) = simulated_batch(&lib, 12, &[kp(0.05), pose(0.3), kp(0.6)], &sim(), 3).unwrap();
    let (weight, nu) = (0.7, 0.4);
    let implicit = training_step(
        &CpuBackend,
        &lib,
        &corrector,
        &cert,
        &batch,
        &TrainingParams {
            rule: GradientRule::Implicit,
            weight,
            pseudo_label: nu,
            ..Default::default()
        },
    )
    .unwrap();
    let straight = training_step(
        &CpuBackend,
        &lib,
        &corrector,
        &cert,
        &batch,
        &TrainingParams {
            rule: GradientRule::StraightThrough,
            weight,
            pseudo_label: nu,
            ..Default::default()
        },
    )
    .unwrap();
    let mut nonzero = 0;
    let mut pulled = 0;
    for (k, row) in implicit.estimates.iter().enumerate() {
        for (o, e) in row.iter().enumerate() {
            let model = &lib.models[batch.model[o] as usize];
            let nd2 = model.keypoints.len() as f32 * model.diameter * model.diameter;
            // −2λΔ/(N·D²), plus 2ν(ỹ − ŷ*)/(N·D²) toward the first certified estimate's
            // corrected keypoints where there is one.
            let owner =
                (0..implicit.estimates.len()).find(|&k2| implicit.estimates[k2][o].certificate.oc);
            let y_tilde = batch.estimates[k][o].keypoints(model);
            for (j, (g, d)) in e.grad_keypoints.iter().zip(&e.delta).enumerate() {
                let mut want = -2.0 * weight * *d / nd2;
                if let Some(k2) = owner {
                    want +=
                        2.0 * nu * (y_tilde[j] - implicit.estimates[k2][o].correction.keypoints[j])
                            / nd2;
                    pulled += 1;
                }
                assert!((*g - want).length() <= 1e-5 * want.length().max(1e-9));
            }
            if let (EstimateInput::Pose(_), Some((gr, gt))) = (&batch.estimates[k][o], e.grad_pose)
            {
                let mut want_r = Mat3::ZERO;
                let mut want_t = Vec3::ZERO;
                for (g, b) in e.grad_keypoints.iter().zip(&model.keypoints) {
                    want_r += Mat3::from_cols(*g * b.x, *g * b.y, *g * b.z);
                    want_t += *g;
                }
                assert!((gt - want_t).length() <= 1e-6 * want_t.length().max(1e-9));
                assert!(gr.abs_diff_eq(
                    want_r,
                    1e-6 * want_r
                        .abs()
                        .to_cols_array()
                        .iter()
                        .fold(0.0f32, |a, x| a.max(*x))
                        .max(1e-9)
                ));
            }
            // Same corrections, certificates and losses under both rules; only the gradient
            // differs, and under straight-through by the terms on T̂_k alone.
            let s = &straight.estimates[k][o];
            assert_eq!(s.loss, e.loss);
            assert_eq!(s.certificate, e.certificate);
            if s.loss_self + s.loss_sup > 0.0 {
                nonzero += 1;
                assert_ne!(s.grad_keypoints, e.grad_keypoints);
            }
        }
    }
    assert!(nonzero >= 10, "only {nonzero} estimates with terms");
    assert!(
        pulled >= 20 * 3,
        "only {pulled} keypoints pulled toward a pseudo-label"
    );
}

/// With `PseudoLabelPick::Scored` ŷ* is the certified estimate with the largest
/// `frac3d · ratio2d` (ties to estimator order), computed here from the step's own
/// certificates: the implicit gradient `2ν(ỹ − ŷ*)/(N·D²)` points at it, and on this batch it is
/// another estimate than the first certified one for some observations.
#[test]
fn the_scored_pick_labels_with_the_best_agreeing_certified_estimate() {
    let lib = common::bundled_models();
    let cert = vec![CertificateParams::default(); lib.models.len()];
    let corrector = vec![CorrectorParams::default(); lib.models.len()];
    let (batch, _) = simulated_batch(&lib, 16, &[kp(0.3), pose(0.05), kp(0.1)], &sim(), 5).unwrap();
    let nu = 0.6;
    let params = TrainingParams {
        rule: GradientRule::Implicit,
        weight: 0.0,
        pseudo_label: nu,
        pseudo_label_pick: PseudoLabelPick::Scored,
        ..Default::default()
    };
    let step = training_step(&CpuBackend, &lib, &corrector, &cert, &batch, &params).unwrap();
    let big_k = step.estimates.len();
    let (mut other, mut labelled) = (0, 0);
    for o in 0..batch.len() {
        let c = |k: usize| step.estimates[k][o].certificate;
        let certified: Vec<usize> = (0..big_k).filter(|&k| c(k).oc).collect();
        let score = |k: usize| c(k).frac3d as f64 * c(k).ratio2d as f64;
        let mut owner = None;
        for &k in &certified {
            if owner.is_none_or(|b| score(k) > score(b)) {
                owner = Some(k);
            }
        }
        if owner.is_some() {
            labelled += 1;
        }
        if owner != certified.first().copied() {
            other += 1;
        }
        let model = &lib.models[batch.model[o] as usize];
        let nd2 = model.keypoints.len() as f32 * model.diameter * model.diameter;
        for k in 0..big_k {
            let y_tilde = batch.estimates[k][o].keypoints(model);
            for (j, g) in step.estimates[k][o].grad_keypoints.iter().enumerate() {
                let want = owner.map_or(Vec3::ZERO, |k2| {
                    2.0 * nu * (y_tilde[j] - step.estimates[k2][o].correction.keypoints[j]) / nd2
                });
                assert!(
                    (*g - want).length() <= 1e-5 * want.length().max(1e-9),
                    "o {o} k {k}"
                );
            }
        }
    }
    assert!(
        labelled >= 8,
        "only {labelled} observations with a certified estimate"
    );
    assert!(
        other >= 1,
        "the scored pick never differed from the first certified"
    );
}

#[test]
fn shares_add_up_to_the_paper_loss_and_nothing_certified_means_no_terms() {
    let lib = common::bundled_models();
    let cert = vec![CertificateParams::default(); lib.models.len()];
    let corrector = vec![CorrectorParams::default(); lib.models.len()];
    let (batch, _) = simulated_batch(&lib, 8, &[kp(0.05), kp(0.05)], &sim(), 5).unwrap();
    let step = training_step(
        &CpuBackend,
        &lib,
        &corrector,
        &cert,
        &batch,
        &TrainingParams::default(),
    )
    .unwrap();
    for o in 0..batch.len() {
        let (a, b) = (&step.estimates[0][o], &step.estimates[1][o]);
        // L = oc_0 [L_self,0 + L_sup(T̂_1, T̂_0)] + oc_1 [L_self,1 + L_sup(T̂_0, T̂_1)] + corr,
        // and L_sup is symmetric: each share carries the supervision it receives.
        if a.certificate.oc && b.certificate.oc {
            assert!((a.loss_sup - b.loss_sup).abs() <= 1e-5 * a.loss_sup.max(1e-6));
        }
        if !b.certificate.oc {
            assert_eq!(a.loss_sup, 0.0);
        }
        let total = a.loss + b.loss;
        assert!((step.total(o) - total).abs() <= 1e-6 * total.max(1e-6));
    }
    // An impossible certificate: no L_self, no supervision, only the correction term.
    let never = vec![
        CertificateParams {
            p_3d: 1.0,
            tau_2d: 1.0,
            ..Default::default()
        };
        lib.models.len()
    ];
    let step = training_step(
        &CpuBackend,
        &lib,
        &corrector,
        &never,
        &batch,
        &TrainingParams {
            rule: GradientRule::StraightThrough,
            weight: 0.0,
            ..Default::default()
        },
    )
    .unwrap();
    for row in &step.estimates {
        for e in row {
            assert!(!e.certificate.oc);
            assert_eq!((e.loss_self, e.loss_sup, e.loss), (0.0, 0.0, 0.0));
            assert!(e.grad_keypoints.iter().all(|g| *g == Vec3::ZERO));
        }
    }
    assert_eq!(step.pairs, 0);
}

#[test]
fn bad_training_input_is_a_clear_error() {
    let lib = common::bundled_models();
    let (batch, _) = simulated_batch(&lib, 1, &[kp(0.05)], &sim(), 1).unwrap();
    let mut b = TrainingBatch::new(2);
    let cam = batch.cameras[0];
    let mask = batch.masks[0].clone();
    let pts = batch.points_of(0).to_vec();
    let good = batch.estimates[0][0].clone();
    let e = b
        .push(&lib, 0, cam, mask.clone(), &pts, vec![good.clone()])
        .unwrap_err();
    assert!(
        e.to_string().contains("1 estimates for 2 estimators"),
        "{e}"
    );
    let e = b
        .push(
            &lib,
            0,
            cam,
            mask.clone(),
            &[],
            vec![good.clone(), good.clone()],
        )
        .unwrap_err();
    assert!(e.to_string().contains("points"), "{e}");
    let short = EstimateInput::Keypoints(vec![Vec3::ZERO; 3]);
    let e = b
        .push(&lib, 0, cam, mask.clone(), &pts, vec![good.clone(), short])
        .unwrap_err();
    assert!(
        e.to_string().contains("estimator 1") && e.to_string().contains("keypoints"),
        "{e}"
    );
    let nan = EstimateInput::Pose(certipose::math::Pose::new(
        Mat3::from_cols_array(&[f32::NAN; 9]),
        Vec3::ZERO,
    ));
    let e = b
        .push(&lib, 0, cam, mask, &pts, vec![good, nan])
        .unwrap_err();
    assert!(e.to_string().contains("NaN"), "{e}");
    let cert = vec![CertificateParams::default(); lib.models.len()];
    let corrector = vec![CorrectorParams::default(); lib.models.len()];
    // λ and ν: negative or non-finite values are refused, naming the field.
    let bad_weights = [f32::NAN, -0.5, f32::INFINITY].map(|w| {
        let p = TrainingParams {
            rule: GradientRule::Implicit,
            weight: w,
            ..Default::default()
        };
        (p, "weight")
    });
    let bad_pseudo = [-0.5, f32::NAN, f32::INFINITY].map(|v| {
        let p = TrainingParams {
            pseudo_label: v,
            ..Default::default()
        };
        (p, "pseudo_label")
    });
    for (params, field) in bad_weights.into_iter().chain(bad_pseudo) {
        let e = training_step(&CpuBackend, &lib, &corrector, &cert, &batch, &params).unwrap_err();
        assert!(e.to_string().contains(field), "{params:?}: {e}");
    }
    assert!(GradientRule::parse("backprop").is_err());
}
