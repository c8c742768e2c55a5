//! OpenCV pinhole camera (x right, y down, z forward). Pixel (u, v) has its centre at the
//! integer coordinates (u, v), bop_toolkit's back-projection convention; rasterization samples
//! coverage at the same centres, so back-projected points and rendered masks agree.

use glam::{Vec2, Vec3};

/// Intrinsics and image size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: u32,
    pub height: u32,
}

impl Camera {
    /// `K = [[fx,0,cx],[0,fy,cy],[0,0,1]]` row-major, as in `scene_camera.json`.
    /// The one check of a camera matrix, for `scene_camera.json` and Python's `K` alike: a
    /// pinhole matrix `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]` (skew at most 1e-6·fx) with
    /// fx, fy > 0, finite, and, given the image size, the principal point inside the image.
    /// The error says what is wrong, for the caller to prefix with the file or argument.
    pub fn check_k(k: &[f32; 9], size: Option<(u32, u32)>) -> std::result::Result<(), String> {
        if k.iter().any(|x| !x.is_finite()) {
            return Err(format!("not finite (got {k:?})"));
        }
        let pinhole = k[1].abs() <= 1e-6 * k[0].abs()
            && k[3] == 0.0
            && k[6] == 0.0
            && k[7] == 0.0
            && k[8] == 1.0;
        if !(pinhole && k[0] > 0.0 && k[4] > 0.0) {
            return Err(format!(
                "not a pinhole matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 (got {k:?})"
            ));
        }
        if let Some((w, h)) = size {
            if !((0.0..=w as f32).contains(&k[2]) && (0.0..=h as f32).contains(&k[5])) {
                return Err(format!(
                    "principal point ({}, {}) lies outside the {w}×{h} (W×H) image",
                    k[2], k[5]
                ));
            }
        }
        Ok(())
    }

    pub fn from_k(k: [f32; 9], width: u32, height: u32) -> Self {
        Camera {
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            width,
            height,
        }
    }

    pub fn k(&self) -> [f32; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }

    /// Pixel coordinates of a camera-frame point (z must be > 0).
    #[inline]
    pub fn project(&self, p: Vec3) -> Vec2 {
        Vec2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }

    /// The camera-frame point seen at pixel (u, v) with depth z.
    #[inline]
    pub fn back_project(&self, u: f32, v: f32, z: f32) -> Vec3 {
        Vec3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }

    /// Direction through pixel centre (u, v), scaled so that its z is 1 (ray parameter = depth).
    #[inline]
    pub fn ray_direction(&self, u: f32, v: f32) -> Vec3 {
        Vec3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }
}
