//! Training-facing losses of the ensemble self-training (paper eqs. loss-self, loss-sup,
//! loss-train), computed in coordinates divided by D like the corrector:
//!
//! - `L_self(X, T̂) = 1/n Σ_i ρ(min_j ‖x_i − T̂ c_j‖)` with ρ(z) = min(z², c̄²);
//! - `L_sup(T̂, T') = 1/m Σ_i min_j ‖T̂ c_i − T' c_j‖² + 1/m Σ_j min_i ‖T̂ c_i − T' c_j‖²`
//!   (the symmetric squared chamfer, i.e. an ADD-S between the posed dense samples);
//! - per observation, `Σ_k oc_k [L_self(X, T̂_k) + Σ_{k'≠k} L_sup(T̂_k', T̂_k)]`, plus the
//!   authors' correction loss `mean_k ‖Δ_k‖²`.

use glam::Vec3;

use crate::math::Pose;
use crate::model::CadModel;
use crate::nn::KdTree;

/// `L_self` for `points` (camera frame, mm) at `pose`, truncated at `c_bar` (fraction of D).
pub fn loss_self(model: &CadModel, points: &[Vec3], pose: &Pose, c_bar: f32) -> f32 {
    if points.is_empty() {
        return 0.0;
    }
    let inv_d = 1.0 / model.diameter;
    let index = model.sample_index();
    let c2 = c_bar * c_bar;
    let mut pairs = 0;
    let sum: f32 = points
        .iter()
        .map(|x| {
            let q = pose.inverse_transform_point(*x) * inv_d;
            index
                .nearest_one_with_max_dist(q, c_bar, &mut pairs)
                .distance_sq
                .min(c2)
        })
        .sum();
    sum / points.len() as f32
}

/// `L_sup(T̂, T')` between the model's dense samples posed at `estimate` and at `target`.
pub fn loss_sup(model: &CadModel, estimate: &Pose, target: &Pose) -> f32 {
    let c = &model.samples_normalized;
    let tree = KdTree::new(c);
    let scale = 1.0 / model.diameter;
    let (te, tt) = (estimate.translation * scale, target.translation * scale);
    let one_way = |from: &Pose, tf: Vec3, to: &Pose, tt: Vec3| -> f32 {
        c.iter()
            .map(|p| {
                let x = from.rotation * *p + tf;
                tree.nearest_one(to.rotation.transpose() * (x - tt))
                    .distance_sq
            })
            .sum::<f32>()
            / c.len() as f32
    };
    one_way(estimate, te, target, tt) + one_way(target, tt, estimate, te)
}

/// The ensemble loss of one observation, split by the estimator each term trains.
#[derive(Clone, Debug, PartialEq)]
pub struct EnsembleLoss {
    /// Loss on estimator k: `oc_k L_self(X, T̂_k) + Σ_{k'≠k} oc_k' L_sup(T̂_k, T̂_k')`.
    pub per_estimator: Vec<f32>,
    /// `mean_k ‖Δ_k‖²` (units of D²).
    pub correction: f32,
    pub total: f32,
}

/// The ensemble loss for the corrected poses `poses[k]`, their certificates `certified[k]` and
/// corrections `deltas[k]` (mm) of one observation with points `points`.
pub fn ensemble_loss(
    model: &CadModel,
    points: &[Vec3],
    poses: &[Pose],
    certified: &[bool],
    deltas: &[Vec<Vec3>],
    c_bar: f32,
) -> EnsembleLoss {
    let k = poses.len();
    let mut per_estimator = vec![0.0f32; k];
    for a in 0..k {
        if !certified[a] {
            continue;
        }
        per_estimator[a] += loss_self(model, points, &poses[a], c_bar);
        for (b, slot) in per_estimator.iter_mut().enumerate() {
            if b != a {
                // Supervision from the certified estimate a trains estimator b.
                *slot += loss_sup(model, &poses[b], &poses[a]);
            }
        }
    }
    let inv_d2 = 1.0 / (model.diameter * model.diameter);
    let correction = if deltas.is_empty() {
        0.0
    } else {
        deltas
            .iter()
            .map(|d| d.iter().map(|v| v.length_squared()).sum::<f32>() * inv_d2)
            .sum::<f32>()
            / deltas.len() as f32
    };
    let total = per_estimator.iter().sum::<f32>() + correction;
    EnsembleLoss {
        per_estimator,
        correction,
        total,
    }
}
