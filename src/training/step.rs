//! One training step (docs/ARCHITECTURE.md §12) over a whole batch, on any backend.
//!
//! 1. correct every estimate by [`TrainingParams::method`] through
//!    [`crate::correction::correct`] (one batch for all observations × estimators; the robust
//!    corrector by default, multistart with its depth check where the batch has depth);
//! 2. certify every corrected pose (one backend call; the depth certificate where the
//!    parameters ask for it, which needs the batch's depth);
//! 3. evaluate the loss terms on the corrected poses (one backend call): `L_self(X, T̂_k)` for
//!    every certified k, and for every trained k and certified k' ≠ k the two directions of
//!    `L_sup(T̂_k, T̂_k')`, each differentiated with respect to T̂_k only (the certified
//!    estimate supervises, it is not moved);
//! 4. per estimate, on the host: the share of the loss, the Kabsch vector-Jacobian product
//!    from the pose derivative `(g_t, G_R)` to the corrected keypoints, the correction term and
//!    the chain rule to a pose for pose-only estimators.
//!
//! The share of estimator k in observation o is
//! `oc_k L_self(X, T̂_k) + Σ_{k'≠k} oc_k' L_sup(T̂_k, T̂_k') + λ ‖Δ_k‖²/(N·D²) + ν ‖ỹ_k − ŷ*‖²/(N·D²)`,
//! and the shares sum to the paper's `L` (eq. loss-train, K-estimator form), plus the authors'
//! correction term, plus a pseudo-label term (beyond the paper; ν = 0 by default).
//!
//! **The pseudo-label term.** ŷ* is the ensemble's output where it is certified: the corrected
//! keypoints of the first certified estimate in estimator order (the ensemble's preference
//! order), or with [`super::PseudoLabelPick::Scored`] of the certified estimate whose
//! certificate agrees best (largest `frac3d · ratio2d`). Every estimator of that observation is
//! pulled toward it, as if ŷ* were its label; an observation with no certified estimate adds
//! nothing. The correction term, by contrast, pulls each estimate toward its *own* correction
//! whether or not that is certified, and an uncertified correction is often in the wrong basin.
//! ŷ* is a constant (a label): the gradient is `2ν (ỹ_k − ŷ*)/(N·D²)` under either rule. For
//! the estimator that owns ŷ* the term is `ν ‖Δ_k‖²/(N·D²)`: the correction term, gated by its
//! certificate.
//!
//! **Gradients** (with respect to ỹ_k in 1/mm; certificates are constants):
//! - `implicit`: `−2λ Δ_k/(N·D²)` alone (Prop. 1 makes every term on T̂_k constant in ỹ_k).
//! - `straight_through`: with Δ_k held constant the terms on T̂_k pass through Kabsch,
//!   `R (Q − Qᵀ)(b_k − b̄) + g_t/N` (divided by D for mm), **plus** the correction term's
//!   `−2λ Δ_k/(N·D²)`. docs/ARCHITECTURE.md §12 records the choice for the correction term under this
//!   rule: holding Δ constant there as well would make λ train nothing, so it keeps its
//!   implicit-rule gradient
//!   (the authors' code takes it against detached corrected keypoints). With λ = 0 the rule
//!   is exactly "Δ frozen".
//!
//! **Methods without a gradient of their own.** Naive, ICP and multistart make choices (a
//! start, ICP's pairs) that have no derivative. For them the gradient is taken at the pose
//! they return, as if it came from the corrector: `Δ_k = ŷ_k − ỹ_k` with ŷ_k the model's
//! keypoints at that pose, the straight-through rule through Kabsch at ŷ_k, and the
//! correction term's `−2λ Δ_k/(N·D²)` (tested against finite differences with the choice
//! held fixed, in `tests/training_gradient.rs`).
//!
//! A pose-only estimator (ỹ = R̃ b + t̃) gets `∂L/∂t̃ = Σ_j g_j` and `∂L/∂R̃ = Σ_j g_j b_jᵀ`.

use glam::{Mat3, Vec3};

use super::batch::{EstimateInput, TrainingBatch};
use super::{GradientRule, TrainingParams};
use crate::backend::Backend;
use crate::batch::CertificateBatch;
use crate::certificate::{Certificate, CertificateParams};
use crate::correction::{correct, Instance, Settings, View};
use crate::corrector::{Correction, CorrectorParams, IcpParams};
use crate::ensemble::terms::{LossTerm, LossTermBatch, Queries, Wrt};
use crate::error::{Error, Result};
use crate::math::kabsch;
use crate::math::kabsch::outer;
use crate::model::ModelLibrary;
use crate::multistart::MultistartParams;

/// What a training step returns for one (observation, estimator).
#[derive(Clone, Debug, PartialEq)]
pub struct EstimateStep {
    /// This estimator's share of L (see the module docs).
    pub loss: f32,
    /// `oc_k L_self(X, T̂_k)` (0 when not certified).
    pub loss_self: f32,
    /// `Σ_{k'≠k} oc_k' L_sup(T̂_k, T̂_k')`.
    pub loss_sup: f32,
    /// `λ ‖Δ_k‖²/(N·D²)`.
    pub loss_correction: f32,
    /// `ν ‖ỹ_k − ŷ*‖²/(N·D²)` (0 without a certified estimate of the observation).
    pub loss_pseudo: f32,
    pub certificate: Certificate,
    /// Corrected keypoints, pose T̂_k, objective, iterations.
    pub correction: Correction,
    /// Δ_k = ŷ_k − ỹ_k, mm.
    pub delta: Vec<Vec3>,
    /// ∂L/∂ỹ_k, 1/mm.
    pub grad_keypoints: Vec<Vec3>,
    /// For a pose-only estimate: (∂L/∂R̃ as a 3×3 matrix, ∂L/∂t̃ in 1/mm).
    pub grad_pose: Option<(Mat3, Vec3)>,
}

/// The result of a training step: `estimates[k][o]`.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingStep {
    pub estimates: Vec<Vec<EstimateStep>>,
    /// Distance evaluations spent on the loss terms.
    pub pairs: u64,
}

impl TrainingStep {
    /// L of observation o (the sum of the shares).
    pub fn total(&self, o: usize) -> f32 {
        self.estimates.iter().map(|e| e[o].loss).sum()
    }
}

/// Whose term a loss-term evaluation is.
#[derive(Clone, Copy)]
enum Role {
    SelfLoss,
    Sup,
}

/// Runs one training step on `backend`. `corrector[m]` and `certificate[m]` apply to model m
/// of `library`; the L_self truncation is the corrector's c̄.
pub fn training_step(
    backend: &dyn Backend,
    library: &ModelLibrary,
    corrector: &[CorrectorParams],
    certificate: &[CertificateParams],
    batch: &TrainingBatch,
    params: &TrainingParams,
) -> Result<TrainingStep> {
    for (field, value, symbol) in [
        ("weight", params.weight, "λ"),
        ("pseudo_label", params.pseudo_label, "ν"),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(Error::invalid(
                "training step",
                field,
                format!("{value} is out of range ({symbol} ≥ 0)"),
            ));
        }
    }
    let (big_k, big_b) = (batch.estimators(), batch.len());
    let idx = |k: usize, o: usize| k * big_b + o;

    // 1. Correct, through the engine's one correction path.
    let mut inputs = Vec::with_capacity(big_k * big_b);
    for k in 0..big_k {
        for o in 0..big_b {
            let m = batch.model[o] as usize;
            inputs.push(batch.estimates[k][o].keypoints(&library.models[m]));
        }
    }
    let views: Vec<Option<View>> = (0..big_b)
        .map(|o| {
            batch.depth[o].as_ref().map(|d| View {
                camera: batch.cameras[o],
                mask: batch.masks[o].clone(),
                depth: d.clone(),
            })
        })
        .collect();
    let instances: Vec<Instance> = (0..big_k * big_b)
        .map(|i| {
            let o = i % big_b;
            Instance {
                model: batch.model[o] as usize,
                points: batch.points_of(o),
                keypoints: &inputs[i],
                view: views[o].as_ref(),
            }
        })
        .collect();
    let icp = IcpParams::default();
    let multistart = MultistartParams {
        turns: params.turns,
        ..Default::default()
    };
    let settings = Settings {
        method: params.method,
        corrector,
        certificate,
        multistart: &multistart,
        icp: &icp,
    };
    let corrections = correct(backend, library, &settings, &instances)?;

    // 2. Certify.
    let mut certs = CertificateBatch::new();
    for k in 0..big_k {
        for o in 0..big_b {
            certs.push(
                batch.model[o] as usize,
                corrections[idx(k, o)].pose,
                batch.cameras[o],
                batch.masks[o].clone(),
                batch.points_of(o),
            );
            if let Some(d) = &batch.depth[o] {
                certs.with_depth(d.clone());
            }
        }
    }
    let mut certificates = backend.certify(library, certificate, &certs)?;
    // A diverged correction (its input pose kept) is never certified.
    for (c, corr) in certificates.iter_mut().zip(&corrections) {
        if corr.diverged {
            (c.oc, c.oc3d, c.oc2d) = (false, false, false);
        }
    }
    let oc = |k: usize, o: usize| certificates[idx(k, o)].oc;

    // 3. Loss terms on the corrected poses.
    let mut terms = LossTermBatch {
        terms: Vec::new(),
        points: batch.points.clone(),
    };
    let mut owner = Vec::new();
    for k in 0..big_k {
        for o in 0..big_b {
            let m = batch.model[o];
            let pose = corrections[idx(k, o)].pose;
            if oc(k, o) {
                terms.terms.push(LossTerm {
                    model: m,
                    queries: Queries::Points { row: o as u32 },
                    source: pose,
                    search: pose,
                    truncation: corrector[m as usize].c_bar,
                    wrt: Wrt::Search,
                });
                owner.push((idx(k, o), Role::SelfLoss));
            }
            for k2 in (0..big_k).filter(|&k2| k2 != k && oc(k2, o)) {
                let target = corrections[idx(k2, o)].pose;
                for (source, search, wrt) in
                    [(pose, target, Wrt::Source), (target, pose, Wrt::Search)]
                {
                    terms.terms.push(LossTerm {
                        model: m,
                        queries: Queries::Samples,
                        source,
                        search,
                        truncation: f32::INFINITY,
                        wrt,
                    });
                    owner.push((idx(k, o), Role::Sup));
                }
            }
        }
    }
    let values = if terms.is_empty() {
        Vec::new()
    } else {
        backend.loss_terms(library, &terms)?
    };
    let mut acc = vec![(0.0f32, 0.0f32, Vec3::ZERO, Mat3::ZERO); big_k * big_b];
    let mut pairs = 0;
    for ((i, role), v) in owner.iter().zip(&values) {
        let a = &mut acc[*i];
        match role {
            Role::SelfLoss => a.0 += v.value,
            Role::Sup => a.1 += v.value,
        }
        a.2 += v.g_t;
        a.3 += v.g_r;
        pairs += v.pairs;
    }

    // 4. Shares and gradients, per estimate. The pseudo-label of each observation: the
    // corrected keypoints of the certified estimate the pick rule takes.
    let score = |k: usize, o: usize| {
        let c = &certificates[idx(k, o)];
        c.frac3d as f64 * c.ratio2d as f64
    };
    let pseudo: Vec<Option<usize>> = (0..big_b)
        .map(|o| {
            params
                .pseudo_label_pick
                .pick(big_k, |k| oc(k, o), |k| score(k, o))
        })
        .collect();
    let mut estimates = Vec::with_capacity(big_k);
    for k in 0..big_k {
        let mut row = Vec::with_capacity(big_b);
        for o in 0..big_b {
            let i = idx(k, o);
            let model = &library.models[batch.model[o] as usize];
            let d = model.diameter;
            let big_n = model.keypoints.len() as f32;
            let correction = corrections[i].clone();
            let delta: Vec<Vec3> = correction
                .keypoints
                .iter()
                .zip(&inputs[i])
                .map(|(y, yt)| *y - *yt)
                .collect();
            let inv_nd2 = 1.0 / (big_n * d * d);
            let loss_correction =
                params.weight * delta.iter().map(|v| v.length_squared()).sum::<f32>() * inv_nd2;
            let (loss_self, loss_sup, g_t, g_r) = acc[i];
            let mut grad: Vec<Vec3> = delta
                .iter()
                .map(|dk| -2.0 * params.weight * inv_nd2 * *dk)
                .collect();
            let mut loss_pseudo = 0.0;
            if let Some(owner) = pseudo[o].filter(|_| params.pseudo_label > 0.0) {
                let target = &corrections[idx(owner, o)].keypoints;
                for ((g, y), t) in grad.iter_mut().zip(&inputs[i]).zip(target) {
                    let r = *y - *t;
                    loss_pseudo += r.length_squared();
                    *g += 2.0 * params.pseudo_label * inv_nd2 * r;
                }
                loss_pseudo *= params.pseudo_label * inv_nd2;
            }
            if params.rule == GradientRule::StraightThrough {
                let y: Vec<Vec3> = correction.keypoints.iter().map(|p| *p / d).collect();
                let reg = kabsch(&model.keypoints_normalized, &y);
                let through = reg.vjp(&model.keypoints_normalized, g_t, g_r);
                for (g, t) in grad.iter_mut().zip(through) {
                    *g += t / d;
                }
            }
            let grad_pose = match &batch.estimates[k][o] {
                EstimateInput::Pose(_) => {
                    let mut gr = Mat3::ZERO;
                    let mut gt = Vec3::ZERO;
                    for (g, b) in grad.iter().zip(&model.keypoints) {
                        gr += outer(*g, *b);
                        gt += *g;
                    }
                    Some((gr, gt))
                }
                EstimateInput::Keypoints(_) => None,
            };
            row.push(EstimateStep {
                loss: loss_self + loss_sup + loss_correction + loss_pseudo,
                loss_self,
                loss_sup,
                loss_correction,
                loss_pseudo,
                certificate: certificates[i],
                correction,
                delta,
                grad_keypoints: grad,
                grad_pose,
            });
        }
        estimates.push(row);
    }
    Ok(TrainingStep { estimates, pairs })
}
