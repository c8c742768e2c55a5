//! Rigid poses `x_cam = R x_model + t` (docs/ARCHITECTURE.md §1) and pose checks on user input.

use glam::{Mat3, Vec3};

use crate::error::{Error, Result};

/// A rigid transform from the model frame to the camera frame, in millimetres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub rotation: Mat3,
    pub translation: Vec3,
}

impl Default for Pose {
    fn default() -> Self {
        Pose::IDENTITY
    }
}

impl Pose {
    pub const IDENTITY: Pose = Pose {
        rotation: Mat3::IDENTITY,
        translation: Vec3::ZERO,
    };

    pub fn new(rotation: Mat3, translation: Vec3) -> Self {
        Pose {
            rotation,
            translation,
        }
    }

    /// Model frame → camera frame.
    #[inline]
    pub fn transform_point(&self, p: Vec3) -> Vec3 {
        self.rotation * p + self.translation
    }

    /// Camera frame → model frame: `Rᵀ (x − t)`. This is how every pose-dependent query is
    /// answered against structures built once in the model frame.
    #[inline]
    pub fn inverse_transform_point(&self, x: Vec3) -> Vec3 {
        self.rotation.transpose() * (x - self.translation)
    }

    /// `self ∘ other`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose::new(
            self.rotation * other.rotation,
            self.rotation * other.translation + self.translation,
        )
    }

    /// A pose from a row-major 3×3 rotation (BOP files) and a translation in mm.
    /// Whether every entry of the rotation and translation is finite.
    pub fn is_finite(&self) -> bool {
        self.rotation.is_finite() && self.translation.is_finite()
    }

    pub fn from_row_major(r: [f32; 9], t: [f32; 3]) -> Pose {
        Pose::new(Mat3::from_cols_array(&r).transpose(), Vec3::from_array(t))
    }

    /// The rotation as 9 row-major values (BOP files).
    pub fn rotation_row_major(&self) -> [f32; 9] {
        self.rotation.transpose().to_cols_array()
    }

    /// Rejects NaN/∞ entries and rotations that are not orthonormal with det +1
    /// (tolerance 1e-3, enough for rotations printed with 6+ digits). `what` names the source.
    pub fn validate(&self, what: &str) -> Result<()> {
        if !self.rotation.is_finite() {
            return Err(Error::invalid(what, "R", "contains NaN or infinity"));
        }
        if !self.translation.is_finite() {
            return Err(Error::invalid(what, "t", "contains NaN or infinity"));
        }
        let e = self.rotation.transpose() * self.rotation - Mat3::IDENTITY;
        let err = e.to_cols_array().iter().fold(0.0f32, |a, x| a.max(x.abs()));
        if err > 1e-3 {
            return Err(Error::invalid(
                what,
                "R",
                format!("not orthonormal (|RᵀR − I| = {err:.3e})"),
            ));
        }
        if self.rotation.determinant() < 0.0 {
            return Err(Error::invalid(what, "R", "is a reflection (det < 0)"));
        }
        Ok(())
    }

    /// Geodesic angle between two rotations, radians. Uses both the sine (skew part) and the
    /// cosine (trace) so that small angles are not drowned by f32 round-off, as `acos` alone is.
    pub fn rotation_angle_to(&self, other: &Pose) -> f32 {
        let r = self.rotation.transpose() * other.rotation;
        let skew = Vec3::new(
            r.y_axis.z - r.z_axis.y,
            r.z_axis.x - r.x_axis.z,
            r.x_axis.y - r.y_axis.x,
        );
        let c = (r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0) * 0.5;
        (0.5 * skew.length()).atan2(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_major_round_trip_and_validation() {
        let r = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        let p = Pose::from_row_major(r, [1.0, 2.0, 3.0]);
        assert_eq!(p.rotation_row_major(), r);
        // Row-major: the first row (0, −1, 0) sends the model y axis to camera −x.
        assert_eq!(p.transform_point(Vec3::Y), Vec3::new(0.0, 2.0, 3.0));
        assert!(p.validate("x").is_ok());
        let x = Vec3::new(5.0, -2.0, 7.0);
        assert!((p.inverse_transform_point(p.transform_point(x)) - x).length() < 1e-6);
        let bad = Pose::from_row_major([1.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 1.0], [0.0; 3]);
        assert!(bad.validate("x").is_err());
        let nan = Pose::from_row_major([f32::NAN; 9], [0.0; 3]);
        assert!(nan.validate("x").unwrap_err().to_string().contains("NaN"));
        // Orthonormal but a reflection (det −1): refused as such.
        let mirror = Pose::from_row_major([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0], [0.0; 3]);
        let e = mirror.validate("x").unwrap_err().to_string();
        assert!(e.contains("reflection"), "{e}");
        let far = Pose::new(Mat3::IDENTITY, Vec3::new(0.0, f32::INFINITY, 0.0));
        assert!(far.validate("x").unwrap_err().to_string().contains("t:"));
    }

    #[test]
    fn rotation_angle_is_the_geodesic_angle_either_way() {
        let axes = [
            Vec3::X,
            Vec3::Y,
            Vec3::Z,
            Vec3::new(1.0, -2.0, 0.5).normalize(),
            Vec3::new(-0.3, 0.4, 0.9).normalize(),
        ];
        let base = Pose::new(Mat3::from_rotation_y(0.7), Vec3::ZERO);
        for axis in axes {
            for angle in [1e-3f32, 0.3, 1.0, 2.5, std::f32::consts::PI - 0.01] {
                let other = Pose::new(base.rotation * Mat3::from_axis_angle(axis, angle), Vec3::X);
                for got in [
                    base.rotation_angle_to(&other),
                    other.rotation_angle_to(&base),
                ] {
                    assert!(
                        (got - angle).abs() < 2e-5 * angle.max(1.0),
                        "axis {axis}, angle {angle}: {got}"
                    );
                }
            }
        }
        assert_eq!(base.rotation_angle_to(&base), 0.0);
    }

    #[test]
    fn compose_applies_the_right_pose_first_and_finiteness_covers_both_parts() {
        let a = Pose::new(Mat3::from_rotation_z(0.3), Vec3::new(1.0, -2.0, 5.0));
        let b = Pose::new(Mat3::from_rotation_x(-1.1), Vec3::new(-4.0, 0.5, 2.0));
        let ab = a.compose(&b);
        for x in [
            Vec3::ZERO,
            Vec3::new(3.0, -1.0, 2.0),
            Vec3::new(-7.0, 4.0, 0.5),
        ] {
            let want = a.transform_point(b.transform_point(x));
            assert!((ab.transform_point(x) - want).length() < 1e-5, "{x}");
        }
        assert!(a.is_finite() && ab.is_finite());
        let mut bad_t = a;
        bad_t.translation.x = f32::NAN;
        let mut bad_r = a;
        bad_r.rotation.y_axis.z = f32::INFINITY;
        assert!(!bad_t.is_finite() && !bad_r.is_finite());
    }
}
