//! The depth sensor models (`certipose synth --sensor`), all quantized to `depth_scale` units
//! with 0 for missing depth:
//! - [`Sensor::Default`]: Gaussian noise growing with depth (σ = 0.5 mm + 0.1 % of z), 1 %
//!   random dropouts, and dropouts at depth discontinuities (half the pixels whose 4-neighbour
//!   depth jumps by more than 15 mm);
//! - [`Sensor::Ideal`]: the rendered depth, quantized only — the "sim" sensor;
//! - [`Sensor::StructuredLight`]: σ_z = a·z², missing depth at edges, flying pixels and random
//!   dropouts (see [`super::structured_light`]);
//! - [`Sensor::Tof`]: noise growing with depth and the incidence angle, whole millimetres
//!   (see [`super::tof`]).

use super::depth_image::{at_discontinuity, quantize};
pub use super::depth_image::{SensedDepth, EDGE_JUMP_MM};
use super::structured_light::{sense_structured_light, StructuredLight};
use super::tof::{sense_tof, Tof};
use crate::math::Rng;
use crate::scene::Camera;

/// Which depth sensor turns rendered depth into the depth PNGs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Sensor {
    /// σ = 0.5 mm + 0.001·z, 1 % dropouts, half of the discontinuity pixels dropped.
    #[default]
    Default,
    /// Exact depth, quantized to `depth_scale` only, no dropouts.
    Ideal,
    /// A structured-light RGB-D camera.
    StructuredLight(StructuredLight),
    /// A time-of-flight-like camera: σ grows with depth and the incidence angle.
    Tof(Tof),
}

impl Sensor {
    /// The name used on the command line and in `synth_info.json`.
    pub fn name(&self) -> &'static str {
        match self {
            Sensor::Default => "default",
            Sensor::Ideal => "ideal",
            Sensor::StructuredLight(_) => "structured-light",
            Sensor::Tof(_) => "tof",
        }
    }
}

/// Senses rendered depth `depth_mm` (0 where nothing is hit) with instance labels `labels`
/// (the rendered visible instance per pixel, [`super::render::BACKGROUND`] for the table).
pub fn sense(
    sensor: &Sensor,
    depth_mm: &[f32],
    labels: &[u16],
    camera: &Camera,
    depth_scale: f32,
    rng: &mut Rng,
) -> SensedDepth {
    let (width, height) = (camera.width, camera.height);
    let values = match sensor {
        Sensor::Default => sense_depth(depth_mm, width, height, depth_scale, rng),
        Sensor::Ideal => depth_mm
            .iter()
            .map(|&z| if z > 0.0 { quantize(z, depth_scale) } else { 0 })
            .collect(),
        Sensor::StructuredLight(p) => {
            return sense_structured_light(p, depth_mm, labels, width, height, depth_scale, rng)
        }
        Sensor::Tof(p) => return sense_tof(p, depth_mm, camera, depth_scale, rng),
    };
    let missing = depth_mm
        .iter()
        .zip(&values)
        .filter(|(z, d)| **z > 0.0 && **d == 0)
        .count();
    SensedDepth {
        values,
        missing,
        flying: 0,
    }
}

/// The default sensor: noisy, quantized depth values (0 = missing).
pub fn sense_depth(
    depth_mm: &[f32],
    width: u32,
    height: u32,
    depth_scale: f32,
    rng: &mut Rng,
) -> Vec<u16> {
    let (w, h) = (width as usize, height as usize);
    let mut out = vec![0u16; w * h];
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let z = depth_mm[i];
            // Draw every random number for every pixel so the stream does not depend on content.
            let drop = rng.f32();
            let edge_drop = rng.f32();
            let noise = rng.normal();
            if z <= 0.0 || drop < 0.01 {
                continue;
            }
            if at_discontinuity(depth_mm, w, h, u, v) && edge_drop < 0.5 {
                continue;
            }
            let noisy = z + noise * (0.5 + 0.001 * z);
            out[i] = quantize(noisy, depth_scale);
        }
    }
    out
}
