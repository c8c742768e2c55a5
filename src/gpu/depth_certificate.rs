//! Host side of `shaders/depth_certificate.wgsl`: the depth certificate of many poses per
//! dispatch. The host computes each pose's region (the CPU twin's [`certificate_region`]: the
//! render region grown by test (ii)'s boundary band), crops the observed depth and the mask
//! to it, and decides from the kernel's counts with the twin's [`decide`].

use super::models::GpuModels;
use super::readback::{output, upload, Staging};
use super::scheduler::{plan_chunks, run_chunks, InFlight};
use super::types::{mat3_cols, DepthInstance, ImageRegion};
use super::GpuContext;
use crate::batch::{CertificateBatch, DepthRender};
use crate::certificate::depth::{
    certificate_region, decide, mask_with_depth, occluder_gap, tolerance, DepthCounts,
};
use crate::certificate::{Certificate, CertificateParams};
use crate::error::{Error, Result};
use crate::model::ModelLibrary;
use crate::scene::MaskRegion;

/// Scores items `items` of `batch` (each with its depth attached) with the depth certificate.
pub fn certify_depth(
    ctx: &GpuContext,
    models: &GpuModels,
    library: &ModelLibrary,
    params: &[CertificateParams],
    batch: &CertificateBatch,
    items: &[usize],
) -> Result<Vec<Certificate>> {
    let mut regions = Vec::with_capacity(items.len());
    for &i in items {
        let m = &library.models[batch.model[i] as usize];
        if batch.depth[i].is_none() {
            return Err(Error::invalid(
                format!("certificate instance {i}"),
                "depth",
                "the depth certificate needs the observed depth image",
            ));
        }
        let band = params[batch.model[i] as usize].mask_band_px;
        regions.push(certificate_region(
            m,
            &batch.poses[i],
            &batch.cameras[i],
            band,
        ));
    }
    let chunks = plan_chunks(items.len(), 5, &ctx.chunk_limits, |j, b| {
        let px = regions[j].2 as u64 * regions[j].3 as u64;
        b[0] = std::mem::size_of::<DepthInstance>() as u64;
        b[1] = 4 * px;
        b[2] = 4 * px.div_ceil(32);
        b[3] = 4 * px;
        b[4] = 4 * COUNTS as u64;
    })?;
    let submit = |range: std::ops::Range<usize>| -> Result<InFlight<()>> {
        let mut instances = Vec::with_capacity(range.len());
        let mut observed: Vec<f32> = Vec::new();
        let mut bits: Vec<u32> = Vec::new();
        for j in range.clone() {
            let i = items[j];
            let m = batch.model[i] as usize;
            let (pose, cam) = (&batch.poses[i], &batch.cameras[i]);
            let depth = batch.depth[i].as_ref().expect("checked above");
            let (u0, v0, w, h) = regions[j];
            instances.push(depth_instance(
                m,
                pose,
                cam,
                regions[j],
                (bits.len(), observed.len()),
                tolerance(&library.models[m], &params[m]),
                (
                    params[m].mask_band_px,
                    occluder_gap(&library.models[m], &params[m]),
                ),
            ));
            // The mask cropped to the region (`set` ignores pixels outside it).
            let mut crop = MaskRegion::empty(u0, v0, w, h);
            for (u, v) in batch.masks[i].pixels() {
                crop.set(u, v);
            }
            for v in v0..v0 + h {
                for u in u0..u0 + w {
                    observed.push(depth.at(u, v));
                }
            }
            bits.extend_from_slice(&crop.bits);
        }
        // Storage bindings must not be empty.
        if observed.is_empty() {
            observed.push(0.0);
        }
        if bits.is_empty() {
            bits.push(0);
        }
        let (staging, submission) = dispatch(ctx, models, &instances, &observed, &bits, false);
        Ok(InFlight {
            range,
            staging,
            submission,
            payload: (),
        })
    };
    let finish = |range: std::ops::Range<usize>, _: (), bytes: Vec<Vec<u8>>| {
        let counts: &[[u32; COUNTS]] = bytemuck::cast_slice(&bytes[0]);
        range
            .enumerate()
            .map(|(k, j)| {
                let i = items[j];
                let c = counts[k];
                if c[6] != 0 {
                    return Err(Error::Gpu(format!(
                        "certificate instance {i}: the depth certificate kernel stopped early. \
                         Software rasterizers cap shader loops (lavapipe: 65,535 iterations per \
                         invocation); use --backend cpu"
                    )));
                }
                let depth = batch.depth[i].as_ref().expect("checked above");
                let mask = &batch.masks[i];
                let counts = DepthCounts {
                    rendered: c[0],
                    agree: c[1],
                    occluded: c[2],
                    violation: c[3],
                    missing: c[4],
                    mask_with_depth: mask_with_depth(mask, depth),
                    mask_agree: c[5],
                    mask_occluded: c[8],
                    mask_band: c[9],
                    residual_q: c[7] as i32 as i64,
                };
                let p = &params[batch.model[i] as usize];
                Ok(decide(
                    &counts,
                    library.models[batch.model[i] as usize].diameter,
                    batch.points_of(i).len() as u32,
                    mask.count(),
                    p,
                ))
            })
            .collect::<Result<Vec<_>>>()
    };
    run_chunks(&ctx.device, &chunks, submit, finish)
}

/// Counts per instance in the kernel's output: rendered, agree, occluded, violation, missing,
/// mask_agree, cut, the residual sum, mask_occluded, mask_band.
const COUNTS: usize = 10;

/// One kernel instance: model `model` at `pose` seen by `cam` over `region`, its mask words and
/// pixels at `(word_offset, pixel_offset)` in the chunk's buffers, tolerance terms
/// `[base, linear, quadratic]` ([`tolerance`]), test (ii)'s boundary band and occluder gap.
fn depth_instance(
    model: usize,
    pose: &crate::math::Pose,
    cam: &crate::scene::Camera,
    (u0, v0, width, height): (u32, u32, u32, u32),
    (word_offset, pixel_offset): (usize, usize),
    [tol_base, tol_lin, tol_quad]: [f32; 3],
    (mask_band, occluder_gap): (u32, f32),
) -> DepthInstance {
    DepthInstance {
        rotation: mat3_cols(pose.rotation),
        translation: pose.translation.to_array(),
        tol_base,
        model: model as u32,
        view: ImageRegion {
            word_offset: word_offset as u32,
            u0,
            v0,
            width,
            height,
            fx: cam.fx,
            fy: cam.fy,
            cx: cam.cx,
            cy: cam.cy,
        },
        pixel_offset: pixel_offset as u32,
        tol_quad,
        tol_lin,
        mask_band,
        occluder_gap,
        _pad: [0; 1],
    }
}

/// Uploads one chunk, dispatches the kernel on it and records the readback of the counts
/// (`[u32; COUNTS]` per instance) and, with `read_zbuf`, of the z-buffer (float bits, `u32::MAX`
/// where nothing was drawn).
fn dispatch(
    ctx: &GpuContext,
    models: &GpuModels,
    instances: &[DepthInstance],
    observed: &[f32],
    bits: &[u32],
    read_zbuf: bool,
) -> (Staging, wgpu::SubmissionIndex) {
    let device = &ctx.device;
    let kernel = &ctx.kernels.depth_certificate;
    let n = instances.len() as u64;
    let zbytes = 4 * observed.len() as u64;
    let inst = upload(device, "certipose.depth_certificate.instances", instances);
    let obs = upload(device, "certipose.depth_certificate.observed", observed);
    let mask = upload(device, "certipose.depth_certificate.mask_bits", bits);
    let zbuf = output(device, "certipose.depth_certificate.zbuf", zbytes);
    let cbytes = 4 * COUNTS as u64 * n;
    let counts = output(device, "certipose.depth_certificate.counts", cbytes);
    let group = kernel.bind_group(
        device,
        &[
            &models.certificate.models,
            &models.vertices,
            &models.triangles,
            &inst,
            &obs,
            &mask,
            &zbuf,
            &counts,
        ],
    );
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("certipose.depth_certificate"),
    });
    kernel.dispatch(ctx, &mut encoder, &group, n as u32);
    let mut reads = vec![(&counts, cbytes)];
    if read_zbuf {
        reads.push((&zbuf, zbytes));
    }
    let staging = Staging::record(
        device,
        &mut encoder,
        "certipose.depth_certificate.readback",
        &reads,
    );
    (staging, ctx.queue.submit([encoder.finish()]))
}

/// The kernel's z-buffer of each render (its classification pass sees no observed depth and
/// is ignored): row-major over the render's region, mm, 0 where nothing is drawn. The CPU twin
/// is [`crate::certificate::depth::render_depth`].
pub fn render_depths(
    ctx: &GpuContext,
    models: &GpuModels,
    renders: &[DepthRender],
) -> Result<Vec<Vec<f32>>> {
    let pixels = |j: usize| renders[j].region.2 as u64 * renders[j].region.3 as u64;
    let chunks = plan_chunks(renders.len(), 5, &ctx.chunk_limits, |j, b| {
        let px = pixels(j);
        b[0] = std::mem::size_of::<DepthInstance>() as u64;
        b[1] = 4 * px;
        b[2] = 4;
        b[3] = 4 * px;
        b[4] = 4 * COUNTS as u64;
    })?;
    let submit = |range: std::ops::Range<usize>| -> Result<InFlight<Vec<usize>>> {
        let mut instances = Vec::with_capacity(range.len());
        let mut offsets = Vec::with_capacity(range.len());
        let mut total = 0usize;
        for r in &renders[range.clone()] {
            offsets.push(total);
            instances.push(depth_instance(
                r.model,
                &r.pose,
                &r.camera,
                r.region,
                (0, total),
                [0.0; 3],
                (0, 0.0),
            ));
            total += r.region.2 as usize * r.region.3 as usize;
        }
        // No observed depth: every drawn pixel classifies as "missing". Bindings must not be
        // empty, and the mask words are never read (nothing agrees).
        let observed = vec![0.0f32; total.max(1)];
        let (staging, submission) = dispatch(ctx, models, &instances, &observed, &[0u32], true);
        Ok(InFlight {
            range,
            staging,
            submission,
            payload: offsets,
        })
    };
    let finish = |range: std::ops::Range<usize>, offsets: Vec<usize>, bytes: Vec<Vec<u8>>| {
        let counts: &[[u32; COUNTS]] = bytemuck::cast_slice(&bytes[0]);
        let zbits: &[u32] = bytemuck::cast_slice(&bytes[1]);
        range
            .enumerate()
            .map(|(k, j)| {
                if counts[k][6] != 0 {
                    return Err(Error::Gpu(format!(
                        "depth render {j}: the depth kernel stopped early. Software rasterizers \
                         cap shader loops (lavapipe: 65,535 iterations per invocation); use \
                         --backend cpu"
                    )));
                }
                let px = pixels(j) as usize;
                Ok(zbits[offsets[k]..offsets[k] + px]
                    .iter()
                    .map(|&b| {
                        if b == u32::MAX {
                            0.0
                        } else {
                            f32::from_bits(b)
                        }
                    })
                    .collect())
            })
            .collect::<Result<Vec<_>>>()
    };
    run_chunks(&ctx.device, &chunks, submit, finish)
}
