//! Corrector parameters (DESIGN §5). Defaults are the authors' released code.

use serde::{Deserialize, Serialize};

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
        crate::error::check_ranges(
            what,
            &[
                ("kappa", self.kappa, self.kappa >= 0.0),
                ("theta", self.theta, self.theta >= 0.0),
                ("c_bar", self.c_bar, self.c_bar > 0.0),
                ("lr", self.lr, self.lr > 0.0),
                (
                    "momentum",
                    self.momentum,
                    (0.0..1.0).contains(&self.momentum),
                ),
                ("tolerance", self.tolerance, self.tolerance >= 0.0),
            ],
        )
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
