//! ADD-S (bop_toolkit `adi`) over a model's vertices, exact, with a kd-tree built once per
//! model in the model frame: each truth-posed vertex is moved into the estimate's model frame
//! (`q = R_eᵀ(R_g x + t_g − t_e)`) and its nearest vertex found there. Same value as
//! [`crate::metrics::add_s`], without its O(V²) cost.

use glam::Vec3;
use rayon::prelude::*;

use super::kdtree::KdTree;
use crate::math::Pose;

/// A model's vertices and their kd-tree.
pub struct AddsIndex {
    vertices: Vec<Vec3>,
    tree: KdTree,
}

impl AddsIndex {
    pub fn new(vertices: &[Vec3]) -> Self {
        AddsIndex {
            vertices: vertices.to_vec(),
            tree: KdTree::new(vertices),
        }
    }

    /// ADD-S of `estimate` against `truth`, mm.
    pub fn add_s(&self, estimate: &Pose, truth: &Pose) -> f32 {
        let sum: f64 = self
            .vertices
            .par_iter()
            .map(|x| {
                let q = estimate.inverse_transform_point(truth.transform_point(*x));
                (self.tree.nearest(q).0.sqrt()) as f64
            })
            .sum();
        (sum / self.vertices.len().max(1) as f64) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;

    #[test]
    fn equals_brute_force_add_s() {
        let mut rng = Rng::new(9);
        let v: Vec<Vec3> = (0..300).map(|_| rng.in_cube(50.0)).collect();
        let index = AddsIndex::new(&v);
        for _ in 0..5 {
            let truth = Pose::new(rng.rotation(), rng.in_cube(100.0));
            let est = Pose::new(rng.rotation(), truth.translation + rng.in_cube(20.0));
            let a = index.add_s(&est, &truth);
            let b = crate::metrics::add_s(&v, &est, &truth);
            assert!((a - b).abs() <= 1e-3 * b.max(1.0), "{a} vs {b}");
        }
    }
}
