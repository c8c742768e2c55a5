//! The two synthetic estimators, made from the ground truth:
//! - **keypoints** (the paper's noise model): each keypoint `T b_k` is perturbed with
//!   probability 0.8 by uniform noise in [−σD/2, σD/2] per coordinate; the pose is the Kabsch
//!   registration of the noisy keypoints;
//! - **pose-only, biased**: the ground truth composed with a systematic error — a rotation of
//!   20·σ degrees about the model x axis and a depth offset of 0.1·σD — plus Gaussian noise
//!   (rotation angle σ·15°, translation 0.1·σD per axis), so its failures differ from the
//!   keypoint estimator's and an ensemble of the two can help.

use glam::{Mat3, Vec3};

use crate::math::{kabsch, Pose, Rng};
use crate::model::CadModel;

/// Noisy keypoints (camera frame, mm) and their Kabsch pose.
pub fn keypoint_estimate(
    model: &CadModel,
    truth: &Pose,
    sigma: f32,
    rng: &mut Rng,
) -> (Vec<Vec3>, Pose) {
    let half = 0.5 * sigma * model.diameter;
    let y: Vec<Vec3> = model
        .keypoints
        .iter()
        .map(|b| {
            let p = truth.transform_point(*b);
            let perturb = rng.f32() < 0.8;
            let n = rng.in_cube(half);
            if perturb {
                p + n
            } else {
                p
            }
        })
        .collect();
    let k = kabsch(&model.keypoints, &y);
    (y, Pose::new(k.rotation, k.translation))
}

/// The biased pose-only estimate.
pub fn biased_pose_estimate(model: &CadModel, truth: &Pose, sigma: f32, rng: &mut Rng) -> Pose {
    let bias = Mat3::from_axis_angle(Vec3::X, (20.0 * sigma).to_radians());
    let axis = rng.unit_vector();
    let noise = Mat3::from_axis_angle(axis, (15.0 * sigma).to_radians() * rng.normal());
    let rotation = truth.rotation * noise * bias;
    let d = model.diameter;
    let depth_dir = truth.translation.normalize_or_zero();
    let t_noise = Vec3::new(rng.normal(), rng.normal(), rng.normal()) * (0.1 * sigma * d);
    // Rotating about the model centre keeps the bias a pure rotation error.
    Pose::new(
        rotation,
        truth.translation + depth_dir * (0.1 * sigma * d) + t_noise,
    )
}
