//! Nearest samples eight queries at a time with AVX2 + FMA, in a packed grid: the algorithm of
//! [`super::block16`] in 256-bit registers, for CPUs without AVX-512. A block of eight queries
//! goes in four groups of two; a group's register holds one packed chunk of each of its two
//! queries' lists side by side (query `j`'s x, y, z or index in lanes `4j … 4j + 3`), so a step
//! computes eight distances, each query's minimum over its four candidates and the first
//! candidate at it; a later chunk replaces a query's best only when strictly nearer (the
//! scan's tie rule). The corrector's eight-lane point loop (`corrector::point_block8`) shares
//! the scan; [`super::blocks`] calls [`blocks_in`] for ICP's pairing and the certificates.
//! The same answers and counts as [`CandidateGrid::nearest_one`]
//! (`blocks::tests::the_blocks_give_the_one_query_answers`).
//!
//! No `unsafe` but the call into the `#[target_feature]` function, checked at run time: the
//! registers are built from and written to arrays through `bytemuck` (`__m256` and `__m128`
//! are plain data), and chunks and headers are read through bounds-checked indexing.
#![allow(unsafe_code)]

use glam::Vec3;

use super::blocks::Frame;
use super::{CandidateGrid, Nearest};

/// Queries per block: one 256-bit register of f32.
pub const W8: usize = 8;

/// The nearest sample of each point of `points[..8·⌊n/8⌋]` as [`super::block16::blocks_in`]
/// does for sixteen. Returns how many it took: 0 where the CPU lacks AVX2 + FMA or the grid
/// has no packed copy.
pub fn blocks_in(
    grid: &CandidateGrid,
    points: &[Vec3],
    frame: Frame,
    out: &mut [Nearest],
    pairs: &mut u64,
    each: Option<&mut [u32]>,
) -> usize {
    assert_eq!(points.len(), out.len(), "one answer per query");
    assert!(
        each.as_ref().is_none_or(|e| e.len() == points.len()),
        "one count per query"
    );
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("fma")
        && grid.is_packed()
    {
        // SAFETY: `x86::nearest_blocks` is compiled for AVX2 and FMA, and this CPU executes
        // both (checked just above).
        return unsafe { x86::nearest_blocks(grid, points, frame, out, pairs, each) };
    }
    let _ = (grid, points, frame, out, pairs, each);
    0
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod x86 {
    use std::arch::x86_64::*;

    use glam::{Mat3, Vec3};

    use super::W8;
    use crate::nn::blocks::Frame;
    use crate::nn::grid::CHUNK;
    use crate::nn::{CandidateGrid, Nearest};

    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn splat(v: f32) -> __m256 {
        _mm256_set1_ps(v)
    }

    #[inline(always)]
    pub(crate) fn load(a: [f32; W8]) -> __m256 {
        bytemuck::cast(a)
    }

    #[inline(always)]
    pub(crate) fn unload(v: __m256) -> [f32; W8] {
        bytemuck::cast(v)
    }

    /// `m v` per lane, as glam's `Mat3 * Vec3`: `(c₀ vx + c₁ vy) + c₂ vz` per row, no FMA.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn mat_vec(m: Mat3, vx: __m256, vy: __m256, vz: __m256) -> [__m256; 3] {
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

    /// The first candidate at the minimum of each group of four lanes, in all four: `d` (the
    /// distances) and the candidate's `x`, `y`, `z` and index `item` (bits in an f32
    /// register), selected together in two steps. A step pairs each lane with its partner
    /// (lane `l ^ 1`, then `l ^ 2`) and takes the partner's candidate where it is strictly
    /// nearer, or as near and earlier in the list: the tie rule of the scalar scan (the first
    /// candidate at the minimum) for distances that are not NaN, which finite queries never
    /// produce (a padded lane is +∞ away; a non-finite query's lanes are all NaN or all +∞,
    /// and the scan gives it +∞ and no index). It replaced the minimum of four, a mask of the
    /// lanes at it, the minimum of their positions and a permute to that lane: a longer chain
    /// of dependent steps per group. On a Zen 3 EPYC the point loop alone took 5% less time
    /// per query (one thread, the median of six alternated rounds: 9.85 → 9.36 ns), with the
    /// same bits; S1 in `certipose bench` moved by +2.5% (median of eleven alternated rounds,
    /// each between −17% and +23%).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn first_at_min(v: [__m256; 5]) -> [__m256; 5] {
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        fn step<const SWAP: i32, const EARLIER: i32>(v: [__m256; 5]) -> [__m256; 5] {
            let p = v.map(|r| _mm256_permute_ps::<SWAP>(r));
            let take = _mm256_blend_ps::<EARLIER>(
                _mm256_cmp_ps::<_CMP_LT_OQ>(p[0], v[0]),
                _mm256_cmp_ps::<_CMP_LE_OQ>(p[0], v[0]),
            );
            std::array::from_fn(|k| _mm256_blendv_ps(v[k], p[k], take))
        }
        // Partner l ^ 1 is earlier in odd lanes, partner l ^ 2 in lanes 2 and 3 of each four.
        step::<0b01_00_11_10, 0b1100_1100>(step::<0b10_11_00_01, 0b1010_1010>(v))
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
    pub(crate) fn deinterleave(v: [__m256; 3]) -> [__m256; 3] {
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

    /// The headers (first chunk, list length) of the cells of the eight queries `q` (by
    /// axis), as [`CandidateGrid::cell_of`] finds them: below 0 or at `dims` and above on any
    /// axis is outside (the empty list); NaN is inside and truncates to slab 0 (inside the
    /// grid a signed truncation is the unsigned one). `pad` is the padding chunk's index (an
    /// index past the cells reads as the empty list).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn headers(grid: &CandidateGrid, q: [__m256; 3], pad: u32) -> [[u32; 2]; W8] {
        headers_of(grid, cells(grid, q), pad)
    }

    /// The headers of the eight cells `c` ([`cells`]).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn headers_of(grid: &CandidateGrid, c: __m256i, pad: u32) -> [[u32; 2]; W8] {
        let cells: [u32; W8] = bytemuck::cast(c);
        std::array::from_fn(|l| {
            grid.cell_chunks
                .get(cells[l] as usize)
                .copied()
                .unwrap_or([pad, 0])
        })
    }

    /// The cells of the eight queries `q` whose headers [`headers`] reads: the cell index,
    /// or the grid's `outside()` index.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn cells(grid: &CandidateGrid, q: [__m256; 3]) -> __m256i {
        let (o, dims) = (grid.origin, grid.dims);
        let size = splat(grid.cell_size);
        let (dim_x, dim_y) = (
            _mm256_set1_epi32(dims.x as i32),
            _mm256_set1_epi32(dims.y as i32),
        );
        let dim_f = [dims.x, dims.y, dims.z].map(|d| splat(d as f32));
        let outside_cell = _mm256_set1_epi32(grid.outside() as i32);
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
        _mm256_blendv_epi8(c, outside_cell, _mm256_castps_si256(outside))
    }

    /// Fetches the first chunk of each list in `head` toward L1. A prefetch is a hint that
    /// never faults, so any index would be safe (the headers give a chunk's or the padding's).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn fetch_first_chunks(grid: &CandidateGrid, head: &[[u32; 2]]) {
        for h in head {
            let p = grid
                .chunks
                .as_ptr()
                .wrapping_add(h[0] as usize)
                .cast::<i8>();
            _mm_prefetch::<_MM_HINT_T0>(p);
        }
    }

    /// Eight points (exactly eight long) by axis.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn by_axis(points: &[Vec3]) -> [__m256; 3] {
        let flat: &[f32] = bytemuck::cast_slice(points);
        let v: [__m256; 3] =
            std::array::from_fn(|k| load(flat[8 * k..8 * k + 8].try_into().expect("24 f32")));
        deinterleave(v)
    }

    /// Blocks located ahead of their search.
    const WINDOW: usize = 16;

    /// The body of [`super::blocks_in`]: blocks in windows of [`WINDOW`], all located first,
    /// each list's first chunk fetched meanwhile, then searched.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn nearest_blocks(
        grid: &CandidateGrid,
        points: &[Vec3],
        frame: Frame,
        out: &mut [Nearest],
        pairs: &mut u64,
        mut each: Option<&mut [u32]>,
    ) -> usize {
        let queries = |range: std::ops::Range<usize>| {
            let [x, y, z] = by_axis(&points[range]);
            match frame {
                Frame::Model => [x, y, z],
                Frame::Camera { rt, t, scale } => mat_vec(
                    rt,
                    _mm256_sub_ps(x, splat(t.x)),
                    _mm256_sub_ps(y, splat(t.y)),
                    _mm256_sub_ps(z, splat(t.z)),
                )
                .map(|v| _mm256_mul_ps(v, splat(scale))),
            }
        };
        let blocks = points.len() / W8;
        let pad = grid.chunks.len() as u32 - 1;
        // Each block's queries are moved once, kept by axis while the window is located.
        let mut heads = [[[0u32; 2]; W8]; WINDOW];
        let mut moved = [[[0.0f32; W8]; 3]; WINDOW];
        for first_block in (0..blocks).step_by(WINDOW) {
            let window = (blocks - first_block).min(WINDOW);
            let block = |w: usize| (first_block + w) * W8..(first_block + w + 1) * W8;
            for (w, (head, q)) in heads[..window].iter_mut().zip(&mut moved).enumerate() {
                let v = queries(block(w));
                *head = headers(grid, v, pad);
                fetch_first_chunks(grid, head);
                *q = v.map(unload);
            }
            for (w, (head, q)) in heads[..window].iter().zip(&moved).enumerate() {
                *pairs += head.iter().map(|h| h[1] as u64).sum::<u64>();
                if let Some(each) = each.as_deref_mut() {
                    for (e, h) in each[block(w)].iter_mut().zip(head) {
                        *e = h[1];
                    }
                }
                let found = scan::<false, 0>(grid, head, q.map(load));
                let d = unload(found.distance_sq);
                let item: [u32; W8] = bytemuck::cast(found.item);
                for ((o, d), item) in out[block(w)].iter_mut().zip(d).zip(item) {
                    *o = Nearest {
                        distance_sq: d,
                        item,
                    };
                }
            }
        }
        blocks * W8
    }

    /// A block's nearest candidates ([`scan`]), per query: the squared distance (+∞: none),
    /// the candidate's coordinates, and its sample index (`u32::MAX`: none).
    pub(crate) struct Found {
        pub distance_sq: __m256,
        pub at: [__m256; 3],
        pub item: __m256i,
        /// With `SECOND`, the second smallest squared distance over the list (+∞ for none;
        /// the nearest's at a tie), else +∞.
        pub second_sq: __m256,
    }

    /// Each query's nearest candidate, as `block16`'s scan for a block of eight in four
    /// groups of two; with `SECOND` also the second smallest distance over its list
    /// ([`Found::second_sq`]), for the corrector's search memory (`corrector::search_memory`).
    ///
    /// `CALLER` gives each calling loop its own copy: LLVM inlines a copy with one caller, but
    /// declined to inline one shared by three (the point loop, ICP's pairing and the search
    /// memory's loop; `-C remark=inline`: cost 3165 against a threshold of 919), and the call
    /// cost S1 21% (one thread, 10.6 → 12.9 ns per query).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(crate) fn scan<const SECOND: bool, const CALLER: u8>(
        grid: &CandidateGrid,
        head: &[[u32; 2]; W8],
        q: [__m256; 3],
    ) -> Found {
        let inf = splat(f32::INFINITY);
        let mut second = [inf; 4];
        // Sample indices ride in f32 registers as their bits (blends and permutes only).
        let none = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
        let mut best = [inf; 4];
        let mut best_item = [none; 4];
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
            // Each query's chunks `first … last`: an empty list's one chunk is the padding
            // (`CandidateGrid::packed` starts every empty list there). A query whose list is
            // shorter than its partner's reads its last chunk again, which never replaces its
            // best (a replacement must be strictly nearer), so the answer is the same as
            // padding's.
            let first: [usize; 2] = std::array::from_fn(|j| head[2 * g + j][0] as usize);
            let n: [usize; 2] =
                std::array::from_fn(|j| (head[2 * g + j][1] as usize).div_ceil(CHUNK));
            let last: [usize; 2] = std::array::from_fn(|j| first[j] + n[j].max(1) - 1);
            // One chunk of each list, as two queries' registers: each query's first candidate
            // at its minimum over its four, in all four of its lanes ([`first_at_min`]):
            // distance, x, y, z and index.
            let chunk_step = |k: usize| {
                let c = |j: usize| &grid.chunks[(first[j] + k).min(last[j])];
                let (c0, c1) = (c(0), c(1));
                let pair = |a: glam::Vec4, b: glam::Vec4| {
                    _mm256_set_m128(__m128::from(b), __m128::from(a))
                };
                let (x, y, z) = (pair(c0.x, c1.x), pair(c0.y, c1.y), pair(c0.z, c1.z));
                let item: __m256 = bytemuck::cast([c0.item, c1.item]);
                let (ex, ey, ez) = (
                    _mm256_sub_ps(x, qx),
                    _mm256_sub_ps(y, qy),
                    _mm256_sub_ps(z, qz),
                );
                let d = _mm256_add_ps(
                    _mm256_add_ps(_mm256_mul_ps(ex, ex), _mm256_mul_ps(ey, ey)),
                    _mm256_mul_ps(ez, ez),
                );
                let at_min = first_at_min([d, x, y, z, item]);
                // With `SECOND`, the chunk's second: its distances but the chosen candidate's
                // (by index), at their minimum in each four lanes.
                let others = if SECOND {
                    let chosen = _mm256_cmpeq_epi32(
                        _mm256_castps_si256(item),
                        _mm256_castps_si256(at_min[4]),
                    );
                    let rest = _mm256_blendv_ps(d, inf, _mm256_castsi256_ps(chosen));
                    let m = _mm256_min_ps(rest, _mm256_permute_ps::<0b10_11_00_01>(rest));
                    _mm256_min_ps(m, _mm256_permute_ps::<0b01_00_11_10>(m))
                } else {
                    inf
                };
                (at_min, others)
            };
            // The first chunk is the best so far wherever its minimum is below +∞; a query
            // without one (+∞ or NaN throughout) has distance +∞ and index `none` (its
            // coordinates are read by nobody: its distance is +∞).
            let ([m, x, y, z, item], others) = chunk_step(0);
            let found = _mm256_cmp_ps::<_CMP_LT_OQ>(m, inf);
            let mut b = _mm256_blendv_ps(inf, m, found);
            let mut b2 = others;
            let mut bi = _mm256_blendv_ps(none, item, found);
            let mut bc = [x, y, z];
            // Then the rest: most pairs of lists take one chunk each, so this loop is mostly
            // skipped, a branch that predicts well. A later chunk replaces a query's best
            // only where strictly nearer.
            for k in 1..n[0].max(n[1]) {
                let ([m, x, y, z, item], others) = chunk_step(k);
                if SECOND {
                    // The second of the union: the larger of the two minima, or either
                    // second. A query reading its last chunk again (its list is the shorter)
                    // keeps its own.
                    let merged = _mm256_min_ps(_mm256_min_ps(_mm256_max_ps(b, m), b2), others);
                    let again = |j: usize| -((k >= n[j]) as i32);
                    let (a0, a1) = (again(0), again(1));
                    let keep =
                        _mm256_castsi256_ps(_mm256_setr_epi32(a0, a0, a0, a0, a1, a1, a1, a1));
                    b2 = _mm256_blendv_ps(merged, b2, keep);
                }
                let better = _mm256_cmp_ps::<_CMP_LT_OQ>(m, b);
                b = _mm256_blendv_ps(b, m, better);
                bc = [
                    _mm256_blendv_ps(bc[0], x, better),
                    _mm256_blendv_ps(bc[1], y, better),
                    _mm256_blendv_ps(bc[2], z, better),
                ];
                bi = _mm256_blendv_ps(bi, item, better);
            }
            best[g] = b;
            for a in 0..3 {
                best_c[a][g] = bc[a];
            }
            best_item[g] = bi;
            second[g] = b2;
        }
        // Lanes 0 and 4 of group g are queries 2g and 2g + 1.
        let by_query = |v: [__m256; 4]| {
            let pick = _mm256_setr_epi32(0, 4, 0, 4, 0, 4, 0, 4);
            let p = v.map(|r| _mm256_permutevar8x32_ps(r, pick));
            let r01 = _mm256_blend_ps::<0b1111_1100>(p[0], p[1]);
            let r012 = _mm256_blend_ps::<0b1111_0000>(r01, p[2]);
            _mm256_blend_ps::<0b1100_0000>(r012, p[3])
        };
        Found {
            distance_sq: by_query(best),
            at: best_c.map(by_query),
            item: _mm256_castps_si256(by_query(best_item)),
            second_sq: if SECOND { by_query(second) } else { inf },
        }
    }
}
