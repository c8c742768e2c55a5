//! Host side of `shaders/loss_terms.wgsl`: the self-training loss terms of
//! [`crate::ensemble::terms`], many terms of different models per dispatch, one workgroup each.
//! Each chunk uploads the point clouds its terms refer to once, however many terms share them.

use std::collections::HashMap;

use super::models::GpuModels;
use super::readback::{output, upload};
use super::scheduler::{plan_chunks, run_chunks, InFlight};
use super::types::{
    cols_mat3, mat3_cols, vec4, TermInstance, TermOutput, TERM_QUERY_SAMPLES, TERM_TRUNCATED,
    TERM_WRT_SOURCE,
};
use super::GpuContext;
use crate::ensemble::terms::{LossTermBatch, Queries, TermValue, Wrt};
use crate::error::{Error, Result};
use crate::model::ModelLibrary;
use glam::Vec3;

/// Every term's value and pose derivative, in input order.
pub fn evaluate(
    ctx: &GpuContext,
    models: &GpuModels,
    library: &ModelLibrary,
    batch: &LossTermBatch,
) -> Result<Vec<TermValue>> {
    let set = &models.corrector;
    let point_bytes = |i: usize| match batch.terms[i].queries {
        Queries::Points { row } => 16 * batch.points.row(row as usize).len() as u64,
        Queries::Samples => 0,
    };
    // A chunk's point bytes are bounded by the sum over its terms (shared rows count once).
    let chunks = plan_chunks(batch.len(), 3, &ctx.chunk_limits, |i, b| {
        b[0] = std::mem::size_of::<TermInstance>() as u64;
        b[1] = point_bytes(i);
        b[2] = std::mem::size_of::<TermOutput>() as u64;
    })?;
    let device = &ctx.device;
    let kernel = &ctx.kernels.loss_terms;
    let submit = |range: std::ops::Range<usize>| -> Result<InFlight<Vec<u32>>> {
        let mut instances = Vec::with_capacity(range.len());
        let mut points: Vec<[f32; 4]> = Vec::new();
        let mut uploaded: HashMap<u32, (u32, u32)> = HashMap::new();
        let mut expected = Vec::with_capacity(range.len());
        for i in range.clone() {
            let term = &batch.terms[i];
            let m = term.model as usize;
            let model = &library.models[m];
            let inv_d = 1.0 / model.diameter;
            let mut flags = 0;
            // (offset, count) of the uploaded points; the host expects every query visited.
            let (point_offset, point_count) = match term.queries {
                Queries::Points { row } => {
                    let o = *uploaded.entry(row).or_insert_with(|| {
                        let p = batch.points.row(row as usize);
                        let offset = points.len() as u32;
                        points.extend(p.iter().map(|x| vec4(*x)));
                        (offset, p.len() as u32)
                    });
                    expected.push(o.1);
                    o
                }
                Queries::Samples => {
                    flags |= TERM_QUERY_SAMPLES;
                    expected.push(model.samples_normalized.len() as u32);
                    (0, 0)
                }
            };
            if term.wrt == Wrt::Source {
                flags |= TERM_WRT_SOURCE;
            }
            if term.truncation.is_finite() {
                flags |= TERM_TRUNCATED;
            }
            instances.push(TermInstance {
                source_rotation: mat3_cols(term.source.rotation),
                source_translation: (term.source.translation * inv_d).to_array(),
                inv_diameter: inv_d,
                search_rotation: mat3_cols(term.search.rotation),
                search_translation: (term.search.translation * inv_d).to_array(),
                truncation: if term.truncation.is_finite() {
                    term.truncation
                } else {
                    0.0
                },
                model: m as u32,
                point_offset,
                point_count,
                flags,
            });
        }
        if points.is_empty() {
            points.push([0.0; 4]);
        }
        let out_bytes = (std::mem::size_of::<TermOutput>() * instances.len()) as u64;
        let inst = upload(device, "certipose.loss_terms.instances", &instances);
        let pts = upload(device, "certipose.loss_terms.points", &points);
        let out = output(device, "certipose.loss_terms.outputs", out_bytes);
        let buffers = set.bindings(&[&inst, &pts, &out]);
        let n = instances.len() as u32;
        Ok(kernel.submit(ctx, &buffers, n, &[(&out, out_bytes)], range, expected))
    };
    let finish = |range: std::ops::Range<usize>, expected: Vec<u32>, bytes: Vec<Vec<u8>>| {
        let outs: &[TermOutput] = bytemuck::cast_slice(&bytes[0]);
        let outs = &outs[..range.len()];
        if let Some(k) = outs
            .iter()
            .zip(&expected)
            .position(|(o, e)| o.visited != *e)
        {
            return Err(Error::Gpu(format!(
                "loss terms: term {} visited {} of its {} queries (software rasterizers cap \
                 shader loops; lavapipe: 65,535 iterations per invocation)",
                range.start + k,
                outs[k].visited,
                expected[k]
            )));
        }
        Ok(outs
            .iter()
            .map(|o| TermValue {
                value: o.value,
                g_t: Vec3::from_array(o.g_t),
                g_r: cols_mat3(&o.g_r),
                pairs: o.pairs as u64,
            })
            .collect())
    };
    run_chunks(device, &chunks, submit, finish)
}
