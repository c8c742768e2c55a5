//! The depth noise of a run: where the depth certificate's noise is `auto` (no
//! `depth_noise_a|b|c` in the config), σ_z(z) is estimated from a sample of the run's own
//! depth images ([`crate::scene::depth_noise`]: residuals of local surface fits on smooth
//! patches, binned by depth, fitted robustly), once per dataset. When the images allow no
//! estimate, the tolerance falls back to ε·D alone (no noise term: the tightest, so the fewest
//! poses certified) and the report says why.

use std::collections::HashSet;
use std::path::Path;

use serde::Serialize;

use crate::bop::{MaskSource, SceneReader};
use crate::error::Result;
use crate::scene::depth_noise::{estimate_noise, NoiseEstimate, NoiseModel, NoiseOptions};
use crate::scene::{Camera, DepthMap};

/// Images read for the estimate at most, spread evenly over the run's images.
pub const NOISE_IMAGES: usize = 8;

/// Where the noise model in force comes from (`summary.json`'s `depth_noise`).
#[derive(Clone, Debug, Serialize)]
pub struct NoiseReport {
    /// `"auto"` (estimated) or `"fallback"` (no estimate possible: no noise term). Objects
    /// whose noise is set in `--config` use their own terms whatever this says.
    pub source: String,
    /// The model used where the noise is `auto`.
    pub model: NoiseModel,
    /// Depth images the estimate read.
    pub images: usize,
    /// What the estimate rests on (bins, patches), when there is one.
    pub estimate: Option<NoiseEstimate>,
    /// Why there is no estimate (fallback only).
    pub reason: Option<String>,
}

impl NoiseReport {
    /// One line for the terminal.
    pub fn describe(&self) -> String {
        let m = &self.model;
        let at = |z: f32| format!("{:.2} mm at {:.0} mm", m.sigma(z), z);
        match (&self.estimate, &self.reason) {
            (Some(e), _) => format!(
                "depth noise ({}, from {} images, {} patches over {:.0}–{:.0} mm): σ_z(z) = {:.3} + {:.3e}·z + {:.3e}·z² mm ({}, {})",
                self.source,
                self.images,
                e.patches,
                e.z_range.0,
                e.z_range.1,
                m.c,
                m.b,
                m.a,
                at(e.z_range.0),
                at(e.z_range.1)
            ),
            (None, Some(r)) => format!(
                "depth noise: no estimate from {} images ({r}); the depth tolerance is ε·D alone — set depth_noise_a|b|c in --config",
                self.images
            ),
            (None, None) => format!("depth noise ({}): σ_z(z) = {:.3} + {:.3e}·z + {:.3e}·z² mm", self.source, m.c, m.b, m.a),
        }
    }
}

/// Up to `count` items of `n`, evenly spread, first and last included, in order.
pub fn spread(n: usize, count: usize) -> Vec<usize> {
    match (n, count) {
        (0, _) | (_, 0) => Vec::new(),
        (n, c) if c >= n => (0..n).collect(),
        (n, 1) => vec![n / 2],
        (n, c) => (0..c).map(|i| i * (n - 1) / (c - 1)).collect(),
    }
}

/// Estimates the noise from up to [`NOISE_IMAGES`] of `images` (`(scene_id, im_id)`, in run
/// order) of `dataset/split`. Unreadable files are errors, as in the run itself.
pub fn estimate_run_noise(
    dataset: &Path,
    split: &str,
    masks: &MaskSource,
    images: &[(u32, u32)],
) -> Result<NoiseReport> {
    let mut maps: Vec<(DepthMap, Camera)> = Vec::new();
    let mut unit = 0.0f32;
    let mut reader = SceneReader::new(dataset, split, masks);
    for i in spread(images.len(), NOISE_IMAGES) {
        let (scene_id, im_id) = images[i];
        let image = reader.image(scene_id, im_id, &HashSet::new())?;
        unit = unit.max(image.depth_scale);
        maps.push((image.depth_mm(), image.camera));
    }
    let refs: Vec<(&DepthMap, &Camera)> = maps.iter().map(|(d, c)| (d, c)).collect();
    Ok(report(&refs, unit, maps.len()))
}

/// The report of an estimate over `depths` (depth unit `unit` mm), or of its fallback.
pub fn report(depths: &[(&DepthMap, &Camera)], unit: f32, images: usize) -> NoiseReport {
    match estimate_noise(depths, unit, &NoiseOptions::default()) {
        Ok(e) => NoiseReport {
            source: "auto".into(),
            model: e.model,
            images,
            estimate: Some(e),
            reason: None,
        },
        Err(reason) => NoiseReport {
            source: "fallback".into(),
            model: NoiseModel::ZERO,
            images,
            estimate: None,
            reason: Some(reason),
        },
    }
}

/// The depth unit of depth given in mm as floats (Python's arrays): the smallest gap between
/// distinct positive values of a sample of the image (1 for whole millimetres), to the
/// micrometre; where the values are not quantised at all the gap is tiny, and so is the
/// quantisation floor.
pub fn infer_depth_unit(depth: &DepthMap) -> f32 {
    let mut v: Vec<f32> = depth
        .mm
        .iter()
        .step_by((depth.mm.len() / 100_000).max(1))
        .copied()
        .filter(|z| z.is_finite() && *z > 0.0)
        .collect();
    v.sort_by(f32::total_cmp);
    v.dedup();
    let gap = v
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f32::INFINITY, f32::min);
    // Depth stored as integers times a unit and converted to f32 mm carries rounding of about
    // 1e-4 mm in the gaps: to the micrometre, 0.1 mm reads as 0.1.
    match gap {
        g if !g.is_finite() => 1.0,
        g if g >= 1e-3 => (g * 1000.0).round() / 1000.0,
        g => g,
    }
}

/// Sets the `auto` noise of `certificate` from the distinct depth images among `views` (up to
/// [`NOISE_IMAGES`]), where some object's depth certificate needs it; `None` when none does.
pub fn resolve_auto_noise(
    certificate: &mut [crate::certificate::CertificateParams],
    views: &[(&std::sync::Arc<DepthMap>, Camera)],
) -> Option<NoiseReport> {
    if !certificate.iter().any(|c| c.noise_is_auto()) || views.is_empty() {
        return None;
    }
    let mut distinct: Vec<(&DepthMap, Camera)> = Vec::new();
    for (d, c) in views {
        if !distinct.iter().any(|(e, _)| std::ptr::eq(*e, d.as_ref())) {
            distinct.push((d.as_ref(), *c));
        }
    }
    let picked: Vec<(&DepthMap, &Camera)> = spread(distinct.len(), NOISE_IMAGES)
        .into_iter()
        .map(|i| (distinct[i].0, &distinct[i].1))
        .collect();
    let unit = infer_depth_unit(picked[0].0);
    let r = report(&picked, unit, picked.len());
    for c in certificate.iter_mut() {
        c.estimated_noise = r.model;
    }
    Some(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_takes_first_and_last_in_order() {
        assert_eq!(spread(0, 8), Vec::<usize>::new());
        assert_eq!(spread(5, 8), vec![0, 1, 2, 3, 4]);
        assert_eq!(spread(10, 1), vec![5]);
        assert_eq!(spread(100, 3), vec![0, 49, 99]);
        let s = spread(192, 8);
        assert_eq!((s[0], s[7], s.len()), (0, 191, 8));
        assert!(s.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn the_depth_unit_is_the_smallest_gap_to_the_micrometre() {
        let map = |mm: Vec<f32>| DepthMap {
            width: mm.len() as u32,
            height: 1,
            mm,
        };
        let tenths: Vec<f32> = (4000..4100u16).map(|v| v as f32 * 0.1).collect();
        assert_eq!(infer_depth_unit(&map(tenths)), 0.1);
        assert_eq!(infer_depth_unit(&map(vec![0.0, 700.0, 703.0, 701.0])), 1.0);
        assert_eq!(infer_depth_unit(&map(vec![0.0, 0.0])), 1.0);
        let raw = infer_depth_unit(&map(vec![500.0, 500.0001]));
        assert!(raw > 0.0 && raw < 1e-3, "{raw}");
    }
}
