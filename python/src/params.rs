//! Corrector and certificate parameters from Python dicts, through the engine's serde structs
//! (docs/ARCHITECTURE.md §5–6; the keys are the struct fields, e.g. `{"max_iterations": 200}` or
//! `{"eps_3d": 0.03}`). A dict applies to every model; a dict keyed by integer obj_ids
//! (`{3: {"tau_2d": 0.8}}`) applies per object over the defaults. Unknown keys, unknown obj_ids
//! and out-of-range values are `ValueError`s naming the key.

use certipose::error::Ranged;
use certipose::model::ModelLibrary;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::{Map, Value};

use crate::errors::{to_py, value_error};

/// A Python value as JSON: numbers of any type that converts losslessly (Python and numpy
/// integers and floats, numpy bools), strings, None, lists and dicts with string keys. A NaN
/// or infinite number is an error naming `field` and the key's allowed range (`allowed`).
fn to_value(
    v: &Bound<'_, PyAny>,
    field: &str,
    allowed: &dyn Fn(&str) -> Option<&'static str>,
    key: &str,
) -> PyResult<Value> {
    let name = |v: &Bound<'_, PyAny>| {
        v.get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_else(|_| "?".into())
    };
    if v.is_none() {
        return Ok(Value::Null);
    }
    if v.is_instance_of::<PyBool>() {
        return Ok(Value::Bool(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        if let Ok(i) = v.extract::<i64>() {
            return Ok(Value::from(i));
        }
        return Err(value_error(format!("{field}: {key} = {v} is out of range")));
    }
    if v.is_instance_of::<PyFloat>() {
        let x: f64 = v.extract()?;
        if !x.is_finite() {
            let range = allowed(key).unwrap_or("a finite number");
            return Err(value_error(format!(
                "{field}: {key} = {x} is not a finite number (allowed: finite, {range})"
            )));
        }
        return Ok(Value::from(x));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(Value::String(v.extract()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut m = Map::new();
        for (k, x) in d.iter() {
            let k: String = k.extract().map_err(|_| {
                value_error(format!("{field}: keys must be strings, got {}", name(&k)))
            })?;
            let value = to_value(&x, field, allowed, &k)?;
            m.insert(k, value);
        }
        return Ok(Value::Object(m));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let mut out = Vec::new();
        for x in v.try_iter()? {
            out.push(to_value(&x?, field, allowed, key)?);
        }
        return Ok(Value::Array(out));
    }
    // numpy scalars (np.float32(0.1), np.int64(5), np.bool_(True)) convert through item().
    if v.hasattr("dtype")? && v.hasattr("item")? && v.getattr("ndim")?.extract::<usize>()? == 0 {
        let item = v.call_method0("item")?;
        if !item.is(v) {
            return to_value(&item, field, allowed, key);
        }
    }
    Err(value_error(format!(
        "{field}: {key}: expected a number, bool or string, got {}",
        name(v)
    )))
}

fn to_json(
    obj: &Bound<'_, PyAny>,
    field: &str,
    allowed: &dyn Fn(&str) -> Option<&'static str>,
) -> PyResult<Map<String, Value>> {
    match to_value(obj, field, allowed, "")? {
        Value::Object(m) => Ok(m),
        _ => Err(value_error(format!("{field}: expected a dict"))),
    }
}

/// The keys `obj` sets (over every per-object layer), for the warning about keys a method
/// does not use.
pub fn given_keys(obj: Option<&Bound<'_, PyAny>>) -> Vec<String> {
    let Some(d) = obj.and_then(|o| o.cast::<PyDict>().ok()) else {
        return Vec::new();
    };
    let mut keys = Vec::new();
    for (k, v) in d.iter() {
        if let Ok(k) = k.extract::<String>() {
            keys.push(k);
        } else if let Ok(inner) = v.cast::<PyDict>() {
            keys.extend(
                inner
                    .keys()
                    .iter()
                    .filter_map(|k| k.extract::<String>().ok()),
            );
        }
    }
    keys.sort();
    keys.dedup();
    keys
}

/// A one-line `UserWarning` naming the keys of `given` that `why` gives a reason to ignore
/// (the library's `Method::ignores` / `CertificateKind::ignores`), with the first reason.
pub fn warn_unused(
    py: Python<'_>,
    field: &str,
    given: &[String],
    why: impl Fn(&str) -> Option<&'static str>,
) -> PyResult<()> {
    let Some(reason) = given.iter().find_map(|k| why(k)) else {
        return Ok(());
    };
    let names: Vec<&str> = given
        .iter()
        .map(|k| k.as_str())
        .filter(|k| why(k).is_some())
        .collect();
    let msg = std::ffi::CString::new(format!("{field}: {} ignored ({reason})", names.join(", ")))
        .expect("no NUL in the message");
    PyErr::warn(
        py,
        &py.get_type::<pyo3::exceptions::PyUserWarning>(),
        &msg,
        1,
    )
}

fn overlay<T: Serialize + DeserializeOwned>(
    base: T,
    layer: &Map<String, Value>,
    field: &str,
) -> PyResult<T> {
    let Value::Object(mut obj) = serde_json::to_value(base).expect("parameters serialise") else {
        unreachable!("parameters serialise to objects")
    };
    let base = obj.clone();
    for (k, v) in layer {
        if !obj.contains_key(k) {
            let known: Vec<&String> = obj.keys().collect();
            return Err(value_error(format!(
                "{field}: unknown parameter {k:?} (known: {known:?})"
            )));
        }
        obj.insert(k.clone(), v.clone());
    }
    serde_json::from_value(Value::Object(obj)).map_err(|e| {
        // serde names the type, not the field: find the key that fails alone.
        let culprit = layer.iter().find(|(k, v)| {
            let mut one = base.clone();
            one.insert((*k).clone(), (*v).clone());
            serde_json::from_value::<T>(Value::Object(one)).is_err()
        });
        match culprit {
            Some((k, v)) => value_error(format!("{field}: {k} = {v}: {e}")),
            None => value_error(format!("{field}: {e}")),
        }
    })
}

/// Parameters per model of `library` (same indices) from `obj` (None: the defaults).
pub fn resolve<T: Serialize + DeserializeOwned + Clone + Default + Ranged>(
    obj: Option<&Bound<'_, PyAny>>,
    field: &str,
    library: &ModelLibrary,
    validate: impl Fn(&T, &str) -> certipose::Result<()>,
) -> PyResult<Vec<T>> {
    let n = library.models.len();
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(vec![T::default(); n]);
    };
    let defaults = T::default();
    let allowed = |k: &str| defaults.allowed(k);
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
            layers[m] = Some(to_json(&v, &f, &allowed)?);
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
        let p = overlay(T::default(), &to_json(obj, field, &allowed)?, field)?;
        validate(&p, field).map_err(to_py)?;
        out = vec![p; n];
    }
    Ok(out)
}

/// One parameter set for all objects from the dict `obj` (None: the defaults).
pub fn resolve_one<T: Serialize + DeserializeOwned + Default + Ranged>(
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
    let defaults = T::default();
    let allowed = |k: &str| defaults.allowed(k);
    let p = overlay(T::default(), &to_json(obj, field, &allowed)?, field)?;
    validate(&p, field).map_err(to_py)?;
    Ok(p)
}
