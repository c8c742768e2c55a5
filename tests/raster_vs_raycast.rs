//! The silhouette rasterizer against obvhs ray casting of the same posed mesh: a pixel is
//! covered iff the ray through its centre hits the mesh. ≥ 99.9% of pixels must agree (edges
//! exactly through a pixel centre may go either way).

mod common;

use certipose::certificate::rasterize_silhouette;
use certipose::math::{Pose, Rng};
use certipose::scene::MaskRegion;
use certipose::synth::instance::default_camera;
use glam::Vec3;

#[test]
fn rasterized_silhouettes_match_ray_casting() {
    let lib = common::bundled_models();
    let camera = default_camera();
    let mut rng = Rng::new(8);
    for model in &lib.models {
        for k in 0..3 {
            let d = model.diameter;
            let pose = Pose::new(
                rng.rotation(),
                Vec3::new(
                    rng.range(-0.5, 0.5) * d,
                    rng.range(-0.4, 0.4) * d,
                    (2.5 + k as f32) * d,
                ),
            );
            let mut raster = MaskRegion::empty(0, 0, camera.width, camera.height);
            rasterize_silhouette(&model.mesh, &pose, &camera, &mut raster);
            let (mut differ, mut covered) = (0u32, 0u32);
            for v in 0..camera.height {
                for u in 0..camera.width {
                    let hit = model
                        .bvh
                        .depth_along(&pose, camera.ray_direction(u as f32, v as f32))
                        .is_some();
                    covered += hit as u32;
                    differ += (hit != raster.get(u, v)) as u32;
                }
            }
            let total = camera.width * camera.height;
            assert!(
                covered > 1000,
                "model {} pose {k}: only {covered} pixels covered",
                model.id
            );
            assert!(
                differ as f32 <= 1e-3 * total as f32,
                "model {} pose {k}: {differ} of {total} pixels differ ({covered} covered)",
                model.id
            );
        }
    }
}

#[test]
fn poses_behind_the_camera_render_nothing() {
    let lib = common::bundled_models();
    let camera = default_camera();
    let model = &lib.models[0];
    let pose = Pose::new(
        glam::Mat3::IDENTITY,
        Vec3::new(0.0, 0.0, -3.0 * model.diameter),
    );
    let mut region = MaskRegion::empty(0, 0, camera.width, camera.height);
    rasterize_silhouette(&model.mesh, &pose, &camera, &mut region);
    assert_eq!(region.count(), 0);
}
