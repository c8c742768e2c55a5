//! Mask PNGs (`mask/`, `mask_visib/`, detector folders): any grayscale PNG, nonzero = in the
//! mask. A mask must have the depth image's size; it is stored cropped to its bounding box.

use std::io::Cursor;
use std::path::Path;

use image::{GrayImage, ImageFormat};

use super::depth::{decode_png, png_size};
use crate::error::{Error, Result};
use crate::scene::MaskRegion;

/// Reads a mask that must be `width × height` (the depth image's size).
pub fn read_mask(path: &Path, width: u32, height: u32) -> Result<MaskRegion> {
    parse_mask(path, &crate::io::read(path)?, width, height)
}

/// Parses mask PNG file content `bytes` (as [`read_mask`]); its header's size is checked
/// before anything is decoded. `path` names the file in errors.
pub fn parse_mask(path: &Path, bytes: &[u8], width: u32, height: u32) -> Result<MaskRegion> {
    let size = png_size(path, bytes)?;
    if size != (width, height) {
        return Err(Error::parse(
            path,
            "size",
            format!(
                "mask is {}×{} but the depth image is {width}×{height}",
                size.0, size.1
            ),
        ));
    }
    // An 8-bit grayscale mask (BOP's, and `certipose synth`'s) is cropped from its rows as
    // decoded; any other PNG through 16-bit gray (nonzero there iff nonzero here).
    match decode_png(path, bytes)? {
        image::DynamicImage::ImageLuma8(gray) => {
            Ok(MaskRegion::from_full_bytes(gray.as_raw(), width, height))
        }
        img => {
            let gray = img.into_luma16();
            let full: Vec<bool> = gray.as_raw().iter().map(|&x| x > 0).collect();
            Ok(MaskRegion::from_full(&full, width, height))
        }
    }
}

/// Writes a full-image boolean mask as an 8-bit PNG (0 / 255) atomically.
pub fn write_mask(path: &Path, width: u32, height: u32, mask: &[bool]) -> Result<()> {
    let img = GrayImage::from_raw(
        width,
        height,
        mask.iter().map(|&m| if m { 255 } else { 0 }).collect(),
    )
    .expect("buffer matches size");
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, ImageFormat::Png)
        .expect("PNG encoding to memory cannot fail");
    crate::io::write_atomic(path, &out.into_inner())
}

#[cfg(test)]
mod tests {
    use image::{DynamicImage, ImageBuffer, Luma};

    use super::*;
    use crate::math::Rng;

    fn png(img: DynamicImage) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        img.write_to(&mut out, ImageFormat::Png).expect("encode");
        out.into_inner()
    }

    /// The 8-bit path crops the decoded rows; it must give the region the general path (16-bit
    /// gray, nonzero) gives, on blobs, scattered pixels, values 1 and 255, edges and nothing.
    #[test]
    fn an_eight_bit_mask_gives_the_region_of_its_sixteen_bit_copy() {
        let (w, h) = (67u32, 41u32);
        let mut rng = Rng::new(7);
        let mut cases: Vec<Vec<u8>> = vec![vec![0; (w * h) as usize]];
        for k in 0..12 {
            let mut m = vec![0u8; (w * h) as usize];
            let (cu, cv, r) = (
                rng.range(0.0, w as f32),
                rng.range(0.0, h as f32),
                rng.range(1.0, 20.0),
            );
            for v in 0..h {
                for u in 0..w {
                    let inside = (u as f32 - cu).hypot(v as f32 - cv) < r;
                    let speck = rng.f32() < 0.02;
                    if inside || speck {
                        m[(v * w + u) as usize] =
                            if k % 2 == 0 { 255 } else { 1 + (u % 254) as u8 };
                    }
                }
            }
            cases.push(m);
        }
        // The corners and the last pixel alone.
        let mut corners = vec![0u8; (w * h) as usize];
        corners[0] = 9;
        corners[(w * h - 1) as usize] = 9;
        cases.push(corners);
        for (i, m) in cases.into_iter().enumerate() {
            let gray8 = ImageBuffer::<Luma<u8>, _>::from_raw(w, h, m.clone()).expect("size");
            let gray16 = ImageBuffer::<Luma<u16>, _>::from_raw(
                w,
                h,
                m.iter().map(|&x| u16::from(x) * 257).collect(),
            )
            .expect("size");
            let path = Path::new("mask.png");
            let a = parse_mask(path, &png(DynamicImage::ImageLuma8(gray8)), w, h).expect("8-bit");
            let b =
                parse_mask(path, &png(DynamicImage::ImageLuma16(gray16)), w, h).expect("16-bit");
            let full: Vec<bool> = m.iter().map(|&x| x > 0).collect();
            assert_eq!(a, b, "case {i}");
            assert_eq!(a, MaskRegion::from_full(&full, w, h), "case {i}");
            assert_eq!(
                a.count() as usize,
                full.iter().filter(|&&x| x).count(),
                "case {i}"
            );
        }
    }
}
