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
use super::search_memory::SearchMemory;
use crate::nn::CandidateGrid;

/// Queries per block: one 256-bit register of f32 (the scan's).
pub use crate::nn::block8::W8;

const _: () = assert!(super::objective::REDUCTION_LANES.is_multiple_of(W8));

/// Adds the point term of `points[..8·⌊n/8⌋]` as [`super::point_block16::add_blocks`] does
/// for sixteen. Returns how many points it took: 0 where the CPU lacks AVX2 + FMA.
///
/// With a `memory` of these points in this grid (kept across a descent's evaluations), the
/// queries within reach of their last search take its answer, and only the others are
/// searched ([`super::search_memory`]: the same answers, so the same bits).
#[allow(clippy::too_many_arguments)]
pub fn add_blocks(
    sums: &mut LaneSums,
    grid: &CandidateGrid,
    points: &[Vec3],
    rt: Mat3,
    t: Vec3,
    r: Mat3,
    c2: f32,
    pairs: &mut u64,
    memory: Option<&mut SearchMemory>,
) -> usize {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("fma")
        && grid.is_packed()
    {
        // SAFETY: `x86::add_blocks` and `x86::add_blocks_remembering` are compiled for AVX2
        // and FMA, and this CPU executes both (checked just above).
        return match memory {
            Some(m) => {
                assert_eq!(
                    m.blocks.len(),
                    points.len() / W8,
                    "a memory of these points"
                );
                unsafe { x86::add_blocks_remembering(sums, grid, points, rt, t, r, c2, pairs, m) }
            }
            None => unsafe { x86::add_blocks(sums, grid, points, rt, t, r, c2, pairs) },
        };
    }
    let _ = (sums, grid, points, rt, t, r, c2, pairs, memory);
    0
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use glam::{Mat3, Vec3};

    use super::W8;
    use crate::corrector::objective::REDUCTION_LANES;
    use crate::corrector::point_block::LaneSums;
    use crate::corrector::search_memory::SearchMemory;
    use crate::nn::block8::x86::Found;
    use crate::nn::block8::x86::{
        by_axis, cells, fetch_first_chunks, headers, headers_of, load, mat_vec, scan, splat, unload,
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

    /// Adds the point term of the block of eight queries `q` whose nearest candidates are at
    /// squared distances `best_d`, at `(bx, by, bz)`, into the reduction lanes `base …`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn add_terms(
        sums: &mut LaneSums,
        base: usize,
        q: [__m256; 3],
        best_d: __m256,
        [bx, by, bz]: [__m256; 3],
        r: Mat3,
        c2v: __m256,
        neg_zero: __m256,
    ) {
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

    /// Eight points (exactly eight) in the model frame, `Rᵀ(x − t)` by axis.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn to_model(points: &[Vec3], rt: Mat3, t: Vec3) -> [__m256; 3] {
        let [x, y, z] = by_axis(points);
        mat_vec(
            rt,
            _mm256_sub_ps(x, splat(t.x)),
            _mm256_sub_ps(y, splat(t.y)),
            _mm256_sub_ps(z, splat(t.z)),
        )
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
                let q = to_model(&points[blk * W8..(blk + 1) * W8], rt, t);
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
                let found = scan::<false, 1>(grid, &at.head, q);
                let (best_d, [bx, by, bz]) = (found.distance_sq, found.at);
                add_terms(sums, base, q, best_d, [bx, by, bz], r, c2v, neg_zero);
            }
        }
        blocks * W8
    }

    /// `(q − s)·(q − s)` per lane as the scan computes it (`s − q` by axis, the squares summed
    /// x, y, then z): the scan's bits for the candidate it chooses.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn distance_sq(s: [__m256; 3], q: [__m256; 3]) -> __m256 {
        let e = [0, 1, 2].map(|a| _mm256_sub_ps(s[a], q[a]));
        _mm256_add_ps(
            _mm256_add_ps(_mm256_mul_ps(e[0], e[0]), _mm256_mul_ps(e[1], e[1])),
            _mm256_mul_ps(e[2], e[2]),
        )
    }

    /// The scan with each query's second nearest, out of line: inlined into the loop (twice)
    /// it made the loop slower (S1 7.6–7.9 against 7.2–7.5 ns per query, one thread).
    #[inline(never)]
    #[target_feature(enable = "avx2,fma")]
    fn scan_remembered(grid: &CandidateGrid, head: &[[u32; 2]; W8], q: [__m256; 3]) -> Found {
        scan::<true, 2>(grid, head, q)
    }

    /// A block with this many queries to search is searched whole rather than packed.
    const WHOLE: u32 = 4;

    /// For each mask of eight lanes, its set lanes in order (then zeros): the permutation
    /// that packs a register's lanes of the mask to its front.
    const PACK: [[u32; W8]; 256] = {
        let mut t = [[0u32; W8]; 256];
        let mut m = 0;
        while m < 256 {
            let (mut l, mut n) = (0, 0);
            while l < W8 {
                if m & (1 << l) != 0 {
                    t[m][n] = l as u32;
                    n += 1;
                }
                l += 1;
            }
            m += 1;
        }
        t
    };

    /// The body of [`super::add_blocks`] with a memory: per window of blocks, each query is
    /// tested against its memory (same cell, within reach); the others are packed into a list,
    /// searched eight at a time and remembered; then every block adds its terms from the
    /// memory, which now holds each query's answer.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn add_blocks_remembering(
        sums: &mut LaneSums,
        grid: &CandidateGrid,
        points: &[Vec3],
        rt: Mat3,
        t: Vec3,
        r: Mat3,
        c2: f32,
        pairs: &mut u64,
        memory: &mut SearchMemory,
    ) -> usize {
        let c2v = splat(c2);
        let neg_zero = splat(-0.0);
        let blocks = points.len() / W8;
        let pad = grid.chunks.len() as u32 - 1;
        let mut queries = [[[0.0f32; W8]; 3]; WINDOW];
        // The window's queries to search by axis, their cells and their places (block in the
        // window · 8 + lane), packed; a group of eight past the end reads earlier entries or
        // zeros.
        const LIST: usize = WINDOW * W8 + W8;
        let mut listed = [[0.0f32; LIST]; 3];
        let mut listed_cells = [0u32; LIST];
        let mut place = [0u32; LIST];
        let mut heads = [[[0u32; 2]; W8]; WINDOW];
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let mut blocks_whole = [0usize; WINDOW];
        let mut whole_heads = [[[0u32; 2]; W8]; WINDOW];
        let mut whole_cells = [[0u32; W8]; WINDOW];
        for first_block in (0..blocks).step_by(WINDOW) {
            let window = (blocks - first_block).min(WINDOW);
            let mut n = 0;
            let mut n_whole = 0;
            for (w, at) in queries[..window].iter_mut().enumerate() {
                let memo = &memory.blocks[first_block + w];
                let q = to_model(&points[(first_block + w) * W8..][..W8], rt, t);
                // Moved by δ, now d₁' from the candidate: known while δ + d₁' ≤ the second's
                // distance less the margin (an empty list: +∞ ≤ +∞), in the same cell. Before
                // the memory is filled every query is searched.
                let cell = cells(grid, q);
                let search = if memory.filled {
                    let moved = _mm256_sqrt_ps(distance_sq(memo.q.map(load), q));
                    let nearest = _mm256_sqrt_ps(distance_sq(memo.at.map(load), q));
                    let near = _mm256_cmp_ps::<_CMP_LE_OQ>(
                        _mm256_add_ps(moved, nearest),
                        load(memo.second),
                    );
                    let same_cell = _mm256_cmpeq_epi32(cell, bytemuck::cast(memo.cell));
                    let known = _mm256_and_ps(near, _mm256_castsi256_ps(same_cell));
                    !_mm256_movemask_ps(known) as usize & 0xff
                } else {
                    0xff
                };
                *at = q.map(unload);
                if search.count_ones() >= WHOLE {
                    // Half the block or more (every block of the first evaluation): searched
                    // whole, in place, its memory stored by register.
                    blocks_whole[n_whole] = w;
                    n_whole += 1;
                    whole_cells[w] = bytemuck::cast(cell);
                    whole_heads[w] = headers_of(grid, cell, pad);
                    fetch_first_chunks(grid, &whole_heads[w]);
                    continue;
                }
                // The lanes to search, packed onto the list's end (no branch per lane).
                let pack: __m256i = bytemuck::cast(PACK[search]);
                for (axis, v) in listed.iter_mut().zip(&q) {
                    let end: &mut [f32; W8] = (&mut axis[n..n + W8]).try_into().expect("8");
                    *end = unload(_mm256_permutevar8x32_ps(*v, pack));
                }
                let ids = _mm256_add_epi32(lanes, _mm256_set1_epi32((w * W8) as i32));
                for (list, v) in [(&mut place, ids), (&mut listed_cells, cell)] {
                    let end: &mut [u32; W8] = (&mut list[n..n + W8]).try_into().expect("8");
                    *end = bytemuck::cast(_mm256_permutevar8x32_epi32(v, pack));
                }
                n += search.count_ones() as usize;
            }
            for &w in &blocks_whole[..n_whole] {
                let q = queries[w].map(load);
                let head = &whole_heads[w];
                *pairs += head.iter().map(|h| h[1] as u64).sum::<u64>();
                let found = scan_remembered(grid, head, q);
                let (d1, d2) = (unload(found.distance_sq), unload(found.second_sq));
                let memo = &mut memory.blocks[first_block + w];
                memo.q = queries[w];
                memo.at = found.at.map(unload);
                memo.second = std::array::from_fn(|l| SearchMemory::second(d1[l], d2[l]));
                memo.cell = whole_cells[w];
            }
            let known = (window - n_whole) * W8 - n;
            memory.skipped += known as u64;
            memory.searched += (n_whole * W8 + n) as u64;
            *pairs += known as u64;
            // The list, eight at a time: located (first chunks fetched), then searched.
            let groups = n.div_ceil(W8);
            let group = |g: usize| -> [__m256; 3] {
                listed.map(|axis| load(axis[g * W8..][..W8].try_into().expect("8")))
            };
            let cells_of =
                |g: usize| -> [u32; W8] { listed_cells[g * W8..][..W8].try_into().expect("8") };
            for (g, head) in heads[..groups].iter_mut().enumerate() {
                *head = headers_of(grid, bytemuck::cast(cells_of(g)), pad);
                fetch_first_chunks(grid, head);
            }
            for (g, head) in heads[..groups].iter().enumerate() {
                let q = group(g);
                let found = scan_remembered(grid, head, q);
                let (d1, d2) = (unload(found.distance_sq), unload(found.second_sq));
                let (q, s, cell) = (q.map(unload), found.at.map(unload), cells_of(g));
                for l in 0..W8.min(n - g * W8) {
                    *pairs += head[l][1] as u64;
                    let at = place[g * W8 + l] as usize;
                    let (w, k) = (at / W8, at % W8);
                    let memo = &mut memory.blocks[first_block + w];
                    for a in 0..3 {
                        memo.q[a][k] = q[a][l];
                        memo.at[a][k] = s[a][l];
                    }
                    memo.second[k] = SearchMemory::second(d1[l], d2[l]);
                    memo.cell[k] = cell[l];
                }
            }
            for (w, at) in queries[..window].iter().enumerate() {
                let blk = first_block + w;
                let q = at.map(load);
                let s = memory.blocks[blk].at.map(load);
                let base = (blk * W8) % REDUCTION_LANES;
                add_terms(sums, base, q, distance_sq(s, q), s, r, c2v, neg_zero);
            }
        }
        memory.filled = true;
        blocks * W8
    }
}
