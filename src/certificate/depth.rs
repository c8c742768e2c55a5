//! The depth certificate (`--certificate depth`, beyond the paper): tells a wrong pose from a
//! wrong mask by comparing the posed model's rendered depth with the observed depth image, as
//! BOP's visible-surface discrepancy does, instead of trusting every mask pixel.
//!
//! Each pixel the posed model covers (z-buffered, perspective-correct depth z_r) is, against
//! the observed depth z_o and the tolerance τ(z_r) = ε·D + k·σ_z(z_r), where σ_z(z) = c + b·z +
//! a·z² is the sensor's noise: set in the parameters, or by default (`auto`) estimated from the
//! run's depth images without labels ([`crate::scene::depth_noise`]):
//!
//! - *agree*: |z_o − z_r| ≤ τ — the surface is where the pose puts it;
//! - *occluded*: z_o < z_r − τ — something lies in front: no evidence either way;
//! - *violation*: z_o > z_r + τ — the sensor sees through space the object would fill:
//!   evidence against the pose;
//! - *missing*: z_o = 0 — no evidence.
//!
//! Certified when (i) agree / (agree + violation) ≥ p_depth, with at least one visible pixel,
//! and the mean residual z_o − z_r over the agreeing pixels is within depth_bias·D (a pose
//! shifted along the view by less than τ agrees pixel by pixel, but not on average), and (ii)
//! the pose explains the detection: of the mask pixels with depth, a fraction ≥ τ_mask of
//! those that count is *agree*, and the agreeing ones are at least mask_floor of them all.
//! Two kinds of mask pixel do not count, being no evidence against the pose:
//!
//! - *band*: off the rendered silhouette by at most `mask_band_px` pixels (Chebyshev): the
//!   detector's boundary error, which on small or thin objects is much of the mask;
//! - *occluded* (`mask_skip_occluded`): something lies in front of the posed model there, by
//!   more than τ + `mask_occluder_gap`·D — typically a mask that bled onto the occluder — as
//!   test (i) treats such pixels. The gap keeps a wrong pose's own error out: turned or pushed
//!   back, it has the true surface just in front of it.
//!
//! The rest off the rendered surface are mask errors, not pose errors, up to 1 − τ_mask (0.5
//! by default, against the paper's 2D test that allows 0.1). A pose pushed behind the truth
//! renders behind the observed surface: its mask pixels are occluded and set aside, but then
//! almost none agree, and the floor fails it; one that swings into free space fails (i).
//! `mask_band_px` = 0, `mask_skip_occluded` = false and `mask_floor` = 0 give the first
//! version's test (ii), where every mask pixel with depth counted.
//!
//! In the [`super::Certificate`] record, `frac3d` holds the agreement fraction (i), `ratio2d`
//! the mask fraction (ii).

use glam::Vec2;

use super::raster::{covered_spans, covers, edge, spans_apply, ProjectedMesh, SPAN_MIN_WIDTH};
use crate::math::Pose;
use crate::model::CadModel;
use crate::scene::{Camera, DepthMap, MaskRegion};

/// Pixel counts of one pose against one observation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DepthCounts {
    /// Pixels the posed model covers.
    pub rendered: u32,
    pub agree: u32,
    pub occluded: u32,
    pub violation: u32,
    pub missing: u32,
    /// Mask pixels with observed depth, and those of them that agree.
    pub mask_with_depth: u32,
    pub mask_agree: u32,
    /// Mask pixels with depth where the render is occluded by more than the occluder gap
    /// (something in front), and those off the render within the boundary band (see the
    /// module docs).
    pub mask_occluded: u32,
    pub mask_band: u32,
    /// Σ (z_o − z_r) over the agreeing pixels, in 1/16 mm (integers: the GPU sums them with
    /// atomics and stays deterministic).
    pub residual_q: i64,
}

/// Residuals are summed in units of 1/`RESIDUAL_SCALE` mm.
pub const RESIDUAL_SCALE: f32 = 16.0;

/// One residual in those units, rounded half up (the GPU rounds the same way).
#[inline]
pub fn quantize_residual(r: f32) -> i64 {
    (r * RESIDUAL_SCALE + 0.5).floor() as i64
}

/// The z-buffer of `model` at `pose` over `[u0, u0+w) × [v0, v0+h)`, row-major, mm (0 where
/// nothing is rendered). Triangles with a vertex at z ≤ [`NEAR_PLANE_MM`](super::NEAR_PLANE_MM) are skipped, as in
/// the silhouette raster; a pixel is covered by the same rule.
pub fn render_depth(
    model: &CadModel,
    pose: &Pose,
    camera: &Camera,
    region: (u32, u32, u32, u32),
) -> Vec<f32> {
    z_buffer_of(&ProjectedMesh::new(&model.mesh, pose, camera), region)
}

/// [`render_depth`] of a mesh already projected (the certificate's region comes from the
/// same projection), compiled for the widest instruction set this CPU runs.
fn z_buffer_of(projected: &ProjectedMesh, (u0, v0, w, h): (u32, u32, u32, u32)) -> Vec<f32> {
    let mut z = vec![0.0f32; w as usize * h as usize];
    if w == 0 || h == 0 {
        return z;
    }
    crate::math::isa::with_wide_simd(
        #[inline(always)]
        || z_buffer(projected, (u0, v0, w, h), &mut z),
    );
    z
}

/// The body of [`z_buffer_of`], inlined into each instruction set's copy.
#[inline(always)]
fn z_buffer(projected: &ProjectedMesh, (u0, v0, w, h): (u32, u32, u32, u32), z: &mut [f32]) {
    let (lo, hi) = (
        (u0 as f32, v0 as f32),
        ((u0 + w - 1) as f32, (v0 + h - 1) as f32),
    );
    if !projected.reaches(lo, hi) {
        return;
    }
    for i in 0..projected.triangles() {
        let Some(p) = projected.triangle(i) else {
            continue;
        };
        let t = p.map(|p| p.truncate());
        let area = edge(t[0], t[1], t[2]);
        if area == 0.0 {
            continue;
        }
        let min = t[0].min(t[1]).min(t[2]);
        let max = t[0].max(t[1]).max(t[2]);
        let ua = min.x.ceil().max(u0 as f32);
        let va = min.y.ceil().max(v0 as f32);
        let ub = max.x.floor().min((u0 + w - 1) as f32);
        let vb = max.y.floor().min((v0 + h - 1) as f32);
        if ua > ub || va > vb {
            continue;
        }
        let inv = [1.0 / p[0].z, 1.0 / p[1].z, 1.0 / p[2].z];
        let mut shade = |u: u32, v: u32| {
            let q = Vec2::new(u as f32, v as f32);
            let l0 = edge(t[1], t[2], q) / area;
            let l1 = edge(t[2], t[0], q) / area;
            let l2 = 1.0 - l0 - l1;
            let zr = 1.0 / (l0 * inv[0] + l1 * inv[1] + l2 * inv[2]);
            let cell = &mut z[((v - v0) * w + (u - u0)) as usize];
            if *cell == 0.0 || zr < *cell {
                *cell = zr;
            }
        };
        let (ua, ub) = (ua as u32, ub as u32);
        // Wide boxes row by row as spans (the same pixels as `covers`; a pixel in both spans
        // is shaded twice to the same depth).
        let spans = ub - ua + 1 >= SPAN_MIN_WIDTH && spans_apply(&t);
        for v in va as u32..=vb as u32 {
            if spans {
                // Plain loops: a `for_each` is a generic function of its own, compiled at the
                // baseline outside the wide copy.
                for (l, r) in covered_spans(&t, v, ua, ub).into_iter().flatten() {
                    for u in l..=r {
                        shade(u, v);
                    }
                }
            } else {
                for u in ua..=ub {
                    if covers(&t, Vec2::new(u as f32, v as f32)) {
                        shade(u, v);
                    }
                }
            }
        }
    }
}

/// The image rectangle `(u0, v0, w, h)` the posed model can cover: the bounding box of its
/// projected vertices in front of the near plane, clipped to the image (empty when none).
pub fn render_region(model: &CadModel, pose: &Pose, camera: &Camera) -> (u32, u32, u32, u32) {
    ProjectedMesh::new(&model.mesh, pose, camera).image_region(camera)
}

/// The rectangle the certificate classifies: [`render_region`] grown by `band` pixels on
/// every side (the boundary band of test (ii)), clipped to the image; empty when the render
/// is.
pub fn certificate_region(
    model: &CadModel,
    pose: &Pose,
    camera: &Camera,
    band: u32,
) -> (u32, u32, u32, u32) {
    grown(render_region(model, pose, camera), band, camera)
}

/// `region` grown by `band` pixels on every side, clipped to the image (empty stays empty).
fn grown((u0, v0, w, h): (u32, u32, u32, u32), band: u32, camera: &Camera) -> (u32, u32, u32, u32) {
    if w == 0 || h == 0 || band == 0 {
        return (u0, v0, w, h);
    }
    let (a, b) = (u0.saturating_sub(band), v0.saturating_sub(band));
    let c = (u0 + w + band).min(camera.width);
    let d = (v0 + h + band).min(camera.height);
    (a, b, c - a, d - b)
}

/// Whether a rendered pixel lies within `band` pixels (Chebyshev) of pixel `(x, y)` of the
/// row-major z-buffer `zr` of width `w` (the GPU kernel scans the same square).
pub fn near_render(zr: &[f32], w: u32, x: u32, y: u32, band: u32) -> bool {
    let h = zr.len() as u32 / w.max(1);
    let (ya, yb) = (y.saturating_sub(band), (y + band).min(h.saturating_sub(1)));
    let (xa, xb) = (x.saturating_sub(band), (x + band).min(w.saturating_sub(1)));
    (ya..=yb).any(|yy| {
        zr[(yy * w + xa) as usize..=(yy * w + xb) as usize]
            .iter()
            .any(|&z| z > 0.0)
    })
}

/// The tolerance's terms `[ε·D + k·c, k·b, k·a]`: τ(z) = ε·D + k·σ_z(z) with
/// σ_z(z) = c + b·z + a·z² ([`super::CertificateParams::noise`]), mm.
pub fn tolerance(model: &CadModel, params: &super::CertificateParams) -> [f32; 3] {
    let noise = params.noise();
    let k = params.depth_k;
    [
        params.depth_eps * model.diameter + k * noise.c,
        k * noise.b,
        k * noise.a,
    ]
}

/// How far beyond τ an occluder of test (ii) lies in front of the render, mm
/// (`mask_occluder_gap`·D).
pub fn occluder_gap(model: &CadModel, params: &super::CertificateParams) -> f32 {
    params.mask_occluder_gap * model.diameter
}

/// τ(z) from the terms of [`tolerance`] (the GPU kernel evaluates it in this order).
#[inline]
pub fn tolerance_at(terms: &[f32; 3], z: f32) -> f32 {
    terms[0] + (terms[1] + terms[2] * z) * z
}

/// Mask pixels with observed depth (the denominator of the mask fraction).
pub fn mask_with_depth(mask: &MaskRegion, depth: &DepthMap) -> u32 {
    mask.pixels()
        .filter(|&(u, v)| u < depth.width && v < depth.height && depth.at(u, v) > 0.0)
        .count() as u32
}

/// Classifies every rendered pixel and every mask pixel (see the module docs).
pub fn depth_counts(
    model: &CadModel,
    pose: &Pose,
    camera: &Camera,
    depth: &DepthMap,
    mask: &MaskRegion,
    params: &super::CertificateParams,
) -> DepthCounts {
    let band = params.mask_band_px;
    // One projection for the region and the z-buffer ([`certificate_region`],
    // [`render_depth`]).
    let projected = ProjectedMesh::new(&model.mesh, pose, camera);
    let region = grown(projected.image_region(camera), band, camera);
    let zr = z_buffer_of(&projected, region);
    let (u0, v0, w, _) = region;
    let terms = tolerance(model, params);
    let tol = |z: f32| tolerance_at(&terms, z);
    let gap = occluder_gap(model, params);
    let mut c = DepthCounts::default();
    for (j, &z) in zr.iter().enumerate() {
        if z == 0.0 {
            continue;
        }
        c.rendered += 1;
        let (u, v) = (u0 + j as u32 % w, v0 + j as u32 / w);
        let zo = depth.at(u, v);
        if zo <= 0.0 {
            c.missing += 1;
        } else if (zo - z).abs() <= tol(z) {
            c.agree += 1;
            c.residual_q += quantize_residual(zo - z);
        } else if zo < z {
            c.occluded += 1;
        } else {
            c.violation += 1;
        }
    }
    for (u, v) in mask.pixels() {
        if u >= depth.width || v >= depth.height {
            continue;
        }
        let zo = depth.at(u, v);
        if zo <= 0.0 {
            continue;
        }
        c.mask_with_depth += 1;
        let inside = u >= u0 && v >= v0 && u < u0 + region.2 && v < v0 + region.3;
        if !inside {
            continue;
        }
        let (x, y) = (u - u0, v - v0);
        let z = zr[(y * w + x) as usize];
        if z > 0.0 {
            let t = tol(z);
            if (zo - z).abs() <= t {
                c.mask_agree += 1;
            } else if zo < z - t - gap {
                c.mask_occluded += 1;
            }
        } else if band > 0 && near_render(&zr, w, x, y, band) {
            c.mask_band += 1;
        }
    }
    c
}

/// The depth certificate of `pose` (see the module docs).
pub fn certificate_depth(
    model: &CadModel,
    camera: &Camera,
    depth: &DepthMap,
    mask: &MaskRegion,
    points: u32,
    pose: &Pose,
    params: &super::CertificateParams,
) -> super::Certificate {
    let c = depth_counts(model, pose, camera, depth, mask, params);
    decide(&c, model.diameter, points, mask.count(), params)
}

/// The decision from counts (CPU twin and GPU host alike).
pub fn decide(
    c: &DepthCounts,
    diameter: f32,
    points: u32,
    mask_pixels: u32,
    params: &super::CertificateParams,
) -> super::Certificate {
    let visible = c.agree + c.violation;
    let frac = if visible == 0 {
        0.0
    } else {
        c.agree as f32 / visible as f32
    };
    // Test (ii) over the mask pixels that count (module docs).
    let skipped = c.mask_band
        + if params.mask_skip_occluded {
            c.mask_occluded
        } else {
            0
        };
    let counted = c.mask_with_depth.saturating_sub(skipped);
    let ratio = if counted == 0 {
        0.0
    } else {
        c.mask_agree as f32 / counted as f32
    };
    let floor = c.mask_agree as f32 >= params.mask_floor * c.mask_with_depth as f32;
    // A pose pushed along the view ray by less than the tolerance still agrees pixel by pixel;
    // the mean residual over the agreeing pixels shows it (noise averages out over them).
    let bias = if c.agree == 0 {
        0.0
    } else {
        c.residual_q as f32 / RESIDUAL_SCALE / c.agree as f32
    };
    let oc_depth =
        visible > 0 && frac >= params.p_depth && bias.abs() <= params.depth_bias * diameter;
    let oc_mask = counted > 0 && ratio >= params.tau_mask && floor;
    super::Certificate {
        frac3d: frac,
        oc3d: oc_depth,
        ratio2d: ratio,
        oc2d: oc_mask,
        oc: oc_depth && oc_mask,
        points,
        mask_pixels,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::certificate::{CertificateKind, CertificateParams};

    fn counts(mask_agree: u32, mask_occluded: u32, mask_band: u32) -> DepthCounts {
        DepthCounts {
            rendered: 100,
            agree: 100,
            mask_with_depth: 100,
            mask_agree,
            mask_occluded,
            mask_band,
            ..Default::default()
        }
    }

    #[test]
    fn mask_test_sets_aside_band_and_occluded_pixels_above_a_floor() {
        let p = CertificateParams {
            kind: CertificateKind::Depth,
            ..Default::default()
        };
        let oc = |c: &DepthCounts, p: &CertificateParams| decide(c, 100.0, 0, 100, p).oc2d;
        // 30 agree of 100: fails as it stands; with 50 set aside, 30 of 50 counted pass.
        assert!(!oc(&counts(30, 0, 0), &p));
        assert!(oc(&counts(30, 30, 20), &p));
        assert_eq!(decide(&counts(30, 30, 20), 100.0, 0, 100, &p).ratio2d, 0.6);
        // Without skipping occluded pixels, the 30 occluded count again: 30 of 80.
        let keep = CertificateParams {
            mask_skip_occluded: false,
            ..p
        };
        assert!(!oc(&counts(30, 30, 20), &keep));
        // The floor: 15 agree of 20 counted, but 15 < 0.2 · 100 of all.
        assert!(!oc(&counts(15, 80, 0), &p));
        let no_floor = CertificateParams {
            mask_floor: 0.0,
            ..p
        };
        assert!(oc(&counts(15, 80, 0), &no_floor));
        // Everything set aside: nothing counted, not certified.
        assert!(!oc(&counts(0, 60, 40), &no_floor));
    }
}
