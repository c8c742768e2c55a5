//! `estimate_depth_noise`: the depth sensor's noise σ_z(z) from depth images alone, as
//! `certipose correct` estimates it for the depth certificate's `auto` noise
//! (`certipose::scene::depth_noise`).

use certipose::pipeline::noise::{infer_depth_unit, report};
use certipose::scene::{Camera, DepthMap};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::{self, floats, floats_allow_nonfinite};
use crate::errors::value_error;

/// Estimates σ_z(z) = c + b·z + a·z² (mm) from `depth` (a list of (H, W) float arrays, mm,
/// 0 = missing) with intrinsics `K` ((3, 3) or (B, 3, 3)); `depth_unit` is the quantisation
/// step in mm (None: inferred from the values). Returns `{"c", "b", "a", "source", "reason",
/// "images", "patches", "z_range", "bins"}`; `source` is "auto", or "fallback" (with a
/// `reason`) when the images allow no estimate. An image given more than once (as
/// `Observations.depth` holds one per observation, so an image with several objects is there
/// several times) counts once: equal depth with equal intrinsics is one image, and `images`
/// is the count of distinct ones.
#[pyfunction]
#[pyo3(signature = (depth, K, depth_unit = None))]
#[allow(non_snake_case)]
pub fn estimate_depth_noise<'py>(
    py: Python<'py>,
    depth: &Bound<'py, PyAny>,
    K: &Bound<'py, PyAny>,
    depth_unit: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let list = convert::items(depth, "depth", "a list of (H, W) float arrays (mm)")?;
    if list.is_empty() {
        return Err(value_error("depth: no depth images (empty list)"));
    }
    let mut maps = Vec::with_capacity(list.len());
    for (i, d) in list.iter().enumerate() {
        let f = format!("depth[{i}]");
        let (shape, mm) = floats_allow_nonfinite(d, &f)?;
        let [h, w] = shape[..] else {
            return Err(value_error(format!(
                "{f}: expected a (H, W) array, got {} dimension(s)",
                shape.len()
            )));
        };
        if mm.iter().any(|z| !z.is_finite() || *z < 0.0) {
            return Err(value_error(format!(
                "{f}: depth must be finite and ≥ 0 mm (0 = missing)"
            )));
        }
        maps.push(DepthMap {
            width: w as u32,
            height: h as u32,
            mm,
        });
    }
    let (shape, k) = floats(K, "K")?;
    let ks: Vec<&[f32]> = match shape[..] {
        [3, 3] => vec![&k[..]; maps.len()],
        [n, 3, 3] if n == maps.len() => k.chunks_exact(9).collect(),
        _ => {
            return Err(value_error(format!(
                "K: expected a (3, 3) or ({}, 3, 3) array, got shape {shape:?}",
                maps.len()
            )))
        }
    };
    let (maps, ks) = distinct(maps, ks);
    let cameras: Vec<Camera> = maps
        .iter()
        .zip(&ks)
        .map(|(m, k)| {
            let k: [f32; 9] = (*k).try_into().expect("9 values");
            // The pinhole form only: a crop of an image keeps its camera's principal point.
            Camera::check_k(&k, None).map_err(|e| value_error(format!("K: {e}")))?;
            Ok(Camera::from_k(k, m.width, m.height))
        })
        .collect::<PyResult<_>>()?;
    let unit = match depth_unit {
        Some(u) if u.is_finite() && u > 0.0 => u as f32,
        Some(u) => {
            return Err(value_error(format!(
                "depth_unit: {u} is out of range (must be > 0, mm)"
            )))
        }
        None => infer_depth_unit(&maps[0]),
    };
    let r = py.detach(|| {
        let pairs: Vec<(&DepthMap, &Camera)> = maps.iter().zip(&cameras).collect();
        report(&pairs, unit, pairs.len())
    });
    let d = PyDict::new(py);
    d.set_item("c", r.model.c)?;
    d.set_item("b", r.model.b)?;
    d.set_item("a", r.model.a)?;
    d.set_item("source", &r.source)?;
    d.set_item("reason", r.reason.as_deref())?;
    d.set_item("images", r.images)?;
    d.set_item("depth_unit", unit)?;
    if let Some(e) = &r.estimate {
        d.set_item("patches", e.patches)?;
        d.set_item("z_range", e.z_range)?;
        let bins = PyList::empty(py);
        for b in &e.bins {
            let x = PyDict::new(py);
            x.set_item("z_mm", b.z_mm)?;
            x.set_item("patches", b.patches)?;
            x.set_item("sigma_mm", b.sigma_mm)?;
            bins.append(x)?;
        }
        d.set_item("bins", bins)?;
    }
    Ok(d)
}

/// The distinct (depth, K) pairs of `maps` and `ks`, in their first order: a pair equal bit for
/// bit to an earlier one (the same image given once per observation) is left out. A hash of the
/// bits finds candidates; equal hashes are compared in full.
fn distinct<'k>(maps: Vec<DepthMap>, ks: Vec<&'k [f32]>) -> (Vec<DepthMap>, Vec<&'k [f32]>) {
    let key = |m: &DepthMap, k: &[f32]| {
        let mut h = std::hash::DefaultHasher::new();
        std::hash::Hash::hash(&(m.width, m.height), &mut h);
        for v in m.mm.iter().chain(k) {
            std::hash::Hash::hash(&v.to_bits(), &mut h);
        }
        std::hash::Hasher::finish(&h)
    };
    let same = |a: &[f32], b: &[f32]| {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    };
    let mut kept: Vec<(u64, DepthMap, &'k [f32])> = Vec::with_capacity(maps.len());
    for (m, k) in maps.into_iter().zip(ks) {
        let h = key(&m, k);
        let seen = kept.iter().any(|(hk, km, kk)| {
            *hk == h
                && km.width == m.width
                && km.height == m.height
                && same(&km.mm, &m.mm)
                && same(kk, k)
        });
        if !seen {
            kept.push((h, m, k));
        }
    }
    kept.into_iter().map(|(_, m, k)| (m, k)).unzip()
}
