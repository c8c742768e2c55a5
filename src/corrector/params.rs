//! Corrector parameters (docs/ARCHITECTURE.md §5). Defaults are the authors' released code.

use serde::{Deserialize, Serialize};

use crate::error::Ranged;
use crate::nn::NnMethod;

/// When an instance stops iterating.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum StopRule {
    /// `|F − F_prev| ≤ tolerance` (the authors' code).
    #[default]
    Absolute,
    /// `|F − F_prev| ≤ tolerance · |F_prev|`.
    Relative,
}

/// Parameters of the robust (or non-robust) corrector; settable per model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CorrectorParams {
    /// Weight κ of the point term.
    pub kappa: f32,
    /// Weight θ of the keypoint-consistency term (0 gives the paper's plain objective).
    pub theta: f32,
    /// TLS truncation c̄ (fraction of D).
    pub c_bar: f32,
    /// Step size.
    pub lr: f32,
    /// Momentum γ (0 gives constant-step gradient descent).
    pub momentum: f32,
    pub max_iterations: u32,
    pub tolerance: f32,
    pub stop: StopRule,
    /// `true`: ρ(z) = min(z², c̄²); `false`: ρ(z) = z² (non-robust, C3PO).
    pub robust: bool,
    #[serde(skip)]
    pub nn: NnMethod,
}

impl Default for CorrectorParams {
    fn default() -> Self {
        CorrectorParams {
            kappa: 10.0,
            theta: 50.0,
            c_bar: 0.1,
            lr: 0.1,
            momentum: 0.1,
            max_iterations: 100,
            tolerance: 1e-4,
            stop: StopRule::Absolute,
            robust: true,
            nn: NnMethod::Auto,
        }
    }
}

impl CorrectorParams {
    /// The non-robust corrector with otherwise default parameters.
    pub fn non_robust() -> Self {
        CorrectorParams {
            robust: false,
            ..Default::default()
        }
    }

    /// Rejects values the corrector cannot run with (NaN, negative weights, c̄ or step ≤ 0,
    /// momentum outside [0, 1)). `what` names the source; the error names the field.
    pub fn validate(&self, what: &str) -> crate::error::Result<()> {
        crate::error::check_ranges(what, &self.ranges())
    }

    /// Whether the stopping rule is met. Never before a first step (`f_prev` infinite): with
    /// the relative rule `tol·|∞| = ∞` would otherwise stop every instance at once.
    #[inline]
    pub fn converged(&self, f: f32, f_prev: f32) -> bool {
        if !f_prev.is_finite() {
            return false;
        }
        let change = (f - f_prev).abs();
        match self.stop {
            StopRule::Absolute => change <= self.tolerance,
            StopRule::Relative => change <= self.tolerance * f_prev.abs(),
        }
    }
}

impl crate::error::Ranged for CorrectorParams {
    fn ranges(&self) -> Vec<crate::error::RangeCheck> {
        vec![
            ("kappa", self.kappa, self.kappa >= 0.0, ">= 0"),
            ("theta", self.theta, self.theta >= 0.0, ">= 0"),
            ("c_bar", self.c_bar, self.c_bar > 0.0, "> 0"),
            ("lr", self.lr, self.lr > 0.0, "> 0"),
            (
                "momentum",
                self.momentum,
                (0.0..1.0).contains(&self.momentum),
                "in [0, 1)",
            ),
            ("tolerance", self.tolerance, self.tolerance >= 0.0, ">= 0"),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stopping_rules_compare_the_change_with_the_tolerance() {
        let abs = CorrectorParams {
            tolerance: 0.5,
            ..Default::default()
        };
        // Never before a first step, whatever F is.
        assert!(!abs.converged(1.0, f32::INFINITY));
        assert!(!abs.converged(f32::INFINITY, f32::INFINITY));
        // |F − F_prev| ≤ tol, in either direction; the bound itself stops.
        assert!(abs.converged(1.0, 1.5));
        assert!(abs.converged(1.5, 1.0));
        assert!(abs.converged(1.0, 1.25));
        assert!(!abs.converged(1.0, 1.75));
        assert!(!abs.converged(-1.0, 1.0));

        let rel = CorrectorParams {
            stop: StopRule::Relative,
            tolerance: 0.25,
            ..Default::default()
        };
        assert!(!rel.converged(3.0, f32::INFINITY));
        // |F − F_prev| ≤ tol·|F_prev|: 1 ≤ 0.25·4, 1.5 > 0.25·4.
        assert!(rel.converged(3.0, 4.0));
        assert!(!rel.converged(2.5, 4.0));
        assert!(rel.converged(-3.0, -4.0));
        // The absolute rule at the same numbers disagrees: the rules are not interchangeable.
        let abs_quarter = CorrectorParams {
            tolerance: 0.25,
            ..Default::default()
        };
        assert!(!abs_quarter.converged(3.0, 4.0));
        assert!(abs_quarter.converged(0.1, 0.2) && !rel.converged(0.1, 0.2));
    }

    #[test]
    fn validation_accepts_the_range_ends_and_names_the_field_beyond_them() {
        let d = CorrectorParams::default();
        assert!(d.validate("t").is_ok());
        let nr = CorrectorParams::non_robust();
        assert!(!nr.robust && nr.validate("t").is_ok());
        assert_eq!(CorrectorParams { robust: true, ..nr }, d);
        // Zero weights, momentum and tolerance are allowed ...
        let ends = CorrectorParams {
            kappa: 0.0,
            theta: 0.0,
            momentum: 0.0,
            tolerance: 0.0,
            ..d
        };
        assert!(ends.validate("t").is_ok());
        // ... a zero truncation or step, momentum 1, negative, NaN and infinite values are not.
        for (field, bad) in [
            ("kappa", CorrectorParams { kappa: -1.0, ..d }),
            (
                "kappa",
                CorrectorParams {
                    kappa: f32::NAN,
                    ..d
                },
            ),
            ("theta", CorrectorParams { theta: -1.0, ..d }),
            ("c_bar", CorrectorParams { c_bar: 0.0, ..d }),
            (
                "c_bar",
                CorrectorParams {
                    c_bar: f32::INFINITY,
                    ..d
                },
            ),
            ("lr", CorrectorParams { lr: 0.0, ..d }),
            ("lr", CorrectorParams { lr: -0.1, ..d }),
            ("momentum", CorrectorParams { momentum: 1.0, ..d }),
            (
                "momentum",
                CorrectorParams {
                    momentum: -0.1,
                    ..d
                },
            ),
            (
                "tolerance",
                CorrectorParams {
                    tolerance: -1e-3,
                    ..d
                },
            ),
        ] {
            let err = bad.validate("obj_id 7").unwrap_err().to_string();
            assert!(
                err.contains("obj_id 7") && err.contains(field),
                "{field}: {err}"
            );
        }
    }
}
