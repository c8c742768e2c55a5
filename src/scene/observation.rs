//! One object instance in one image (docs/ARCHITECTURE.md §2): camera, the detected mask (cropped to its
//! bounding box) and the observed points back-projected from the depth under the mask.

use glam::Vec3;

use super::camera::Camera;

/// A rectangle of pixels `[u0, u0+width) × [v0, v0+height)` with one coverage bit per pixel,
/// row-major. Masks and rendered silhouettes are both stored this way.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MaskRegion {
    pub u0: u32,
    pub v0: u32,
    pub width: u32,
    pub height: u32,
    /// One bit per pixel, 32 pixels per word, row-major within the region.
    pub bits: Vec<u32>,
}

/// Index of the first nonzero byte of `row`, eight bytes at a time (full-image masks are
/// mostly empty rows).
fn first_set(bytes: &[u8]) -> Option<usize> {
    let mut chunks = bytes.chunks_exact(8);
    let mut base = 0;
    for c in &mut chunks {
        if u64::from_ne_bytes(c.try_into().expect("8 bytes")) != 0 {
            return c.iter().position(|&b| b != 0).map(|i| base + i);
        }
        base += 8;
    }
    chunks
        .remainder()
        .iter()
        .position(|&b| b != 0)
        .map(|i| base + i)
}

/// Index of the last nonzero byte of `row`.
fn last_set(bytes: &[u8]) -> Option<usize> {
    let mut chunks = bytes.rchunks_exact(8);
    let mut end = bytes.len();
    for c in &mut chunks {
        if u64::from_ne_bytes(c.try_into().expect("8 bytes")) != 0 {
            return c.iter().rposition(|&b| b != 0).map(|i| end - 8 + i);
        }
        end -= 8;
    }
    chunks.remainder().iter().rposition(|&b| b != 0)
}

impl MaskRegion {
    /// An all-clear region.
    pub fn empty(u0: u32, v0: u32, width: u32, height: u32) -> Self {
        let n = (width as usize * height as usize).div_ceil(32);
        MaskRegion {
            u0,
            v0,
            width,
            height,
            bits: vec![0; n],
        }
    }

    /// The region of a full-image boolean mask cropped to its bounding box (a 0×0 region when
    /// the mask is empty).
    pub fn from_full(mask: &[bool], image_width: u32, image_height: u32) -> Self {
        Self::from_full_bytes(bytemuck::cast_slice(mask), image_width, image_height)
    }

    /// [`MaskRegion::from_full`] of a full-image mask of bytes, nonzero = in the mask (an
    /// 8-bit mask PNG's rows as decoded, without a copy per pixel).
    pub fn from_full_bytes(mask: &[u8], image_width: u32, image_height: u32) -> Self {
        let w = image_width as usize;
        let (mut u_lo, mut v_lo, mut u_hi, mut v_hi) = (usize::MAX, usize::MAX, 0, 0);
        for (v, row) in mask
            .chunks_exact(w.max(1))
            .take(image_height as usize)
            .enumerate()
        {
            if let Some(first) = first_set(row) {
                let last = last_set(row).unwrap_or(first);
                u_lo = u_lo.min(first);
                u_hi = u_hi.max(last + 1);
                v_lo = v_lo.min(v);
                v_hi = v + 1;
            }
        }
        if u_lo == usize::MAX {
            return MaskRegion::empty(0, 0, 0, 0);
        }
        let mut r = MaskRegion::empty(
            u_lo as u32,
            v_lo as u32,
            (u_hi - u_lo) as u32,
            (v_hi - v_lo) as u32,
        );
        let rw = u_hi - u_lo;
        for v in v_lo..v_hi {
            let base = (v - v_lo) * rw;
            for (u, &m) in mask[v * w + u_lo..v * w + u_hi].iter().enumerate() {
                // Bit `base + u` of the region (`set` without its bounds test: the rows and
                // columns are the region's own).
                let i = base + u;
                r.bits[i / 32] |= u32::from(m != 0) << (i % 32);
            }
        }
        r
    }

    #[inline]
    fn bit_index(&self, u: u32, v: u32) -> Option<usize> {
        if u < self.u0 || v < self.v0 || u >= self.u0 + self.width || v >= self.v0 + self.height {
            return None;
        }
        Some(((v - self.v0) * self.width + (u - self.u0)) as usize)
    }

    /// Whether image pixel (u, v) is set (false outside the region).
    #[inline]
    pub fn get(&self, u: u32, v: u32) -> bool {
        self.bit_index(u, v)
            .is_some_and(|i| self.bits[i / 32] >> (i % 32) & 1 == 1)
    }

    /// Sets image pixel (u, v); ignored outside the region.
    #[inline]
    pub fn set(&mut self, u: u32, v: u32) {
        if let Some(i) = self.bit_index(u, v) {
            self.bits[i / 32] |= 1 << (i % 32);
        }
    }

    /// Sets the pixels `u_lo..=u_hi` of row `v`, a word at a time (the span must lie in the
    /// region).
    pub fn set_span(&mut self, u_lo: u32, u_hi: u32, v: u32) {
        let (Some(first), Some(last)) = (self.bit_index(u_lo, v), self.bit_index(u_hi, v)) else {
            debug_assert!(false, "span ({u_lo}..={u_hi}, {v}) outside the region");
            return;
        };
        let (w0, w1) = (first / 32, last / 32);
        let head = u32::MAX << (first % 32);
        let tail = u32::MAX >> (31 - last % 32);
        if w0 == w1 {
            self.bits[w0] |= head & tail;
        } else {
            self.bits[w0] |= head;
            self.bits[w0 + 1..w1].fill(u32::MAX);
            self.bits[w1] |= tail;
        }
    }

    /// Number of set pixels.
    pub fn count(&self) -> u32 {
        self.bits.iter().map(|w| w.count_ones()).sum()
    }

    /// Number of pixels set in both (the regions must have the same placement).
    pub fn intersection_count(&self, other: &MaskRegion) -> u32 {
        debug_assert_eq!(
            (self.u0, self.v0, self.width, self.height),
            (other.u0, other.v0, other.width, other.height)
        );
        self.bits
            .iter()
            .zip(&other.bits)
            .map(|(a, b)| (a & b).count_ones())
            .sum()
    }

    /// The `n` (1–32) pixels from bit `i` on (row-major within the region), as the low bits of
    /// a word.
    #[inline]
    fn bits_at(&self, i: usize, n: u32) -> u32 {
        let (w, shift) = (i / 32, (i % 32) as u32);
        let lo = self.bits[w] >> shift;
        let hi = if shift > 0 && shift + n > 32 {
            self.bits[w + 1] << (32 - shift)
        } else {
            0
        };
        (lo | hi) & (u32::MAX >> (32 - n))
    }

    /// Number of pixels set in both, for regions placed anywhere (the pixels outside one of
    /// them are clear in it).
    pub fn overlap_count(&self, other: &MaskRegion) -> u32 {
        let u_lo = self.u0.max(other.u0);
        let u_hi = (self.u0 + self.width).min(other.u0 + other.width);
        let v_lo = self.v0.max(other.v0);
        let v_hi = (self.v0 + self.height).min(other.v0 + other.height);
        let mut count = 0;
        for v in v_lo..v_hi {
            let mut u = u_lo;
            while u < u_hi {
                let n = (u_hi - u).min(32);
                let index = |r: &MaskRegion| ((v - r.v0) * r.width + (u - r.u0)) as usize;
                count +=
                    (self.bits_at(index(self), n) & other.bits_at(index(other), n)).count_ones();
                u += n;
            }
        }
        count
    }

    /// Pixels set in the region, row-major.
    pub fn pixels(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        (self.v0..self.v0 + self.height)
            .flat_map(move |v| (self.u0..self.u0 + self.width).map(move |u| (u, v)))
            .filter(move |&(u, v)| self.get(u, v))
    }
}

/// One object instance to correct and certify.
#[derive(Clone, Debug)]
pub struct Observation {
    pub camera: Camera,
    /// Detected mask M, cropped to its bounding box.
    pub mask: MaskRegion,
    /// Observed points X (camera frame, mm): every mask pixel with depth > 0, row-major.
    pub points: Vec<Vec3>,
    /// Index of the CAD model in the library.
    pub model: usize,
}

impl Observation {
    /// Back-projects every pixel of `mask` with a positive depth (`depth_mm(u, v)`).
    pub fn from_depth(
        camera: Camera,
        mask: MaskRegion,
        model: usize,
        depth_mm: impl Fn(u32, u32) -> f32,
    ) -> Self {
        let points = mask
            .pixels()
            .filter_map(|(u, v)| {
                let z = depth_mm(u, v);
                (z > 0.0 && z.is_finite()).then(|| camera.back_project(u as f32, v as f32, z))
            })
            .collect();
        Observation {
            camera,
            mask,
            points,
            model,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Rng;

    /// Against a pixel-by-pixel count, on random regions placed apart, overlapping, nested,
    /// at word boundaries and empty.
    #[test]
    fn overlap_counts_the_pixels_set_in_both_wherever_they_lie() {
        let mut rng = Rng::new(9);
        let region = |rng: &mut Rng| {
            let (u0, v0) = (rng.below(40) as u32, rng.below(30) as u32);
            let (w, h) = (rng.below(70) as u32, rng.below(20) as u32);
            let density = [0.0, 0.1, 0.5, 1.0][rng.below(4)];
            let mut r = MaskRegion::empty(u0, v0, w, h);
            for v in v0..v0 + h {
                for u in u0..u0 + w {
                    if rng.f32() < density {
                        r.set(u, v);
                    }
                }
            }
            r
        };
        let mut nonzero = 0;
        for _ in 0..2000 {
            let (a, b) = (region(&mut rng), region(&mut rng));
            let want = a.pixels().filter(|&(u, v)| b.get(u, v)).count() as u32;
            assert_eq!(a.overlap_count(&b), want, "{a:?} {b:?}");
            assert_eq!(b.overlap_count(&a), want);
            if a.u0 == b.u0 && a.v0 == b.v0 && a.width == b.width && a.height == b.height {
                assert_eq!(a.intersection_count(&b), want);
            }
            nonzero += (want > 0) as u32;
        }
        assert!(nonzero > 300, "{nonzero}");
    }

    #[test]
    fn from_full_crops_to_the_bounding_box_and_keeps_every_pixel() {
        let mut rng = Rng::new(4);
        for case in 0..50 {
            let (w, h) = (1 + rng.below(40) as u32, 1 + rng.below(30) as u32);
            let density = [0.0, 0.01, 0.2, 1.0][case % 4];
            let full: Vec<bool> = (0..w * h).map(|_| rng.f32() < density).collect();
            let r = MaskRegion::from_full(&full, w, h);
            assert_eq!(r.count() as usize, full.iter().filter(|m| **m).count());
            for v in 0..h {
                for u in 0..w {
                    assert_eq!(
                        r.get(u, v),
                        full[(v * w + u) as usize],
                        "case {case} ({u}, {v})"
                    );
                }
            }
            if r.count() > 0 {
                // Tight: every border row and column of the region holds a pixel.
                let (u0, v0, u1, v1) = (r.u0, r.v0, r.u0 + r.width - 1, r.v0 + r.height - 1);
                assert!((u0..=u1).any(|u| r.get(u, v0)) && (u0..=u1).any(|u| r.get(u, v1)));
                assert!((v0..=v1).any(|v| r.get(u0, v)) && (v0..=v1).any(|v| r.get(u1, v)));
            }
        }
    }
}
