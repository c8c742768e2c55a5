//! Nearest-neighbour queries against a model's dense samples, in the model frame.
//!
//! Pose-dependent queries move the query into the model frame (`q = Rᵀ(x − t)`) so the
//! structures here are built once per model. Every query takes a `pairs` counter that is
//! increased by the number of distance evaluations, the machine-independent cost figure the
//! benchmarks report.

pub mod brute;
pub mod grid;
pub mod kdtree;
pub mod radius;

pub use brute::nearest_one_brute;
pub use grid::CandidateGrid;
pub use kdtree::KdTree;
pub use radius::PointHash;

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
    #[inline]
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

    /// The exact nearest sample at any distance: the grid's answer when it lies within the
    /// grid's radius (then it is exact, see [`CandidateGrid`]), else all samples. Ties go to
    /// the lowest index either way. Keep in sync with `nearest_exact` in
    /// `shaders/shared/nn.wgsl`.
    #[inline]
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
