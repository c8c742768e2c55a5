//! Silhouette rasterization of a posed mesh into a pixel region. CPU twin of
//! `shaders/raster.wgsl`: same projection, same edge functions, same coverage rule.
//!
//! A pixel is covered iff its centre (integer coordinates) lies inside or on the edge of a
//! projected triangle, of either winding. Triangles with a vertex at `z ≤ NEAR_PLANE_MM` are
//! skipped (not clipped): for the silhouette of an object in front of the camera this only
//! matters when the object touches the camera, where no certificate is meaningful anyway.

use glam::Vec2;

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

/// Projects a triangle: `None` when it crosses the near plane.
#[inline]
pub fn project_triangle(mesh: &Mesh, i: usize, pose: &Pose, camera: &Camera) -> Option<[Vec2; 3]> {
    let [a, b, c] = mesh.triangle(i);
    let pa = pose.transform_point(a);
    let pb = pose.transform_point(b);
    let pc = pose.transform_point(c);
    if pa.z <= NEAR_PLANE_MM || pb.z <= NEAR_PLANE_MM || pc.z <= NEAR_PLANE_MM {
        return None;
    }
    Some([camera.project(pa), camera.project(pb), camera.project(pc)])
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

/// ORs the silhouette of `mesh` at `pose` into `region`.
pub fn rasterize_silhouette(mesh: &Mesh, pose: &Pose, camera: &Camera, region: &mut MaskRegion) {
    if region.width == 0 || region.height == 0 {
        return;
    }
    let (u_lo, v_lo) = (region.u0 as f32, region.v0 as f32);
    let (u_hi, v_hi) = (
        (region.u0 + region.width - 1) as f32,
        (region.v0 + region.height - 1) as f32,
    );
    for i in 0..mesh.triangles.len() {
        let Some(t) = project_triangle(mesh, i, pose, camera) else {
            continue;
        };
        let min = t[0].min(t[1]).min(t[2]);
        let max = t[0].max(t[1]).max(t[2]);
        let u0 = min.x.ceil().max(u_lo);
        let v0 = min.y.ceil().max(v_lo);
        let u1 = max.x.floor().min(u_hi);
        let v1 = max.y.floor().min(v_hi);
        if u0 > u1 || v0 > v1 {
            continue;
        }
        // A pixel an earlier triangle covered is not tested again (the region is their
        // union; most pixels lie under a front and a back face).
        for v in v0 as u32..=v1 as u32 {
            for u in u0 as u32..=u1 as u32 {
                if !region.get(u, v) && covers(&t, Vec2::new(u as f32, v as f32)) {
                    region.set(u, v);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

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
}
