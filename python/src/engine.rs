//! `Engine`: a model library and a backend, with `correct`, `certify` and `training_step` over
//! numpy batches (docs/ARCHITECTURE.md §13). Every call converts and checks its inputs with the GIL held,
//! then releases the GIL while the engine works; an `Engine` may be shared between threads.

use certipose::backend::{auto_backend, make_backend, Backend, BackendKind};
use certipose::batch::CertificateBatch;
use certipose::certificate::{Certificate, CertificateKind, CertificateParams};
use certipose::correction::{self, Instance, Settings, View};
use certipose::corrector::solve::check_problem;
use certipose::corrector::{CorrectorParams, IcpParams, Method};
use certipose::math::Pose;
use certipose::model::{load_models_dir, CadModelOptions, ModelLibrary};
use certipose::multistart::MultistartParams;
use certipose::pipeline::noise::{resolve_auto_noise, NoiseReport};
use certipose::training::{
    training_step, EstimateInput, GradientRule, PseudoLabelPick, TrainingBatch, TrainingParams,
};
use glam::Vec3;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::path::PathBuf;

use crate::convert::{self, array, keypoint_output};
use crate::errors::{to_py, value_error};
use crate::params;

/// The correct-and-certify engine over one models folder (BOP `models/` layout).
#[pyclass(frozen, module = "certipose._certipose")]
pub struct Engine {
    library: ModelLibrary,
    backend: Box<dyn Backend>,
    /// Why this backend: "asked for", or what `backend="auto"` found.
    why: String,
    /// The constructor's arguments, for pickling (a pickled engine re-opens its models).
    models: PathBuf,
    requested: String,
}

fn row_major(p: &Pose) -> [f32; 9] {
    p.rotation_row_major()
}

/// The certificate columns of a result dict.
fn put_certificates(d: &Bound<'_, PyDict>, certs: &[Certificate]) -> PyResult<()> {
    let py = d.py();
    let b = certs.len();
    let f = |g: fn(&Certificate) -> f32| certs.iter().map(g).collect::<Vec<f32>>();
    let o = |g: fn(&Certificate) -> bool| certs.iter().map(g).collect::<Vec<bool>>();
    d.set_item("frac3d", array(py, f(|c| c.frac3d), &[b])?)?;
    d.set_item("oc3d", array(py, o(|c| c.oc3d), &[b])?)?;
    d.set_item("ratio2d", array(py, f(|c| c.ratio2d), &[b])?)?;
    d.set_item("oc2d", array(py, o(|c| c.oc2d), &[b])?)?;
    d.set_item("oc", array(py, o(|c| c.oc), &[b])?)?;
    d.set_item(
        "points",
        array(py, certs.iter().map(|c| c.points).collect(), &[b])?,
    )?;
    d.set_item(
        "mask_pixels",
        array(py, certs.iter().map(|c| c.mask_pixels).collect(), &[b])?,
    )?;
    Ok(())
}

/// `depth_noise` of a result dict: the `auto` noise model the depth certificate used
/// (`{"c", "b", "a", "source", "reason"}`; σ_z(z) = c + b·z + a·z² mm), when it estimated one.
fn put_noise(d: &Bound<'_, PyDict>, noise: Option<&NoiseReport>) -> PyResult<()> {
    let Some(n) = noise else { return Ok(()) };
    let e = PyDict::new(d.py());
    e.set_item("c", n.model.c)?;
    e.set_item("b", n.model.b)?;
    e.set_item("a", n.model.a)?;
    e.set_item("source", &n.source)?;
    e.set_item("images", n.images)?;
    e.set_item("reason", n.reason.as_deref())?;
    d.set_item("depth_noise", e)
}

/// The pose columns (R (B,3,3) row-major, t (B,3)) of a result dict.
fn put_poses(d: &Bound<'_, PyDict>, poses: &[Pose]) -> PyResult<()> {
    let py = d.py();
    let b = poses.len();
    let r: Vec<f32> = poses.iter().flat_map(row_major).collect();
    let t: Vec<f32> = poses
        .iter()
        .flat_map(|p| p.translation.to_array())
        .collect();
    d.set_item("R", array(py, r, &[b, 3, 3])?)?;
    d.set_item("t", array(py, t, &[b, 3])?)?;
    Ok(())
}

impl Engine {
    /// Corrector parameters per model from a Python dict (None: the defaults), checked.
    fn corrector_params(
        &self,
        obj: Option<&Bound<'_, PyAny>>,
        field: &str,
    ) -> PyResult<Vec<CorrectorParams>> {
        params::resolve(obj, field, &self.library, |p: &CorrectorParams, w| {
            p.validate(w)
        })
    }

    /// Certificate parameters per model from a Python dict (None: the defaults), checked.
    fn certificate_params(
        &self,
        obj: Option<&Bound<'_, PyAny>>,
        field: &str,
    ) -> PyResult<Vec<CertificateParams>> {
        params::resolve(obj, field, &self.library, |p: &CertificateParams, w| {
            p.validate(w)
        })
    }

    /// Warns, naming them, about thresholds of the other certificate kind than the one that
    /// certifies (`certify`, and `training_step` unless multistart's depth check reads them).
    fn warn_other_kind(
        obj: Option<&Bound<'_, PyAny>>,
        field: &str,
        resolved: &[CertificateParams],
    ) -> PyResult<()> {
        let (Some(obj), Some(first)) = (obj, resolved.first()) else {
            return Ok(());
        };
        let keys = params::given_keys(Some(obj));
        params::warn_unused(obj.py(), field, &keys, |k| first.kind.ignores(k, false))
    }

    fn model_indices(&self, obj_ids: &Bound<'_, PyAny>, b: usize) -> PyResult<Vec<usize>> {
        let ids = convert::int_ids(obj_ids, "obj_ids")?;
        convert::check_len("obj_ids", ids.len(), b)?;
        ids.iter()
            .enumerate()
            .map(|(i, &id)| {
                u32::try_from(id)
                    .ok()
                    .and_then(|id| self.library.index_of(id))
                    .ok_or_else(|| {
                        value_error(format!(
                            "obj_ids[{i}]: unknown obj_id {id} (the models are {:?})",
                            self.obj_ids()
                        ))
                    })
            })
            .collect()
    }

    fn model_of(&self, obj_id: i64) -> PyResult<&certipose::model::CadModel> {
        u32::try_from(obj_id)
            .ok()
            .and_then(|id| self.library.get(id))
            .ok_or_else(|| {
                value_error(format!(
                    "obj_id: unknown obj_id {obj_id} (the models are {:?})",
                    self.obj_ids()
                ))
            })
    }

    /// Keypoint counts must match the models: checked here so the message names the index.
    fn check_keypoints(&self, models: &[usize], sets: &[Vec<Vec3>], field: &str) -> PyResult<()> {
        for (i, (m, k)) in models.iter().zip(sets).enumerate() {
            let model = &self.library.models[*m];
            if k.len() != model.keypoints.len() {
                return Err(value_error(format!(
                    "{field}[{i}]: has {} keypoints, obj_id {} has {}",
                    k.len(),
                    model.id,
                    model.keypoints.len()
                )));
            }
        }
        Ok(())
    }
}

#[pymethods]
impl Engine {
    /// Loads the models folder `models` (obj_XXXXXX.ply/.obj, models_info.json,
    /// obj_XXXXXX.keypoints.json) and opens `backend`: "gpu", "cpu" or "auto" (a hardware GPU
    /// when one exists, else the CPU twin, also over a software adapter such as lavapipe;
    /// `backend_reason` says why).
    #[new]
    #[pyo3(signature = (models, backend = "auto"))]
    fn new(py: Python<'_>, models: PathBuf, backend: &str) -> PyResult<Self> {
        let backend_name = backend;
        let kind = match backend {
            "gpu" => Some(BackendKind::Gpu),
            "cpu" => Some(BackendKind::Cpu),
            "auto" => None,
            other => {
                return Err(value_error(format!(
                    "backend: unknown backend {other:?} (expected \"gpu\", \"cpu\" or \"auto\")"
                )))
            }
        };
        py.detach(|| {
            let library = load_models_dir(&models, &CadModelOptions::default()).map_err(to_py)?;
            let (backend, why): (Box<dyn Backend>, String) = match kind {
                Some(k) => (make_backend(k).map_err(to_py)?, "asked for".to_string()),
                None => auto_backend(),
            };
            Ok(Engine {
                library,
                backend,
                why,
                models: models.clone(),
                requested: backend_name.to_string(),
            })
        })
    }

    /// Pickling re-opens the engine from its models folder with the backend it was asked for
    /// (`Engine(models, backend)`), e.g. for `multiprocessing` or a DataLoader's workers: the
    /// models are read again there, and `"auto"` chooses again on that machine.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (PathBuf, String))> {
        let e = slf.borrow();
        Ok((
            slf.get_type().into_any(),
            (e.models.clone(), e.requested.clone()),
        ))
    }

    /// Checks parameter dicts as `correct` and `training_step` would, without running:
    /// `ValueError` naming the key on a bad one (`SelfTrainingLoss` calls it when built).
    #[pyo3(signature = (corrector = None, certificate = None, method = "robust"))]
    fn check_params(
        &self,
        corrector: Option<&Bound<'_, PyAny>>,
        certificate: Option<&Bound<'_, PyAny>>,
        method: &str,
    ) -> PyResult<()> {
        let _: Method = method
            .parse()
            .map_err(|e: String| value_error(format!("method: {e}")))?;
        self.corrector_params(corrector, "corrector")?;
        self.certificate_params(certificate, "certificate")?;
        Ok(())
    }

    /// BOP object ids of the loaded models, sorted.
    #[getter]
    fn obj_ids(&self) -> Vec<u32> {
        self.library.models.iter().map(|m| m.id).collect()
    }

    /// The backend in use: "gpu" or "cpu".
    #[getter]
    fn backend(&self) -> &'static str {
        match self.backend.kind() {
            BackendKind::Gpu => "gpu",
            BackendKind::Cpu => "cpu",
        }
    }

    /// Why this backend runs: "asked for", or for `backend="auto"` what it found (a hardware
    /// GPU; or the CPU, and why: no GPU, or only a software adapter such as lavapipe, slower
    /// than the CPU twin).
    #[getter]
    fn backend_reason(&self) -> &str {
        &self.why
    }

    /// A human-readable name of the device: the GPU adapter or the CPU model.
    #[getter]
    fn device(&self) -> String {
        self.backend.name()
    }

    /// Diameter D of `obj_id`, mm.
    fn diameter(&self, obj_id: i64) -> PyResult<f32> {
        Ok(self.model_of(obj_id)?.diameter)
    }

    /// Semantic keypoints b of `obj_id`: (N, 3) float32, model frame, mm.
    fn keypoints<'py>(&self, py: Python<'py>, obj_id: i64) -> PyResult<Bound<'py, PyAny>> {
        let m = self.model_of(obj_id)?;
        let data = m.keypoints.iter().flat_map(|v| v.to_array()).collect();
        array(py, data, &[m.keypoints.len(), 3])
    }

    fn __repr__(&self) -> String {
        format!(
            "Engine(obj_ids={:?}, backend={:?}, device={:?})",
            self.obj_ids(),
            self.backend(),
            self.device()
        )
    }

    /// Corrects detected keypoints against observed points (docs/ARCHITECTURE.md §5) through the engine's
    /// one correction path (`certipose::correction::correct`, as `certipose correct`).
    /// `method="multistart"` with `masks`, `K` and `depth` checks its hypotheses against the
    /// depth images (the cascade and depth-checked alternates); without them it runs
    /// unchecked. `certificate` sets the depth check's parameters (as in `certify`).
    #[pyo3(signature = (points, keypoints, obj_ids, method = "robust", params = None,
                        masks = None, K = None, depth = None, certificate = None,
                        multistart = None))]
    #[allow(non_snake_case)]
    fn correct<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
        keypoints: &Bound<'py, PyAny>,
        obj_ids: &Bound<'py, PyAny>,
        method: &str,
        params: Option<&Bound<'py, PyAny>>,
        masks: Option<&Bound<'py, PyAny>>,
        K: Option<&Bound<'py, PyAny>>,
        depth: Option<&Bound<'py, PyAny>>,
        certificate: Option<&Bound<'py, PyAny>>,
        multistart: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let method: Method = method
            .parse()
            .map_err(|e: String| value_error(format!("method: {e}")))?;
        let points = convert::point_sets(points, "points")?;
        let b = points.len();
        let keypoints = convert::keypoint_sets(keypoints, "keypoints", b)?;
        let models = self.model_indices(obj_ids, b)?;
        self.check_keypoints(&models, &keypoints, "keypoints")?;
        let lib = &self.library;
        let given = |o: Option<&Bound<'py, PyAny>>| o.is_some_and(|o| !o.is_none());
        if method == Method::Naive && given(params) {
            return Err(value_error(format!(
                "params: not used by method {:?} (pass None)",
                method.name()
            )));
        }
        // ICP's params are its own settings (max_correspondence, iterations, estimation).
        let (corrector, icp_params): (Vec<CorrectorParams>, IcpParams) = if method == Method::Icp {
            let icp = params::resolve_one(params, "params", |p: &IcpParams, w| p.validate(w))?;
            (self.corrector_params(None, "params")?, icp)
        } else {
            let c = self.corrector_params(params, "params")?;
            let keys = params::given_keys(params);
            params::warn_unused(py, "params", &keys, |k| method.ignores(k))?;
            (c, IcpParams::default())
        };
        let mut certificate: Vec<CertificateParams> =
            self.certificate_params(certificate, "certificate")?;
        let multistart: MultistartParams =
            params::resolve_one(multistart, "multistart", |p: &MultistartParams, w| {
                p.validate(w)
            })?;
        let views = match (given(masks), given(K), given(depth)) {
            (false, false, false) => None,
            (true, true, true) => {
                let masks = convert::masks(masks.expect("given"), "masks", b)?;
                let cameras = convert::cameras(K.expect("given"), "K", &masks)?;
                let depth = convert::depth_maps(depth.expect("given"), "depth", &masks)?;
                Some(
                    (0..b)
                        .map(|i| View {
                            camera: cameras[i],
                            mask: masks[i].region(),
                            depth: depth[i].clone(),
                        })
                        .collect::<Vec<View>>(),
                )
            }
            _ => {
                return Err(value_error(
                    "masks, K, depth: the depth check needs all three (or none of them)",
                ))
            }
        };
        // The depth check is the depth certificate: its `auto` noise from these depth images.
        let noise = match &views {
            Some(v) if method == Method::Multistart => {
                let pairs: Vec<_> = v.iter().map(|v| (&v.depth, v.camera)).collect();
                resolve_auto_noise(&mut certificate, &pairs)
            }
            _ => None,
        };
        let settings = Settings {
            method,
            corrector: &corrector,
            certificate: &certificate,
            multistart: &multistart,
            icp: &icp_params,
        };
        let mut instances = Vec::with_capacity(b);
        for (i, ((m, p), k)) in models.iter().zip(&points).zip(&keypoints).enumerate() {
            if !matches!(method, Method::Naive | Method::Icp) {
                check_problem(&lib.models[*m], p, k)
                    .map_err(|e| value_error(format!("observation {i}: {}", to_py(e))))?;
            }
            instances.push(Instance {
                model: *m,
                points: p,
                keypoints: k,
                view: views.as_ref().map(|v| &v[i]),
            });
        }
        let results = py
            .detach(|| correction::correct(self.backend.as_ref(), lib, &settings, &instances))
            .map_err(to_py)?;
        let d = PyDict::new(py);
        let poses: Vec<Pose> = results.iter().map(|r| r.pose).collect();
        put_poses(&d, &poses)?;
        let corrected: Vec<Vec<Vec3>> = results.iter().map(|r| r.keypoints.clone()).collect();
        let delta: Vec<Vec<Vec3>> = corrected
            .iter()
            .zip(&keypoints)
            .map(|(y, yt)| y.iter().zip(yt).map(|(a, b)| *a - *b).collect())
            .collect();
        d.set_item("keypoints", keypoint_output(py, &corrected)?)?;
        d.set_item("delta", keypoint_output(py, &delta)?)?;
        d.set_item(
            "objective",
            array(py, results.iter().map(|r| r.objective).collect(), &[b])?,
        )?;
        d.set_item(
            "iterations",
            array(py, results.iter().map(|r| r.iterations).collect(), &[b])?,
        )?;
        d.set_item(
            "diverged",
            array(py, results.iter().map(|r| r.diverged).collect(), &[b])?,
        )?;
        put_noise(&d, noise.as_ref())?;
        Ok(d)
    }

    /// Seconds per training step of the engine alone: the inputs converted once, then
    /// `repeats` steps timed inside Rust. `benches/python_overhead.py` compares it with
    /// `training_step` called from Python (conversions in and out included).
    #[pyo3(signature = (points, masks, K, obj_ids, estimates, repeats = 3,
                        rule = "straight_through", weight = 1.0))]
    #[allow(non_snake_case)]
    fn _time_training_step(
        &self,
        py: Python<'_>,
        points: &Bound<'_, PyAny>,
        masks: &Bound<'_, PyAny>,
        K: &Bound<'_, PyAny>,
        obj_ids: &Bound<'_, PyAny>,
        estimates: &Bound<'_, PyAny>,
        repeats: usize,
        rule: &str,
        weight: f64,
    ) -> PyResult<f64> {
        let (batch, _, corrector, certificate, tp) = self.training_inputs(
            points,
            masks,
            K,
            obj_ids,
            estimates,
            (rule, weight, 0.0, "first", 0.0),
            None,
            None,
            "robust",
            None,
        )?;
        let lib = &self.library;
        let repeats = repeats.max(1);
        py.detach(|| {
            let start = std::time::Instant::now();
            for _ in 0..repeats {
                training_step(&*self.backend, lib, &corrector, &certificate, &batch, &tp)?;
            }
            Ok(start.elapsed().as_secs_f64() / repeats as f64)
        })
        .map_err(to_py)
    }

    /// ADD-S (docs/ARCHITECTURE.md §9, bop_toolkit `adi`, over the model's vertices) of estimated poses
    /// against ground-truth poses, mm: (B,) float32.
    #[pyo3(signature = (R, t, gt_R, gt_t, obj_ids))]
    #[allow(non_snake_case)]
    fn adds<'py>(
        &self,
        py: Python<'py>,
        R: &Bound<'py, PyAny>,
        t: &Bound<'py, PyAny>,
        gt_R: &Bound<'py, PyAny>,
        gt_t: &Bound<'py, PyAny>,
        obj_ids: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let b = convert::int_ids(obj_ids, "obj_ids")?.len();
        let models = self.model_indices(obj_ids, b)?;
        let (rs, ts) = (convert::matrices(R, "R", b)?, convert::vectors(t, "t", b)?);
        let (gr, gt) = (
            convert::matrices(gt_R, "gt_R", b)?,
            convert::vectors(gt_t, "gt_t", b)?,
        );
        let lib = &self.library;
        let errors: Vec<f32> = py.detach(|| {
            (0..b)
                .map(|i| {
                    let est = Pose::from_row_major(rs[i], ts[i]);
                    let truth = Pose::from_row_major(gr[i], gt[i]);
                    lib.models[models[i]].add_s(&est, &truth)
                })
                .collect()
        });
        array(py, errors, &[b])
    }

    /// Scores poses with the certificates of observable correctness (docs/ARCHITECTURE.md §6; `params` kind
    /// "depth": the depth certificate, which needs `depth`).
    #[pyo3(signature = (R, t, points, masks, K, obj_ids, params = None, depth = None))]
    #[allow(non_snake_case)]
    fn certify<'py>(
        &self,
        py: Python<'py>,
        R: &Bound<'py, PyAny>,
        t: &Bound<'py, PyAny>,
        points: &Bound<'py, PyAny>,
        masks: &Bound<'py, PyAny>,
        K: &Bound<'py, PyAny>,
        obj_ids: &Bound<'py, PyAny>,
        params: Option<&Bound<'py, PyAny>>,
        depth: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let points = convert::point_sets(points, "points")?;
        let b = points.len();
        let rs = convert::matrices(R, "R", b)?;
        let ts = convert::vectors(t, "t", b)?;
        let masks = convert::masks(masks, "masks", b)?;
        let cameras = convert::cameras(K, "K", &masks)?;
        let models = self.model_indices(obj_ids, b)?;
        let mut certificate: Vec<CertificateParams> = self.certificate_params(params, "params")?;
        Self::warn_other_kind(params, "params", &certificate)?;
        let depth = match depth.filter(|d| !d.is_none()) {
            Some(d) => Some(convert::depth_maps(d, "depth", &masks)?),
            None => None,
        };
        if depth.is_none() && certificate.iter().any(|c| c.kind == CertificateKind::Depth) {
            return Err(value_error(
                "depth: the depth certificate (params kind = \"depth\") needs the observed depth images",
            ));
        }
        let uses_depth = certificate.iter().any(|c| c.kind == CertificateKind::Depth);
        let noise = match &depth {
            Some(d) if uses_depth => {
                let views: Vec<_> = d.iter().zip(&cameras).map(|(d, c)| (d, *c)).collect();
                resolve_auto_noise(&mut certificate, &views)
            }
            _ => None,
        };
        let mut batch = CertificateBatch::new();
        for i in 0..b {
            let pose = Pose::from_row_major(rs[i], ts[i]);
            pose.validate(&format!("pose {i}")).map_err(to_py)?;
            batch.push(models[i], pose, cameras[i], masks[i].region(), &points[i]);
            if let Some(d) = &depth {
                batch.with_depth(d[i].clone());
            }
        }
        let certs = py
            .detach(|| self.backend.certify(&self.library, &certificate, &batch))
            .map_err(to_py)?;
        let d = PyDict::new(py);
        put_certificates(&d, &certs)?;
        put_noise(&d, noise.as_ref())?;
        Ok(d)
    }

    /// One training step of ensemble self-training (docs/ARCHITECTURE.md §12); `method` corrects each
    /// estimate as `correct` does, `depth` (per observation, mm) feeds the depth certificate
    /// (`certificate={"kind": "depth"}`) and multistart's depth check.
    #[pyo3(signature = (points, masks, K, obj_ids, estimates, rule = "straight_through",
                        weight = 1.0, corrector = None, certificate = None,
                        method = "robust", depth = None, pseudo_label = 0.0,
                        pseudo_label_pick = "first", turns = 0.0))]
    #[allow(non_snake_case)]
    fn training_step<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
        masks: &Bound<'py, PyAny>,
        K: &Bound<'py, PyAny>,
        obj_ids: &Bound<'py, PyAny>,
        estimates: &Bound<'py, PyAny>,
        rule: &str,
        weight: f64,
        corrector: Option<&Bound<'py, PyAny>>,
        certificate: Option<&Bound<'py, PyAny>>,
        method: &str,
        depth: Option<&Bound<'py, PyAny>>,
        pseudo_label: f64,
        pseudo_label_pick: &str,
        turns: f64,
    ) -> PyResult<Bound<'py, PyList>> {
        let (batch, inputs, corrector, certificate, tp) = self.training_inputs(
            points,
            masks,
            K,
            obj_ids,
            estimates,
            (rule, weight, pseudo_label, pseudo_label_pick, turns),
            corrector,
            certificate,
            method,
            depth,
        )?;
        let lib = &self.library;
        let b = batch.len();
        let step = py
            .detach(|| training_step(&*self.backend, lib, &corrector, &certificate, &batch, &tp))
            .map_err(to_py)?;
        let out = PyList::empty(py);
        for (k, row) in step.estimates.iter().enumerate() {
            let d = PyDict::new(py);
            let f = |g: fn(&certipose::training::EstimateStep) -> f32| {
                row.iter().map(g).collect::<Vec<f32>>()
            };
            d.set_item("loss", array(py, f(|e| e.loss), &[b])?)?;
            d.set_item("loss_self", array(py, f(|e| e.loss_self), &[b])?)?;
            d.set_item("loss_sup", array(py, f(|e| e.loss_sup), &[b])?)?;
            d.set_item(
                "loss_correction",
                array(py, f(|e| e.loss_correction), &[b])?,
            )?;
            d.set_item("loss_pseudo", array(py, f(|e| e.loss_pseudo), &[b])?)?;
            let certs: Vec<Certificate> = row.iter().map(|e| e.certificate).collect();
            put_certificates(&d, &certs)?;
            let poses: Vec<Pose> = row.iter().map(|e| e.correction.pose).collect();
            put_poses(&d, &poses)?;
            let corrected: Vec<Vec<Vec3>> =
                row.iter().map(|e| e.correction.keypoints.clone()).collect();
            d.set_item("keypoints", keypoint_output(py, &corrected)?)?;
            let delta: Vec<Vec<Vec3>> = row.iter().map(|e| e.delta.clone()).collect();
            d.set_item("delta", keypoint_output(py, &delta)?)?;
            d.set_item("objective", array(py, f(|e| e.correction.objective), &[b])?)?;
            d.set_item(
                "iterations",
                array(
                    py,
                    row.iter().map(|e| e.correction.iterations).collect(),
                    &[b],
                )?,
            )?;
            if inputs[k][0].is_pose() {
                let mut gr = Vec::with_capacity(9 * b);
                let mut gt = Vec::with_capacity(3 * b);
                for e in row {
                    let (r, t) = e.grad_pose.expect("pose estimates have a pose gradient");
                    gr.extend(r.transpose().to_cols_array());
                    gt.extend(t.to_array());
                }
                d.set_item("grad_R", array(py, gr, &[b, 3, 3])?)?;
                d.set_item("grad_t", array(py, gt, &[b, 3])?)?;
            } else {
                let g: Vec<Vec<Vec3>> = row.iter().map(|e| e.grad_keypoints.clone()).collect();
                d.set_item("grad_keypoints", keypoint_output(py, &g)?)?;
            }
            out.append(d)?;
        }
        Ok(out)
    }
}

impl Engine {
    /// The converted and checked inputs of a training step.
    #[allow(non_snake_case, clippy::type_complexity)]
    fn training_inputs(
        &self,
        points: &Bound<'_, PyAny>,
        masks: &Bound<'_, PyAny>,
        K: &Bound<'_, PyAny>,
        obj_ids: &Bound<'_, PyAny>,
        estimates: &Bound<'_, PyAny>,
        (rule, weight, pseudo_label, pick, turns): (&str, f64, f64, &str, f64),
        corrector: Option<&Bound<'_, PyAny>>,
        certificate: Option<&Bound<'_, PyAny>>,
        method: &str,
        depth: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<(
        TrainingBatch,
        Vec<Vec<EstimateInput>>,
        Vec<CorrectorParams>,
        Vec<CertificateParams>,
        TrainingParams,
    )> {
        let rule = GradientRule::parse(rule).map_err(to_py)?;
        let pseudo_label_pick = PseudoLabelPick::parse(pick).map_err(to_py)?;
        let method: Method = method
            .parse()
            .map_err(|e: String| value_error(format!("method: {e}")))?;
        for (name, value, symbol) in [("weight", weight, "λ"), ("pseudo_label", pseudo_label, "ν")]
        {
            if !(value.is_finite() && value >= 0.0) {
                return Err(value_error(format!(
                    "{name}: {value} is out of range ({symbol} ≥ 0)"
                )));
            }
        }
        let points = convert::point_sets(points, "points")?;
        let b = points.len();
        let masks = convert::masks(masks, "masks", b)?;
        let cameras = convert::cameras(K, "K", &masks)?;
        let models = self.model_indices(obj_ids, b)?;
        let lib = &self.library;
        let corrector: Vec<CorrectorParams> = self.corrector_params(corrector, "corrector")?;
        let mut certificate: Vec<CertificateParams> =
            self.certificate_params(certificate, "certificate")?;
        let depth = match depth.filter(|d| !d.is_none()) {
            Some(d) => Some(convert::depth_maps(d, "depth", &masks)?),
            None => None,
        };
        let uses_depth = certificate.iter().any(|c| c.kind == CertificateKind::Depth);
        match &depth {
            None if uses_depth => {
                return Err(value_error(
                    "depth: the depth certificate (certificate kind = \"depth\") needs the observed depth images",
                ))
            }
            Some(d) if uses_depth || method == Method::Multistart => {
                let views: Vec<_> = d.iter().zip(&cameras).map(|(d, c)| (d, *c)).collect();
                resolve_auto_noise(&mut certificate, &views);
            }
            _ => {}
        }
        let inputs = self.estimates(estimates, &models, b)?;
        let mut batch = TrainingBatch::new(inputs.len());
        for o in 0..b {
            let ests = inputs.iter().map(|e| e[o].clone()).collect();
            batch
                .push(
                    lib,
                    models[o],
                    cameras[o],
                    masks[o].region(),
                    &points[o],
                    ests,
                )
                .map_err(to_py)?;
            if let Some(d) = &depth {
                batch.with_depth(d[o].clone());
            }
        }
        let tp = TrainingParams {
            rule,
            method,
            weight: weight as f32,
            pseudo_label: pseudo_label as f32,
            pseudo_label_pick,
            turns: turns as f32,
        };
        Ok((batch, inputs, corrector, certificate, tp))
    }

    /// `estimates[k][o]` from a list of dicts `{"keypoints": (B,N,3)}` or `{"R", "t"}`.
    fn estimates(
        &self,
        obj: &Bound<'_, PyAny>,
        models: &[usize],
        b: usize,
    ) -> PyResult<Vec<Vec<EstimateInput>>> {
        let list = obj
            .cast::<PyList>()
            .map_err(|_| value_error("estimates: expected a list of dicts, one per estimator"))?;
        if list.is_empty() {
            return Err(value_error("estimates: no estimators (empty list)"));
        }
        let mut out = Vec::with_capacity(list.len());
        for (k, item) in list.iter().enumerate() {
            let field = format!("estimates[{k}]");
            let d = item.cast::<PyDict>().map_err(|_| {
                value_error(format!(
                    "{field}: expected a dict {{\"keypoints\": (B, N, 3)}} or {{\"R\": (B, 3, 3), \"t\": (B, 3)}}"
                ))
            })?;
            let mut keys: Vec<String> = d
                .keys()
                .iter()
                .map(|k| k.str().map(|s| s.to_string()))
                .collect::<PyResult<_>>()?;
            keys.sort();
            let est: Vec<EstimateInput> = match keys.iter().map(|s| s.as_str()).collect::<Vec<_>>()[..] {
                ["keypoints"] => {
                    let f = format!("{field}[\"keypoints\"]");
                    let kp = convert::keypoint_sets(&d.as_any().get_item("keypoints")?, &f, b)?;
                    self.check_keypoints(models, &kp, &f)?;
                    kp.into_iter().map(EstimateInput::Keypoints).collect()
                }
                ["R", "t"] => {
                    let rs = convert::matrices(&d.as_any().get_item("R")?, &format!("{field}[\"R\"]"), b)?;
                    let ts = convert::vectors(&d.as_any().get_item("t")?, &format!("{field}[\"t\"]"), b)?;
                    rs.iter()
                        .zip(&ts)
                        .map(|(r, t)| EstimateInput::Pose(Pose::from_row_major(*r, *t)))
                        .collect()
                }
                _ => {
                    return Err(value_error(format!(
                        "{field}: has keys {keys:?}; expected exactly [\"keypoints\"] or [\"R\", \"t\"]"
                    )))
                }
            };
            out.push(est);
        }
        Ok(out)
    }
}

/// The engine is shared between Python threads: it must stay `Send + Sync`.
const _: fn() = || {
    fn check<T: Send + Sync>() {}
    check::<Engine>();
};
