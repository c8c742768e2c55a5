//! An exact nearest-neighbour kd-tree over a fixed point set (a model's vertices), stored
//! implicitly: each slice's median along the level's axis is its node, the halves its
//! subtrees. Ties go to the lowest original index, as brute force would.

use glam::Vec3;

/// Points reordered into an implicit kd-tree.
#[derive(Clone, Debug)]
pub struct KdTree {
    points: Vec<(Vec3, u32)>,
}

fn build(points: &mut [(Vec3, u32)], depth: usize) {
    if points.len() <= 1 {
        return;
    }
    let axis = depth % 3;
    let mid = points.len() / 2;
    points.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    let (lo, hi) = points.split_at_mut(mid);
    build(lo, depth + 1);
    build(&mut hi[1..], depth + 1);
}

impl KdTree {
    pub fn new(points: &[Vec3]) -> Self {
        let mut pts: Vec<(Vec3, u32)> = points.iter().copied().zip(0u32..).collect();
        build(&mut pts, 0);
        KdTree { points: pts }
    }

    /// `(squared distance, index)` of the nearest point to `q` (`(∞, u32::MAX)` when empty).
    pub fn nearest(&self, q: Vec3) -> (f32, u32) {
        let mut best = (f32::INFINITY, u32::MAX);
        self.search(&self.points, 0, q, &mut best);
        best
    }

    fn search(&self, pts: &[(Vec3, u32)], depth: usize, q: Vec3, best: &mut (f32, u32)) {
        if pts.is_empty() {
            return;
        }
        let mid = pts.len() / 2;
        let (p, i) = pts[mid];
        let d = p.distance_squared(q);
        if d < best.0 || (d == best.0 && i < best.1) {
            *best = (d, i);
        }
        let axis = depth % 3;
        let diff = q[axis] - p[axis];
        let (near, far) = if diff < 0.0 {
            (&pts[..mid], &pts[mid + 1..])
        } else {
            (&pts[mid + 1..], &pts[..mid])
        };
        self.search(near, depth + 1, q, best);
        if diff * diff <= best.0 {
            self.search(far, depth + 1, q, best);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;

    #[test]
    fn matches_brute_force_on_random_queries() {
        let mut rng = Rng::new(5);
        let pts: Vec<Vec3> = (0..500).map(|_| rng.in_cube(10.0)).collect();
        let tree = KdTree::new(&pts);
        for _ in 0..500 {
            let q = rng.in_cube(14.0);
            let brute = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (p.distance_squared(q), i as u32))
                .fold(
                    (f32::INFINITY, u32::MAX),
                    |a, b| if b.0 < a.0 { b } else { a },
                );
            assert_eq!(tree.nearest(q), brute);
        }
    }
}
