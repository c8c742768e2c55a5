//! Kabsch registration without scale: the rotation and translation that best map the model
//! keypoints `b` onto the (corrected) keypoints `y` in the least-squares sense.
//!
//! Keep in sync with `shaders/shared/kabsch.wgsl`.
//! `M = Σ (y_k − ȳ)(b_k − b̄)ᵀ = U S Vᵀ`, `R = U diag(1, 1, d) Vᵀ`, `t = ȳ − R b̄`. With the signed
//! SVD of [`super::svd3`], `U diag(1,1,d)` is already the rotation factor, so `R = U Vᵀ` and the
//! signed singular values are the `S' = diag(s1, s2, d·s3)` of the corrector's gradient.

use glam::{Mat3, Vec3, Vec3A};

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
    let pairs = || b.iter().copied().zip(y.iter().copied());
    kabsch_of_pairs(0, pairs)
        .0
        .expect("no minimum number of pairs")
}

/// [`kabsch`] of the pairs `(b_k, y_k)` that `pairs()` yields (called twice; the same pairs
/// each time) without collecting them, and their number; `None` with fewer than `min_pairs`
/// (then no SVD is run). The same operations in the same order as [`kabsch`] of the collected
/// slices, so the same bits (each mean's sum is its own chain in pair order, as `Sum` folds
/// it). ICP's and the TLS refinement's steps register a filter of every observed point this
/// way.
#[inline(always)]
pub fn kabsch_of_pairs<I: Iterator<Item = (Vec3, Vec3)>>(
    min_pairs: usize,
    pairs: impl Fn() -> I,
) -> (Option<Kabsch>, usize) {
    // Plain loops: an adapter's `fold` is a generic function of its own, compiled outside a
    // caller's wide copy (`math::isa`).
    let mut sums = PairSums::default();
    for (b, y) in pairs() {
        sums.add(b, y);
    }
    kabsch_of_sums(sums, min_pairs, pairs)
}

/// The first pass of [`kabsch_of_pairs`]: the number of pairs and the sums of each side, each
/// in pair order. A caller that walks the pairs anyway (ICP's fitness) adds them there and
/// hands them to [`kabsch_of_sums`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairSums {
    pub count: usize,
    /// The sums as `Vec3A` (one SIMD add each; every lane the scalar sum's bits).
    pub b_sum: Vec3A,
    pub y_sum: Vec3A,
}

impl PairSums {
    /// Adds the pair `(b, y)` (after every earlier pair: the order is the sums' bits).
    #[inline(always)]
    pub fn add(&mut self, b: Vec3, y: Vec3) {
        self.count += 1;
        self.b_sum += Vec3A::from(b);
        self.y_sum += Vec3A::from(y);
    }
}

/// [`kabsch_of_pairs`] from its first pass's `sums` over the same `pairs`.
#[inline(always)]
pub fn kabsch_of_sums<I: Iterator<Item = (Vec3, Vec3)>>(
    sums: PairSums,
    min_pairs: usize,
    pairs: impl Fn() -> I,
) -> (Option<Kabsch>, usize) {
    let PairSums {
        count,
        b_sum,
        y_sum,
    } = sums;
    if count < min_pairs {
        return (None, count);
    }
    let n = count.max(1) as f32;
    let b_mean = Vec3::from(b_sum) / n;
    let y_mean = Vec3::from(y_sum) / n;
    // Σ outer(y − ȳ, b − b̄), each column a `Vec3A` (one SIMD add where `Mat3 +=` makes
    // three scalar ones): every element is the same product added in the same order.
    let (ya, ba) = (Vec3A::from(y_mean), Vec3A::from(b_mean));
    let mut cols = [Vec3A::ZERO; 3];
    for (bk, yk) in pairs() {
        let (a, b) = (Vec3A::from(yk) - ya, Vec3A::from(bk) - ba);
        cols[0] += a * b.x;
        cols[1] += a * b.y;
        cols[2] += a * b.z;
    }
    let m = Mat3::from_cols(cols[0].into(), cols[1].into(), cols[2].into());
    let f = svd3(m);
    let rotation = f.u * f.v.transpose();
    let k = Kabsch {
        rotation,
        translation: y_mean - rotation * b_mean,
        v: f.v,
        s_signed: f.s,
        b_mean,
    };
    (Some(k), count)
}

/// Below this `|S'_a + S'_b|` (in units of D²) the rotation is not differentiable about that
/// axis (degenerate keypoints) and the VJP's rotation term is dropped instead of dividing by a
/// tiny number, which keeps a step finite. Keep in sync with `SINGULAR_EPS` in the shaders.
pub const SINGULAR_EPS: f32 = 1e-6;

impl Kabsch {
    /// `Q − Qᵀ` of the vector-Jacobian product of this registration (docs/ARCHITECTURE.md §5/§12): for a
    /// function of the pose with `g_t = ∂/∂t` and `G_R = ∂/∂R`, `Z = Rᵀ (G_R − g_t b̄ᵀ)`,
    /// `K_ab = (Vᵀ Z V)_ab / (S'_a + S'_b)`, `Q = V K Vᵀ`.
    pub fn vjp_skew(&self, g_t: Vec3, g_r: Mat3) -> Mat3 {
        let z = self.rotation.transpose() * (g_r - outer(g_t, self.b_mean));
        let v = self.v;
        let vzv = v.transpose() * z * v;
        let s = self.s_signed.to_array();
        let mut k = Mat3::ZERO;
        for a in 0..3 {
            for bb in 0..3 {
                let denom = s[a] + s[bb];
                let val = if denom.abs() < SINGULAR_EPS {
                    0.0
                } else {
                    vzv.col(bb)[a] / denom
                };
                k.col_mut(bb)[a] = val;
            }
        }
        let q = v * k * v.transpose();
        q - q.transpose()
    }

    /// `∂/∂y_k = R (Q − Qᵀ)(b_k − b̄) + g_t / N` for every keypoint: the gradient with respect
    /// to the registered keypoints y of a function of the pose (g_t, G_R as in
    /// [`Kabsch::vjp_skew`]). `b` are the keypoints this registration was computed from.
    pub fn vjp(&self, b: &[Vec3], g_t: Vec3, g_r: Mat3) -> Vec<Vec3> {
        let skew = self.vjp_skew(g_t, g_r);
        let big_n = b.len() as f32;
        b.iter()
            .map(|bk| self.rotation * (skew * (*bk - self.b_mean)) + g_t / big_n)
            .collect()
    }

    /// Whether the registration's SVD needed the reflection fix (`d = −1`).
    pub fn is_reflected(&self) -> bool {
        self.s_signed.z < 0.0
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
    fn the_vjp_drops_the_rotation_terms_of_degenerate_axes() {
        // Collinear keypoints: s2, s3 are round-off, so every K_ab but those with a = 1 or
        // b = 1 has |S'_a + S'_b| < SINGULAR_EPS and is dropped; what is left is bounded by
        // ‖Z‖ / s1 (‖Q − Qᵀ‖_F ≤ 2‖K‖_F).
        let mut rng = Rng::new(4);
        let dir = Vec3::new(1.0, 2.0, -0.5).normalize();
        let b: Vec<Vec3> = (0..8).map(|i| dir * (i as f32 - 3.5) * 0.1).collect();
        let r = rng.rotation();
        let y: Vec<Vec3> = b
            .iter()
            .map(|p| r * *p + Vec3::new(0.1, 0.2, 3.0))
            .collect();
        let k = kabsch(&b, &y);
        let s = k.s_signed;
        assert!(s.x > 0.1 && s.y.abs() + s.z.abs() < SINGULAR_EPS, "{s}");
        let fro = |m: Mat3| m.to_cols_array().iter().map(|x| x * x).sum::<f32>().sqrt();
        for _ in 0..20 {
            let g_t = rng.in_cube(1.0);
            let g_r = Mat3::from_cols(rng.in_cube(1.0), rng.in_cube(1.0), rng.in_cube(1.0));
            let z = k.rotation.transpose() * (g_r - outer(g_t, k.b_mean));
            let skew = k.vjp_skew(g_t, g_r);
            assert!(skew.is_finite());
            assert!(
                fro(skew) <= 2.01 * fro(z) / s.x,
                "|Q − Qᵀ| = {} vs |Z| / s1 = {}",
                fro(skew),
                fro(z) / s.x
            );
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
