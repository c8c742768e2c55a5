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

/// Which certified estimate of an observation is its pseudo-label ŷ* (the pseudo-label term of
/// [`step`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PseudoLabelPick {
    /// The first certified estimate in estimator order (the paper's ensemble output).
    #[default]
    First,
    /// The certified estimate whose certificate agrees best, the largest `frac3d · ratio2d`
    /// (in f64; ties to estimator order): the rule of `auc_ensemble_scored` in evaluation.
    Scored,
}

impl PseudoLabelPick {
    /// Parses `first` / `scored` (the Python API's strings).
    pub fn parse(s: &str) -> crate::Result<Self> {
        match s {
            "first" => Ok(PseudoLabelPick::First),
            "scored" => Ok(PseudoLabelPick::Scored),
            other => Err(crate::Error::invalid(
                "training step",
                "pseudo_label_pick",
                format!("unknown pick {other:?} (expected \"first\" or \"scored\")"),
            )),
        }
    }

    /// Among the estimates `0..k` of one observation, the certified one this rule takes
    /// (`certified(k)`, `score(k)` its certificate and agreement), or `None` where none is.
    pub fn pick(
        self,
        k: usize,
        certified: impl Fn(usize) -> bool,
        score: impl Fn(usize) -> f64,
    ) -> Option<usize> {
        let mut certified = (0..k).filter(|&j| certified(j));
        match self {
            PseudoLabelPick::First => certified.next(),
            PseudoLabelPick::Scored => certified.fold(None, |best, j| match best {
                Some(b) if score(b) >= score(j) => Some(b),
                _ => Some(j),
            }),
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
    /// Which certified estimate is ŷ* (default: the first, the paper's ensemble).
    #[serde(default)]
    pub pseudo_label_pick: PseudoLabelPick,
    /// Multistart's near-symmetric turns ([`crate::multistart::MultistartParams::turns`];
    /// default 0: off, as the engine's multistart).
    #[serde(default)]
    pub turns: f32,
}

impl Default for TrainingParams {
    fn default() -> Self {
        TrainingParams {
            rule: GradientRule::StraightThrough,
            method: crate::corrector::Method::Robust,
            weight: 1.0,
            pseudo_label: 0.0,
            pseudo_label_pick: PseudoLabelPick::First,
            turns: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first certified estimate, or the best-scored one with ties to the lower index;
    /// `None` where nothing is certified.
    #[test]
    fn picks_follow_their_rules() {
        let oc = [false, true, true, true];
        let score = [9.0, 0.5, 0.7, 0.7];
        let first = PseudoLabelPick::First.pick(4, |k| oc[k], |k| score[k]);
        let scored = PseudoLabelPick::Scored.pick(4, |k| oc[k], |k| score[k]);
        assert_eq!((first, scored), (Some(1), Some(2)));
        assert_eq!(
            PseudoLabelPick::Scored.pick(4, |_| false, |k| score[k]),
            None
        );
        assert_eq!(PseudoLabelPick::First.pick(0, |_| true, |_| 0.0), None);
        assert_eq!(
            PseudoLabelPick::parse("scored").unwrap(),
            PseudoLabelPick::Scored
        );
        let e = PseudoLabelPick::parse("best").unwrap_err().to_string();
        assert!(
            e.contains("pseudo_label_pick") && e.contains("\"best\""),
            "{e}"
        );
    }
}
