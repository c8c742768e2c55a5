//! Nearest-neighbour queries against a model's dense samples, in the model frame.
//!
//! Pose-dependent queries move the query into the model frame (`q = Rᵀ(x − t)`) so the
//! structures here are built once per model. Every query takes a `pairs` counter that is
//! increased by the number of distance evaluations, the machine-independent cost figure the
//! benchmarks report.

pub mod block16;
pub mod block8;
pub mod blocks;
pub mod brute;
pub mod grid;
pub mod kdtree;

pub use brute::nearest_one_brute;
pub use grid::CandidateGrid;
pub use kdtree::KdTree;

/// Result of a nearest-neighbour query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest {
    /// Squared distance to the nearest sample (∞ when none was found within range).
    pub distance_sq: f32,
    /// Index of the nearest sample (`u32::MAX` when none).
    pub item: u32,
}

impl Nearest {
    pub const NONE: Nearest = Nearest {
        distance_sq: f32::INFINITY,
        item: u32::MAX,
    };
}

/// How the NN distance of a query is found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum NnMethod {
    /// The candidate grid where the loss is truncated and a grid exists, else brute force.
    #[default]
    Auto,
    /// Always all samples.
    Brute,
}

/// A model's samples with its optional candidate grid, answering truncated queries.
#[derive(Clone, Copy)]
pub struct SampleIndex<'a> {
    pub samples: &'a [glam::Vec3],
    pub grid: Option<&'a CandidateGrid>,
}

impl SampleIndex<'_> {
    /// The exact nearest sample when it lies within `max_dist` (using the grid when it covers
    /// that radius); beyond `max_dist` the answer is only guaranteed to be farther than
    /// `max_dist`.
    #[inline(always)]
    pub fn nearest_one_with_max_dist(
        &self,
        q: glam::Vec3,
        max_dist: f32,
        pairs: &mut u64,
    ) -> Nearest {
        match self.grid {
            Some(g) if max_dist <= g.radius => g.nearest_one(self.samples, q, pairs),
            _ => nearest_one_brute(self.samples, q, pairs),
        }
    }

    /// [`Self::nearest_one_with_max_dist`] of every query into `out` (resized to one answer
    /// per query), the same answers and count: sixteen (AVX-512) or eight (AVX2) at a time in
    /// a packed grid ([`blocks::nearest_blocks`]), the rest one at a time.
    #[inline(always)]
    pub fn nearest_many_with_max_dist(
        &self,
        queries: &[glam::Vec3],
        max_dist: f32,
        out: &mut Vec<Nearest>,
        pairs: &mut u64,
    ) {
        out.clear();
        out.resize(queries.len(), Nearest::NONE);
        self.nearest_many_into(queries, max_dist, out, pairs, None);
    }

    /// [`Self::nearest_many_with_max_dist`] with each query's own count of distance
    /// evaluations in `each` (resized to one per query; their sum is what the other adds to
    /// its `pairs`), taken from the search itself: the block scans write their lists' lengths.
    #[inline(always)]
    pub fn nearest_many_counted(
        &self,
        queries: &[glam::Vec3],
        max_dist: f32,
        out: &mut Vec<Nearest>,
        each: &mut Vec<u32>,
    ) {
        out.clear();
        out.resize(queries.len(), Nearest::NONE);
        each.clear();
        each.resize(queries.len(), 0);
        self.nearest_many_into(queries, max_dist, out, &mut 0, Some(each));
    }

    /// The body of both: the block scans where the grid covers `max_dist`, the rest one query
    /// at a time, each count added to `pairs` and, with `each`, written per query.
    #[inline(always)]
    fn nearest_many_into(
        &self,
        queries: &[glam::Vec3],
        max_dist: f32,
        out: &mut [Nearest],
        pairs: &mut u64,
        mut each: Option<&mut [u32]>,
    ) {
        let taken = match self.grid {
            Some(g) if max_dist <= g.radius => {
                let frame = blocks::Frame::Model;
                blocks::nearest_blocks(g, queries, frame, out, pairs, each.as_deref_mut())
            }
            _ => 0,
        };
        for (k, (q, o)) in queries.iter().zip(out.iter_mut()).enumerate().skip(taken) {
            let before = *pairs;
            *o = self.nearest_one_with_max_dist(*q, max_dist, pairs);
            if let Some(each) = each.as_deref_mut() {
                each[k] = (*pairs - before) as u32;
            }
        }
    }

    /// The exact nearest sample at any distance: the grid's answer when it lies within the
    /// grid's radius (then it is exact, see [`CandidateGrid`]), else all samples. Ties go to
    /// the lowest index either way. Keep in sync with `nearest_exact` in
    /// `shaders/shared/nn.wgsl`.
    #[inline(always)]
    pub fn nearest_one_exact(&self, q: glam::Vec3, pairs: &mut u64) -> Nearest {
        if let Some(g) = self.grid {
            let nn = g.nearest_one(self.samples, q, pairs);
            if nn.distance_sq <= g.radius * g.radius {
                return nn;
            }
        }
        nearest_one_brute(self.samples, q, pairs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;
    use glam::Vec3;

    #[test]
    fn sample_index_uses_the_grid_only_where_it_is_exact() {
        let mut rng = Rng::new(2);
        let samples: Vec<Vec3> = (0..1000).map(|_| rng.unit_vector() * 0.5).collect();
        let grid = CandidateGrid::build(&samples, 0.1).expect("grid");
        let index = SampleIndex {
            samples: &samples,
            grid: Some(&grid),
        };
        let brute = SampleIndex {
            samples: &samples,
            grid: None,
        };
        let (mut near, mut far) = (0, 0);
        for k in 0..3000 {
            let q = if k % 2 == 0 {
                rng.in_cube(0.7)
            } else {
                rng.unit_vector() * rng.range(0.0, 3.0)
            };
            let all = nearest_one_brute(&samples, q, &mut 0);
            let list = grid.candidates_of(q).len() as u64;
            // Truncated at the grid's radius: the cell's list alone.
            let mut p_in = 0;
            let truncated = index.nearest_one_with_max_dist(q, 0.1, &mut p_in);
            assert_eq!(p_in, list);
            // Truncated beyond the grid's radius, or without a grid: every sample.
            let mut p_far = 0;
            assert_eq!(index.nearest_one_with_max_dist(q, 0.2, &mut p_far), all);
            assert_eq!(p_far, 1000);
            assert_eq!(brute.nearest_one_with_max_dist(q, 0.1, &mut 0), all);
            // Exact at any distance: the grid's answer within its radius, else all samples.
            let mut p_exact = 0;
            assert_eq!(
                index.nearest_one_exact(q, &mut p_exact),
                all,
                "query {k} at {q}"
            );
            assert_eq!(brute.nearest_one_exact(q, &mut 0), all);
            if all.distance_sq <= 0.1 * 0.1 {
                near += 1;
                assert_eq!(truncated, all, "query {k} at {q}");
                assert_eq!(p_exact, list);
            } else {
                far += 1;
                assert!(truncated.distance_sq > 0.1 * 0.1, "query {k} at {q}");
                assert_eq!(p_exact, list + 1000);
            }
        }
        assert!(near > 300 && far > 300, "{near} near, {far} far");
    }

    /// The many-query searches give each query the one-query answer, and the counted one its
    /// own evaluation count (summing to the other's total): on a packed grid (the block scans
    /// and the scalar tail: 1001 queries), an unpacked one and by brute force (truncated
    /// beyond the grid's radius).
    #[test]
    fn many_queries_get_the_one_query_answers_and_counts() {
        let mut rng = Rng::new(3);
        let samples: Vec<Vec3> = (0..1000).map(|_| rng.unit_vector() * 0.5).collect();
        let plain = CandidateGrid::build(&samples, 0.1).expect("grid");
        let packed = plain.clone().packed(&samples);
        let queries: Vec<Vec3> = (0..1001)
            .map(|k| match k % 3 {
                0 => rng.in_cube(0.7),
                1 => rng.unit_vector() * rng.range(0.45, 0.55),
                _ => rng.unit_vector() * rng.range(0.0, 3.0),
            })
            .collect();
        for (grid, max_dist) in [(&packed, 0.1), (&plain, 0.1), (&packed, 0.2)] {
            let index = SampleIndex {
                samples: &samples,
                grid: Some(grid),
            };
            let (mut out, mut each, mut many, mut total) = (vec![], vec![], vec![], 0u64);
            index.nearest_many_counted(&queries, max_dist, &mut out, &mut each);
            index.nearest_many_with_max_dist(&queries, max_dist, &mut many, &mut total);
            assert_eq!(out, many);
            assert_eq!(each.iter().map(|&e| e as u64).sum::<u64>(), total);
            for ((q, got), e) in queries.iter().zip(&out).zip(&each) {
                let mut pairs = 0;
                let want = index.nearest_one_with_max_dist(*q, max_dist, &mut pairs);
                assert_eq!(
                    (got.distance_sq.to_bits(), got.item, *e as u64),
                    (want.distance_sq.to_bits(), want.item, pairs),
                    "{q} within {max_dist}"
                );
            }
        }
    }
}
