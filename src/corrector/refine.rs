//! Truncated least-squares (TLS) refinement of a pose against the model's certificate samples:
//! point-to-point ([`tls_step`], the Kabsch fit of the pairs) and point-to-plane
//! ([`tls_step_plane`], a Gauss–Newton step on the distances along the normals of the samples'
//! triangles). The multi-start corrector ([`crate::multistart`]) ends with these steps.

use glam::{Mat3, Vec3};

use crate::math::{kabsch_of_sums, PairSums, Pose};
use crate::model::CadModel;
use crate::nn::Nearest;

/// One TLS refinement step: the Kabsch fit of the pairs (nearest certificate sample, observed
/// point) closer than `c`·D, given `nearest[j]` of each observed point `points[j]` posed by
/// the current pose into the model frame (in units of D). `None` with fewer than 3 pairs. Also
/// returns the number of pairs. Inlined into its callers' wide copies (`math::isa`).
#[inline(always)]
pub fn tls_step(
    model: &CadModel,
    points: &[Vec3],
    nearest: &[Nearest],
    c: f32,
) -> (Option<Pose>, usize) {
    let mut sums = PairSums::default();
    for (x, nn) in points.iter().zip(nearest) {
        if let Some(s) = tls_pair(model, nn, c) {
            sums.add(s, *x);
        }
    }
    tls_step_from(model, points, nearest, c, sums)
}

/// The model side of point `x`'s pair in [`tls_step`] given its nearest sample `nn` (mm,
/// model frame), or `None` where it is not paired (farther than `c`·D, or no sample).
#[inline(always)]
pub fn tls_pair(model: &CadModel, nn: &Nearest, c: f32) -> Option<Vec3> {
    (nn.distance_sq < c * c && nn.item != u32::MAX)
        .then(|| model.certificate_samples_normalized[nn.item as usize] * model.diameter)
}

/// [`tls_step`] from the first pass's `sums` (each pair's [`tls_pair`] and point, added in
/// point order), for a caller that walked the pairs already: the same pose, bit for bit.
#[inline(always)]
pub fn tls_step_from(
    model: &CadModel,
    points: &[Vec3],
    nearest: &[Nearest],
    c: f32,
    sums: PairSums,
) -> (Option<Pose>, usize) {
    // The pairs in point order, registered without collecting them (the same bits).
    let pairs = || {
        points
            .iter()
            .zip(nearest)
            .filter_map(move |(x, nn)| tls_pair(model, nn, c).map(|s| (s, *x)))
    };
    let (k, count) = kabsch_of_sums(sums, 3, pairs);
    (k.map(|k| Pose::new(k.rotation, k.translation)), count)
}

/// One TLS point-to-plane step (Gauss–Newton on Σ ((T⁻¹x − q)·n)², linearized about `pose`):
/// the same pairs as [`tls_step`], each observed point's distance measured along the normal of
/// the triangle its nearest certificate sample lies on. It converges in a few steps where the
/// point-to-point step slides slowly along flat faces. A slightly damped solve keeps the
/// directions a flat or round surface does not constrain where they are. `None` with fewer
/// than 6 pairs or a singular system. Also returns the number of pairs.
pub fn tls_step_plane(
    model: &CadModel,
    points: &[Vec3],
    nearest: &[Nearest],
    c: f32,
    pose: &Pose,
) -> (Option<Pose>, usize) {
    let (mut a, b, count) = plane_system(model, points, nearest, c, pose);
    if count < 6 {
        return (None, count);
    }
    let damping = 1e-6 * (0..6).map(|k| a[k][k]).sum::<f64>() / 6.0 + 1e-12;
    for (k, row) in a.iter_mut().enumerate() {
        row[k] += damping;
    }
    let Some(delta) = solve6(a, b) else {
        return (None, count);
    };
    let omega = glam::DVec3::new(delta[0], delta[1], delta[2]);
    let v = glam::DVec3::new(delta[3], delta[4], delta[5]) * model.diameter as f64;
    // y' = R_δ y + v in the model frame: x = R R_δᵀ (y' − v) + t.
    let r_delta = Mat3::from_axis_angle(omega.normalize_or_zero().as_vec3(), omega.length() as f32);
    let rotation = pose.rotation * r_delta.transpose();
    let translation = pose.translation - rotation * v.as_vec3();
    (Some(Pose::new(rotation, translation)), count)
}

/// The normal equations `JᵀJ δ = −Jᵀr` of [`tls_step_plane`] (in units of D, f64) and the
/// number of pairs, each pair's row `J = [y × n, n]`, `r = (y − q)·n`, summed in point order.
fn plane_system(
    model: &CadModel,
    points: &[Vec3],
    nearest: &[Nearest],
    c: f32,
    pose: &Pose,
) -> ([[f64; 6]; 6], [f64; 6], usize) {
    let inv_d = 1.0 / model.diameter as f64;
    let r_t = pose.rotation.transpose();
    let mut a = [[0.0f64; 6]; 6];
    let mut b = [0.0f64; 6];
    let mut count = 0;
    for (x, nn) in points.iter().zip(nearest) {
        if !(nn.distance_sq < c * c && nn.item != u32::MAX) {
            continue;
        }
        count += 1;
        let y = (r_t * (*x - pose.translation)).as_dvec3() * inv_d;
        let q = model.certificate_samples_normalized[nn.item as usize].as_dvec3();
        let n = model.certificate_normals[nn.item as usize].as_dvec3();
        let j = {
            let w = y.cross(n);
            [w.x, w.y, w.z, n.x, n.y, n.z]
        };
        let r0 = (y - q).dot(n);
        // JᵀJ's upper triangle; the lower is the same sums (ju·jv and jv·ju are the same
        // product, added in the same order), copied below.
        for (u, ju) in j.iter().enumerate() {
            for (v, jv) in j.iter().enumerate().skip(u) {
                a[u][v] += ju * jv;
            }
            b[u] -= ju * r0;
        }
    }
    for u in 0..6 {
        for v in 0..u {
            a[u][v] = a[v][u];
        }
    }
    (a, b, count)
}

/// `a x = b` by Gaussian elimination with partial pivoting; `None` when a pivot vanishes.
fn solve6(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> Option<[f64; 6]> {
    for col in 0..6 {
        let pivot = (col..6).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-300 || !a[pivot][col].is_finite() {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..6 {
            let f = a[row][col] / a[col][col];
            for k in col..6 {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0f64; 6];
    for row in (0..6).rev() {
        let s: f64 = (row + 1..6).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;
    use crate::model::{load_models_dir, CadModelOptions};

    /// The normal equations of the point-to-plane step, upper triangle summed and mirrored, are
    /// bit for bit the full 6 × 6 sums of every pair's `JᵀJ` and `−Jᵀr` in point order (pairs
    /// beyond the truncation and unpaired points skipped), on every bundled model.
    #[test]
    fn the_plane_system_is_the_full_sum_of_every_pair() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models");
        let lib = load_models_dir(&dir, &CadModelOptions::default()).unwrap();
        let mut rng = Rng::new(21);
        for model in &lib.models {
            let d = model.diameter;
            let pose = Pose::new(rng.rotation(), Vec3::new(10.0, -5.0, 700.0));
            let samples = &model.certificate_samples_normalized;
            let (mut points, mut nearest) = (Vec::new(), Vec::new());
            for k in 0..500 {
                let item = rng.below(samples.len());
                let s = samples[item] * d + rng.unit_vector() * rng.range(0.0, 0.08) * d;
                points.push(pose.transform_point(s));
                let distance_sq = rng.range(0.0, 0.1).powi(2);
                let item = if k % 17 == 0 { u32::MAX } else { item as u32 };
                nearest.push(Nearest { distance_sq, item });
            }
            let c = 0.07;
            let (a, b, count) = plane_system(model, &points, &nearest, c, &pose);
            let (mut want_a, mut want_b, mut want_count) = ([[0.0f64; 6]; 6], [0.0f64; 6], 0);
            let r_t = pose.rotation.transpose();
            for (x, nn) in points.iter().zip(&nearest) {
                if !(nn.distance_sq < c * c && nn.item != u32::MAX) {
                    continue;
                }
                want_count += 1;
                let y = (r_t * (*x - pose.translation)).as_dvec3() * (1.0 / d as f64);
                let q = samples[nn.item as usize].as_dvec3();
                let n = model.certificate_normals[nn.item as usize].as_dvec3();
                let w = y.cross(n);
                let j = [w.x, w.y, w.z, n.x, n.y, n.z];
                let r0 = (y - q).dot(n);
                for u in 0..6 {
                    for v in 0..6 {
                        want_a[u][v] += j[u] * j[v];
                    }
                    want_b[u] -= j[u] * r0;
                }
            }
            assert!(want_count > 200, "{want_count} pairs");
            assert_eq!(count, want_count);
            assert_eq!(
                a.map(|r| r.map(f64::to_bits)),
                want_a.map(|r| r.map(f64::to_bits))
            );
            assert_eq!(b.map(f64::to_bits), want_b.map(f64::to_bits));
        }
    }
}
