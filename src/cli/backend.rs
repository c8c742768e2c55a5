//! Choosing the backend for `--backend gpu|cpu`. This build has no GPU engine wired in; the
//! GPU arm says so and names the fix.

use certipose::backend::{Backend, BackendKind, CpuBackend};
use certipose::{Error, Result};

/// The backend for `kind`.
pub fn make_backend(kind: BackendKind) -> Result<Box<dyn Backend>> {
    match kind {
        BackendKind::Cpu => Ok(Box::new(CpuBackend)),
        BackendKind::Gpu => Err(Error::NoAdapter(
            "GPU backend not available in this build; use --backend cpu".into(),
        )),
    }
}

/// `--backend` given: exactly that one. Not given: the GPU when it is available, else the
/// CPU with a note on stderr.
pub fn choose_backend(kind: Option<BackendKind>) -> Result<Box<dyn Backend>> {
    match kind {
        Some(k) => make_backend(k),
        None => make_backend(BackendKind::Gpu).or_else(|e| {
            eprintln!("note: {e}; running on the CPU");
            make_backend(BackendKind::Cpu)
        }),
    }
}
