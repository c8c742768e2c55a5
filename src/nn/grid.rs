//! The model-frame candidate grid of docs/ARCHITECTURE.md §4: exact nearest neighbours within a truncation
//! radius `r`, with short candidate lists.
//!
//! A uniform grid covers the samples' bounds grown by `r`. For a cell `c`, `u(c)` is an upper
//! bound on the NN distance of any query inside it (the smallest `maxdist(p, box(c))` over the
//! samples near it), and the cell's list holds every sample with `dist(p, box(c)) ≤ min(r, u(c))`.
//! If a query's true nearest sample `p*` is within `r`, then `dist(p*, box) ≤ ‖q − p*‖ ≤ u(c)`,
//! so `p*` is in the list: the grid returns exactly what brute force returns. A query outside
//! the grid, or whose best candidate is farther than `r`, is farther than `r` from every sample,
//! which is all a truncated loss needs.
//!
//! Lists are built in sample order, so ties resolve to the lowest index, as in brute force.
//! They are then pruned ([`CandidateGrid::pruned`]): a sample goes from a cell's list when
//! another sample of the list is nearer to every point of the cell by a margin far above a
//! float distance's rounding, so no query's answer changes and the lists keep a quarter to a
//! half of their candidates.
//!
//! A grid may also hold a second copy of its lists packed for SIMD ([`CandidateGrid::packed`],
//! the corrector's grid and the fine certificate grid): each cell's candidates in chunks of [`CHUNK`] with their coordinates
//! side by side ([`Chunk`], one cache line), the last chunk padded with samples at infinity. A
//! query then loads its cell's chunks (one or two for most cells) and takes the minimum over
//! four distances at a time, where the one-candidate-at-a-time scan made a dependent load per
//! candidate through the index list; [`CandidateGrid::nearest_four`] searches four queries side
//! by side. Both give the same answer, bit for bit (`nearest_one_scalar` is the reference,
//! compared in the tests); the CSR lists stay the layout the GPU kernels search
//! (`shaders/shared/nn.wgsl`). The packed copy costs about four times the CSR lists' memory
//! (16 bytes per candidate instead of 4), so only the corrector's grid and the fine
//! certificate grid (ICP's pairing) have one; [`super::blocks`] searches it sixteen (AVX-512)
//! or eight (AVX2) queries at a time.

use glam::{Mat4, UVec3, Vec3, Vec4};

use super::Nearest;

/// Cells along the longest axis at most (64³ cells × 4 B = 1 MiB of offsets).
pub const MAX_CELLS_PER_AXIS: u32 = 64;
/// Above this mean list length (in samples) the grid is not worth it and brute force is used.
pub const MAX_MEAN_LIST_FRACTION: f32 = 0.125;

/// A candidate grid over one model's samples.
#[derive(Clone, Debug, PartialEq)]
pub struct CandidateGrid {
    pub origin: Vec3,
    pub cell_size: f32,
    pub dims: UVec3,
    /// The truncation radius the grid is exact within.
    pub radius: f32,
    /// CSR offsets into `candidates`, one per cell plus one, cells in x-fastest order.
    pub cell_start: Vec<u32>,
    pub candidates: Vec<u32>,
    /// Per cell: its first chunk in `chunks` and its list length (an empty list's first chunk
    /// is the padding chunk); one more entry past the last cell, [`Self::outside`], has an
    /// empty list. Empty without the packed copy.
    pub cell_chunks: Vec<[u32; 2]>,
    /// Every cell's list in packed chunks, then one chunk of padding only (see the module
    /// docs). Empty without the packed copy.
    pub chunks: Vec<Chunk>,
}

/// Candidates per [`Chunk`]: one SSE register of f32.
pub const CHUNK: usize = 4;

/// [`CHUNK`] candidates of one cell list: their coordinates by axis and their sample indices.
/// Lanes past the end of the list hold a sample at +∞ (distance +∞ from every finite query,
/// after every real candidate) with index `u32::MAX`.
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C, align(64))]
pub struct Chunk {
    pub x: Vec4,
    pub y: Vec4,
    pub z: Vec4,
    pub item: [u32; CHUNK],
}

impl Chunk {
    const PADDING: Chunk = Chunk {
        x: Vec4::INFINITY,
        y: Vec4::INFINITY,
        z: Vec4::INFINITY,
        item: [u32::MAX; CHUNK],
    };
}

/// The cells (first and last, inclusive) of the grid at `origin` with `cell_size` and `dims`
/// that lie within `reach` of `p` along every axis.
fn cell_range(origin: Vec3, cell_size: f32, dims: UVec3, p: Vec3, reach: f32) -> (UVec3, UVec3) {
    let a = ((p - Vec3::splat(reach) - origin) / cell_size)
        .floor()
        .max(Vec3::ZERO)
        .as_uvec3();
    let b = ((p + Vec3::splat(reach) - origin) / cell_size)
        .floor()
        .as_uvec3()
        .min(dims - UVec3::ONE);
    (a, b)
}

/// The per-axis terms of a box distance for the cells `range.0 ..= range.1` around `p`:
/// `terms[k][i]` is `term(p[k], lo, hi)` for the cell slab `range.0[k] + i` of axis `k`.
fn axis_terms(
    terms: &mut [Vec<f32>; 3],
    p: Vec3,
    range: (UVec3, UVec3),
    axis_box: impl Fn(usize, u32) -> (f32, f32),
    term: impl Fn(f32, f32, f32) -> f32,
) {
    for (k, t) in terms.iter_mut().enumerate() {
        t.clear();
        t.extend((range.0[k]..=range.1[k]).map(|i| {
            let (lo, hi) = axis_box(k, i);
            term(p[k], lo, hi)
        }));
    }
}

/// The scans' rule `d < best || (d == best && j < best.item)` as one integer minimum: a
/// squared distance is never negative, so its bits order as the float does (a NaN's bits order
/// above +inf's and a NaN never wins, as with `<`), and the index in the low half breaks ties
/// toward the lower index. The minimum of these keys is one branch-free chain per candidate
/// where the compare-and-branch mispredicted (ICP end to end 1.5× on the AMD EPYC).
#[inline(always)]
const fn order_key(distance_sq: f32, item: u32) -> u64 {
    ((distance_sq.to_bits() as u64) << 32) | item as u64
}

/// The [`order_key`] of [`Nearest::NONE`], where every scan starts.
const NONE_KEY: u64 = order_key(Nearest::NONE.distance_sq, Nearest::NONE.item);

/// The [`Nearest`] of an [`order_key`].
#[inline(always)]
fn from_order_key(key: u64) -> Nearest {
    Nearest {
        distance_sq: f32::from_bits((key >> 32) as u32),
        item: key as u32,
    }
}

impl CandidateGrid {
    /// Builds the grid for `samples` and radius `r`, or `None` when the candidate lists would be
    /// too long to beat brute force (then callers use brute force). The lists are those of
    /// [`Self::build_unpruned`] less every candidate another one of the same list is nearer to
    /// than it everywhere in the cell ([`Self::pruned`]): the same nearest sample for every query.
    pub fn build(samples: &[Vec3], radius: f32) -> Option<Self> {
        Self::build_unpruned(samples, radius).map(|g| g.pruned(samples))
    }

    /// The lists without [`Self::pruned`]: each cell's samples within `min(u(c), r)` of the cell
    /// (`u(c)`: the least farthest distance from the cell to a sample).
    pub fn build_unpruned(samples: &[Vec3], radius: f32) -> Option<Self> {
        if samples.is_empty() || radius.is_nan() || radius <= 0.0 {
            return None;
        }
        let (lo, hi) = samples.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(a, b), p| (a.min(*p), b.max(*p)),
        );
        let origin = lo - Vec3::splat(radius);
        let extent = hi + Vec3::splat(radius) - origin;
        let cell_size = (extent.max_element() / MAX_CELLS_PER_AXIS as f32).max(radius / 8.0);
        let dims = (extent / cell_size).ceil().as_uvec3().max(UVec3::ONE);
        let n_cells = (dims.x * dims.y * dims.z) as usize;
        // Slack for queries that rounding puts a hair outside their cell.
        let slack = 1e-4 * cell_size;
        let cell_range = |p: Vec3, reach: f32| cell_range(origin, cell_size, dims, p, reach);
        let index = |c: UVec3| (c.x + dims.x * (c.y + dims.y * c.z)) as usize;

        // The cell boxes along axis `k`: the same bits as `origin + c.as_vec3() * cell_size`.
        let axis_box = |k: usize, i: u32| {
            let lo = origin[k] + i as f32 * cell_size;
            (lo, lo + cell_size)
        };
        // Both distances below are sums of one term per axis (`(tx + ty) + tz`, the order of
        // `length_squared`), so each sample computes its terms once per axis and a cell costs
        // two additions: the same bits as the whole-vector box distances per cell
        // (`reference_lists` in the tests builds the lists cell by cell that way and must
        // agree).
        let mut terms: [Vec<f32>; 3] = Default::default();
        let max_term = |p: f32, lo: f32, hi: f32| {
            let (s, t) = ((p - lo).abs(), (p - hi).abs());
            let m = if s > t { s } else { t };
            m * m
        };
        let dist_term = |p: f32, lo: f32, hi: f32| {
            let (s, t) = (lo - p, p - hi);
            let m = if s > t { s } else { t };
            let m = if m > 0.0 { m } else { 0.0 };
            m * m
        };

        // Pass 1: u(c). Only samples within r + diagonal of a cell can give the minimum for a
        // cell whose list is non-empty.
        let diag = cell_size * 3f32.sqrt();
        let mut upper = vec![f32::INFINITY; n_cells];
        for p in samples {
            let (a, b) = cell_range(*p, radius + diag);
            if a.cmpgt(b).any() {
                continue;
            }
            axis_terms(&mut terms, *p, (a, b), axis_box, max_term);
            let [tx, ty, tz] = &terms;
            for (z, &tz) in (a.z..=b.z).zip(tz.iter()) {
                for (y, &ty) in (a.y..=b.y).zip(ty.iter()) {
                    let row = index(UVec3::new(a.x, y, z));
                    for (u, &tx) in upper[row..row + tx.len()].iter_mut().zip(tx) {
                        *u = u.min(tx + ty + tz);
                    }
                }
            }
        }
        // Pass 2: the lists, in sample order, counted first and then filled in place (CSR).
        let limits: Vec<f32> = upper
            .iter()
            .map(|u| (u.sqrt().min(radius) + slack).powi(2))
            .collect();
        let mut cell_start = vec![0u32; n_cells + 1];
        let mut candidates = Vec::new();
        for fill in [false, true] {
            let mut next = cell_start.clone();
            for (j, p) in samples.iter().enumerate() {
                let (a, b) = cell_range(*p, radius + slack);
                if a.cmpgt(b).any() {
                    continue;
                }
                axis_terms(&mut terms, *p, (a, b), axis_box, dist_term);
                let [tx, ty, tz] = &terms;
                for (z, &tz) in (a.z..=b.z).zip(tz.iter()) {
                    for (y, &ty) in (a.y..=b.y).zip(ty.iter()) {
                        let row = index(UVec3::new(a.x, y, z));
                        for (x, &tx) in tx.iter().enumerate() {
                            let c = row + x;
                            if tx + ty + tz <= limits[c] {
                                if fill {
                                    candidates[next[c] as usize] = j as u32;
                                }
                                next[c] += 1;
                            }
                        }
                    }
                }
            }
            if !fill {
                // Counts to offsets.
                let mut total = 0u32;
                for (k, n) in next.iter().take(n_cells).enumerate() {
                    cell_start[k] = total;
                    total += n;
                }
                cell_start[n_cells] = total;
                candidates = vec![0u32; total as usize];
            }
        }
        let list = |c: usize| &candidates[cell_start[c] as usize..cell_start[c + 1] as usize];
        let non_empty = (0..n_cells).filter(|&c| !list(c).is_empty()).count().max(1);
        let total = candidates.len();
        if total as f32 / non_empty as f32 > MAX_MEAN_LIST_FRACTION * samples.len() as f32
            && samples.len() > 64
        {
            return None;
        }
        Some(CandidateGrid {
            origin,
            cell_size,
            dims,
            radius,
            cell_start,
            candidates,
            cell_chunks: Vec::new(),
            chunks: Vec::new(),
        })
    }

    /// The grid without the candidates that can never be a query's nearest: in each cell's
    /// list, a sample `s` goes when another sample `s'` of the list is nearer than `s` to every
    /// point of the cell, by a margin, squared, of 1e-6 of the grid's extent squared (far above
    /// the rounding of a float distance, so that no query's computed nearest, tie rule
    /// included, can change). Nearer everywhere is a half-space test: `|p − s|² − |p − s'|²` is
    /// linear in `p`, least at one corner of the cell (grown by the same slack as the lists).
    /// The dominance is transitive, so every query's nearest sample, which nothing dominates,
    /// stays. The lists shrink to a quarter to a half on the bundled models.
    pub fn pruned(mut self, samples: &[Vec3]) -> Self {
        let extent = (self.dims.as_vec3() * self.cell_size).max_element() as f64;
        let margin = 1e-6 * extent * extent;
        let slack = 1e-4 * self.cell_size as f64;
        let (cs, dims) = (self.cell_size as f64, self.dims);
        let origin = self.origin.as_dvec3();
        let mut cell_start = Vec::with_capacity(self.cell_start.len());
        let mut kept = Vec::with_capacity(self.candidates.len());
        let mut left: Vec<(u32, glam::DVec3)> = Vec::new();
        for (cell, w) in self.cell_start.windows(2).enumerate() {
            cell_start.push(kept.len() as u32);
            let list = &self.candidates[w[0] as usize..w[1] as usize];
            let c = glam::UVec3::new(
                cell as u32 % dims.x,
                (cell as u32 / dims.x) % dims.y,
                cell as u32 / (dims.x * dims.y),
            );
            let lo = origin + c.as_dvec3() * cs - glam::DVec3::splat(slack);
            let hi = lo + glam::DVec3::splat(cs + 2.0 * slack);
            // `t` nearer than `s` to every point of the cell, by the margin.
            let dominates = |t: glam::DVec3, s: glam::DVec3| {
                let w = s - t;
                // The corner farthest along w, where |p − s|² − |p − t|² is least.
                let p = glam::DVec3::select(w.cmpgt(glam::DVec3::ZERO), hi, lo);
                s.length_squared() - t.length_squared() - 2.0 * p.dot(w) > margin
            };
            // First against the candidate whose farthest point of the cell is nearest (it
            // dominates most; the first of equals), then the rest among those it leaves: a
            // dominated candidate is dominated by one that nothing dominates (follow the
            // chain; the margins add up), and that one is left by the first pass.
            let farthest = |q: glam::DVec3| (q - lo).abs().max((q - hi).abs()).length_squared();
            left.clear();
            left.extend(list.iter().map(|&j| (j, samples[j as usize].as_dvec3())));
            let mut best: Option<(f64, u32, glam::DVec3)> = None;
            for &(j, q) in &left {
                let f = farthest(q);
                if best.is_none_or(|(b, _, _)| f.total_cmp(&b).is_lt()) {
                    best = Some((f, j, q));
                }
            }
            let Some((_, best, tb)) = best else {
                continue;
            };
            left.retain(|&(j, q)| j == best || !dominates(tb, q));
            for &(j, sj) in &left {
                if !left.iter().any(|&(k, t)| k != j && dominates(t, sj)) {
                    kept.push(j);
                }
            }
        }
        cell_start.push(kept.len() as u32);
        kept.shrink_to_fit();
        self.cell_start = cell_start;
        self.candidates = kept;
        self
    }

    /// The grid with the packed copy of its lists over `samples` (the samples it was built
    /// over), which [`Self::nearest_one`] and [`Self::nearest_four`] then search.
    pub fn packed(mut self, samples: &[Vec3]) -> Self {
        let mut cells = Vec::with_capacity(self.cell_start.len());
        let mut chunks = Vec::with_capacity(self.candidates.len().div_ceil(CHUNK) + 1);
        for w in self.cell_start.windows(2) {
            let list = &self.candidates[w[0] as usize..w[1] as usize];
            cells.push([chunks.len() as u32, list.len() as u32]);
            for part in list.chunks(CHUNK) {
                let mut c = Chunk::PADDING;
                for (lane, &j) in part.iter().enumerate() {
                    let p = samples[j as usize];
                    (c.x[lane], c.y[lane], c.z[lane]) = (p.x, p.y, p.z);
                    c.item[lane] = j;
                }
                chunks.push(c);
            }
        }
        // Padding only, for lanes past their list and queries outside the grid (the extra
        // cell, with an empty list). Every empty list starts there too, so that a scan may
        // read a list's first chunk, or its last one again, without a branch on its length.
        chunks.push(Chunk::PADDING);
        let pad = chunks.len() as u32 - 1;
        for cell in cells.iter_mut().filter(|c| c[1] == 0) {
            cell[0] = pad;
        }
        cells.push([pad, 0]);
        self.cell_chunks = cells;
        self.chunks = chunks;
        self
    }

    /// Whether the grid holds the packed copy of its lists ([`Self::packed`]).
    #[inline(always)]
    pub fn is_packed(&self) -> bool {
        !self.chunks.is_empty()
    }

    /// The cell holding `q`, or `None` outside the grid.
    #[inline(always)]
    pub fn cell_of(&self, q: Vec3) -> Option<usize> {
        // Truncation, not `floor`: the same cell wherever the coordinate is ≥ 0 (below 0 is
        // outside either way, and NaN lands in cell 0 either way), without a libm call per
        // axis on targets whose SIMD has no rounding instruction (SSE2). `nn.wgsl` floors.
        let f = (q - self.origin) / self.cell_size;
        if f.cmplt(Vec3::ZERO).any() {
            return None;
        }
        let c = f.as_uvec3();
        if c.cmpge(self.dims).any() {
            return None;
        }
        Some((c.x + self.dims.x * (c.y + self.dims.y * c.z)) as usize)
    }

    /// The candidate list of the cell holding `q` (empty outside the grid).
    #[inline(always)]
    pub fn candidates_of(&self, q: Vec3) -> &[u32] {
        match self.cell_of(q) {
            Some(c) => {
                &self.candidates[self.cell_start[c] as usize..self.cell_start[c + 1] as usize]
            }
            None => &[],
        }
    }

    /// The nearest sample to `q`, exact whenever it lies within `self.radius`. With the packed
    /// copy, its chunks four distances at a time; `samples` (the samples the grid was built
    /// over) are then unread. The same answer and count as [`Self::nearest_one_scalar`]:
    /// within a chunk the minimum distance and, among equal ones, the first lane (the lowest
    /// index, lists being in sample order); across chunks the scan's rule
    /// `d < best || (d == best && j < best.item)`.
    #[inline(always)]
    pub fn nearest_one(&self, samples: &[Vec3], q: Vec3, pairs: &mut u64) -> Nearest {
        if !self.is_packed() {
            return self.nearest_one_scalar(samples, q, pairs);
        }
        match self.cell_of(q) {
            Some(c) => self.nearest_in_cell(c, q, pairs),
            None => Nearest::NONE,
        }
    }

    /// [`Self::nearest_one`] in the packed chunks for a query `q` inside cell `c` (as
    /// [`Self::cell_of`] finds it).
    #[inline(always)]
    fn nearest_in_cell(&self, c: usize, q: Vec3, pairs: &mut u64) -> Nearest {
        let mut best = NONE_KEY;
        let [first, len] = self.cell_chunks[c];
        *pairs += len as u64;
        let (qx, qy, qz) = (Vec4::splat(q.x), Vec4::splat(q.y), Vec4::splat(q.z));
        let n = (len as usize).div_ceil(CHUNK);
        for chunk in &self.chunks[first as usize..first as usize + n] {
            // (s − q)·(s − q) per lane in Vec3::distance_squared's order: (x² + y²) + z².
            let (ex, ey, ez) = (chunk.x - qx, chunk.y - qy, chunk.z - qz);
            let d = (ex * ex + ey * ey) + ez * ez;
            let m = d.min_element();
            // NaN everywhere (a NaN query) matches no lane and changes nothing, as in the scan.
            let lane = d.cmpeq(Vec4::splat(m)).bitmask().trailing_zeros() as usize;
            if lane < CHUNK {
                best = best.min(order_key(m, chunk.item[lane]));
            }
        }
        from_order_key(best)
    }

    /// The cell index [`Self::nearest_four`] takes for a query outside the grid (an empty list;
    /// packed grids only).
    #[inline(always)]
    pub fn outside(&self) -> u32 {
        self.cell_chunks.len() as u32 - 1
    }

    /// [`Self::nearest_one`] for four queries at once, in a packed grid ([`Self::packed`]):
    /// query `l` at `(qx[l], qy[l], qz[l])` in cell `cells[l]` ([`Self::outside`] for none).
    /// Returns each query's squared distance and sample index, the same as four calls of
    /// [`Self::nearest_one`] (and the same count), with the loads of the four queries side by side and no branch but the one per
    /// step: step `k` reads chunk `k` of each cell (the padding chunk past a cell's last),
    /// computes the 4 × 4 distances, and transposes them so that one vector minimum gives each
    /// query's nearest of its four.
    #[inline(always)]
    pub fn nearest_four(
        &self,
        cells: [u32; 4],
        qx: Vec4,
        qy: Vec4,
        qz: Vec4,
        pairs: &mut u64,
    ) -> ([f32; 4], [u32; 4]) {
        let head: [[u32; 2]; 4] = std::array::from_fn(|l| self.cell_chunks[cells[l] as usize]);
        self.nearest_four_in(head, qx, qy, qz, pairs)
    }

    /// [`Self::nearest_four`] given the cells' entries of `cell_chunks` (`head`), for callers
    /// that read them ahead of the search.
    #[inline(always)]
    pub fn nearest_four_in(
        &self,
        head: [[u32; 2]; 4],
        qx: Vec4,
        qy: Vec4,
        qz: Vec4,
        pairs: &mut u64,
    ) -> ([f32; 4], [u32; 4]) {
        let pad = self.chunks.len() - 1;
        let n: [usize; 4] = std::array::from_fn(|l| (head[l][1] as usize).div_ceil(CHUNK));
        *pairs += head.iter().map(|h| h[1] as u64).sum::<u64>();
        let steps = n.iter().copied().max().unwrap_or(0);
        // The best so far per query: its distance and its position in the cell's list (+∞:
        // none). Lists are in sample order, so the scan's tie rule `j < best.item` is
        // `position < best position`; a padding step's lanes have no position (+∞) and a
        // sentinel's distance is +∞, after every real candidate's.
        let mut best_d = Vec4::INFINITY;
        let mut best_pos = Vec4::INFINITY;
        for k in 0..steps {
            // d[l] lane p: query l to candidate p, in Vec3::distance_squared's order.
            let d: [Vec4; 4] = std::array::from_fn(|l| {
                let ch = &self.chunks[if k < n[l] {
                    head[l][0] as usize + k
                } else {
                    pad
                }];
                let ex = ch.x - Vec4::splat(qx[l]);
                let ey = ch.y - Vec4::splat(qy[l]);
                let ez = ch.z - Vec4::splat(qz[l]);
                (ex * ex + ey * ey) + ez * ez
            });
            // Column p lane l: query l to candidate p.
            let t = Mat4::from_cols(d[0], d[1], d[2], d[3]).transpose();
            let cols = [t.x_axis, t.y_axis, t.z_axis, t.w_axis];
            let m = (cols[0].min(cols[1])).min(cols[2].min(cols[3]));
            // The first candidate at the minimum (+∞: none, a NaN query or a padding step).
            let mut pos = Vec4::INFINITY;
            for p in (0..CHUNK).rev() {
                pos = Vec4::select(cols[p].cmpeq(m), Vec4::splat((k * CHUNK + p) as f32), pos);
            }
            let real = Vec4::from_array(std::array::from_fn(|l| {
                if k < n[l] {
                    0.0
                } else {
                    f32::INFINITY
                }
            }));
            let pos = pos + real;
            let better = m.cmplt(best_d) | (m.cmpeq(best_d) & pos.cmplt(best_pos));
            best_d = Vec4::select(better, m, best_d);
            best_pos = Vec4::select(better, pos, best_pos);
        }
        let best_j = std::array::from_fn(|l| {
            let p = best_pos[l];
            if p.is_finite() {
                let p = p as usize;
                self.chunks[head[l][0] as usize + p / CHUNK].item[p % CHUNK]
            } else {
                u32::MAX
            }
        });
        (best_d.to_array(), best_j)
    }

    /// [`Self::nearest_one`] one candidate at a time through the CSR lists: the reference.
    #[inline(always)]
    pub fn nearest_one_scalar(&self, samples: &[Vec3], q: Vec3, pairs: &mut u64) -> Nearest {
        let list = self.candidates_of(q);
        let best = list.iter().fold(NONE_KEY, |best, &j| {
            best.min(order_key(samples[j as usize].distance_squared(q), j))
        });
        *pairs += list.len() as u64;
        from_order_key(best)
    }

    /// Bytes the grid occupies (offsets + candidates, and their packed copy if any).
    pub fn size_bytes(&self) -> usize {
        4 * (self.cell_start.len() + self.candidates.len())
            + 8 * self.cell_chunks.len()
            + std::mem::size_of::<Chunk>() * self.chunks.len()
    }

    /// Length of the longest candidate list.
    pub fn max_list_len(&self) -> usize {
        self.cell_start
            .windows(2)
            .map(|w| (w[1] - w[0]) as usize)
            .max()
            .unwrap_or(0)
    }

    /// Mean list length over cells that have candidates.
    pub fn mean_list_len(&self) -> f32 {
        let non_empty = self
            .cell_start
            .windows(2)
            .filter(|w| w[1] > w[0])
            .count()
            .max(1);
        self.candidates.len() as f32 / non_empty as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;
    use crate::nn::nearest_one_brute;

    /// The integer minimum of [`order_key`] picks what the compare-and-branch rule
    /// `d < best || (d == best && j < best.item)` picks, on lists full of ties, zeros, +inf and
    /// NaNs of both signs, in any order of indices (the lists are in sample order, but the rule
    /// must not depend on it).
    #[test]
    fn order_keys_pick_what_the_scan_rule_picks() {
        let mut rng = Rng::new(3);
        let values = [
            0.0,
            0.25,
            0.25,
            1.0,
            f32::INFINITY,
            f32::NAN,
            -f32::NAN,
            1e-30,
        ];
        for _ in 0..2000 {
            let len = rng.below(9);
            let list: Vec<(f32, u32)> = (0..len)
                .map(|_| (values[rng.below(values.len())], rng.below(6) as u32))
                .collect();
            let mut rule = Nearest::NONE;
            for &(d, j) in &list {
                if d < rule.distance_sq || (d == rule.distance_sq && j < rule.item) {
                    rule = Nearest {
                        distance_sq: d,
                        item: j,
                    };
                }
            }
            let key = list
                .iter()
                .fold(NONE_KEY, |best, &(d, j)| best.min(order_key(d, j)));
            let got = from_order_key(key);
            assert_eq!(
                (got.distance_sq.to_bits(), got.item),
                (rule.distance_sq.to_bits(), rule.item),
                "{list:?}"
            );
        }
    }

    fn box_dist_sq(p: Vec3, lo: Vec3, hi: Vec3) -> f32 {
        (lo - p).max(p - hi).max(Vec3::ZERO).length_squared()
    }

    fn box_maxdist_sq(p: Vec3, lo: Vec3, hi: Vec3) -> f32 {
        (p - lo).abs().max((p - hi).abs()).length_squared()
    }

    /// The lists of `g`'s cells built cell by cell with whole-vector box distances (the
    /// construction before the per-axis terms): `(cell_start, candidates)`.
    fn reference_lists(samples: &[Vec3], g: &CandidateGrid) -> (Vec<u32>, Vec<u32>) {
        let (origin, cell_size, dims, radius) = (g.origin, g.cell_size, g.dims, g.radius);
        let n_cells = (dims.x * dims.y * dims.z) as usize;
        let slack = 1e-4 * cell_size;
        let cell_box = |c: UVec3| {
            let lo = origin + c.as_vec3() * cell_size;
            (lo, lo + Vec3::splat(cell_size))
        };
        let cell_range = |p: Vec3, reach: f32| cell_range(origin, cell_size, dims, p, reach);
        let index = |c: UVec3| (c.x + dims.x * (c.y + dims.y * c.z)) as usize;
        let diag = cell_size * 3f32.sqrt();
        let mut upper = vec![f32::INFINITY; n_cells];
        for p in samples {
            let (a, b) = cell_range(*p, radius + diag);
            for z in a.z..=b.z {
                for y in a.y..=b.y {
                    for x in a.x..=b.x {
                        let c = UVec3::new(x, y, z);
                        let (blo, bhi) = cell_box(c);
                        let u = &mut upper[index(c)];
                        *u = u.min(box_maxdist_sq(*p, blo, bhi));
                    }
                }
            }
        }
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); n_cells];
        for (j, p) in samples.iter().enumerate() {
            let (a, b) = cell_range(*p, radius + slack);
            for z in a.z..=b.z {
                for y in a.y..=b.y {
                    for x in a.x..=b.x {
                        let c = UVec3::new(x, y, z);
                        let (blo, bhi) = cell_box(c);
                        let limit = (upper[index(c)].sqrt().min(radius) + slack).powi(2);
                        if box_dist_sq(*p, blo, bhi) <= limit {
                            lists[index(c)].push(j as u32);
                        }
                    }
                }
            }
        }
        let mut cell_start = vec![0];
        let mut candidates = Vec::new();
        for l in &lists {
            candidates.extend_from_slice(l);
            cell_start.push(candidates.len() as u32);
        }
        (cell_start, candidates)
    }

    /// The per-axis construction gives the cell-by-cell construction's lists exactly, on the
    /// bundled meshes' samples at the corrector's and the certificate's sizes and on random
    /// shells, clumps and a flat sheet (cells on the grid's faces, samples on cell faces).
    #[test]
    fn per_axis_build_equals_the_cell_by_cell_build() {
        let library = crate::model::load_models_dir(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models"),
            &Default::default(),
        )
        .expect("bundled models");
        let mut sets: Vec<(Vec<Vec3>, f32)> = Vec::new();
        for m in &library.models {
            sets.push((m.samples_normalized.clone(), 0.1));
            sets.push((m.certificate_samples_normalized.clone(), 0.1));
            sets.push((m.samples_normalized.clone(), 0.037));
        }
        let mut rng = Rng::new(4);
        sets.push(((0..700).map(|_| rng.unit_vector() * 0.5).collect(), 0.08));
        sets.push((
            (0..500)
                .map(|_| Vec3::new(0.2, 0.1, 0.0) + rng.in_cube(0.02))
                .collect(),
            0.05,
        ));
        // A flat sheet on a grid of exact cell-face coordinates.
        sets.push((
            (0..400)
                .map(|k| Vec3::new((k % 20) as f32 * 0.05, (k / 20) as f32 * 0.05, 0.0))
                .collect(),
            0.1,
        ));
        for (k, (samples, r)) in sets.iter().enumerate() {
            let g = CandidateGrid::build_unpruned(samples, *r).expect("grid");
            let (cell_start, candidates) = reference_lists(samples, &g);
            assert_eq!(g.cell_start, cell_start, "set {k}");
            assert_eq!(g.candidates, candidates, "set {k}");
        }
    }

    /// `cell_of` truncates instead of flooring: the same cell as the floor-based definition
    /// (and as `nn.wgsl`'s) for points inside, on and just outside every face, at -0, NaN and
    /// far away.
    #[test]
    fn cell_of_equals_the_floor_definition() {
        let mut rng = Rng::new(9);
        let samples: Vec<Vec3> = (0..200).map(|_| rng.in_cube(0.5)).collect();
        let g = CandidateGrid::build(&samples, 0.1).unwrap();
        let floor_cell = |q: Vec3| {
            let f = ((q - g.origin) / g.cell_size).floor();
            if f.cmplt(Vec3::ZERO).any() || f.cmpge(g.dims.as_vec3()).any() {
                return None;
            }
            let c = f.as_uvec3();
            Some((c.x + g.dims.x * (c.y + g.dims.y * c.z)) as usize)
        };
        let hi = g.origin + g.dims.as_vec3() * g.cell_size;
        let mut qs: Vec<Vec3> = (0..5000).map(|_| rng.in_cube(1.0)).collect();
        for t in [0.0, 1e-7, -1e-7, 0.5, 1.0 - 1e-7, 1.0, 1.0 + 1e-6] {
            let p = g.origin + (hi - g.origin) * t;
            qs.extend([
                p,
                Vec3::new(p.x, 0.0, 0.0),
                Vec3::new(0.0, p.y, 0.0),
                Vec3::new(0.0, 0.0, p.z),
            ]);
        }
        qs.extend([
            g.origin,
            Vec3::new(g.origin.x, -0.0, -0.0),
            Vec3::splat(f32::NAN),
            Vec3::new(f32::NAN, 0.0, 0.0),
            Vec3::splat(1e30),
            Vec3::splat(-1e30),
            Vec3::new(f32::INFINITY, 0.0, 0.0),
        ]);
        for q in qs {
            assert_eq!(g.cell_of(q), floor_cell(q), "{q}");
        }
    }

    /// Queries that stress the packed search: random ones in and around the samples' bounds,
    /// queries exactly on samples (distance 0), on cell boundaries, far outside, NaN and
    /// infinite.
    fn hard_queries(rng: &mut Rng, samples: &[Vec3], g: &CandidateGrid) -> Vec<Vec3> {
        let mut qs: Vec<Vec3> = (0..4000).map(|_| rng.in_cube(0.8)).collect();
        qs.extend(samples.iter().step_by(7).copied());
        qs.extend((0..200).map(|i| g.origin + Vec3::splat(g.cell_size * (i % 40) as f32)));
        qs.extend([
            Vec3::splat(f32::NAN),
            Vec3::new(f32::NAN, 0.0, 0.0),
            Vec3::new(0.0, 0.0, f32::NAN),
            Vec3::splat(f32::INFINITY),
            Vec3::splat(f32::NEG_INFINITY),
            Vec3::new(1e30, 0.0, 0.0),
            Vec3::splat(100.0),
            g.origin,
            g.origin - Vec3::splat(1e-7),
        ]);
        qs
    }

    /// Pruning drops only candidates that can never be the answer: every query gets the same
    /// nearest sample (distance bits and index, ties included) from the pruned lists as from the
    /// full ones, on the bundled models' samples at the grids' radii and on a shell with
    /// repeated samples, a dense clump and a flat sheet on cell faces; and the bundled models'
    /// lists lose at least a third of their candidates.
    #[test]
    fn pruning_keeps_every_answer_of_the_full_lists() {
        let library = crate::model::load_models_dir(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models"),
            &Default::default(),
        )
        .expect("bundled models");
        let mut rng = Rng::new(31);
        let mut sets: Vec<(Vec<Vec3>, f32, bool)> = Vec::new();
        for m in &library.models {
            sets.push((m.samples_normalized.clone(), 0.1, true));
            sets.push((m.certificate_samples_normalized.clone(), 0.05, true));
        }
        let mut shell: Vec<Vec3> = (0..600).map(|_| rng.unit_vector() * 0.5).collect();
        shell.extend_from_within(0..50);
        shell.extend((0..300).map(|_| Vec3::new(0.5, 0.0, 0.0) + rng.in_cube(0.02)));
        sets.push((shell, 0.1, false));
        sets.push((
            (0..400)
                .map(|k| Vec3::new((k % 20) as f32 * 0.05, (k / 20) as f32 * 0.05, 0.0))
                .collect(),
            0.1,
            false,
        ));
        for (k, (samples, r, bundled)) in sets.iter().enumerate() {
            let full = CandidateGrid::build_unpruned(samples, *r).expect("grid");
            let pruned = CandidateGrid::build(samples, *r).expect("grid");
            assert_eq!(pruned.cell_start.len(), full.cell_start.len());
            let mut queries = hard_queries(&mut rng, samples, &full);
            queries.extend(samples.iter().step_by(3).map(|p| *p + rng.in_cube(*r)));
            let bits = |n: Nearest| (n.distance_sq.to_bits(), n.item);
            for q in &queries {
                let (a, b) = (
                    pruned.nearest_one_scalar(samples, *q, &mut 0),
                    full.nearest_one_scalar(samples, *q, &mut 0),
                );
                assert_eq!(bits(a), bits(b), "set {k}, q {q}");
            }
            if *bundled {
                assert!(
                    3 * pruned.candidates.len() < 2 * full.candidates.len(),
                    "set {k}: {} of {} candidates kept",
                    pruned.candidates.len(),
                    full.candidates.len()
                );
            }
        }
    }

    #[test]
    fn packed_chunks_answer_as_the_lists_do() {
        let mut rng = Rng::new(17);
        // A shell with repeated samples (ties at equal distance) and a dense clump (long lists).
        let mut samples: Vec<Vec3> = (0..600).map(|_| rng.unit_vector() * 0.5).collect();
        samples.extend_from_within(0..50);
        samples.extend((0..300).map(|_| Vec3::new(0.5, 0.0, 0.0) + rng.in_cube(0.02)));
        for r in [0.03, 0.1, 0.3] {
            let g = CandidateGrid::build(&samples, r)
                .expect("grid")
                .packed(&samples);
            assert!(g.max_list_len() > CHUNK, "some lists span several chunks");
            let queries = hard_queries(&mut rng, &samples, &g);
            let (mut pa, mut pb) = (0u64, 0u64);
            let bits = |n: Nearest| (n.distance_sq.to_bits(), n.item);
            for q in &queries {
                let (a, b) = (
                    g.nearest_one(&samples, *q, &mut pa),
                    g.nearest_one_scalar(&samples, *q, &mut pb),
                );
                assert_eq!(bits(a), bits(b), "r {r}, q {q}");
                assert_eq!(pa, pb, "r {r}, q {q}: distance evaluations");
            }
            // Four at a time, in every mix of inside and outside.
            for four in queries.chunks_exact(4) {
                let cells =
                    std::array::from_fn(|l| g.cell_of(four[l]).map_or(g.outside(), |c| c as u32));
                let lane = |k: usize| Vec4::from_array(std::array::from_fn(|l| four[l][k]));
                let (mut p4, mut p1) = (0u64, 0u64);
                let (d, j) = g.nearest_four(cells, lane(0), lane(1), lane(2), &mut p4);
                for l in 0..4 {
                    let one = g.nearest_one(&samples, four[l], &mut p1);
                    assert_eq!((d[l].to_bits(), j[l]), bits(one), "r {r}, q {}", four[l]);
                }
                assert_eq!(p4, p1);
            }
        }
    }

    #[test]
    fn no_grid_without_samples_or_without_a_positive_radius() {
        let samples = [Vec3::ZERO, Vec3::ONE];
        assert!(CandidateGrid::build(&samples, 0.5).is_some());
        assert!(CandidateGrid::build(&[], 0.5).is_none());
        for r in [0.0, -0.5, f32::NAN] {
            assert!(CandidateGrid::build(&samples, r).is_none(), "radius {r}");
        }
    }

    #[test]
    fn equals_brute_force_within_the_radius() {
        let mut rng = Rng::new(5);
        // A thin shell: the hard case, queries inside and outside the surface.
        let samples: Vec<Vec3> = (0..800).map(|_| rng.unit_vector() * 0.5).collect();
        let r = 0.1;
        let grid = CandidateGrid::build(&samples, r).expect("grid");
        let (mut pg, mut pb) = (0, 0);
        let mut within = 0;
        for _ in 0..20_000 {
            let q = rng.in_cube(0.9);
            let g = grid.nearest_one(&samples, q, &mut pg);
            let b = nearest_one_brute(&samples, q, &mut pb);
            if b.distance_sq <= r * r {
                within += 1;
                assert_eq!(g, b, "query {q}");
            } else {
                assert!(
                    g.distance_sq > r * r,
                    "grid found a closer point than brute force at {q}"
                );
            }
        }
        assert!(within > 2000, "{within}");
        assert!(pg * 20 < pb, "grid evaluated {pg} pairs, brute {pb}");

        // The size figures, counted here from the lists themselves.
        let lens: Vec<usize> = grid
            .cell_start
            .windows(2)
            .map(|w| (w[1] - w[0]) as usize)
            .collect();
        let cells = (grid.dims.x * grid.dims.y * grid.dims.z) as usize;
        assert_eq!(lens.len(), cells);
        assert_eq!(lens.iter().sum::<usize>(), grid.candidates.len());
        assert_eq!(grid.max_list_len(), *lens.iter().max().unwrap());
        assert!(grid.max_list_len() > 0);
        let non_empty = lens.iter().filter(|l| **l > 0).count();
        assert!(non_empty < cells);
        assert_eq!(
            grid.mean_list_len(),
            grid.candidates.len() as f32 / non_empty as f32
        );
        assert!(!grid.is_packed());
        assert_eq!(
            grid.size_bytes(),
            4 * (cells + 1) + 4 * grid.candidates.len()
        );
        let packed = grid.clone().packed(&samples);
        let chunks: usize = lens.iter().map(|l| l.div_ceil(CHUNK)).sum::<usize>() + 1;
        assert_eq!(packed.chunks.len(), chunks);
        assert_eq!(
            packed.size_bytes(),
            4 * (cells + 1) + 4 * grid.candidates.len() + 8 * (cells + 1) + 64 * chunks
        );
    }
}
