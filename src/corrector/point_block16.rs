//! The corrector's point term sixteen queries at a time with AVX-512 (docs/ARCHITECTURE.md §5):
//! the blocked loop of [`super::point_block`] with every step of a query in one 512-bit
//! register of sixteen lanes: the points' move into the model frame, their cells and the cells'
//! headers, the candidate scan, the residual, its outer product and the sums.
//!
//! **The scan** is [`crate::nn::block16`]'s, which ICP's pairing shares: the sixteen queries in
//! four groups of four, one whole packed chunk of each query's list per register quarter and
//! step, a later chunk taking over only when strictly nearer (the scalar scan's tie rule). The
//! blocks go in windows of eight: all eight located first (moved, their cells found and the
//! cells' headers read, loads that do not wait on one another), then searched and summed.
//!
//! **The same bits.** Every lane computes its point's term with the scalar loop's operations in
//! its order (no FMA: `(a·x + b·y) + c·z`, as glam's `Mat3 * Vec3`; the cell by division and
//! truncation, as `CandidateGrid::cell_of`), and a block of points `i … i + 15` (`i` a
//! multiple of 16) adds into the reduction lanes `i mod LANES …`, so each lane receives its
//! points in order and the sums are those of [`super::objective`]'s reference loop, bit for
//! bit, and the same count of distance evaluations
//! (`objective::tests::the_blocked_point_loop_gives_the_reference_bits` and
//! `the_blocked_loops_break_ties_as_the_reference_does` run this path on a CPU with AVX-512). Two answers differ from the scalar scan only where they do not matter: a
//! candidate at distance +∞ is never taken (the scalar scan takes the first), and an outlier's
//! index is never read.
//!
//! **Where it runs.** [`super::objective::PointLoop::Blocks16`]: the truncated search of a
//! packed grid (as [`super::point_block`]) on a CPU with AVX-512 F/VL/BW/DQ
//! ([`crate::math::isa::Isa::Avx512`]); elsewhere, and for the points after the last block of
//! sixteen, the four-query blocks and then the scalar loop. The GPU kernel
//! (`shaders/corrector.wgsl`) already runs one invocation per point over the CSR lists; this
//! is a CPU register layout, with nothing in it for the kernel to take.
//!
//! This module, `nn::block16`, `nn::block8`, `point_block8` and `math::isa` are the crate's
//! only ones with `unsafe`. Here: the one checked call into the `#[target_feature]` function (the loads and
//! stores are `nn::block16`'s, through fixed-size arrays of sixteen). Chunks and headers are
//! read through bounds-checked indexing, so no grid, however built, is read out of bounds.
#![allow(unsafe_code)]

use glam::{Mat3, Vec3};

use super::point_block::LaneSums;
use crate::nn::CandidateGrid;

/// Queries per block: one 512-bit register of f32 (the scan's).
pub use crate::nn::block16::W16;

const _: () = assert!(super::objective::REDUCTION_LANES.is_multiple_of(W16));

/// Adds the point term of `points[..16·⌊n/16⌋]` (normalized, camera frame) to `sums`, as the
/// reference loop would, with the registration `(r, t)`, `rt = rᵀ` and the truncation
/// `c2 = c̄²` (`grid` packed and exact within c̄, which the caller checked). Returns how many
/// points it took: 0 where the CPU lacks AVX-512 (then the caller's loops take them all).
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
    if crate::math::isa::has_avx512() && grid.is_packed() {
        // SAFETY: `x86::add_blocks` is compiled for AVX-512 F/VL/BW/DQ, AVX2 and FMA, and this
        // CPU executes them all (checked just above).
        return unsafe { x86::add_blocks(sums, grid, points, rt, t, r, c2, pairs) };
    }
    let _ = (sums, grid, points, rt, t, r, c2, pairs);
    0
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use glam::{Mat3, Vec3};

    use super::W16;
    use crate::corrector::objective::REDUCTION_LANES;
    use crate::corrector::point_block::LaneSums;
    use crate::nn::block16::x86::{
        by_axis, headers, load, load_u32, mat_vec, scan, splat, store, store_u32,
    };
    use crate::nn::CandidateGrid;

    /// Lanes `base … base + 15` of a reduction array.
    #[inline(always)]
    fn part(a: &mut [f32; REDUCTION_LANES], base: usize) -> &mut [f32; W16] {
        (&mut a[base..base + W16])
            .try_into()
            .expect("a block inside the lanes")
    }

    /// Blocks located ahead of their search.
    const WINDOW: usize = 8;

    /// A block's queries in the model frame (by axis) and their cells' entries of the grid's
    /// `cell_chunks`.
    #[derive(Clone, Copy, Default)]
    struct Located16 {
        q: [[f32; W16]; 3],
        head: [[u32; 2]; W16],
    }

    /// The body of [`super::add_blocks`].
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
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
        let one = _mm512_set1_epi32(1);
        let blocks = points.len() / W16;
        // Hoisted here: a `CandidateGrid` method with the same fallback read the chunk count
        // per lane and ran S1 13% slower.
        let pad = grid.chunks.len() as u32 - 1;
        // Blocks in windows of WINDOW: all located first (their header loads independent of
        // one another), then searched and summed.
        let mut located = [Located16::default(); WINDOW];
        for first_block in (0..blocks).step_by(WINDOW) {
            let window = (blocks - first_block).min(WINDOW);
            for (w, at) in located[..window].iter_mut().enumerate() {
                let blk = first_block + w;
                let [x, y, z] = by_axis(&points[blk * W16..(blk + 1) * W16]);
                let q = mat_vec(
                    rt,
                    _mm512_sub_ps(x, splat(t.x)),
                    _mm512_sub_ps(y, splat(t.y)),
                    _mm512_sub_ps(z, splat(t.z)),
                );
                at.head = headers(grid, q, pad);
                for (a, v) in at.q.iter_mut().zip(q) {
                    store(a, v);
                }
            }
            for (w, at) in located[..window].iter().enumerate() {
                let base = ((first_block + w) * W16) % REDUCTION_LANES;
                *pairs += at.head.iter().map(|h| h[1] as u64).sum::<u64>();
                let q = at.q.map(|a| load(&a));
                let [qx, qy, qz] = q;
                let found = scan(grid, &at.head, q);
                let (best_d, [bx, by, bz]) = (found.distance_sq, found.at);
                // The point term: inliers add d and the gradient sums, outliers the truncation c̄².
                let inlier = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(best_d, c2v);
                let res = mat_vec(
                    r,
                    _mm512_sub_ps(bx, qx),
                    _mm512_sub_ps(by, qy),
                    _mm512_sub_ps(bz, qz),
                );
                let ps = part(&mut sums.point_sum, base);
                store(
                    ps,
                    _mm512_add_ps(load(ps), _mm512_mask_blend_ps(inlier, c2v, best_d)),
                );
                for (k, res_k) in res.iter().enumerate() {
                    let g = part(&mut sums.g_t[k], base);
                    store(g, _mm512_mask_add_ps(load(g), inlier, load(g), *res_k));
                }
                // outer(res, c) = [res·c.x | res·c.y | res·c.z], column-major.
                for (col, c_col) in [bx, by, bz].iter().enumerate() {
                    for (row, res_row) in res.iter().enumerate() {
                        let g = part(&mut sums.g_r[3 * col + row], base);
                        let prod = _mm512_mul_ps(*res_row, *c_col);
                        store(g, _mm512_mask_add_ps(load(g), inlier, load(g), prod));
                    }
                }
                let counts: &mut [u32; W16] = (&mut sums.inliers[base..base + W16])
                    .try_into()
                    .expect("a block inside the lanes");
                let n = load_u32(counts);
                store_u32(counts, _mm512_mask_add_epi32(n, inlier, n, one));
            }
        }
        blocks * W16
    }
}
