//! The corrector's point term eight queries at a time with AVX2 (docs/ARCHITECTURE.md §5): the
//! algorithm of [`super::point_block16`] in 256-bit registers, for CPUs with AVX2 + FMA and
//! without AVX-512. A block of eight queries goes in four groups of two; a group's register
//! holds one packed chunk of each of its two queries' lists side by side (query `j`'s x, y or
//! z in lanes `4j … 4j + 3`), so a step computes eight distances, each query's minimum over its
//! four candidates and the first candidate at it; a later chunk replaces a query's best only
//! when strictly nearer (the scan's tie rule). The blocks go in windows of sixteen, all located
//! before any is searched. Every lane computes the scalar loop's operations in its order and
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

/// Queries per block: one 256-bit register of f32.
pub const W8: usize = 8;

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
    use crate::nn::grid::CHUNK;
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

    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn splat(v: f32) -> __m256 {
        _mm256_set1_ps(v)
    }

    #[inline(always)]
    fn load(a: [f32; W8]) -> __m256 {
        bytemuck::cast(a)
    }

    #[inline(always)]
    fn unload(v: __m256) -> [f32; W8] {
        bytemuck::cast(v)
    }

    /// `m v` per lane, as glam's `Mat3 * Vec3`: `(c₀ vx + c₁ vy) + c₂ vz` per row, no FMA.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn mat_vec(m: Mat3, vx: __m256, vy: __m256, vz: __m256) -> [__m256; 3] {
        let row = |a: f32, b: f32, c: f32| {
            _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(splat(a), vx), _mm256_mul_ps(splat(b), vy)),
                _mm256_mul_ps(splat(c), vz),
            )
        };
        [
            row(m.x_axis.x, m.y_axis.x, m.z_axis.x),
            row(m.x_axis.y, m.y_axis.y, m.z_axis.y),
            row(m.x_axis.z, m.y_axis.z, m.z_axis.z),
        ]
    }

    /// The minimum of each group of four lanes, in all four.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn min_of_four(v: __m256) -> __m256 {
        let t = _mm256_min_ps(v, _mm256_permute_ps::<0b10_11_00_01>(v));
        _mm256_min_ps(t, _mm256_permute_ps::<0b01_00_11_10>(t))
    }

    /// The permutations that put each axis's eight values in order after the blends of
    /// [`deinterleave`] (which give them distinct lanes).
    const ORDER: [[i32; 8]; 3] = [
        [0, 3, 6, 1, 4, 7, 2, 5],
        [1, 4, 7, 2, 5, 0, 3, 6],
        [2, 5, 0, 3, 6, 1, 4, 7],
    ];

    /// The block's x, y and z from its eight points, loaded as three registers.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn deinterleave(v: [__m256; 3]) -> [__m256; 3] {
        let order = |a: usize| {
            _mm256_setr_epi32(
                ORDER[a][0],
                ORDER[a][1],
                ORDER[a][2],
                ORDER[a][3],
                ORDER[a][4],
                ORDER[a][5],
                ORDER[a][6],
                ORDER[a][7],
            )
        };
        // x: lanes 0, 3, 6 of v0, 1, 4, 7 of v1, 2, 5 of v2.
        let x = _mm256_blend_ps::<0b0010_0100>(_mm256_blend_ps::<0b1001_0010>(v[0], v[1]), v[2]);
        // y: lanes 1, 4, 7 of v0, 2, 5 of v1, 0, 3, 6 of v2.
        let y = _mm256_blend_ps::<0b0100_1001>(_mm256_blend_ps::<0b0010_0100>(v[0], v[1]), v[2]);
        // z: lanes 2, 5 of v0, 0, 3, 6 of v1, 1, 4, 7 of v2.
        let z = _mm256_blend_ps::<0b1001_0010>(_mm256_blend_ps::<0b0100_1001>(v[0], v[1]), v[2]);
        [
            _mm256_permutevar8x32_ps(x, order(0)),
            _mm256_permutevar8x32_ps(y, order(1)),
            _mm256_permutevar8x32_ps(z, order(2)),
        ]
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
        let (o, cs, dims) = (grid.origin, grid.cell_size, grid.dims);
        let size = splat(cs);
        let (dim_x, dim_y) = (
            _mm256_set1_epi32(dims.x as i32),
            _mm256_set1_epi32(dims.y as i32),
        );
        let dim_f = [dims.x, dims.y, dims.z].map(|d| splat(d as f32));
        let outside_cell = _mm256_set1_epi32(grid.outside() as i32);
        let c2v = splat(c2);
        let blocks = points.len() / W8;
        // Hoisted here: a `CandidateGrid` method with the same fallback read the chunk count
        // per lane and ran S1 13% slower.
        let pad = grid.chunks.len() as u32 - 1;
        let mut located = [Located8::default(); WINDOW];
        for first_block in (0..blocks).step_by(WINDOW) {
            let window = (blocks - first_block).min(WINDOW);
            for (w, at) in located[..window].iter_mut().enumerate() {
                let blk = first_block + w;
                let flat: &[f32] = bytemuck::cast_slice(&points[blk * W8..(blk + 1) * W8]);
                let v: [__m256; 3] = std::array::from_fn(|k| {
                    load(flat[8 * k..8 * k + 8].try_into().expect("24 f32"))
                });
                let [x, y, z] = deinterleave(v);
                let q = mat_vec(
                    rt,
                    _mm256_sub_ps(x, splat(t.x)),
                    _mm256_sub_ps(y, splat(t.y)),
                    _mm256_sub_ps(z, splat(t.z)),
                );
                // The cell, as CandidateGrid::cell_of: below 0 or at `dims` and above on any
                // axis is outside (the empty cell); NaN is inside and truncates to slab 0
                // (inside the grid a signed truncation is the unsigned one).
                let f = [
                    _mm256_div_ps(_mm256_sub_ps(q[0], splat(o.x)), size),
                    _mm256_div_ps(_mm256_sub_ps(q[1], splat(o.y)), size),
                    _mm256_div_ps(_mm256_sub_ps(q[2], splat(o.z)), size),
                ];
                let zero = _mm256_setzero_ps();
                let mut outside = zero;
                for (fa, da) in f.iter().zip(&dim_f) {
                    outside = _mm256_or_ps(outside, _mm256_cmp_ps::<_CMP_LT_OQ>(*fa, zero));
                    outside = _mm256_or_ps(outside, _mm256_cmp_ps::<_CMP_GE_OQ>(*fa, *da));
                }
                let trunc = |fa: __m256| {
                    _mm256_and_si256(
                        _mm256_cvttps_epi32(fa),
                        _mm256_castps_si256(_mm256_cmp_ps::<_CMP_ORD_Q>(fa, fa)),
                    )
                };
                let (cx, cy, cz) = (trunc(f[0]), trunc(f[1]), trunc(f[2]));
                let c = _mm256_add_epi32(
                    cx,
                    _mm256_mullo_epi32(dim_x, _mm256_add_epi32(cy, _mm256_mullo_epi32(dim_y, cz))),
                );
                let c = _mm256_blendv_epi8(c, outside_cell, _mm256_castps_si256(outside));
                let cells: [u32; W8] = bytemuck::cast(c);
                // The cells' headers (an index past the cells reads as the empty list).
                at.head = std::array::from_fn(|l| {
                    grid.cell_chunks
                        .get(cells[l] as usize)
                        .copied()
                        .unwrap_or([pad, 0])
                });
                at.q = q.map(unload);
            }
            for (w, at) in located[..window].iter().enumerate() {
                let base = ((first_block + w) * W8) % REDUCTION_LANES;
                *pairs += at.head.iter().map(|h| h[1] as u64).sum::<u64>();
                let q = at.q.map(load);
                let (best_d, [bx, by, bz]) = scan(grid, &at.head, q);
                // The point term: inliers add d and the gradient sums, outliers the
                // truncation c̄² (a blend, never `+ 0.0`, which would turn −0.0 into +0.0).
                let inlier = _mm256_cmp_ps::<_CMP_LT_OQ>(best_d, c2v);
                let res = mat_vec(
                    r,
                    _mm256_sub_ps(bx, q[0]),
                    _mm256_sub_ps(by, q[1]),
                    _mm256_sub_ps(bz, q[2]),
                );
                let add = |a: &mut [f32; REDUCTION_LANES], v: __m256| {
                    let part: &mut [f32; W8] = (&mut a[base..base + W8])
                        .try_into()
                        .expect("a block inside the lanes");
                    let g = load(*part);
                    *part = unload(_mm256_blendv_ps(g, _mm256_add_ps(g, v), inlier));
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

    /// Each query's nearest candidate, as `point_block16::scan` for a block of eight in four
    /// groups of two. Returns the squared distance (+∞: none) and the candidate's coordinates
    /// per query.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn scan(grid: &CandidateGrid, head: &[[u32; 2]; W8], q: [__m256; 3]) -> (__m256, [__m256; 3]) {
        let pad = grid.chunks.len() - 1;
        let inf = splat(f32::INFINITY);
        let lane_pos = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 0.0, 1.0, 2.0, 3.0);
        let second = _mm256_setr_epi32(0, 0, 0, 0, 4, 4, 4, 4);
        let mut best = [inf; 4];
        let mut best_c = [[inf; 4]; 3];
        for g in 0..4 {
            let spread = _mm256_setr_epi32(
                2 * g as i32,
                2 * g as i32,
                2 * g as i32,
                2 * g as i32,
                2 * g as i32 + 1,
                2 * g as i32 + 1,
                2 * g as i32 + 1,
                2 * g as i32 + 1,
            );
            let [qx, qy, qz] = q.map(|v| _mm256_permutevar8x32_ps(v, spread));
            let n: [usize; 2] =
                std::array::from_fn(|j| (head[2 * g + j][1] as usize).div_ceil(CHUNK));
            let steps = n[0].max(n[1]);
            let (mut b, mut bp) = (inf, inf);
            let mut bc = [inf; 3];
            for k in 0..steps {
                let c = |j: usize| {
                    let i = if k < n[j] {
                        head[2 * g + j][0] as usize + k
                    } else {
                        pad
                    };
                    &grid.chunks[i.min(pad)]
                };
                let (c0, c1) = (c(0), c(1));
                let pair = |a: glam::Vec4, b: glam::Vec4| {
                    _mm256_set_m128(__m128::from(b), __m128::from(a))
                };
                let (x, y, z) = (pair(c0.x, c1.x), pair(c0.y, c1.y), pair(c0.z, c1.z));
                let (ex, ey, ez) = (
                    _mm256_sub_ps(x, qx),
                    _mm256_sub_ps(y, qy),
                    _mm256_sub_ps(z, qz),
                );
                let d = _mm256_add_ps(
                    _mm256_add_ps(_mm256_mul_ps(ex, ex), _mm256_mul_ps(ey, ey)),
                    _mm256_mul_ps(ez, ez),
                );
                let m = min_of_four(d);
                let pos = _mm256_add_ps(lane_pos, splat((k * CHUNK) as f32));
                let at_min = _mm256_blendv_ps(inf, pos, _mm256_cmp_ps::<_CMP_EQ_OQ>(d, m));
                let first_at = min_of_four(at_min);
                let better = _mm256_cmp_ps::<_CMP_LT_OQ>(m, b);
                b = _mm256_blendv_ps(b, m, better);
                bp = _mm256_blendv_ps(bp, first_at, better);
                let held = _mm256_and_ps(better, _mm256_cmp_ps::<_CMP_EQ_OQ>(pos, first_at));
                bc = [
                    _mm256_blendv_ps(bc[0], x, held),
                    _mm256_blendv_ps(bc[1], y, held),
                    _mm256_blendv_ps(bc[2], z, held),
                ];
            }
            // Each query's coordinates from the lane `4j + p mod 4` that held its best (a
            // query without one reads lane 4j, +∞: the truncation of +∞ is 0x8000_0000).
            let lane = _mm256_add_epi32(
                second,
                _mm256_and_si256(_mm256_cvttps_epi32(bp), _mm256_set1_epi32(3)),
            );
            best[g] = b;
            for a in 0..3 {
                best_c[a][g] = _mm256_permutevar8x32_ps(bc[a], lane);
            }
        }
        // Lanes 0 and 4 of group g are queries 2g and 2g + 1.
        let by_query = |v: [__m256; 4]| {
            let pick = _mm256_setr_epi32(0, 4, 0, 4, 0, 4, 0, 4);
            let p = v.map(|r| _mm256_permutevar8x32_ps(r, pick));
            let r01 = _mm256_blend_ps::<0b1111_1100>(p[0], p[1]);
            let r012 = _mm256_blend_ps::<0b1111_0000>(r01, p[2]);
            _mm256_blend_ps::<0b1100_0000>(r012, p[3])
        };
        (by_query(best), best_c.map(by_query))
    }
}
