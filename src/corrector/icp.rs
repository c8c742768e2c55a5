//! The Naive + ICP baseline: point-to-point ICP from the naive pose, dense samples → observed
//! points, correspondences within 0.05·D (authors' code), 30 iterations.

use glam::Vec3;

use crate::math::{kabsch, Pose};
use crate::model::CadModel;
use crate::nn::PointHash;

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

/// Refines `init` by point-to-point ICP of the model's dense samples onto `points` (camera
/// frame, mm). Stops early when fewer than 3 correspondences remain or the pose stops moving.
pub fn icp(model: &CadModel, points: &[Vec3], init: Pose, params: &IcpParams) -> Pose {
    let radius = params.max_correspondence * model.diameter;
    let hash = PointHash::new(points, radius);
    let mut pose = init;
    let mut pairs = 0u64;
    let mut src = Vec::with_capacity(model.dense_samples.len());
    let mut dst = Vec::with_capacity(model.dense_samples.len());
    for _ in 0..params.iterations {
        src.clear();
        dst.clear();
        for c in &model.dense_samples {
            let nn = hash.nearest_one_with_max_dist(pose.transform_point(*c), &mut pairs);
            if nn.item != u32::MAX {
                src.push(*c);
                dst.push(points[nn.item as usize]);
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
