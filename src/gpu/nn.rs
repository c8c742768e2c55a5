//! Host side of `shaders/nn_batch.wgsl`: batched nearest neighbours of posed point clouds
//! against the dense samples of their models, many models per dispatch. The CPU twin is
//! [`crate::nn::SampleIndex::nearest_one_with_max_dist`] on `q = Rᵀ(x/D − t/D)`.

use glam::Vec3;

use super::models::GpuModels;
use super::readback::{output, upload};
use super::scheduler::{plan_chunks, run_chunks, InFlight};
use super::types::{mat3_cols, vec4, NnInstance, FLAG_GRID};
use super::GpuContext;
use crate::batch::Csr;
use crate::error::{Error, Result};
use crate::math::Pose;
use crate::model::ModelLibrary;
use crate::nn::{Nearest, NnMethod};

/// Posed point clouds to query (CSR, like the other batches).
#[derive(Clone, Debug, Default)]
pub struct NnBatch {
    pub model: Vec<u32>,
    pub poses: Vec<Pose>,
    /// Exactness radius in units of D (∞ → brute force).
    pub max_dist: Vec<f32>,
    pub method: Vec<NnMethod>,
    /// Camera frame, mm.
    pub points: Csr<Vec3>,
}

impl NnBatch {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(
        &mut self,
        model: usize,
        pose: Pose,
        max_dist: f32,
        method: NnMethod,
        points: &[Vec3],
    ) {
        self.model.push(model as u32);
        self.poses.push(pose);
        self.max_dist.push(max_dist);
        self.method.push(method);
        self.points.push(points);
    }

    pub fn len(&self) -> usize {
        self.model.len()
    }

    pub fn is_empty(&self) -> bool {
        self.model.is_empty()
    }

    pub fn points_of(&self, i: usize) -> &[Vec3] {
        self.points.row(i)
    }
}

/// Which samples of each model the queries are answered against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Samples {
    /// The corrector's dense samples ([`crate::model::CadModel::sample_index`]).
    Corrector,
    /// The 3D certificate's samples ([`crate::model::CadModel::certificate_index`]).
    Certificate,
}

/// The CPU twin for one instance (per point: nearest, and distance evaluations).
pub fn nearest_cpu(
    library: &ModelLibrary,
    batch: &NnBatch,
    samples: Samples,
    i: usize,
) -> Vec<(Nearest, u64)> {
    let m = &library.models[batch.model[i] as usize];
    let inv_d = 1.0 / m.diameter;
    let pose = &batch.poses[i];
    let rt = pose.rotation.transpose();
    let t = pose.translation * inv_d;
    let mut index = match samples {
        Samples::Corrector => m.sample_index(),
        Samples::Certificate => m.certificate_index(),
    };
    if batch.method[i] == NnMethod::Brute {
        index.grid = None;
    }
    batch
        .points_of(i)
        .iter()
        .map(|x| {
            let mut pairs = 0;
            let q = rt * (*x * inv_d - t);
            let nn = index.nearest_one_with_max_dist(q, batch.max_dist[i], &mut pairs);
            (nn, pairs)
        })
        .collect()
}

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
                model: m as u32,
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
