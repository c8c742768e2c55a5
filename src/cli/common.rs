//! Arguments and helpers shared by the subcommands that read a dataset.

use std::path::{Path, PathBuf};

use clap::Args;

use certipose::model::{load_models_dir, CadModelOptions, ModelLibrary};
use certipose::Result;

/// Where the dataset is.
#[derive(Debug, Clone, Args)]
pub struct DatasetArgs {
    /// BOP dataset folder (holding models/ and the split folder).
    #[arg(long, value_name = "DIR")]
    pub dataset: PathBuf,
    /// Split folder inside the dataset (holding the scene folders 000001/, ...).
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Models folder (obj_XXXXXX.ply, models_info.json, obj_XXXXXX.keypoints.json);
    /// default: DATASET/models.
    #[arg(long, value_name = "DIR")]
    pub models: Option<PathBuf>,
}

impl DatasetArgs {
    pub fn models_dir(&self) -> PathBuf {
        self.models
            .clone()
            .unwrap_or_else(|| self.dataset.join("models"))
    }
}

/// Loads a models folder with the default dense sampling and grids.
pub fn load_library(dir: &Path) -> Result<ModelLibrary> {
    load_models_dir(dir, &CadModelOptions::default())
}

/// The bundled models: `assets/models` under the working directory, else the source tree's.
pub fn bundled_models() -> PathBuf {
    let local = PathBuf::from("assets/models");
    if local.is_dir() {
        local
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models")
    }
}

/// Parses `none` as "no file" (for `--keypoints`).
pub fn optional_path(s: &str) -> std::result::Result<Option<PathBuf>, String> {
    Ok(if s == "none" {
        None
    } else {
        Some(PathBuf::from(s))
    })
}
