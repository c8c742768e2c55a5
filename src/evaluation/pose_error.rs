//! The BOP19 pose errors (Hodaň et al., BOP challenge 2019), as bop_toolkit's `pose_error`
//! defines them, computed in f64 from the f32 poses and vertices:
//! - MSSD: the maximum distance between model vertices at the estimate and at the ground truth,
//!   minimised over the object's symmetries (mm);
//! - MSPD: the same on their projections into the image (px);
//! - VSD: the visible surface discrepancy for each misalignment tolerance τ, from the depth
//!   renders of the model at both poses and the test depth, with the `bop19` visibility masks
//!   (pixels without test depth count as visible).
//!
//! The renders come from the caller ([`crate::certificate::depth::render_depth`] over the whole
//! image): a ground-truth render is shared by every estimate of its instance.

use glam::{DMat3, DVec3, Vec3};

use crate::math::Pose;
use crate::model::symmetry::Symmetry;
use crate::scene::Camera;

/// A pose in f64: x ↦ R x + t (mm).
#[derive(Clone, Copy, Debug)]
pub struct PoseD {
    pub r: DMat3,
    pub t: DVec3,
}

impl From<&Pose> for PoseD {
    fn from(p: &Pose) -> Self {
        PoseD {
            r: p.rotation.as_dmat3(),
            t: p.translation.as_dvec3(),
        }
    }
}

impl PoseD {
    /// A pose from a row-major rotation and a translation as stored (not re-orthonormalised:
    /// bop_toolkit uses the matrix as written).
    pub fn from_rows(r: &[f32; 9], t: &[f32; 3]) -> Self {
        let m = |i: usize| r[i] as f64;
        PoseD {
            r: DMat3::from_cols(
                DVec3::new(m(0), m(3), m(6)),
                DVec3::new(m(1), m(4), m(7)),
                DVec3::new(m(2), m(5), m(8)),
            ),
            t: DVec3::new(t[0] as f64, t[1] as f64, t[2] as f64),
        }
    }

    #[inline]
    fn apply(&self, p: DVec3) -> DVec3 {
        self.r * p + self.t
    }

    /// The ground truth seen through symmetry `s`: x ↦ R (Rs x + ts) + t.
    fn through(&self, s: &Symmetry) -> PoseD {
        PoseD {
            r: self.r * s.r,
            t: self.r * s.t + self.t,
        }
    }
}

/// MSSD (mm) of `est` against `gt` over `pts` (model frame, mm), minimum over `syms`.
pub fn mssd(est: &PoseD, gt: &PoseD, pts: &[Vec3], syms: &[Symmetry]) -> f64 {
    let moved: Vec<DVec3> = pts.iter().map(|p| est.apply(p.as_dvec3())).collect();
    syms.iter()
        .map(|s| {
            let g = gt.through(s);
            pts.iter()
                .zip(&moved)
                .map(|(p, e)| (*e - g.apply(p.as_dvec3())).length())
                .fold(0.0, f64::max)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Pinhole intrinsics in f64.
#[derive(Clone, Copy, Debug)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl From<&Camera> for Intrinsics {
    fn from(c: &Camera) -> Self {
        Intrinsics {
            fx: c.fx as f64,
            fy: c.fy as f64,
            cx: c.cx as f64,
            cy: c.cy as f64,
        }
    }
}

impl Intrinsics {
    #[inline]
    fn project(&self, p: DVec3) -> (f64, f64) {
        (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }
}

/// MSPD (px) of `est` against `gt` over `pts`, minimum over `syms`.
pub fn mspd(est: &PoseD, gt: &PoseD, k: &Intrinsics, pts: &[Vec3], syms: &[Symmetry]) -> f64 {
    let proj: Vec<(f64, f64)> = pts
        .iter()
        .map(|p| k.project(est.apply(p.as_dvec3())))
        .collect();
    syms.iter()
        .map(|s| {
            let g = gt.through(s);
            pts.iter()
                .zip(&proj)
                .map(|(p, e)| {
                    let q = k.project(g.apply(p.as_dvec3()));
                    ((e.0 - q.0).powi(2) + (e.1 - q.1).powi(2)).sqrt()
                })
                .fold(0.0, f64::max)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Whether the image discs of two spheres of `radius` centred at `a` and `b` overlap
/// (bop_toolkit's approximation, `misc.overlapping_sphere_projections`): VSD is 1 otherwise.
pub fn sphere_projections_overlap(radius: f64, a: DVec3, b: DVec3) -> bool {
    if a.z == 0.0 || b.z == 0.0 {
        return false;
    }
    let pa = (a / a.z).truncate();
    let pb = (b / b.z).truncate();
    (pa - pb).length() < radius * (1.0 / a.z + 1.0 / b.z)
}

/// Per pixel of an image, the factors that turn depth into distance from the camera centre:
/// distance = depth · √(((u − cx)/fx)² + ((v − cy)/fy)² + 1), as bop_toolkit's
/// `depth_im_to_dist_im_fast`.
pub struct DistanceFactors {
    pub width: u32,
    xs: Vec<f64>,
    ys: Vec<f64>,
}

impl DistanceFactors {
    pub fn new(k: &Intrinsics, width: u32, height: u32) -> Self {
        DistanceFactors {
            width,
            xs: (0..width).map(|u| (u as f64 - k.cx) / k.fx).collect(),
            ys: (0..height).map(|v| (v as f64 - k.cy) / k.fy).collect(),
        }
    }

    /// The distance of depth `d` (mm; 0 stays 0) at pixel (u, v).
    #[inline]
    pub fn distance_at(&self, u: u32, v: u32, d: f32) -> f64 {
        let d = d as f64;
        let (x, y) = (self.xs[u as usize] * d, self.ys[v as usize] * d);
        (x * x + y * y + d * d).sqrt()
    }

    /// The distance image of a row-major depth image (mm; 0 stays 0).
    pub fn distance(&self, depth: &[f32]) -> Vec<f64> {
        let w = self.width as usize;
        depth
            .iter()
            .enumerate()
            .map(|(i, &d)| self.distance_at((i % w) as u32, (i / w) as u32, d))
            .collect()
    }
}

/// VSD for each of `taus` (fractions of `diameter`, step cost) from the distance images of the
/// test depth, the ground-truth render and the estimate's render, with tolerance `delta` (mm).
pub fn vsd(
    dist_test: &[f64],
    dist_gt: &[f64],
    dist_est: &[f64],
    delta: f64,
    taus: &[f64],
    diameter: f64,
) -> Vec<f64> {
    let delta = delta as f32;
    let visible = |model: f64, test: f64| {
        model > 0.0 && ((model as f32 - test as f32) <= delta || test == 0.0)
    };
    let (mut union, mut inter) = (0usize, 0usize);
    let mut dists = Vec::new();
    for ((&t, &g), &e) in dist_test.iter().zip(dist_gt).zip(dist_est) {
        let vg = visible(g, t);
        let ve = visible(e, t) || (vg && e > 0.0);
        if vg || ve {
            union += 1;
        }
        if vg && ve {
            inter += 1;
            dists.push((g - e).abs() / diameter);
        }
    }
    if union == 0 {
        return vec![1.0; taus.len()];
    }
    let complement = (union - inter) as f64;
    taus.iter()
        .map(|&tau| {
            (dists.iter().filter(|&&d| d >= tau).count() as f64 + complement) / union as f64
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(angle_z: f64, t: DVec3) -> PoseD {
        PoseD {
            r: DMat3::from_rotation_z(angle_z),
            t,
        }
    }

    #[test]
    fn mssd_and_mspd_of_a_shift_and_under_a_symmetry() {
        let pts = [
            Vec3::new(10.0, 0.0, 0.0),
            Vec3::new(-10.0, 0.0, 0.0),
            Vec3::new(0.0, 5.0, 0.0),
        ];
        let gt = pose(0.0, DVec3::new(0.0, 0.0, 500.0));
        let est = pose(0.0, DVec3::new(3.0, 4.0, 500.0));
        let id = [Symmetry::IDENTITY];
        assert!((mssd(&est, &gt, &pts, &id) - 5.0).abs() < 1e-12);
        let k = Intrinsics {
            fx: 600.0,
            fy: 600.0,
            cx: 320.0,
            cy: 240.0,
        };
        // Every point at depth 500 moves by (3, 4) mm → 5 · 600 / 500 px.
        assert!((mspd(&est, &gt, &k, &pts, &id) - 6.0).abs() < 1e-9);
        // Turned by π about z: 20 mm off at ±x, unless a π symmetry about z is declared.
        let turned = pose(std::f64::consts::PI, gt.t);
        assert!((mssd(&turned, &gt, &pts[..2], &id) - 20.0).abs() < 1e-9);
        let flip = Symmetry {
            r: DMat3::from_rotation_z(std::f64::consts::PI),
            t: DVec3::ZERO,
        };
        assert!(mssd(&turned, &gt, &pts[..2], &[Symmetry::IDENTITY, flip]) < 1e-9);
    }

    #[test]
    fn vsd_counts_misaligned_and_unmatched_pixels() {
        // Four pixels: test depth sees the object at 1000 mm everywhere.
        let test = [1000.0, 1000.0, 1000.0, 0.0];
        let gt = [1000.0, 1000.0, 0.0, 1000.0];
        // The estimate: pixel 0 right, pixel 1 off by 20 mm, pixel 2 extra (visible), pixel 3 none.
        let est = [1000.0, 1020.0, 1000.0, 0.0];
        let e = vsd(&test, &gt, &est, 15.0, &[0.01, 0.05], 1000.0);
        // Union {0, 1, 2, 3} (3: gt visible, test depth missing); intersection {0, 1}.
        // τ = 0.01·D = 10 mm: pixel 1 costs 1 → (1 + 2) / 4; τ = 50 mm: (0 + 2) / 4.
        assert_eq!(e, vec![0.75, 0.5]);
        // An estimate hidden behind the test surface by more than δ is not visible there.
        let far = [1100.0, 1100.0, 0.0, 0.0];
        let e = vsd(&test, &gt, &far, 15.0, &[0.5], 1000.0);
        // Pixels 0 and 1 are visible at the estimate only through visib_gt ∧ est > 0; their
        // 100 mm = 0.1·D < τ = 0.5·D costs 0; pixel 3 (gt only) is the complement: 1 / 3.
        assert!((e[0] - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(
            vsd(&[0.0; 2], &[0.0; 2], &[0.0; 2], 15.0, &[0.1], 100.0),
            vec![1.0]
        );
    }

    #[test]
    fn distance_factors_turn_depth_into_ray_length() {
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 0.0,
            cy: 0.0,
        };
        let f = DistanceFactors::new(&k, 2, 1);
        let d = f.distance(&[50.0, 100.0]);
        assert_eq!(d[0], 50.0);
        assert!((d[1] - (100.0f64 * 100.0 + 1.0).sqrt()).abs() < 1e-12);
        assert!(sphere_projections_overlap(
            10.0,
            DVec3::new(0.0, 0.0, 100.0),
            DVec3::new(5.0, 0.0, 100.0)
        ));
        assert!(!sphere_projections_overlap(
            10.0,
            DVec3::new(0.0, 0.0, 100.0),
            DVec3::new(30.0, 0.0, 100.0)
        ));
    }
}
