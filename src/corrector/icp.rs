//! The Naive + ICP baseline: ICP from the naive pose, point-to-point (the paper's) or
//! point-to-plane, with a maximum correspondence distance (0.05·D by default, the authors'
//! code; the paper states 0.3·D) and at most 30 iterations.
//!
//! Pairing direction (docs/ARCHITECTURE.md §5; the original specification said "dense samples →
//! observed points"): each *observed point* is paired with its nearest model sample, not each
//! model sample with its nearest observed point.
//! A depth image sees one side of the object: pairing every model sample, including the
//! self-occluded back side, with a visible point pulls the model toward the camera (measured on
//! our simulated views: at σ = 0.2 that direction made ADD-S 3× worse than Naive). The
//! objective is the same point-to-point one in the direction a partial view supports; Open3D's
//! `registration_icp` called with the observed points as source does the same.
//!
//! The model side is the certificate's 4000 surface samples with their triangles' normals
//! (1000 dense samples, the corrector's, lie ~8 mm apart on the bundled mug: pairing with them
//! leaves a residual that stops ICP short; `benches/icp_open3d.py` measured it against Open3D
//! on 10,000 samples). Nearest samples come from the candidate grid within its radius and from
//! a k-d tree beyond it. Each iteration is one step of [`super::refine`] (Kabsch of the pairs,
//! or one Gauss–Newton point-to-plane step); ICP stops after `iterations`, with fewer than the
//! step's minimum of pairs, or when the fitness (paired fraction) and the inlier RMSE both
//! change by less than 1e-6 (Open3D's criteria; RMSE in units of D).

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::refine::{tls_pair, tls_step_from, tls_step_plane};
use crate::math::PairSums;
use crate::math::Pose;
use crate::model::CadModel;
use crate::nn::Nearest;

/// The error ICP minimises.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IcpEstimation {
    /// Σ ‖T s − x‖² over the pairs (Kabsch each iteration).
    #[default]
    PointToPoint,
    /// Σ ((T⁻¹x − s)·n)², n the normal of the sample's triangle.
    PointToPlane,
}

/// ICP settings (the `icp` section of `--config`, Python's `params` of method `icp`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IcpParams {
    /// Maximum correspondence distance, fraction of D.
    pub max_correspondence: f32,
    /// Iteration cap.
    pub iterations: u32,
    /// Point-to-point or point-to-plane.
    pub estimation: IcpEstimation,
}

impl Default for IcpParams {
    fn default() -> Self {
        IcpParams {
            max_correspondence: 0.05,
            iterations: 30,
            estimation: IcpEstimation::PointToPoint,
        }
    }
}

impl IcpParams {
    /// Range checks; `what` names the source in the error.
    pub fn validate(&self, what: &str) -> crate::error::Result<()> {
        crate::error::check_ranges(what, &crate::error::Ranged::ranges(self))
    }
}

impl crate::error::Ranged for IcpParams {
    fn ranges(&self) -> Vec<crate::error::RangeCheck> {
        vec![
            (
                "max_correspondence",
                self.max_correspondence,
                self.max_correspondence > 0.0,
                "> 0 (fraction of D)",
            ),
            (
                "iterations",
                self.iterations as f32,
                self.iterations <= 10_000,
                "<= 10000",
            ),
        ]
    }
}

/// The nearest certificate sample of each point of `points` (camera frame) posed into the
/// model frame by `pose`, in units of D; beyond `r` only "farther than r" is guaranteed.
#[inline(always)]
fn pair(
    model: &CadModel,
    points: &[Vec3],
    pose: &Pose,
    r: f32,
    queries: &mut Vec<Vec3>,
    out: &mut Vec<Nearest>,
    pairs: &mut u64,
) {
    let inv_d = 1.0 / model.diameter;
    out.clear();
    out.resize(points.len(), Nearest::NONE);
    let index = model.certificate_index_within(r);
    let grid = index.grid.filter(|g| r <= g.radius);
    // Sixteen (AVX-512) or eight (AVX2) at a time, moved and searched in registers (the same
    // answers as one at a time).
    let frame = crate::nn::blocks::Frame::posed(pose, inv_d);
    let taken = grid.map_or(0, |g| {
        crate::nn::blocks::nearest_blocks(g, points, frame, out, pairs, None)
    });
    // Plain loops: `extend` of a `map` is a generic function of its own, compiled at the
    // baseline outside `icp`'s wide copy.
    queries.clear();
    for x in &points[taken..] {
        queries.push(pose.inverse_transform_point(*x) * inv_d);
    }
    for (q, o) in queries.iter().zip(&mut out[taken..]) {
        *o = match grid {
            Some(g) => g.nearest_one(index.samples, *q, pairs),
            None => model.certificate_tree.nearest_one(*q),
        };
    }
}

/// Refines `init` by ICP of the observed `points` (camera frame, mm) onto the model's
/// certificate samples (see the module docs), compiled for the widest instruction set this CPU
/// runs (`math::isa`, the same pose on each).
pub fn icp(model: &CadModel, points: &[Vec3], init: Pose, params: &IcpParams) -> Pose {
    crate::math::isa::with_wide_simd(
        #[inline(always)]
        || refine(model, points, init, params),
    )
}

/// The iterations of [`icp`], inlined into each instruction set's copy.
#[inline(always)]
fn refine(model: &CadModel, points: &[Vec3], init: Pose, params: &IcpParams) -> Pose {
    let r = params.max_correspondence;
    let mut pose = init;
    let mut pairs = 0u64;
    let mut nearest = Vec::with_capacity(points.len());
    let mut queries = Vec::with_capacity(points.len());
    // Fitness (paired fraction) and inlier RMSE, and with point-to-point the first pass of
    // the next step's registration (the same pairs: `tls_step_from`), in one pass without
    // allocating. (A plain loop, as in `pair`.)
    let plane = params.estimation == IcpEstimation::PointToPlane;
    let fit = |nearest: &[Nearest]| {
        let (mut n, mut sum) = (0usize, 0.0f64);
        let mut sums = PairSums::default();
        for (x, nn) in points.iter().zip(nearest) {
            if nn.distance_sq < r * r {
                n += 1;
                sum += nn.distance_sq as f64;
                if let Some(s) = tls_pair(model, nn, r).filter(|_| !plane) {
                    sums.add(s, *x);
                }
            }
        }
        let rmse = if n == 0 { 0.0 } else { (sum / n as f64).sqrt() };
        ((n as f64 / points.len().max(1) as f64, rmse), sums)
    };
    let mut pair_at = |pose: &Pose, nearest: &mut Vec<Nearest>| {
        pair(model, points, pose, r, &mut queries, nearest, &mut pairs);
    };
    pair_at(&pose, &mut nearest);
    let (mut last, mut sums) = fit(&nearest);
    for _ in 0..params.iterations {
        let (next, _) = match params.estimation {
            IcpEstimation::PointToPoint => tls_step_from(model, points, &nearest, r, sums),
            IcpEstimation::PointToPlane => tls_step_plane(model, points, &nearest, r, &pose),
        };
        let Some(next) = next.filter(Pose::is_finite) else {
            break;
        };
        pose = next;
        pair_at(&pose, &mut nearest);
        let now;
        (now, sums) = fit(&nearest);
        let converged = (now.0 - last.0).abs() < 1e-6 && (now.1 - last.1).abs() < 1e-6;
        last = now;
        if converged {
            break;
        }
    }
    pose
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;
    use crate::model::{load_models_dir, CadModelOptions};
    use crate::nn::nearest_one_brute;

    /// The pairing is exact within the correspondence distance on both of its paths: the grid
    /// (distance within its radius) and the k-d tree beyond it. Points 0–0.3·D off the
    /// surface of every bundled model get brute force's nearest certificate sample at 0.3·D,
    /// and those within 0.05·D at 0.05·D.
    #[test]
    fn pairs_are_the_exact_nearest_samples_on_the_grid_and_beyond_it() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models");
        let lib = load_models_dir(&dir, &CadModelOptions::default()).unwrap();
        let mut rng = Rng::new(3);
        for model in &lib.models {
            let d = model.diameter;
            let grid_radius = model.certificate_grid().unwrap().radius;
            assert!((0.05..0.3).contains(&grid_radius));
            let samples = &model.certificate_samples_normalized;
            let points: Vec<Vec3> = (0..300)
                .map(|k| {
                    let s = samples[rng.below(samples.len())] * d;
                    s + rng.unit_vector() * rng.range(0.0, if k % 2 == 0 { 0.3 } else { 0.05 }) * d
                })
                .collect();
            for r in [0.3f32, 0.05] {
                let mut out = Vec::new();
                pair(
                    model,
                    &points,
                    &Pose::default(),
                    r,
                    &mut Vec::new(),
                    &mut out,
                    &mut 0,
                );
                let mut checked = 0;
                for (x, nn) in points.iter().zip(&out) {
                    let truth = nearest_one_brute(samples, *x / d, &mut 0);
                    if truth.distance_sq < r * r {
                        assert!(
                            (nn.distance_sq - truth.distance_sq).abs() <= 1e-7,
                            "r {r}: {nn:?} vs {truth:?}"
                        );
                        checked += 1;
                    }
                }
                assert!(checked > 100, "r {r}: only {checked} points within it");
            }
        }
    }
}
