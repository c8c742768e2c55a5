//! Host side of `shaders/certificate_3d.wgsl` and `shaders/raster.wgsl`: both certificates of
//! every pose of a [`CertificateBatch`] in one submission per chunk, decided on the host exactly
//! as the CPU twin (`crate::certificate::certify`) decides them.

use super::models::GpuModels;
use super::readback::{output, upload, Staging};
use super::scheduler::{plan_chunks, run_chunks, InFlight};
use super::types::{mat3_cols, vec4, CertInstance, ImageRegion};
use super::GpuContext;
use crate::batch::CertificateBatch;
use crate::certificate::{Certificate, CertificateParams};
use crate::error::{Error, Result};
use crate::model::ModelLibrary;
use crate::scene::MaskRegion;

/// Written by `shaders/raster.wgsl` instead of |M ∩ M̂| when an invocation's loops were cut
/// short (software rasterizers cap loop iterations).
pub const RASTER_CUT: u32 = u32::MAX;

/// Certificates plus, when asked for, the rendered silhouettes (cropped like the masks).
pub struct CertifyOutput {
    pub certificates: Vec<Certificate>,
    /// Empty unless silhouettes were requested.
    pub silhouettes: Vec<MaskRegion>,
    /// Distance evaluations of the 3D certificate, per instance.
    pub pairs: Vec<u64>,
}

/// Scores every pose of `batch`; `params[m]` applies to model `m`. With `silhouettes`, the
/// rendered masks are read back too (tests; the certificates do not need them).
pub fn certify(
    ctx: &GpuContext,
    models: &GpuModels,
    library: &ModelLibrary,
    params: &[CertificateParams],
    batch: &CertificateBatch,
    silhouettes: bool,
) -> Result<CertifyOutput> {
    let chunks = plan_chunks(batch.len(), 6, &ctx.chunk_limits, |i, b| {
        let words = batch.masks[i].bits.len() as u64;
        b[0] = std::mem::size_of::<CertInstance>() as u64;
        b[1] = 16 * batch.points_of(i).len() as u64;
        b[2] = 4 * words;
        b[3] = 4 * words;
        b[4] = 4;
        b[5] = 8;
    })?;
    let device = &ctx.device;
    let kernels = &ctx.kernels;
    let submit = |range: std::ops::Range<usize>| -> Result<InFlight<()>> {
        let mut instances = Vec::with_capacity(range.len());
        let mut points = Vec::new();
        let mut mask_bits = Vec::new();
        for i in range.clone() {
            let m = batch.model[i] as usize;
            let (pose, cam, mask) = (&batch.poses[i], &batch.cameras[i], &batch.masks[i]);
            let p = batch.points_of(i);
            instances.push(CertInstance {
                rotation: mat3_cols(pose.rotation),
                translation: pose.translation.to_array(),
                inv_diameter: 1.0 / library.models[m].diameter,
                // The fine grid's descriptor where ε3D is within it, as the CPU twin picks.
                model: models.certificate_desc(m, params[m].eps_3d),
                view: ImageRegion {
                    word_offset: mask_bits.len() as u32,
                    u0: mask.u0,
                    v0: mask.v0,
                    width: mask.width,
                    height: mask.height,
                    fx: cam.fx,
                    fy: cam.fy,
                    cx: cam.cx,
                    cy: cam.cy,
                },
                point_offset: points.len() as u32,
                point_count: p.len() as u32,
                eps_3d: params[m].eps_3d,
                _pad: [0; 3],
            });
            points.extend(p.iter().map(|x| vec4(*x)));
            mask_bits.extend_from_slice(&mask.bits);
        }
        let n = instances.len() as u64;
        let words = mask_bits.len() as u64;
        let inst = upload(device, "certipose.certificate.instances", &instances);
        let pts = upload(device, "certipose.certificate_3d.points", &points);
        let counts = output(device, "certipose.certificate_3d.counts", 8 * n);
        let mask = upload(device, "certipose.raster.mask_bits", &mask_bits);
        let sil = output(device, "certipose.raster.silhouette_bits", 4 * words);
        let inter = output(device, "certipose.raster.intersections", 4 * n);
        let g3 = kernels.certificate_3d.bind_group(
            device,
            &models.certificate.bindings(&[&inst, &pts, &counts]),
        );
        let g2 = kernels.raster.bind_group(
            device,
            &[
                &models.certificate.models,
                &models.vertices,
                &models.triangles,
                &inst,
                &mask,
                &sil,
                &inter,
            ],
        );
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("certipose.certificate"),
        });
        // Fresh buffers are zeroed by wgpu, so the silhouettes start empty.
        kernels
            .certificate_3d
            .dispatch(ctx, &mut encoder, &g3, n as u32);
        kernels.raster.dispatch(ctx, &mut encoder, &g2, n as u32);
        let mut outs = vec![(&counts, 8 * n), (&inter, 4 * n)];
        if silhouettes {
            outs.push((&sil, 4 * words));
        }
        let staging = Staging::record(
            device,
            &mut encoder,
            "certipose.certificate.readback",
            &outs,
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
        let counts: &[[u32; 2]] = bytemuck::cast_slice(&bytes[0]);
        let inter: &[u32] = bytemuck::cast_slice(&bytes[1]);
        let mut word = 0usize;
        let mut result = Vec::with_capacity(range.len());
        for (j, i) in range.enumerate() {
            if counts[j] == [u32::MAX; 2] {
                return Err(Error::Gpu(format!(
                    "certificate instance {i}: the 3D certificate kernel stopped early. \
                     Software rasterizers cap shader loops (lavapipe: 65,535 iterations per \
                     invocation); use --backend cpu"
                )));
            }
            if inter[j] == RASTER_CUT {
                return Err(Error::Gpu(format!(
                    "certificate instance {i}: the raster kernel stopped early. Software \
                     rasterizers cap shader loops (lavapipe: 65,535 iterations per invocation); \
                     use --backend cpu"
                )));
            }
            let p = &params[batch.model[i] as usize];
            let n = batch.points_of(i).len() as u32;
            let (frac3d, oc3d) = p.decide_3d(counts[j][0], n);
            let mask = &batch.masks[i];
            let m = mask.count();
            let (ratio2d, oc2d) = p.decide_2d(inter[j], m);
            let silhouette = if silhouettes {
                let sil: &[u32] = bytemuck::cast_slice(&bytes[2]);
                let mut r = MaskRegion::empty(mask.u0, mask.v0, mask.width, mask.height);
                r.bits.copy_from_slice(&sil[word..word + mask.bits.len()]);
                Some(r)
            } else {
                None
            };
            word += mask.bits.len();
            result.push((
                Certificate {
                    frac3d,
                    oc3d,
                    ratio2d,
                    oc2d,
                    oc: oc3d && oc2d,
                    points: n,
                    mask_pixels: m,
                },
                silhouette,
                counts[j][1] as u64,
            ));
        }
        Ok(result)
    };
    let all = run_chunks(device, &chunks, submit, finish)?;
    let mut out = CertifyOutput {
        certificates: Vec::with_capacity(all.len()),
        silhouettes: Vec::new(),
        pairs: Vec::with_capacity(all.len()),
    };
    for (c, s, p) in all {
        out.certificates.push(c);
        out.pairs.push(p);
        if let Some(s) = s {
            out.silhouettes.push(s);
        }
    }
    Ok(out)
}
