//! The corrector's analytic gradient against central finite differences in f64.
//!
//! With the NN assignment and the inlier set frozen at the evaluation point (as the analytic
//! gradient assumes), F is a smooth function of the keypoints; its f64 reference is computed
//! with nalgebra's SVD, independently of the crate's Jacobi SVD.

mod common;

use certipose::corrector::objective::{evaluate, PointLoop};
use certipose::corrector::CorrectorParams;
use certipose::math::{kabsch, Rng};
use certipose::nn::nearest_one_brute;
use glam::Vec3;
use nalgebra::{Matrix3, Vector3};

type V = Vector3<f64>;

fn v64(v: Vec3) -> V {
    V::new(v.x as f64, v.y as f64, v.z as f64)
}

/// f64 Kabsch with nalgebra's SVD.
fn kabsch64(b: &[V], y: &[V]) -> (Matrix3<f64>, V) {
    let n = b.len() as f64;
    let bm = b.iter().sum::<V>() / n;
    let ym = y.iter().sum::<V>() / n;
    let mut m = Matrix3::zeros();
    for (bk, yk) in b.iter().zip(y) {
        m += (yk - ym) * (bk - bm).transpose();
    }
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let d = (u * vt).determinant().signum();
    let r = u * Matrix3::from_diagonal(&V::new(1.0, 1.0, d)) * vt;
    (r, ym - r * bm)
}

/// F with the assignment `(x_i, c_j(i))` and inlier flags frozen.
fn frozen_objective(b: &[V], y: &[V], pairs: &[(V, V, bool)], c2: f64, p: &CorrectorParams) -> f64 {
    let (r, t) = kabsch64(b, y);
    let n = pairs.len() as f64;
    let pts: f64 = pairs
        .iter()
        .map(|(x, c, inlier)| {
            if *inlier {
                (r * c + t - x).norm_squared()
            } else {
                c2
            }
        })
        .sum();
    let kp: f64 = b
        .iter()
        .zip(y)
        .map(|(bk, yk)| (yk - (r * bk + t)).norm_squared())
        .sum();
    p.kappa as f64 / n * pts + p.theta as f64 / b.len() as f64 * kp
}

#[test]
fn analytic_gradient_matches_finite_differences() {
    let mut rng = Rng::new(42);
    let params = CorrectorParams::default();
    let mut reflections = 0;
    for case in 0..24 {
        let nk = 8 + case % 5;
        let b: Vec<Vec3> = (0..nk).map(|_| rng.in_cube(0.5)).collect();
        let truth_r = rng.rotation();
        let truth_t = Vec3::new(0.1, -0.2, 3.0);
        let mut y: Vec<Vec3> = b
            .iter()
            .map(|p| truth_r * *p + truth_t + rng.in_cube(0.05))
            .collect();
        // Every third case: mirrored keypoints, so that det(U Vᵀ) = −1 in Kabsch.
        if case % 3 == 2 {
            for p in &mut y {
                p.x = 2.0 * truth_t.x - p.x;
            }
        }
        let reg = kabsch(&b, &y);
        if reg.s_signed.z < 0.0 {
            reflections += 1;
        }
        // Points near the posed surface samples: most inliers, a few outliers.
        let samples: Vec<Vec3> = (0..300).map(|_| rng.in_cube(0.5)).collect();
        let points: Vec<Vec3> = (0..200)
            .map(|i| {
                let c = samples[i % samples.len()];
                let off = if i % 7 == 0 {
                    rng.in_cube(0.5)
                } else {
                    rng.in_cube(0.03)
                };
                reg.rotation * c + reg.translation + off
            })
            .collect();
        let index = certipose::nn::SampleIndex {
            samples: &samples,
            grid: None,
        };
        let mut pairs_count = 0;
        let e = evaluate(
            PointLoop::chosen(),
            &b,
            index,
            &points,
            &y,
            &params,
            &mut pairs_count,
            None,
        );
        let c2 = (params.c_bar * params.c_bar) as f64;
        let frozen: Vec<(V, V, bool)> = points
            .iter()
            .map(|x| {
                let q = reg.rotation.transpose() * (*x - reg.translation);
                let nn = nearest_one_brute(&samples, q, &mut pairs_count);
                (
                    v64(*x),
                    v64(samples[nn.item as usize]),
                    nn.distance_sq < params.c_bar * params.c_bar,
                )
            })
            .collect();
        let b64: Vec<V> = b.iter().map(|p| v64(*p)).collect();
        let y64: Vec<V> = y.iter().map(|p| v64(*p)).collect();
        // The objective itself (the stopping rule and the reported F use it), and the inliers.
        let f64_ref = frozen_objective(&b64, &y64, &frozen, c2, &params);
        assert!(
            (e.objective as f64 - f64_ref).abs() <= 1e-4 * f64_ref.abs().max(1.0),
            "case {case}: F = {} vs f64 {f64_ref}",
            e.objective
        );
        let inliers = frozen.iter().filter(|p| p.2).count() as u32;
        assert_eq!(e.inliers, inliers, "case {case}");
        assert!(inliers < points.len() as u32 && inliers > points.len() as u32 / 2);
        let h = 1e-6;
        let mut max_err = 0.0f64;
        let mut max_g = 0.0f64;
        for k in 0..nk {
            for a in 0..3 {
                let mut yp = y64.clone();
                let mut ym = y64.clone();
                yp[k][a] += h;
                ym[k][a] -= h;
                let fd = (frozen_objective(&b64, &yp, &frozen, c2, &params)
                    - frozen_objective(&b64, &ym, &frozen, c2, &params))
                    / (2.0 * h);
                let an = e.gradient[k][a] as f64;
                max_err = max_err.max((fd - an).abs());
                max_g = max_g.max(fd.abs());
            }
        }
        assert!(
            max_err <= 2e-3 * max_g.max(1.0),
            "case {case}: max |fd − analytic| = {max_err:.3e} (max |g| = {max_g:.3e})"
        );
    }
    assert!(reflections >= 6, "only {reflections} reflected cases");
}

/// `Kabsch::vjp` is the gradient with respect to the registered keypoints of a function of the
/// pose: for the linear `f = ⟨G_R, R⟩ + ⟨g_t, t⟩`, against central differences of the f64
/// registration, ordinary and reflected (`is_reflected` tells which).
#[test]
fn kabsch_vjp_matches_finite_differences() {
    let mut rng = Rng::new(43);
    for case in 0..12 {
        let nk = 8 + case % 4;
        let b: Vec<Vec3> = (0..nk).map(|_| rng.in_cube(0.5)).collect();
        let truth_r = rng.rotation();
        let mut y: Vec<Vec3> = b
            .iter()
            .map(|p| truth_r * *p + Vec3::new(0.2, 0.1, 2.5) + rng.in_cube(0.05))
            .collect();
        if case % 3 == 2 {
            for p in &mut y {
                p.y = -p.y;
            }
        }
        let g_t = rng.in_cube(1.0);
        let g_r = glam::Mat3::from_cols(rng.in_cube(1.0), rng.in_cube(1.0), rng.in_cube(1.0));
        let reg = kabsch(&b, &y);
        assert_eq!(reg.is_reflected(), case % 3 == 2, "case {case}");
        let analytic = reg.vjp(&b, g_t, g_r);
        assert_eq!(analytic.len(), nk);
        let b64: Vec<V> = b.iter().map(|p| v64(*p)).collect();
        let f = |y: &[V]| {
            let (r, t) = kabsch64(&b64, y);
            let mut s = v64(g_t).dot(&t);
            for i in 0..3 {
                for j in 0..3 {
                    s += g_r.col(j)[i] as f64 * r[(i, j)];
                }
            }
            s
        };
        let y64: Vec<V> = y.iter().map(|p| v64(*p)).collect();
        let h = 1e-6;
        let (mut max_err, mut max_g) = (0.0f64, 0.0f64);
        for k in 0..nk {
            for a in 0..3 {
                let (mut yp, mut ym) = (y64.clone(), y64.clone());
                yp[k][a] += h;
                ym[k][a] -= h;
                let fd = (f(&yp) - f(&ym)) / (2.0 * h);
                max_err = max_err.max((fd - analytic[k][a] as f64).abs());
                max_g = max_g.max(fd.abs());
            }
        }
        assert!(
            max_err <= 2e-3 * max_g.max(1.0) && max_g > 0.1,
            "case {case}: max |fd − vjp| = {max_err:.3e} (max |g| = {max_g:.3e})"
        );
    }
}
