//! An exact nearest-neighbour k-d tree over a fixed point set (the model's vertices), for
//! metrics where distances are unbounded (ADD-S), so no truncation radius applies.
//!
//! The tree is implicit: points are reordered so that every range `[lo, hi)` has its splitting
//! point at the middle, split axis = depth mod 3.

use glam::Vec3;

use super::Nearest;

/// A static, balanced k-d tree.
#[derive(Clone, Debug, Default)]
pub struct KdTree {
    points: Vec<Vec3>,
    /// Original index of each reordered point.
    items: Vec<u32>,
}

impl KdTree {
    pub fn new(points: &[Vec3]) -> Self {
        let mut order: Vec<(Vec3, u32)> = points
            .iter()
            .enumerate()
            .map(|(i, p)| (*p, i as u32))
            .collect();
        build(&mut order, 0);
        KdTree {
            points: order.iter().map(|p| p.0).collect(),
            items: order.iter().map(|p| p.1).collect(),
        }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The exact nearest point to `q` (lowest original index on ties is not guaranteed).
    pub fn nearest_one(&self, q: Vec3) -> Nearest {
        let mut best = Nearest::NONE;
        self.search(q, 0, self.points.len(), 0, &mut best);
        best
    }

    fn search(&self, q: Vec3, lo: usize, hi: usize, depth: usize, best: &mut Nearest) {
        if lo >= hi {
            return;
        }
        let mid = (lo + hi) / 2;
        let p = self.points[mid];
        let d = p.distance_squared(q);
        if d < best.distance_sq {
            *best = Nearest {
                distance_sq: d,
                item: self.items[mid],
            };
        }
        let axis = depth % 3;
        let diff = q[axis] - p[axis];
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(q, near.0, near.1, depth + 1, best);
        if diff * diff < best.distance_sq {
            self.search(q, far.0, far.1, depth + 1, best);
        }
    }
}

fn build(points: &mut [(Vec3, u32)], depth: usize) {
    if points.len() <= 1 {
        return;
    }
    let axis = depth % 3;
    let mid = points.len() / 2;
    points.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    let (left, right) = points.split_at_mut(mid);
    build(left, depth + 1);
    build(&mut right[1..], depth + 1);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;
    use crate::nn::nearest_one_brute;

    #[test]
    fn equals_brute_force_distances() {
        let mut rng = Rng::new(1);
        let pts: Vec<Vec3> = (0..2000).map(|_| rng.in_cube(1.0)).collect();
        let tree = KdTree::new(&pts);
        assert_eq!(tree.len(), 2000);
        assert!(!tree.is_empty());
        let empty = KdTree::new(&[]);
        assert_eq!((empty.len(), empty.is_empty()), (0, true));
        assert_eq!(empty.nearest_one(Vec3::ONE), Nearest::NONE);
        let mut pairs = 0;
        for _ in 0..2000 {
            let q = rng.in_cube(3.0);
            let a = tree.nearest_one(q);
            let b = nearest_one_brute(&pts, q, &mut pairs);
            assert_eq!(a.distance_sq, b.distance_sq);
            assert_eq!(pts[a.item as usize].distance_squared(q), a.distance_sq);
        }
    }
}
