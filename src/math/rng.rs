//! A seeded, portable random number generator (SplitMix64 seeding a xoshiro256**).
//!
//! Own code rather than the `rand` crate so that a seed gives the same dataset, the same
//! dense samples and the same noise on every platform and for every dependency version.

use glam::Vec3;

/// xoshiro256** seeded through SplitMix64.
#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// A generator for `seed`; equal seeds give equal streams.
    pub fn new(seed: u64) -> Self {
        let mut x = seed;
        let mut next = || {
            x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        };
        Rng {
            s: [next(), next(), next(), next()],
        }
    }

    /// A generator derived from this seed and a stream index, for per-item determinism
    /// that does not depend on iteration order.
    pub fn derive(seed: u64, stream: u64) -> Self {
        Rng::new(seed ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03).rotate_left(17))
    }

    pub fn next_u64(&mut self) -> u64 {
        let result = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1).
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }

    /// Uniform in [0, 1) with 53 bits.
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }

    /// Uniform integer in [0, n); `n` must be > 0.
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }

    /// A uniform sample of `m` of the indices `0..n` (all of them when `m ≥ n`), in
    /// increasing order: partial Fisher–Yates, then sorted.
    pub fn sample_indices_ordered(&mut self, n: usize, m: usize) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..n).collect();
        if m >= n {
            return idx;
        }
        for i in 0..m {
            let j = i + self.below(n - i);
            idx.swap(i, j);
        }
        idx.truncate(m);
        idx.sort_unstable();
        idx
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = self.f64().max(1e-300);
        let u2 = self.f64();
        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }

    /// Uniform in the cube [-h, h]³.
    pub fn in_cube(&mut self, h: f32) -> Vec3 {
        Vec3::new(self.range(-h, h), self.range(-h, h), self.range(-h, h))
    }

    /// Uniform on the unit sphere.
    pub fn unit_vector(&mut self) -> Vec3 {
        loop {
            let v = self.in_cube(1.0);
            let l = v.length_squared();
            if l > 1e-6 && l <= 1.0 {
                return v / l.sqrt();
            }
        }
    }

    /// A uniformly random rotation (from a uniform unit quaternion).
    pub fn rotation(&mut self) -> glam::Mat3 {
        let q = glam::Quat::from_xyzw(self.normal(), self.normal(), self.normal(), self.normal());
        glam::Mat3::from_quat(q.normalize())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_seeds_equal_streams_and_ranges_hold() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        for _ in 0..1000 {
            let x = a.f32();
            assert_eq!(x, b.f32());
            assert!((0.0..1.0).contains(&x));
        }
        assert_ne!(Rng::new(1).next_u64(), Rng::new(2).next_u64());
        let mut c = Rng::new(3);
        for _ in 0..1000 {
            assert!(c.below(5) < 5);
        }
    }

    /// Known answers of the published algorithms (SplitMix64 seeding xoshiro256**, as in Vigna's
    /// reference C code), computed by an independent implementation: any change to a constant,
    /// shift or rotation of the generator changes the stream, and with it every dataset.
    #[test]
    fn streams_equal_the_reference_algorithms() {
        let mut r = Rng::new(0);
        let want = [
            0x99ec5f36cb75f2b4,
            0xbf6e1f784956452a,
            0x1a5f849d4933e6e0,
            0x6aa594f1262d2d2c,
        ];
        for w in want {
            assert_eq!(r.next_u64(), w);
        }
        let mut r = Rng::new(42);
        let want = [
            0x15780b2e0c2ec716,
            0x6104d9866d113a7e,
            0xae17533239e499a1,
            0xecb8ad4703b360a1,
        ];
        for w in want {
            assert_eq!(r.next_u64(), w);
        }
        assert_eq!(Rng::derive(7, 3).next_u64(), 0x422002385aebaf3b);
        // The conversions take the top bits: 24 for f32, 53 for f64, 32 (times n) for below.
        let top = 0x99ec5f36cb75f2b4u64;
        assert_eq!(Rng::new(0).f32(), (top >> 40) as f32 / (1u64 << 24) as f32);
        assert_eq!(Rng::new(0).f64(), (top >> 11) as f64 / (1u64 << 53) as f64);
        assert_eq!(
            Rng::new(0).below(1000),
            (((top >> 32) * 1000) >> 32) as usize
        );
        assert_eq!(Rng::new(0).range(2.0, 4.0), 2.0 + 2.0 * Rng::new(0).f32());
    }

    /// The distributions: normal with mean 0 and variance 1, unit vectors of length 1 spread
    /// uniformly over the sphere (mean near 0, coordinates uniform), uniform cubes within their half-size, rotations orthonormal with
    /// det +1 whose z axes spread over the sphere, and ordered index samples of the right size,
    /// distinct, increasing and covering the range.
    #[test]
    fn distributions_have_their_moments() {
        let mut r = Rng::new(11);
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal() as f64).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
        assert!(xs.iter().any(|x| *x < -2.5) && xs.iter().any(|x| *x > 2.5));
        let mut sum = Vec3::ZERO;
        let mut polar = 0;
        for _ in 0..n {
            let v = r.unit_vector();
            assert!((v.length() - 1.0).abs() < 1e-5);
            sum += v;
            polar += (v.x.abs() > 0.9) as usize;
        }
        assert!((sum / n as f32).length() < 0.03, "{sum}");
        // On the uniform sphere each coordinate is uniform in [-1, 1] (Archimedes), so
        // |x| > 0.9 has probability 0.1; directions of points of the whole cube give 0.062.
        let polar = polar as f32 / n as f32;
        assert!((polar - 0.1).abs() < 0.01, "{polar}");
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for _ in 0..n {
            let c = r.in_cube(2.0);
            lo = lo.min(c);
            hi = hi.max(c);
        }
        assert!(
            lo.cmpge(Vec3::splat(-2.0)).all() && lo.cmplt(Vec3::splat(-1.99)).all(),
            "{lo}"
        );
        assert!(
            hi.cmplt(Vec3::splat(2.0)).all() && hi.cmpgt(Vec3::splat(1.99)).all(),
            "{hi}"
        );
        let mut z = Vec3::ZERO;
        for _ in 0..2000 {
            let m = r.rotation();
            assert!((m.determinant() - 1.0).abs() < 1e-4);
            assert!((m.transpose() * m).abs_diff_eq(glam::Mat3::IDENTITY, 1e-4));
            z += m.z_axis;
        }
        assert!((z / 2000.0).length() < 0.06, "{z}");
        let f: Vec<f32> = (0..n).map(|_| r.f32()).collect();
        let fm = f.iter().sum::<f32>() / n as f32;
        assert!(
            (fm - 0.5).abs() < 0.01 && f.iter().any(|x| *x > 0.999),
            "{fm}"
        );
        let g: Vec<f64> = (0..n).map(|_| r.f64()).collect();
        assert!((g.iter().sum::<f64>() / n as f64 - 0.5).abs() < 0.01);
        assert!(g.iter().all(|x| (0.0..1.0).contains(x)));
        let mut counts = [0usize; 7];
        for _ in 0..7000 {
            counts[r.below(7)] += 1;
        }
        assert!(counts.iter().all(|c| (800..1200).contains(c)), "{counts:?}");
        let s = r.sample_indices_ordered(50, 20);
        assert_eq!(s.len(), 20);
        assert!(s.windows(2).all(|w| w[0] < w[1]) && *s.last().unwrap() < 50);
        assert_eq!(r.sample_indices_ordered(5, 9), vec![0, 1, 2, 3, 4]);
        // Over many draws every index is chosen about m/n of the time.
        let mut seen = [0usize; 10];
        for _ in 0..3000 {
            for i in r.sample_indices_ordered(10, 3) {
                seen[i] += 1;
            }
        }
        assert!(seen.iter().all(|c| (750..1050).contains(c)), "{seen:?}");
    }
}
