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
