//! The fixed-sweep Jacobi SVD and Kabsch against nalgebra's f64 SVD on random and degenerate
//! inputs: rank 1 and 2, repeated singular values, reflections, zero.

use certipose::math::{kabsch, svd3, Rng};
use glam::{Mat3, Vec3};
use nalgebra::Matrix3;

fn to_na(m: Mat3) -> Matrix3<f64> {
    Matrix3::from_fn(|r, c| m.col(c)[r] as f64)
}

fn check_svd(m: Mat3, label: &str) {
    let f = svd3(m).unsigned();
    let reference = to_na(m).svd(false, false).singular_values;
    let scale = reference[0].max(1e-30);
    for k in 0..3 {
        let ours = f.s[k] as f64;
        assert!(ours.is_finite(), "{label}: NaN singular value");
        assert!(
            (ours - reference[k]).abs() <= 1e-5 * scale,
            "{label}: s{k} = {ours} vs {}",
            reference[k]
        );
    }
    let recon = f.u * Mat3::from_diagonal(f.s) * f.v.transpose();
    let err = (to_na(recon) - to_na(m)).abs().max();
    assert!(
        err <= 1e-5 * scale.max(1.0),
        "{label}: |U S Vᵀ − M| = {err}"
    );
}

#[test]
fn singular_values_match_nalgebra() {
    let mut rng = Rng::new(9);
    for i in 0..1000 {
        let m = Mat3::from_cols(rng.in_cube(1.0), rng.in_cube(1.0), rng.in_cube(1.0))
            * (10f32).powi(i % 7 - 3);
        check_svd(m, &format!("random {i}"));
    }
    for i in 0..100 {
        let (a, b, c) = (rng.in_cube(1.0), rng.in_cube(1.0), rng.in_cube(1.0));
        check_svd(
            Mat3::from_cols(a * 2.0, a * -0.5, a * 3.0),
            &format!("rank 1 #{i}"),
        );
        check_svd(
            Mat3::from_cols(a, b, a * 0.3 - b * 2.0),
            &format!("rank 2 #{i}"),
        );
        let r1 = rng.rotation();
        let r2 = rng.rotation();
        check_svd(
            r1 * Mat3::from_diagonal(Vec3::new(2.0, 2.0, 0.5)) * r2,
            &format!("repeated #{i}"),
        );
        check_svd(
            r1 * Mat3::from_diagonal(Vec3::splat(1.5)) * r2,
            &format!("triple #{i}"),
        );
        check_svd(
            r1 * Mat3::from_diagonal(Vec3::new(3.0, 1.0, -0.5)) * r2,
            &format!("reflection #{i}"),
        );
        let _ = c;
    }
    check_svd(Mat3::ZERO, "zero");
}

/// f64 Kabsch rotation for reference.
fn kabsch_rotation64(b: &[Vec3], y: &[Vec3]) -> Matrix3<f64> {
    let n = b.len() as f64;
    let conv = |v: Vec3| nalgebra::Vector3::new(v.x as f64, v.y as f64, v.z as f64);
    let bm = b.iter().map(|v| conv(*v)).sum::<nalgebra::Vector3<f64>>() / n;
    let ym = y.iter().map(|v| conv(*v)).sum::<nalgebra::Vector3<f64>>() / n;
    let mut m = Matrix3::zeros();
    for (bk, yk) in b.iter().zip(y) {
        m += (conv(*yk) - ym) * (conv(*bk) - bm).transpose();
    }
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let d = (u * vt).determinant().signum();
    u * Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, d)) * vt
}

/// Geodesic angle, from both the sine and the cosine so that small angles stay accurate.
fn rotation_error(r: Mat3, reference: &Matrix3<f64>) -> f64 {
    let e = to_na(r).transpose() * reference;
    let s = nalgebra::Vector3::new(
        e[(2, 1)] - e[(1, 2)],
        e[(0, 2)] - e[(2, 0)],
        e[(1, 0)] - e[(0, 1)],
    )
    .norm()
        / 2.0;
    s.atan2((e.trace() - 1.0) / 2.0)
}

#[test]
fn kabsch_matches_f64_on_well_conditioned_input() {
    let mut rng = Rng::new(10);
    let mut worst = 0.0f64;
    for i in 0..500 {
        let r = rng.rotation();
        let t = rng.in_cube(1.0);
        let b: Vec<Vec3> = (0..12).map(|_| rng.in_cube(0.5)).collect();
        let mut y: Vec<Vec3> = b.iter().map(|p| r * *p + t + rng.in_cube(0.02)).collect();
        if i % 4 == 0 {
            // Mirrored data: the best rotation is found through d = −1.
            for p in &mut y {
                p.z = -p.z;
            }
        }
        let k = kabsch(&b, &y);
        let err = rotation_error(k.rotation, &kabsch_rotation64(&b, &y));
        assert!((k.rotation.determinant() - 1.0).abs() < 1e-5);
        worst = worst.max(err);
    }
    assert!(worst < 1e-5, "worst rotation error {worst:.3e} rad");
}

#[test]
fn kabsch_never_returns_nan_on_degenerate_keypoints() {
    let mut rng = Rng::new(12);
    for _ in 0..200 {
        let dir = rng.unit_vector();
        let o = rng.in_cube(1.0);
        let line: Vec<Vec3> = (0..12).map(|_| o + dir * rng.range(-1.0, 1.0)).collect();
        let point = vec![o; 12];
        let plane: Vec<Vec3> = (0..12)
            .map(|_| Vec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 0.0))
            .collect();
        for (b, y) in [
            (&line, &line),
            (&plane, &line),
            (&line, &point),
            (&point, &plane),
            (&plane, &plane),
        ] {
            let k = kabsch(b, y);
            assert!(k.rotation.is_finite() && k.translation.is_finite() && k.s_signed.is_finite());
            assert!((k.rotation.determinant() - 1.0).abs() < 1e-4);
        }
    }
}
