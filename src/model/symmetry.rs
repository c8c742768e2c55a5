//! Object symmetries from `models_info.json` (BOP): `symmetries_discrete`, a list of 4×4
//! row-major model-frame transforms (translation in mm), and `symmetries_continuous`, a list of
//! `{"axis": [x, y, z], "offset": [x, y, z]}` rotation axes. The BOP19 errors (MSSD, MSPD)
//! take the minimum over the set [`transformations`] builds, which discretises each continuous
//! symmetry as bop_toolkit does (`misc.get_symmetry_transformations`): ⌈π / step⌉ rotations,
//! where `step` is the largest fraction of the diameter the vertex farthest from the axis may
//! travel between two of them (0.01 in the BOP19 evaluation), each combined with every discrete
//! one and the identity.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// One continuous rotational symmetry: any rotation about `axis` through `offset` (mm).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct ContinuousSymmetry {
    pub axis: [f64; 3],
    #[serde(default)]
    pub offset: [f64; 3],
}

/// A symmetry transformation x ↦ R x + t of the model frame (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Symmetry {
    pub r: DMat3,
    pub t: DVec3,
}

impl Symmetry {
    pub const IDENTITY: Symmetry = Symmetry {
        r: DMat3::IDENTITY,
        t: DVec3::ZERO,
    };
}

/// The rotation by `angle` (rad) about the unit direction of `axis` (Rodrigues).
fn rotation(angle: f64, axis: DVec3) -> DMat3 {
    let a = axis.normalize();
    let (s, c) = angle.sin_cos();
    let k = DMat3::from_cols(
        DVec3::new(0.0, a.z, -a.y),
        DVec3::new(-a.z, 0.0, a.x),
        DVec3::new(a.y, -a.x, 0.0),
    );
    DMat3::IDENTITY * c + k * s + DMat3::from_cols(a * a.x, a * a.y, a * a.z) * (1.0 - c)
}

/// Checks the symmetries of one `models_info.json` entry; the message names the field.
pub fn validate(
    discrete: &[Vec<f64>],
    continuous: &[ContinuousSymmetry],
) -> std::result::Result<(), String> {
    for (i, m) in discrete.iter().enumerate() {
        if m.len() != 16 || m.iter().any(|x| !x.is_finite()) {
            return Err(format!(
                "symmetries_discrete[{i}]: expected 16 finite numbers (a row-major 4x4 transform), found {}",
                m.len()
            ));
        }
    }
    for (i, c) in continuous.iter().enumerate() {
        let axis = DVec3::from_array(c.axis);
        if !(axis.is_finite() && axis.length() > 0.0 && DVec3::from_array(c.offset).is_finite()) {
            return Err(format!(
                "symmetries_continuous[{i}]: axis must be a finite non-zero vector and offset finite"
            ));
        }
    }
    Ok(())
}

/// The symmetry set: identity and the discrete ones, each composed with every discretised
/// rotation of the continuous ones (as bop_toolkit, including its order). Inputs must pass
/// [`validate`].
pub fn transformations(
    discrete: &[Vec<f64>],
    continuous: &[ContinuousSymmetry],
    max_step: f64,
) -> Vec<Symmetry> {
    let mut disc = vec![Symmetry::IDENTITY];
    for m in discrete {
        disc.push(Symmetry {
            r: DMat3::from_cols(
                DVec3::new(m[0], m[4], m[8]),
                DVec3::new(m[1], m[5], m[9]),
                DVec3::new(m[2], m[6], m[10]),
            ),
            t: DVec3::new(m[3], m[7], m[11]),
        });
    }
    let mut cont = Vec::new();
    for c in continuous {
        let axis = DVec3::from_array(c.axis);
        let offset = DVec3::from_array(c.offset);
        let steps = (std::f64::consts::PI / max_step).ceil() as usize;
        let step = 2.0 * std::f64::consts::PI / steps as f64;
        for i in 0..steps {
            let r = rotation(i as f64 * step, axis);
            cont.push(Symmetry {
                r,
                t: -(r * offset) + offset,
            });
        }
    }
    if cont.is_empty() {
        return disc;
    }
    let mut all = Vec::with_capacity(disc.len() * cont.len());
    for d in &disc {
        for c in &cont {
            all.push(Symmetry {
                r: c.r * d.r,
                t: c.r * d.t + c.t,
            });
        }
    }
    all
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_symmetry_is_the_identity_alone() {
        assert_eq!(transformations(&[], &[], 0.01), vec![Symmetry::IDENTITY]);
    }

    #[test]
    fn continuous_symmetry_is_discretised_into_rotations_about_the_axis() {
        let c = ContinuousSymmetry {
            axis: [0.0, 0.0, 2.0],
            offset: [10.0, 0.0, 0.0],
        };
        let set = transformations(&[], &[c], 0.01);
        assert_eq!(set.len(), 315); // ⌈π / 0.01⌉
        for (i, s) in set.iter().enumerate() {
            let angle = 2.0 * std::f64::consts::PI * i as f64 / 315.0;
            // A point on the axis stays; the z axis is fixed; x turns by the angle.
            assert!(
                (s.r * DVec3::new(10.0, 0.0, 5.0) + s.t - DVec3::new(10.0, 0.0, 5.0)).length()
                    < 1e-9
            );
            let x = s.r * DVec3::X;
            assert!((x - DVec3::new(angle.cos(), angle.sin(), 0.0)).length() < 1e-12);
            assert!((s.r.determinant() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn discrete_symmetries_combine_with_continuous_ones() {
        // A flip about x (z ↦ -z), 4x4 row-major with a translation.
        let flip = vec![
            1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 4.0, 0.0, 0.0, 0.0, 1.0,
        ];
        let only = transformations(std::slice::from_ref(&flip), &[], 0.01);
        assert_eq!(only.len(), 2);
        assert_eq!(only[1].r * DVec3::Z, -DVec3::Z);
        assert_eq!(only[1].t, DVec3::new(0.0, 0.0, 4.0));
        let c = ContinuousSymmetry {
            axis: [0.0, 0.0, 1.0],
            offset: [0.0; 3],
        };
        let both = transformations(&[flip], &[c], 0.5);
        assert_eq!(both.len(), 2 * 7); // ⌈π / 0.5⌉ = 7
        assert!(validate(&[vec![1.0; 15]], &[])
            .unwrap_err()
            .contains("symmetries_discrete[0]"));
        let zero = ContinuousSymmetry {
            axis: [0.0; 3],
            offset: [0.0; 3],
        };
        assert!(validate(&[], &[zero])
            .unwrap_err()
            .contains("symmetries_continuous[0]"));
    }
}
