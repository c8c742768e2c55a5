//! Overlay pictures for inspecting certificates by eye (PNG):
//! - background: the depth image in grey (near = bright; black where depth is missing);
//! - the detected mask M tinted green;
//! - the outline of the posed CAD silhouette before correction in red, after in cyan;
//! - observed points: inliers of the corrected pose (NN distance < the inlier radius) yellow,
//!   outliers magenta.

use std::io::Cursor;
use std::path::Path;

use glam::Vec3;
use image::{ImageFormat, Rgb, RgbImage};

use crate::certificate::rasterize_silhouette;
use crate::error::{Error, Result};
use crate::math::Pose;
use crate::model::CadModel;
use crate::scene::{Camera, MaskRegion};

/// What one overlay shows.
pub struct Overlay<'a> {
    pub camera: &'a Camera,
    /// Full-image depth in mm (0 = missing), row-major; `None` → dark background.
    pub depth: Option<&'a [f32]>,
    pub mask: &'a MaskRegion,
    pub points: &'a [Vec3],
    pub model: &'a CadModel,
    pub before: &'a Pose,
    pub after: &'a Pose,
    /// Points within this distance (mm) of the corrected model are drawn as inliers.
    pub inlier_radius_mm: f32,
}

fn blend(p: &mut Rgb<u8>, c: [u8; 3], alpha: f32) {
    for k in 0..3 {
        p.0[k] = (p.0[k] as f32 * (1.0 - alpha) + c[k] as f32 * alpha) as u8;
    }
}

fn draw_outline(img: &mut RgbImage, silhouette: &MaskRegion, color: [u8; 3]) {
    let (w, h) = (img.width(), img.height());
    for (u, v) in silhouette.pixels() {
        let edge = u == 0
            || v == 0
            || u + 1 >= w
            || v + 1 >= h
            || !silhouette.get(u - 1, v)
            || !silhouette.get(u + 1, v)
            || !silhouette.get(u, v - 1)
            || !silhouette.get(u, v + 1);
        if edge && u < w && v < h {
            img.put_pixel(u, v, Rgb(color));
        }
    }
}

/// Renders the overlay as an image.
pub fn render_overlay(o: &Overlay<'_>) -> RgbImage {
    let (w, h) = (o.camera.width, o.camera.height);
    let mut img = RgbImage::from_pixel(w, h, Rgb([24, 24, 24]));
    if let Some(depth) = o.depth {
        let valid = depth.iter().copied().filter(|z| *z > 0.0);
        let (lo, hi) = valid.fold((f32::INFINITY, 0.0f32), |(a, b), z| (a.min(z), b.max(z)));
        let span = (hi - lo).max(1.0);
        for (i, z) in depth.iter().enumerate() {
            if *z > 0.0 {
                let g = (230.0 - 180.0 * (z - lo) / span) as u8;
                img.put_pixel(i as u32 % w, i as u32 / w, Rgb([g, g, g]));
            } else {
                img.put_pixel(i as u32 % w, i as u32 / w, Rgb([0, 0, 0]));
            }
        }
    }
    for (u, v) in o.mask.pixels() {
        if u < w && v < h {
            blend(img.get_pixel_mut(u, v), [40, 200, 60], 0.35);
        }
    }
    for (pose, color) in [(o.before, [230, 40, 40]), (o.after, [40, 220, 255])] {
        let mut s = MaskRegion::empty(0, 0, w, h);
        rasterize_silhouette(&o.model.mesh, pose, o.camera, &mut s);
        draw_outline(&mut img, &s, color);
    }
    let index = o.model.certificate_index();
    let inv_d = 1.0 / o.model.diameter;
    let r = o.inlier_radius_mm * inv_d;
    let mut pairs = 0;
    for x in o.points {
        if x.z <= 0.0 {
            continue;
        }
        let q = o.after.inverse_transform_point(*x) * inv_d;
        let inlier = index
            .nearest_one_with_max_dist(q, r, &mut pairs)
            .distance_sq
            < r * r;
        let p = o.camera.project(*x);
        let (u, v) = (p.x.round(), p.y.round());
        if u >= 0.0 && v >= 0.0 && (u as u32) < w && (v as u32) < h {
            let c = if inlier {
                [250, 230, 40]
            } else {
                [255, 0, 200]
            };
            img.put_pixel(u as u32, v as u32, Rgb(c));
        }
    }
    img
}

/// Writes the overlay to `path` as PNG, atomically.
pub fn write_overlay(path: &Path, o: &Overlay<'_>) -> Result<()> {
    let img = render_overlay(o);
    let mut bytes = Vec::new();
    img.write_to(&mut Cursor::new(&mut bytes), ImageFormat::Png)
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            source: e,
        })?;
    crate::io::write_atomic(path, &bytes)
}
