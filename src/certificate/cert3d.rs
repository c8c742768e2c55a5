//! 3D certificate: `frac3d = #{i : s_i ≤ ε3D·D} / n`, `oc3d = frac3d ≥ p` (n = 0 → not
//! certified). Distances are to the model's certificate samples (denser than the corrector's,
//! see `DEFAULT_CERTIFICATE_SAMPLES`); since ε3D < the grid radius, the candidate grid decides
//! every point exactly. CPU twin of
//! `shaders/certificate_3d.wgsl`.

use glam::Vec3;

use super::CertificateParams;
use crate::math::Pose;
use crate::model::CadModel;

/// Number of `points` (camera frame, mm) within `eps_3d·D` of the posed dense samples.
/// Compiled for the widest instruction set this CPU runs (`math::isa`, the same count on each).
pub fn explained_points(
    model: &CadModel,
    points: &[Vec3],
    pose: &Pose,
    eps_3d: f32,
    pairs: &mut u64,
) -> u32 {
    crate::math::isa::with_wide_simd(|| count_explained(model, points, pose, eps_3d, pairs))
}

#[inline(always)]
fn count_explained(
    model: &CadModel,
    points: &[Vec3],
    pose: &Pose,
    eps_3d: f32,
    pairs: &mut u64,
) -> u32 {
    let inv_d = 1.0 / model.diameter;
    let rt = pose.rotation.transpose();
    let t = pose.translation * inv_d;
    let index = model.certificate_index_within(eps_3d);
    let e2 = eps_3d * eps_3d;
    points
        .iter()
        .filter(|x| {
            let q = rt * (**x * inv_d - t);
            index
                .nearest_one_with_max_dist(q, eps_3d, pairs)
                .distance_sq
                <= e2
        })
        .count() as u32
}

/// `(frac3d, oc3d)`.
pub fn certificate_3d(
    model: &CadModel,
    points: &[Vec3],
    pose: &Pose,
    params: &CertificateParams,
) -> (f32, bool) {
    let mut pairs = 0;
    let explained = explained_points(model, points, pose, params.eps_3d, &mut pairs);
    params.decide_3d(explained, points.len() as u32)
}
