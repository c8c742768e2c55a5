//! Depth PNGs: single-channel 16-bit (BOP); value × `depth_scale` = mm, 0 = missing. Anything
//! else (8-bit, colour, undecodable, larger than [`MAX_IMAGE_PIXELS`]) is rejected with the
//! file and the reason.

use std::io::Cursor;
use std::path::Path;

use image::{ColorType, ImageBuffer, ImageFormat, Luma};

use crate::error::{Error, Result};

/// A decoded depth image, row-major raw values.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub values: Vec<u16>,
}

impl DepthImage {
    /// Depth at (u, v) in mm (0 = missing; (u, v) must be inside the image).
    #[inline]
    pub fn mm(&self, u: u32, v: u32, depth_scale: f32) -> f32 {
        self.values[(v * self.width + u) as usize] as f32 * depth_scale
    }

    /// The whole image in millimetres (stored value × `depth_scale`; 0 = missing): the one
    /// conversion of stored depth to mm.
    pub fn to_mm(&self, depth_scale: f32) -> crate::scene::DepthMap {
        crate::scene::DepthMap {
            width: self.width,
            height: self.height,
            mm: self
                .values
                .iter()
                .map(|&v| v as f32 * depth_scale)
                .collect(),
        }
    }
}

/// The most pixels a depth or mask PNG may have: 2²⁵ (e.g. 8192 × 4096, 64 MiB as uint16
/// depth), some 16 times a 1920 × 1080 BOP image. Larger headers are rejected unread.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 25;

fn undecodable(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::parse(path, "png", format!("cannot decode image: {e}"))
}

/// Width and height from a PNG's header, read without decoding anything else.
pub(crate) fn png_size(path: &Path, bytes: &[u8]) -> Result<(u32, u32)> {
    let mut decoder = png::Decoder::new(Cursor::new(bytes));
    let info = decoder
        .read_header_info()
        .map_err(|e| undecodable(path, e))?;
    Ok((info.width, info.height))
}

/// Decodes PNG file content `bytes` once its header's size is within [`MAX_IMAGE_PIXELS`];
/// `path` names the file in errors.
pub(crate) fn decode_png(path: &Path, bytes: &[u8]) -> Result<image::DynamicImage> {
    let (width, height) = png_size(path, bytes)?;
    if u64::from(width) * u64::from(height) > MAX_IMAGE_PIXELS {
        return Err(Error::parse(
            path,
            "size",
            format!(
                "{width}×{height} is more than the {MAX_IMAGE_PIXELS} pixels an image may have"
            ),
        ));
    }
    image::load_from_memory_with_format(bytes, ImageFormat::Png).map_err(|e| undecodable(path, e))
}

/// Reads a uint16 depth PNG.
pub fn read_depth(path: &Path) -> Result<DepthImage> {
    parse_depth(path, &crate::io::read(path)?)
}

/// Parses depth PNG file content `bytes` (as [`read_depth`]); `path` names the file in errors.
pub fn parse_depth(path: &Path, bytes: &[u8]) -> Result<DepthImage> {
    let img = decode_png(path, bytes)?;
    if img.color() != ColorType::L16 {
        return Err(Error::parse(
            path,
            "bit depth",
            format!(
                "depth must be a 16-bit single-channel PNG, found {:?} ({} bits per pixel)",
                img.color(),
                img.color().bits_per_pixel()
            ),
        ));
    }
    let (width, height) = (img.width(), img.height());
    Ok(DepthImage {
        width,
        height,
        values: img.into_luma16().into_raw(),
    })
}

/// Encodes a 16-bit grayscale PNG.
pub(crate) fn encode_png16(width: u32, height: u32, values: Vec<u16>) -> Vec<u8> {
    let img: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_raw(width, height, values).expect("buffer matches size");
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, ImageFormat::Png)
        .expect("PNG encoding to memory cannot fail");
    out.into_inner()
}

/// Writes a depth PNG atomically.
pub fn write_depth(path: &Path, depth: &DepthImage) -> Result<()> {
    let bytes = encode_png16(depth.width, depth.height, depth.values.clone());
    crate::io::write_atomic(path, &bytes)
}
