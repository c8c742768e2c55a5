//! The multi-start corrector's stages as backend batches ([`super`] explains the method): one corrector batch of every start of every instance, one of the
//! winners on (a subsample of) their points, then one nearest-neighbour batch per TLS
//! refinement step over the instances still moving; with a [`PoseCheck`], the winners that fail
//! it are re-run from their next distinct starts and the first one that passes is kept. The same
//! code drives the GPU and the CPU backend, so the two agree as far as their kernels do. Each
//! item of a stage is computed on its own, so an instance gets the same result in any batch:
//! the CPU runs one instance per task (`crate::correction::correct`), the GPU all at once.

use std::borrow::Cow;

use glam::{Mat3, Vec3};

use super::params::MultistartParams;
use super::starts::{
    best_starts, distinct_starts, rotate_about_centroid, settled, strided_subsample,
};
use crate::backend::Backend;
use crate::batch::{CorrectionBatch, NnBatch, Samples};
use crate::corrector::refine::{tls_step, tls_step_plane};
use crate::corrector::{keypoints_from_pose, naive_pose, Correction, CorrectorParams};
use crate::error::Result;
use crate::math::Pose;
use crate::model::turns::near_symmetries;
use crate::model::{CadModel, ModelLibrary};
use crate::nn::NnMethod;

/// Evidence the corrector's objective does not see, to choose among its hypotheses: the
/// pipeline checks candidate poses against the depth image ([`crate::certificate::depth`]).
pub trait PoseCheck {
    /// Whether each `(instance, pose)` is consistent with the instance's observation.
    fn check(&self, candidates: &[(usize, Pose)]) -> Result<Vec<bool>>;

    /// How consistent each `(instance, pose)` is, in [0, 1] (higher is better), with
    /// tolerance `eps`·D: coarse, to rank hypotheses that have not been refined yet.
    fn score(&self, candidates: &[(usize, Pose)], eps: f32) -> Result<Vec<f32>>;

    /// Where each `(instance, pose)` passes [`PoseCheck::check`], how well it agrees with the
    /// observation, in [0, 1] (higher is better); `None` where it fails.
    fn agreement(&self, candidates: &[(usize, Pose)]) -> Result<Vec<Option<f32>>>;
}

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
    correct_multistart_checked(backend, library, base, params, batch, None)
}

/// [`correct_multistart`], and where `check` is given, each winner that fails it is re-run
/// from its next [`MultistartParams::alternates`] distinct starts (by probe objective) and
/// replaced by the first of them that passes (the winner stays when none does); then the
/// result's near-symmetric turns ([`MultistartParams::turns`]).
pub fn correct_multistart_checked(
    backend: &dyn Backend,
    library: &ModelLibrary,
    base: &[CorrectorParams],
    params: &MultistartParams,
    batch: &CorrectionBatch,
    check: Option<&dyn PoseCheck>,
) -> Result<Vec<Correction>> {
    params.validate("multistart corrector")?;
    let mut out = search(backend, library, base, params, batch, check)?;
    if let Some(check) = check.filter(|_| params.turns > 0.0) {
        turn(backend, library, base, params, batch, check, &mut out)?;
    }
    Ok(out)
}

/// The search of [`correct_multistart_checked`] before its turns.
fn search(
    backend: &dyn Backend,
    library: &ModelLibrary,
    base: &[CorrectorParams],
    params: &MultistartParams,
    batch: &CorrectionBatch,
    check: Option<&dyn PoseCheck>,
) -> Result<Vec<Correction>> {
    let n = batch.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    if let Some(check) = check.filter(|_| params.cascade) {
        return cascade(backend, library, base, params, batch, check);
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
    let mut screened = backend.correct(library, &round(params.screen_iterations), &screen)?;
    tame(library, &screen, &mut screened);
    let mut spent: Vec<(u32, u64)> = vec![(0, 0); n];
    for (j, c) in screened.iter().enumerate() {
        spent[j % n].0 += c.iterations;
        spent[j % n].1 += c.pairs;
    }

    // Second round: the `keep` best starts of each instance continue.
    let keep = params.keep.min(h_count);
    let mut probe = CorrectionBatch::new();
    // Each instance's starts by first-round objective, best first.
    let mut by_screen: Vec<Vec<usize>> = Vec::with_capacity(n);
    for (i, points) in subsets.iter().enumerate() {
        let objectives: Vec<f32> = (0..h_count)
            .map(|h| screened[h * n + i].objective)
            .collect();
        let order = best_starts(&objectives, h_count);
        for &h in &order[..keep] {
            let from = &screened[h * n + i].keypoints;
            probe.push(library, batch.model[i] as usize, points, from)?;
        }
        by_screen.push(order);
    }
    let mut probed = backend.correct(library, &round(params.probe_iterations), &probe)?;
    tame(library, &probe, &mut probed);

    // Each instance's hypotheses in order of preference, one per basin: the kept starts by
    // their second-round objective, then the others by their first-round one.
    let ranked: Vec<Vec<&Correction>> = (0..n)
        .map(|i| {
            let tried = &probed[i * keep..(i + 1) * keep];
            for c in tried {
                spent[i].0 += c.iterations;
                spent[i].1 += c.pairs;
            }
            let mut order: Vec<&Correction> =
                best_starts(&tried.iter().map(|c| c.objective).collect::<Vec<_>>(), keep)
                    .into_iter()
                    .map(|k| &tried[k])
                    .collect();
            order.extend(by_screen[i][keep..].iter().map(|&h| &screened[h * n + i]));
            let model = &library.models[batch.model[i] as usize];
            let poses: Vec<Pose> = order.iter().map(|c| c.pose).collect();
            distinct_starts(model.diameter, &poses, params.distinct)
                .into_iter()
                .map(|k| order[k])
                .collect()
        })
        .collect();

    // Converge and refine each instance's best start.
    let winners: Vec<(usize, &[Vec3])> = (0..n)
        .map(|i| (i, ranked[i][0].keypoints.as_slice()))
        .collect();
    let mut out = finish(backend, library, base, params, batch, &winners)?;

    // Where the winner fails the check: its other hypotheses scored against the evidence, the
    // `alternates` best converged and refined, and the first of them that passes kept.
    if let Some(check) = check.filter(|_| params.alternates > 0) {
        let poses: Vec<(usize, Pose)> = out.iter().enumerate().map(|(i, c)| (i, c.pose)).collect();
        let passed = check.check(&poses)?;
        let others: Vec<(usize, &Correction)> = (0..n)
            .filter(|&i| !passed[i])
            .flat_map(|i| ranked[i].iter().skip(1).map(move |c| (i, *c)))
            .collect();
        let scores = check.score(
            &others.iter().map(|(i, c)| (*i, c.pose)).collect::<Vec<_>>(),
            params.score_eps,
        )?;
        // `others` holds each failing instance's hypotheses contiguously, in instance order.
        let mut tries: Vec<(usize, &[Vec3])> = Vec::new();
        let mut offset = 0;
        for i in (0..n).filter(|&i| !passed[i]) {
            let count = ranked[i].len() - 1;
            let mut mine: Vec<(f32, &Correction)> = others[offset..offset + count]
                .iter()
                .zip(&scores[offset..offset + count])
                .map(|((_, c), s)| (*s, *c))
                .collect();
            offset += count;
            // Best score first, NaN last; the sort is stable, so ties keep the objective order.
            mine.sort_by(|a, b| a.0.is_nan().cmp(&b.0.is_nan()).then(b.0.total_cmp(&a.0)));
            tries.extend(
                mine.iter()
                    .take(params.alternates)
                    .map(|(_, c)| (i, c.keypoints.as_slice())),
            );
        }
        if !tries.is_empty() {
            let tried = finish(backend, library, base, params, batch, &tries)?;
            let poses: Vec<(usize, Pose)> = tries
                .iter()
                .zip(&tried)
                .map(|((i, _), c)| (*i, c.pose))
                .collect();
            let passed = check.check(&poses)?;
            let mut replaced = vec![false; n];
            for (((i, _), c), ok) in tries.iter().zip(tried).zip(passed) {
                if ok && !replaced[*i] {
                    replaced[*i] = true;
                    let (iterations, pairs) = (out[*i].iterations, out[*i].pairs);
                    out[*i] = Correction {
                        iterations: iterations + c.iterations,
                        pairs: pairs + c.pairs,
                        ..c
                    };
                } else {
                    spent[*i].0 += c.iterations;
                    spent[*i].1 += c.pairs;
                }
            }
        }
    }

    for (i, c) in out.iter_mut().enumerate() {
        c.iterations += spent[i].0;
        c.pairs += spent[i].1;
    }
    Ok(out)
}

/// Diverged runs of a stage go back to where they started (keypoints and their Kabsch pose,
/// objective +∞, so they rank last) and keep their `diverged` flag: a diverged start loses
/// to the others, and a diverged converge stage marks the instance's result.
fn tame(library: &ModelLibrary, batch: &CorrectionBatch, results: &mut [Correction]) {
    for (j, c) in results.iter_mut().enumerate() {
        if c.diverged {
            let model = &library.models[batch.model[j] as usize];
            c.keypoints = batch.keypoints_of(j).to_vec();
            c.pose = naive_pose(model, &c.keypoints);
            c.objective = f32::INFINITY;
        }
    }
}

/// The converge stage and the TLS refinement of `starts` (instance, keypoints to start from):
/// one result per start, with its iterations and pairs.
fn finish(
    backend: &dyn Backend,
    library: &ModelLibrary,
    base: &[CorrectorParams],
    params: &MultistartParams,
    batch: &CorrectionBatch,
    starts: &[(usize, &[Vec3])],
) -> Result<Vec<Correction>> {
    let mut converge = CorrectionBatch::new();
    for &(i, keypoints) in starts {
        let points = points_at_most(batch, i, params.refine_points);
        converge.push(library, batch.model[i] as usize, &points, keypoints)?;
    }
    let converge_params: Vec<CorrectorParams> = base.iter().map(|p| params.converge(p)).collect();
    let mut out = backend.correct(library, &converge_params, &converge)?;
    tame(library, &converge, &mut out);
    let instances: Vec<usize> = starts.iter().map(|&(i, _)| i).collect();
    refine(backend, library, params, batch, &instances, &mut out)?;
    Ok(out)
}

/// Instance `i`'s points, evenly strided down to at most `n` (0: all of them).
fn points_at_most(batch: &CorrectionBatch, i: usize, n: usize) -> Cow<'_, [Vec3]> {
    match n {
        0 => Cow::Borrowed(batch.points_of(i)),
        n => Cow::Owned(strided_subsample(batch.points_of(i), n)),
    }
}

/// The TLS refinement of `out[j]`, a result for instance `instances[j]` of `batch`, on at most
/// `tls_points` of its points, against the certificate samples, the results still moving per
/// step; then each result's keypoints T̂·b and inlier fraction.
fn refine(
    backend: &dyn Backend,
    library: &ModelLibrary,
    params: &MultistartParams,
    batch: &CorrectionBatch,
    instances: &[usize],
    out: &mut [Correction],
) -> Result<()> {
    let tls_points: Vec<Cow<[Vec3]>> = instances
        .iter()
        .map(|&i| points_at_most(batch, i, params.tls_points))
        .collect();
    let mut active: Vec<usize> = (0..instances.len()).collect();
    let mut inliers: Vec<Option<f32>> = vec![None; instances.len()];
    for _ in 0..params.tls_iterations {
        if active.is_empty() {
            break;
        }
        let mut nn = NnBatch::new();
        for &j in &active {
            let i = instances[j];
            let m = batch.model[i] as usize;
            nn.push(m, out[j].pose, params.tls_c, NnMethod::Auto, &tls_points[j]);
        }
        let nearest = backend.nearest(library, &nn, Samples::Certificate)?;
        let mut offset = 0;
        let mut still = Vec::new();
        for (a, &j) in active.iter().enumerate() {
            let i = instances[j];
            let points = nn.points_of(a);
            let found = &nearest[offset..offset + points.len()];
            offset += points.len();
            let model = &library.models[batch.model[i] as usize];
            let mut pairs: Vec<_> = found.iter().map(|(nn, _)| *nn).collect();
            drop_back_facing(model, params, &out[j].pose, points, &mut pairs);
            out[j].pairs += found.iter().map(|(_, p)| p).sum::<u64>();
            out[j].iterations += 1;
            let (pose, count) = if params.tls_plane {
                tls_step_plane(model, points, &pairs, params.tls_c, &out[j].pose)
            } else {
                tls_step(model, points, &pairs, params.tls_c)
            };
            inliers[j] = Some(count as f32 / points.len() as f32);
            let Some(pose) = pose else { continue };
            let done = settled(model, &out[j].pose, &pose);
            out[j].pose = pose;
            if !done {
                still.push(j);
            }
        }
        active = still;
    }
    for (j, c) in out.iter_mut().enumerate() {
        let model = &library.models[batch.model[instances[j]] as usize];
        c.keypoints = model
            .keypoints
            .iter()
            .map(|b| c.pose.transform_point(*b))
            .collect::<Vec<Vec3>>();
        if let Some(f) = inliers[j] {
            c.inlier_fraction = f;
        }
    }
    Ok(())
}

/// Unpairs the points seen through the model's far side: those whose nearest certificate
/// sample faces away from the camera at `pose` (its triangle's normal makes a cosine above
/// [`MultistartParams::tls_back_facing`] with the viewing ray) and that lie off it mostly
/// along that normal (the offset within `acos(`[`MultistartParams::tls_back_facing_along`]`)`
/// of it). The sensor cannot see such a surface: a point near it belongs to the surface in
/// front, as where depth noise pushes points past the middle of a thin wall and the nearest
/// sample is on its inside, which pulled poses toward the camera. A point beside a back face's
/// edge, off it along the surface, keeps its pair: it is on the visible face next to that edge,
/// and unpairing those cost the box with a handle 1–2 points of AUC on
/// `benches/corrected_from_truth.py`'s sets.
fn drop_back_facing(
    model: &CadModel,
    params: &MultistartParams,
    pose: &Pose,
    points: &[Vec3],
    pairs: &mut [crate::nn::Nearest],
) {
    // 1 leaves every pair in, also where rounding puts a cosine a hair above 1.
    if params.tls_back_facing >= 1.0 {
        return;
    }
    let inv_d = 1.0 / model.diameter;
    let r_t = pose.rotation.transpose();
    // The camera centre in the model frame, in units of D.
    let eye = r_t * -pose.translation * inv_d;
    for (x, nn) in points.iter().zip(pairs.iter_mut()) {
        if nn.item == u32::MAX {
            continue;
        }
        let k = nn.item as usize;
        let q = model.certificate_samples_normalized[k];
        let n = model.certificate_normals[k];
        if n.dot((q - eye).normalize_or_zero()) <= params.tls_back_facing {
            continue;
        }
        let offset = r_t * (*x - pose.translation) * inv_d - q;
        if n.dot(offset).abs() >= params.tls_back_facing_along * offset.length() {
            nn.item = u32::MAX;
        }
    }
}

/// The check first: ỹ alone is probed, converged and refined; the instances whose result passes
/// keep it, the others run the full search (all starts, alternates).
fn cascade(
    backend: &dyn Backend,
    library: &ModelLibrary,
    base: &[CorrectorParams],
    params: &MultistartParams,
    batch: &CorrectionBatch,
    check: &dyn PoseCheck,
) -> Result<Vec<Correction>> {
    let n = batch.len();
    let alone = MultistartParams {
        angles_deg: Vec::new(),
        alternates: 0,
        cascade: false,
        ..params.clone()
    };
    let mut out = search(backend, library, base, &alone, batch, None)?;
    let poses: Vec<(usize, Pose)> = out.iter().enumerate().map(|(i, c)| (i, c.pose)).collect();
    let passed = check.check(&poses)?;
    let mut failed: Vec<usize> = (0..n).filter(|&i| !passed[i]).collect();
    if !failed.is_empty() && params.tls_from_start {
        failed = tls_from_start(backend, library, params, batch, check, &failed, &mut out)?;
    }
    if failed.is_empty() {
        return Ok(out);
    }
    let mut rest = CorrectionBatch::new();
    for &i in &failed {
        rest.push(
            library,
            batch.model[i] as usize,
            batch.points_of(i),
            batch.keypoints_of(i),
        )?;
    }
    let full = MultistartParams {
        cascade: false,
        ..params.clone()
    };
    let sub = Remapped {
        inner: check,
        index: &failed,
    };
    let searched = search(backend, library, base, &full, &rest, Some(&sub))?;
    for (&i, c) in failed.iter().zip(searched) {
        let (iterations, pairs) = (out[i].iterations, out[i].pairs);
        out[i] = Correction {
            iterations: iterations + c.iterations,
            pairs: pairs + c.pairs,
            ..c
        };
    }
    Ok(out)
}

/// [`MultistartParams::tls_from_start`]: the instances `failed` start the TLS refinement at
/// ỹ's own pose; where the result passes `check` it replaces `out[i]` (keeping the objective
/// of ỹ's converge stage, the work added up). Returns the instances that still fail.
fn tls_from_start(
    backend: &dyn Backend,
    library: &ModelLibrary,
    params: &MultistartParams,
    batch: &CorrectionBatch,
    check: &dyn PoseCheck,
    failed: &[usize],
    out: &mut [Correction],
) -> Result<Vec<usize>> {
    let mut tried: Vec<Correction> = failed
        .iter()
        .map(|&i| {
            let model = &library.models[batch.model[i] as usize];
            let keypoints = batch.keypoints_of(i).to_vec();
            Correction {
                pose: naive_pose(model, &keypoints),
                keypoints,
                iterations: 0,
                pairs: 0,
                inlier_fraction: 0.0,
                diverged: false,
                ..out[i].clone()
            }
        })
        .collect();
    refine(backend, library, params, batch, failed, &mut tried)?;
    let poses: Vec<(usize, Pose)> = failed
        .iter()
        .zip(&tried)
        .map(|(&i, c)| (i, c.pose))
        .collect();
    let passed = check.check(&poses)?;
    let mut still = Vec::new();
    for ((&i, c), ok) in failed.iter().zip(tried).zip(passed) {
        let (iterations, pairs) = (out[i].iterations + c.iterations, out[i].pairs + c.pairs);
        if ok {
            out[i] = Correction {
                iterations,
                pairs,
                ..c
            };
        } else {
            out[i].iterations = iterations;
            out[i].pairs = pairs;
            still.push(i);
        }
    }
    Ok(still)
}

/// [`MultistartParams::turns`]: each result of a model with near-symmetries is turned by each
/// of them, every turned pose probed, converged and refined as ỹ is (the cascade's first
/// stage), and the turn the check passes with the highest agreement replaces the result where
/// it agrees better by more than [`MultistartParams::turn_margin`], or where the result fails
/// the check (the result stays on ties and where no turn passes); the work of every turn is
/// added. (Refining only the best-scored turns, or refining them by the TLS stage alone, was
/// cheaper and lost most of the gain: docs/SELF_TRAINING.md.)
fn turn(
    backend: &dyn Backend,
    library: &ModelLibrary,
    base: &[CorrectorParams],
    params: &MultistartParams,
    batch: &CorrectionBatch,
    check: &dyn PoseCheck,
    out: &mut [Correction],
) -> Result<()> {
    let mut turns: Vec<Option<Vec<Mat3>>> = vec![None; library.models.len()];
    let mut starts = CorrectionBatch::new();
    // Per instance with turns: (instance, its first start in `starts`, how many).
    let mut owners: Vec<(usize, usize, usize)> = Vec::new();
    for (i, result) in out.iter().enumerate() {
        let m = batch.model[i] as usize;
        let model = &library.models[m];
        let gs = turns[m].get_or_insert_with(|| near_symmetries(model, params.turns));
        if gs.is_empty() || !result.pose.is_finite() {
            continue;
        }
        owners.push((i, starts.len(), gs.len()));
        for g in gs.iter() {
            let pose = Pose::new(result.pose.rotation * *g, result.pose.translation);
            starts.push(
                library,
                m,
                batch.points_of(i),
                &keypoints_from_pose(model, &pose),
            )?;
        }
    }
    if owners.is_empty() {
        return Ok(());
    }
    let alone = MultistartParams {
        angles_deg: Vec::new(),
        alternates: 0,
        cascade: false,
        ..params.clone()
    };
    let tried = search(backend, library, base, &alone, &starts, None)?;
    // The results first, then every turn, scored in one batch.
    let mut candidates: Vec<(usize, Pose)> =
        owners.iter().map(|&(i, ..)| (i, out[i].pose)).collect();
    for &(i, first, count) in &owners {
        candidates.extend(tried[first..first + count].iter().map(|c| (i, c.pose)));
    }
    let agreement = check.agreement(&candidates)?;
    let (kept, turned) = agreement.split_at(owners.len());
    for (o, &(i, first, count)) in owners.iter().enumerate() {
        // A turn must agree better than the result by `turn_margin`; among turns, the best.
        let mut best = (kept[o].map(|a| a + params.turn_margin), None);
        for k in first..first + count {
            if turned[k].is_some_and(|a| best.0.is_none_or(|b| a > b)) {
                best = (turned[k], Some(k));
            }
        }
        let work = tried[first..first + count]
            .iter()
            .fold((0u32, 0u64), |(it, p), c| (it + c.iterations, p + c.pairs));
        let (iterations, pairs) = (out[i].iterations + work.0, out[i].pairs + work.1);
        if let Some(k) = best.1 {
            out[i] = tried[k].clone();
        }
        out[i].iterations = iterations;
        out[i].pairs = pairs;
    }
    Ok(())
}

/// A check over a sub-batch: instance `j` of it is instance `index[j]` of the whole.
struct Remapped<'a> {
    inner: &'a dyn PoseCheck,
    index: &'a [usize],
}

impl Remapped<'_> {
    fn map(&self, candidates: &[(usize, Pose)]) -> Vec<(usize, Pose)> {
        candidates
            .iter()
            .map(|&(j, p)| (self.index[j], p))
            .collect()
    }
}

impl PoseCheck for Remapped<'_> {
    fn check(&self, candidates: &[(usize, Pose)]) -> Result<Vec<bool>> {
        self.inner.check(&self.map(candidates))
    }

    fn score(&self, candidates: &[(usize, Pose)], eps: f32) -> Result<Vec<f32>> {
        self.inner.score(&self.map(candidates), eps)
    }

    fn agreement(&self, candidates: &[(usize, Pose)]) -> Result<Vec<Option<f32>>> {
        self.inner.agreement(&self.map(candidates))
    }
}
