//! `certipose._certipose`: the compiled module of the `certipose` Python package (docs/ARCHITECTURE.md §13).
//!
//! This crate only converts and forwards: numpy arrays in (checked once at the boundary, every
//! error naming the argument), the engine's batches and backends in the middle (with the GIL
//! released), numpy arrays out. No algorithm lives here. Units are the engine's: millimetres,
//! camera frame for observations and estimates, model frame for keypoints of the CAD models,
//! `x_cam = R x_model + t`, R row-major.

mod bop;
mod convert;
mod engine;
mod errors;
mod eval;
mod noise;
mod params;

use pyo3::prelude::*;

/// The GNC-TLS robust centre (docs/ARCHITECTURE.md §8) of `points` ((n, 3), mm, any frame) for an object of
/// diameter `diameter` (mm); (3,) float32.
#[pyfunction]
fn robust_centroid<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    diameter: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let pts = convert::point_set(points, "points")?;
    if !(diameter.is_finite() && diameter > 0.0) {
        return Err(errors::value_error(format!(
            "diameter: {diameter} is out of range (must be > 0, mm)"
        )));
    }
    let c = py.detach(|| certipose::centroid::robust_centroid(&pts, diameter as f32));
    convert::array(py, c.to_array().to_vec(), &[3])
}

/// The VOCap AUC (docs/ARCHITECTURE.md §9, YCB-Video toolbox) of pose errors `errors` (mm) up to
/// `threshold` (mm, e.g. 0.1·D): a float in [0, 1]. Errors may be NaN or ∞ (counted as misses).
#[pyfunction]
fn auc(errors: &Bound<'_, PyAny>, threshold: f64) -> PyResult<f64> {
    let (shape, values) = convert::floats_allow_nonfinite(errors, "errors")?;
    if shape.len() != 1 {
        return Err(errors::value_error(format!(
            "errors: expected a 1-D array, got shape {shape:?}"
        )));
    }
    if let Some(e) = values.iter().find(|e| **e < 0.0) {
        return Err(errors::value_error(format!(
            "errors: contains {e} (pose errors are distances, >= 0; NaN and inf count as misses)"
        )));
    }
    // A failed estimate (NaN) is a miss, like an error above the threshold.
    let values: Vec<f32> = values
        .into_iter()
        .map(|e| if e.is_nan() { f32::INFINITY } else { e })
        .collect();
    if !(threshold.is_finite() && threshold > 0.0) {
        return Err(errors::value_error(format!(
            "threshold: {threshold} is out of range (must be > 0, mm)"
        )));
    }
    Ok(certipose::metrics::auc_vocap(&values, threshold as f32) as f64)
}

#[pymodule]
fn _certipose(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<engine::Engine>()?;
    m.add_function(wrap_pyfunction!(robust_centroid, m)?)?;
    m.add_function(wrap_pyfunction!(auc, m)?)?;
    m.add_function(wrap_pyfunction!(bop::load_observations, m)?)?;
    m.add_function(wrap_pyfunction!(noise::estimate_depth_noise, m)?)?;
    m.add_function(wrap_pyfunction!(eval::evaluate, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
