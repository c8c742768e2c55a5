//! 2D certificate: `ratio = |M ∩ M̂| / |M|` with M̂ the occlusion-free silhouette of the posed
//! mesh, `oc2d = ratio > τ2D` (the code's form; the paper writes 1 − ε2D). Only the mask's
//! bounding box needs rendering: pixels outside it cannot be in the intersection. |M| = 0 → not
//! certified.

use super::raster::rasterize_silhouette;
use super::CertificateParams;
use crate::math::Pose;
use crate::model::CadModel;
use crate::scene::{Camera, MaskRegion};

/// `(ratio2d, oc2d)`.
pub fn certificate_2d(
    model: &CadModel,
    camera: &Camera,
    mask: &MaskRegion,
    pose: &Pose,
    params: &CertificateParams,
) -> (f32, bool) {
    let m = mask.count();
    if m == 0 {
        return (0.0, false);
    }
    let mut rendered = MaskRegion::empty(mask.u0, mask.v0, mask.width, mask.height);
    rasterize_silhouette(&model.mesh, pose, camera, &mut rendered);
    params.decide_2d(mask.intersection_count(&rendered), m)
}
