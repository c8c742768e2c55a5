//! 3D certificate: `frac3d = #{i : s_i ≤ ε3D·D} / n`, `oc3d = frac3d ≥ p` (n = 0 → not
//! certified). Distances are to the model's certificate samples (denser than the corrector's,
//! see `DEFAULT_CERTIFICATE_SAMPLES`); since ε3D < the grid radius, the candidate grid decides
//! every point exactly. CPU twin of
//! `shaders/certificate_3d.wgsl`.

use glam::Vec3;

use super::CertificateParams;
use crate::math::Pose;
use crate::model::CadModel;
use crate::nn::SampleIndex;

/// Number of `points` (camera frame, mm) within `eps_3d·D` of the posed dense samples,
/// searched in the finest certificate grid exact within ε3D
/// ([`CadModel::certificate_index_within`]) and compiled for the widest instruction set this
/// CPU runs (`math::isa`, the same count on each).
pub fn explained_points(
    model: &CadModel,
    points: &[Vec3],
    pose: &Pose,
    eps_3d: f32,
    pairs: &mut u64,
) -> u32 {
    let index = model.certificate_index_within(eps_3d);
    crate::math::isa::with_wide_simd(
        #[inline(always)]
        || explained_points_in(index, model.diameter, points, pose, eps_3d, pairs),
    )
}

/// [`explained_points`] searched in `index` (the certificate samples of a model of diameter
/// `diameter`, with a grid exact within ε3D or none). Every such index gives the same count;
/// the distance evaluations added to `pairs` are those of that index (`certificate_3d.wgsl`
/// searches the same grid as the CPU: `GpuModels::certificate_desc`).
#[inline(always)]
pub fn explained_points_in(
    index: SampleIndex<'_>,
    diameter: f32,
    points: &[Vec3],
    pose: &Pose,
    eps_3d: f32,
    pairs: &mut u64,
) -> u32 {
    let inv_d = 1.0 / diameter;
    let rt = pose.rotation.transpose();
    let t = pose.translation * inv_d;
    let e2 = eps_3d * eps_3d;
    // Plain loops, not `filter(..).count()`: the adapter's `count` is a generic function of
    // its own, compiled at the baseline outside [`explained_points`]'s AVX2 copy.
    let mut queries = Vec::with_capacity(points.len());
    for x in points {
        queries.push(rt * (*x * inv_d - t));
    }
    let mut nearest = Vec::new();
    index.nearest_many_with_max_dist(&queries, eps_3d, &mut nearest, pairs);
    let mut explained = 0u32;
    for nn in &nearest {
        explained += u32::from(nn.distance_sq <= e2);
    }
    explained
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
