//! 3×3 SVD by a fixed number of one-sided (Hestenes) Jacobi sweeps.
//!
//! Keep in sync with `shaders/shared/svd3.wgsl`: same sweep count, same rotation formula, same
//! sorting network and the same completion of U for rank-deficient input, so that the GPU and
//! the CPU twin give the same factors up to rounding.
//!
//! The columns of `B = M V` are orthogonalised pairwise by plane rotations accumulated in V
//! (the rotation that diagonalises the 2×2 block of `BᵀB`, as cyclic Jacobi on `MᵀM` would, but
//! applied to M itself, so small singular values keep their relative accuracy). Then the
//! singular values are the column norms of B and U its normalised columns.
//!
//! The factorisation is returned in *signed* form: U and V are both proper rotations and the
//! third singular value carries the sign of det M. That is exactly what Kabsch needs
//! (`R = U Vᵀ`, `S' = diag(s1, s2, d·s3)`) and it never divides by a small singular value,
//! so rank-1, rank-2 and zero matrices give finite, orthonormal factors.

use glam::{Mat3, Vec3};

/// Jacobi sweeps over the three column pairs. Six sweeps orthogonalise a 3×3 matrix to f32
/// round-off on every input we test (random, repeated, rank-deficient, reflections).
pub const JACOBI_SWEEPS: u32 = 6;

/// `s2 ≤ RANK_EPS · s1` is treated as rank ≤ 1 (see [`svd3`]).
pub const RANK_EPS: f32 = 1e-4;

/// A signed SVD `M = U diag(s) Vᵀ` with U, V rotations and `s.x ≥ s.y ≥ |s.z|`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Svd3 {
    pub u: Mat3,
    pub s: Vec3,
    pub v: Mat3,
}

impl Svd3 {
    /// The conventional SVD (non-negative singular values, U possibly a reflection).
    pub fn unsigned(&self) -> Svd3 {
        let sign = if self.s.z < 0.0 { -1.0 } else { 1.0 };
        Svd3 {
            u: Mat3::from_cols(self.u.x_axis, self.u.y_axis, self.u.z_axis * sign),
            s: Vec3::new(self.s.x, self.s.y, self.s.z.abs()),
            v: self.v,
        }
    }
}

/// One Jacobi rotation orthogonalising columns `p` and `q` of `b`, accumulated into `v`.
fn jacobi_rotate(b: &mut [Vec3; 3], v: &mut [Vec3; 3], p: usize, q: usize) {
    let alpha = b[p].length_squared();
    let beta = b[q].length_squared();
    let gamma = b[p].dot(b[q]);
    if gamma == 0.0 {
        return;
    }
    let zeta = (beta - alpha) / (2.0 * gamma);
    let sgn = if zeta >= 0.0 { 1.0 } else { -1.0 };
    // For huge zeta, zeta² would overflow f32: t → 1/(2ζ).
    let t = if zeta.abs() > 1.0e15 {
        0.5 / zeta
    } else {
        sgn / (zeta.abs() + (zeta * zeta + 1.0).sqrt())
    };
    let c = 1.0 / (t * t + 1.0).sqrt();
    let s = t * c;
    let (bp, bq) = (b[p], b[q]);
    b[p] = bp * c - bq * s;
    b[q] = bp * s + bq * c;
    let (vp, vq) = (v[p], v[q]);
    v[p] = vp * c - vq * s;
    v[q] = vp * s + vq * c;
}

/// A unit vector orthogonal to the unit vector `u`.
pub fn any_orthogonal(u: Vec3) -> Vec3 {
    let a = u.abs();
    let axis = if a.x <= a.y && a.x <= a.z {
        Vec3::X
    } else if a.y <= a.z {
        Vec3::Y
    } else {
        Vec3::Z
    };
    u.cross(axis).normalize()
}

/// Orders columns `i`, `j` of `b` (and `v`) by decreasing norm.
fn sort_pair(b: &mut [Vec3; 3], v: &mut [Vec3; 3], i: usize, j: usize) {
    if b[i].length_squared() < b[j].length_squared() {
        b.swap(i, j);
        v.swap(i, j);
    }
}

/// Signed SVD of `m` (see the module docs).
pub fn svd3(m: Mat3) -> Svd3 {
    let scale = m
        .to_cols_array()
        .iter()
        .fold(0.0f32, |acc, x| acc.max(x.abs()));
    if scale <= 0.0 || !scale.is_finite() {
        return Svd3 {
            u: Mat3::IDENTITY,
            s: Vec3::ZERO,
            v: Mat3::IDENTITY,
        };
    }
    let mn = m * (1.0 / scale);
    let mut b = [mn.x_axis, mn.y_axis, mn.z_axis];
    let mut v = [Vec3::X, Vec3::Y, Vec3::Z];
    for _ in 0..JACOBI_SWEEPS {
        jacobi_rotate(&mut b, &mut v, 0, 1);
        jacobi_rotate(&mut b, &mut v, 0, 2);
        jacobi_rotate(&mut b, &mut v, 1, 2);
    }
    sort_pair(&mut b, &mut v, 0, 1);
    sort_pair(&mut b, &mut v, 0, 2);
    sort_pair(&mut b, &mut v, 1, 2);
    // A proper rotation V: the sign of a singular vector pair is free.
    if v[0].cross(v[1]).dot(v[2]) < 0.0 {
        v[2] = -v[2];
        b[2] = -b[2];
    }
    let l1 = b[0].length();
    let u1 = if l1 > 1e-30 { b[0] / l1 } else { Vec3::X };
    let w2 = b[1] - u1 * u1.dot(b[1]);
    let l2 = w2.length();
    let u2 = if l2 > RANK_EPS * l1 && l2 > 1e-30 {
        w2 / l2
    } else {
        // Rank ≤ 1 (collinear keypoints): the second and third singular directions are
        // round-off, on which the GPU and the CPU would disagree. Complete V from v1 the same
        // way as U from u1, so that R = U Vᵀ depends on (u1, v1) alone.
        v[1] = any_orthogonal(v[0]);
        v[2] = v[0].cross(v[1]);
        b[1] = mn * v[1];
        b[2] = mn * v[2];
        any_orthogonal(u1)
    };
    let u3 = u1.cross(u2);
    let s = Vec3::new(u1.dot(b[0]), u2.dot(b[1]), u3.dot(b[2])) * scale;
    Svd3 {
        u: Mat3::from_cols(u1, u2, u3),
        s,
        v: Mat3::from_cols(v[0], v[1], v[2]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;

    fn check(m: Mat3) {
        let f = svd3(m);
        let recon = f.u * Mat3::from_diagonal(f.s) * f.v.transpose();
        let scale = m
            .to_cols_array()
            .iter()
            .fold(0.0f32, |a, x| a.max(x.abs()))
            .max(1e-30);
        for (a, b) in recon.to_cols_array().iter().zip(m.to_cols_array()) {
            assert!(
                (a - b).abs() <= 2e-5 * scale,
                "reconstruction {recon:?} vs {m:?}"
            );
        }
        for q in [f.u, f.v] {
            assert!((q.determinant() - 1.0).abs() < 1e-5);
            let e = q.transpose() * q - Mat3::IDENTITY;
            assert!(e.to_cols_array().iter().all(|x| x.abs() < 1e-5));
        }
        assert!(f.s.x >= f.s.y - 1e-6 * scale && f.s.y >= f.s.z.abs() - 1e-6 * scale);
    }

    #[test]
    fn factors_random_and_degenerate_matrices() {
        let mut rng = Rng::new(1);
        for _ in 0..500 {
            check(Mat3::from_cols(
                rng.in_cube(10.0),
                rng.in_cube(10.0),
                rng.in_cube(10.0),
            ));
        }
        let a = Vec3::new(1.0, 2.0, 3.0);
        let b = Vec3::new(-1.0, 0.5, 0.25);
        check(Mat3::from_cols(a * 2.0, a * -1.0, a * 0.5)); // rank 1
        check(Mat3::from_cols(a, b, a + b)); // rank 2
        check(Mat3::ZERO);
        check(Mat3::IDENTITY * 3.0); // triple singular value
        check(Mat3::from_diagonal(Vec3::new(1.0, 1.0, -1.0))); // reflection
    }

    #[test]
    fn any_orthogonal_crosses_with_the_axis_of_the_smallest_component() {
        for (u, axis) in [
            (Vec3::X, Vec3::Y),
            (Vec3::Y, Vec3::X),
            (Vec3::Z, Vec3::X),
            (Vec3::new(3.0, 2.0, 1.0), Vec3::Z),
            (Vec3::new(1.0, -3.0, 2.0), Vec3::X),
            (Vec3::new(-2.0, 1.0, 3.0), Vec3::Y),
            (Vec3::new(1.0, 1.0, 1.0), Vec3::X),
        ] {
            let u = u.normalize();
            let o = any_orthogonal(u);
            assert_eq!(o, u.cross(axis).normalize(), "{u}");
            assert!(
                o.dot(u).abs() < 1e-6 && (o.length() - 1.0).abs() < 1e-6,
                "{u}: {o}"
            );
        }
    }

    /// `a bᵀ`.
    fn outer(a: Vec3, b: Vec3) -> Mat3 {
        Mat3::from_cols(a * b.x, a * b.y, a * b.z)
    }

    #[test]
    fn rank_one_input_completes_both_factors_from_their_first_columns() {
        let a = Vec3::new(1.0, 2.0, 3.0);
        let b = Vec3::new(-0.5, 0.25, 2.0);
        let ones = Vec3::ONE.normalize();
        let across = Vec3::new(1.0, -1.0, 0.0).normalize();
        let completed = |f: &Svd3| {
            f.u.y_axis == any_orthogonal(f.u.x_axis)
                && f.v.y_axis == any_orthogonal(f.v.x_axis)
                && f.v.z_axis == f.v.x_axis.cross(f.v.y_axis)
        };
        // Exactly rank 1, and s2 = RANK_EPS·s1 / 2, with a first column of norm 3 after
        // scaling (so that `RANK_EPS · l1` is not `RANK_EPS / l1`): completed.
        let near = outer(ones, ones) * 3.0 + outer(across, across) * (1.5 * RANK_EPS);
        let max_abs = |m: Mat3| {
            m.to_cols_array()
                .into_iter()
                .fold(0.0f32, |a, x| a.max(x.abs()))
        };
        for (m, dropped) in [
            (outer(a, b), 0.0),
            (outer(b, a) * 1e-3, 0.0),
            (near, 1.5 * RANK_EPS),
        ] {
            let f = svd3(m);
            assert!(completed(&f), "{m:?}: {f:?}");
            assert!(f.s.y.abs() <= RANK_EPS * f.s.x, "{m:?}: {f:?}");
            // Exact for rank 1; off by about s2 where s2 was dropped.
            let recon = f.u * Mat3::from_diagonal(f.s) * f.v.transpose();
            assert!(max_abs(recon - m) <= 2e-5 * f.s.x + dropped, "{m:?}: {f:?}");
            for q in [f.u, f.v] {
                assert!(max_abs(q.transpose() * q - Mat3::IDENTITY) < 1e-5);
                assert!((q.determinant() - 1.0).abs() < 1e-5);
            }
        }
        // s2 = 2·RANK_EPS·s1 is rank 2: U's second column is the true singular vector.
        let m = outer(ones, ones) * 3.0 + outer(across, across) * (6.0 * RANK_EPS);
        check(m);
        let f = svd3(m);
        assert!(!completed(&f), "{f:?}");
        assert!(f.u.y_axis.dot(across).abs() > 0.999, "{f:?}");
        assert!(
            (f.s.y - 6.0 * RANK_EPS).abs() < 1e-2 * 6.0 * RANK_EPS,
            "{f:?}"
        );
    }

    #[test]
    fn nearly_orthogonal_columns_of_different_norms_take_the_large_zeta_rotation() {
        // γ ≈ 1e-21 against β − α ≈ 0.3 after scaling: ζ ≈ 1.5e20, beyond the 1e15 cut-over
        // where ζ² would overflow f32.
        let m = Mat3::from_cols(
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(1e-20, 2.0, 0.0),
            Vec3::new(0.0, 0.0, 3.0),
        );
        check(m);
        let f = svd3(m);
        assert!(
            (f.s - Vec3::new(3.0, 2.0, 1.0)).abs().max_element() < 1e-6,
            "{f:?}"
        );
    }
}
