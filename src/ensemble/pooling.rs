//! Robust pooling (paper §V): a per-point score MLP (one hidden layer, ReLU) over point
//! features; the top-scored n′ points are kept, so a downstream keypoint regressor sees the
//! object rather than the outliers that farthest-point sampling would pick. The weights come
//! from training; this is the inference path.

use crate::error::{Error, Result};

/// `score(f) = w2 · relu(W1 f + b1) + b2`.
#[derive(Clone, Debug, PartialEq)]
pub struct RobustPooling {
    /// Hidden × input, row-major.
    pub w1: Vec<f32>,
    pub b1: Vec<f32>,
    pub w2: Vec<f32>,
    pub b2: f32,
    pub input: usize,
}

impl RobustPooling {
    /// Checks the shapes: `w1` is `hidden × input`, `b1` and `w2` have `hidden` entries.
    pub fn new(w1: Vec<f32>, b1: Vec<f32>, w2: Vec<f32>, b2: f32, input: usize) -> Result<Self> {
        let hidden = b1.len();
        if w1.len() != hidden * input || w2.len() != hidden || input == 0 {
            return Err(Error::invalid(
                "robust pooling",
                "weights",
                format!("w1 has {} values, expected {hidden}×{input}; w2 has {} values, expected {hidden}", w1.len(), w2.len()),
            ));
        }
        Ok(RobustPooling {
            w1,
            b1,
            w2,
            b2,
            input,
        })
    }

    /// The score of one point's features.
    pub fn score(&self, features: &[f32]) -> f32 {
        let mut s = self.b2;
        for (h, (b, w)) in self.b1.iter().zip(&self.w2).enumerate() {
            let row = &self.w1[h * self.input..(h + 1) * self.input];
            let a = b + row.iter().zip(features).map(|(x, y)| x * y).sum::<f32>();
            s += w * a.max(0.0);
        }
        s
    }

    /// Indices of the `keep` best-scored points (features are `input` values per point), in
    /// decreasing score, ties by lower index.
    pub fn select(&self, features: &[f32], keep: usize) -> Vec<usize> {
        let n = features.len() / self.input;
        let scores: Vec<f32> = (0..n)
            .map(|i| self.score(&features[i * self.input..(i + 1) * self.input]))
            .collect();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
        order.truncate(keep);
        order
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_points_the_mlp_scores_highest() {
        // One hidden unit that fires on the first feature: points with a large first feature
        // win.
        let p = RobustPooling::new(vec![1.0, 0.0], vec![0.0], vec![2.0], -1.0, 2).unwrap();
        assert_eq!(p.score(&[3.0, 9.0]), 5.0);
        assert_eq!(p.score(&[-3.0, 9.0]), -1.0);
        let f = [0.1, 0.0, 5.0, 0.0, -2.0, 0.0, 3.0, 0.0];
        assert_eq!(p.select(&f, 2), vec![1, 3]);
        assert!(RobustPooling::new(vec![1.0], vec![0.0, 0.0], vec![1.0], 0.0, 2).is_err());
    }
}
