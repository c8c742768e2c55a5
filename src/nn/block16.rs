//! Nearest samples sixteen queries at a time with AVX-512, in a packed grid
//! ([`CandidateGrid::packed`]; docs/ARCHITECTURE.md §4–§5): the cells of sixteen queries in one
//! 512-bit register, their headers, and the candidate scan that the corrector's point loop
//! (`corrector::point_block16`) and ICP's pairing ([`super::blocks`]) share.
//!
//! **The scan.** The sixteen queries go in four groups of four. A group's register holds one
//! whole chunk of each of its four queries' lists side by side (query `j`'s in lanes
//! `4j … 4j + 3`: four 64-byte loads and seven shuffles for x, y and z), so one step computes
//! sixteen distances, each query's minimum over its four candidates and the first candidate at
//! it. Steps go on while any of the group's lists has chunks left (the padding chunk past a
//! list's last, +∞ everywhere). A later chunk replaces a query's best only when strictly
//! nearer, so among equal distances the first in the list wins, the lowest sample index (lists
//! are in sample order): the rule of [`CandidateGrid::nearest_one`]. No gathers: on the AMD
//! EPYC (Zen 5) this was measured on, a first version that gathered one candidate's x, y and z
//! per query and step ran S1 at about three quarters of this one's speed, and gathering the
//! headers (two 64-bit gathers per block) was slower than reading them one by one.
//!
//! **The same bits.** Distances are `(x² + y²) + z²` of the differences, as
//! `Vec3::distance_squared` and the packed scalar scan (no FMA); the cell is found by division
//! and truncation, as [`CandidateGrid::cell_of`]. So every query gets the distance, the index
//! and the count of distance evaluations of [`CandidateGrid::nearest_one`]
//! (`blocks::tests::the_blocks_give_the_one_query_answers`). The one difference does not
//! matter: a candidate at distance +∞ is never taken (the one-query scan takes the first), and
//! no finite query inside a grid is infinitely far from a sample.
//!
//! **Where it runs.** On a CPU with AVX-512 F/VL/BW/DQ ([`crate::math::isa::Isa::Avx512`]);
//! with AVX2 alone the same algorithm runs eight queries per register ([`super::block8`]);
//! elsewhere [`blocks_in`] takes no query and the caller's loop takes them all. The GPU
//! kernels search the CSR lists one invocation per query (`shaders/shared/nn.wgsl`); this is a
//! CPU register layout, with nothing in it for them to take.
//!
//! This module, `nn::block8`, `corrector::point_block16`, `corrector::point_block8` and
//! `math::isa` are the crate's only ones with `unsafe`. Here: the loads and stores of
//! `std::arch` take raw pointers (always from fixed-size arrays of sixteen), and a
//! `#[target_feature]` function may only be called where the CPU has the features. Each block
//! says why it is sound. Chunks and headers are read through bounds-checked indexing (an
//! index past the end reads the padding chunk or the empty list), so no grid, however built,
//! is read out of bounds.
#![allow(unsafe_code)]

use glam::Vec3;

use super::blocks::Frame;
use super::{CandidateGrid, Nearest};

/// Queries per block: one 512-bit register of f32.
pub const W16: usize = 16;

/// The nearest sample of each point of `points[..16·⌊n/16⌋]` (in `frame`, see
/// [`Frame`]) into `out` (as long as `points`), the same as [`CandidateGrid::nearest_one`] of
/// its model-frame query, with the same count added to `pairs` (and each query's written to
/// `each`, when given, as long as `points`). Returns how many it took: 0
/// where the CPU lacks AVX-512 or the grid has no packed copy (then the caller's loop takes
/// them all). [`super::blocks`] chooses between this and the eight-lane scan.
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
    if crate::math::isa::has_avx512() && grid.is_packed() {
        // SAFETY: `x86::nearest_blocks` is compiled for AVX-512 F/VL/BW/DQ, AVX2 and FMA, and
        // this CPU executes them all (checked just above).
        return unsafe { x86::nearest_blocks(grid, points, frame, out, pairs, each) };
    }
    let _ = (grid, points, frame, out, pairs, each);
    0
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod x86 {
    use std::arch::x86_64::*;

    use glam::{Mat3, Vec3};

    use super::W16;
    use crate::nn::block8::x86::fetch_first_chunks;
    use crate::nn::blocks::Frame;
    use crate::nn::grid::{Chunk, CHUNK};
    use crate::nn::{CandidateGrid, Nearest};

    /// f32 words per [`Chunk`]: x, y, z (one `Vec4` each), then the sample indices.
    const CHUNK_WORDS: u32 = (std::mem::size_of::<Chunk>() / 4) as u32;
    const _: () = assert!(CHUNK_WORDS == 16 && CHUNK == 4);

    /// Sixteen lanes of `v`.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    pub(crate) fn splat(v: f32) -> __m512 {
        _mm512_set1_ps(v)
    }

    /// Sixteen f32 from `a` (exactly sixteen long).
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    pub(crate) fn load(a: &[f32; W16]) -> __m512 {
        // SAFETY: `a` holds sixteen f32; `loadu` has no alignment requirement.
        unsafe { _mm512_loadu_ps(a.as_ptr()) }
    }

    /// Stores `v` into `a` (exactly sixteen long).
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    pub(crate) fn store(a: &mut [f32; W16], v: __m512) {
        // SAFETY: `a` holds sixteen f32; `storeu` has no alignment requirement.
        unsafe { _mm512_storeu_ps(a.as_mut_ptr(), v) }
    }

    /// Stores `v` into `a`.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    pub(crate) fn store_u32(a: &mut [u32; W16], v: __m512i) {
        // SAFETY: `a` holds sixteen u32; `storeu` needs no alignment.
        unsafe { _mm512_storeu_epi32(a.as_mut_ptr().cast(), v) }
    }

    /// Sixteen u32 from `a`.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    pub(crate) fn load_u32(a: &[u32; W16]) -> __m512i {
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

    /// `m v` per lane, as glam's `Mat3 * Vec3`: `(c₀ vx + c₁ vy) + c₂ vz` per row, no FMA.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    pub(crate) fn mat_vec(m: Mat3, vx: __m512, vy: __m512, vz: __m512) -> [__m512; 3] {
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

    /// Sixteen points (exactly sixteen long) by axis.
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    pub(crate) fn by_axis(points: &[Vec3]) -> [__m512; 3] {
        let flat: &[f32] = bytemuck::cast_slice(points);
        let v: [__m512; 3] =
            std::array::from_fn(|k| load(flat[16 * k..16 * k + 16].try_into().expect("48 f32")));
        std::array::from_fn(|a| {
            let lo = _mm512_permutex2var_ps(v[0], load_i32(PICK_01[a]), v[1]);
            _mm512_permutex2var_ps(lo, load_i32(PICK_2[a]), v[2])
        })
    }

    /// The headers (first chunk, list length) of the cells of the sixteen queries `q` (by
    /// axis), as [`CandidateGrid::cell_of`] finds them: below 0 or at `dims` and above on any
    /// axis is outside (the empty list); NaN is inside and truncates to slab 0. `pad` is the
    /// padding chunk's index (an index past the cells, which `outside` never is, reads as the
    /// empty list).
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    pub(crate) fn headers(grid: &CandidateGrid, q: [__m512; 3], pad: u32) -> [[u32; 2]; W16] {
        let (o, dims) = (grid.origin, grid.dims);
        let size = splat(grid.cell_size);
        let dim = |d: u32| splat(d as f32);
        let [qx, qy, qz] = q;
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
        let trunc =
            |f: __m512| _mm512_maskz_cvttps_epu32(_mm512_cmp_ps_mask::<_CMP_ORD_Q>(f, f), f);
        let (cx, cy, cz) = (trunc(fx), trunc(fy), trunc(fz));
        let (dim_x, dim_y) = (
            _mm512_set1_epi32(dims.x as i32),
            _mm512_set1_epi32(dims.y as i32),
        );
        let c = _mm512_add_epi32(
            cx,
            _mm512_mullo_epi32(dim_x, _mm512_add_epi32(cy, _mm512_mullo_epi32(dim_y, cz))),
        );
        let c = _mm512_mask_blend_epi32(below | above, c, _mm512_set1_epi32(grid.outside() as i32));
        let mut cells = [0u32; W16];
        store_u32(&mut cells, c);
        std::array::from_fn(|l| {
            grid.cell_chunks
                .get(cells[l] as usize)
                .copied()
                .unwrap_or([pad, 0])
        })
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

    /// A block's nearest candidates ([`scan`]), per query: the squared distance (+∞: none),
    /// the candidate's coordinates, and its sample index (`u32::MAX`: none).
    pub(crate) struct Found {
        pub distance_sq: __m512,
        pub at: [__m512; 3],
        pub item: __m512i,
    }

    /// Each query's nearest candidate: the block's sixteen queries `q` (by axis) in four groups
    /// of four, each group's register holding its four queries' current chunks side by side
    /// (query `j` in lanes `4j … 4j + 3`), one whole chunk per query and step, while any of the
    /// group's lists has chunks left (the padding chunk past a list's last).
    #[inline]
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    pub(crate) fn scan(grid: &CandidateGrid, head: &[[u32; 2]; W16], q: [__m512; 3]) -> Found {
        let pad = grid.chunks.len() - 1;
        let chunk = |c: usize| load(bytemuck::cast_ref(&grid.chunks[c.min(pad)]));
        let inf = splat(f32::INFINITY);
        let lane_pos = _mm512_setr_ps(
            0.0, 1.0, 2.0, 3.0, 0.0, 1.0, 2.0, 3.0, 0.0, 1.0, 2.0, 3.0, 0.0, 1.0, 2.0, 3.0,
        );
        let group_base = _mm512_setr_epi32(0, 0, 0, 0, 4, 4, 4, 4, 8, 8, 8, 8, 12, 12, 12, 12);
        // Sample indices ride in f32 registers as their bits (blends and permutes only).
        let none = _mm512_castsi512_ps(_mm512_set1_epi32(-1));
        let mut best = [inf; 4];
        let mut best_item = [none; 4];
        let mut best_c = [[inf; 4]; 3];
        for g in 0..4 {
            let spread = load_i32(GROUP_OF[g]);
            let [qx, qy, qz] = q.map(|v| _mm512_permutexvar_ps(spread, v));
            let n: [usize; 4] =
                std::array::from_fn(|j| (head[4 * g + j][1] as usize).div_ceil(CHUNK));
            let steps = n.iter().copied().max().unwrap_or(0);
            let (mut b, mut bp) = (inf, inf);
            // Per query, its best candidate's coordinates and index in the lane of its chunk
            // that held it.
            let mut bc = [inf; 3];
            let mut bi = none;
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
                let item = _mm512_shuffle_f32x4::<0b11_01_11_01>(u01, u23);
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
                bi = _mm512_mask_blend_ps(held, bi, item);
            }
            // Each query's coordinates and index from the lane `4j + p mod 4` that held its
            // best.
            let found = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(bp, inf);
            let lane = _mm512_add_epi32(
                group_base,
                _mm512_and_si512(_mm512_maskz_cvttps_epu32(found, bp), _mm512_set1_epi32(3)),
            );
            for a in 0..3 {
                best_c[a][g] = _mm512_permutexvar_ps(lane, bc[a]);
            }
            best_item[g] = _mm512_permutexvar_ps(lane, bi);
            best[g] = b;
        }
        // Lane 4j of group g is query 4g + j.
        let by_query = |v: [__m512; 4]| {
            let pick = _mm512_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28, 0, 0, 0, 0, 0, 0, 0, 0);
            let lo = _mm512_permutex2var_ps(v[0], pick, v[1]);
            let hi = _mm512_permutex2var_ps(v[2], pick, v[3]);
            _mm512_shuffle_f32x4::<0b01_00_01_00>(lo, hi)
        };
        Found {
            distance_sq: by_query(best),
            at: best_c.map(by_query),
            item: _mm512_castps_si512(by_query(best_item)),
        }
    }

    /// Blocks located ahead of their search.
    const WINDOW: usize = 8;

    /// The body of [`super::blocks_in`]: blocks in windows of [`WINDOW`], all located
    /// first (their header loads independent of one another), then searched.
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
    pub(super) fn nearest_blocks(
        grid: &CandidateGrid,
        points: &[Vec3],
        frame: Frame,
        out: &mut [Nearest],
        pairs: &mut u64,
        mut each: Option<&mut [u32]>,
    ) -> usize {
        // The block's queries in the model frame.
        let queries = |range: std::ops::Range<usize>| {
            let [x, y, z] = by_axis(&points[range]);
            match frame {
                Frame::Model => [x, y, z],
                Frame::Camera { rt, t, scale } => mat_vec(
                    rt,
                    _mm512_sub_ps(x, splat(t.x)),
                    _mm512_sub_ps(y, splat(t.y)),
                    _mm512_sub_ps(z, splat(t.z)),
                )
                .map(|v| _mm512_mul_ps(v, splat(scale))),
            }
        };
        let blocks = points.len() / W16;
        let pad = grid.chunks.len() as u32 - 1;
        let mut heads = [[[0u32; 2]; W16]; WINDOW];
        for first_block in (0..blocks).step_by(WINDOW) {
            let window = (blocks - first_block).min(WINDOW);
            let block = |w: usize| (first_block + w) * W16..(first_block + w + 1) * W16;
            for (w, head) in heads[..window].iter_mut().enumerate() {
                *head = headers(grid, queries(block(w)), pad);
                // Each list's first chunk fetched while the rest of the window is located:
                // ICP 9% faster on set A on Zen 5 (a second chunk's fetch, and the same fetch in
                // the corrector's sixteen-lane point loop, measured slower there; the eight-lane
                // loop of `corrector::point_block8` takes it, measured on Zen 3).
                fetch_first_chunks(grid, head);
            }
            for (w, head) in heads[..window].iter().enumerate() {
                *pairs += head.iter().map(|h| h[1] as u64).sum::<u64>();
                if let Some(each) = each.as_deref_mut() {
                    for (e, h) in each[block(w)].iter_mut().zip(head) {
                        *e = h[1];
                    }
                }
                let found = scan(grid, head, queries(block(w)));
                let (mut d, mut item) = ([0f32; W16], [0u32; W16]);
                store(&mut d, found.distance_sq);
                store_u32(&mut item, found.item);
                for ((o, d), item) in out[block(w)].iter_mut().zip(d).zip(item) {
                    *o = Nearest {
                        distance_sq: d,
                        item,
                    };
                }
            }
        }
        blocks * W16
    }
}
