//! COCO run-length encoding of masks, as pycocotools writes it: the image is scanned
//! column-major (down the first column, then the next), and `counts` alternates run lengths
//! of 0s and 1s, starting with 0s. `counts` is either that list of integers ("uncompressed")
//! or COCO's compressed string: each count, after the third minus the count two before it,
//! written as a signed little-endian base-32 number, 5 bits per character (0x20 = more
//! characters follow, 0x10 in the last one = negative), offset by 48 (`maskApi.c`,
//! `rleToString` / `rleFrString`).
//!
//! Decoding never allocates more than the image it is checked against: the size must be the
//! depth image's and the counts must sum to exactly `h·w` (in 64-bit arithmetic), before any
//! pixel is written.

use crate::scene::MaskRegion;

/// A decoded run-length mask: `size` is `[height, width]` as in COCO.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rle {
    pub height: u32,
    pub width: u32,
    /// Alternating runs of 0s and 1s (0s first), column-major.
    pub counts: Vec<u32>,
}

/// The most characters one compressed count may take: 7 give 35 bits, enough for any u32
/// run; more could only encode a value no image has.
const MAX_CHARS_PER_COUNT: usize = 7;

/// Parses COCO's compressed counts string. Errors say what is wrong and at which character.
pub fn decode_counts(s: &str) -> Result<Vec<u32>, String> {
    let bytes = s.as_bytes();
    let mut counts: Vec<u32> = Vec::with_capacity(bytes.len().min(1 << 16));
    let mut p = 0;
    while p < bytes.len() {
        let start = p;
        let mut x: i64 = 0;
        let mut k = 0;
        loop {
            let Some(&b) = bytes.get(p) else {
                return Err(format!(
                    "count {} starting at character {start} is cut off",
                    counts.len()
                ));
            };
            if !(48..48 + 64).contains(&b) {
                return Err(format!(
                    "character {p} ({:?}) is not a compressed-RLE character",
                    b as char
                ));
            }
            if k == MAX_CHARS_PER_COUNT {
                return Err(format!(
                    "count {} starting at character {start} is longer than {MAX_CHARS_PER_COUNT} characters",
                    counts.len()
                ));
            }
            let c = (b - 48) as i64;
            x |= (c & 0x1f) << (5 * k);
            p += 1;
            k += 1;
            if c & 0x20 == 0 {
                if c & 0x10 != 0 {
                    x |= -1i64 << (5 * k);
                }
                break;
            }
        }
        let m = counts.len();
        if m > 2 {
            x += counts[m - 2] as i64;
        }
        let count = u32::try_from(x).map_err(|_| {
            format!("count {m} starting at character {start} decodes to {x}, not a run length")
        })?;
        counts.push(count);
    }
    Ok(counts)
}

/// COCO's compressed string of `counts` (inverse of [`decode_counts`]).
pub fn encode_counts(counts: &[u32]) -> String {
    let mut s = String::new();
    for (i, &c) in counts.iter().enumerate() {
        let mut x = c as i64;
        if i > 2 {
            x -= counts[i - 2] as i64;
        }
        loop {
            let mut ch = x & 0x1f;
            x >>= 5;
            let more = if ch & 0x10 != 0 { x != -1 } else { x != 0 };
            if more {
                ch |= 0x20;
            }
            s.push((ch as u8 + 48) as char);
            if !more {
                break;
            }
        }
    }
    s
}

impl Rle {
    /// Checks the runs against an image of `width × height` (the depth image's size): the size
    /// must be that one and the runs must cover it exactly.
    pub fn check(&self, width: u32, height: u32) -> Result<(), String> {
        if (self.width, self.height) != (width, height) {
            return Err(format!(
                "size is [{}, {}] (height, width) but the depth image is {width}×{height}",
                self.height, self.width
            ));
        }
        let total: u64 = self.counts.iter().map(|&c| c as u64).sum();
        let pixels = width as u64 * height as u64;
        if total != pixels {
            return Err(format!(
                "counts sum to {total} but the image has {pixels} pixels"
            ));
        }
        Ok(())
    }

    /// The mask as a region cropped to its bounding box; [`Rle::check`] must have passed.
    pub fn to_region(&self) -> MaskRegion {
        let h = self.height as u64;
        let ones = || {
            let mut start = 0u64;
            self.counts.iter().enumerate().filter_map(move |(i, &c)| {
                let run = (start, start + c as u64);
                start += c as u64;
                (i % 2 == 1 && c > 0).then_some(run)
            })
        };
        let (mut u_min, mut u_max, mut v_min, mut v_max) = (u64::MAX, 0, u64::MAX, 0);
        for (s, e) in ones() {
            let (c0, c1) = (s / h, (e - 1) / h);
            u_min = u_min.min(c0);
            u_max = u_max.max(c1);
            let (r0, r1) = if c0 == c1 {
                (s % h, (e - 1) % h)
            } else {
                (0, h - 1)
            };
            v_min = v_min.min(r0);
            v_max = v_max.max(r1);
        }
        if u_min == u64::MAX {
            return MaskRegion::empty(0, 0, 0, 0);
        }
        let mut region = MaskRegion::empty(
            u_min as u32,
            v_min as u32,
            (u_max - u_min + 1) as u32,
            (v_max - v_min + 1) as u32,
        );
        for (s, e) in ones() {
            for p in s..e {
                region.set((p / h) as u32, (p % h) as u32);
            }
        }
        region
    }

    /// The runs of `mask` in an image of `width × height`.
    pub fn from_region(mask: &MaskRegion, width: u32, height: u32) -> Rle {
        let mut counts = Vec::new();
        let mut current = false;
        let mut run = 0u32;
        for u in 0..width {
            for v in 0..height {
                let inside = u >= mask.u0
                    && v >= mask.v0
                    && u < mask.u0 + mask.width
                    && v < mask.v0 + mask.height
                    && mask.get(u, v);
                if inside != current {
                    counts.push(run);
                    run = 0;
                    current = inside;
                }
                run += 1;
            }
        }
        counts.push(run);
        Rle {
            height,
            width,
            counts,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Strings written by pycocotools 2.0 (`mask.encode` of Fortran-order uint8 arrays and
    /// `frPyObjects` of uncompressed counts), so the codec is checked against the reference.
    #[test]
    fn matches_pycocotools() {
        assert_eq!(decode_counts("9").unwrap(), vec![9]); // 3×3 zeros
        assert_eq!(decode_counts("04").unwrap(), vec![0, 4]); // 2×2 ones
        assert_eq!(decode_counts("013000").unwrap(), vec![0, 1, 3, 1, 3, 1]); // eye(3)
        assert_eq!(encode_counts(&[3, 5, 1, 1, 2]), "351L1");
        // 6×5 (rows × columns), row-major:
        let rows = [
            [1, 0, 0, 0, 1],
            [1, 1, 1, 1, 1],
            [1, 0, 1, 0, 1],
            [0, 1, 1, 0, 0],
            [0, 0, 1, 1, 1],
            [0, 1, 1, 1, 1],
        ];
        let counts = decode_counts("034NM000040L14OM").unwrap();
        assert_eq!(encode_counts(&counts), "034NM000040L14OM");
        let rle = Rle {
            height: 6,
            width: 5,
            counts,
        };
        rle.check(5, 6).unwrap();
        let region = rle.to_region();
        for (v, row) in rows.iter().enumerate() {
            for (u, &x) in row.iter().enumerate() {
                assert_eq!(region.get(u as u32, v as u32), x == 1, "({u}, {v})");
            }
        }
        // 40×30: a 25×17 block at rows 5..30, columns 3..20, plus both corners.
        let s = "01l3h0cL0000000000000000000000000000000Z<XO";
        let rle = Rle {
            height: 40,
            width: 30,
            counts: decode_counts(s).unwrap(),
        };
        rle.check(30, 40).unwrap();
        let region = rle.to_region();
        assert_eq!(region.count(), 25 * 17 + 2);
        assert!(region.get(0, 0) && region.get(29, 39) && region.get(3, 5) && region.get(19, 29));
        assert!(!region.get(20, 29) && !region.get(3, 30) && !region.get(2, 5));
        assert_eq!(encode_counts(&Rle::from_region(&region, 30, 40).counts), s);
        // Large and negative deltas survive the round trip.
        let v = [5u32, 1000, 7, 3, 123_456, 0, 65_535, u32::MAX];
        assert_eq!(decode_counts(&encode_counts(&v)).unwrap(), v);
    }

    #[test]
    fn rejects_bad_strings() {
        assert!(decode_counts("0\u{7f}")
            .unwrap_err()
            .contains("character 1"));
        // 0x20 set in the last character: the number never ends.
        assert!(decode_counts("P").unwrap_err().contains("cut off"));
        // A negative first count.
        assert!(decode_counts("@").unwrap_err().contains("not a run length"));
        // Eight continuation characters.
        assert!(decode_counts("PPPPPPPP0")
            .unwrap_err()
            .contains("longer than"));
    }

    #[test]
    fn region_round_trip_and_bounds() {
        // 4 rows × 3 columns; ones at (u=0,v=3), (u=1,v=0..=3), (u=2,v=1).
        let rle = Rle {
            height: 4,
            width: 3,
            counts: vec![3, 5, 1, 1, 2],
        };
        rle.check(3, 4).unwrap();
        let r = rle.to_region();
        assert_eq!((r.u0, r.v0, r.width, r.height), (0, 0, 3, 4));
        let set: Vec<(u32, u32)> = r.pixels().collect();
        let mut want = vec![(0, 3), (1, 0), (1, 1), (1, 2), (1, 3), (2, 1)];
        want.sort_by_key(|&(u, v)| (v, u));
        let mut got = set.clone();
        got.sort_by_key(|&(u, v)| (v, u));
        assert_eq!(got, want);
        assert_eq!(Rle::from_region(&r, 3, 4), rle);
        // A one-pixel mask is cropped to one pixel.
        let one = Rle {
            height: 4,
            width: 3,
            counts: vec![6, 1, 5],
        };
        let r = one.to_region();
        assert_eq!((r.u0, r.v0, r.width, r.height, r.count()), (1, 2, 1, 1, 1));
        assert_eq!(
            Rle {
                height: 4,
                width: 3,
                counts: vec![12]
            }
            .to_region()
            .count(),
            0
        );
    }

    #[test]
    fn check_rejects_overflowing_counts_before_decoding() {
        let rle = Rle {
            height: 240,
            width: 320,
            counts: vec![u32::MAX, u32::MAX, u32::MAX],
        };
        let e = rle.check(320, 240).unwrap_err();
        assert!(e.contains("counts sum to 12884901885"), "{e}");
        let e = Rle {
            height: 100_000,
            width: 100_000,
            counts: vec![0, 10_000_000],
        }
        .check(320, 240)
        .unwrap_err();
        assert!(e.contains("size is [100000, 100000]"), "{e}");
    }
}
