//! The corrector's point term eight queries at a time with AVX2 (docs/ARCHITECTURE.md §5): the
//! algorithm of [`super::point_block16`] in 256-bit registers, for CPUs with AVX2 + FMA and
//! without AVX-512. A block of eight queries goes in four groups of two; a group's register
//! holds one packed chunk of each of its two queries' lists side by side (query `j`'s x, y or
//! z in lanes `4j … 4j + 3`), so a step computes eight distances, each query's minimum over its
//! four candidates and the first candidate at it; a later chunk replaces a query's best only
//! when strictly nearer (the scan's tie rule; the scan is [`crate::nn::block8`]'s, which ICP's
//! pairing shares). The blocks go in windows of sixteen, all located before any is searched. Every lane computes the scalar loop's operations in its order and
//! block `i … i + 7` adds into reduction lanes `i mod LANES …`: the reference loop's bits
//! (`objective::tests::the_blocked_point_loop_gives_the_reference_bits` and
//! `the_blocked_loops_break_ties_as_the_reference_does` run this path on a CPU with AVX2).
//!
//! No `unsafe` but the call into the `#[target_feature]` function, checked at run time: the
//! registers are built from and written to arrays through `bytemuck` (`__m256` and `__m128`
//! are plain data), and chunks and headers are read through bounds-checked indexing.
#![allow(unsafe_code)]

use glam::{Mat3, Vec3};

use super::point_block::LaneSums;
use crate::nn::CandidateGrid;

/// Queries per block: one 256-bit register of f32 (the scan's).
pub use crate::nn::block8::W8;

const _: () = assert!(super::objective::REDUCTION_LANES.is_multiple_of(W8));

/// Adds the point term of `points[..8·⌊n/8⌋]` as [`super::point_block16::add_blocks`] does
/// for sixteen. Returns how many points it took: 0 where the CPU lacks AVX2 + FMA.
pub fn add_blocks(
    sums: &mut LaneSums,
    grid: &CandidateGrid,
    points: &[Vec3],
    rt: Mat3,
    t: Vec3,
    r: Mat3,
    c2: f32,
    pairs: &mut u64,
) -> usize {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("fma")
        && grid.is_packed()
    {
        // SAFETY: `x86::add_blocks` is compiled for AVX2 and FMA, and this CPU executes both
        // (checked just above).
        return unsafe { x86::add_blocks(sums, grid, points, rt, t, r, c2, pairs) };
    }
    let _ = (sums, grid, points, rt, t, r, c2, pairs);
    0
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use glam::{Mat3, Vec3};

    use super::W8;
    use crate::corrector::objective::REDUCTION_LANES;
    use crate::corrector::point_block::LaneSums;
    use crate::nn::block8::x86::{
        by_axis, fetch_first_chunks, headers, load, mat_vec, scan, splat, unload,
    };
    use crate::nn::CandidateGrid;

    /// Blocks located ahead of their search.
    const WINDOW: usize = 16;

    /// A block's queries in the model frame (by axis) and their cells' entries of the grid's
    /// `cell_chunks`.
    #[derive(Clone, Copy, Default)]
    struct Located8 {
        q: [[f32; W8]; 3],
        head: [[u32; 2]; W8],
    }

    /// The body of [`super::add_blocks`].
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn add_blocks(
        sums: &mut LaneSums,
        grid: &CandidateGrid,
        points: &[Vec3],
        rt: Mat3,
        t: Vec3,
        r: Mat3,
        c2: f32,
        pairs: &mut u64,
    ) -> usize {
        let c2v = splat(c2);
        let neg_zero = splat(-0.0);
        let blocks = points.len() / W8;
        // Hoisted here: a `CandidateGrid` method with the same fallback read the chunk count
        // per lane and ran S1 13% slower.
        let pad = grid.chunks.len() as u32 - 1;
        let mut located = [Located8::default(); WINDOW];
        for first_block in (0..blocks).step_by(WINDOW) {
            let window = (blocks - first_block).min(WINDOW);
            for (w, at) in located[..window].iter_mut().enumerate() {
                let blk = first_block + w;
                let [x, y, z] = by_axis(&points[blk * W8..(blk + 1) * W8]);
                let q = mat_vec(
                    rt,
                    _mm256_sub_ps(x, splat(t.x)),
                    _mm256_sub_ps(y, splat(t.y)),
                    _mm256_sub_ps(z, splat(t.z)),
                );
                at.head = headers(grid, q, pad);
                // Each list's first chunk fetched while the rest of the window is located:
                // S1 9–10% faster on a Zen 3 EPYC (AVX2, 32 KB L1; the same poses). On Zen 5
                // (48 KB L1) the sixteen-lane loop was not faster with it.
                fetch_first_chunks(grid, &at.head);
                at.q = q.map(unload);
            }
            for (w, at) in located[..window].iter().enumerate() {
                let base = ((first_block + w) * W8) % REDUCTION_LANES;
                *pairs += at.head.iter().map(|h| h[1] as u64).sum::<u64>();
                let q = at.q.map(load);
                let found = scan(grid, &at.head, q);
                let (best_d, [bx, by, bz]) = (found.distance_sq, found.at);
                // The point term: inliers add d and the gradient sums, outliers the
                // truncation c̄² (never `+ 0.0`, which would turn −0.0 into +0.0).
                let inlier = _mm256_cmp_ps::<_CMP_LT_OQ>(best_d, c2v);
                let res = mat_vec(
                    r,
                    _mm256_sub_ps(bx, q[0]),
                    _mm256_sub_ps(by, q[1]),
                    _mm256_sub_ps(bz, q[2]),
                );
                // An outlier lane adds −0.0, the exact identity of `+` (x + −0.0 is x, bit
                // for bit, −0.0 and NaN included), so every lane is stored plainly: the select
                // `blend(g, g + v)` was compiled into a masked store (`vmaskmovps`) per sum,
                // and S1 ran 1.55× faster without them on a Zen 3 EPYC (1019 → 1580
                // instances/s, medians of five alternated `certipose bench` rounds).
                let add = |a: &mut [f32; REDUCTION_LANES], v: __m256| {
                    let part: &mut [f32; W8] = (&mut a[base..base + W8])
                        .try_into()
                        .expect("a block inside the lanes");
                    let g = load(*part);
                    *part = unload(_mm256_add_ps(g, _mm256_blendv_ps(neg_zero, v, inlier)));
                };
                {
                    let part: &mut [f32; W8] = (&mut sums.point_sum[base..base + W8])
                        .try_into()
                        .expect("a block inside the lanes");
                    let ps = load(*part);
                    *part = unload(_mm256_add_ps(ps, _mm256_blendv_ps(c2v, best_d, inlier)));
                }
                for (k, res_k) in res.iter().enumerate() {
                    add(&mut sums.g_t[k], *res_k);
                }
                // outer(res, c) = [res·c.x | res·c.y | res·c.z], column-major.
                for (col, c_col) in [bx, by, bz].iter().enumerate() {
                    for (row, res_row) in res.iter().enumerate() {
                        add(
                            &mut sums.g_r[3 * col + row],
                            _mm256_mul_ps(*res_row, *c_col),
                        );
                    }
                }
                let counts: &mut [u32; W8] = (&mut sums.inliers[base..base + W8])
                    .try_into()
                    .expect("a block inside the lanes");
                let n: __m256i = bytemuck::cast(*counts);
                // An inlier's mask lane is −1.
                *counts = bytemuck::cast(_mm256_sub_epi32(n, _mm256_castps_si256(inlier)));
            }
        }
        blocks * W8
    }
}
