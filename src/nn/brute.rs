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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ties_go_to_the_lowest_index_and_every_sample_is_counted() {
        let a = Vec3::new(1.0, 2.0, 3.0);
        let samples = [Vec3::new(9.0, 9.0, 9.0), a, Vec3::ZERO, a];
        let mut pairs = 0;
        let nn = nearest_one_brute(&samples, a, &mut pairs);
        assert_eq!((nn.item, nn.distance_sq, pairs), (1, 0.0, 4));
        // Equidistant from two samples (±x): the first one listed.
        let pm = [Vec3::X, -Vec3::X];
        let nn = nearest_one_brute(&pm, Vec3::ZERO, &mut pairs);
        assert_eq!((nn.item, nn.distance_sq, pairs), (0, 1.0, 6));
        assert_eq!(nearest_one_brute(&[], a, &mut pairs), Nearest::NONE);
    }
}
