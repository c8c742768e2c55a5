//! The depth sensor model: Gaussian noise growing with depth (σ = 0.5 mm + 0.1 % of z), 1 %
//! random dropouts, and dropouts at depth discontinuities (half the pixels whose 4-neighbour
//! depth jumps by more than 15 mm), quantized to `depth_scale` units.

use crate::math::Rng;

/// Noisy, quantized depth values (0 = missing).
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
            let jump = [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)]
                .iter()
                .any(|(du, dv)| {
                    let (uu, vv) = (u as i64 + du, v as i64 + dv);
                    if uu < 0 || vv < 0 || uu >= w as i64 || vv >= h as i64 {
                        return false;
                    }
                    let zn = depth_mm[vv as usize * w + uu as usize];
                    zn <= 0.0 || (zn - z).abs() > 15.0
                });
            if jump && edge_drop < 0.5 {
                continue;
            }
            let noisy = z + noise * (0.5 + 0.001 * z);
            out[i] = (noisy / depth_scale).round().clamp(1.0, u16::MAX as f32) as u16;
        }
    }
    out
}
