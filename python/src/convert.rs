//! numpy ↔ engine conversions, checked once at the boundary. Every error is a one-line
//! `ValueError` that names the argument (and the index, for lists): shapes, dtypes (anything
//! numpy can cast to float32 is accepted, float64 included), NaN/∞, empty point sets, batch
//! lengths, mask sizes, camera matrices.

use certipose::scene::{Camera, MaskRegion};
use glam::Vec3;
use numpy::{AllowTypeChange, Element, PyArray1, PyArrayDyn, PyArrayLikeDyn, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyList, PyString, PyTuple};

use crate::errors::value_error;

/// A numpy array of `shape` holding `data` (row-major).
pub fn array<'py, T: Element>(
    py: Python<'py>,
    data: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, data).reshape(shape)?.into_any())
}

fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// The values of `obj` cast to float32, row-major, with its shape; rejects NaN and ∞.
pub fn floats(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<(Vec<usize>, Vec<f32>)> {
    let (shape, data) = floats_allow_nonfinite(obj, field)?;
    if data.iter().any(|v| !v.is_finite()) {
        return Err(value_error(format!(
            "{field}: contains NaN or infinity (after conversion to float32)"
        )));
    }
    Ok((shape, data))
}

/// [`floats`] without the finiteness check.
pub fn floats_allow_nonfinite(
    obj: &Bound<'_, PyAny>,
    field: &str,
) -> PyResult<(Vec<usize>, Vec<f32>)> {
    if obj.is_none() || obj.is_instance_of::<PyString>() {
        return Err(value_error(format!(
            "{field}: expected a float array, got {}",
            type_name(obj)
        )));
    }
    // A float32 numpy array is read in place (the usual case); anything else is converted.
    if let Ok(exact) = obj.cast::<PyArrayDyn<f32>>() {
        let ro = exact.readonly();
        let view = ro.as_array();
        let data = match view.as_slice() {
            Some(s) => s.to_vec(),
            None => view.iter().copied().collect(),
        };
        return Ok((view.shape().to_vec(), data));
    }
    if let Some(kind) = dtype_of(obj)? {
        if kind == ('f', 2) {
            return Err(value_error(format!(
                "{field}: float16 (about 3 significant digits: a millimetre coordinate above 2048 \
                 is rounded to 2 mm or more); pass float32 or float64, e.g. .astype(np.float32)"
            )));
        }
        if !matches!(kind.0, 'f' | 'i' | 'u') {
            return Err(value_error(format!(
                "{field}: expected a float or integer array, got dtype kind {:?}",
                kind.0
            )));
        }
    }
    let arr: PyArrayLikeDyn<'_, f32, AllowTypeChange> = obj.extract().map_err(|e: PyErr| {
        value_error(format!(
            "{field}: cannot be read as a float32 array ({})",
            one_line(&e.to_string())
        ))
    })?;
    let view = arr.as_array();
    let shape = view.shape().to_vec();
    let data: Vec<f32> = view.iter().copied().collect();
    Ok((shape, data))
}

/// `(dtype.kind, dtype.itemsize)` of a numpy array or scalar; `None` for anything else
/// (lists, tuples), which numpy's own conversion then reads.
fn dtype_of(obj: &Bound<'_, PyAny>) -> PyResult<Option<(char, usize)>> {
    if !obj.hasattr("dtype")? {
        return Ok(None);
    }
    let dtype = obj.getattr("dtype")?;
    let (Ok(kind), Ok(size)) = (
        dtype.getattr("kind").and_then(|k| k.extract::<String>()),
        dtype.getattr("itemsize").and_then(|k| k.extract::<usize>()),
    ) else {
        return Ok(None);
    };
    Ok(kind.chars().next().map(|k| (k, size)))
}

/// A mask as a bool array: bool arrays as they are; integer masks of 0/1 or 0/255 and float
/// masks of exactly 0/1 as `!= 0` (lossless); anything else (other values, NaN, other dtypes)
/// an error naming `field`.
fn bool_mask<'py>(m: &Bound<'py, PyAny>, field: &str) -> PyResult<Bound<'py, PyAny>> {
    let np = m.py().import("numpy")?;
    let arr = np.call_method1("asarray", (m,)).map_err(|e| {
        value_error(format!(
            "{field}: cannot be read as an array ({})",
            one_line(&e.to_string())
        ))
    })?;
    let Some((kind, _)) = dtype_of(&arr)? else {
        return Ok(arr);
    };
    let allowed: &[i64] = match kind {
        'b' => return Ok(arr),
        'i' | 'u' => &[0, 1, 255],
        'f' => &[0, 1],
        _ => {
            return Err(value_error(format!(
                "{field}: expected a bool mask (or integers 0/1, 0/255), got dtype kind {kind:?}"
            )))
        }
    };
    let ok: bool = np
        .call_method1("isin", (&arr, allowed.to_vec()))?
        .call_method0("all")?
        .extract()?;
    if !ok {
        let what = if kind == 'f' {
            "a float mask must hold only 0.0 and 1.0 (no NaN; threshold it first, e.g. m > 0.5)"
        } else {
            "an integer mask must hold only 0/1 or 0/255"
        };
        return Err(value_error(format!("{field}: {what}")));
    }
    arr.call_method1("__ne__", (0,))
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "an unknown type".into())
}

fn one_line(s: &str) -> String {
    s.replace('\n', " ")
}

fn vec3s(data: &[f32]) -> Vec<Vec3> {
    data.chunks_exact(3).map(Vec3::from_slice).collect()
}

/// One (n, 3) point set with n ≥ 1.
pub fn point_set(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<Vec<Vec3>> {
    let (shape, data) = floats(obj, field)?;
    if shape.len() != 2 || shape[1] != 3 {
        return Err(value_error(format!(
            "{field}: expected an (n, 3) array, got shape {}",
            shape_str(&shape)
        )));
    }
    if shape[0] == 0 {
        return Err(value_error(format!(
            "{field}: is empty (an observation needs at least one point with depth)"
        )));
    }
    Ok(vec3s(&data))
}

/// The items of a list-like argument (not a string, not None).
pub fn items<'py>(
    obj: &Bound<'py, PyAny>,
    field: &str,
    what: &str,
) -> PyResult<Vec<Bound<'py, PyAny>>> {
    if obj.is_none() || obj.is_instance_of::<PyString>() {
        return Err(value_error(format!(
            "{field}: expected {what}, got {}",
            type_name(obj)
        )));
    }
    let iter = obj
        .try_iter()
        .map_err(|_| value_error(format!("{field}: expected {what}, got {}", type_name(obj))))?;
    iter.collect::<PyResult<Vec<_>>>()
        .map_err(|e| value_error(format!("{field}: {}", one_line(&e.to_string()))))
}

/// A list of B point sets, each (n_i, 3).
pub fn point_sets(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<Vec<Vec<Vec3>>> {
    let list = items(obj, field, "a list of (n_i, 3) arrays, one per observation")?;
    if list.is_empty() {
        return Err(value_error(format!(
            "{field}: no observations (empty list)"
        )));
    }
    list.iter()
        .enumerate()
        .map(|(i, p)| point_set(p, &format!("{field}[{i}]")))
        .collect()
}

/// Keypoints of B observations: a (B, N, 3) array, or a list of B (N_i, 3) arrays (for
/// observations of objects with different keypoint counts).
pub fn keypoint_sets(obj: &Bound<'_, PyAny>, field: &str, b: usize) -> PyResult<Vec<Vec<Vec3>>> {
    let sets = if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        items(obj, field, "a list")?
            .iter()
            .enumerate()
            .map(|(i, k)| {
                let f = format!("{field}[{i}]");
                let (shape, data) = floats(k, &f)?;
                if shape.len() != 2 || shape[1] != 3 || shape[0] == 0 {
                    return Err(value_error(format!(
                        "{f}: expected an (N, 3) array of keypoints, got shape {}",
                        shape_str(&shape)
                    )));
                }
                Ok(vec3s(&data))
            })
            .collect::<PyResult<Vec<_>>>()?
    } else {
        let (shape, data) = floats(obj, field)?;
        if shape.len() != 3 || shape[2] != 3 || shape[1] == 0 {
            return Err(value_error(format!(
                "{field}: expected a (B, N, 3) array (or a list of (N_i, 3) arrays), got shape {}",
                shape_str(&shape)
            )));
        }
        data.chunks_exact(3 * shape[1]).map(vec3s).collect()
    };
    check_len(field, sets.len(), b)?;
    Ok(sets)
}

/// Rejects a batch length other than the number of observations.
pub fn check_len(field: &str, got: usize, b: usize) -> PyResult<()> {
    if got != b {
        return Err(value_error(format!(
            "{field}: has {got} entries for {b} observations (len(points) = {b})"
        )));
    }
    Ok(())
}

/// B row-major 3×3 matrices from a (B, 3, 3) array.
pub fn matrices(obj: &Bound<'_, PyAny>, field: &str, b: usize) -> PyResult<Vec<[f32; 9]>> {
    let (shape, data) = floats(obj, field)?;
    if shape.len() != 3 || shape[1..] != [3, 3] {
        return Err(value_error(format!(
            "{field}: expected a (B, 3, 3) array, got shape {}",
            shape_str(&shape)
        )));
    }
    check_len(field, shape[0], b)?;
    Ok(data
        .chunks_exact(9)
        .map(|c| c.try_into().expect("chunks of 9"))
        .collect())
}

/// B vectors from a (B, 3) array.
pub fn vectors(obj: &Bound<'_, PyAny>, field: &str, b: usize) -> PyResult<Vec<[f32; 3]>> {
    let (shape, data) = floats(obj, field)?;
    if shape.len() != 2 || shape[1] != 3 {
        return Err(value_error(format!(
            "{field}: expected a (B, 3) array, got shape {}",
            shape_str(&shape)
        )));
    }
    check_len(field, shape[0], b)?;
    Ok(data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// Integer ids from a (B,) array or list of integers.
pub fn int_ids(obj: &Bound<'_, PyAny>, field: &str) -> PyResult<Vec<i64>> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let bad = |detail: String| {
        value_error(format!(
            "{field}: expected a (B,) array of integers, {detail}"
        ))
    };
    if obj.is_none() || obj.is_instance_of::<PyString>() {
        return Err(bad(format!("got {}", type_name(obj))));
    }
    let arr = np
        .call_method1("asarray", (obj,))
        .map_err(|e| bad(format!("cannot convert ({})", one_line(&e.to_string()))))?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    let ndim: usize = arr.getattr("ndim")?.extract()?;
    if ndim != 1 {
        let shape: Vec<usize> = arr.getattr("shape")?.extract()?;
        return Err(bad(format!("got shape {}", shape_str(&shape))));
    }
    if !(kind == "i" || kind == "u") {
        let dtype = arr.getattr("dtype")?.str()?.to_string();
        return Err(bad(format!("got dtype {dtype}")));
    }
    arr.call_method1("astype", ("int64",))?
        .call_method0("tolist")?
        .extract()
        .map_err(|e: PyErr| bad(one_line(&e.to_string())))
}

/// A full-image boolean mask: (values row-major, width, height).
pub struct FullMask {
    /// The mask cropped to its bounding box.
    pub region: MaskRegion,
    pub width: u32,
    pub height: u32,
}

impl FullMask {
    pub fn region(&self) -> MaskRegion {
        self.region.clone()
    }
}

/// B masks, each (H, W) (bool, or numbers: non-zero = set), all of one size.
pub fn masks(obj: &Bound<'_, PyAny>, field: &str, b: usize) -> PyResult<Vec<FullMask>> {
    let list = items(
        obj,
        field,
        "a list of (H, W) bool arrays, one per observation",
    )?;
    check_len(field, list.len(), b)?;
    let mut out: Vec<FullMask> = Vec::with_capacity(list.len());
    for (i, m) in list.iter().enumerate() {
        let f = format!("{field}[{i}]");
        let m = &bool_mask(m, &f)?;
        // A bool numpy array is read in place (the usual case); anything else is converted.
        let exact = m.cast::<PyArrayDyn<bool>>().ok().map(|a| a.readonly());
        let converted: Option<PyArrayLikeDyn<'_, bool, AllowTypeChange>> = match exact {
            Some(_) => None,
            None => Some(m.extract().map_err(|e: PyErr| {
                value_error(format!(
                    "{f}: cannot be read as a bool array ({})",
                    one_line(&e.to_string())
                ))
            })?),
        };
        let view = match (&exact, &converted) {
            (Some(a), _) => a.as_array(),
            (None, Some(a)) => a.as_array(),
            (None, None) => unreachable!("one of the two reads succeeded"),
        };
        let shape = view.shape().to_vec();
        if shape.len() != 2 || shape[0] == 0 || shape[1] == 0 {
            return Err(value_error(format!(
                "{f}: expected an (H, W) mask, got shape {}",
                shape_str(&shape)
            )));
        }
        let (height, width) = (shape[0] as u32, shape[1] as u32);
        if let Some(first) = out.first() {
            if (first.width, first.height) != (width, height) {
                return Err(value_error(format!(
                    "{f}: is {height}×{width} (H×W) but {field}[0] is {}×{} (one image size per call)",
                    first.height, first.width
                )));
            }
        }
        // Straight from numpy's buffer when it is C-contiguous (the usual case), else copied.
        let region = match view.as_slice() {
            Some(values) => MaskRegion::from_full(values, width, height),
            None => {
                let values: Vec<bool> = view.iter().copied().collect();
                MaskRegion::from_full(&values, width, height)
            }
        };
        out.push(FullMask {
            region,
            width,
            height,
        });
    }
    Ok(out)
}

/// Cameras from K ((3, 3) shared or (B, 3, 3)) and the image size of the masks.
/// Observed depth images, one (H, W) array of mm (0 = missing) per observation, each of the
/// masks' size. Observations of one image may pass the same array; it is read once per item.
pub fn depth_maps(
    obj: &Bound<'_, PyAny>,
    field: &str,
    masks: &[FullMask],
) -> PyResult<Vec<std::sync::Arc<certipose::scene::DepthMap>>> {
    let list = items(
        obj,
        field,
        "a list of (H, W) float arrays (mm), one per observation",
    )?;
    check_len(field, list.len(), masks.len())?;
    let mut out: Vec<std::sync::Arc<certipose::scene::DepthMap>> = Vec::with_capacity(list.len());
    let mut previous: Option<(usize, std::sync::Arc<certipose::scene::DepthMap>)> = None;
    for (i, d) in list.iter().enumerate() {
        let f = format!("{field}[{i}]");
        if let Some((ptr, map)) = &previous {
            if d.as_ptr() as usize == *ptr {
                out.push(map.clone());
                continue;
            }
        }
        let (shape, mm) = floats_allow_nonfinite(d, &f)?;
        let (w, h) = (masks[i].width, masks[i].height);
        if shape != [h as usize, w as usize] {
            return Err(value_error(format!(
                "{f}: expected shape ({h}, {w}) like masks[{i}], got {}",
                shape_str(&shape)
            )));
        }
        if let Some(bad) = mm.iter().find(|z| !z.is_finite() || **z < 0.0) {
            return Err(value_error(format!(
                "{f}: depth must be finite and ≥ 0 mm (0 = missing), found {bad}"
            )));
        }
        let map = std::sync::Arc::new(certipose::scene::DepthMap {
            width: w,
            height: h,
            mm,
        });
        previous = Some((d.as_ptr() as usize, map.clone()));
        out.push(map);
    }
    Ok(out)
}

pub fn cameras(obj: &Bound<'_, PyAny>, field: &str, masks: &[FullMask]) -> PyResult<Vec<Camera>> {
    let b = masks.len();
    let (shape, data) = floats(obj, field)?;
    let ks: Vec<[f32; 9]> = match shape.as_slice() {
        [3, 3] => vec![data.as_slice().try_into().expect("9 values"); b],
        [n, 3, 3] => {
            check_len(field, *n, b)?;
            data.chunks_exact(9)
                .map(|c| c.try_into().expect("chunks of 9"))
                .collect()
        }
        _ => {
            return Err(value_error(format!(
                "{field}: expected a (3, 3) or (B, 3, 3) array, got shape {}",
                shape_str(&shape)
            )))
        }
    };
    ks.iter()
        .zip(masks)
        .enumerate()
        .map(|(i, (k, m))| {
            let f = if shape.len() == 3 {
                format!("{field}[{i}]")
            } else {
                field.to_string()
            };
            Camera::check_k(k, Some((m.width, m.height))).map_err(|e| {
                value_error(format!(
                    "{f}: {e}{}",
                    if e.starts_with("principal") {
                        format!(" of masks[{i}]")
                    } else {
                        String::new()
                    }
                ))
            })?;
            Ok(Camera::from_k(*k, m.width, m.height))
        })
        .collect()
}

/// Row-major floats of B sets of N points, as a (B, N, 3) array when every N is equal, else a
/// list of (N_i, 3) arrays.
pub fn keypoint_output<'py>(py: Python<'py>, sets: &[Vec<Vec3>]) -> PyResult<Bound<'py, PyAny>> {
    let n0 = sets.first().map_or(0, |s| s.len());
    let flat = |s: &[Vec3]| s.iter().flat_map(|v| v.to_array()).collect::<Vec<f32>>();
    if sets.iter().all(|s| s.len() == n0) {
        let data: Vec<f32> = sets.iter().flat_map(|s| flat(s)).collect();
        array(py, data, &[sets.len(), n0, 3])
    } else {
        let arrays = sets
            .iter()
            .map(|s| array(py, flat(s), &[s.len(), 3]))
            .collect::<PyResult<Vec<_>>>()?;
        Ok(PyList::new(py, arrays)?.into_any())
    }
}
