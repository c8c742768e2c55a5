//! Arguments and helpers shared by the subcommands that read a dataset.

use std::path::{Path, PathBuf};

use clap::Args;

use certipose::bop::MaskSource;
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

/// Where the masks come from: a mask folder of each scene, or a detector's JSON output.
#[derive(Debug, Clone, Args)]
pub struct MaskArgs {
    /// Mask folder in each scene: mask_visib (visible parts), mask (full silhouettes), or a
    /// detector's folder with the same file names (<im_id:06>_<gt_index:06>.png).
    #[arg(long, default_value = "mask_visib")]
    pub masks: String,
    /// Instead of --masks: a detector's COCO-style JSON list ({scene_id, image_id,
    /// category_id = obj_id, score, bbox, segmentation: {size [h, w], counts}}, counts as
    /// compressed RLE string or run list). scene_gt.json is then not read; gt_index in the
    /// outputs is the detection's position among its image's detections in the file.
    #[arg(long, value_name = "JSON", conflicts_with = "masks")]
    pub detections: Option<PathBuf>,
    /// With --detections: leave out detections scoring below this.
    #[arg(
        long,
        value_name = "SCORE",
        default_value_t = 0.0,
        requires = "detections"
    )]
    pub det_score_min: f32,
}

impl MaskArgs {
    /// Reads the detections file when there is one.
    pub fn source(&self) -> Result<MaskSource> {
        match &self.detections {
            Some(p) => MaskSource::detections(p, self.det_score_min),
            None => Ok(MaskSource::Folder(self.masks.clone())),
        }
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
