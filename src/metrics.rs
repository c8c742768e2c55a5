//! Pose-error metrics (docs/ARCHITECTURE.md §9): ADD, ADD-S (bop_toolkit `adi`), accuracy@k·D and the VOCap
//! AUC of the YCB-Video toolbox.

use glam::Vec3;
use rayon::prelude::*;

use crate::math::Pose;
use crate::nn::KdTree;

/// ADD: mean distance between corresponding model points under the two poses.
pub fn add(points: &[Vec3], estimate: &Pose, truth: &Pose) -> f32 {
    let sum: f64 = points
        .iter()
        .map(|x| {
            estimate
                .transform_point(*x)
                .distance(truth.transform_point(*x)) as f64
        })
        .sum();
    (sum / points.len().max(1) as f64) as f32
}

/// ADD-S: mean over `x` of the distance from the truth-posed `x` to the nearest estimate-posed
/// point (`points` are the model's vertices V). Builds a k-d tree; use [`add_s_with_tree`]
/// (or [`crate::model::CadModel::add_s`]) to reuse one.
pub fn add_s(points: &[Vec3], estimate: &Pose, truth: &Pose) -> f32 {
    add_s_with_tree(points, &KdTree::new(points), estimate, truth)
}

/// ADD-S with a k-d tree over `points` (model frame): the nearest estimate-posed point to
/// `R_g x + t_g` is the nearest model point to `R_eᵀ(R_g x + t_g − t_e)`.
pub fn add_s_with_tree(points: &[Vec3], tree: &KdTree, estimate: &Pose, truth: &Pose) -> f32 {
    let sum: f64 = points
        .par_iter()
        .map(|x| {
            let q = estimate.inverse_transform_point(truth.transform_point(*x));
            tree.nearest_one(q).distance_sq.sqrt() as f64
        })
        .sum();
    (sum / points.len().max(1) as f64) as f32
}

/// Fraction of `errors` strictly below `threshold`.
pub fn accuracy(errors: &[f32], threshold: f32) -> f32 {
    if errors.is_empty() {
        return 0.0;
    }
    errors.iter().filter(|e| **e < threshold).count() as f32 / errors.len() as f32
}

/// VOCap AUC of the YCB-Video toolbox: errors above `threshold` count as misses, precision is
/// the cumulative fraction over *all* instances, made monotone by the toolbox's forward pass,
/// integrated over recall up to `threshold` and normalized by it.
pub fn auc_vocap(errors: &[f32], threshold: f32) -> f32 {
    let n = errors.len();
    if n == 0 {
        return 0.0;
    }
    let mut d: Vec<f64> = errors
        .iter()
        .map(|e| {
            if (*e as f64) > threshold as f64 || e.is_nan() {
                f64::INFINITY
            } else {
                *e as f64
            }
        })
        .collect();
    d.sort_by(|a, b| a.partial_cmp(b).expect("no NaN after mapping"));
    let finite: Vec<f64> = d.iter().copied().filter(|x| x.is_finite()).collect();
    let k = finite.len();
    if k == 0 {
        return 0.0;
    }
    let mut mrec = Vec::with_capacity(k + 2);
    let mut mpre = Vec::with_capacity(k + 2);
    mrec.push(0.0);
    mpre.push(0.0);
    for (i, e) in finite.iter().enumerate() {
        mrec.push(*e);
        mpre.push((i + 1) as f64 / n as f64);
    }
    mrec.push(threshold as f64);
    mpre.push(k as f64 / n as f64);
    for i in 1..mpre.len() {
        mpre[i] = mpre[i].max(mpre[i - 1]);
    }
    let mut ap = 0.0;
    for i in 1..mrec.len() {
        if mrec[i] != mrec[i - 1] {
            ap += (mrec[i] - mrec[i - 1]) * mpre[i];
        }
    }
    (ap / threshold as f64) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Mat3;

    #[test]
    fn auc_matches_the_design_example() {
        let auc = auc_vocap(&[0.01, 0.02, 0.2], 0.1);
        assert!((auc - 0.63333).abs() < 1e-4, "{auc}");
        assert_eq!(auc_vocap(&[0.5, 0.7], 0.1), 0.0);
        // All errors zero: full area.
        assert!((auc_vocap(&[0.0, 0.0], 0.1) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn add_and_adds_by_hand() {
        let pts = vec![Vec3::new(1.0, 0.0, 0.0), Vec3::new(-1.0, 0.0, 0.0)];
        let truth = Pose::IDENTITY;
        let shifted = Pose::new(Mat3::IDENTITY, Vec3::new(0.0, 3.0, 0.0));
        assert!((add(&pts, &shifted, &truth) - 3.0).abs() < 1e-6);
        // A half turn about z swaps the two points: ADD = 2, ADD-S = 0 (symmetric object).
        let flip = Pose::new(Mat3::from_rotation_z(std::f32::consts::PI), Vec3::ZERO);
        assert!((add(&pts, &flip, &truth) - 2.0).abs() < 1e-5);
        assert!(add_s(&pts, &flip, &truth) < 1e-5);
        assert_eq!(accuracy(&[0.1, 0.2, 0.3, 0.05], 0.2), 0.5);
    }
}
