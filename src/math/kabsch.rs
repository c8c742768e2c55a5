//! Kabsch registration without scale: the rotation and translation that best map the model
//! keypoints `b` onto the (corrected) keypoints `y` in the least-squares sense.
//!
//! Keep in sync with `shaders/shared/kabsch.wgsl`.
//! `M = Σ (y_k − ȳ)(b_k − b̄)ᵀ = U S Vᵀ`, `R = U diag(1, 1, d) Vᵀ`, `t = ȳ − R b̄`. With the signed
//! SVD of [`super::svd3`], `U diag(1,1,d)` is already the rotation factor, so `R = U Vᵀ` and the
//! signed singular values are the `S' = diag(s1, s2, d·s3)` of the corrector's gradient.

use glam::{Mat3, Vec3};

use super::svd3::svd3;

/// Result of a Kabsch registration, with the pieces the corrector's gradient reuses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kabsch {
    pub rotation: Mat3,
    pub translation: Vec3,
    /// V of the SVD of M (a rotation).
    pub v: Mat3,
    /// `S' = (s1, s2, d·s3)`.
    pub s_signed: Vec3,
    /// Centroid b̄ of the model keypoints.
    pub b_mean: Vec3,
}

/// Registers `b` (model frame) onto `y`. Both slices must have the same, non-zero length.
pub fn kabsch(b: &[Vec3], y: &[Vec3]) -> Kabsch {
    debug_assert_eq!(b.len(), y.len());
    let n = b.len().max(1) as f32;
    let b_mean = b.iter().copied().sum::<Vec3>() / n;
    let y_mean = y.iter().copied().sum::<Vec3>() / n;
    let mut m = Mat3::ZERO;
    for (bk, yk) in b.iter().zip(y) {
        m += outer(*yk - y_mean, *bk - b_mean);
    }
    let f = svd3(m);
    let rotation = f.u * f.v.transpose();
    Kabsch {
        rotation,
        translation: y_mean - rotation * b_mean,
        v: f.v,
        s_signed: f.s,
        b_mean,
    }
}

/// `a bᵀ`.
pub fn outer(a: Vec3, b: Vec3) -> Mat3 {
    Mat3::from_cols(a * b.x, a * b.y, a * b.z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;

    #[test]
    fn recovers_a_random_rigid_transform() {
        let mut rng = Rng::new(11);
        for _ in 0..100 {
            let r = rng.rotation();
            let t = rng.in_cube(500.0);
            let b: Vec<Vec3> = (0..12).map(|_| rng.in_cube(50.0)).collect();
            let y: Vec<Vec3> = b.iter().map(|p| r * *p + t).collect();
            let k = kabsch(&b, &y);
            let dr = (k.rotation.transpose() * r - Mat3::IDENTITY).to_cols_array();
            assert!(dr.iter().all(|x| x.abs() < 1e-4), "{dr:?}");
            assert!((k.translation - t).length() < 1e-2);
        }
    }

    #[test]
    fn degenerate_keypoints_give_a_finite_rotation() {
        let line: Vec<Vec3> = (0..6)
            .map(|i| Vec3::new(i as f32, 2.0 * i as f32, 0.0))
            .collect();
        let same = vec![Vec3::new(1.0, 2.0, 3.0); 6];
        for (b, y) in [(&line, &line), (&line, &same), (&same, &same)] {
            let k = kabsch(b, y);
            assert!(k.rotation.is_finite() && k.translation.is_finite());
            assert!((k.rotation.determinant() - 1.0).abs() < 1e-4);
        }
    }
}
