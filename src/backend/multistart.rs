//! The multi-start corrector's stages as backend batches ([`crate::corrector::multistart`]
//! explains the method): one corrector batch of every start of every instance, one of the
//! winners on all points, then one nearest-neighbour batch per TLS refinement step over the
//! instances still moving. The same code drives the GPU and the CPU backend, so the two agree
//! as far as their corrector and nearest-neighbour kernels do.

use glam::Vec3;

use super::Backend;
use crate::batch::CorrectionBatch;
use crate::corrector::multistart::{
    best_start, best_starts, rotate_about_centroid, settled, strided_subsample, tls_step,
    MultistartParams,
};
use crate::corrector::{Correction, CorrectorParams};
use crate::error::Result;
use crate::gpu::nn::{NnBatch, Samples};
use crate::model::ModelLibrary;
use crate::nn::NnMethod;

/// Corrects every instance of `batch` with the multi-start corrector; `base[m]` are model
/// `m`'s corrector parameters (κ, θ; the stages set their own schedules and truncations).
/// `iterations` and `pairs` of a result add up all its stages; `objective` and `converged`
/// are the converge stage's, `inlier_fraction` that of the final TLS step.
pub fn correct_multistart(
    backend: &dyn Backend,
    library: &ModelLibrary,
    base: &[CorrectorParams],
    params: &MultistartParams,
    batch: &CorrectionBatch,
) -> Result<Vec<Correction>> {
    params.validate("multistart corrector")?;
    let n = batch.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    let rotations = params.rotations();
    let h_count = rotations.len();

    // Probe, first round: every start of every instance on a subsample of its points.
    let subsets: Vec<Vec<Vec3>> = (0..n)
        .map(|i| strided_subsample(batch.points_of(i), params.probe_points))
        .collect();
    let mut screen = CorrectionBatch::new();
    for r in &rotations {
        for (i, points) in subsets.iter().enumerate() {
            let start = rotate_about_centroid(batch.keypoints_of(i), *r);
            screen.push(library, batch.model[i] as usize, points, &start)?;
        }
    }
    let round = |iterations: u32| -> Vec<CorrectorParams> {
        base.iter().map(|p| params.probe(p, iterations)).collect()
    };
    let screened = backend.correct(library, &round(params.screen_iterations), &screen)?;
    let mut spent: Vec<(u32, u64)> = vec![(0, 0); n];
    for (j, c) in screened.iter().enumerate() {
        spent[j % n].0 += c.iterations;
        spent[j % n].1 += c.pairs;
    }

    // Second round: the `keep` best starts of each instance continue.
    let keep = params.keep.min(h_count);
    let mut probe = CorrectionBatch::new();
    for (i, points) in subsets.iter().enumerate() {
        let objectives: Vec<f32> = (0..h_count)
            .map(|h| screened[h * n + i].objective)
            .collect();
        for h in best_starts(&objectives, keep) {
            let from = &screened[h * n + i].keypoints;
            probe.push(library, batch.model[i] as usize, points, from)?;
        }
    }
    let probed = backend.correct(library, &round(params.probe_iterations), &probe)?;

    // Converge: each instance's best start on all its points.
    let mut winners = CorrectionBatch::new();
    for i in 0..n {
        let tried = &probed[i * keep..(i + 1) * keep];
        let objectives: Vec<f32> = tried.iter().map(|c| c.objective).collect();
        let best = &tried[best_start(&objectives)];
        for c in tried {
            spent[i].0 += c.iterations;
            spent[i].1 += c.pairs;
        }
        winners.push(
            library,
            batch.model[i] as usize,
            batch.points_of(i),
            &best.keypoints,
        )?;
    }
    let converge_params: Vec<CorrectorParams> = base.iter().map(|p| params.converge(p)).collect();
    let mut out = backend.correct(library, &converge_params, &winners)?;

    // TLS refinement against the certificate samples, the instances still moving per step.
    let mut active: Vec<usize> = (0..n).collect();
    let mut inliers: Vec<Option<f32>> = vec![None; n];
    for _ in 0..params.tls_iterations {
        if active.is_empty() {
            break;
        }
        let mut nn = NnBatch::new();
        for &i in &active {
            let m = batch.model[i] as usize;
            nn.push(
                m,
                out[i].pose,
                params.tls_c,
                NnMethod::Auto,
                batch.points_of(i),
            );
        }
        let nearest = backend.nearest(library, &nn, Samples::Certificate)?;
        let mut offset = 0;
        let mut still = Vec::new();
        for (j, &i) in active.iter().enumerate() {
            let points = nn.points_of(j);
            let found = &nearest[offset..offset + points.len()];
            offset += points.len();
            let model = &library.models[batch.model[i] as usize];
            let pairs: Vec<_> = found.iter().map(|(nn, _)| *nn).collect();
            spent[i].1 += found.iter().map(|(_, p)| p).sum::<u64>();
            spent[i].0 += 1;
            let (pose, count) = tls_step(model, points, &pairs, params.tls_c);
            inliers[i] = Some(count as f32 / points.len() as f32);
            let Some(pose) = pose else { continue };
            let done = settled(model, &out[i].pose, &pose);
            out[i].pose = pose;
            if !done {
                still.push(i);
            }
        }
        active = still;
    }
    for (i, c) in out.iter_mut().enumerate() {
        let model = &library.models[batch.model[i] as usize];
        c.keypoints = model
            .keypoints
            .iter()
            .map(|b| c.pose.transform_point(*b))
            .collect::<Vec<Vec3>>();
        c.iterations += spent[i].0;
        c.pairs += spent[i].1;
        if let Some(f) = inliers[i] {
            c.inlier_fraction = f;
        }
    }
    Ok(out)
}
