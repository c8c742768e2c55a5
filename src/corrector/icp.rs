//! The Naive + ICP baseline: point-to-point ICP from the naive pose, correspondences within
//! 0.05·D (authors' code), 30 iterations.
//!
//! Pairing direction (docs/ARCHITECTURE.md §5; the original specification said "dense samples →
//! observed points"): each *observed point* is paired with its nearest model sample, not each
//! model sample with its nearest observed point.
//! A depth image sees one side of the object: pairing every model sample, including the
//! self-occluded back side, with a visible point pulls the model toward the camera (measured on
//! our simulated views: at σ = 0.2 that direction made ADD-S 3× worse than Naive). The
//! objective is the same point-to-point one in the direction a partial view supports.

use glam::Vec3;

use crate::math::{kabsch, Pose};
use crate::model::CadModel;

/// ICP settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IcpParams {
    /// Maximum correspondence distance, fraction of D.
    pub max_correspondence: f32,
    pub iterations: u32,
}

impl Default for IcpParams {
    fn default() -> Self {
        IcpParams {
            max_correspondence: 0.05,
            iterations: 30,
        }
    }
}

/// Refines `init` by point-to-point ICP of the observed `points` (camera frame, mm) onto the
/// model's dense samples. Stops early when fewer than 3 correspondences remain or the pose
/// stops moving.
pub fn icp(model: &CadModel, points: &[Vec3], init: Pose, params: &IcpParams) -> Pose {
    let r = params.max_correspondence;
    let index = model.sample_index();
    let inv_d = 1.0 / model.diameter;
    let mut pose = init;
    let mut pairs = 0u64;
    let mut src = Vec::with_capacity(points.len());
    let mut dst = Vec::with_capacity(points.len());
    for _ in 0..params.iterations {
        src.clear();
        dst.clear();
        for x in points {
            let q = pose.inverse_transform_point(*x) * inv_d;
            let nn = index.nearest_one_with_max_dist(q, r, &mut pairs);
            if nn.distance_sq < r * r {
                src.push(model.dense_samples[nn.item as usize]);
                dst.push(*x);
            }
        }
        if src.len() < 3 {
            break;
        }
        let k = kabsch(&src, &dst);
        let next = Pose::new(k.rotation, k.translation);
        let moved = (next.translation - pose.translation).length()
            + pose.rotation_angle_to(&next) * model.diameter;
        pose = next;
        if moved < 1e-6 * model.diameter {
            break;
        }
    }
    pose
}
