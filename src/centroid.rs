//! Robust centroid by graduated non-convexity with a TLS loss (paper §V, authors' code):
//! `c̄ = D/1.9`, at most 100 iterations, `μ₀ = c̄²/(2·max r²)`, `μ ← 1.4μ`, weights
//! `w = 1` if `r² ≤ μ/(1+μ)·c̄²`, `0` if `r² > (μ+1)/μ·c̄²`, else `√(μ(μ+1))·c̄/r − μ`; stop
//! when the cost `Σ w·r` changes by ≤ 1e-5. Falls back to the mean when every weight is 0.

use glam::Vec3;

/// The GNC-TLS robust centre of `points` for an object of diameter `diameter`.
pub fn robust_centroid(points: &[Vec3], diameter: f32) -> Vec3 {
    if points.is_empty() {
        return Vec3::ZERO;
    }
    let mean = points.iter().copied().sum::<Vec3>() / points.len() as f32;
    let c_bar = diameter / 1.9;
    let c2 = c_bar * c_bar;
    let mut x = mean;
    let max_r2 = points
        .iter()
        .map(|p| p.distance_squared(x))
        .fold(0.0f32, f32::max);
    if max_r2 == 0.0 {
        return x;
    }
    let mut mu = c2 / (2.0 * max_r2);
    let mut cost_prev = f32::INFINITY;
    let mut w = vec![0.0f32; points.len()];
    for _ in 0..100 {
        let mut cost = 0.0;
        for (wi, p) in w.iter_mut().zip(points) {
            let r2 = p.distance_squared(x);
            let r = r2.sqrt();
            *wi = if r2 <= mu / (1.0 + mu) * c2 {
                1.0
            } else if r2 > (mu + 1.0) / mu * c2 {
                0.0
            } else {
                (mu * (mu + 1.0)).sqrt() * c_bar / r - mu
            };
            cost += *wi * r;
        }
        let wsum: f32 = w.iter().sum();
        if wsum <= 0.0 {
            return mean;
        }
        x = w.iter().zip(points).map(|(wi, p)| *p * *wi).sum::<Vec3>() / wsum;
        if (cost - cost_prev).abs() <= 1e-5 {
            break;
        }
        cost_prev = cost;
        mu *= 1.4;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;

    #[test]
    fn ignores_a_far_outlier_cluster() {
        let mut rng = Rng::new(2);
        let centre = Vec3::new(10.0, -5.0, 300.0);
        let mut pts: Vec<Vec3> = (0..300).map(|_| centre + rng.in_cube(25.0)).collect();
        let inlier_mean = pts.iter().copied().sum::<Vec3>() / pts.len() as f32;
        pts.extend((0..120).map(|_| centre + Vec3::new(400.0, 0.0, 0.0) + rng.in_cube(20.0)));
        let mean = pts.iter().copied().sum::<Vec3>() / pts.len() as f32;
        let c = robust_centroid(&pts, 80.0);
        assert!((mean - centre).length() > 100.0);
        assert!((c - inlier_mean).length() < 5.0, "{c} vs {inlier_mean}");
    }
}
