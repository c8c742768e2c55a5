//! Certificates of observable correctness (DESIGN §6): the 3D certificate (fraction of observed
//! points near the posed model), the 2D certificate (how much of the detected mask the rendered
//! silhouette covers) and their conjunction.

pub mod cert2d;
pub mod cert3d;
pub mod depth;
pub mod raster;

pub use cert2d::certificate_2d;
pub use cert3d::certificate_3d;
pub use raster::{rasterize_silhouette, NEAR_PLANE_MM};

use serde::{Deserialize, Serialize};

use crate::math::Pose;
use crate::model::CadModel;
use crate::scene::{Camera, MaskRegion};
use glam::Vec3;

/// Which certificate decides observable correctness.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum CertificateKind {
    /// The paper's 3D certificate (observed points near the posed model) and 2D certificate
    /// (the detected mask covered by the silhouette).
    #[default]
    Paper,
    /// Beyond the paper: rendered against observed depth, robust to mask errors ([`depth`]).
    Depth,
}

/// Thresholds of the certificates; settable per model (paper Table 5).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CertificateParams {
    /// Which certificate (`paper` or `depth`).
    pub kind: CertificateKind,
    /// ε3D: a point is explained when its NN distance is ≤ ε3D·D.
    pub eps_3d: f32,
    /// p: the 3D certificate needs a fraction ≥ p of explained points.
    pub p_3d: f32,
    /// τ2D: the 2D certificate needs `|M ∩ M̂| / |M| > τ2D`.
    pub tau_2d: f32,
    /// Depth certificate: base tolerance ε, fraction of D.
    pub depth_eps: f32,
    /// Depth certificate: the sensor's noise σ_z = a·z² (z in mm, a in 1/mm; 0: none).
    pub depth_noise_a: f32,
    /// Depth certificate: the tolerance is ε·D + k·σ_z.
    pub depth_k: f32,
    /// Depth certificate: agree / (agree + free-space violations) must be ≥ this.
    pub p_depth: f32,
    /// Depth certificate: the fraction of mask pixels with depth that agree must be ≥ this.
    pub tau_mask: f32,
}

impl Default for CertificateParams {
    fn default() -> Self {
        CertificateParams {
            kind: CertificateKind::Paper,
            eps_3d: 0.04,
            p_3d: 0.9,
            tau_2d: 0.9,
            depth_eps: 0.02,
            depth_noise_a: 0.0,
            depth_k: 3.0,
            p_depth: 0.9,
            tau_mask: 0.5,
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
            ("depth_eps", self.depth_eps, self.depth_eps > 0.0),
            (
                "depth_noise_a",
                self.depth_noise_a,
                self.depth_noise_a >= 0.0,
            ),
            ("depth_k", self.depth_k, self.depth_k >= 0.0),
            ("p_depth", self.p_depth, (0.0..=1.0).contains(&self.p_depth)),
            (
                "tau_mask",
                self.tau_mask,
                (0.0..=1.0).contains(&self.tau_mask),
            ),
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

/// Item `i` of `batch` with the certificate its model's `params` choose (CPU). The depth
/// certificate needs the image's depth ([`crate::batch::CertificateBatch::with_depth`]).
pub fn certify_item(
    library: &crate::model::ModelLibrary,
    params: &[CertificateParams],
    batch: &crate::batch::CertificateBatch,
    i: usize,
) -> crate::error::Result<Certificate> {
    let m = batch.model[i] as usize;
    let (model, p) = (&library.models[m], &params[m]);
    match p.kind {
        CertificateKind::Paper => Ok(certify(
            model,
            &batch.cameras[i],
            &batch.masks[i],
            batch.points_of(i),
            &batch.poses[i],
            p,
        )),
        CertificateKind::Depth => {
            let depth = batch.depth[i].as_ref().ok_or_else(|| {
                crate::error::Error::invalid(
                    format!("certificate instance {i}"),
                    "depth",
                    "the depth certificate needs the observed depth image",
                )
            })?;
            Ok(depth::certificate_depth(
                model,
                &batch.cameras[i],
                depth,
                &batch.masks[i],
                batch.points_of(i).len() as u32,
                &batch.poses[i],
                p,
            ))
        }
    }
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
