//! The multi-start corrector (`--method multistart`, beyond the paper): the robust corrector
//! run to convergence from several starting hypotheses, the best kept, then a truncated
//! least-squares (TLS) point-to-point refinement against the model's denser samples.
//!
//! Why (measured, docs/RESULTS.md "Beyond the paper"): with the authors' stopping rule the
//! corrector stops after ~60 iterations, far from its optimum; run to convergence, its failures
//! are wrong local minima 18–50° away from the truth; and its accuracy at the optimum is
//! limited by the 1000 dense samples (≈ 0.05·D apart on the bundled models) its point term
//! measures distances to. So:
//!
//! 1. **Hypotheses.** ỹ and ỹ rotated about its centroid by ±α about each camera axis, for
//!    each α of [`MultistartParams::angles_deg`] (13 starts with the default 30° and 60°).
//! 2. **Probe.** Each start runs the corrector on an evenly strided subsample of at most
//!    [`MultistartParams::probe_points`] points, with momentum 0.9 and the relative stopping
//!    rule, for [`MultistartParams::screen_iterations`]; the [`MultistartParams::keep`] best
//!    by objective F continue from their keypoints for [`MultistartParams::probe_iterations`];
//!    the lowest F wins (ties: the lower index, so ỹ first). F depends only on the corrected
//!    keypoints and the points, so the starts are comparable. The defaults run one round of 60
//!    iterations (`keep` = 1, no second round): pruning to the 3 best after 15 iterations
//!    cost about as much on 640×480 views and lost 1.4 points of accuracy.
//! 3. **Converge.** The winner's corrected keypoints restart the corrector on all points with a
//!    tighter truncation ([`MultistartParams::refine_c_bar`]) until F stops changing.
//! 4. **TLS refinement.** [`tls_step`]: each observed point within
//!    [`MultistartParams::tls_c`]·D of the 4000 certificate samples pairs with its nearest one
//!    and the pose is the Kabsch fit of the pairs, repeated until it stops moving.
//! 5. **Pose check** (where the caller has evidence the objective does not see; the pipeline
//!    passes the depth certificate against the depth image). The objective alone cannot pick
//!    the right basin when a wrong pose fits the visible surface better than the true one (the
//!    remaining failures of steps 1–4 on partial views). So a winner that fails the check has
//!    its other hypotheses (one per basin: [`distinct_starts`]) scored against the evidence at
//!    a looser tolerance ([`MultistartParams::score_eps`]); the
//!    [`MultistartParams::alternates`] best go through steps 3–4 and the first that passes the
//!    check replaces the winner (the winner stays when none does). Ranking alternates by the
//!    probe objective instead needed all 12 to recover the same failures (their true basin
//!    ranked 1st–9th), at three times the cost.
//!
//! Every stage is a batch on the backend (corrector and nearest-neighbour kernels on the GPU,
//! their twins on the CPU); this file holds the stages' host-side arithmetic. What was tried and
//! not kept (flips by 180°, a preference for ỹ within a margin of the best objective) is in
//! docs/RESULTS.md.

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

use super::params::{CorrectorParams, StopRule};
use crate::math::{kabsch, Pose};
use crate::model::CadModel;
use crate::nn::Nearest;

/// Settings of the multi-start corrector (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MultistartParams {
    /// Rotation angles of the extra starts, degrees; each gives 6 starts (± about x, y, z).
    pub angles_deg: Vec<f32>,
    /// Points per start in the probe stage (an evenly strided subsample).
    pub probe_points: usize,
    /// Iteration cap of the probe stage's first round (every start).
    pub screen_iterations: u32,
    /// Starts kept after the first round.
    pub keep: usize,
    /// Iteration cap of the probe stage's second round (the kept starts, restarted from
    /// their first-round keypoints).
    pub probe_iterations: u32,
    /// Relative stopping tolerance of the probe stage.
    pub probe_tolerance: f32,
    /// Momentum of the probe and converge stages.
    pub momentum: f32,
    /// TLS truncation c̄ of the converge stage, fraction of D.
    pub refine_c_bar: f32,
    /// Iteration cap of the converge stage.
    pub refine_iterations: u32,
    /// Points per instance in the converge stage (an evenly strided subsample; 0: all).
    pub refine_points: usize,
    /// With a pose check (the pipeline's: the depth image), how many further distinct starts
    /// are converged and refined for an instance whose winner fails it (0: none).
    pub alternates: usize,
    /// With a pose check: check ỹ's own result (probed, converged, refined) first and search
    /// the other starts only for the instances where it fails.
    pub cascade: bool,
    /// Tolerance of the pose check's score of unrefined hypotheses, fraction of D.
    pub score_eps: f32,
    /// Probe results closer than this (fraction of D: translation plus rotation angle · D/2)
    /// to a better one count as the same basin and are not tried as alternates.
    pub distinct: f32,
    /// Correspondence gate of the TLS refinement, fraction of D.
    pub tls_c: f32,
    /// Iteration cap of the TLS refinement (0: none).
    pub tls_iterations: u32,
    /// Point-to-plane TLS steps ([`tls_step_plane`]) instead of point-to-point ([`tls_step`]).
    pub tls_plane: bool,
}

impl Default for MultistartParams {
    fn default() -> Self {
        MultistartParams {
            angles_deg: vec![30.0, 60.0],
            probe_points: 400,
            screen_iterations: 60,
            keep: 1,
            probe_iterations: 0,
            probe_tolerance: 1e-4,
            momentum: 0.9,
            refine_c_bar: 0.05,
            refine_iterations: 45,
            refine_points: 0,
            alternates: 2,
            cascade: true,
            score_eps: 0.05,
            distinct: 0.05,
            tls_c: 0.03,
            tls_iterations: 15,
            tls_plane: true,
        }
    }
}

impl MultistartParams {
    /// The starts' rotations about the keypoints' centroid; the identity first.
    pub fn rotations(&self) -> Vec<Mat3> {
        let mut out = vec![Mat3::IDENTITY];
        for a in &self.angles_deg {
            for axis in [Vec3::X, Vec3::Y, Vec3::Z] {
                for sign in [1.0f32, -1.0] {
                    out.push(Mat3::from_axis_angle(axis, sign * a.to_radians()));
                }
            }
        }
        out
    }

    /// The probe stage's corrector parameters, from a model's `base` ones, for a round capped
    /// at `iterations`.
    pub fn probe(&self, base: &CorrectorParams, iterations: u32) -> CorrectorParams {
        CorrectorParams {
            momentum: self.momentum,
            max_iterations: iterations,
            tolerance: self.probe_tolerance,
            stop: StopRule::Relative,
            robust: true,
            ..*base
        }
    }

    /// The converge stage's corrector parameters: run until F stops changing in f32.
    pub fn converge(&self, base: &CorrectorParams) -> CorrectorParams {
        CorrectorParams {
            momentum: self.momentum,
            max_iterations: self.refine_iterations,
            tolerance: 0.0,
            stop: StopRule::Absolute,
            c_bar: self.refine_c_bar,
            robust: true,
            ..*base
        }
    }

    /// Rejects settings the stages cannot run with; `what` names the source.
    pub fn validate(&self, what: &str) -> crate::error::Result<()> {
        let bad_angle = self
            .angles_deg
            .iter()
            .copied()
            .find(|a| !a.is_finite())
            .unwrap_or(0.0);
        crate::error::check_ranges(
            what,
            &[
                ("angles_deg", bad_angle, true),
                (
                    "probe_points",
                    self.probe_points as f32,
                    self.probe_points >= 3,
                ),
                (
                    "probe_tolerance",
                    self.probe_tolerance,
                    self.probe_tolerance >= 0.0,
                ),
                (
                    "momentum",
                    self.momentum,
                    (0.0..1.0).contains(&self.momentum),
                ),
                ("refine_c_bar", self.refine_c_bar, self.refine_c_bar > 0.0),
                ("tls_c", self.tls_c, self.tls_c > 0.0),
                (
                    "refine_points",
                    self.refine_points as f32,
                    self.refine_points == 0 || self.refine_points >= 3,
                ),
                ("distinct", self.distinct, self.distinct >= 0.0),
                ("score_eps", self.score_eps, self.score_eps > 0.0),
            ],
        )
    }
}

/// `keypoints` rotated by `r` about their centroid.
pub fn rotate_about_centroid(keypoints: &[Vec3], r: Mat3) -> Vec<Vec3> {
    let c = keypoints.iter().copied().sum::<Vec3>() / keypoints.len().max(1) as f32;
    keypoints.iter().map(|k| c + r * (*k - c)).collect()
}

/// At most `n` of `points`, evenly strided from the first (all of them when there are fewer).
pub fn strided_subsample(points: &[Vec3], n: usize) -> Vec<Vec3> {
    let stride = points.len().div_ceil(n.max(1)).max(1);
    points.iter().step_by(stride).copied().collect()
}

/// The indices of the `k` lowest objectives, lowest first (NaN last; ties go to the lower
/// index).
pub fn best_starts(objectives: &[f32], k: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..objectives.len()).collect();
    order.sort_by(|&a, &b| {
        let (fa, fb) = (objectives[a], objectives[b]);
        fa.is_nan()
            .cmp(&fb.is_nan())
            .then(fa.total_cmp(&fb))
            .then(a.cmp(&b))
    });
    order.truncate(k);
    order
}

/// The index of the lowest objective (NaN never wins; ties go to the lower index).
pub fn best_start(objectives: &[f32]) -> usize {
    best_starts(objectives, 1).first().copied().unwrap_or(0)
}

/// The indices of `poses` (in order of preference) that lie at least `apart`·`d` from every
/// earlier one kept, in that order, for an object of diameter `d`; the distance is translation
/// plus rotation angle · d/2 (a point on the object's bounding sphere moves about that far).
pub fn distinct_starts(d: f32, poses: &[Pose], apart: f32) -> Vec<usize> {
    let mut kept: Vec<usize> = Vec::new();
    for (k, p) in poses.iter().enumerate() {
        let far = kept.iter().all(|&j| {
            let q = &poses[j];
            (p.translation - q.translation).length() + q.rotation_angle_to(p) * d * 0.5 >= apart * d
        });
        if far {
            kept.push(k);
        }
    }
    kept
}

/// One TLS refinement step: the Kabsch fit of the pairs (nearest certificate sample, observed
/// point) closer than `c`·D, given `nearest[j]` of each observed point `points[j]` posed by
/// the current pose into the model frame (in units of D). `None` with fewer than 3 pairs. Also
/// returns the number of pairs.
pub fn tls_step(
    model: &CadModel,
    points: &[Vec3],
    nearest: &[Nearest],
    c: f32,
) -> (Option<Pose>, usize) {
    let d = model.diameter;
    let (mut src, mut dst) = (Vec::new(), Vec::new());
    for (x, nn) in points.iter().zip(nearest) {
        if nn.distance_sq < c * c && nn.item != u32::MAX {
            src.push(model.certificate_samples_normalized[nn.item as usize] * d);
            dst.push(*x);
        }
    }
    if src.len() < 3 {
        return (None, src.len());
    }
    let k = kabsch(&src, &dst);
    (Some(Pose::new(k.rotation, k.translation)), src.len())
}

/// One TLS point-to-plane step (Gauss–Newton on Σ ((T⁻¹x − q)·n)², linearized about `pose`):
/// the same pairs as [`tls_step`], each observed point's distance measured along the normal of
/// the triangle its nearest certificate sample lies on. It converges in a few steps where the
/// point-to-point step slides slowly along flat faces. A slightly damped solve keeps the
/// directions a flat or round surface does not constrain where they are. `None` with fewer
/// than 6 pairs or a singular system. Also returns the number of pairs.
pub fn tls_step_plane(
    model: &CadModel,
    points: &[Vec3],
    nearest: &[Nearest],
    c: f32,
    pose: &Pose,
) -> (Option<Pose>, usize) {
    let inv_d = 1.0 / model.diameter as f64;
    let r_t = pose.rotation.transpose();
    let mut a = [[0.0f64; 6]; 6];
    let mut b = [0.0f64; 6];
    let mut count = 0;
    for (x, nn) in points.iter().zip(nearest) {
        if !(nn.distance_sq < c * c && nn.item != u32::MAX) {
            continue;
        }
        count += 1;
        let y = (r_t * (*x - pose.translation)).as_dvec3() * inv_d;
        let q = model.certificate_samples_normalized[nn.item as usize].as_dvec3();
        let n = model.certificate_normals[nn.item as usize].as_dvec3();
        let j = {
            let w = y.cross(n);
            [w.x, w.y, w.z, n.x, n.y, n.z]
        };
        let r0 = (y - q).dot(n);
        for (u, ju) in j.iter().enumerate() {
            for (v, jv) in j.iter().enumerate() {
                a[u][v] += ju * jv;
            }
            b[u] -= ju * r0;
        }
    }
    if count < 6 {
        return (None, count);
    }
    let damping = 1e-6 * (0..6).map(|k| a[k][k]).sum::<f64>() / 6.0 + 1e-12;
    for (k, row) in a.iter_mut().enumerate() {
        row[k] += damping;
    }
    let Some(delta) = solve6(a, b) else {
        return (None, count);
    };
    let omega = glam::DVec3::new(delta[0], delta[1], delta[2]);
    let v = glam::DVec3::new(delta[3], delta[4], delta[5]) * model.diameter as f64;
    // y' = R_δ y + v in the model frame: x = R R_δᵀ (y' − v) + t.
    let r_delta = Mat3::from_axis_angle(omega.normalize_or_zero().as_vec3(), omega.length() as f32);
    let rotation = pose.rotation * r_delta.transpose();
    let translation = pose.translation - rotation * v.as_vec3();
    (Some(Pose::new(rotation, translation)), count)
}

/// `a x = b` by Gaussian elimination with partial pivoting; `None` when a pivot vanishes.
fn solve6(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> Option<[f64; 6]> {
    for col in 0..6 {
        let pivot = (col..6).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-300 || !a[pivot][col].is_finite() {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..6 {
            let f = a[row][col] / a[col][col];
            for k in col..6 {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0f64; 6];
    for row in (0..6).rev() {
        let s: f64 = (row + 1..6).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

/// Whether the TLS refinement has stopped moving: translation change plus rotation change
/// (radians, times D) below 1e-4·D.
pub fn settled(model: &CadModel, before: &Pose, after: &Pose) -> bool {
    let moved = (after.translation - before.translation).length()
        + before.rotation_angle_to(after) * model.diameter;
    moved < 1e-4 * model.diameter
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_are_the_estimate_then_rotations_about_its_centroid() {
        let p = MultistartParams::default();
        let r = p.rotations();
        assert_eq!(r.len(), 13);
        assert_eq!(r[0], Mat3::IDENTITY);
        let kp = [
            Vec3::new(1.0, 0.0, 10.0),
            Vec3::new(-1.0, 0.0, 10.0),
            Vec3::new(0.0, 2.0, 10.0),
        ];
        let c = Vec3::new(0.0, 2.0 / 3.0, 10.0);
        for m in &r[1..] {
            let out = rotate_about_centroid(&kp, *m);
            let oc = out.iter().copied().sum::<Vec3>() / 3.0;
            assert!((oc - c).length() < 1e-5);
            // Distances to the centroid are kept, the configuration moved.
            for (a, b) in kp.iter().zip(&out) {
                assert!(((*a - c).length() - (*b - c).length()).abs() < 1e-5);
            }
            assert!(out.iter().zip(&kp).any(|(a, b)| (*a - *b).length() > 0.1));
        }
        // +30° about z turns x toward y.
        let z30 = r[5];
        assert!((z30 * Vec3::X - Vec3::new(0.866_025_4, 0.5, 0.0)).length() < 1e-5);
    }

    #[test]
    fn subsample_and_selection() {
        let pts: Vec<Vec3> = (0..10).map(|i| Vec3::splat(i as f32)).collect();
        assert_eq!(strided_subsample(&pts, 4).len(), 4); // stride 3: 0, 3, 6, 9
        assert_eq!(strided_subsample(&pts, 4)[3], Vec3::splat(9.0));
        assert_eq!(strided_subsample(&pts, 100).len(), 10);
        assert_eq!(strided_subsample(&pts, 5).len(), 5);
        assert_eq!(best_start(&[3.0, 1.0, 1.0, 2.0]), 1);
        assert_eq!(best_start(&[f32::NAN, 2.0, 1.0]), 2);
        assert_eq!(best_start(&[0.5, f32::NAN]), 0);
        assert_eq!(
            best_starts(&[3.0, f32::NAN, 1.0, 1.0, 0.5], 3),
            vec![4, 2, 3]
        );
        assert_eq!(best_starts(&[f32::NAN, 2.0], 5), vec![1, 0]);
    }

    #[test]
    fn distinct_starts_drop_near_duplicates_in_order() {
        let at = |x: f32, deg: f32| {
            Pose::new(
                Mat3::from_axis_angle(Vec3::Z, deg.to_radians()),
                Vec3::new(x, 0.0, 500.0),
            )
        };
        // D = 100, apart 0.05 → 5 mm; 0.1 rad of rotation counts 5 mm.
        let poses = [
            at(0.0, 0.0),
            at(4.0, 0.0),   // 4 mm from the first: same basin
            at(6.0, 0.0),   // 6 mm: distinct
            at(0.0, 2.0),   // 1.7 mm of rotation: same as the first
            at(0.0, 10.0),  // 8.7 mm: distinct
            at(10.0, 10.0), // 10 mm from the last kept, 11.5 from #2: distinct
        ];
        assert_eq!(distinct_starts(100.0, &poses, 0.05), vec![0, 2, 4, 5]);
        assert_eq!(distinct_starts(100.0, &poses, 0.0), vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(distinct_starts(100.0, &poses[..1], 1.0), vec![0]);
        assert!(distinct_starts(100.0, &[], 0.05).is_empty());
    }

    #[test]
    fn stage_params_keep_the_model_weights() {
        let base = CorrectorParams {
            kappa: 3.0,
            theta: 7.0,
            ..Default::default()
        };
        let p = MultistartParams::default();
        let probe = p.probe(&base, p.screen_iterations);
        assert_eq!(
            (probe.kappa, probe.theta, probe.c_bar),
            (3.0, 7.0, base.c_bar)
        );
        assert_eq!((probe.stop, probe.max_iterations), (StopRule::Relative, 60));
        let conv = p.converge(&base);
        assert_eq!((conv.kappa, conv.c_bar, conv.tolerance), (3.0, 0.05, 0.0));
        assert!(p.validate("x").is_ok());
        let bad = MultistartParams {
            tls_c: 0.0,
            ..Default::default()
        };
        assert!(bad.validate("x").unwrap_err().to_string().contains("tls_c"));
    }
}
