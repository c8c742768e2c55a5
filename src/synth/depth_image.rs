//! What every sensor model of [`super::sensor`] shares: the sensed image, the depth
//! discontinuities, the neighbourhood depth span and the quantization to PNG units. The models
//! (`sensor.rs` for the default and ideal sensors, `structured_light.rs`, `tof.rs`) import
//! this module and `sensor.rs` dispatches to them, so the imports point one way.

/// Jumps in rendered depth larger than this (mm) are depth discontinuities.
pub const EDGE_JUMP_MM: f32 = 15.0;

/// What a sensor made of one image.
#[derive(Clone, Debug, Default)]
pub struct SensedDepth {
    /// Quantized depth, row-major (0 = missing).
    pub values: Vec<u16>,
    /// Pixels with rendered depth but no measured depth.
    pub missing: usize,
    /// Pixels whose depth was replaced by one between two surfaces (structured light only).
    pub flying: usize,
}

/// Whether pixel (u, v) has a 4-neighbour with no depth or a depth jump > [`EDGE_JUMP_MM`].
pub(crate) fn at_discontinuity(depth_mm: &[f32], w: usize, h: usize, u: usize, v: usize) -> bool {
    let z = depth_mm[v * w + u];
    [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)]
        .iter()
        .any(|(du, dv)| {
            let (uu, vv) = (u as i64 + du, v as i64 + dv);
            if uu < 0 || vv < 0 || uu >= w as i64 || vv >= h as i64 {
                return false;
            }
            let zn = depth_mm[vv as usize * w + uu as usize];
            zn <= 0.0 || (zn - z).abs() > EDGE_JUMP_MM
        })
}

/// A depth in mm as a PNG value (≥ 1, so a measured depth is never read as missing).
pub(crate) fn quantize(z_mm: f32, depth_scale: f32) -> u16 {
    (z_mm / depth_scale).round().clamp(1.0, u16::MAX as f32) as u16
}

/// Nearest and farthest rendered depth (> 0) of the 3×3 neighbourhood of (u, v).
pub(crate) fn depth_span(depth_mm: &[f32], w: usize, h: usize, u: usize, v: usize) -> (f32, f32) {
    let (mut near, mut far) = (f32::INFINITY, 0.0f32);
    for vv in v.saturating_sub(1)..=(v + 1).min(h - 1) {
        for uu in u.saturating_sub(1)..=(u + 1).min(w - 1) {
            let z = depth_mm[vv * w + uu];
            if z > 0.0 {
                near = near.min(z);
                far = far.max(z);
            }
        }
    }
    (near, far)
}
