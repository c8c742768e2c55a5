//! The corrector's accelerated gradient descent (docs/ARCHITECTURE.md §5). CPU twin of the iteration loop of
//! `shaders/corrector.wgsl`: same update, same stopping rule, same outputs.
//!
//! ```text
//! Δ = 0, y_prev = 0, F_prev = ∞
//! loop: evaluate F, ∇F at Δ
//!       stop if |F − F_prev| ≤ tol (stopping rule) or `max_iterations` updates were made
//!       y_new = Δ − lr ∇F;  Δ = y_new + γ (y_new − y_prev);  y_prev = y_new;  F_prev = F
//! ```
//!
//! An instance that stops keeps its Δ (deliberate deviation from the authors' batch loop, where
//! converged instances drift with momentum until the whole batch stops): a result never depends
//! on what else is in the batch. The reported objective is F at the returned Δ.

use glam::Vec3;

use super::objective::{evaluate, PointLoop};
use super::params::CorrectorParams;
use crate::error::{Error, Result};
use crate::math::isa::{self, Isa};
use crate::math::{kabsch, Pose};
use crate::model::CadModel;

/// Output of the corrector for one (observation, estimate).
#[derive(Clone, Debug, PartialEq)]
pub struct Correction {
    /// Corrected keypoints ŷ = ỹ + Δ (camera frame, mm).
    pub keypoints: Vec<Vec3>,
    /// T̂ = Kabsch(b → ŷ), mm.
    pub pose: Pose,
    /// F at the returned Δ.
    pub objective: f32,
    /// Gradient steps taken.
    pub iterations: u32,
    /// Whether the stopping rule fired before `max_iterations`.
    pub converged: bool,
    /// Fraction of observed points within c̄ of the posed samples at T̂.
    pub inlier_fraction: f32,
    /// Distance evaluations spent.
    pub pairs: u64,
    /// The run diverged ([`diverged`]): the pose is not to be trusted; [`crate::correction::correct`]
    /// returns the input pose instead, and a diverged estimate is never certified.
    pub diverged: bool,
}

/// How far the final objective may rise above the starting one before the run counts as
/// diverged. Gradient descent with the default step (and with every step in the tests and
/// benchmarks) ends below its start; a step size too large makes F grow geometrically (lr 0.2:
/// F ≈ 1e13 from 1e-2), so any factor between the two works. 10 leaves room for momentum's
/// overshoot on short runs.
pub const DIVERGENCE_FACTOR: f32 = 10.0;

/// The divergence rule, the same for the CPU corrector and the GPU kernel's output: a
/// non-finite final objective, pose or keypoint, or a final objective above
/// [`DIVERGENCE_FACTOR`] times the objective at Δ = 0 (`initial`).
pub fn diverged(initial: f32, objective: f32, pose: &Pose, keypoints: &[Vec3]) -> bool {
    !objective.is_finite()
        || !pose.is_finite()
        || keypoints.iter().any(|y| !y.is_finite())
        || objective > DIVERGENCE_FACTOR * initial
}

/// Checks the inputs the corrector cannot work without.
pub fn check_problem(model: &CadModel, points: &[Vec3], keypoints: &[Vec3]) -> Result<()> {
    let what = format!("obj_id {}", model.id);
    if points.is_empty() {
        return Err(Error::invalid(
            what,
            "points",
            "the observation has no points with depth",
        ));
    }
    if keypoints.len() != model.keypoints.len() {
        return Err(Error::invalid(
            what,
            "keypoints",
            format!(
                "estimate has {} keypoints, the model has {}",
                keypoints.len(),
                model.keypoints.len()
            ),
        ));
    }
    if keypoints.iter().any(|k| !k.is_finite()) {
        return Err(Error::invalid(
            what,
            "keypoints",
            "contains NaN or infinity",
        ));
    }
    Ok(())
}

/// Corrects the detected keypoints `y_tilde` (camera frame, mm) of one instance of `model`
/// against the observed `points` (camera frame, mm), compiled for the widest instruction set this
/// CPU runs ([`isa::detected`]; every instruction set returns the same bits).
pub fn correct(
    model: &CadModel,
    points: &[Vec3],
    y_tilde: &[Vec3],
    params: &CorrectorParams,
) -> Result<Correction> {
    correct_on(isa::detected(), model, points, y_tilde, params)
}

/// [`correct`] compiled for `isa` (the baseline where this CPU lacks it).
pub fn correct_on(
    isa: Isa,
    model: &CadModel,
    points: &[Vec3],
    y_tilde: &[Vec3],
    params: &CorrectorParams,
) -> Result<Correction> {
    let remember = super::search_memory::enabled();
    correct_remembering(isa, model, points, y_tilde, params, remember).map(|(c, _)| c)
}

/// [`correct_on`] with the eight-lane point loop's search memory on or off (`remember`;
/// [`super::search_memory`]: the same correction either way, but its pair count), and the
/// memory's counts of queries answered from it and searched (zero where the loop is not the
/// eight-lane one or `remember` is off).
pub fn correct_remembering(
    isa: Isa,
    model: &CadModel,
    points: &[Vec3],
    y_tilde: &[Vec3],
    params: &CorrectorParams,
    remember: bool,
) -> Result<(Correction, [u64; 2])> {
    check_problem(model, points, y_tilde)?;
    Ok(isa::with_isa(
        isa,
        #[inline(always)]
        || {
            descend(
                model,
                points,
                y_tilde,
                params,
                PointLoop::chosen_for(isa),
                remember,
            )
        },
    ))
}

/// The descent of [`correct`] on a checked problem. Inlined into each instruction set's copy.
#[inline(always)]
fn descend(
    model: &CadModel,
    points: &[Vec3],
    y_tilde: &[Vec3],
    params: &CorrectorParams,
    how: PointLoop,
    remember: bool,
) -> (Correction, [u64; 2]) {
    let inv_d = 1.0 / model.diameter;
    let x: Vec<Vec3> = points.iter().map(|p| *p * inv_d).collect();
    let y0: Vec<Vec3> = y_tilde.iter().map(|p| *p * inv_d).collect();
    let b = &model.keypoints_normalized;
    let samples = model.sample_index();
    let big_n = b.len();

    let mut delta = vec![Vec3::ZERO; big_n];
    let mut y_prev = vec![Vec3::ZERO; big_n];
    let mut y = y0.clone();
    let mut f_prev = f32::INFINITY;
    let mut pairs = 0u64;
    let mut iterations = 0u32;
    let mut initial = f32::NAN;
    // The eight-lane loop's memory of each point's last search, across this descent's
    // evaluations (the same points in the same grid), started once the keypoints' step falls
    // below `START_STEP` (then most queries keep their answer) and dropped when it answers
    // too few (`KEEP_SHARE`).
    let remembering = remember && how == PointLoop::Blocks8;
    let (mut memory, mut started, mut counts_dropped) = (None, false, [0, 0]);
    let mut step = f32::INFINITY;
    let (eval, converged) = loop {
        if remembering && !started && step < super::search_memory::START_STEP {
            memory = Some(super::search_memory::SearchMemory::new(x.len()));
            started = true;
        }
        let before = memory.as_ref().map_or([0, 0], |m| [m.skipped, m.searched]);
        let eval = evaluate(how, b, samples, &x, &y, params, &mut pairs, memory.as_mut());
        // After the evaluation that fills it, the memory is kept while it answers most
        // queries: below `KEEP_SHARE` it costs more than it saves.
        if before[0] + before[1] > 0 {
            if let Some(m) = &memory {
                let (known, searched) = (m.skipped - before[0], m.searched - before[1]);
                if (known as f64) < super::search_memory::KEEP_SHARE * (known + searched) as f64 {
                    counts_dropped = [m.skipped, m.searched];
                    memory = None;
                }
            }
        }
        if iterations == 0 {
            initial = eval.objective;
        }
        if params.converged(eval.objective, f_prev) {
            break (eval, true);
        }
        if iterations == params.max_iterations {
            break (eval, false);
        }
        step = 0.0;
        for k in 0..big_n {
            let y_new = delta[k] - params.lr * eval.gradient[k];
            delta[k] = y_new + params.momentum * (y_new - y_prev[k]);
            y_prev[k] = y_new;
            let moved = y0[k] + delta[k];
            step = step.max((moved - y[k]).length());
            y[k] = moved;
        }
        f_prev = eval.objective;
        iterations += 1;
    };
    let reg = eval.registration;
    let keypoints: Vec<Vec3> = y.iter().map(|p| *p * model.diameter).collect();
    let pose = Pose::new(reg.rotation, reg.translation * model.diameter);
    let counts = memory.map_or(counts_dropped, |m| [m.skipped, m.searched]);
    let correction = Correction {
        diverged: diverged(initial, eval.objective, &pose, &keypoints),
        keypoints,
        pose,
        objective: eval.objective,
        iterations,
        converged,
        inlier_fraction: eval.inliers as f32 / x.len() as f32,
        pairs,
    };
    (correction, counts)
}

/// The Naive baseline: `T = Kabsch(b → ỹ)` (mm).
pub fn naive_pose(model: &CadModel, y_tilde: &[Vec3]) -> Pose {
    let k = kabsch(&model.keypoints, y_tilde);
    Pose::new(k.rotation, k.translation)
}

/// Hallucinated keypoints of a pose-only estimator: `ỹ = T̃·b` (paper eq. kp-from-pose).
pub fn keypoints_from_pose(model: &CadModel, pose: &Pose) -> Vec<Vec3> {
    model
        .keypoints
        .iter()
        .map(|b| pose.transform_point(*b))
        .collect()
}

/// Paper Prop. 1: the corrector's solution satisfies `∂Δ*/∂ỹ = −I`, so the gradient of a loss
/// with respect to the detected keypoints through the corrected keypoints `ŷ = ỹ + Δ*` is zero,
/// and through Δ* alone it is the negated incoming gradient. Returns `∂L/∂ỹ` given `∂L/∂Δ*`.
pub fn backward_delta(grad_delta: &[Vec3]) -> Vec<Vec3> {
    grad_delta.iter().map(|g| -*g).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backward_through_delta_negates_the_incoming_gradient() {
        let g = [
            Vec3::new(1.0, -2.0, 0.5),
            Vec3::ZERO,
            Vec3::new(-3.0, 4.0, 1e-3),
        ];
        assert_eq!(
            backward_delta(&g),
            vec![
                Vec3::new(-1.0, 2.0, -0.5),
                Vec3::ZERO,
                Vec3::new(3.0, -4.0, -1e-3)
            ]
        );
        assert!(backward_delta(&[]).is_empty());
    }
}
