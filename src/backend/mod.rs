//! One interface over the two ways certipose computes: the GPU engine and its CPU twin. The
//! command line and the benchmarks pick one with `--backend gpu|cpu`.

pub mod cpu;
pub mod gpu;

pub use cpu::CpuBackend;
pub use gpu::GpuBackend;

use crate::batch::{CertificateBatch, CorrectionBatch, NnBatch, Samples};
use crate::certificate::{Certificate, CertificateParams};
use crate::corrector::{Correction, CorrectorParams};
use crate::ensemble::terms::{LossTermBatch, TermValue};
use crate::error::Result;
use crate::model::ModelLibrary;
use crate::nn::Nearest;

/// Which backend to run on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BackendKind {
    Gpu,
    Cpu,
}

impl BackendKind {
    /// Both kinds, in the order `--help` lists them.
    pub const ALL: [BackendKind; 2] = [BackendKind::Gpu, BackendKind::Cpu];

    /// The name on the command line and in Python.
    pub fn name(&self) -> &'static str {
        match self {
            BackendKind::Gpu => "gpu",
            BackendKind::Cpu => "cpu",
        }
    }
}

impl std::str::FromStr for BackendKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        crate::error::from_name(s, &BackendKind::ALL, BackendKind::name, "backend")
    }
}

/// Batched correction and certification. Results come back in input order and never depend
/// on what else is in the batch.
pub trait Backend: Send + Sync {
    /// A human-readable name: the adapter for the GPU, the CPU model for the CPU.
    fn name(&self) -> String;

    fn kind(&self) -> BackendKind;

    /// Whether this is a GPU emulated on the CPU (lavapipe): correct, but slower than the CPU
    /// twin, and its shader loops are capped.
    fn is_software(&self) -> bool {
        false
    }

    /// Starts timing each kernel on the device (GPU with timestamp queries); false where there
    /// is nothing to time that way.
    fn start_profile(&self) -> bool {
        false
    }

    /// The device time per kernel since [`Backend::start_profile`] (empty without one).
    fn finish_profile(&self) -> Result<Vec<crate::gpu::profiler::KernelTime>> {
        Ok(Vec::new())
    }

    /// Runs the corrector on every instance; `params[m]` applies to model `m` of `library`.
    fn correct(
        &self,
        library: &ModelLibrary,
        params: &[CorrectorParams],
        batch: &CorrectionBatch,
    ) -> Result<Vec<Correction>>;

    /// Scores every pose with both certificates; `params[m]` applies to model `m`.
    fn certify(
        &self,
        library: &ModelLibrary,
        params: &[CertificateParams],
        batch: &CertificateBatch,
    ) -> Result<Vec<Certificate>>;

    /// The nearest of `samples` (units of D, exact within each instance's `max_dist`) to every
    /// posed point of every instance, in order, with the distance evaluations it took.
    fn nearest(
        &self,
        library: &ModelLibrary,
        batch: &NnBatch,
        samples: Samples,
    ) -> Result<Vec<(Nearest, u64)>>;

    /// Evaluates the self-training loss terms (values and pose derivatives) of
    /// [`crate::ensemble::terms`].
    fn loss_terms(&self, library: &ModelLibrary, batch: &LossTermBatch) -> Result<Vec<TermValue>>;

    /// The z-buffer of each render over its region, row-major, mm (0 where nothing is drawn):
    /// the depth certificate's rasteriser ([`crate::certificate::depth::render_depth`], on the
    /// GPU `depth_certificate.wgsl`'s z-buffer). What BOP19's VSD compares.
    fn render_depth(
        &self,
        library: &ModelLibrary,
        renders: &[DepthRender],
    ) -> Result<Vec<Vec<f32>>>;
}

pub use crate::batch::DepthRender;

/// The backend to use when none is named: the GPU when a hardware adapter exists, else the CPU
/// twin — also over a software adapter (lavapipe, llvmpipe), which computes the same results
/// more slowly than the CPU twin. Returns the backend and why it was chosen.
pub fn auto_backend() -> (Box<dyn Backend>, String) {
    match GpuBackend::new() {
        Ok(g) if !g.is_software() => {
            let why = format!("GPU adapter {}", g.name());
            (Box::new(g), why)
        }
        Ok(g) => (
            Box::new(CpuBackend),
            format!(
                "the only GPU adapter, {}, is a software one (slower than the CPU twin): on the CPU; `gpu` runs on it",
                g.name()
            ),
        ),
        Err(e) => (Box::new(CpuBackend), format!("no GPU ({e}): on the CPU")),
    }
}

/// The backend `kind` names: the GPU from the environment, or the CPU twin.
pub fn make_backend(kind: BackendKind) -> Result<Box<dyn Backend>> {
    Ok(match kind {
        BackendKind::Gpu => Box::new(GpuBackend::new()?),
        BackendKind::Cpu => Box::new(CpuBackend),
    })
}
