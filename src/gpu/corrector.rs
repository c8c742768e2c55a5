//! Host side of `shaders/corrector.wgsl`: packs a [`CorrectionBatch`] into chunks, one
//! workgroup per instance, and turns the outputs into [`Correction`]s exactly as the CPU twin
//! (`crate::corrector::correct`) does.

use glam::Vec3;

use super::models::GpuModels;
use super::readback::{output, upload, Staging};
use super::scheduler::{plan_chunks, run_chunks, InFlight};
use super::types::{
    cols_mat3, vec4, CorrectorInstance, CorrectorOutput, FLAG_GRID, FLAG_RELATIVE_STOP, FLAG_ROBUST,
};
use super::GpuContext;
use crate::batch::CorrectionBatch;
use crate::corrector::solve::check_problem;
use crate::corrector::{diverged, Correction, CorrectorParams, StopRule};
use crate::error::{Error, Result};
use crate::math::Pose;
use crate::model::ModelLibrary;
use crate::nn::NnMethod;

/// Most keypoints per model the kernel holds in workgroup memory (`MAX_KP` in the shader).
pub const MAX_KEYPOINTS: usize = 32;

/// Invocations per corrector workgroup (`WG` in the shader).
const WORKGROUP: u64 = 128;

/// Loop iterations one invocation may run on a software adapter. lavapipe stops a shader after
/// 65,535 loop iterations per invocation (all loops together); stay below with a margin.
const SOFTWARE_LOOP_BUDGET: u64 = 60_000;

/// Gradient steps per dispatch for an instance with `n` points and `keypoints` keypoints whose
/// NN search visits at most `candidates` samples per point. On hardware GPUs the whole loop runs in one dispatch; on a
/// software adapter it is split into segments that fit the loop cap (the kernel saves and
/// restores its state between them, so the arithmetic is unchanged).
fn segment_steps(
    software: bool,
    n: u64,
    keypoints: u64,
    candidates: u64,
    max_iterations: u32,
) -> u32 {
    if !software {
        return u32::MAX;
    }
    // Per evaluation: each invocation's share of points times its NN loop, plus invocation
    // 0's loops over the keypoints (Kabsch, objective, update), the SVD sweeps and the
    // reduction.
    let per_step = n.div_ceil(WORKGROUP) * (candidates + 1) + 8 * keypoints + 64;
    let steps = (SOFTWARE_LOOP_BUDGET / per_step.max(1)).max(1);
    if steps > max_iterations as u64 {
        u32::MAX
    } else {
        steps as u32
    }
}

/// Dispatches needed for `steps` gradient steps per segment: every segment but the last makes
/// `steps` steps; the last makes the remaining ones and the final evaluation.
fn segments_for(steps: u32, max_iterations: u32) -> u32 {
    if steps == u32::MAX {
        1
    } else {
        max_iterations / steps + 1
    }
}

/// The kernel's instance record for instance `i` of `batch` (offsets relative to the chunk).
fn instance(
    library: &ModelLibrary,
    params: &CorrectorParams,
    model: u32,
    point_offset: u32,
    point_count: u32,
    keypoint_offset: u32,
    segment_steps: u32,
) -> CorrectorInstance {
    let m = &library.models[model as usize];
    let truncate = params.robust && params.nn == NnMethod::Auto;
    let grid = truncate && m.grid().is_some_and(|g| params.c_bar <= g.radius);
    let mut flags = 0;
    if params.robust {
        flags |= FLAG_ROBUST;
    }
    if grid {
        flags |= FLAG_GRID;
    }
    if params.stop == StopRule::Relative {
        flags |= FLAG_RELATIVE_STOP;
    }
    CorrectorInstance {
        model,
        point_offset,
        point_count,
        keypoint_offset,
        kappa: params.kappa,
        theta: params.theta,
        c_bar: params.c_bar,
        lr: params.lr,
        momentum: params.momentum,
        tolerance: params.tolerance,
        max_iterations: params.max_iterations,
        flags,
        segment_steps,
    }
}

/// Runs the corrector on every instance of `batch`; `params[m]` applies to model `m`.
pub fn correct(
    ctx: &GpuContext,
    models: &GpuModels,
    library: &ModelLibrary,
    params: &[CorrectorParams],
    batch: &CorrectionBatch,
) -> Result<Vec<Correction>> {
    for i in 0..batch.len() {
        let model = &library.models[batch.model[i] as usize];
        check_problem(model, batch.points_of(i), batch.keypoints_of(i))?;
        if model.keypoints.len() > MAX_KEYPOINTS {
            return Err(Error::Limit {
                what: "keypoints per model on the GPU corrector",
                requested: model.keypoints.len() as u64,
                max: MAX_KEYPOINTS as u64,
            });
        }
    }
    let chunks = plan_chunks(batch.len(), 5, &ctx.chunk_limits, |i, b| {
        let n = batch.points_of(i).len() as u64;
        let k = batch.keypoints_of(i).len() as u64;
        b[0] = std::mem::size_of::<CorrectorInstance>() as u64;
        b[1] = 16 * n;
        b[2] = 16 * k;
        b[3] = std::mem::size_of::<CorrectorOutput>() as u64;
        b[4] = 16 * k;
    })?;
    let device = &ctx.device;
    let kernel = &ctx.kernels.corrector;
    let software = ctx.info.device_type == wgpu::DeviceType::Cpu;
    // The longest NN loop per point, per model: a grid's longest list, else every sample.
    let longest_list: Vec<(u64, u64)> = library
        .models
        .iter()
        .map(|m| {
            let grid = m.grid().map_or(0, |g| g.max_list_len() as u64);
            (grid, m.samples_normalized.len() as u64)
        })
        .collect();
    let steps_of = |i: usize| {
        let m = batch.model[i];
        let p = &params[m as usize];
        let grid = instance(library, p, m, 0, 0, 0, 0).flags & FLAG_GRID != 0;
        let (g, all) = longest_list[m as usize];
        let candidates = if grid { g } else { all };
        let (n, k) = (
            batch.points_of(i).len() as u64,
            batch.keypoints_of(i).len() as u64,
        );
        segment_steps(software, n, k, candidates, p.max_iterations)
    };
    let submit = |range: std::ops::Range<usize>| -> Result<InFlight<()>> {
        let mut instances = Vec::with_capacity(range.len());
        let mut points = Vec::new();
        let mut y_tilde = Vec::new();
        for i in range.clone() {
            let m = batch.model[i];
            let inv_d = 1.0 / library.models[m as usize].diameter;
            let (p, k) = (batch.points_of(i), batch.keypoints_of(i));
            instances.push(instance(
                library,
                &params[m as usize],
                m,
                points.len() as u32,
                p.len() as u32,
                y_tilde.len() as u32,
                steps_of(i),
            ));
            points.extend(p.iter().map(|x| vec4(*x * inv_d)));
            y_tilde.extend(k.iter().map(|x| vec4(*x * inv_d)));
        }
        let out_bytes = (instances.len() * std::mem::size_of::<CorrectorOutput>()) as u64;
        let y_bytes = (y_tilde.len() * 16) as u64;
        let segments = range
            .clone()
            .zip(&instances)
            .map(|(i, inst)| {
                segments_for(
                    inst.segment_steps,
                    params[batch.model[i] as usize].max_iterations,
                )
            })
            .max()
            .unwrap_or(1);
        let carry = output(device, "certipose.corrector.carry", 2 * y_bytes);
        let bufs = [
            upload(device, "certipose.corrector.instances", &instances),
            upload(device, "certipose.corrector.points", &points),
            upload(device, "certipose.corrector.y_tilde", &y_tilde),
            output(device, "certipose.corrector.outputs", out_bytes),
            output(device, "certipose.corrector.y_out", y_bytes),
        ];
        let group = kernel.bind_group(
            device,
            &models.corrector.bindings(&[
                &models.keypoints,
                &bufs[0],
                &bufs[1],
                &bufs[2],
                &bufs[3],
                &bufs[4],
                &carry,
            ]),
        );
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("certipose.corrector"),
        });
        // One compute pass per segment: each sees the previous one's writes.
        for _ in 0..segments {
            kernel.dispatch(ctx, &mut encoder, &group, instances.len() as u32);
        }
        let staging = Staging::record(
            device,
            &mut encoder,
            "certipose.corrector.readback",
            &[(&bufs[3], out_bytes), (&bufs[4], y_bytes)],
        );
        let submission = ctx.queue.submit([encoder.finish()]);
        Ok(InFlight {
            range,
            staging,
            submission,
            payload: (),
        })
    };
    let grid_of = |i: usize| {
        let m = batch.model[i];
        instance(library, &params[m as usize], m, 0, 0, 0, 0).flags & FLAG_GRID != 0
    };
    let finish = |range: std::ops::Range<usize>, _: (), bytes: Vec<Vec<u8>>| {
        let outs: &[CorrectorOutput] = bytemuck::cast_slice(&bytes[0]);
        let ys: &[[f32; 4]] = bytemuck::cast_slice(&bytes[1]);
        let mut k0 = 0;
        let mut result = Vec::with_capacity(range.len());
        for (j, i) in range.enumerate() {
            let m = &library.models[batch.model[i] as usize];
            let o = &outs[j];
            let nk = batch.keypoints_of(i).len();
            let keypoints: Vec<Vec3> = ys[k0..k0 + nk]
                .iter()
                .map(|y| Vec3::new(y[0], y[1], y[2]) * m.diameter)
                .collect();
            k0 += nk;
            let pairs = (o.pairs_hi as u64) << 32 | o.pairs_lo as u64;
            let n = batch.points_of(i).len() as u64;
            let expected = (o.iterations as u64 + 1) * n;
            let brute_ok = grid_of(i) || pairs == expected * m.samples_normalized.len() as u64;
            if o.visited as u64 != expected || !brute_ok {
                return Err(Error::Gpu(format!(
                    "corrector instance {i}: the kernel stopped early (visited {} of {expected} \
                     points, {pairs} distance evaluations). Software rasterizers cap shader \
                     loops (lavapipe: 65,535 iterations per invocation); use fewer points, the \
                     robust corrector (candidate grid), or --backend cpu",
                    o.visited
                )));
            }
            let t = Vec3::from_array(o.translation);
            let pose = Pose::new(cols_mat3(&o.rotation), t * m.diameter);
            result.push(Correction {
                diverged: diverged(o.initial_objective, o.objective, &pose, &keypoints),
                keypoints,
                pose,
                objective: o.objective,
                iterations: o.iterations,
                converged: o.converged != 0,
                inlier_fraction: o.inliers as f32 / batch.points_of(i).len() as f32,
                pairs,
            });
        }
        Ok(result)
    };
    run_chunks(device, &chunks, submit, finish)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_cover_every_step_and_fit_the_loop_budget() {
        assert_eq!(segment_steps(false, 1000, 12, 1000, 100), u32::MAX);
        assert_eq!(segments_for(u32::MAX, 100), 1);
        // Brute force, 1000 points × 1000 samples: 8 points per invocation per evaluation.
        let k = segment_steps(true, 1000, 12, 1000, 100);
        assert!((1..100).contains(&k));
        assert!(
            (1000u64.div_ceil(WORKGROUP) * 1001 + 8 * 12 + 64) * k as u64 <= SOFTWARE_LOOP_BUDGET
        );
        // Segments make max_iterations steps in all and leave room for the final evaluation.
        let s = segments_for(k, 100);
        assert!((s - 1) * k <= 100 && s * k > 100);
        // A small grid loop fits in one dispatch.
        assert_eq!(segment_steps(true, 1000, 12, 20, 100), u32::MAX);
        // Segments are as long as the budget allows: one more step would not fit.
        let per_step = 1000u64.div_ceil(WORKGROUP) * 1001 + 8 * 12 + 64;
        assert!(per_step * (k as u64 + 1) > SOFTWARE_LOOP_BUDGET);
        // When the budget holds exactly max_iterations steps, the final evaluation still
        // needs a dispatch of its own: two segments, not one.
        assert_eq!(segment_steps(true, 1000, 12, 1000, k), k);
        assert_eq!(segments_for(k, k), 2);
        assert_eq!(segment_steps(true, 1000, 12, 1000, k - 1), u32::MAX);
        // One point per invocation or fewer.
        let small = segment_steps(true, 100, 12, 1000, 1000);
        assert_eq!(small as u64, SOFTWARE_LOOP_BUDGET / (1001 + 8 * 12 + 64));
    }
}
