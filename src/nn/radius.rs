//! A hash grid over a point cloud for fixed-radius nearest-neighbour queries (ICP
//! correspondences, where the cloud changes per observation and the radius is fixed).

use std::collections::HashMap;

use glam::{IVec3, Vec3};

use super::Nearest;

/// Points bucketed in cubes of the query radius.
pub struct PointHash<'a> {
    points: &'a [Vec3],
    cell: f32,
    buckets: HashMap<IVec3, Vec<u32>>,
}

impl<'a> PointHash<'a> {
    /// Buckets `points` for queries with `radius`.
    pub fn new(points: &'a [Vec3], radius: f32) -> Self {
        let mut buckets: HashMap<IVec3, Vec<u32>> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            buckets
                .entry((*p / radius).floor().as_ivec3())
                .or_default()
                .push(i as u32);
        }
        PointHash {
            points,
            cell: radius,
            buckets,
        }
    }

    /// The nearest point within the radius, lowest index on ties, or [`Nearest::NONE`].
    pub fn nearest_one_with_max_dist(&self, q: Vec3, pairs: &mut u64) -> Nearest {
        let c = (q / self.cell).floor().as_ivec3();
        let mut best = Nearest::NONE;
        let r2 = self.cell * self.cell;
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if let Some(b) = self.buckets.get(&(c + IVec3::new(dx, dy, dz))) {
                        *pairs += b.len() as u64;
                        for &i in b {
                            let d = self.points[i as usize].distance_squared(q);
                            if d <= r2
                                && (d < best.distance_sq
                                    || (d == best.distance_sq && i < best.item))
                            {
                                best = Nearest {
                                    distance_sq: d,
                                    item: i,
                                };
                            }
                        }
                    }
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;
    use crate::nn::nearest_one_brute;

    #[test]
    fn equals_brute_force_within_the_radius_and_none_beyond() {
        let mut rng = Rng::new(8);
        let mut points: Vec<Vec3> = (0..2000).map(|_| rng.in_cube(1.0)).collect();
        // A duplicate of point 5 with a higher index: ties go to the lower index.
        points.push(points[5]);
        let r = 0.1;
        let hash = PointHash::new(&points, r);
        let (mut ph, mut pb) = (0u64, 0u64);
        let (mut within, mut beyond) = (0, 0);
        for k in 0..5000 {
            let q = if k == 0 { points[5] } else { rng.in_cube(1.3) };
            let h = hash.nearest_one_with_max_dist(q, &mut ph);
            let b = nearest_one_brute(&points, q, &mut pb);
            if b.distance_sq <= r * r {
                within += 1;
                assert_eq!(h, b, "query {k} at {q}");
            } else {
                beyond += 1;
                assert_eq!(h, Nearest::NONE, "query {k} at {q}");
            }
        }
        assert!(
            within > 1000 && beyond > 500,
            "{within} within, {beyond} beyond"
        );
        assert!(ph > 0 && ph * 10 < pb, "hash {ph} pairs, brute {pb}");
    }

    #[test]
    fn a_tie_across_buckets_goes_to_the_lower_index() {
        // q in cell x = 1 (cells of 1/8), two points exactly 3/32 from it in cells x = 0 and
        // x = 2. Cell 0 is visited first and holds the higher index.
        let q = Vec3::new(0.1875, 0.0625, 0.0625);
        let points = [
            Vec3::new(0.9, 0.9, 0.9),
            Vec3::new(0.28125, 0.0625, 0.0625),
            Vec3::new(0.09375, 0.0625, 0.0625),
        ];
        let hash = PointHash::new(&points, 0.125);
        let nn = hash.nearest_one_with_max_dist(q, &mut 0);
        assert_eq!(nn, nearest_one_brute(&points, q, &mut 0));
        assert_eq!(nn.item, 1);
        assert_eq!(nn.distance_sq, 0.09375 * 0.09375);
    }
}
