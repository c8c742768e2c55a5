//! The synthetic detectors' masks (`certipose synth --detector`):
//! - [`Detector::Default`]: the visible mask dilated by 0, 1 or 2 pixels (p = 0.4, 0.4, 0.2:
//!   background and occluder pixels leak in) plus 0, 1 or 2 stray blobs (p = 0.5, 0.35, 0.15)
//!   of 2–5 pixels radius near the object — the segmentation errors that make back-projected
//!   clouds contain real outliers. An empty visible mask stays empty (the detector sees
//!   nothing);
//! - [`Detector::Perfect`]: the visible mask itself — the "sim" detector;
//! - [`Detector::Bleeding`]: masks that bleed into neighbours and miss chunks
//!   ([`super::bleeding`]).

use super::bleeding::bleeding_mask;
use crate::math::Rng;

/// Which segmentation model writes `mask_detected/`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Detector {
    /// Dilation by 0–2 px and 0–2 stray blobs.
    #[default]
    Default,
    /// The visible mask.
    Perfect,
    /// Dilation by 2–6 px, bleeding into touching instances, missed chunks.
    Bleeding,
    /// The same errors, milder ([`super::bleeding::MILD`]).
    Leaky,
}

impl Detector {
    /// The name used on the command line and in `synth_info.json`.
    pub fn name(&self) -> &'static str {
        match self {
            Detector::Default => "default",
            Detector::Perfect => "perfect",
            Detector::Bleeding => "bleeding",
            Detector::Leaky => "leaky",
        }
    }

    /// The numbers of a bleeding detector.
    pub fn bleeding(&self) -> Option<&'static super::bleeding::Bleeding> {
        match self {
            Detector::Bleeding => Some(&super::bleeding::STRONG),
            Detector::Leaky => Some(&super::bleeding::MILD),
            _ => None,
        }
    }
}

/// The detected mask of instance `g` given the rendered visible-instance labels.
pub fn detect(
    detector: Detector,
    labels: &[u16],
    g: u16,
    width: u32,
    height: u32,
    rng: &mut Rng,
) -> Vec<bool> {
    match detector {
        Detector::Default => {
            let visible: Vec<bool> = labels.iter().map(|&l| l == g).collect();
            detected_mask(&visible, width, height, rng)
        }
        Detector::Perfect => labels.iter().map(|&l| l == g).collect(),
        Detector::Bleeding | Detector::Leaky => {
            let profile = detector.bleeding().expect("a bleeding detector");
            bleeding_mask(labels, g, width, height, profile, rng)
        }
    }
}

fn disk(mask: &mut [bool], w: usize, h: usize, cu: i64, cv: i64, r: i64) {
    for dv in -r..=r {
        for du in -r..=r {
            if du * du + dv * dv > r * r {
                continue;
            }
            let (u, v) = (cu + du, cv + dv);
            if u >= 0 && v >= 0 && (u as usize) < w && (v as usize) < h {
                mask[v as usize * w + u as usize] = true;
            }
        }
    }
}

/// The detected mask for a visible mask.
pub fn detected_mask(visible: &[bool], width: u32, height: u32, rng: &mut Rng) -> Vec<bool> {
    let (w, h) = (width as usize, height as usize);
    // Dilation 0 / 1 / 2 px with probability 0.4 / 0.4 / 0.2; 0 / 1 / 2 blobs with 0.5 / 0.35 / 0.15.
    let (a, b) = (rng.f32(), rng.f32());
    let radius = if a < 0.4 {
        0
    } else if a < 0.8 {
        1
    } else {
        2
    };
    let blobs = if b < 0.5 {
        0
    } else if b < 0.85 {
        1
    } else {
        2
    };
    let mut out = visible.to_vec();
    let (mut u_lo, mut v_lo, mut u_hi, mut v_hi) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
    for v in 0..h {
        for u in 0..w {
            if visible[v * w + u] {
                disk(&mut out, w, h, u as i64, v as i64, radius);
                u_lo = u_lo.min(u as i64);
                v_lo = v_lo.min(v as i64);
                u_hi = u_hi.max(u as i64);
                v_hi = v_hi.max(v as i64);
            }
        }
    }
    if u_lo == i64::MAX {
        return out;
    }
    for _ in 0..blobs {
        let m = 20;
        let cu = u_lo - m + rng.below((u_hi - u_lo + 2 * m + 1) as usize) as i64;
        let cv = v_lo - m + rng.below((v_hi - v_lo + 2 * m + 1) as usize) as i64;
        let r = 2 + rng.below(4) as i64;
        disk(&mut out, w, h, cu, cv, r);
    }
    out
}
