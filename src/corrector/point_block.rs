//! The corrector's point term over blocks of [`W`] = 4 queries (docs/ARCHITECTURE.md §5): the
//! same per-lane sums as the one-query-at-a-time loop of [`super::objective`], bit for bit,
//! with each block's arithmetic in glam's `Vec4` (one SSE register per component, four queries
//! per register): the move into the model frame, the cell, the residual and its outer product,
//! the sums. The search is the packed grid's four-query search
//! ([`CandidateGrid::nearest_four`]), so a block branches once per chunk step, not per
//! candidate. Two passes: every block is first located ([`locate`]: its cells' headers read,
//! all loads independent), then searched and summed ([`add_block`]).
//!
//! A block of points `i … i + 3` (`i` a multiple of 4) falls into the consecutive reduction
//! lanes `i mod LANES …`, so each lane receives its points in the scalar loop's order, and each
//! point's arithmetic is the scalar loop's, operation for operation (Rust neither contracts
//! `a * b + c` into an FMA nor reassociates): `q = Rᵀ(x − t)` as glam's `Mat3 * Vec3`
//! (`(c₀x + c₁y) + c₂z`), the cell as `CandidateGrid::cell_of`, the residual and outer product
//! as in `evaluate`. A lane that takes nothing keeps its sum (a select, never `+ 0.0`, which
//! would turn a `−0.0` into `+0.0`). Tested against the reference loop in
//! `objective::tests::the_blocked_point_loop_gives_the_reference_bits`.
//!
//! Only the truncated search of a packed grid goes through blocks (the robust corrector with
//! the model's corrector grid covering c̄: every default run); the non-robust and brute-force
//! searches keep the scalar loop. The GPU kernel has one invocation per point already and
//! searches the CSR lists; nothing here changes what it computes.

use glam::{Mat3, Vec3, Vec4};

use super::objective::{Partial, REDUCTION_LANES};
use crate::nn::CandidateGrid;

/// Queries per block: one SSE register of f32 (glam's `Vec4`; the crate's baseline is SSE2,
/// and `math::isa` compiles the descent for AVX2 where the CPU has it).
pub const W: usize = 4;

const _: () = assert!(REDUCTION_LANES.is_multiple_of(W));

/// The reduction lanes by component (struct of arrays), the blocks' target.
pub struct LaneSums {
    pub(super) point_sum: [f32; REDUCTION_LANES],
    pub(super) g_t: [[f32; REDUCTION_LANES]; 3],
    /// `g_r` column-major: entry `3·col + row`.
    pub(super) g_r: [[f32; REDUCTION_LANES]; 9],
    pub(super) inliers: [u32; REDUCTION_LANES],
}

impl LaneSums {
    pub fn zero() -> Box<Self> {
        Box::new(LaneSums {
            point_sum: [0.0; REDUCTION_LANES],
            g_t: [[0.0; REDUCTION_LANES]; 3],
            g_r: [[0.0; REDUCTION_LANES]; 9],
            inliers: [0; REDUCTION_LANES],
        })
    }

    /// Lane `l` as the scalar loop's partial sums.
    #[inline(always)]
    pub fn get(&self, l: usize) -> Partial {
        let g = |e: usize| self.g_r[e][l];
        Partial {
            point_sum: self.point_sum[l],
            g_t: Vec3::new(self.g_t[0][l], self.g_t[1][l], self.g_t[2][l]),
            g_r: Mat3::from_cols(
                Vec3::new(g(0), g(1), g(2)),
                Vec3::new(g(3), g(4), g(5)),
                Vec3::new(g(6), g(7), g(8)),
            ),
            inliers: self.inliers[l],
        }
    }

    /// Overwrites lane `l` with `p`.
    #[inline(always)]
    pub fn set(&mut self, l: usize, p: Partial) {
        self.point_sum[l] = p.point_sum;
        for k in 0..3 {
            self.g_t[k][l] = p.g_t[k];
            self.g_r[k][l] = p.g_r.x_axis[k];
            self.g_r[3 + k][l] = p.g_r.y_axis[k];
            self.g_r[6 + k][l] = p.g_r.z_axis[k];
        }
        self.inliers[l] = p.inliers;
    }

    /// The lanes as the scalar loop's array of partial sums (the tests compare them).
    #[cfg(test)]
    pub fn to_partials(&self) -> [Partial; REDUCTION_LANES] {
        std::array::from_fn(|l| self.get(l))
    }

    /// The lanes' total in `objective::tree_reduce`'s order, component by component where
    /// they lie (each component's tree is the one the array of partial sums would take, so
    /// the same bits, without building that array).
    pub fn reduce(&mut self) -> Partial {
        fn tree<T: Copy + std::ops::AddAssign>(a: &mut [T; REDUCTION_LANES]) {
            super::objective::tree_reduce(a, |p, o| *p += o);
        }
        tree(&mut self.point_sum);
        self.g_t.iter_mut().for_each(tree);
        self.g_r.iter_mut().for_each(tree);
        tree(&mut self.inliers);
        self.get(0)
    }
}

/// A block's queries in the model frame and their cells' entries of the grid's `cell_chunks`:
/// the first pass, which issues every block's header loads before any search waits on them.
#[derive(Clone, Copy)]
pub struct Located {
    q: [Vec4; 3],
    head: [[u32; 2]; W],
}

/// Moves the `W` points `x` (normalized, camera frame) into the model frame, `q = Rᵀ(x − t)`
/// with the current registration's `Rᵀ` and `t`, and reads their cells in `grid`.
#[inline(always)]
pub fn locate(x: &[Vec3; W], grid: &CandidateGrid, rt: Mat3, t: Vec3) -> Located {
    let dx = lanes(|l| x[l].x) - Vec4::splat(t.x);
    let dy = lanes(|l| x[l].y) - Vec4::splat(t.y);
    let dz = lanes(|l| x[l].z) - Vec4::splat(t.z);
    let [qx, qy, qz] = mat_vec(rt, dx, dy, dz);

    // The cell, as CandidateGrid::cell_of. `f as u32 < dims` is `f < dims` for f ≥ 0 (dims is
    // a small integer); NaN is inside and lands in slab 0 of its axis, as `as u32` puts it.
    let (o, cs, dims) = (grid.origin, grid.cell_size, grid.dims);
    let size = Vec4::splat(cs);
    let fx = (qx - Vec4::splat(o.x)) / size;
    let fy = (qy - Vec4::splat(o.y)) / size;
    let fz = (qz - Vec4::splat(o.z)) / size;
    let zero = Vec4::ZERO;
    let below = fx.cmplt(zero) | fy.cmplt(zero) | fz.cmplt(zero);
    let above = fx.cmpge(Vec4::splat(dims.x as f32))
        | fy.cmpge(Vec4::splat(dims.y as f32))
        | fz.cmpge(Vec4::splat(dims.z as f32));
    let outside = (below | above).bitmask();
    // No branch on which lanes are inside: outside lanes take the grid's empty cell.
    let head = std::array::from_fn(|l| {
        let (cx, cy, cz) = (fx[l] as u32, fy[l] as u32, fz[l] as u32);
        let c = cx.wrapping_add(
            dims.x
                .wrapping_mul(cy.wrapping_add(dims.y.wrapping_mul(cz))),
        );
        let out = 0u32.wrapping_sub((outside >> l) & 1);
        grid.cell_chunks[((c & !out) | (grid.outside() & out)) as usize]
    });
    Located {
        q: [qx, qy, qz],
        head,
    }
}

/// The vector of `f(0) … f(3)`.
#[inline(always)]
fn lanes(f: impl Fn(usize) -> f32) -> Vec4 {
    Vec4::new(f(0), f(1), f(2), f(3))
}

/// `m v` per lane, as glam's `Mat3 * Vec3`: `(c₀ vx + c₁ vy) + c₂ vz` per row.
#[inline(always)]
fn mat_vec(m: Mat3, vx: Vec4, vy: Vec4, vz: Vec4) -> [Vec4; 3] {
    let row =
        |a: f32, b: f32, c: f32| (Vec4::splat(a) * vx + Vec4::splat(b) * vy) + Vec4::splat(c) * vz;
    [
        row(m.x_axis.x, m.y_axis.x, m.z_axis.x),
        row(m.x_axis.y, m.y_axis.y, m.z_axis.y),
        row(m.x_axis.z, m.y_axis.z, m.z_axis.z),
    ]
}

/// Searches the located block `at` in `grid` and adds its point term to the lanes
/// `base … base + W − 1` of `sums`, with the robust truncation `c2 = c̄²` (the grid is exact
/// within c̄, which the caller checked) and the registration's rotation `r`. Returns the
/// distance evaluations made.
#[inline(always)]
pub fn add_block(
    sums: &mut LaneSums,
    base: usize,
    at: &Located,
    grid: &CandidateGrid,
    samples: &[Vec3],
    r: Mat3,
    c2: f32,
) -> u64 {
    let [qx, qy, qz] = at.q;
    let mut pairs = 0u64;
    let (best_d, found) = grid.nearest_four_in(at.head, qx, qy, qz, &mut pairs);
    // Outliers read sample 0 and add nothing.
    let best_j: [u32; W] = std::array::from_fn(|l| if best_d[l] < c2 { found[l] } else { 0 });

    // The point term: inliers add d and the gradient sums, outliers the truncation c̄².
    let d = Vec4::from_array(best_d);
    let inlier = d.cmplt(Vec4::splat(c2));
    let c: [Vec3; W] = std::array::from_fn(|l| samples[best_j[l] as usize]);
    let (cx, cy, cz) = (lanes(|l| c[l].x), lanes(|l| c[l].y), lanes(|l| c[l].z));
    let res = mat_vec(r, cx - qx, cy - qy, cz - qz);
    let get = |a: &[f32; REDUCTION_LANES]| Vec4::from_slice(&a[base..base + W]);
    let put = |a: &mut [f32; REDUCTION_LANES], v: Vec4| v.write_to_slice(&mut a[base..base + W]);
    let ps = get(&sums.point_sum);
    put(
        &mut sums.point_sum,
        ps + Vec4::select(inlier, d, Vec4::splat(c2)),
    );
    for (k, res_k) in res.iter().enumerate() {
        let g = get(&sums.g_t[k]);
        put(&mut sums.g_t[k], Vec4::select(inlier, g + *res_k, g));
    }
    // outer(res, c) = [res·c.x | res·c.y | res·c.z], column-major.
    for (col, c_col) in [cx, cy, cz].iter().enumerate() {
        for (row, res_row) in res.iter().enumerate() {
            let e = 3 * col + row;
            let g = get(&sums.g_r[e]);
            put(
                &mut sums.g_r[e],
                Vec4::select(inlier, g + *res_row * *c_col, g),
            );
        }
    }
    let m = inlier.bitmask();
    for l in 0..W {
        sums.inliers[base + l] += (m >> l) & 1;
    }
    pairs
}
