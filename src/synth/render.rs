//! Ray casting one view: per pixel the nearest surface among the posed objects (each with its
//! model-frame obvhs BVH) and the table plane, which gives depth, the visible instance and,
//! per instance, its full (occlusion-free) silhouette. Pixel centres at integer coordinates,
//! as everywhere in certipose. Parallel over rows with rayon.

use glam::Vec3;
use rayon::prelude::*;

use super::layout::{Placed, TABLE_HALF_MM};
use crate::math::Pose;
use crate::model::CadModel;
use crate::scene::Camera;

/// What a pixel sees.
pub const BACKGROUND: u16 = u16::MAX;

/// One image row: depth, visible instance, full silhouettes.
type RowHits = (Vec<f32>, Vec<u16>, Vec<Vec<bool>>);

/// A rendered view.
pub struct View {
    /// True depth in mm (0 where nothing is hit).
    pub depth: Vec<f32>,
    /// Visible instance per pixel, [`BACKGROUND`] for the table or nothing.
    pub visible: Vec<u16>,
    /// Full silhouette per instance, row-major.
    pub full: Vec<Vec<bool>>,
}

fn projected_bbox(model: &CadModel, pose: &Pose, camera: &Camera) -> Option<(u32, u32, u32, u32)> {
    let (mut lo, mut hi) = (
        glam::Vec2::splat(f32::INFINITY),
        glam::Vec2::splat(f32::NEG_INFINITY),
    );
    for v in &model.mesh.vertices {
        let p = pose.transform_point(*v);
        if p.z <= 1.0 {
            return None;
        }
        let q = camera.project(p);
        lo = lo.min(q);
        hi = hi.max(q);
    }
    let u0 = lo.x.floor().max(0.0) as u32;
    let v0 = lo.y.floor().max(0.0) as u32;
    let u1 = (hi.x.ceil() as i64).min(camera.width as i64 - 1);
    let v1 = (hi.y.ceil() as i64).min(camera.height as i64 - 1);
    if u1 < u0 as i64 || v1 < v0 as i64 {
        return None;
    }
    Some((u0, v0, u1 as u32, v1 as u32))
}

/// Renders the instances `objects` (model → camera poses `poses`) and the table seen from
/// `world_to_cam`.
pub fn render_view(
    models: &[CadModel],
    objects: &[Placed],
    poses: &[Pose],
    world_to_cam: &Pose,
    camera: &Camera,
) -> View {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let boxes: Vec<_> = objects
        .iter()
        .zip(poses)
        .map(|(o, p)| projected_bbox(&models[o.model], p, camera))
        .collect();
    // Table plane z_world = 0 in camera coordinates: n·x = n·t.
    let normal = world_to_cam.rotation * Vec3::Z;
    let offset = normal.dot(world_to_cam.translation);
    let cam_to_world = Pose::new(
        world_to_cam.rotation.transpose(),
        -(world_to_cam.rotation.transpose() * world_to_cam.translation),
    );
    let rows: Vec<RowHits> = (0..h)
        .into_par_iter()
        .map(|v| {
            let mut depth = vec![0.0f32; w];
            let mut vis = vec![BACKGROUND; w];
            let mut full = vec![vec![false; w]; objects.len()];
            for u in 0..w {
                let dir = camera.ray_direction(u as f32, v as f32);
                let mut best = f32::INFINITY;
                let denom = normal.dot(dir);
                if denom.abs() > 1e-6 {
                    let s = offset / denom;
                    let hit = cam_to_world.transform_point(dir * s);
                    if s > 0.0 && hit.x.abs() < TABLE_HALF_MM && hit.y.abs() < TABLE_HALF_MM {
                        best = s;
                    }
                }
                for (k, (o, p)) in objects.iter().zip(poses).enumerate() {
                    let Some((u0, v0, u1, v1)) = boxes[k] else {
                        continue;
                    };
                    if (u as u32) < u0 || (u as u32) > u1 || (v as u32) < v0 || (v as u32) > v1 {
                        continue;
                    }
                    if let Some(z) = models[o.model]
                        .bvh
                        .depth_along(p, camera.ray_direction(u as f32, v as f32))
                    {
                        full[k][u] = true;
                        if z < best {
                            best = z;
                            vis[u] = k as u16;
                        }
                    }
                }
                if best.is_finite() {
                    depth[u] = best;
                }
            }
            (depth, vis, full)
        })
        .collect();
    let mut view = View {
        depth: Vec::with_capacity(w * h),
        visible: Vec::with_capacity(w * h),
        full: vec![Vec::with_capacity(w * h); objects.len()],
    };
    for (d, vis, full) in rows {
        view.depth.extend(d);
        view.visible.extend(vis);
        for (k, f) in full.into_iter().enumerate() {
            view.full[k].extend(f);
        }
    }
    view
}
