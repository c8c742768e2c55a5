//! Certificates of observable correctness (docs/ARCHITECTURE.md §6): the 3D certificate (fraction of observed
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
use crate::scene::depth_noise::NoiseModel;
use crate::scene::{Camera, MaskRegion};
use glam::Vec3;

/// Which certificate decides observable correctness.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CertificateKind {
    /// The paper's 3D certificate (observed points near the posed model) and 2D certificate
    /// (the detected mask covered by the silhouette).
    #[default]
    Paper,
    /// Beyond the paper: rendered against observed depth, robust to mask errors ([`depth`]).
    Depth,
}

impl CertificateKind {
    /// Both kinds, in the order `--help` lists them.
    pub const ALL: [CertificateKind; 2] = [CertificateKind::Paper, CertificateKind::Depth];

    /// The name on the command line, in configs and in Python.
    pub fn name(&self) -> &'static str {
        match self {
            CertificateKind::Paper => "paper",
            CertificateKind::Depth => "depth",
        }
    }

    /// Whether a certificate of this kind ignores parameter `key`, and why: the other kind's
    /// thresholds. Depth keys still count when multistart's depth check reads them
    /// (`depth_check`). The one rule behind the warnings of `--config` and Python.
    pub fn ignores(&self, key: &str, depth_check: bool) -> Option<&'static str> {
        match self {
            CertificateKind::Depth if CertificateParams::PAPER_KEYS.contains(&key) => {
                Some("thresholds of the paper's certificate; kind is \"depth\"")
            }
            CertificateKind::Paper
                if !depth_check && CertificateParams::DEPTH_KEYS.contains(&key) =>
            {
                Some("used by kind \"depth\" only")
            }
            _ => None,
        }
    }
}

impl std::str::FromStr for CertificateKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        crate::error::from_name(
            s,
            &CertificateKind::ALL,
            CertificateKind::name,
            "certificate",
        )
    }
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
    /// Depth certificate: the sensor's noise σ_z(z) = c + b·z + a·z² (z in mm): its z² term a
    /// (1/mm). When none of `depth_noise_a`, `depth_noise_b`, `depth_noise_c` is set (`null`,
    /// the default), the noise is `auto`: estimated from the run's depth images
    /// ([`crate::scene::depth_noise`]) and held in [`CertificateParams::estimated_noise`]; any
    /// of them set fixes the model (the unset terms are 0).
    pub depth_noise_a: Option<f32>,
    /// Depth certificate: the noise's linear term b (mm per mm of depth); see `depth_noise_a`.
    pub depth_noise_b: Option<f32>,
    /// Depth certificate: the noise's constant term c (mm); see `depth_noise_a`.
    pub depth_noise_c: Option<f32>,
    /// The `auto` noise estimate in force when no term is set (not a config key; zero until a
    /// run or a call estimates it: the tolerance is then ε·D alone).
    #[serde(skip, default = "no_noise")]
    pub estimated_noise: NoiseModel,
    /// Depth certificate: the tolerance is ε·D + k·σ_z.
    pub depth_k: f32,
    /// Depth certificate: |mean residual over the agreeing pixels| must be ≤ this, fraction of D.
    pub depth_bias: f32,
    /// Depth certificate: agree / (agree + free-space violations) must be ≥ this.
    pub p_depth: f32,
    /// Depth certificate: the fraction of the mask pixels with depth that agree must be ≥ this
    /// (the pixels the two rules below set aside are not counted).
    pub tau_mask: f32,
    /// Depth certificate: mask pixels off the rendered silhouette by at most this many pixels
    /// (Chebyshev distance) are the detector's boundary error, not evidence against the pose;
    /// 0 counts every one.
    pub mask_band_px: u32,
    /// Depth certificate: mask pixels where something lies in front of the posed model (its
    /// rendered depth behind the observed one by more than the tolerance plus
    /// `mask_occluder_gap`·D) are not evidence either way, as in test (i).
    pub mask_skip_occluded: bool,
    /// Depth certificate: how far in front of the posed model, beyond the tolerance, an
    /// occluder of `mask_skip_occluded` must be, fraction of D: another object, not the pose's
    /// own error (a pose turned or pushed back puts the true surface just in front of it).
    pub mask_occluder_gap: f32,
    /// Depth certificate: the agreeing mask pixels must also be at least this fraction of all
    /// the mask pixels with depth, whatever was set aside.
    pub mask_floor: f32,
}

impl Default for CertificateParams {
    fn default() -> Self {
        CertificateParams {
            kind: CertificateKind::Paper,
            eps_3d: 0.04,
            p_3d: 0.9,
            tau_2d: 0.9,
            depth_eps: 0.02,
            depth_noise_a: None,
            depth_noise_b: None,
            depth_noise_c: None,
            estimated_noise: NoiseModel::ZERO,
            depth_k: 3.0,
            depth_bias: 0.01,
            p_depth: 0.9,
            tau_mask: 0.5,
            mask_band_px: 2,
            mask_skip_occluded: true,
            mask_occluder_gap: 0.1,
            mask_floor: 0.2,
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

    /// Whether the depth noise is `auto` (no term set): the run estimates it.
    pub fn noise_is_auto(&self) -> bool {
        self.depth_noise_a.is_none() && self.depth_noise_b.is_none() && self.depth_noise_c.is_none()
    }

    /// The noise model the depth certificate uses: the terms set, else the `auto` estimate.
    pub fn noise(&self) -> NoiseModel {
        if self.noise_is_auto() {
            return self.estimated_noise;
        }
        NoiseModel {
            c: self.depth_noise_c.unwrap_or(0.0),
            b: self.depth_noise_b.unwrap_or(0.0),
            a: self.depth_noise_a.unwrap_or(0.0),
        }
    }

    /// Rejects thresholds outside their ranges (ε3D > 0, p and τ2D in [0, 1]).
    pub fn validate(&self, what: &str) -> crate::error::Result<()> {
        crate::error::check_ranges(what, &crate::error::Ranged::ranges(self))
    }
}

impl CertificateParams {
    /// The keys only the paper's certificate reads.
    pub const PAPER_KEYS: [&'static str; 3] = ["eps_3d", "p_3d", "tau_2d"];
    /// The keys only the depth certificate reads.
    pub const DEPTH_KEYS: [&'static str; 12] = [
        "depth_eps",
        "depth_noise_a",
        "depth_noise_b",
        "depth_noise_c",
        "depth_k",
        "depth_bias",
        "p_depth",
        "tau_mask",
        "mask_band_px",
        "mask_skip_occluded",
        "mask_occluder_gap",
        "mask_floor",
    ];
}

impl crate::error::Ranged for CertificateParams {
    fn ranges(&self) -> Vec<crate::error::RangeCheck> {
        let unit = |x: f32| (0.0..=1.0).contains(&x);
        vec![
            ("eps_3d", self.eps_3d, self.eps_3d > 0.0, "> 0"),
            ("p_3d", self.p_3d, unit(self.p_3d), "in [0, 1]"),
            ("tau_2d", self.tau_2d, unit(self.tau_2d), "in [0, 1]"),
            ("depth_eps", self.depth_eps, self.depth_eps > 0.0, "> 0"),
            noise_check("depth_noise_a", self.depth_noise_a),
            noise_check("depth_noise_b", self.depth_noise_b),
            noise_check("depth_noise_c", self.depth_noise_c),
            ("depth_k", self.depth_k, self.depth_k >= 0.0, ">= 0"),
            ("depth_bias", self.depth_bias, self.depth_bias > 0.0, "> 0"),
            ("p_depth", self.p_depth, unit(self.p_depth), "in [0, 1]"),
            ("tau_mask", self.tau_mask, unit(self.tau_mask), "in [0, 1]"),
            (
                "mask_band_px",
                self.mask_band_px as f32,
                self.mask_band_px <= MAX_MASK_BAND_PX,
                "an integer in [0, 8]",
            ),
            (
                "mask_floor",
                self.mask_floor,
                unit(self.mask_floor),
                "in [0, 1]",
            ),
        ]
    }
}

/// The widest boundary band `mask_band_px` may ask for (the GPU kernel scans a square of
/// side 2·band + 1 around each mask pixel off the silhouette).
pub const MAX_MASK_BAND_PX: u32 = 8;

fn no_noise() -> NoiseModel {
    NoiseModel::ZERO
}

/// A noise term: unset, or finite and ≥ 0 (a check of [`CertificateParams::validate`]).
fn noise_check(name: &'static str, term: Option<f32>) -> crate::error::RangeCheck {
    let v = term.unwrap_or(0.0);
    (name, v, v >= 0.0, ">= 0 mm (or unset: auto)")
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

#[cfg(test)]
mod tests {
    use super::cert3d::explained_points;
    use super::*;
    use crate::model::{CadModelOptions, Mesh};
    use glam::Mat3;

    /// A 100 mm cube centred on the model origin, its corners as keypoints.
    fn cube() -> CadModel {
        let v: Vec<Vec3> = (0..8)
            .map(|i| {
                let c = |bit: u32| if i & bit == 0 { -50.0 } else { 50.0 };
                Vec3::new(c(1), c(2), c(4))
            })
            .collect();
        let faces = [
            [0, 1, 3, 2],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 3, 7, 5],
        ];
        let triangles = faces
            .iter()
            .flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]])
            .collect();
        let options = CadModelOptions {
            keypoints: Some(v.clone()),
            ..Default::default()
        };
        CadModel::new(
            1,
            Mesh {
                vertices: v,
                triangles,
            },
            options,
            "cube",
        )
        .unwrap()
    }

    #[test]
    fn certify_needs_both_certificates_and_measures_in_units_of_d() {
        let model = cube();
        let d = model.diameter;
        assert!((d - 100.0 * 3f32.sqrt()).abs() < 1e-3);
        let k = [600.0, 0.0, 319.5, 0.0, 600.0, 239.5, 0.0, 0.0, 1.0];
        let camera = Camera::from_k(k, 640, 480);
        let pose = Pose::new(Mat3::IDENTITY, Vec3::new(0.0, 0.0, 600.0));
        let params = CertificateParams::default();
        // Samples of the face towards the camera (z = −50), away from its edges: the nearest
        // sample of such a sample moved by o along the normal is the sample itself, o away.
        let front: Vec<Vec3> = model
            .certificate_samples_normalized
            .iter()
            .map(|s| *s * d)
            .filter(|s| (s.z + 50.0).abs() < 1e-3 && s.x.abs() < 30.0 && s.y.abs() < 30.0)
            .map(|s| pose.transform_point(s))
            .collect();
        let n = front.len() as u32;
        assert!(n > 100, "{n}");
        let moved = |o: f32| -> Vec<Vec3> { front.iter().map(|x| *x - Vec3::Z * o * d).collect() };
        let mut pairs = 0;
        let eps = params.eps_3d;
        assert_eq!(
            explained_points(&model, &moved(0.0), &pose, eps, &mut pairs),
            n
        );
        assert_eq!(
            explained_points(&model, &moved(0.03), &pose, eps, &mut pairs),
            n
        );
        assert_eq!(
            explained_points(&model, &moved(0.05), &pose, eps, &mut pairs),
            0
        );
        assert_eq!(
            explained_points(&model, &moved(0.05), &pose, 0.06, &mut pairs),
            n
        );
        assert!(pairs >= 4 * n as u64);
        // Half of the cloud explained.
        let mut half = moved(0.0);
        half.truncate((n / 2) as usize);
        half.extend(moved(0.05).into_iter().take((n - n / 2) as usize));
        assert_eq!(
            certificate_3d(&model, &half, &pose, &params),
            params.decide_3d(n / 2, n)
        );

        // A mask equal to the rendered silhouette: everything certifies.
        let mut full = MaskRegion::empty(0, 0, 640, 480);
        rasterize_silhouette(&model.mesh, &pose, &camera, &mut full);
        assert!(full.count() > 1000);
        let points = moved(0.0);
        let c = certify(&model, &camera, &full, &points, &pose, &params);
        assert_eq!(
            (c.frac3d, c.oc3d, c.ratio2d, c.oc2d, c.oc),
            (1.0, true, 1.0, true, true)
        );
        assert_eq!((c.points, c.mask_pixels), (n, full.count()));
        // A mask beside the object: the 3D certificate alone is not enough.
        let mut beside = MaskRegion::empty(0, 0, 20, 20);
        for v in 0..20 {
            for u in 0..20 {
                beside.set(u, v);
            }
        }
        let c = certify(&model, &camera, &beside, &points, &pose, &params);
        assert!(c.oc3d && !c.oc2d && !c.oc && c.ratio2d == 0.0, "{c:?}");
        assert_eq!(c.mask_pixels, 400);
        // Points off the surface: the 2D certificate alone is not enough.
        let c = certify(&model, &camera, &full, &moved(0.05), &pose, &params);
        assert!(!c.oc3d && c.oc2d && !c.oc && c.frac3d == 0.0, "{c:?}");
        // An empty mask or an empty cloud certifies nothing.
        let empty = MaskRegion::empty(0, 0, 0, 0);
        assert!(!certify(&model, &camera, &empty, &points, &pose, &params).oc);
        assert!(!certify(&model, &camera, &full, &[], &pose, &params).oc);
    }

    #[test]
    fn decisions_at_and_around_the_thresholds() {
        let p = CertificateParams::default();
        assert_eq!((p.p_3d, p.tau_2d), (0.9, 0.9));
        // 3D: frac ≥ p certifies, the bound included.
        assert_eq!(p.decide_3d(9, 10), (0.9, true));
        assert_eq!(p.decide_3d(10, 10), (1.0, true));
        assert_eq!(p.decide_3d(8, 10), (0.8, false));
        assert_eq!(p.decide_3d(3, 4), (0.75, false));
        assert_eq!(p.decide_3d(0, 0), (0.0, false));
        // 2D: ratio > τ certifies, the bound excluded.
        assert_eq!(p.decide_2d(9, 10), (0.9, false));
        assert_eq!(p.decide_2d(19, 20), (0.95, true));
        assert_eq!(p.decide_2d(20, 20), (1.0, true));
        assert_eq!(p.decide_2d(3, 4), (0.75, false));
        assert_eq!(p.decide_2d(0, 0), (0.0, false));
        // p = 0 certifies any non-empty cloud, τ = 0 any overlap.
        let lax = CertificateParams {
            p_3d: 0.0,
            tau_2d: 0.0,
            ..p
        };
        assert_eq!(lax.decide_3d(0, 5), (0.0, true));
        assert_eq!(lax.decide_2d(0, 5), (0.0, false));
        assert_eq!(lax.decide_2d(1, 5), (0.2, true));
    }

    #[test]
    fn thresholds_out_of_range_are_errors_naming_the_field() {
        let d = CertificateParams::default();
        assert!(d.validate("t").is_ok());
        // The ends of p, τ ∈ [0, 1] are allowed.
        for (p_3d, tau_2d) in [(0.0, 1.0), (1.0, 0.0)] {
            let ends = CertificateParams { p_3d, tau_2d, ..d };
            assert!(ends.validate("t").is_ok(), "{ends:?}");
        }
        for (field, bad) in [
            ("eps_3d", CertificateParams { eps_3d: 0.0, ..d }),
            ("eps_3d", CertificateParams { eps_3d: -0.01, ..d }),
            (
                "eps_3d",
                CertificateParams {
                    eps_3d: f32::INFINITY,
                    ..d
                },
            ),
            (
                "eps_3d",
                CertificateParams {
                    eps_3d: f32::NAN,
                    ..d
                },
            ),
            ("p_3d", CertificateParams { p_3d: 1.01, ..d }),
            ("p_3d", CertificateParams { p_3d: -0.01, ..d }),
            ("tau_2d", CertificateParams { tau_2d: 1.5, ..d }),
            (
                "tau_2d",
                CertificateParams {
                    tau_2d: f32::NAN,
                    ..d
                },
            ),
        ] {
            let err = bad.validate("obj_id 7").unwrap_err().to_string();
            assert!(
                err.contains("obj_id 7") && err.contains(field),
                "{field}: {err}"
            );
        }
    }
}
