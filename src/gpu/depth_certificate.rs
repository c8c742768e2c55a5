//! Host side of `shaders/depth_certificate.wgsl`: the depth certificate of many poses per
//! dispatch. The host computes each pose's render region (the CPU twin's
//! [`render_region`]), crops the observed depth and the mask to it, and decides from the
//! kernel's counts with the twin's [`decide`].

use super::models::GpuModels;
use super::readback::{output, upload, Staging};
use super::scheduler::{plan_chunks, run_chunks, InFlight};
use super::types::{mat3_cols, DepthInstance, ImageRegion};
use super::GpuContext;
use crate::batch::CertificateBatch;
use crate::certificate::depth::{decide, mask_with_depth, render_region, tolerance, DepthCounts};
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
        regions.push(render_region(m, &batch.poses[i], &batch.cameras[i]));
    }
    let chunks = plan_chunks(items.len(), 5, &ctx.chunk_limits, |j, b| {
        let px = regions[j].2 as u64 * regions[j].3 as u64;
        b[0] = std::mem::size_of::<DepthInstance>() as u64;
        b[1] = 4 * px;
        b[2] = 4 * px.div_ceil(32);
        b[3] = 4 * px;
        b[4] = 32;
    })?;
    let device = &ctx.device;
    let kernel = &ctx.kernels.depth_certificate;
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
            let [tol_base, tol_lin, tol_quad] = tolerance(&library.models[m], &params[m]);
            instances.push(DepthInstance {
                rotation: mat3_cols(pose.rotation),
                translation: pose.translation.to_array(),
                tol_base,
                model: m as u32,
                view: ImageRegion {
                    word_offset: bits.len() as u32,
                    u0,
                    v0,
                    width: w,
                    height: h,
                    fx: cam.fx,
                    fy: cam.fy,
                    cx: cam.cx,
                    cy: cam.cy,
                },
                pixel_offset: observed.len() as u32,
                tol_quad,
                tol_lin,
                _pad: [0; 3],
            });
            let mut crop = MaskRegion::empty(u0, v0, w, h);
            let mask = &batch.masks[i];
            for (u, v) in mask.pixels() {
                if u >= u0 && v >= v0 && u < u0 + w && v < v0 + h {
                    crop.set(u, v);
                }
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
        let n = instances.len() as u64;
        let inst = upload(device, "certipose.depth_certificate.instances", &instances);
        let obs = upload(device, "certipose.depth_certificate.observed", &observed);
        let mask = upload(device, "certipose.depth_certificate.mask_bits", &bits);
        let zbuf = output(
            device,
            "certipose.depth_certificate.zbuf",
            4 * observed.len() as u64,
        );
        let counts = output(device, "certipose.depth_certificate.counts", 32 * n);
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
        let staging = Staging::record(
            device,
            &mut encoder,
            "certipose.depth_certificate.readback",
            &[(&counts, 32 * n)],
        );
        let submission = ctx.queue.submit([encoder.finish()]);
        Ok(InFlight {
            range,
            staging,
            submission,
            payload: (),
        })
    };
    let finish = |range: std::ops::Range<usize>, _: (), bytes: Vec<Vec<u8>>| {
        let counts: &[[u32; 8]] = bytemuck::cast_slice(&bytes[0]);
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
    run_chunks(device, &chunks, submit, finish)
}
