//! The multi-start corrector's settings and the corrector parameters of its stages
//! ([`super`] explains the method).

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

use crate::corrector::{CorrectorParams, StopRule};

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
    /// Points per instance in the converge stage (an evenly strided subsample of at most this
    /// many; 0: all). 2000: on 640×480 views (5,000–15,000 points per instance) the same
    /// accuracy and certified fraction to 0.2 points as all points, at half the time (with
    /// `tls_points`; docs/PERFORMANCE.md, "Fewer points where they add nothing").
    pub refine_points: usize,
    /// With a pose check (the pipeline's: the depth image), how many further distinct starts
    /// are converged and refined for an instance whose winner fails it (0: none).
    pub alternates: usize,
    /// With a pose check: check ỹ's own result (probed, converged, refined) first and search
    /// the other starts only for the instances where it fails.
    pub cascade: bool,
    /// In the cascade, where ỹ's result fails the check: ỹ's own pose (the Kabsch fit of ỹ)
    /// refined by the TLS stage alone, without the robust descent, is checked next, before
    /// the full search. On small masks that bled onto neighbours the descent from ỹ follows
    /// their points away from a ỹ that was right. Off by default: it certifies more of the
    /// batch job's estimates at the same precision, but self-training the L bracket with it
    /// ended 1.0–1.3 AUC points lower on average (5 of 6 runs; docs/SELF_TRAINING.md).
    pub tls_from_start: bool,
    /// Tolerance of the pose check's score of unrefined hypotheses, fraction of D.
    pub score_eps: f32,
    /// Probe results closer than this (fraction of D: translation plus rotation angle · D/2)
    /// to a better one count as the same basin and are not tried as alternates.
    pub distinct: f32,
    /// Correspondence gate of the TLS refinement, fraction of D.
    pub tls_c: f32,
    /// Iteration cap of the TLS refinement (0: none).
    pub tls_iterations: u32,
    /// Points per instance in the TLS refinement (an evenly strided subsample of at most this
    /// many; 0: all).
    pub tls_points: usize,
    /// Point-to-plane TLS steps ([`tls_step_plane`]) instead of point-to-point ([`tls_step`]).
    pub tls_plane: bool,
    /// The TLS refinement leaves a point unpaired when its nearest sample's normal makes a
    /// cosine above this with the viewing ray (the sample faces away from the camera; 1: none
    /// is left out) and the point lies off the sample within acos(`tls_back_facing_along`)
    /// of that normal (see `drop_back_facing` in [`super::driver`]).
    pub tls_back_facing: f32,
    /// See `tls_back_facing` (0: every point whose sample faces away is left unpaired).
    pub tls_back_facing_along: f32,
    /// With a pose check: the model's near-symmetries tried last. The result is turned about
    /// the model's own axes by each turn of [`crate::model::turns::near_symmetries`] whose
    /// ADD-S is at most this (units of D; 0: none), each turned pose probed, converged and
    /// refined as ỹ is, and the turn the check passes with the highest agreement
    /// (`frac3d · ratio2d`) replaces the result where it agrees better by more than
    /// [`MultistartParams::turn_margin`] or the result fails the check. The corrector's objective and the
    /// certificate barely tell such turns apart (the mug about its axis), so the search starts
    /// from each and lets the evidence choose (see [`super`]). Off (0) by default: on the
    /// 192-image set of docs/PERFORMANCE.md, whose estimates are the truth plus noise, it
    /// tripled the time and lowered the AUC by 0.2 points; 0.03 (turns that leave a pose accurate to ADD-S at 0.05·D,
    /// of the bundled models the mug's 11 turns about its axis and its half turns about x and y)
    /// is what `certipose.selftrain` runs with, whose estimators confuse such turns.
    pub turns: f32,
    /// How much better (in agreement, `frac3d · ratio2d`) a turn must agree with the
    /// observation than the result to replace it. 0.03: where the view barely resolves what
    /// tells the turns apart (the demo's 320×240 mugs) their agreements differ by a few
    /// hundredths of noise, and the result, started from the estimate, is kept (measured in
    /// docs/SELF_TRAINING.md, "Near-symmetric turns").
    pub turn_margin: f32,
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
            refine_points: 2000,
            alternates: 2,
            cascade: true,
            tls_from_start: false,
            score_eps: 0.05,
            distinct: 0.05,
            tls_c: 0.03,
            tls_iterations: 15,
            tls_points: 4000,
            tls_plane: true,
            tls_back_facing: 0.0,
            tls_back_facing_along: 0.5,
            turns: 0.0,
            turn_margin: 0.03,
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
        crate::error::check_ranges(what, &crate::error::Ranged::ranges(self))
    }
}

impl crate::error::Ranged for MultistartParams {
    fn ranges(&self) -> Vec<crate::error::RangeCheck> {
        let bad_angle = self
            .angles_deg
            .iter()
            .copied()
            .find(|a| !a.is_finite())
            .unwrap_or(0.0);
        vec![
            ("angles_deg", bad_angle, true, "finite degrees"),
            (
                "probe_points",
                self.probe_points as f32,
                self.probe_points >= 3,
                ">= 3",
            ),
            (
                "probe_tolerance",
                self.probe_tolerance,
                self.probe_tolerance >= 0.0,
                ">= 0",
            ),
            (
                "momentum",
                self.momentum,
                (0.0..1.0).contains(&self.momentum),
                "in [0, 1)",
            ),
            (
                "refine_c_bar",
                self.refine_c_bar,
                self.refine_c_bar > 0.0,
                "> 0",
            ),
            ("tls_c", self.tls_c, self.tls_c > 0.0, "> 0"),
            (
                "tls_back_facing",
                self.tls_back_facing,
                (-1.0..=1.0).contains(&self.tls_back_facing),
                "in [-1, 1]",
            ),
            (
                "tls_back_facing_along",
                self.tls_back_facing_along,
                (0.0..=1.0).contains(&self.tls_back_facing_along),
                "in [0, 1]",
            ),
            (
                "refine_points",
                self.refine_points as f32,
                self.refine_points == 0 || self.refine_points >= 3,
                "0 (all) or >= 3",
            ),
            (
                "tls_points",
                self.tls_points as f32,
                self.tls_points == 0 || self.tls_points >= 6,
                "0 (all) or >= 6",
            ),
            ("distinct", self.distinct, self.distinct >= 0.0, ">= 0"),
            ("score_eps", self.score_eps, self.score_eps > 0.0, "> 0"),
            (
                "turns",
                self.turns,
                (0.0..1.0).contains(&self.turns),
                "in [0, 1) (fraction of D; 0: off)",
            ),
            (
                "turn_margin",
                self.turn_margin,
                self.turn_margin >= 0.0,
                ">= 0",
            ),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
