//! `certipose._certipose`: the compiled module of the `certipose` Python package (DESIGN §13).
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
mod params;

use pyo3::prelude::*;

/// The GNC-TLS robust centre (DESIGN §8) of `points` ((n, 3), mm, any frame) for an object of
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

#[pymodule]
fn _certipose(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<engine::Engine>()?;
    m.add_function(wrap_pyfunction!(robust_centroid, m)?)?;
    m.add_function(wrap_pyfunction!(bop::load_observations, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
