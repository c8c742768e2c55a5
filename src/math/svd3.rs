//! 3×3 SVD by a fixed number of cyclic Jacobi sweeps on MᵀM.
//!
//! Keep in sync with `shaders/shared/svd3.wgsl`: same sweep count, same rotation formula, same
//! sorting network and the same completion of U for rank-deficient input, so that the GPU and
//! the CPU twin give the same factors up to rounding.
//!
//! The factorisation is returned in *signed* form: U and V are both proper rotations and the
//! third singular value carries the sign of det M. That is exactly what Kabsch needs
//! (`R = U Vᵀ`, `S' = diag(s1, s2, d·s3)`) and it never divides by a small singular value,
//! so rank-1, rank-2 and zero matrices give finite, orthonormal factors.

use glam::{Mat3, Vec3};

/// Jacobi sweeps over the three off-diagonal pairs. Six sweeps converge a 3×3 symmetric
/// matrix to f32 round-off on every input we test (random, repeated, rank-deficient).
pub const JACOBI_SWEEPS: u32 = 6;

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

/// One Jacobi rotation zeroing `a[p][q]` of the symmetric matrix `a`, accumulated into `v`
/// (whose columns are the eigenvector estimates). `a` and `v` are indexed `[column][row]`,
/// like WGSL matrices.
fn jacobi_rotate(a: &mut [[f32; 3]; 3], v: &mut [[f32; 3]; 3], p: usize, q: usize) {
    let apq = a[q][p];
    if apq == 0.0 {
        return;
    }
    let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
    let sgn = if theta >= 0.0 { 1.0 } else { -1.0 };
    // For huge theta, theta² would overflow f32: t → 1/(2θ).
    let t = if theta.abs() > 1.0e15 {
        0.5 / theta
    } else {
        sgn / (theta.abs() + (theta * theta + 1.0).sqrt())
    };
    let c = 1.0 / (t * t + 1.0).sqrt();
    let s = t * c;
    let r = 3 - p - q;
    let arp = a[p][r];
    let arq = a[q][r];
    a[p][p] -= t * apq;
    a[q][q] += t * apq;
    a[q][p] = 0.0;
    a[p][q] = 0.0;
    let nrp = c * arp - s * arq;
    let nrq = s * arp + c * arq;
    a[p][r] = nrp;
    a[r][p] = nrp;
    a[q][r] = nrq;
    a[r][q] = nrq;
    for k in 0..3 {
        let vkp = v[p][k];
        let vkq = v[q][k];
        v[p][k] = c * vkp - s * vkq;
        v[q][k] = s * vkp + c * vkq;
    }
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

fn swap_cols(lam: &mut [f32; 3], v: &mut [[f32; 3]; 3], i: usize, j: usize) {
    if lam[i] < lam[j] {
        lam.swap(i, j);
        v.swap(i, j);
    }
}

/// Signed SVD of `m` (see the module docs).
pub fn svd3(m: Mat3) -> Svd3 {
    let scale = m
        .to_cols_array()
        .iter()
        .fold(0.0f32, |acc, x| acc.max(x.abs()));
    if !(scale > 0.0) || !scale.is_finite() {
        return Svd3 {
            u: Mat3::IDENTITY,
            s: Vec3::ZERO,
            v: Mat3::IDENTITY,
        };
    }
    let mn = m * (1.0 / scale);
    let ata = mn.transpose() * mn;
    let mut a = [
        ata.x_axis.to_array(),
        ata.y_axis.to_array(),
        ata.z_axis.to_array(),
    ];
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..JACOBI_SWEEPS {
        jacobi_rotate(&mut a, &mut v, 0, 1);
        jacobi_rotate(&mut a, &mut v, 0, 2);
        jacobi_rotate(&mut a, &mut v, 1, 2);
    }
    let mut lam = [a[0][0], a[1][1], a[2][2]];
    swap_cols(&mut lam, &mut v, 0, 1);
    swap_cols(&mut lam, &mut v, 0, 2);
    swap_cols(&mut lam, &mut v, 1, 2);

    let v1 = Vec3::from_array(v[0]);
    let v2 = Vec3::from_array(v[1]);
    // A proper rotation V: the sign of an eigenvector is free.
    let v3 = v1.cross(v2);

    let mv1 = mn * v1;
    let mv2 = mn * v2;
    let mv3 = mn * v3;
    let l1 = mv1.length();
    let u1 = if l1 > 1e-12 { mv1 / l1 } else { Vec3::X };
    let w2 = mv2 - u1 * u1.dot(mv2);
    let l2 = w2.length();
    let u2 = if l2 > 1e-12 {
        w2 / l2
    } else {
        any_orthogonal(u1)
    };
    let u3 = u1.cross(u2);
    let s = Vec3::new(u1.dot(mv1), u2.dot(mv2), u3.dot(mv3)) * scale;
    Svd3 {
        u: Mat3::from_cols(u1, u2, u3),
        s,
        v: Mat3::from_cols(v1, v2, v3),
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
}
