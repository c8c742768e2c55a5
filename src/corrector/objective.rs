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
use super::point_block::{self, LaneSums};
use super::search_memory::SearchMemory;
use super::{point_block16, point_block8};
use crate::math::isa::Isa;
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

/// One reduction lane's sums over its points.
#[derive(Clone, Copy)]
pub struct Partial {
    pub point_sum: f32,
    pub g_t: Vec3,
    pub g_r: Mat3,
    pub inliers: u32,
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

/// How [`evaluate`] walks the observed points; all give the same bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointLoop {
    /// One query at a time: the reference.
    Scalar,
    /// [`point_block::W`] queries at a time where the search is the truncated packed grid
    /// ([`point_block`]; the models' corrector grids are packed), else as `Scalar`.
    Blocks,
    /// [`point_block8::W8`] queries at a time with AVX2 ([`point_block8`]) where `Blocks`
    /// would block and the CPU has AVX2 + FMA, then as `Blocks`.
    Blocks8,
    /// [`point_block16::W16`] queries at a time with AVX-512 ([`point_block16`]) where `Blocks`
    /// would block and the CPU has AVX-512, then as `Blocks`.
    Blocks16,
}

impl PointLoop {
    /// The loop for code compiled for `isa`: `Blocks16` with AVX-512, `Blocks8` with AVX2 +
    /// FMA, else `Blocks`, unless `CERTIPOSE_POINT_LOOP` asks for `scalar` (the reference
    /// loop) or `blocks4` (the four-query blocks) to compare them on one machine, as
    /// `CERTIPOSE_SIMD=baseline` does for the instruction set.
    pub fn chosen_for(isa: Isa) -> PointLoop {
        static CHOSEN: std::sync::OnceLock<Option<PointLoop>> = std::sync::OnceLock::new();
        let asked =
            *CHOSEN.get_or_init(|| match std::env::var("CERTIPOSE_POINT_LOOP").as_deref() {
                Ok("scalar") => Some(PointLoop::Scalar),
                Ok("blocks4") => Some(PointLoop::Blocks),
                _ => None,
            });
        match asked {
            Some(how) => how,
            None => match isa {
                Isa::Avx512 => PointLoop::Blocks16,
                Isa::Avx2Fma => PointLoop::Blocks8,
                Isa::Baseline => PointLoop::Blocks,
            },
        }
    }

    /// [`Self::chosen_for`] this CPU's instruction set ([`crate::math::isa::detected`]).
    pub fn chosen() -> PointLoop {
        Self::chosen_for(crate::math::isa::detected())
    }
}

/// Evaluates F and ∇F at `y = y_tilde + delta` (all normalized by D), walking the points as
/// `how` says ([`PointLoop::chosen`] in the corrector). `points` are the observed points / D;
/// `samples` the model's normalized dense samples (with their grid); `b` its normalized
/// keypoints. `memory`, kept by the caller across the evaluations of one descent over the same
/// `points` and `samples`, lets the eight-lane loop skip searches whose answer it knows
/// ([`super::search_memory`]; the same bits with or without it).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn evaluate(
    how: PointLoop,
    b: &[Vec3],
    samples: SampleIndex<'_>,
    points: &[Vec3],
    y: &[Vec3],
    params: &CorrectorParams,
    pairs: &mut u64,
    memory: Option<&mut SearchMemory>,
) -> Evaluation {
    let reg = kabsch(b, y);
    let (r, t) = (reg.rotation, reg.translation);
    let rt = r.transpose();
    let truncate = params.robust && params.nn == crate::nn::NnMethod::Auto;
    let max_dist = if truncate {
        params.c_bar
    } else {
        f32::INFINITY
    };

    // Per-lane partial sums over points `i ≡ lane (mod LANES)`, then a fixed-order tree
    // reduction: exactly the order of the GPU workgroup (one lane per invocation).
    let term = Term {
        r,
        rt,
        t,
        robust: params.robust,
        max_dist,
        c2: params.c_bar * params.c_bar,
    };
    let Partial {
        point_sum,
        mut g_t,
        mut g_r,
        inliers,
    } = match samples.grid {
        Some(grid)
            if how != PointLoop::Scalar
                && truncate
                && max_dist <= grid.radius
                && grid.is_packed() =>
        {
            point_lanes_blocked(how, grid, samples, points, &term, pairs, memory).reduce()
        }
        _ => {
            let mut lanes = point_lanes(samples, points, &term, pairs);
            tree_reduce(&mut lanes, |p, o| {
                p.point_sum += o.point_sum;
                p.g_t += o.g_t;
                p.g_r += o.g_r;
                p.inliers += o.inliers;
            });
            lanes[0]
        }
    };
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

/// What each point's term needs: the registration `(R, t)` and `Rᵀ`, the loss, the search's
/// truncation and c̄².
#[derive(Clone, Copy)]
struct Term {
    r: Mat3,
    rt: Mat3,
    t: Vec3,
    robust: bool,
    max_dist: f32,
    c2: f32,
}

/// The per-lane sums of the point term, one query at a time (the reference loop).
#[inline(always)]
fn point_lanes(
    samples: SampleIndex<'_>,
    points: &[Vec3],
    term: &Term,
    pairs: &mut u64,
) -> [Partial; REDUCTION_LANES] {
    let mut lanes = [Partial::default(); REDUCTION_LANES];
    for (i, x) in points.iter().enumerate() {
        add_point(&mut lanes[i % REDUCTION_LANES], samples, *x, term, pairs);
    }
    lanes
}

/// Adds point `x`'s term to the lane sums `p` (the body of [`point_lanes`]).
#[inline(always)]
fn add_point(p: &mut Partial, samples: SampleIndex<'_>, x: Vec3, term: &Term, pairs: &mut u64) {
    let Term {
        r,
        rt,
        t,
        robust,
        max_dist,
        c2,
    } = *term;
    let q = rt * (x - t);
    let nn = samples.nearest_one_with_max_dist(q, max_dist, pairs);
    let inlier = !robust || nn.distance_sq < c2;
    if inlier {
        // An inlier without a neighbour (the non-robust search finds none only for a
        // non-finite iterate: the run diverged) is an infinite term, so the objective says
        // so; the GPU kernel reads a clamped index there and gets a non-finite one too.
        let Some(&c) = samples.samples.get(nn.item as usize) else {
            p.point_sum += f32::INFINITY;
            return;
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

/// The per-lane sums of the point term for the truncated grid search: [`point_block::W`]
/// queries at a time, the points after the last whole block one at a time. The same bits as
/// [`point_lanes`].
#[inline(always)]
fn point_lanes_blocked(
    how: PointLoop,
    grid: &crate::nn::CandidateGrid,
    index: SampleIndex<'_>,
    points: &[Vec3],
    term: &Term,
    pairs: &mut u64,
    memory: Option<&mut SearchMemory>,
) -> Box<LaneSums> {
    let Term { r, rt, t, c2, .. } = *term;
    let mut sums = LaneSums::zero();
    let done = match how {
        PointLoop::Blocks16 => {
            point_block16::add_blocks(&mut sums, grid, points, rt, t, r, c2, pairs)
        }
        PointLoop::Blocks8 => {
            point_block8::add_blocks(&mut sums, grid, points, rt, t, r, c2, pairs, memory)
        }
        _ => 0,
    };
    let blocks = points[done..].chunks_exact(point_block::W);
    let tail = blocks.remainder();
    // Two passes: every block located (its header loads issued), then searched and summed.
    let located: Vec<point_block::Located> = blocks
        .map(|x| point_block::locate(x.try_into().expect("chunks_exact"), grid, rt, t))
        .collect();
    for (b, at) in located.iter().enumerate() {
        let base = (done + b * point_block::W) % REDUCTION_LANES;
        *pairs += point_block::add_block(&mut sums, base, at, grid, index.samples, r, c2);
    }
    let first_tail = points.len() - tail.len();
    for (k, x) in tail.iter().enumerate() {
        let l = (first_tail + k) % REDUCTION_LANES;
        let mut p = sums.get(l);
        add_point(&mut p, index, *x, term, pairs);
        sums.set(l, p);
    }
    sums
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;

    /// Equidistant candidates: samples on a dyadic lattice and queries at the centres of its
    /// cubes and edges, so that distances are exact and every query has 2–8 candidates at its
    /// minimum, across the chunks of its cell's list. Every blocked loop must take the first
    /// of them (the lowest sample index) as the reference loop does: the sums differ otherwise.
    #[test]
    fn the_blocked_loops_break_ties_as_the_reference_does() {
        let h = 1.0 / 16.0;
        let samples: Vec<Vec3> = (0..1000)
            .map(|i| Vec3::new((i % 10) as f32, ((i / 10) % 10) as f32, (i / 100) as f32) * h)
            .collect();
        let grid = crate::nn::CandidateGrid::build(&samples, 0.1)
            .expect("grid")
            .packed(&samples);
        let index = SampleIndex {
            samples: &samples,
            grid: Some(&grid),
        };
        let mut rng = Rng::new(5);
        let points: Vec<Vec3> = (0..1000)
            .map(|i| {
                let c = Vec3::new(
                    rng.below(9) as f32,
                    rng.below(9) as f32,
                    rng.below(9) as f32,
                );
                let half = if i % 2 == 0 {
                    Vec3::splat(0.5)
                } else {
                    Vec3::new(0.5, 0.0, 0.0)
                };
                (c + half) * h
            })
            .collect();
        let term = Term {
            r: Mat3::IDENTITY,
            rt: Mat3::IDENTITY,
            t: Vec3::ZERO,
            robust: true,
            max_dist: 0.1,
            c2: 0.01,
        };
        let bits = |lanes: &[Partial; REDUCTION_LANES]| -> Vec<u32> {
            lanes
                .iter()
                .flat_map(|p| {
                    let mut v = vec![p.point_sum.to_bits(), p.inliers];
                    v.extend(p.g_t.to_array().map(f32::to_bits));
                    v.extend(p.g_r.to_cols_array().map(f32::to_bits));
                    v
                })
                .collect()
        };
        let mut pairs = 0;
        let reference = bits(&point_lanes(index, &points, &term, &mut pairs));
        for how in [PointLoop::Blocks, PointLoop::Blocks8, PointLoop::Blocks16] {
            let mut p = 0;
            let got = bits(
                &point_lanes_blocked(how, &grid, index, &points, &term, &mut p, None).to_partials(),
            );
            assert_eq!(got, reference, "{how:?}");
            assert_eq!(p, pairs, "{how:?}: distance evaluations");
        }
        // The lists hold several candidates at the minimum, in more than one chunk.
        assert!(grid.max_list_len() > 4 && pairs > 4 * points.len() as u64);
    }

    /// The blocked point loop returns the reference loop's objective, gradient, inlier count
    /// and distance evaluations bit for bit: on every bundled model, for point counts around
    /// the block and lane sizes, with outliers (some outside the grid), all outliers,
    /// degenerate keypoints, far-off and non-finite iterates.
    #[test]
    fn the_blocked_point_loop_gives_the_reference_bits() {
        let library = crate::model::load_models_dir(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models"),
            &Default::default(),
        )
        .expect("bundled models");
        let mut rng = Rng::new(23);
        let params = CorrectorParams::default();
        let mut compared = 0;
        for m in &library.models {
            let index = m.sample_index();
            assert!(index
                .grid
                .is_some_and(|g| g.radius >= params.c_bar && g.is_packed()));
            let b = &m.keypoints_normalized;
            for n in [0, 1, 3, 4, 5, 15, 16, 17, 20, 127, 128, 129, 144, 1001] {
                let rot = rng.rotation();
                let t = rng.in_cube(0.3);
                let points: Vec<Vec3> = (0..n)
                    .map(|i| {
                        let s = m.samples_normalized[rng.below(m.samples_normalized.len())];
                        match i % 5 {
                            // Outliers: near, and far outside the grid.
                            3 => rot * s + t + rng.in_cube(0.3),
                            4 => rng.in_cube(5.0),
                            _ => rot * (s + rng.in_cube(0.01)) + t,
                        }
                    })
                    .collect();
                let posed: Vec<Vec3> = b.iter().map(|k| rot * *k + t).collect();
                let noisy: Vec<Vec3> = posed.iter().map(|k| *k + rng.in_cube(0.05)).collect();
                let far: Vec<Vec3> = posed.iter().map(|k| *k + Vec3::splat(50.0)).collect();
                let same = vec![posed[0]; b.len()];
                let mut nan = noisy.clone();
                nan[0].x = f32::NAN;
                for y in [&posed, &noisy, &far, &same, &nan] {
                    let mut pb = 0u64;
                    let s = evaluate(
                        PointLoop::Scalar,
                        b,
                        index,
                        &points,
                        y,
                        &params,
                        &mut pb,
                        None,
                    );
                    for how in [PointLoop::Blocks, PointLoop::Blocks8, PointLoop::Blocks16] {
                        let mut pa = 0u64;
                        let a = evaluate(how, b, index, &points, y, &params, &mut pa, None);
                        let bits = |e: &Evaluation| {
                            let mut v = vec![e.objective.to_bits(), e.inliers];
                            v.extend(
                                e.gradient
                                    .iter()
                                    .flat_map(|g| g.to_array().map(f32::to_bits)),
                            );
                            v
                        };
                        assert_eq!(bits(&a), bits(&s), "{how:?}, obj_id {}, n {n}", m.id);
                        assert_eq!(
                            pa, pb,
                            "{how:?}, obj_id {}, n {n}: distance evaluations",
                            m.id
                        );
                        compared += 1;
                    }
                }
            }
        }
        assert!(compared >= 3 * 4 * 14 * 5);
    }
}
