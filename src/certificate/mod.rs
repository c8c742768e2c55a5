//! Certificates of observable correctness (DESIGN §6): the 3D certificate (fraction of observed
//! points near the posed model), the 2D certificate (how much of the detected mask the rendered
//! silhouette covers) and their conjunction.

pub mod cert2d;
pub mod cert3d;
pub mod raster;

pub use cert2d::certificate_2d;
pub use cert3d::certificate_3d;
pub use raster::{rasterize_silhouette, NEAR_PLANE_MM};

use serde::{Deserialize, Serialize};

use crate::math::Pose;
use crate::model::CadModel;
use crate::scene::{Camera, MaskRegion};
use glam::Vec3;

/// Thresholds of the certificates; settable per model (paper Table 5).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CertificateParams {
    /// ε3D: a point is explained when its NN distance is ≤ ε3D·D.
    pub eps_3d: f32,
    /// p: the 3D certificate needs a fraction ≥ p of explained points.
    pub p_3d: f32,
    /// τ2D: the 2D certificate needs `|M ∩ M̂| / |M| > τ2D`.
    pub tau_2d: f32,
}

impl Default for CertificateParams {
    fn default() -> Self {
        CertificateParams {
            eps_3d: 0.04,
            p_3d: 0.9,
            tau_2d: 0.9,
        }
    }
}

impl CertificateParams {
    /// The 3D decision from counts: `(explained / n, explained / n ≥ p)`; n = 0 → not
    /// certified. The CPU twin and the GPU host both decide here.
    pub fn decide_3d(&self, explained: u32, n: u32) -> (f32, bool) {
        if n == 0 {
            return (0.0, false);
        }
        let frac = explained as f32 / n as f32;
        (frac, frac >= self.p_3d)
    }

    /// The 2D decision from counts: `(|M ∩ M̂| / |M|, ratio > τ2D)`; |M| = 0 → not certified.
    pub fn decide_2d(&self, intersection: u32, mask_pixels: u32) -> (f32, bool) {
        if mask_pixels == 0 {
            return (0.0, false);
        }
        let ratio = intersection as f32 / mask_pixels as f32;
        (ratio, ratio > self.tau_2d)
    }

    /// Rejects thresholds outside their ranges (ε3D > 0, p and τ2D in [0, 1]).
    pub fn validate(&self, what: &str) -> crate::error::Result<()> {
        let checks = [
            ("eps_3d", self.eps_3d, self.eps_3d > 0.0),
            ("p_3d", self.p_3d, (0.0..=1.0).contains(&self.p_3d)),
            ("tau_2d", self.tau_2d, (0.0..=1.0).contains(&self.tau_2d)),
        ];
        for (field, value, ok) in checks {
            if !ok || !value.is_finite() {
                return Err(crate::error::Error::invalid(
                    what,
                    field,
                    format!("{value} is out of range"),
                ));
            }
        }
        Ok(())
    }
}

/// Both certificates of one pose against one observation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Certificate {
    pub frac3d: f32,
    pub oc3d: bool,
    pub ratio2d: f32,
    pub oc2d: bool,
    pub oc: bool,
    /// n, the number of observed points.
    pub points: u32,
    /// |M|, pixels of the detected mask (0 → not certified).
    pub mask_pixels: u32,
}

/// Scores `pose` against an observation (`camera`, detected `mask`, observed `points`) with
/// both certificates (CPU).
pub fn certify(
    model: &CadModel,
    camera: &Camera,
    mask: &MaskRegion,
    points: &[Vec3],
    pose: &Pose,
    params: &CertificateParams,
) -> Certificate {
    let (frac3d, oc3d) = certificate_3d(model, points, pose, params);
    let (ratio2d, oc2d) = certificate_2d(model, camera, mask, pose, params);
    Certificate {
        frac3d,
        oc3d,
        ratio2d,
        oc2d,
        oc: oc3d && oc2d,
        points: points.len() as u32,
        mask_pixels: mask.count(),
    }
}
