//! CPU ray casting of posed meshes with an obvhs BVH built once per model in the model frame
//! (a per-model acceleration structure, like the k-d tree and the candidate grid): rays are
//! moved into the model frame rather than the mesh into the camera frame.

use std::time::Duration;

use glam::{Vec3, Vec3A};
use obvhs::bvh2::builder::build_bvh2_from_tris;
use obvhs::bvh2::Bvh2;
use obvhs::ray::{Ray, RayHit};
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;

use super::Mesh;
use crate::math::Pose;

/// A BVH over a mesh's triangles (model frame).
pub struct MeshBvh {
    bvh: Bvh2,
    triangles: Vec<Triangle>,
}

impl MeshBvh {
    pub fn new(mesh: &Mesh) -> Self {
        let triangles: Vec<Triangle> = (0..mesh.triangles.len())
            .map(|i| {
                let [a, b, c] = mesh.triangle(i);
                Triangle {
                    v0: a.into(),
                    v1: b.into(),
                    v2: c.into(),
                }
            })
            .collect();
        let bvh = build_bvh2_from_tris(
            &triangles,
            BvhBuildParams::medium_build(),
            &mut Duration::default(),
        );
        MeshBvh { bvh, triangles }
    }

    /// Parameter `t` of the first hit of `origin + t·dir` (model frame), if any.
    pub fn cast_local(&self, origin: Vec3, dir: Vec3) -> Option<f32> {
        let ray = Ray::new(Vec3A::from(origin), Vec3A::from(dir), 0.0, f32::INFINITY);
        let mut hit = RayHit::none();
        let tris = &self.triangles;
        let prims = &self.bvh.primitive_indices;
        self.bvh
            .ray_traverse(ray, &mut hit, |r, id| tris[prims[id] as usize].intersect(r))
            .then_some(hit.t)
    }

    /// Depth (camera z, mm) of the posed mesh along the camera-frame ray `ray` from the
    /// camera centre, whose z is 1 (`Camera::ray_direction` of a pixel centre), if it is hit.
    pub fn depth_along(&self, pose: &Pose, ray: Vec3) -> Option<f32> {
        let rt = pose.rotation.transpose();
        let origin = rt * -pose.translation;
        let dir = rt * ray;
        // The camera-frame direction has z = 1, so the ray parameter is the depth.
        self.cast_local(origin, dir).filter(|t| *t > 0.0)
    }
}
