//! The corrector's objective and its analytic gradient (docs/ARCHITECTURE.md §5), in coordinates divided by D.
//! CPU twin of the evaluation step of `shaders/corrector.wgsl`.
//!
//! `F(Δ) = κ/n Σ ρ(d_i) + θ/N Σ ‖y_k − (R b_k + t)‖²` with `y = ỹ + Δ`, `(R, t) = Kabsch(b → y)`
//! and `d_i` the distance from `x_i` to the nearest posed dense sample. With the NN assignment
//! fixed at the current pose, `r_i = R c_j(i) + t − x_i` and inliers `‖r_i‖ < c̄`:
//!
//! ```text
//! g_t = 2κ/n Σ_I r_i,   G_R = 2κ/n Σ_I r_i c_jᵀ,   S' = diag(s1, s2, d·s3)
//! Z = Rᵀ (G_R − g_t b̄ᵀ),   K_ab = (Vᵀ Z V)_ab / (S'_a + S'_b),   Q = V K Vᵀ
//! ∂F/∂y_k = R (Q − Qᵀ)(b_k − b̄) + g_t / N + 2θ/N (y_k − R b_k − t)
//! ```
//!
//! Where `S'_a + S'_b` vanishes (degenerate keypoints) the rotation is not differentiable
//! about that axis; the term is set to zero instead of dividing by a tiny number, which keeps
//! the step finite.

use glam::{Mat3, Vec3};

use super::params::CorrectorParams;
use crate::math::kabsch::outer;
use crate::math::{kabsch, Kabsch};
use crate::nn::SampleIndex;

pub use crate::math::kabsch::SINGULAR_EPS;

/// Lanes of the point-sum reduction: the corrector's workgroup size in
/// `shaders/corrector.wgsl` (`WG`). Keep in sync.
pub const REDUCTION_LANES: usize = 128;

/// Sums `lanes` into `lanes[0]` in the GPU workgroup's fixed tree order: stride n/2, n/4, …, 1,
/// lane l adding lane l + stride (`lanes.len()` a power of two). The CPU twins reduce with this
/// so that their sums round exactly as the kernels' do.
pub fn tree_reduce<T: Copy>(lanes: &mut [T], mut add: impl FnMut(&mut T, T)) {
    debug_assert!(lanes.len().is_power_of_two());
    let mut stride = lanes.len() / 2;
    while stride > 0 {
        for l in 0..stride {
            let o = lanes[l + stride];
            add(&mut lanes[l], o);
        }
        stride /= 2;
    }
}

#[derive(Clone, Copy)]
struct Partial {
    point_sum: f32,
    g_t: Vec3,
    g_r: Mat3,
    inliers: u32,
}

impl Default for Partial {
    /// All zero (`Mat3::default()` is the identity, not zero).
    fn default() -> Self {
        Partial {
            point_sum: 0.0,
            g_t: Vec3::ZERO,
            g_r: Mat3::ZERO,
            inliers: 0,
        }
    }
}

/// The objective, its gradient and by-products at one Δ.
#[derive(Clone, Debug)]
pub struct Evaluation {
    pub objective: f32,
    /// ∂F/∂Δ_k = ∂F/∂y_k.
    pub gradient: Vec<Vec3>,
    pub registration: Kabsch,
    /// Points with `d_i < c̄`.
    pub inliers: u32,
}

/// Evaluates F and ∇F at `y = y_tilde + delta` (all normalized by D). `points` are the observed
/// points / D; `samples` the model's normalized dense samples (with their grid); `b` its
/// normalized keypoints.
#[inline(always)]
pub fn evaluate(
    b: &[Vec3],
    samples: SampleIndex<'_>,
    points: &[Vec3],
    y: &[Vec3],
    params: &CorrectorParams,
    pairs: &mut u64,
) -> Evaluation {
    let reg = kabsch(b, y);
    let (r, t) = (reg.rotation, reg.translation);
    let rt = r.transpose();
    let c2 = params.c_bar * params.c_bar;
    let truncate = params.robust && params.nn == crate::nn::NnMethod::Auto;
    let max_dist = if truncate {
        params.c_bar
    } else {
        f32::INFINITY
    };

    // Per-lane partial sums over points `i ≡ lane (mod LANES)`, then a fixed-order tree
    // reduction: exactly the order of the GPU workgroup (one lane per invocation).
    let mut lanes = [Partial::default(); REDUCTION_LANES];
    for (i, x) in points.iter().enumerate() {
        let p = &mut lanes[i % REDUCTION_LANES];
        let q = rt * (*x - t);
        let nn = samples.nearest_one_with_max_dist(q, max_dist, pairs);
        let inlier = !params.robust || nn.distance_sq < c2;
        if inlier {
            // An inlier without a neighbour (the non-robust search finds none only for a
            // non-finite iterate: the run diverged) is an infinite term, so the objective says
            // so; the GPU kernel reads a clamped index there and gets a non-finite one too.
            let Some(&c) = samples.samples.get(nn.item as usize) else {
                p.point_sum += f32::INFINITY;
                continue;
            };
            let res = r * (c - q);
            p.point_sum += nn.distance_sq;
            p.g_t += res;
            p.g_r += outer(res, c);
        } else {
            p.point_sum += c2;
        }
        if nn.distance_sq < c2 {
            p.inliers += 1;
        }
    }
    tree_reduce(&mut lanes, |p, o| {
        p.point_sum += o.point_sum;
        p.g_t += o.g_t;
        p.g_r += o.g_r;
        p.inliers += o.inliers;
    });
    let Partial {
        point_sum,
        mut g_t,
        mut g_r,
        inliers,
    } = lanes[0];
    let n = points.len().max(1) as f32;
    let big_n = b.len() as f32;
    let mut kp_sum = 0.0f32;
    for (bk, yk) in b.iter().zip(y) {
        kp_sum += (*yk - (r * *bk + t)).length_squared();
    }
    let objective = params.kappa / n * point_sum + params.theta / big_n * kp_sum;

    let w = 2.0 * params.kappa / n;
    g_t *= w;
    g_r *= w;
    let skew = reg.vjp_skew(g_t, g_r);
    let gradient = b
        .iter()
        .zip(y)
        .map(|(bk, yk)| {
            r * (skew * (*bk - reg.b_mean))
                + g_t / big_n
                + (2.0 * params.theta / big_n) * (*yk - r * *bk - t)
        })
        .collect();
    Evaluation {
        objective,
        gradient,
        registration: reg,
        inliers,
    }
}
