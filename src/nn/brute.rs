//! Brute-force nearest neighbour over all samples. CPU twin of the brute-force search in
//! `shaders/shared/nn.wgsl`.

use glam::Vec3;

use super::Nearest;

/// The nearest of `samples` to `q`; ties go to the lowest index.
#[inline]
pub fn nearest_one_brute(samples: &[Vec3], q: Vec3, pairs: &mut u64) -> Nearest {
    let mut best = Nearest::NONE;
    for (j, c) in samples.iter().enumerate() {
        let d = c.distance_squared(q);
        if d < best.distance_sq {
            best = Nearest {
                distance_sq: d,
                item: j as u32,
            };
        }
    }
    *pairs += samples.len() as u64;
    best
}
