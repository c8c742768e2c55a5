//! Host side of `shaders/nn_batch.wgsl`: batched nearest neighbours of posed point clouds
//! against the dense samples of their models, many models per dispatch. The CPU twin is
//! [`crate::backend::cpu::nearest_cpu`] ([`crate::nn::SampleIndex::nearest_one_with_max_dist`]
//! on `q = Rᵀ(x/D − t/D)`).

use super::models::GpuModels;
use super::readback::{output, upload};
use super::scheduler::{plan_chunks, run_chunks, InFlight};
use super::types::{mat3_cols, vec4, NnInstance, FLAG_GRID};
use super::GpuContext;
use crate::batch::{NnBatch, Samples};
use crate::error::{Error, Result};
use crate::model::ModelLibrary;
use crate::nn::{Nearest, NnMethod};

/// Per point of every instance, in order: the nearest sample and its distance evaluations.
pub fn nearest(
    ctx: &GpuContext,
    models: &GpuModels,
    library: &ModelLibrary,
    batch: &NnBatch,
    samples: Samples,
) -> Result<Vec<(Nearest, u64)>> {
    let set = match samples {
        Samples::Corrector => &models.corrector,
        Samples::Certificate => &models.certificate,
    };
    let chunks = plan_chunks(batch.len(), 3, &ctx.chunk_limits, |i, b| {
        b[0] = std::mem::size_of::<NnInstance>() as u64;
        b[1] = 16 * batch.points_of(i).len() as u64;
        b[2] = 16 * batch.points_of(i).len() as u64;
    })?;
    let device = &ctx.device;
    let kernel = &ctx.kernels.nn_batch;
    let submit = |range: std::ops::Range<usize>| -> Result<InFlight<()>> {
        let mut instances = Vec::with_capacity(range.len());
        let mut points = Vec::new();
        for i in range.clone() {
            let m = batch.model[i] as usize;
            let p = batch.points_of(i);
            instances.push(NnInstance {
                rotation: mat3_cols(batch.poses[i].rotation),
                translation: batch.poses[i].translation.to_array(),
                inv_diameter: 1.0 / library.models[m].diameter,
                model: match samples {
                    Samples::Corrector => m as u32,
                    // The fine grid where the queries are truncated within it, as on the CPU.
                    Samples::Certificate => models.certificate_desc(m, batch.max_dist[i]),
                },
                point_offset: points.len() as u32,
                point_count: p.len() as u32,
                flags: if batch.method[i] == NnMethod::Auto {
                    FLAG_GRID
                } else {
                    0
                },
                max_dist: batch.max_dist[i],
                _pad: [0; 3],
            });
            points.extend(p.iter().map(|x| vec4(*x)));
        }
        let bytes = 16 * points.len() as u64;
        let inst = upload(device, "certipose.nn_batch.instances", &instances);
        let pts = upload(device, "certipose.nn_batch.points", &points);
        let near = output(device, "certipose.nn_batch.nearest", bytes);
        let buffers = set.bindings(&[&inst, &pts, &near]);
        let n = instances.len() as u32;
        Ok(kernel.submit(ctx, &buffers, n, &[(&near, bytes)], range, ()))
    };
    let finish = |range: std::ops::Range<usize>, _: (), bytes: Vec<Vec<u8>>| {
        let near: &[[u32; 4]] = bytemuck::cast_slice(&bytes[0]);
        let n: usize = range.map(|i| batch.points_of(i).len()).sum();
        if let Some(k) = near[..n].iter().position(|r| r[3] != 1) {
            return Err(Error::Gpu(format!(
                "nearest neighbours: point {k} of the chunk was not written (software \
                 rasterizers cap shader loops; lavapipe: 65,535 iterations per invocation)"
            )));
        }
        Ok(near[..n]
            .iter()
            .map(|r| {
                (
                    Nearest {
                        distance_sq: f32::from_bits(r[0]),
                        item: r[1],
                    },
                    r[2] as u64,
                )
            })
            .collect())
    };
    run_chunks(device, &chunks, submit, finish)
}
