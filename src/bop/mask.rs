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
    let img = decode_png(path, bytes)?;
    let gray = img.into_luma16();
    let full: Vec<bool> = gray.as_raw().iter().map(|&x| x > 0).collect();
    Ok(MaskRegion::from_full(&full, width, height))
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
