//! The terms of the self-training loss with their pose derivatives (docs/ARCHITECTURE.md §12), in
//! coordinates divided by D. CPU twin of `shaders/loss_terms.wgsl`: same nearest-neighbour
//! rule, same 128-lane fixed-order reduction.
//!
//! A term is a mean of (truncated) squared nearest-neighbour distances of a set of query
//! points, each moved by a *source* pose S, against the model's dense samples C posed at a
//! *search* pose T:
//!
//! ```text
//! p_i = S u_i,   q_i = T⁻¹ p_i,   c_i = NN(q_i) in C,   res_i = T c_i − p_i = R_T (c_i − q_i)
//! value = 1/n Σ_i ρ(‖res_i‖)      ρ(z) = min(z², c̄²) (truncated) or z²
//! ∂/∂T:  g_t =  2/n Σ_I res_i,   G_R =  2/n Σ_I res_i c_iᵀ
//! ∂/∂S:  g_t = −2/n Σ_I res_i,   G_R = −2/n Σ_I res_i u_iᵀ
//! ```
//!
//! with the NN assignment held at the current poses and I the points within c̄ (all points
//! when untruncated). `L_self(X, T̂)` is the term with queries X (S = identity) searched at
//! T̂, truncated at the corrector's c̄; `L_sup(T̂, T')`, the symmetric chamfer between the
//! posed samples, is two untruncated terms: C moved by T̂ searched at T' (∂/∂S) and C moved by
//! T' searched at T̂ (∂/∂T). Untruncated searches are exact at any distance
//! ([`crate::nn::SampleIndex::nearest_one_exact`]).

use glam::{Mat3, Vec3};

use crate::batch::Csr;
use crate::corrector::objective::{tree_reduce, REDUCTION_LANES};
use crate::math::kabsch::outer;
use crate::math::Pose;
use crate::model::{CadModel, ModelLibrary};

/// Where a term's query points come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Queries {
    /// Row `row` of [`LossTermBatch::points`] (camera frame, mm); the source pose is unused.
    Points { row: u32 },
    /// The model's dense samples (corrector set), moved by the source pose.
    Samples,
}

/// Which pose a term is differentiated with respect to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wrt {
    Search,
    Source,
}

/// One term to evaluate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossTerm {
    /// Index into [`ModelLibrary::models`].
    pub model: u32,
    pub queries: Queries,
    /// Poses in mm.
    pub source: Pose,
    pub search: Pose,
    /// c̄ in units of D; `f32::INFINITY` for an untruncated term.
    pub truncation: f32,
    pub wrt: Wrt,
}

/// Terms with the point clouds their `Queries::Points` rows refer to.
#[derive(Clone, Debug, Default)]
pub struct LossTermBatch {
    pub terms: Vec<LossTerm>,
    pub points: Csr<Vec3>,
}

impl LossTermBatch {
    pub fn len(&self) -> usize {
        self.terms.len()
    }

    pub fn is_empty(&self) -> bool {
        self.terms.is_empty()
    }
}

/// A term's value and its derivative with respect to the chosen pose, with the translation
/// in units of D (`g_t = ∂value/∂(t/D)`, `G_R = ∂value/∂R`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TermValue {
    pub value: f32,
    pub g_t: Vec3,
    pub g_r: Mat3,
    /// Distance evaluations spent.
    pub pairs: u64,
}

#[derive(Clone, Copy)]
struct Partial {
    value: f32,
    res: Vec3,
    outer: Mat3,
}

impl Default for Partial {
    fn default() -> Self {
        Partial {
            value: 0.0,
            res: Vec3::ZERO,
            outer: Mat3::ZERO,
        }
    }
}

/// Evaluates term `i` of `batch` (CPU twin of one workgroup of `shaders/loss_terms.wgsl`).
pub fn evaluate_term(library: &ModelLibrary, batch: &LossTermBatch, i: usize) -> TermValue {
    let term = &batch.terms[i];
    let points = match term.queries {
        Queries::Points { row } => batch.points.row(row as usize),
        Queries::Samples => &[],
    };
    evaluate(&library.models[term.model as usize], term, points)
}

/// Evaluates one term of `model` (`term.model` is not read); `points` are the queries of a
/// `Queries::Points` term (camera frame, mm).
pub fn evaluate(model: &CadModel, term: &LossTerm, points: &[Vec3]) -> TermValue {
    let inv_d = 1.0 / model.diameter;
    let index = model.sample_index();
    let (sr, st) = (term.source.rotation, term.source.translation * inv_d);
    let (tr, tt) = (term.search.rotation, term.search.translation * inv_d);
    let trt = tr.transpose();
    let truncated = term.truncation.is_finite();
    let c2 = term.truncation * term.truncation;
    let wrt_source = term.wrt == Wrt::Source;

    let mut pairs = 0u64;
    let mut lanes = [Partial::default(); REDUCTION_LANES];
    let mut visit = |i: usize, u: Vec3, p: Vec3| {
        let lane = &mut lanes[i % REDUCTION_LANES];
        let q = trt * (p - tt);
        let nn = if truncated {
            index.nearest_one_with_max_dist(q, term.truncation, &mut pairs)
        } else {
            index.nearest_one_exact(q, &mut pairs)
        };
        // Outside the truncation (the grid reports ∞ beyond its radius).
        if truncated && nn.distance_sq >= c2 {
            lane.value += c2;
            return;
        }
        // No neighbour (a non-finite query): an infinite term rather than a panic.
        let Some(&c) = index.samples.get(nn.item as usize) else {
            lane.value += f32::INFINITY;
            return;
        };
        let res = tr * (c - q);
        lane.value += nn.distance_sq;
        lane.res += res;
        lane.outer += outer(res, if wrt_source { u } else { c });
    };
    let n = match term.queries {
        Queries::Points { .. } => {
            for (i, x) in points.iter().enumerate() {
                let u = *x * inv_d;
                visit(i, u, u);
            }
            points.len()
        }
        Queries::Samples => {
            for (i, u) in index.samples.iter().enumerate() {
                visit(i, *u, sr * *u + st);
            }
            index.samples.len()
        }
    };
    tree_reduce(&mut lanes, |p, o| {
        p.value += o.value;
        p.res += o.res;
        p.outer += o.outer;
    });
    let total = lanes[0];
    if n == 0 {
        return TermValue {
            value: 0.0,
            g_t: Vec3::ZERO,
            g_r: Mat3::ZERO,
            pairs,
        };
    }
    let inv_n = 1.0 / n as f32;
    let w = if wrt_source {
        -2.0 * inv_n
    } else {
        2.0 * inv_n
    };
    TermValue {
        value: total.value * inv_n,
        g_t: total.res * w,
        g_r: total.outer * w,
        pairs,
    }
}
