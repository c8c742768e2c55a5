//! A segmentation model whose masks bleed and miss chunks (`--detector bleeding`), the "real"
//! detector of the self-training experiment (docs/ARCHITECTURE.md §14). For the visible mask M of instance g:
//! 1. **dilation** by a disk of radius r, r uniform in {2, …, 6} px: background and occluder
//!    pixels leak in;
//! 2. **bleeding into neighbours**: every other instance whose visible pixels touch M
//!    (4-adjacent) is, with probability 0.7, bled into by k more pixels, k uniform in
//!    {3, …, 8}: its pixels within r + k of M join the mask;
//! 3. **missed chunks**: a target fraction f ~ U(0.05, 0.25) of |M| is erased — nothing
//!    (probability 0.15), one disk (0.30), two disks (0.25, f split between them), each centred
//!    on a random pixel of M with area f·|M|/n (less is erased where a disk overhangs the mask),
//!    or a straight band at a uniform angle covering exactly f of M's pixels (0.30). The erasure
//!    also removes the dilated and bled pixels it covers.
//!
//! On the bundled models the mean wrong-pixel fraction |M_det Δ M| / |M| over the instances
//! with predictions is about 0.75–0.85 at the default image size (320×240, f = 300 px) and
//! about 0.45 at 640×480 (f = 600 px) — the dilation is in pixels, so it weighs more on small
//! masks — against about 0.1 for the default detector. That is past the default certificate
//! thresholds (p = 0.9, τ2D = 0.9): at 320×240 almost no estimate is certified. An empty
//! visible mask stays empty.

use super::render::BACKGROUND;
use crate::math::Rng;

/// The numbers of one bleeding detector (steps 1–3 of the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bleeding {
    /// Probability that a touching instance is bled into.
    pub neighbour_bleed: f32,
    /// Range (inclusive) of the dilation radius, px.
    pub dilation_px: (u32, u32),
    /// Range (inclusive) of the extra bleed into a touching instance, px.
    pub neighbour_extra_px: (u32, u32),
    /// Range of the erased fraction of the visible mask.
    pub erased_fraction: (f32, f32),
}

/// `--detector bleeding`: the numbers of the module docs.
pub const STRONG: Bleeding = Bleeding {
    neighbour_bleed: 0.7,
    dilation_px: (2, 6),
    neighbour_extra_px: (3, 8),
    erased_fraction: (0.05, 0.25),
};

/// `--detector leaky`: the same three errors, milder — dilation 1–2 px, a touching instance
/// bled into with probability 0.5 by 1–3 more px, 3–12% of the mask erased. At 320×240 most
/// masks stay within the default certificates' reach, so a self-training set made with it
/// still has certifiable estimates.
pub const MILD: Bleeding = Bleeding {
    neighbour_bleed: 0.5,
    dilation_px: (1, 2),
    neighbour_extra_px: (1, 3),
    erased_fraction: (0.03, 0.12),
};

fn uniform_int(rng: &mut Rng, (lo, hi): (u32, u32)) -> i64 {
    (lo + rng.below((hi - lo + 1) as usize) as u32) as i64
}

/// The bleeding detector's mask of instance `g` given the rendered visible-instance labels.
pub fn bleeding_mask(
    labels: &[u16],
    g: u16,
    width: u32,
    height: u32,
    profile: &Bleeding,
    rng: &mut Rng,
) -> Vec<bool> {
    let (w, h) = (width as usize, height as usize);
    let visible: Vec<bool> = labels.iter().map(|&l| l == g).collect();
    let pixels: Vec<usize> = (0..w * h).filter(|&i| visible[i]).collect();
    if pixels.is_empty() {
        return visible;
    }
    let r = uniform_int(rng, profile.dilation_px);
    // Boundary pixels of M (a 4-neighbour outside M, or the image border) and the instances
    // that touch M.
    let mut boundary = Vec::new();
    let mut touching = std::collections::BTreeSet::new();
    for &i in &pixels {
        let (u, v) = (i % w, i / w);
        let mut on_boundary = u == 0 || v == 0 || u + 1 == w || v + 1 == h;
        for (uu, vv) in [
            (u.wrapping_sub(1), v),
            (u + 1, v),
            (u, v.wrapping_sub(1)),
            (u, v + 1),
        ] {
            if uu >= w || vv >= h {
                continue;
            }
            let l = labels[vv * w + uu];
            if l != g {
                on_boundary = true;
                if l != BACKGROUND {
                    touching.insert(l);
                }
            }
        }
        if on_boundary {
            boundary.push((u as i64, v as i64));
        }
    }
    let bleed: Vec<(u16, i64)> = touching
        .into_iter()
        .filter_map(|l| {
            let extra = uniform_int(rng, profile.neighbour_extra_px);
            (rng.f32() < profile.neighbour_bleed).then_some((l, r + extra))
        })
        .collect();
    let reach = bleed.iter().map(|b| b.1).fold(r, i64::max);
    // Squared distance to M (up to `reach`), by stamping disks on the boundary.
    let mut dist2 = vec![i64::MAX; w * h];
    for &(cu, cv) in &boundary {
        for dv in -reach..=reach {
            for du in -reach..=reach {
                let d2 = du * du + dv * dv;
                let (u, v) = (cu + du, cv + dv);
                if d2 > reach * reach || u < 0 || v < 0 || u >= w as i64 || v >= h as i64 {
                    continue;
                }
                let j = v as usize * w + u as usize;
                dist2[j] = dist2[j].min(d2);
            }
        }
    }
    let mut out: Vec<bool> = (0..w * h)
        .map(|i| {
            visible[i]
                || dist2[i] <= r * r
                || bleed
                    .iter()
                    .any(|&(l, rl)| labels[i] == l && dist2[i] <= rl * rl)
        })
        .collect();
    erase_chunks(&mut out, &pixels, w, profile.erased_fraction, rng);
    out
}

/// Step 3 of the module docs on `mask`, with `pixels` the visible mask's pixel indices.
fn erase_chunks(mask: &mut [bool], pixels: &[usize], w: usize, erased: (f32, f32), rng: &mut Rng) {
    let mode = rng.f32();
    let f = rng.range(erased.0, erased.1);
    let area = pixels.len() as f32;
    let disks = if mode < 0.15 {
        return;
    } else if mode < 0.45 {
        1
    } else if mode < 0.70 {
        2
    } else {
        0
    };
    if disks > 0 {
        let radius = (f * area / disks as f32 / std::f32::consts::PI).sqrt();
        for _ in 0..disks {
            let c = pixels[rng.below(pixels.len())];
            let (cu, cv) = ((c % w) as f32, (c / w) as f32);
            for (i, m) in mask.iter_mut().enumerate() {
                let (du, dv) = ((i % w) as f32 - cu, (i / w) as f32 - cv);
                if du * du + dv * dv <= radius * radius {
                    *m = false;
                }
            }
        }
        return;
    }
    let theta = rng.range(0.0, std::f32::consts::PI);
    let (c, s) = (theta.cos(), theta.sin());
    let along = |i: usize| (i % w) as f32 * c + (i / w) as f32 * s;
    let mut proj: Vec<f32> = pixels.iter().map(|&i| along(i)).collect();
    proj.sort_by(f32::total_cmp);
    let n = proj.len();
    let q0 = rng.range(0.0, 1.0 - f);
    let lo = proj[((q0 * n as f32) as usize).min(n - 1)];
    let hi = proj[(((q0 + f) * n as f32) as usize).min(n - 1)];
    for (i, m) in mask.iter_mut().enumerate() {
        let a = along(i);
        if a >= lo && a <= hi {
            *m = false;
        }
    }
}
