//! Choosing the backend for `--backend gpu|cpu`.

pub use certipose::backend::make_backend;
use certipose::backend::{auto_backend, Backend, BackendKind};
use certipose::Result;

/// `--backend` given: exactly that one. Not given: [`auto_backend`] (a hardware GPU, else the
/// CPU twin, also over a software adapter), with a note on stderr saying which and why.
pub fn choose_backend(kind: Option<BackendKind>) -> Result<Box<dyn Backend>> {
    match kind {
        Some(k) => make_backend(k),
        None => {
            let (backend, why) = auto_backend();
            eprintln!("note: backend: {why}");
            Ok(backend)
        }
    }
}
