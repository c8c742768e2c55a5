//! The CPU backend: the CPU twin of every kernel, parallel over instances with rayon (the
//! algorithm per instance is exactly the one the GPU runs).

use rayon::prelude::*;

use super::{Backend, BackendKind};
use crate::batch::{CertificateBatch, CorrectionBatch};
use crate::batch::{NnBatch, Samples};
use crate::certificate::{certify_item, Certificate, CertificateParams};
use crate::corrector::{correct, Correction, CorrectorParams};
use crate::ensemble::terms::{evaluate_term, LossTermBatch, TermValue};
use crate::error::Result;
use crate::model::ModelLibrary;
use crate::nn::{Nearest, NnMethod};

/// The CPU twin of the batched nearest-neighbour kernel (`shaders/nn_batch.wgsl`) for one
/// instance (per point: nearest, and distance evaluations).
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
        // The finest grid exact within the truncation (the GPU picks the same descriptor).
        Samples::Certificate => m.certificate_index_within(batch.max_dist[i]),
    };
    if batch.method[i] == NnMethod::Brute {
        index.grid = None;
    }
    // Compiled for AVX2 + FMA where the CPU has them, as the corrector's descent is: the same
    // bits either way (crate::math::isa). A plain loop: an iterator's `collect` is a generic
    // function of its own, compiled at the baseline outside this copy (the profile of
    // multistart put a quarter of its time in that baseline copy of the scan).
    crate::math::isa::with_wide_simd(
        #[inline(always)]
        || {
            let points = batch.points_of(i);
            let mut queries = Vec::with_capacity(points.len());
            for x in points {
                queries.push(rt * (*x * inv_d - t));
            }
            // Each query's evaluations (its cell's list on the grid path, all samples by brute
            // force: what `nearest_one_with_max_dist` counts) come from the search itself.
            let (mut nearest, mut each) = (Vec::new(), Vec::new());
            index.nearest_many_counted(&queries, batch.max_dist[i], &mut nearest, &mut each);
            let mut out = Vec::with_capacity(points.len());
            for (nn, pairs) in nearest.into_iter().zip(each) {
                out.push((nn, pairs as u64));
            }
            out
        },
    )
}

/// Runs on all cores with rayon.
#[derive(Clone, Copy, Debug, Default)]
pub struct CpuBackend;

/// The CPU model name from /proc/cpuinfo (or "unknown CPU").
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

impl Backend for CpuBackend {
    fn name(&self) -> String {
        format!("{} ({} threads)", cpu_model(), rayon::current_num_threads())
    }

    fn kind(&self) -> BackendKind {
        BackendKind::Cpu
    }

    fn correct(
        &self,
        library: &ModelLibrary,
        params: &[CorrectorParams],
        batch: &CorrectionBatch,
    ) -> Result<Vec<Correction>> {
        (0..batch.len())
            .into_par_iter()
            .map(|i| {
                let m = batch.model[i] as usize;
                correct(
                    &library.models[m],
                    batch.points_of(i),
                    batch.keypoints_of(i),
                    &params[m],
                )
            })
            .collect()
    }

    fn certify(
        &self,
        library: &ModelLibrary,
        params: &[CertificateParams],
        batch: &CertificateBatch,
    ) -> Result<Vec<Certificate>> {
        (0..batch.len())
            .into_par_iter()
            .map(|i| certify_item(library, params, batch, i))
            .collect()
    }

    fn render_depth(
        &self,
        library: &ModelLibrary,
        renders: &[crate::batch::DepthRender],
    ) -> Result<Vec<Vec<f32>>> {
        Ok(renders
            .par_iter()
            .map(|r| {
                crate::certificate::depth::render_depth(
                    &library.models[r.model],
                    &r.pose,
                    &r.camera,
                    r.region,
                )
            })
            .collect())
    }

    fn nearest(
        &self,
        library: &ModelLibrary,
        batch: &NnBatch,
        samples: Samples,
    ) -> Result<Vec<(Nearest, u64)>> {
        let per: Vec<Vec<(Nearest, u64)>> = (0..batch.len())
            .into_par_iter()
            .map(|i| nearest_cpu(library, batch, samples, i))
            .collect();
        Ok(per.into_iter().flatten().collect())
    }

    fn loss_terms(&self, library: &ModelLibrary, batch: &LossTermBatch) -> Result<Vec<TermValue>> {
        Ok((0..batch.len())
            .into_par_iter()
            .map(|i| evaluate_term(library, batch, i))
            .collect())
    }
}
