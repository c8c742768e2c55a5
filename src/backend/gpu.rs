//! The GPU backend: the wgpu engine of [`crate::gpu`]. Model buffers are uploaded on first use
//! of a library and reused while the same library (same address and content) is passed again.

use std::sync::{Arc, Mutex};

use super::{Backend, BackendKind};
use crate::batch::{CertificateBatch, CorrectionBatch};
use crate::batch::{NnBatch, Samples};
use crate::certificate::{Certificate, CertificateKind, CertificateParams};
use crate::corrector::{Correction, CorrectorParams};
use crate::ensemble::terms::{LossTermBatch, TermValue};
use crate::error::Result;
use crate::gpu::models::GpuModels;
use crate::gpu::{certificate, corrector, depth_certificate, loss_terms, nn, GpuContext};
use crate::model::ModelLibrary;
use crate::nn::Nearest;

/// Identifies a library by address and content (ids, diameters, samples, keypoints, mesh and
/// grid sizes), so that a new library that happens to reuse a dropped one's address is not
/// served stale buffers.
type LibraryKey = (usize, u64);

fn key(library: &ModelLibrary) -> LibraryKey {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for m in &library.models {
        m.id.hash(&mut h);
        m.diameter.to_bits().hash(&mut h);
        for p in m.samples_normalized.iter().chain(&m.keypoints_normalized) {
            p.to_array().map(f32::to_bits).hash(&mut h);
        }
        (m.mesh.vertices.len(), m.mesh.triangles.len()).hash(&mut h);
        m.grid()
            .map(|g| (g.candidates.len(), g.radius.to_bits()))
            .hash(&mut h);
    }
    (library as *const _ as usize, h.finish())
}

/// Runs on one wgpu device.
pub struct GpuBackend {
    pub ctx: GpuContext,
    models: Mutex<Option<(LibraryKey, Arc<GpuModels>)>>,
}

impl GpuBackend {
    /// The device from the environment (`WGPU_BACKEND`, `WGPU_ADAPTER_NAME`).
    pub fn new() -> Result<Self> {
        Ok(Self::from_context(GpuContext::new()?))
    }

    pub fn from_context(ctx: GpuContext) -> Self {
        GpuBackend {
            ctx,
            models: Mutex::new(None),
        }
    }

    /// The uploaded buffers of `library` (uploading them if needed).
    pub fn models(&self, library: &ModelLibrary) -> Result<Arc<GpuModels>> {
        let k = key(library);
        let mut cache = self.models.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((ck, m)) = cache.as_ref() {
            if *ck == k {
                return Ok(m.clone());
            }
        }
        let m = Arc::new(GpuModels::new(&self.ctx.device, library)?);
        *cache = Some((k, m.clone()));
        Ok(m)
    }
}

impl Backend for GpuBackend {
    fn name(&self) -> String {
        self.ctx.name()
    }

    fn kind(&self) -> BackendKind {
        BackendKind::Gpu
    }

    fn is_software(&self) -> bool {
        self.ctx.info.device_type == wgpu::DeviceType::Cpu
    }

    fn start_profile(&self) -> bool {
        self.ctx.start_profile()
    }

    fn finish_profile(&self) -> Result<Vec<crate::gpu::profiler::KernelTime>> {
        self.ctx.finish_profile()
    }

    fn correct(
        &self,
        library: &ModelLibrary,
        params: &[CorrectorParams],
        batch: &CorrectionBatch,
    ) -> Result<Vec<Correction>> {
        let models = self.models(library)?;
        corrector::correct(&self.ctx, &models, library, params, batch)
    }

    fn certify(
        &self,
        library: &ModelLibrary,
        params: &[CertificateParams],
        batch: &CertificateBatch,
    ) -> Result<Vec<Certificate>> {
        let models = self.models(library)?;
        let mut out =
            certificate::certify(&self.ctx, &models, library, params, batch, false)?.certificates;
        let depth: Vec<usize> = (0..batch.len())
            .filter(|&i| params[batch.model[i] as usize].kind == CertificateKind::Depth)
            .collect();
        if !depth.is_empty() {
            let scored = depth_certificate::certify_depth(
                &self.ctx, &models, library, params, batch, &depth,
            )?;
            for (i, c) in depth.into_iter().zip(scored) {
                out[i] = c;
            }
        }
        Ok(out)
    }

    fn render_depth(
        &self,
        library: &ModelLibrary,
        renders: &[crate::batch::DepthRender],
    ) -> Result<Vec<Vec<f32>>> {
        let models = self.models(library)?;
        depth_certificate::render_depths(&self.ctx, &models, renders)
    }

    fn nearest(
        &self,
        library: &ModelLibrary,
        batch: &NnBatch,
        samples: Samples,
    ) -> Result<Vec<(Nearest, u64)>> {
        let models = self.models(library)?;
        nn::nearest(&self.ctx, &models, library, batch, samples)
    }

    fn loss_terms(&self, library: &ModelLibrary, batch: &LossTermBatch) -> Result<Vec<TermValue>> {
        let models = self.models(library)?;
        loss_terms::evaluate(&self.ctx, &models, library, batch)
    }
}
