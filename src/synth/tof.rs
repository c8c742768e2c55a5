//! A time-of-flight-like RGB-D sensor (`--sensor tof`) whose noise grows with depth **and** with
//! the incidence angle, stored in whole millimetres: a sensor unlike the others, to check that
//! the depth certificate's `auto` noise ([`crate::scene::depth_noise`]) holds where σ is not a
//! function of depth alone. Per pixel with rendered depth z, in this order:
//! 1. random dropout with probability [`Tof::dropout`] (2 %);
//! 2. at a depth discontinuity (as [`super::depth_image::at_discontinuity`]) missing with probability
//!    [`Tof::edge_drop`] (50 %), else with probability [`Tof::flying`] (10 %) a flying pixel
//!    halfway between the nearest and farthest depth of its 3×3 neighbourhood;
//! 3. Gaussian noise σ = (c + a·z²)·(1 + k·tan²θ) with θ the angle between the view ray and the
//!    surface normal (from the rendered depth of the 4-neighbours, θ ≤ 75°): c = 0.5 mm,
//!    a = 3e-6 /mm, k = 0.5 (1.25 mm head-on at 0.5 m, 3.5 mm at 1 m, ×1.5 at 45°);
//! 4. quantization to whole millimetres, whatever the dataset's `depth_scale` (the stored value
//!    is a multiple of 1 mm / `depth_scale`).
//!
//! Four random numbers are drawn for every pixel, so the stream does not depend on content.

use super::depth_image::{at_discontinuity, depth_span, quantize, SensedDepth, EDGE_JUMP_MM};
use crate::math::Rng;
use crate::scene::Camera;

/// Parameters of the time-of-flight-like sensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tof {
    /// c in σ = (c + a·z²)·(1 + k·tan²θ), mm.
    pub noise_c: f32,
    /// a in σ = (c + a·z²)·(1 + k·tan²θ), 1/mm.
    pub noise_a: f32,
    /// k in σ = (c + a·z²)·(1 + k·tan²θ).
    pub incidence_k: f32,
    /// The largest incidence angle the noise model uses, degrees.
    pub max_incidence_deg: f32,
    pub dropout: f32,
    pub edge_drop: f32,
    pub flying: f32,
}

impl Default for Tof {
    fn default() -> Self {
        Tof {
            noise_c: 0.5,
            noise_a: 3e-6,
            incidence_k: 0.5,
            max_incidence_deg: 75.0,
            dropout: 0.02,
            edge_drop: 0.5,
            flying: 0.1,
        }
    }
}

impl Tof {
    /// σ at depth `z` (mm) seen at `cos_theta` = cos of the incidence angle.
    pub fn sigma(&self, z: f32, cos_theta: f32) -> f32 {
        let c = cos_theta.max(self.max_incidence_deg.to_radians().cos());
        let tan2 = (1.0 - c * c) / (c * c);
        (self.noise_c + self.noise_a * z * z) * (1.0 + self.incidence_k * tan2)
    }
}

/// cos of the incidence angle at (u, v): the view ray against the normal of the surface through
/// the back-projected 4-neighbours (one-sided where a neighbour is missing or across a jump);
/// 1 where no normal can be formed.
fn cos_incidence(depth_mm: &[f32], camera: &Camera, w: usize, h: usize, u: usize, v: usize) -> f32 {
    let z = depth_mm[v * w + u];
    let point = |uu: usize, vv: usize| {
        let z = depth_mm[vv * w + uu];
        glam::Vec3::new(
            (uu as f32 - camera.cx) * z / camera.fx,
            (vv as f32 - camera.cy) * z / camera.fy,
            z,
        )
    };
    let usable = |uu: usize, vv: usize| {
        let zn = depth_mm[vv * w + uu];
        zn > 0.0 && (zn - z).abs() <= EDGE_JUMP_MM
    };
    let centre = point(u, v);
    let du = match (u + 1 < w && usable(u + 1, v), u > 0 && usable(u - 1, v)) {
        (true, _) => point(u + 1, v) - centre,
        (false, true) => centre - point(u - 1, v),
        _ => return 1.0,
    };
    let dv = match (v + 1 < h && usable(u, v + 1), v > 0 && usable(u, v - 1)) {
        (true, _) => point(u, v + 1) - centre,
        (false, true) => centre - point(u, v - 1),
        _ => return 1.0,
    };
    let n = du.cross(dv);
    if n.length_squared() == 0.0 {
        return 1.0;
    }
    (n.normalize().dot(centre.normalize())).abs()
}

/// Senses `depth_mm` (0 where nothing is hit) seen by `camera`.
pub fn sense_tof(
    p: &Tof,
    depth_mm: &[f32],
    camera: &Camera,
    depth_scale: f32,
    rng: &mut Rng,
) -> SensedDepth {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut out = SensedDepth {
        values: vec![0u16; w * h],
        ..SensedDepth::default()
    };
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let z = depth_mm[i];
            let drop = rng.f32();
            let edge = rng.f32();
            let fly = rng.f32();
            let noise = rng.normal();
            if z <= 0.0 {
                continue;
            }
            if drop < p.dropout {
                out.missing += 1;
                continue;
            }
            let mut sensed = z;
            if at_discontinuity(depth_mm, w, h, u, v) {
                if edge < p.edge_drop {
                    out.missing += 1;
                    continue;
                }
                if fly < p.flying {
                    let (near, far) = depth_span(depth_mm, w, h, u, v);
                    sensed = 0.5 * (near + far);
                    out.flying += 1;
                }
            }
            let sigma = p.sigma(z, cos_incidence(depth_mm, camera, w, h, u, v));
            let mm = (sensed + noise * sigma).round().max(1.0);
            out.values[i] = quantize(mm, depth_scale);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        Camera {
            fx: 600.0,
            fy: 600.0,
            cx: 32.0,
            cy: 24.0,
            width: 64,
            height: 48,
        }
    }

    #[test]
    fn noise_grows_with_incidence_and_depth_is_whole_millimetres() {
        let p = Tof::default();
        assert!((p.sigma(1000.0, 1.0) - 3.5).abs() < 1e-5);
        assert!((p.sigma(1000.0, 45f32.to_radians().cos()) - 5.25).abs() < 1e-4);
        // Beyond the clip angle the noise stops growing.
        assert_eq!(
            p.sigma(1000.0, 0.0),
            p.sigma(1000.0, 75f32.to_radians().cos())
        );
        let cam = camera();
        // A plane z = 800 + 0.5·y: tilted about the x axis.
        let mut depth = vec![0.0f32; 64 * 48];
        for v in 0..48 {
            for u in 0..64 {
                let y = (v as f32 - cam.cy) / cam.fy;
                depth[v * 64 + u] = 800.0 / (1.0 - 0.5 * y);
            }
        }
        let c = cos_incidence(&depth, &cam, 64, 48, 32, 24);
        // The normal of z = 800 + 0.5·y is (0, −0.5, 1)/|·|; the centre ray is the z axis.
        assert!((c - 1.0 / 1.25f32.sqrt()).abs() < 1e-3, "{c}");
        let sensed = sense_tof(&p, &depth, &cam, 0.1, &mut Rng::new(3));
        assert!(sensed.values.iter().all(|&v| v == 0 || v % 10 == 0));
        let kept = sensed.values.iter().filter(|&&v| v > 0).count();
        assert!(kept > 64 * 48 * 9 / 10, "{kept}");
    }
}
