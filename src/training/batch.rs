//! The input of a training step: observations (points, mask, camera, model) and, per
//! estimator, one estimate of each observation.

use std::sync::Arc;

use glam::Vec3;

use crate::batch::Csr;
use crate::corrector::solve::check_problem;
use crate::error::{Error, Result};
use crate::math::Pose;
use crate::model::{CadModel, ModelLibrary};
use crate::scene::{Camera, DepthMap, MaskRegion};

/// What one estimator outputs for one observation (camera frame, mm).
#[derive(Clone, Debug, PartialEq)]
pub enum EstimateInput {
    /// Detected keypoints ỹ (N×3), in the model's keypoint order.
    Keypoints(Vec<Vec3>),
    /// A pose-only estimate T̃; its keypoints are ỹ = R̃ b + t̃ (paper eq. kp-from-pose).
    /// R̃ need not be orthonormal: the keypoints are linear in it and the gradient is taken
    /// with respect to its nine entries.
    Pose(Pose),
}

impl EstimateInput {
    /// ỹ in mm.
    pub fn keypoints(&self, model: &CadModel) -> Vec<Vec3> {
        match self {
            EstimateInput::Keypoints(k) => k.clone(),
            EstimateInput::Pose(p) => model
                .keypoints
                .iter()
                .map(|b| p.transform_point(*b))
                .collect(),
        }
    }

    pub fn is_pose(&self) -> bool {
        matches!(self, EstimateInput::Pose(_))
    }
}

/// Observations × K estimators. `estimates[k][o]` is estimator k's output for observation o;
/// an estimator may mix keypoint and pose outputs across observations.
#[derive(Clone, Debug, Default)]
pub struct TrainingBatch {
    /// Index into [`ModelLibrary::models`], per observation.
    pub model: Vec<u32>,
    pub cameras: Vec<Camera>,
    /// Detected masks, cropped to their bounding boxes.
    pub masks: Vec<MaskRegion>,
    /// Observed points, camera frame, mm.
    pub points: Csr<Vec3>,
    /// The observed depth of each observation's image (shared by its observations), for the
    /// depth certificate and the multi-start corrector's depth check; `None` where not given.
    pub depth: Vec<Option<Arc<DepthMap>>>,
    pub estimates: Vec<Vec<EstimateInput>>,
}

impl TrainingBatch {
    /// An empty batch for `estimators` estimators.
    pub fn new(estimators: usize) -> Self {
        TrainingBatch {
            estimates: vec![Vec::new(); estimators],
            ..Default::default()
        }
    }

    /// Appends an observation with one estimate per estimator, after checking it (points
    /// present and finite, keypoint counts, finite poses). `what` names the observation in
    /// errors (e.g. `"observation 3"`).
    pub fn push(
        &mut self,
        library: &ModelLibrary,
        model: usize,
        camera: Camera,
        mask: MaskRegion,
        points: &[Vec3],
        estimates: Vec<EstimateInput>,
    ) -> Result<()> {
        let what = format!("observation {}", self.len());
        if estimates.len() != self.estimates.len() {
            return Err(Error::invalid(
                what,
                "estimates",
                format!(
                    "{} estimates for {} estimators",
                    estimates.len(),
                    self.estimates.len()
                ),
            ));
        }
        let m = library
            .models
            .get(model)
            .ok_or_else(|| Error::invalid(&what, "model", format!("no model at index {model}")))?;
        if points.iter().any(|p| !p.is_finite()) {
            return Err(Error::invalid(&what, "points", "contains NaN or infinity"));
        }
        for (k, e) in estimates.iter().enumerate() {
            if let EstimateInput::Pose(p) = e {
                if !p.rotation.is_finite() || !p.translation.is_finite() {
                    return Err(Error::invalid(
                        format!("{what}, estimator {k}"),
                        "pose",
                        "contains NaN or infinity",
                    ));
                }
            }
            check_problem(m, points, &e.keypoints(m))
                .map_err(|err| prefix(err, &format!("{what}, estimator {k}")))?;
        }
        self.model.push(model as u32);
        self.cameras.push(camera);
        self.masks.push(mask);
        self.points.push(points);
        self.depth.push(None);
        for (slot, e) in self.estimates.iter_mut().zip(estimates) {
            slot.push(e);
        }
        Ok(())
    }

    /// Sets the observed depth of the last observation pushed.
    pub fn with_depth(&mut self, depth: Arc<DepthMap>) {
        if let Some(slot) = self.depth.last_mut() {
            *slot = Some(depth);
        }
    }

    /// Observations.
    pub fn len(&self) -> usize {
        self.model.len()
    }

    pub fn is_empty(&self) -> bool {
        self.model.is_empty()
    }

    /// K.
    pub fn estimators(&self) -> usize {
        self.estimates.len()
    }

    pub fn points_of(&self, o: usize) -> &[Vec3] {
        self.points.row(o)
    }

    /// The first `n` observations (all of them when there are fewer).
    pub fn take(&self, n: usize) -> TrainingBatch {
        let n = n.min(self.len());
        let mut points = Csr::default();
        for o in 0..n {
            points.push(self.points_of(o));
        }
        TrainingBatch {
            model: self.model[..n].to_vec(),
            cameras: self.cameras[..n].to_vec(),
            masks: self.masks[..n].to_vec(),
            points,
            depth: self.depth[..n].to_vec(),
            estimates: self.estimates.iter().map(|e| e[..n].to_vec()).collect(),
        }
    }
}

/// Puts `who` in front of an [`Error::Invalid`]'s object.
fn prefix(err: Error, who: &str) -> Error {
    match err {
        Error::Invalid {
            what,
            field,
            message,
        } => Error::Invalid {
            what: format!("{who} ({what})"),
            field,
            message,
        },
        e => e,
    }
}
