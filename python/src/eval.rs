//! `evaluate`: `certipose eval` from Python (ADD-S metrics and, with `bop19`, the BOP19
//! average recalls), returned as the JSON text of `eval --json` plus, with `bop19`, the
//! per-estimate errors; `certipose/__init__.py` parses it into dicts. `backend` runs VSD's depth
//! renders ("cpu", "gpu" or "auto").

use std::path::PathBuf;

use certipose::backend::{auto_backend, make_backend, Backend, BackendKind};
use certipose::evaluation::{evaluate_with, Bop19Options, EvalOptions};
use certipose::model::{load_models_dir, CadModelOptions};
use pyo3::prelude::*;

use crate::errors::{to_py, value_error};

#[pyfunction]
#[pyo3(signature = (dataset, results, split = "test", models = None, certificates = None,
                    bop19 = false, targets = None, backend = "cpu"))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    py: Python<'_>,
    dataset: PathBuf,
    results: PathBuf,
    split: &str,
    models: Option<PathBuf>,
    certificates: Option<PathBuf>,
    bop19: bool,
    targets: Option<PathBuf>,
    backend: &str,
) -> PyResult<String> {
    let models = models.unwrap_or_else(|| dataset.join("models"));
    let backend: Box<dyn Backend> = match backend {
        "auto" => auto_backend().0,
        other => make_backend(
            other
                .parse::<BackendKind>()
                .map_err(|e| value_error(format!("backend: {e}")))?,
        )
        .map_err(to_py)?,
    };
    py.detach(|| {
        let library = load_models_dir(&models, &CadModelOptions::default())?;
        let opts = EvalOptions {
            dataset,
            split: split.to_string(),
            results,
            certificates,
            bop19: bop19.then(|| {
                (
                    models.clone(),
                    Bop19Options {
                        targets,
                        ..Default::default()
                    },
                )
            }),
        };
        let report = evaluate_with(&opts, &library, backend.as_ref())?;
        let mut value = serde_json::to_value(&report).expect("serialisable");
        if let Some(b) = &report.bop19 {
            value["bop19"]["errors"] = serde_json::to_value(&b.errors).expect("serialisable");
        }
        Ok(value.to_string())
    })
    .map_err(to_py)
}
