//! Shared helpers for the integration tests.
#![allow(dead_code)]

use std::path::Path;

use certipose::model::{load_models_dir, CadModelOptions, ModelLibrary};

/// The bundled models.
pub fn bundled_models() -> ModelLibrary {
    load_models_dir(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets/models")
            .as_path(),
        &CadModelOptions::default(),
    )
    .expect("bundled models load")
}
