//! The engine side of ensemble self-training (docs/ARCHITECTURE.md §12): one batched *training step* that
//! corrects every estimator's output, certifies it, forms the paper's ensemble loss
//! (eq. loss-train in its K-estimator form) and returns, per estimator, its share of the loss
//! and the gradient of that share with respect to the estimator's own output.
//!
//! The heavy parts — nearest neighbours of `L_self` and of both directions of `L_sup`, and the
//! sums that form each term's pose derivative `(g_t, G_R)` — are [`crate::ensemble::terms`],
//! run by the backend (WGSL kernel `shaders/loss_terms.wgsl` on the GPU, its CPU twin on the
//! CPU). What remains per estimate (the Kabsch vector-Jacobian product over N keypoints, the
//! chain rule to a pose) is done here on the host, identically for both backends.

pub mod batch;
pub mod step;

pub use batch::{EstimateInput, TrainingBatch};
pub use step::{training_step, EstimateStep, TrainingStep};

use serde::{Deserialize, Serialize};

/// How the gradient passes through the corrector (docs/ARCHITECTURE.md §12, "Which gradient").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GradientRule {
    /// Δ held constant (∂y/∂ỹ = I): the terms on T̂_k reach ỹ_k through Kabsch; the
    /// correction term adds its implicit gradient −2λΔ/(N·D²) (see [`step`]).
    #[default]
    StraightThrough,
    /// Paper Prop. 1 (∂Δ*/∂ỹ = −I): only the correction term trains, −2λΔ/(N·D²).
    Implicit,
}

impl GradientRule {
    /// Parses `straight_through` / `implicit` (the Python API's strings).
    pub fn parse(s: &str) -> crate::Result<Self> {
        match s {
            "straight_through" => Ok(GradientRule::StraightThrough),
            "implicit" => Ok(GradientRule::Implicit),
            other => Err(crate::Error::invalid(
                "training step",
                "rule",
                format!("unknown rule {other:?} (expected \"straight_through\" or \"implicit\")"),
            )),
        }
    }
}

/// Settings of a training step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingParams {
    pub rule: GradientRule,
    /// How each estimate is corrected ([`crate::correction::correct`]); multistart runs its
    /// default stages, with the depth check where the batch has depth.
    pub method: crate::corrector::Method,
    /// λ, the weight of the correction term `λ Σ_k ‖Δ_k‖²/(N·D²)` (authors' code: 1; 0 gives
    /// the paper's equation alone).
    pub weight: f32,
    /// ν, the weight of the pseudo-label term `ν Σ_k ‖ỹ_k − ŷ*‖²/(N·D²)`, where ŷ* is the
    /// ensemble's output when it is certified: the corrected keypoints of the first certified
    /// estimate in estimator order (0, the default: the paper's loss and the authors' term only;
    /// see [`step`]).
    #[serde(default)]
    pub pseudo_label: f32,
}

impl Default for TrainingParams {
    fn default() -> Self {
        TrainingParams {
            rule: GradientRule::StraightThrough,
            method: crate::corrector::Method::Robust,
            weight: 1.0,
            pseudo_label: 0.0,
        }
    }
}
