//! Values of the self-training losses (paper eqs. loss-self, loss-sup), in coordinates divided
//! by D like the corrector, as the [`super::terms`] the training step differentiates:
//!
//! - `L_self(X, T̂) = 1/n Σ_i ρ(min_j ‖x_i − T̂ c_j‖)` with ρ(z) = min(z², c̄²);
//! - `L_sup(T̂, T') = 1/m Σ_i min_j ‖T̂ c_i − T' c_j‖² + 1/m Σ_j min_i ‖T̂ c_i − T' c_j‖²`
//!   (the symmetric squared chamfer, i.e. an ADD-S between the posed dense samples).
//!
//! The ensemble loss over K estimators, with its gradients, is [`crate::training`]'s step.

use glam::Vec3;

use super::terms::{evaluate, LossTerm, Queries, Wrt};
use crate::math::Pose;
use crate::model::CadModel;

/// `L_self` for `points` (camera frame, mm) at `pose`, truncated at `c_bar` (fraction of D).
pub fn loss_self(model: &CadModel, points: &[Vec3], pose: &Pose, c_bar: f32) -> f32 {
    let term = LossTerm {
        model: 0,
        queries: Queries::Points { row: 0 },
        source: Pose::IDENTITY,
        search: *pose,
        truncation: c_bar,
        wrt: Wrt::Search,
    };
    evaluate(model, &term, points).value
}

/// `L_sup(T̂, T')` between the model's dense samples posed at `estimate` and at `target`.
pub fn loss_sup(model: &CadModel, estimate: &Pose, target: &Pose) -> f32 {
    let one_way = |source: &Pose, search: &Pose| {
        let term = LossTerm {
            model: 0,
            queries: Queries::Samples,
            source: *source,
            search: *search,
            truncation: f32::INFINITY,
            wrt: Wrt::Search,
        };
        evaluate(model, &term, &[]).value
    };
    one_way(estimate, target) + one_way(target, estimate)
}
