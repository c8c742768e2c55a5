//! The multi-start corrector's hypotheses and choices: starts rotated about ỹ's centroid, the
//! probe subsample, the best starts by objective, one hypothesis per basin, and when the
//! refinement has settled ([`super`] explains the method).

use glam::{Mat3, Vec3};

use crate::math::Pose;
use crate::model::CadModel;

/// `keypoints` rotated by `r` about their centroid.
pub fn rotate_about_centroid(keypoints: &[Vec3], r: Mat3) -> Vec<Vec3> {
    let c = keypoints.iter().copied().sum::<Vec3>() / keypoints.len().max(1) as f32;
    keypoints.iter().map(|k| c + r * (*k - c)).collect()
}

/// At most `n` of `points`, evenly strided from the first (all of them when there are fewer).
pub fn strided_subsample(points: &[Vec3], n: usize) -> Vec<Vec3> {
    let stride = points.len().div_ceil(n.max(1)).max(1);
    points.iter().step_by(stride).copied().collect()
}

/// The indices of the `k` lowest objectives, lowest first (NaN last; ties go to the lower
/// index).
pub fn best_starts(objectives: &[f32], k: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..objectives.len()).collect();
    order.sort_by(|&a, &b| {
        let (fa, fb) = (objectives[a], objectives[b]);
        fa.is_nan()
            .cmp(&fb.is_nan())
            .then(fa.total_cmp(&fb))
            .then(a.cmp(&b))
    });
    order.truncate(k);
    order
}

/// The index of the lowest objective (NaN never wins; ties go to the lower index).
pub fn best_start(objectives: &[f32]) -> usize {
    best_starts(objectives, 1).first().copied().unwrap_or(0)
}

/// The indices of `poses` (in order of preference) that lie at least `apart`·`d` from every
/// earlier one kept, in that order, for an object of diameter `d`; the distance is translation
/// plus rotation angle · d/2 (a point on the object's bounding sphere moves about that far).
pub fn distinct_starts(d: f32, poses: &[Pose], apart: f32) -> Vec<usize> {
    let mut kept: Vec<usize> = Vec::new();
    for (k, p) in poses.iter().enumerate() {
        let far = kept.iter().all(|&j| {
            let q = &poses[j];
            (p.translation - q.translation).length() + q.rotation_angle_to(p) * d * 0.5 >= apart * d
        });
        if far {
            kept.push(k);
        }
    }
    kept
}

/// Whether the TLS refinement has stopped moving: translation change plus rotation change
/// (radians, times D) below 1e-4·D.
pub fn settled(model: &CadModel, before: &Pose, after: &Pose) -> bool {
    let moved = (after.translation - before.translation).length()
        + before.rotation_angle_to(after) * model.diameter;
    moved < 1e-4 * model.diameter
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::multistart::MultistartParams;

    #[test]
    fn starts_are_the_estimate_then_rotations_about_its_centroid() {
        let p = MultistartParams::default();
        let r = p.rotations();
        assert_eq!(r.len(), 13);
        assert_eq!(r[0], Mat3::IDENTITY);
        let kp = [
            Vec3::new(1.0, 0.0, 10.0),
            Vec3::new(-1.0, 0.0, 10.0),
            Vec3::new(0.0, 2.0, 10.0),
        ];
        let c = Vec3::new(0.0, 2.0 / 3.0, 10.0);
        for m in &r[1..] {
            let out = rotate_about_centroid(&kp, *m);
            let oc = out.iter().copied().sum::<Vec3>() / 3.0;
            assert!((oc - c).length() < 1e-5);
            // Distances to the centroid are kept, the configuration moved.
            for (a, b) in kp.iter().zip(&out) {
                assert!(((*a - c).length() - (*b - c).length()).abs() < 1e-5);
            }
            assert!(out.iter().zip(&kp).any(|(a, b)| (*a - *b).length() > 0.1));
        }
        // +30° about z turns x toward y.
        let z30 = r[5];
        assert!((z30 * Vec3::X - Vec3::new(0.866_025_4, 0.5, 0.0)).length() < 1e-5);
    }

    #[test]
    fn subsample_and_selection() {
        let pts: Vec<Vec3> = (0..10).map(|i| Vec3::splat(i as f32)).collect();
        assert_eq!(strided_subsample(&pts, 4).len(), 4); // stride 3: 0, 3, 6, 9
        assert_eq!(strided_subsample(&pts, 4)[3], Vec3::splat(9.0));
        assert_eq!(strided_subsample(&pts, 100).len(), 10);
        assert_eq!(strided_subsample(&pts, 5).len(), 5);
        assert_eq!(best_start(&[3.0, 1.0, 1.0, 2.0]), 1);
        assert_eq!(best_start(&[f32::NAN, 2.0, 1.0]), 2);
        assert_eq!(best_start(&[0.5, f32::NAN]), 0);
        assert_eq!(
            best_starts(&[3.0, f32::NAN, 1.0, 1.0, 0.5], 3),
            vec![4, 2, 3]
        );
        assert_eq!(best_starts(&[f32::NAN, 2.0], 5), vec![1, 0]);
    }

    #[test]
    fn distinct_starts_drop_near_duplicates_in_order() {
        let at = |x: f32, deg: f32| {
            Pose::new(
                Mat3::from_axis_angle(Vec3::Z, deg.to_radians()),
                Vec3::new(x, 0.0, 500.0),
            )
        };
        // D = 100, apart 0.05 → 5 mm; 0.1 rad of rotation counts 5 mm.
        let poses = [
            at(0.0, 0.0),
            at(4.0, 0.0),   // 4 mm from the first: same basin
            at(6.0, 0.0),   // 6 mm: distinct
            at(0.0, 2.0),   // 1.7 mm of rotation: same as the first
            at(0.0, 10.0),  // 8.7 mm: distinct
            at(10.0, 10.0), // 10 mm from the last kept, 11.5 from #2: distinct
        ];
        assert_eq!(distinct_starts(100.0, &poses, 0.05), vec![0, 2, 4, 5]);
        assert_eq!(distinct_starts(100.0, &poses, 0.0), vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(distinct_starts(100.0, &poses[..1], 1.0), vec![0]);
        assert!(distinct_starts(100.0, &[], 0.05).is_empty());
    }
}
