//! A structured-light RGB-D sensor (`--sensor structured-light`), the "real" sensor of the
//! self-training experiment (docs/ARCHITECTURE.md §14). Per pixel with rendered depth z, in this order:
//! 1. random dropout with probability [`StructuredLight::dropout`] (2 %);
//! 2. at a depth discontinuity (a 4-neighbour with no depth or a jump > 15 mm), with
//!    probability [`StructuredLight::flying`] (15 %) a **flying pixel**: depth
//!    z_near + t·(z_far − z_near), t ~ U(0.15, 0.85), with z_near and z_far the nearest and
//!    farthest rendered depth of its 3×3 neighbourhood — a point floating between the object and
//!    what lies behind it; else with probability [`StructuredLight::edge_drop`] (75 %) missing;
//! 3. on the 1-pixel band where an object meets the background (an object pixel with a table or
//!    empty 4-neighbour) missing, even without a depth jump (where the object rests on the
//!    table), unless it became a flying pixel;
//! 4. Gaussian noise σ_z = a·z² ([`StructuredLight::depth_noise_a`], 6e-6 /mm: 1.5 mm at
//!    0.5 m, 6 mm at 1 m), then quantization to `depth_scale`.
//!
//! Four random numbers are drawn for every pixel, so the stream does not depend on content.

use super::depth_image::{at_discontinuity, depth_span, quantize, SensedDepth, EDGE_JUMP_MM};
use super::render::BACKGROUND;
use crate::math::Rng;

/// Parameters of the structured-light sensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StructuredLight {
    /// a in σ_z = a·z² (1/mm).
    pub depth_noise_a: f32,
    /// Probability of a random dropout per pixel.
    pub dropout: f32,
    /// Probability that a discontinuity pixel becomes a flying pixel.
    pub flying: f32,
    /// Probability that a discontinuity pixel that is not flying is missing.
    pub edge_drop: f32,
}

impl Default for StructuredLight {
    fn default() -> Self {
        StructuredLight {
            depth_noise_a: 6e-6,
            dropout: 0.02,
            flying: 0.15,
            edge_drop: 0.75,
        }
    }
}

/// The range of t in a flying pixel's z_near + t·(z_far − z_near).
pub const FLYING_T: (f32, f32) = (0.15, 0.85);

/// Whether (u, v) is an object pixel with a background 4-neighbour.
fn meets_background(labels: &[u16], w: usize, h: usize, u: usize, v: usize) -> bool {
    if labels[v * w + u] == BACKGROUND {
        return false;
    }
    (u > 0 && labels[v * w + u - 1] == BACKGROUND)
        || (u + 1 < w && labels[v * w + u + 1] == BACKGROUND)
        || (v > 0 && labels[(v - 1) * w + u] == BACKGROUND)
        || (v + 1 < h && labels[(v + 1) * w + u] == BACKGROUND)
}

/// Senses `depth_mm` (0 where nothing is hit) with the instance labels `labels`.
pub fn sense_structured_light(
    p: &StructuredLight,
    depth_mm: &[f32],
    labels: &[u16],
    width: u32,
    height: u32,
    depth_scale: f32,
    rng: &mut Rng,
) -> SensedDepth {
    let (w, h) = (width as usize, height as usize);
    let mut out = SensedDepth {
        values: vec![0u16; w * h],
        ..SensedDepth::default()
    };
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let z = depth_mm[i];
            let drop = rng.f32();
            let edge = rng.f32();
            let t = rng.range(FLYING_T.0, FLYING_T.1);
            let noise = rng.normal();
            if z <= 0.0 {
                continue;
            }
            if drop < p.dropout {
                out.missing += 1;
                continue;
            }
            let mut sensed = z;
            let mut flying = false;
            if at_discontinuity(depth_mm, w, h, u, v) {
                let (near, far) = depth_span(depth_mm, w, h, u, v);
                if edge < p.flying && far - near > EDGE_JUMP_MM {
                    sensed = near + t * (far - near);
                    flying = true;
                } else if edge < p.flying + p.edge_drop {
                    out.missing += 1;
                    continue;
                }
            }
            if !flying && meets_background(labels, w, h, u, v) {
                out.missing += 1;
                continue;
            }
            out.flying += flying as usize;
            let noisy = sensed + noise * p.depth_noise_a * sensed * sensed;
            out.values[i] = quantize(noisy, depth_scale);
        }
    }
    out
}
