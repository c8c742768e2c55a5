//! Observed points of an instance: every pixel of its mask with depth > 0, back-projected in
//! row-major order (DESIGN §2). An optional seeded subsample keeps at most `max_points` of
//! them, still in row-major order; off unless the user asks.

use glam::Vec3;

use super::depth::DepthImage;
use crate::math::Rng;
use crate::scene::{Camera, MaskRegion, Observation};

/// Back-projects the mask's pixels with depth; `max_points` subsamples with `seed`.
pub fn observed_points(
    camera: &Camera,
    mask: &MaskRegion,
    depth: &DepthImage,
    depth_scale: f32,
    max_points: Option<usize>,
    seed: u64,
) -> Vec<Vec3> {
    let obs = Observation::from_depth(*camera, mask.clone(), 0, |u, v| depth.mm(u, v, depth_scale));
    let mut points = obs.points;
    if let Some(m) = max_points {
        if points.len() > m {
            let mut rng = Rng::new(seed);
            let mut idx: Vec<usize> = (0..points.len()).collect();
            // Partial Fisher–Yates: the first m entries are a uniform sample.
            for i in 0..m {
                let j = i + rng.below(idx.len() - i);
                idx.swap(i, j);
            }
            idx.truncate(m);
            idx.sort_unstable();
            points = idx.into_iter().map(|i| points[i]).collect();
        }
    }
    points
}
