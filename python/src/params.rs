//! Corrector and certificate parameters from Python dicts, through the engine's serde structs
//! (docs/ARCHITECTURE.md §5–6; the keys are the struct fields, e.g. `{"max_iterations": 200}` or
//! `{"eps_3d": 0.03}`). A dict applies to every model; a dict keyed by integer obj_ids
//! (`{3: {"tau_2d": 0.8}}`) applies per object over the defaults. Unknown keys, unknown obj_ids
//! and out-of-range values are `ValueError`s naming the key.

use certipose::model::ModelLibrary;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyInt};
use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::{Map, Value};

use crate::errors::{to_py, value_error};

fn to_json(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<Map<String, Value>> {
    let text: String = obj
        .py()
        .import("json")?
        .call_method1("dumps", (obj,))
        .and_then(|s| s.extract())
        .map_err(|e| {
            value_error(format!(
                "{field}: not JSON-serialisable ({})",
                e.to_string().replace('\n', " ")
            ))
        })?;
    match serde_json::from_str(&text) {
        Ok(Value::Object(m)) => Ok(m),
        _ => Err(value_error(format!("{field}: expected a dict"))),
    }
}

fn overlay<T: Serialize + DeserializeOwned>(
    base: T,
    layer: &Map<String, Value>,
    field: &str,
) -> PyResult<T> {
    let Value::Object(mut obj) = serde_json::to_value(base).expect("parameters serialise") else {
        unreachable!("parameters serialise to objects")
    };
    for (k, v) in layer {
        if !obj.contains_key(k) {
            let known: Vec<&String> = obj.keys().collect();
            return Err(value_error(format!(
                "{field}: unknown parameter {k:?} (known: {known:?})"
            )));
        }
        obj.insert(k.clone(), v.clone());
    }
    serde_json::from_value(Value::Object(obj)).map_err(|e| value_error(format!("{field}: {e}")))
}

/// Parameters per model of `library` (same indices) from `obj` (None: the defaults).
pub fn resolve<T: Serialize + DeserializeOwned + Clone + Default>(
    obj: Option<&Bound<'_, PyAny>>,
    field: &str,
    library: &ModelLibrary,
    validate: impl Fn(&T, &str) -> certipose::Result<()>,
) -> PyResult<Vec<T>> {
    let n = library.models.len();
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(vec![T::default(); n]);
    };
    let dict = obj
        .cast::<PyDict>()
        .map_err(|_| value_error(format!("{field}: expected a dict or None")))?;
    let per_object = !dict.is_empty() && dict.keys().iter().all(|k| k.is_instance_of::<PyInt>());
    let mut out = Vec::with_capacity(n);
    if per_object {
        let mut layers: Vec<Option<Map<String, Value>>> = vec![None; n];
        for (k, v) in dict.iter() {
            let id: i64 = k.extract()?;
            let f = format!("{field}[{id}]");
            let m = u32::try_from(id)
                .ok()
                .and_then(|id| library.index_of(id))
                .ok_or_else(|| value_error(format!("{f}: unknown obj_id {id}")))?;
            layers[m] = Some(to_json(&v, &f)?);
        }
        for (m, layer) in layers.iter().enumerate() {
            let f = format!("{field}[{}]", library.models[m].id);
            let p = match layer {
                Some(l) => overlay(T::default(), l, &f)?,
                None => T::default(),
            };
            validate(&p, &f).map_err(to_py)?;
            out.push(p);
        }
    } else {
        let p = overlay(T::default(), &to_json(obj, field)?, field)?;
        validate(&p, field).map_err(to_py)?;
        out = vec![p; n];
    }
    Ok(out)
}

/// One parameter set for all objects from the dict `obj` (None: the defaults).
pub fn resolve_one<T: Serialize + DeserializeOwned + Default>(
    obj: Option<&Bound<'_, PyAny>>,
    field: &str,
    validate: impl Fn(&T, &str) -> certipose::Result<()>,
) -> PyResult<T> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(T::default());
    };
    if !obj.is_instance_of::<PyDict>() {
        return Err(value_error(format!("{field}: expected a dict or None")));
    }
    let p = overlay(T::default(), &to_json(obj, field)?, field)?;
    validate(&p, field).map_err(to_py)?;
    Ok(p)
}
