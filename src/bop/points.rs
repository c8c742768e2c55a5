//! Observed points of an instance: every pixel of its mask with depth > 0, back-projected in
//! row-major order (docs/ARCHITECTURE.md §2). An optional seeded subsample keeps at most `max_points` of
//! them, still in row-major order; off unless the user asks.

use glam::Vec3;

use super::depth::DepthImage;
use crate::math::Rng;
use crate::scene::{Camera, MaskRegion, Observation};

/// The seed of one instance's subsample: the run's `seed` mixed with the instance's
/// (scene_id, im_id, gt_index), so every instance draws its own points whatever else is loaded
/// (the command line and the Python loader pick the same points).
pub fn subsample_seed(seed: u64, scene_id: u32, im_id: u32, gt_index: usize) -> u64 {
    seed ^ ((scene_id as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (im_id as u64)
            .wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            .rotate_left(23)
        ^ (gt_index as u64).rotate_left(47))
}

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
            let idx = Rng::new(seed).sample_indices_ordered(points.len(), m);
            points = idx.into_iter().map(|i| points[i]).collect();
        }
    }
    points
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_masked_pixel_with_depth_in_row_major_order_and_seeded_subsample() {
        let cam = Camera::from_k([50.0, 0.0, 4.0, 0.0, 50.0, 3.0, 0.0, 0.0, 1.0], 8, 6);
        let mut full = vec![false; 48];
        for i in [9, 10, 11, 17, 18, 19, 25, 26] {
            full[i] = true;
        }
        let mask = MaskRegion::from_full(&full, 8, 6);
        let mut values = vec![1000u16; 48];
        values[18] = 0; // missing depth
        let depth = DepthImage {
            width: 8,
            height: 6,
            values,
        };
        let all = observed_points(&cam, &mask, &depth, 0.5, None, 0);
        assert_eq!(all.len(), 7);
        assert_eq!(all[0], cam.back_project(1.0, 1.0, 500.0));
        assert!(all.windows(2).all(|w| (w[0].y, w[0].x) < (w[1].y, w[1].x)));
        let sub = observed_points(&cam, &mask, &depth, 0.5, Some(4), 3);
        assert_eq!(sub.len(), 4);
        assert!(sub.iter().all(|p| all.contains(p)));
        assert!(sub.windows(2).all(|w| (w[0].y, w[0].x) < (w[1].y, w[1].x)));
        assert_eq!(sub, observed_points(&cam, &mask, &depth, 0.5, Some(4), 3));
        assert_eq!(observed_points(&cam, &mask, &depth, 0.5, Some(100), 3), all);
    }
}
