//! The one way an estimate is corrected: `certipose correct`, the Python `Engine.correct` and
//! the corrector experiment all call [`correct`] with a batch of [`Instance`]s and the
//! [`Settings`] of the run, and get the same poses for the same inputs.
//!
//! Per method:
//! - `naive`: Kabsch of the detected keypoints ỹ onto the model's keypoints;
//! - `icp`: Naive, then point-to-point ICP against the observed points (CPU, parallel over
//!   instances);
//! - `robust` / `nonrobust`: the corrector on the backend (the method sets the corrector's
//!   `robust` flag, whatever the parameters say);
//! - `multistart`: the multi-start corrector on the backend; where every instance carries its
//!   [`View`] (camera, mask, depth image), its hypotheses are checked against the depth image
//!   with the depth certificate ([`DepthCheck`]): the cascade and the depth-checked alternates.
//!   Without views it runs unchecked. On the CPU backend the instances go one per rayon task,
//!   each through its own stages (the same results as the batched stages the GPU runs).

use std::sync::Arc;

use glam::Vec3;
use rayon::prelude::*;

use crate::backend::Backend;
use crate::batch::{CertificateBatch, CorrectionBatch};
use crate::certificate::{Certificate, CertificateKind, CertificateParams};
use crate::corrector::{
    icp, keypoints_from_pose, naive_pose, Correction, CorrectorParams, IcpParams, Method,
};
use crate::error::Result;
use crate::math::Pose;
use crate::model::ModelLibrary;
use crate::multistart::{correct_multistart_checked, MultistartParams, PoseCheck};
use crate::scene::{Camera, DepthMap, MaskRegion};

/// What the depth check needs of an instance's observation.
#[derive(Clone, Debug)]
pub struct View {
    pub camera: Camera,
    /// The detected mask over the full image.
    pub mask: MaskRegion,
    /// The observed depth of the instance's image, mm (0 = missing).
    pub depth: Arc<DepthMap>,
}

/// One estimate to correct: the model, its observed points and detected keypoints ỹ (camera
/// frame, mm; for a pose-only estimator, the model's keypoints at its pose).
#[derive(Clone, Copy, Debug)]
pub struct Instance<'a> {
    /// Index into [`ModelLibrary::models`].
    pub model: usize,
    pub points: &'a [Vec3],
    pub keypoints: &'a [Vec3],
    /// The observation for the multi-start corrector's depth check (`None`: unchecked).
    pub view: Option<&'a View>,
}

/// How a batch is corrected; the parameter slices are indexed by model.
#[derive(Clone, Copy, Debug)]
pub struct Settings<'a> {
    pub method: Method,
    pub corrector: &'a [CorrectorParams],
    /// The certificate parameters the depth check starts from (its kind is set to `depth`).
    pub certificate: &'a [CertificateParams],
    pub multistart: &'a MultistartParams,
    pub icp: &'a IcpParams,
}

/// Corrects every instance of `instances` by `settings.method` on `backend` (see the module
/// docs); results in input order. For Naive and ICP the corrected keypoints are the model's
/// keypoints at the pose, the objective and inlier fraction NaN, the iterations 0
/// ([`Method::runs_corrector`] tells them apart).
pub fn correct(
    backend: &dyn Backend,
    library: &ModelLibrary,
    settings: &Settings<'_>,
    instances: &[Instance<'_>],
) -> Result<Vec<Correction>> {
    let baseline = |pose: Pose, model: usize| Correction {
        keypoints: keypoints_from_pose(&library.models[model], &pose),
        diverged: !pose.is_finite(),
        pose,
        objective: f32::NAN,
        iterations: 0,
        converged: true,
        inlier_fraction: f32::NAN,
        pairs: 0,
    };
    // The multi-start corrector's stages are batches with a barrier after each: on the CPU
    // the instances go one per task instead, each through its own stages, so that a thread
    // done with its share of a stage takes the next instance rather than wait (the same
    // poses: every stage computes each item on its own). A batch is checked only where every
    // instance has its view ([`DepthCheck::new`]), alone as batched.
    if settings.method == Method::Multistart
        && backend.kind() == crate::backend::BackendKind::Cpu
        && instances.len() > 1
    {
        let checked = instances.iter().all(|p| p.view.is_some());
        return instances
            .par_iter()
            .map(|p| {
                let alone = Instance {
                    view: p.view.filter(|_| checked),
                    ..*p
                };
                Ok(correct(backend, library, settings, &[alone])?.remove(0))
            })
            .collect();
    }
    let mut out = match settings.method {
        Method::Naive => instances
            .iter()
            .map(|p| baseline(naive_pose(&library.models[p.model], p.keypoints), p.model))
            .collect(),
        Method::Icp => instances
            .par_iter()
            .map(|p| {
                let m = &library.models[p.model];
                let init = naive_pose(m, p.keypoints);
                baseline(icp(m, p.points, init, settings.icp), p.model)
            })
            .collect(),
        Method::Robust | Method::Nonrobust | Method::Multistart => {
            let mut batch = CorrectionBatch::new();
            for p in instances {
                batch.push(library, p.model, p.points, p.keypoints)?;
            }
            let corrector: Vec<CorrectorParams> = settings
                .corrector
                .iter()
                .map(|c| CorrectorParams {
                    robust: settings.method != Method::Nonrobust,
                    ..*c
                })
                .collect();
            if settings.method == Method::Multistart {
                let check = DepthCheck::new(instances, library, backend, settings.certificate);
                let check = check.as_ref().map(|c| c as &dyn PoseCheck);
                correct_multistart_checked(
                    backend,
                    library,
                    &corrector,
                    settings.multistart,
                    &batch,
                    check,
                )?
            } else {
                backend.correct(library, &corrector, &batch)?
            }
        }
    };
    // A diverged run keeps the estimate's input pose (and says so in `diverged`).
    for (c, p) in out.iter_mut().zip(instances) {
        if c.diverged {
            c.keypoints = p.keypoints.to_vec();
            c.pose = naive_pose(&library.models[p.model], p.keypoints);
            c.converged = false;
        }
    }
    Ok(out)
}

/// The multi-start corrector's choice among its hypotheses: the depth certificate of a
/// candidate pose against the instance's depth image, whichever certificate the run reports.
pub struct DepthCheck<'a> {
    views: Vec<&'a View>,
    points: Vec<&'a [Vec3]>,
    models: Vec<usize>,
    library: &'a ModelLibrary,
    backend: &'a dyn Backend,
    params: Vec<CertificateParams>,
}

impl<'a> DepthCheck<'a> {
    /// The check over `instances`, or `None` unless every one of them has a [`View`].
    pub fn new(
        instances: &[Instance<'a>],
        library: &'a ModelLibrary,
        backend: &'a dyn Backend,
        certificate: &[CertificateParams],
    ) -> Option<Self> {
        let views: Option<Vec<&View>> = instances.iter().map(|p| p.view).collect();
        Some(DepthCheck {
            views: views?,
            points: instances.iter().map(|p| p.points).collect(),
            models: instances.iter().map(|p| p.model).collect(),
            library,
            backend,
            params: certificate
                .iter()
                .map(|c| CertificateParams {
                    kind: CertificateKind::Depth,
                    ..*c
                })
                .collect(),
        })
    }

    fn certify(
        &self,
        candidates: &[(usize, Pose)],
        params: &[CertificateParams],
    ) -> Result<Vec<Certificate>> {
        let mut batch = CertificateBatch::new();
        for &(i, pose) in candidates {
            let v = self.views[i];
            batch.push(
                self.models[i],
                pose,
                v.camera,
                v.mask.clone(),
                self.points[i],
            );
            batch.with_depth(v.depth.clone());
        }
        self.backend.certify(self.library, params, &batch)
    }
}

impl PoseCheck for DepthCheck<'_> {
    fn check(&self, candidates: &[(usize, Pose)]) -> Result<Vec<bool>> {
        let certs = self.certify(candidates, &self.params)?;
        Ok(certs.iter().map(|c| c.oc).collect())
    }

    /// The depth agreement fraction times the share of the mask explained, at depth ε `eps`.
    fn score(&self, candidates: &[(usize, Pose)], eps: f32) -> Result<Vec<f32>> {
        let params: Vec<CertificateParams> = self
            .params
            .iter()
            .map(|c| CertificateParams {
                depth_eps: eps,
                ..*c
            })
            .collect();
        let certs = self.certify(candidates, &params)?;
        Ok(certs.iter().map(|c| c.frac3d * c.ratio2d).collect())
    }

    /// The depth certificate at the run's own parameters: the agreement fraction times the
    /// share of the mask explained, where it passes.
    fn agreement(&self, candidates: &[(usize, Pose)]) -> Result<Vec<Option<f32>>> {
        let certs = self.certify(candidates, &self.params)?;
        Ok(certs
            .iter()
            .map(|c| c.oc.then_some(c.frac3d * c.ratio2d))
            .collect())
    }
}
