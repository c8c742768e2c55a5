//! Silhouette rasterization of a posed mesh into a pixel region. CPU twin of
//! `shaders/raster.wgsl`: same projection, same edge functions, same coverage rule.
//!
//! A pixel is covered iff its centre (integer coordinates) lies inside or on the edge of a
//! projected triangle, of either winding. Triangles with a vertex at `z ≤ NEAR_PLANE_MM` are
//! skipped (not clipped): for the silhouette of an object in front of the camera this only
//! matters when the object touches the camera, where no certificate is meaningful anyway.

use glam::{Vec2, Vec3};

use crate::math::Pose;
use crate::model::Mesh;
use crate::scene::{Camera, MaskRegion};

/// Near plane (mm): triangles with a vertex closer than this are skipped.
pub const NEAR_PLANE_MM: f32 = 1.0;

/// `(b − a) × (p − a)`, the edge function.
#[inline]
pub fn edge(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// A mesh at a pose, each vertex moved and projected once per render (not once per triangle):
/// pixel coordinates and camera-frame depth (mm), and the box of the vertices in front of the
/// near plane, which holds every drawn triangle's box (a triangle with a vertex at
/// `z ≤ NEAR_PLANE_MM` is skipped).
pub struct ProjectedMesh<'a> {
    mesh: &'a Mesh,
    vertices: Vec<Vec3>,
    /// The box of the vertices in front of the near plane (`lo > hi` when none is).
    pub lo: Vec2,
    pub hi: Vec2,
}

impl<'a> ProjectedMesh<'a> {
    pub fn new(mesh: &'a Mesh, pose: &Pose, camera: &Camera) -> Self {
        let (mut lo, mut hi) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
        let vertices = mesh
            .vertices
            .iter()
            .map(|&a| {
                let p = pose.transform_point(a);
                if p.z <= NEAR_PLANE_MM {
                    return Vec3::new(0.0, 0.0, p.z);
                }
                let q = camera.project(p);
                lo = lo.min(q);
                hi = hi.max(q);
                q.extend(p.z)
            })
            .collect();
        ProjectedMesh {
            mesh,
            vertices,
            lo,
            hi,
        }
    }

    /// Number of triangles.
    pub fn triangles(&self) -> usize {
        self.mesh.triangles.len()
    }

    /// Triangle `i`'s projected vertices: `None` when it crosses the near plane.
    #[inline]
    pub fn triangle(&self, i: usize) -> Option<[Vec3; 3]> {
        let [a, b, c] = self.mesh.triangles[i].map(|k| self.vertices[k as usize]);
        if a.z <= NEAR_PLANE_MM || b.z <= NEAR_PLANE_MM || c.z <= NEAR_PLANE_MM {
            return None;
        }
        Some([a, b, c])
    }

    /// Whether some drawn triangle can reach a pixel of `[u_lo, u_hi] × [v_lo, v_hi]`: the
    /// triangles' own test (`ceil`/`floor` of their box clipped to the region, not empty) on
    /// the union of their boxes (most masks a duplicate's estimate is matched against lie
    /// elsewhere in the image, and the triangles are then not visited).
    pub fn reaches(&self, (u_lo, v_lo): (f32, f32), (u_hi, v_hi): (f32, f32)) -> bool {
        let (a, b) = (
            self.lo.ceil().max(Vec2::new(u_lo, v_lo)),
            self.hi.floor().min(Vec2::new(u_hi, v_hi)),
        );
        a.x <= b.x && a.y <= b.y
    }

    /// The image rectangle `(u0, v0, w, h)` the posed mesh can cover: the box of its vertices
    /// in front of the near plane, clipped to the image (empty when none).
    pub fn image_region(&self, camera: &Camera) -> (u32, u32, u32, u32) {
        let (w, h) = (camera.width as f32, camera.height as f32);
        let u0 = self.lo.x.ceil().max(0.0);
        let v0 = self.lo.y.ceil().max(0.0);
        let u1 = self.hi.x.floor().min(w - 1.0);
        let v1 = self.hi.y.floor().min(h - 1.0);
        if !(u0 <= u1 && v0 <= v1) {
            return (0, 0, 0, 0);
        }
        (
            u0 as u32,
            v0 as u32,
            (u1 - u0) as u32 + 1,
            (v1 - v0) as u32 + 1,
        )
    }
}

/// Whether pixel centre `p` is covered by the projected triangle `t`.
#[inline]
pub fn covers(t: &[Vec2; 3], p: Vec2) -> bool {
    let area = edge(t[0], t[1], t[2]);
    if area == 0.0 {
        return false;
    }
    let w0 = edge(t[1], t[2], p);
    let w1 = edge(t[2], t[0], p);
    let w2 = edge(t[0], t[1], p);
    (w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0) || (w0 <= 0.0 && w1 <= 0.0 && w2 <= 0.0)
}

/// ORs the silhouette of `mesh` at `pose` into `region`, compiled for the widest instruction
/// set this CPU runs (`math::isa`; the same pixels on each).
pub fn rasterize_silhouette(mesh: &Mesh, pose: &Pose, camera: &Camera, region: &mut MaskRegion) {
    if region.width == 0 || region.height == 0 {
        return;
    }
    crate::math::isa::with_wide_simd(
        #[inline(always)]
        || silhouette(mesh, pose, camera, region),
    )
}

#[inline(always)]
fn silhouette(mesh: &Mesh, pose: &Pose, camera: &Camera, region: &mut MaskRegion) {
    let (u_lo, v_lo) = (region.u0 as f32, region.v0 as f32);
    let (u_hi, v_hi) = (
        (region.u0 + region.width - 1) as f32,
        (region.v0 + region.height - 1) as f32,
    );
    let projected = ProjectedMesh::new(mesh, pose, camera);
    if !projected.reaches((u_lo, v_lo), (u_hi, v_hi)) {
        return;
    }
    for i in 0..projected.triangles() {
        let Some(t) = projected.triangle(i) else {
            continue;
        };
        let t = t.map(|p| p.truncate());
        let min = t[0].min(t[1]).min(t[2]);
        let max = t[0].max(t[1]).max(t[2]);
        let u0 = min.x.ceil().max(u_lo);
        let v0 = min.y.ceil().max(v_lo);
        let u1 = max.x.floor().min(u_hi);
        let v1 = max.y.floor().min(v_hi);
        if u0 > u1 || v0 > v1 {
            continue;
        }
        let (u0, u1) = (u0 as u32, u1 as u32);
        if u1 - u0 + 1 < SPAN_MIN_WIDTH || !spans_apply(&t) {
            cover_pixels(&t, u0, u1, v0 as u32, v1 as u32, region);
        } else if edge(t[0], t[1], t[2]) != 0.0 {
            for v in v0 as u32..=v1 as u32 {
                for (l, h) in covered_spans(&t, v, u0, u1).into_iter().flatten() {
                    region.set_span(l, h, v);
                }
            }
        }
    }
}

/// Boxes narrower than this many pixels are tested pixel by pixel, wider ones row by row as
/// spans (whose search costs a few edge evaluations per edge and row).
pub const SPAN_MIN_WIDTH: u32 = 8;

/// Whether the row spans of [`covered_spans`] are exact for `t`: every coordinate finite and
/// small enough that no edge function overflows (|x| < 2²⁴ px, beyond which the
/// pixel-by-pixel test is used).
pub fn spans_apply(t: &[Vec2; 3]) -> bool {
    t.iter()
        .all(|p| p.x.abs() < 16_777_216.0 && p.y.abs() < 16_777_216.0)
}

/// The pixel-by-pixel test of the box `[u0, u1] × [v0, v1]` (the reference the spans of
/// [`covered_spans`] reproduce). A pixel an earlier triangle covered is not tested again (the
/// region is their union; most pixels lie under a front and a back face).
#[inline(always)]
fn cover_pixels(t: &[Vec2; 3], u0: u32, u1: u32, v0: u32, v1: u32, region: &mut MaskRegion) {
    for v in v0..=v1 {
        for u in u0..=u1 {
            if !region.get(u, v) && covers(t, Vec2::new(u as f32, v as f32)) {
                region.set(u, v);
            }
        }
    }
}

/// The pixels of `u0..=u1` on row `v` that [`covers`] accepts, as at most two spans, with a
/// few edge evaluations per edge instead of one test per pixel (`t`'s area nonzero,
/// [`spans_apply`]).
///
/// On a row, an edge function `(b.x − a.x)(v − a.y) − (b.y − a.y)(u − a.x)` is a constant minus
/// `(b.y − a.y)` times `u − a.x`; each of those float operations is monotone in `u` (rounding
/// is), so the function as `covers` evaluates it is monotone along the row, and the pixels
/// where it is ≥ 0 (or ≤ 0) form a prefix or a suffix of the row. The pixels `covers` accepts
/// are the union of the two intersections (all three ≥ 0, or all three ≤ 0); each end is found
/// by evaluating the same [`edge`] at the same pixel centres, searched outward from where the
/// line crosses the row, so the pixels are those of [`cover_pixels`], bit for bit. (Both
/// spans hold the pixels, if any, where all three round to 0.) Inlined, as the rest of the
/// rasters, into `math::isa`'s wide copies.
#[inline(always)]
pub fn covered_spans(t: &[Vec2; 3], v: u32, u0: u32, u1: u32) -> [Option<(u32, u32)>; 2] {
    let (lo, hi) = (u0 as i64, u1 as i64);
    // Pixels where all three are ≥ 0, and where all three are ≤ 0: [l, h] with l > h empty.
    let (mut pos, mut neg) = ((lo, hi), (lo, hi));
    for (a, b) in [(t[1], t[2]), (t[2], t[0]), (t[0], t[1])] {
        let f = |u: i64| edge(a, b, Vec2::new(u as f32, v as f32));
        let slope = b.y - a.y;
        let (p, n) = if slope == 0.0 {
            // Constant along the row.
            let c = f(lo);
            (
                if c >= 0.0 { (lo, hi) } else { (lo, lo - 1) },
                if c <= 0.0 { (lo, hi) } else { (lo, lo - 1) },
            )
        } else {
            let cross = a.x as f64 + (b.x - a.x) as f64 * (v as f64 - a.y as f64) / slope as f64;
            // (A saturating cast; a NaN, which finite inputs cannot give, would start at 0.)
            let guess = (cross.floor() as i64).clamp(lo, hi);
            if slope > 0.0 {
                // Non-increasing: ≥ 0 on a prefix, ≤ 0 on a suffix.
                (
                    (lo, last_true(lo, hi, guess, |u| f(u) >= 0.0)),
                    (first_true(lo, hi, guess, |u| f(u) <= 0.0), hi),
                )
            } else {
                (
                    (first_true(lo, hi, guess, |u| f(u) >= 0.0), hi),
                    (lo, last_true(lo, hi, guess, |u| f(u) <= 0.0)),
                )
            }
        };
        pos = (pos.0.max(p.0), pos.1.min(p.1));
        neg = (neg.0.max(n.0), neg.1.min(n.1));
    }
    [pos, neg].map(|(l, h)| (l <= h).then_some((l as u32, h as u32)))
}

/// The last `u` of `[lo, hi]` where `pred` holds, for a `pred` that holds on a prefix of it
/// (`lo − 1` when it holds nowhere): galloping outward from `guess`, then bisecting.
#[inline(always)]
fn last_true(lo: i64, hi: i64, guess: i64, pred: impl Fn(i64) -> bool) -> i64 {
    // `good` holds (or is lo − 1), `bad` does not (or is hi + 1).
    let (mut good, mut bad);
    if pred(guess) {
        good = guess;
        let mut step = 1;
        loop {
            let probe = good + step;
            if probe > hi {
                bad = hi + 1;
                break;
            }
            if !pred(probe) {
                bad = probe;
                break;
            }
            good = probe;
            step *= 2;
        }
    } else {
        bad = guess;
        let mut step = 1;
        loop {
            let probe = bad - step;
            if probe < lo {
                good = lo - 1;
                break;
            }
            if pred(probe) {
                good = probe;
                break;
            }
            bad = probe;
            step *= 2;
        }
    }
    while bad - good > 1 {
        let mid = good + (bad - good) / 2;
        if pred(mid) {
            good = mid;
        } else {
            bad = mid;
        }
    }
    good
}

/// The first `u` of `[lo, hi]` where `pred` holds, for a `pred` that holds on a suffix of it
/// (`hi + 1` when it holds nowhere).
#[inline(always)]
fn first_true(lo: i64, hi: i64, guess: i64, pred: impl Fn(i64) -> bool) -> i64 {
    -last_true(-hi, -lo, -guess, |u| pred(-u))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// f = 1000 px, principal point at the origin: at z = 1000 mm a point (x, y) mm lands on
    /// pixel (x, y).
    fn camera() -> Camera {
        Camera::from_k([1000.0, 0.0, 0.0, 0.0, 1000.0, 0.0, 0.0, 0.0, 1.0], 64, 64)
    }

    /// One triangle with vertex k at (u, v, z[k]) mm in the camera frame: at z = 1000 mm,
    /// on pixel (u, v).
    fn triangle(uv: [(f32, f32); 3], z: [f32; 3]) -> Mesh {
        Mesh {
            vertices: uv
                .iter()
                .zip(z)
                .map(|(&(u, v), z)| Vec3::new(u, v, z))
                .collect(),
            triangles: vec![[0, 1, 2]],
        }
    }

    fn render(mesh: &Mesh, region: MaskRegion) -> MaskRegion {
        let mut r = region;
        rasterize_silhouette(mesh, &Pose::IDENTITY, &camera(), &mut r);
        r
    }

    #[test]
    fn one_pixel_wide_triangles_are_rendered() {
        // A sliver whose bounding box holds a single pixel column, u = 10, from v = 2 down.
        let column = triangle([(9.8, 2.0), (10.3, 2.0), (10.05, 20.0)], [1000.0; 3]);
        let r = render(&column, MaskRegion::empty(0, 0, 32, 32));
        assert!(r.count() >= 10, "{}", r.count());
        assert!(r.pixels().all(|(u, _)| u == 10));
        assert!(r.get(10, 2) && r.get(10, 12));
        // The same along a row.
        let row = triangle([(2.0, 9.8), (2.0, 10.3), (20.0, 10.05)], [1000.0; 3]);
        let r = render(&row, MaskRegion::empty(0, 0, 32, 32));
        assert!(r.count() >= 10, "{}", r.count());
        assert!(r.pixels().all(|(_, v)| v == 10));
    }

    #[test]
    fn a_triangle_with_any_vertex_at_the_near_plane_is_skipped() {
        let uv = [(2.0, 2.0), (30.0, 2.0), (16.0, 30.0)];
        let front = render(&triangle(uv, [1000.0; 3]), MaskRegion::empty(0, 0, 32, 32));
        assert!(front.count() > 100);
        for z in [
            [NEAR_PLANE_MM, 1000.0, 1000.0],
            [1000.0, 0.5, 1000.0],
            [1000.0, 1000.0, 0.5],
            [1000.0, -5.0, -5.0],
            [-5.0, -5.0, -5.0],
        ] {
            let r = render(&triangle(uv, z), MaskRegion::empty(0, 0, 32, 32));
            assert_eq!(r.count(), 0, "depths {z:?}");
        }
    }

    #[test]
    fn a_region_fills_to_its_last_row_and_column_and_empty_ones_stay_empty() {
        // A triangle over the whole image, into a region away from the origin.
        let big = triangle(
            [(-100.0, -100.0), (300.0, -100.0), (-100.0, 300.0)],
            [1000.0; 3],
        );
        let r = render(&big, MaskRegion::empty(5, 7, 10, 6));
        assert_eq!(r.count(), 60);
        assert!(r.get(5, 7) && r.get(14, 12));
        // Regions without pixels, also at the image origin (no u0 + width − 1 underflow).
        for (w, h) in [(0, 0), (0, 6), (10, 0)] {
            assert_eq!(render(&big, MaskRegion::empty(0, 0, w, h)).count(), 0);
        }
    }

    /// Rows as spans set the same pixels as the test of every pixel, on random triangles and
    /// adversarial ones: vertices on pixel centres (edges through them, where the edge
    /// functions are exactly 0), axis-aligned edges, slivers, collinear (zero-area) and
    /// clockwise and counter-clockwise triangles, boxes clipped by the region on every side.
    #[test]
    fn row_spans_set_exactly_the_pixels_the_per_pixel_test_sets() {
        let mut rng = crate::math::Rng::new(18);
        let (mut spans, mut covered) = (0, 0);
        for case in 0..4000 {
            let scale = [3.0, 20.0, 90.0][case % 3];
            let snap = case % 4 == 0;
            let mut p = || {
                let q = Vec2::new(
                    rng.f32() * scale * 1.4 - 0.2 * scale,
                    rng.f32() * scale * 1.4 - 0.2 * scale,
                );
                if snap {
                    q.round()
                } else {
                    q
                }
            };
            let mut t = [p(), p(), p()];
            match case % 7 {
                1 => t[1].y = t[0].y,
                2 => t[2].x = t[1].x,
                3 => t[2] = t[0] + (t[1] - t[0]) * 0.37,
                4 => t[2] = t[0] + (t[1] - t[0]).perp() * 0.01,
                _ => {}
            }
            let region = MaskRegion::empty(
                (scale * 0.1) as u32,
                (scale * 0.15) as u32,
                (scale * 0.9) as u32 + 1,
                (scale * 0.8) as u32 + 1,
            );
            let (u_lo, v_lo) = (region.u0, region.v0);
            let (u_hi, v_hi) = (u_lo + region.width - 1, v_lo + region.height - 1);
            let min = t[0].min(t[1]).min(t[2]);
            let max = t[0].max(t[1]).max(t[2]);
            let u0 = min.x.ceil().max(u_lo as f32);
            let v0 = min.y.ceil().max(v_lo as f32);
            let u1 = max.x.floor().min(u_hi as f32);
            let v1 = max.y.floor().min(v_hi as f32);
            // The vertices' box reaches the region exactly when this triangle's box does (the
            // triangle as a mesh at 1000 mm, projected by the f = 1000 px camera).
            let one = Mesh {
                vertices: t.map(|p| p.extend(1000.0)).to_vec(),
                triangles: vec![[0, 1, 2]],
            };
            let projected = ProjectedMesh::new(&one, &Pose::IDENTITY, &camera());
            let [a, b, c] = projected.triangle(0).unwrap().map(|p| p.truncate());
            let (pmin, pmax) = (a.min(b).min(c), a.max(b).max(c));
            let lo = pmin.ceil().max(Vec2::new(u_lo as f32, v_lo as f32));
            let hi = pmax.floor().min(Vec2::new(u_hi as f32, v_hi as f32));
            let reach = projected.reaches((u_lo as f32, v_lo as f32), (u_hi as f32, v_hi as f32));
            assert_eq!(reach, lo.x <= hi.x && lo.y <= hi.y, "case {case}: {t:?}");
            if u0 > u1 || v0 > v1 {
                continue;
            }
            let (u0, u1, v0, v1) = (u0 as u32, u1 as u32, v0 as u32, v1 as u32);
            let mut want = region.clone();
            cover_pixels(&t, u0, u1, v0, v1, &mut want);
            let mut got = region.clone();
            if edge(t[0], t[1], t[2]) != 0.0 {
                for v in v0..=v1 {
                    for (l, h) in covered_spans(&t, v, u0, u1).into_iter().flatten() {
                        got.set_span(l, h, v);
                    }
                }
            }
            assert_eq!(got, want, "case {case}: triangle {t:?}");
            spans += 1;
            covered += want.count();
        }
        assert!(spans > 2500 && covered > 100_000, "{spans} {covered}");
    }
}
