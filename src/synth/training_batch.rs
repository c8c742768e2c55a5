//! Simulated training batches for tests and benchmarks: rendered views of the library's
//! models (occlusion-free, sensor noise, outliers; [`crate::synth::instance::simulate_instance`]) with
//! one estimate per estimator drawn from the paper's keypoint noise model at that
//! estimator's own σ. A pose-only estimator outputs the Kabsch pose of its noisy keypoints.

use glam::Vec3;

use super::instance::{perturb_keypoints, simulate_instance, SimulationParams};
use crate::corrector::naive_pose;
use crate::error::Result;
use crate::math::{Pose, Rng};
use crate::model::ModelLibrary;
use crate::training::{EstimateInput, TrainingBatch};

/// One simulated estimator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimulatedEstimator {
    /// Outputs a pose instead of keypoints.
    pub pose_only: bool,
    /// Keypoint noise σ (fraction of D), with the perturbation probability of `SimulationParams`.
    pub sigma: f32,
}

/// `observations` views (models in turn) with one estimate per estimator; returns the batch
/// and the true poses.
pub fn simulated_batch(
    library: &ModelLibrary,
    observations: usize,
    estimators: &[SimulatedEstimator],
    sim: &SimulationParams,
    seed: u64,
) -> Result<(TrainingBatch, Vec<Pose>)> {
    let mut batch = TrainingBatch::new(estimators.len());
    let mut truths = Vec::with_capacity(observations);
    for o in 0..observations {
        let m = o % library.models.len();
        let model = &library.models[m];
        let inst = simulate_instance(model, m, sim, Rng::derive(seed, o as u64).next_u64());
        let clean: Vec<Vec3> = model
            .keypoints
            .iter()
            .map(|b| inst.truth.transform_point(*b))
            .collect();
        let mut rng = Rng::derive(seed ^ 0x5eed, o as u64);
        let estimates = estimators
            .iter()
            .map(|e| {
                let kp = perturb_keypoints(
                    &clean,
                    e.sigma,
                    sim.perturb_probability,
                    model.diameter,
                    &mut rng,
                );
                if e.pose_only {
                    EstimateInput::Pose(naive_pose(model, &kp))
                } else {
                    EstimateInput::Keypoints(kp)
                }
            })
            .collect();
        let obs = &inst.observation;
        batch.push(
            library,
            m,
            obs.camera,
            obs.mask.clone(),
            &obs.points,
            estimates,
        )?;
        truths.push(inst.truth);
    }
    Ok((batch, truths))
}
