//! Choosing the backend for `--backend gpu|cpu`.

pub use certipose::backend::make_backend;
use certipose::backend::{Backend, BackendKind};
use certipose::Result;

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
