//! A model's near-symmetries: the turns about its own axes that move its surface so little that
//! a corrector started from a turned pose stays there and a certificate at a few per cent of
//! D passes it (the mug turned about its axis with the handle hidden). The multi-start
//! corrector tries them ([`crate::multistart::MultistartParams::turns`]).
//!
//! The candidates are the turns about the model frame's x, y and z axes (through its origin)
//! by each multiple of [`TURN_STEP_DEG`]. Each is measured twice, in units of D: its ADD-S (the
//! mean over the mesh vertices of the distance from a turned vertex to the nearest vertex, as
//! [`crate::metrics::add_s`] scores a pose), which is how far the turn moves the model for an
//! evaluation and for the certificates; and its distance to the surface, the mean over the
//! dense samples of the distance from a turned sample to the plane of its nearest certificate
//! sample, which is ≈ 0 for a turn that maps the surface onto itself (a surface of revolution
//! about its axis, whatever its tessellation) although its vertices need not land on vertices.

use glam::{Mat3, Vec3};

use super::cad::CadModel;
use crate::math::Pose;

/// The angle step of the candidate turns, degrees (11 turns per axis).
pub const TURN_STEP_DEG: f32 = 30.0;

/// A turn whose distance to the surface is below this (units of D) maps the surface onto
/// itself: an exact symmetry, whose turned pose is the same pose to every certificate.
pub const EXACT_SYMMETRY: f32 = 2e-3;

/// A candidate turn and how far it moves the model (units of D).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Turn {
    pub rotation: Mat3,
    /// ADD-S of the turned model against the model.
    pub add_s: f32,
    /// Mean distance of the turned dense samples to the surface (point to plane).
    pub off_surface: f32,
}

/// The candidate turns, axes x, y, z in order, angles increasing (use the cached
/// [`CadModel::turns`]).
pub fn turn_displacements(model: &CadModel) -> Vec<Turn> {
    let steps = (360.0 / TURN_STEP_DEG).round() as u32;
    let mut out = Vec::with_capacity(3 * (steps as usize - 1));
    for axis in [Vec3::X, Vec3::Y, Vec3::Z] {
        for k in 1..steps {
            let g = Mat3::from_axis_angle(axis, (k as f32 * TURN_STEP_DEG).to_radians());
            out.push(Turn {
                rotation: g,
                add_s: model.add_s(&Pose::new(g, Vec3::ZERO), &Pose::IDENTITY) / model.diameter,
                off_surface: off_surface(model, g),
            });
        }
    }
    out
}

/// The model's near-symmetries: the turns that are not exact symmetries and whose ADD-S is at
/// most `max` (units of D).
pub fn near_symmetries(model: &CadModel, max: f32) -> Vec<Mat3> {
    model
        .turns()
        .iter()
        .filter(|t| t.off_surface > EXACT_SYMMETRY && t.add_s <= max)
        .map(|t| t.rotation)
        .collect()
}

/// Mean over the dense samples of the point-to-plane distance of `g·x` to the nearest
/// certificate sample (normalized coordinates, so in units of D), summed in f64 in sample order.
fn off_surface(model: &CadModel, g: Mat3) -> f32 {
    let index = model.certificate_index();
    let mut pairs = 0u64;
    let mut sum = 0.0f64;
    for x in &model.samples_normalized {
        let q = g * *x;
        let nn = index.nearest_one_exact(q, &mut pairs);
        let k = nn.item as usize;
        if let (Some(s), Some(n)) = (
            model.certificate_samples_normalized.get(k),
            model.certificate_normals.get(k),
        ) {
            sum += n.dot(q - *s).abs() as f64;
        }
    }
    (sum / model.samples_normalized.len().max(1) as f64) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{load_models_dir, CadModelOptions};

    /// The bundled models (assets/make_assets.py): the can is a surface of revolution about z
    /// (its turns about z, and its half turns about x and y, map it onto itself); the mug
    /// turned about its axis moves only its handle (ADD-S 0.013–0.022·D), flipped about x or y
    /// little more; the box with a handle and the L bracket have no turn below 0.04·D that
    /// keeps them in place (the box's half turn about z is an exact symmetry).
    #[test]
    fn the_bundled_models_near_symmetries() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models");
        let library = load_models_dir(&dir, &CadModelOptions::default()).unwrap();
        let by_id = |id: u32| library.models.iter().find(|m| m.id == id).unwrap();
        let about = |axis: Vec3, k: u32| {
            Mat3::from_axis_angle(axis, (k as f32 * TURN_STEP_DEG).to_radians())
        };
        let same = |a: &[Mat3], b: &[Mat3]| {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.abs_diff_eq(*y, 1e-6))
        };
        let can = by_id(1).turns();
        assert_eq!(can.len(), 33);
        assert!(
            can[22..].iter().all(|t| t.off_surface < EXACT_SYMMETRY),
            "{can:?}"
        );
        assert!(can[5].off_surface < EXACT_SYMMETRY && can[16].off_surface < EXACT_SYMMETRY);
        assert!(near_symmetries(by_id(1), 0.03).is_empty());
        assert!(near_symmetries(by_id(2), 0.03).is_empty());
        assert!(
            by_id(2).turns()[27].off_surface < EXACT_SYMMETRY,
            "the box's half turn about z"
        );
        let mut mug = vec![about(Vec3::X, 6), about(Vec3::Y, 6)];
        mug.extend((1..12).map(|k| about(Vec3::Z, k)));
        assert!(same(&near_symmetries(by_id(3), 0.03), &mug));
        assert!(near_symmetries(by_id(4), 0.03).is_empty());
        assert!(near_symmetries(by_id(3), 0.0).is_empty());
        // Cached: the same table on every call.
        assert!(std::ptr::eq(by_id(3).turns(), by_id(3).turns()));
    }
}
