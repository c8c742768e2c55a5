//! Scene layouts: objects resting on a table (world z = 0, up +z) at random positions and
//! orientations, and cameras on a sphere cap looking at the table centre. Objects are spread
//! so they rarely interpenetrate but overlap in the views, which gives occlusions.

use glam::{Mat3, Vec3};

use crate::math::{Pose, Rng};
use crate::model::CadModel;

/// Half-size of the square table, mm.
pub const TABLE_HALF_MM: f32 = 450.0;

/// One object instance: model index and model → world pose.
#[derive(Clone, Copy, Debug)]
pub struct Placed {
    pub model: usize,
    pub world: Pose,
}

/// Places `count` instances: models in turn first, then random repeats; `upright`: model +z
/// up with a random yaw, else a uniformly random orientation.
pub fn place_objects(models: &[CadModel], count: u32, upright: bool, rng: &mut Rng) -> Vec<Placed> {
    let mut placed: Vec<(Placed, f32)> = Vec::new();
    for i in 0..count as usize {
        let model = if i < models.len() {
            i
        } else {
            rng.below(models.len())
        };
        let m = &models[model];
        let rotation = if upright {
            Mat3::from_rotation_z(rng.range(0.0, std::f32::consts::TAU))
        } else {
            rng.rotation()
        };
        let min_z = m
            .mesh
            .vertices
            .iter()
            .map(|v| (rotation * *v).z)
            .fold(f32::INFINITY, f32::min);
        let radius = 0.5 * m.diameter;
        let mut xy = (0.0, 0.0);
        for attempt in 0..200 {
            let spread = 40.0 + 15.0 * placed.len() as f32 + 0.5 * attempt as f32;
            let x = rng.range(-spread, spread);
            let y = rng.range(-spread, spread);
            let ok = placed.iter().all(|(p, r)| {
                let d = (p.world.translation.truncate() - glam::Vec2::new(x, y)).length();
                d > 0.6 * (r + radius)
            });
            xy = (x, y);
            if ok {
                break;
            }
        }
        let world = Pose::new(rotation, Vec3::new(xy.0, xy.1, -min_z));
        placed.push((Placed { model, world }, radius));
    }
    placed.into_iter().map(|(p, _)| p).collect()
}

/// A world → camera pose for a camera at `eye` looking at `target` (OpenCV axes).
pub fn look_at(eye: Vec3, target: Vec3) -> Pose {
    let f = (target - eye).normalize();
    let r = f.cross(Vec3::Z).normalize();
    let d = f.cross(r);
    let r_wc = Mat3::from_cols(r, d, f);
    let r_cw = r_wc.transpose();
    Pose::new(r_cw, -(r_cw * eye))
}

/// A random viewpoint: elevation 25–55°, distance 550–750 mm, any azimuth.
pub fn random_camera(rng: &mut Rng) -> Pose {
    let az = rng.range(0.0, std::f32::consts::TAU);
    let el = rng.range(25.0, 55.0).to_radians();
    let dist = rng.range(550.0, 750.0);
    let target = Vec3::new(rng.range(-20.0, 20.0), rng.range(-20.0, 20.0), 40.0);
    let eye = target + dist * Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
    look_at(eye, target)
}
