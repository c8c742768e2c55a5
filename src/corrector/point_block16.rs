//! The corrector's point term sixteen queries at a time with AVX-512 (docs/ARCHITECTURE.md §5):
//! the blocked loop of [`super::point_block`] with every step of a query in one 512-bit
//! register of sixteen lanes: the points' move into the model frame, their cells and the cells'
//! headers, the candidate scan, the residual, its outer product and the sums.
//!
//! **The scan.** The sixteen queries go in four groups of four. A group's register holds one
//! whole chunk of each of its four queries' lists side by side (query `j`'s in lanes
//! `4j … 4j + 3`: four 64-byte loads and seven shuffles for x, y and z), so one step computes
//! sixteen distances, each query's minimum over its four candidates and the first candidate at
//! it. Steps go on while any of the group's lists has chunks left (the padding chunk past a
//! list's last, +∞ everywhere). A later chunk replaces a query's best only when strictly
//! nearer, so among equal distances the first in the list wins, the lowest sample index (lists
//! are in sample order): the rule of the scalar scan. The blocks go in windows of eight: all
//! eight located first (moved, their cells found and the cells' headers read, loads that do
//! not wait on one another), then searched and summed. No gathers: on the AMD EPYC (Zen 5) this
//! was measured on, a first version that gathered one candidate's x, y and z per query and
//! step ran S1 at about three quarters of this one's speed, and gathering the headers (two
//! 64-bit gathers per block) was slower than reading them one by one.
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
//! This module, `point_block8` and `math::isa` are the crate's only ones with `unsafe`. Here:
//! the loads and stores of `std::arch` take raw pointers (always from fixed-size arrays of
//! sixteen), and a `#[target_feature]` function may only be called where the CPU has the
//! features. Each block says why it is sound. Chunks and headers are read through bounds-checked indexing (an index
//! past the end reads the padding chunk or the empty list), so no grid, however built, is read
//! out of bounds.
#![allow(unsafe_code)]

use glam::{Mat3, Vec3};

use super::point_block::LaneSums;
use crate::nn::CandidateGrid;

/// Queries per block: one 512-bit register of f32.
pub const W16: usize = 16;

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
    use crate::nn::grid::{Chunk, CHUNK};
    use crate::nn::CandidateGrid;

    /// f32 words per [`Chunk`]: x, y, z (one `Vec4` each), then the sample indices.
    const CHUNK_WORDS: u32 = (std::mem::size_of::<Chunk>() / 4) as u32;
    const _: () = assert!(CHUNK_WORDS == 16 && CHUNK == 4);

    /// Sixteen lanes of `v`.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    fn splat(v: f32) -> __m512 {
        _mm512_set1_ps(v)
    }

    /// `m v` per lane, as glam's `Mat3 * Vec3`: `(c₀ vx + c₁ vy) + c₂ vz` per row, no FMA.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    fn mat_vec(m: Mat3, vx: __m512, vy: __m512, vz: __m512) -> [__m512; 3] {
        let row = |a: f32, b: f32, c: f32| {
            _mm512_add_ps(
                _mm512_add_ps(_mm512_mul_ps(splat(a), vx), _mm512_mul_ps(splat(b), vy)),
                _mm512_mul_ps(splat(c), vz),
            )
        };
        [
            row(m.x_axis.x, m.y_axis.x, m.z_axis.x),
            row(m.x_axis.y, m.y_axis.y, m.z_axis.y),
            row(m.x_axis.z, m.y_axis.z, m.z_axis.z),
        ]
    }

    /// Sixteen f32 from `a` (exactly sixteen long).
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    fn load(a: &[f32; W16]) -> __m512 {
        // SAFETY: `a` holds sixteen f32; `loadu` has no alignment requirement.
        unsafe { _mm512_loadu_ps(a.as_ptr()) }
    }

    /// Stores `v` into `a` (exactly sixteen long).
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    fn store(a: &mut [f32; W16], v: __m512) {
        // SAFETY: `a` holds sixteen f32; `storeu` has no alignment requirement.
        unsafe { _mm512_storeu_ps(a.as_mut_ptr(), v) }
    }

    /// Lanes `base … base + 15` of a reduction array.
    #[inline(always)]
    fn part(a: &mut [f32; REDUCTION_LANES], base: usize) -> &mut [f32; W16] {
        (&mut a[base..base + W16])
            .try_into()
            .expect("a block inside the lanes")
    }

    /// The deinterleaving of sixteen `Vec3` (48 f32 in three registers) into x, y and z: the
    /// first permutation takes what registers 0 and 1 hold, the second the rest from register 2.
    const PICK_01: [[i32; 16]; 3] = [
        [0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30, 0, 0, 0, 0, 0],
        [1, 4, 7, 10, 13, 16, 19, 22, 25, 28, 31, 0, 0, 0, 0, 0],
        [2, 5, 8, 11, 14, 17, 20, 23, 26, 29, 0, 0, 0, 0, 0, 0],
    ];
    const PICK_2: [[i32; 16]; 3] = [
        [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 17, 20, 23, 26, 29],
        [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 18, 21, 24, 27, 30],
        [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 19, 22, 25, 28, 31],
    ];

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
        let (o, cs, dims) = (grid.origin, grid.cell_size, grid.dims);
        let size = splat(cs);
        let dim = |d: u32| splat(d as f32);
        let (dim_x, dim_y) = (
            _mm512_set1_epi32(dims.x as i32),
            _mm512_set1_epi32(dims.y as i32),
        );
        let outside_cell = _mm512_set1_epi32(grid.outside() as i32);
        let pick01 = PICK_01.map(|p| load_i32(p));
        let pick2 = PICK_2.map(|p| load_i32(p));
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
                let flat: &[f32] = bytemuck::cast_slice(&points[blk * W16..(blk + 1) * W16]);
                let v: [__m512; 3] = std::array::from_fn(|k| {
                    load(flat[16 * k..16 * k + 16].try_into().expect("48 f32"))
                });
                let [x, y, z]: [__m512; 3] = std::array::from_fn(|a| {
                    let lo = _mm512_permutex2var_ps(v[0], pick01[a], v[1]);
                    _mm512_permutex2var_ps(lo, pick2[a], v[2])
                });
                let q = mat_vec(
                    rt,
                    _mm512_sub_ps(x, splat(t.x)),
                    _mm512_sub_ps(y, splat(t.y)),
                    _mm512_sub_ps(z, splat(t.z)),
                );
                let [qx, qy, qz] = q;

                // The cell, as CandidateGrid::cell_of: below 0 or at `dims` and above on any
                // axis is outside (the empty cell); NaN is inside and truncates to slab 0.
                let fx = _mm512_div_ps(_mm512_sub_ps(qx, splat(o.x)), size);
                let fy = _mm512_div_ps(_mm512_sub_ps(qy, splat(o.y)), size);
                let fz = _mm512_div_ps(_mm512_sub_ps(qz, splat(o.z)), size);
                let zero = _mm512_setzero_ps();
                let below = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(fx, zero)
                    | _mm512_cmp_ps_mask::<_CMP_LT_OQ>(fy, zero)
                    | _mm512_cmp_ps_mask::<_CMP_LT_OQ>(fz, zero);
                let above = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(fx, dim(dims.x))
                    | _mm512_cmp_ps_mask::<_CMP_GE_OQ>(fy, dim(dims.y))
                    | _mm512_cmp_ps_mask::<_CMP_GE_OQ>(fz, dim(dims.z));
                let trunc = |f: __m512| {
                    _mm512_maskz_cvttps_epu32(_mm512_cmp_ps_mask::<_CMP_ORD_Q>(f, f), f)
                };
                let (cx, cy, cz) = (trunc(fx), trunc(fy), trunc(fz));
                let c = _mm512_add_epi32(
                    cx,
                    _mm512_mullo_epi32(dim_x, _mm512_add_epi32(cy, _mm512_mullo_epi32(dim_y, cz))),
                );
                let c = _mm512_mask_blend_epi32(below | above, c, outside_cell);
                let mut cells = [0u32; W16];
                store_u32(&mut cells, c);
                // The cells' headers: first chunk and list length (an index past the cells,
                // which `outside` never is, reads as the empty list).
                at.head = std::array::from_fn(|l| {
                    grid.cell_chunks
                        .get(cells[l] as usize)
                        .copied()
                        .unwrap_or([pad, 0])
                });
                for (a, v) in at.q.iter_mut().zip(q) {
                    store(a, v);
                }
            }
            for (w, at) in located[..window].iter().enumerate() {
                let base = ((first_block + w) * W16) % REDUCTION_LANES;
                *pairs += at.head.iter().map(|h| h[1] as u64).sum::<u64>();
                let q = at.q.map(|a| load(&a));
                let [qx, qy, qz] = q;
                let (best_d, [bx, by, bz]) = scan(grid, &at.head, q);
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

    /// Lane `4j + p` of every register of a group: its query `j`'s candidate `p` of the
    /// current chunk step, or the query's coordinate.
    const GROUP_OF: [[i32; 16]; 4] = [
        [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3],
        [4, 4, 4, 4, 5, 5, 5, 5, 6, 6, 6, 6, 7, 7, 7, 7],
        [8, 8, 8, 8, 9, 9, 9, 9, 10, 10, 10, 10, 11, 11, 11, 11],
        [
            12, 12, 12, 12, 13, 13, 13, 13, 14, 14, 14, 14, 15, 15, 15, 15,
        ],
    ];

    /// The minimum of each group of four lanes, in all four.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    fn min_of_four(v: __m512) -> __m512 {
        let t = _mm512_min_ps(v, _mm512_permute_ps::<0b10_11_00_01>(v));
        _mm512_min_ps(t, _mm512_permute_ps::<0b01_00_11_10>(t))
    }

    /// Each query's nearest candidate: the block's sixteen queries `q` (by axis) in four groups
    /// of four, each group's register holding its four queries' current chunks side by side
    /// (query `j` in lanes `4j … 4j + 3`), one whole chunk per query and step, while any of the
    /// group's lists has chunks left (the padding chunk past a list's last). Returns the
    /// squared distance (+∞: none) and the candidate's coordinates per query.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    fn scan(grid: &CandidateGrid, head: &[[u32; 2]; W16], q: [__m512; 3]) -> (__m512, [__m512; 3]) {
        let pad = grid.chunks.len() - 1;
        let chunk = |c: usize| load(bytemuck::cast_ref(&grid.chunks[c.min(pad)]));
        let inf = splat(f32::INFINITY);
        let lane_pos = _mm512_setr_ps(
            0.0, 1.0, 2.0, 3.0, 0.0, 1.0, 2.0, 3.0, 0.0, 1.0, 2.0, 3.0, 0.0, 1.0, 2.0, 3.0,
        );
        let group_base = _mm512_setr_epi32(0, 0, 0, 0, 4, 4, 4, 4, 8, 8, 8, 8, 12, 12, 12, 12);
        let mut best = [inf; 4];
        let mut best_c = [[inf; 4]; 3];
        for g in 0..4 {
            let spread = load_i32(GROUP_OF[g]);
            let [qx, qy, qz] = q.map(|v| _mm512_permutexvar_ps(spread, v));
            let n: [usize; 4] =
                std::array::from_fn(|j| (head[4 * g + j][1] as usize).div_ceil(CHUNK));
            let steps = n.iter().copied().max().unwrap_or(0);
            let (mut b, mut bp) = (inf, inf);
            // Per query, its best candidate's coordinates in the lane of its chunk that held it.
            let mut bc = [inf; 3];
            for k in 0..steps {
                let c: [__m512; 4] = std::array::from_fn(|j| {
                    chunk(if k < n[j] {
                        head[4 * g + j][0] as usize + k
                    } else {
                        pad
                    })
                });
                // Chunk j's x, y and z as lanes 4j … 4j + 3.
                let t01 = _mm512_shuffle_f32x4::<0b01_00_01_00>(c[0], c[1]);
                let t23 = _mm512_shuffle_f32x4::<0b01_00_01_00>(c[2], c[3]);
                let u01 = _mm512_shuffle_f32x4::<0b11_10_11_10>(c[0], c[1]);
                let u23 = _mm512_shuffle_f32x4::<0b11_10_11_10>(c[2], c[3]);
                let x = _mm512_shuffle_f32x4::<0b10_00_10_00>(t01, t23);
                let y = _mm512_shuffle_f32x4::<0b11_01_11_01>(t01, t23);
                let z = _mm512_shuffle_f32x4::<0b10_00_10_00>(u01, u23);
                let (ex, ey, ez) = (
                    _mm512_sub_ps(x, qx),
                    _mm512_sub_ps(y, qy),
                    _mm512_sub_ps(z, qz),
                );
                let d = _mm512_add_ps(
                    _mm512_add_ps(_mm512_mul_ps(ex, ex), _mm512_mul_ps(ey, ey)),
                    _mm512_mul_ps(ez, ez),
                );
                // Each query's minimum over its four candidates, and the first of them at it
                // (+∞ where none: a NaN query).
                let m = min_of_four(d);
                let pos = _mm512_add_ps(lane_pos, splat((k * CHUNK) as f32));
                let at_min = _mm512_mask_blend_ps(_mm512_cmp_ps_mask::<_CMP_EQ_OQ>(d, m), inf, pos);
                let first_at = min_of_four(at_min);
                // A later chunk only replaces a strictly nearer best: ties keep the earlier.
                let better = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(m, b);
                b = _mm512_mask_blend_ps(better, b, m);
                bp = _mm512_mask_blend_ps(better, bp, first_at);
                let held = better & _mm512_cmp_ps_mask::<_CMP_EQ_OQ>(pos, first_at);
                bc = [
                    _mm512_mask_blend_ps(held, bc[0], x),
                    _mm512_mask_blend_ps(held, bc[1], y),
                    _mm512_mask_blend_ps(held, bc[2], z),
                ];
            }
            // Each query's coordinates from the lane `4j + p mod 4` that held its best.
            let found = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(bp, inf);
            let lane = _mm512_add_epi32(
                group_base,
                _mm512_and_si512(_mm512_maskz_cvttps_epu32(found, bp), _mm512_set1_epi32(3)),
            );
            for a in 0..3 {
                best_c[a][g] = _mm512_permutexvar_ps(lane, bc[a]);
            }
            best[g] = b;
        }
        // Lane 4j of group g is query 4g + j.
        let by_query = |v: [__m512; 4]| {
            let pick = _mm512_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28, 0, 0, 0, 0, 0, 0, 0, 0);
            let lo = _mm512_permutex2var_ps(v[0], pick, v[1]);
            let hi = _mm512_permutex2var_ps(v[2], pick, v[3]);
            _mm512_shuffle_f32x4::<0b01_00_01_00>(lo, hi)
        };
        (by_query(best), best_c.map(by_query))
    }

    /// Stores `v` into `a`.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    fn store_u32(a: &mut [u32; W16], v: __m512i) {
        // SAFETY: `a` holds sixteen u32; `storeu` needs no alignment.
        unsafe { _mm512_storeu_epi32(a.as_mut_ptr().cast(), v) }
    }

    /// Sixteen u32 from `a`.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    fn load_u32(a: &[u32; W16]) -> __m512i {
        // SAFETY: `a` holds sixteen u32; `loadu` needs no alignment.
        unsafe { _mm512_loadu_epi32(a.as_ptr().cast()) }
    }

    /// Sixteen i32 as a register.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    fn load_i32(a: [i32; 16]) -> __m512i {
        // SAFETY: `a` holds sixteen i32; `loadu` needs no alignment.
        unsafe { _mm512_loadu_epi32(a.as_ptr()) }
    }
}
