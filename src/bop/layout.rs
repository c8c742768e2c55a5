//! The BOP folder layout: `DATASET/models/`, `DATASET/<split>/<scene_id:06>/` holding
//! `scene_camera.json`, `scene_gt.json`, `depth/<im_id:06>.png` and mask folders with files
//! `<im_id:06>_<gt_index:06>.png`.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// One scene folder of a split.
#[derive(Clone, Debug)]
pub struct SceneDir {
    pub scene_id: u32,
    pub path: PathBuf,
}

impl SceneDir {
    /// `DATASET/<split>/<scene_id:06>`.
    pub fn new(dataset: &Path, split: &str, scene_id: u32) -> Self {
        SceneDir {
            scene_id,
            path: dataset.join(split).join(format!("{scene_id:06}")),
        }
    }

    pub fn scene_camera(&self) -> PathBuf {
        self.path.join("scene_camera.json")
    }

    pub fn scene_gt(&self) -> PathBuf {
        self.path.join("scene_gt.json")
    }

    pub fn scene_gt_info(&self) -> PathBuf {
        self.path.join("scene_gt_info.json")
    }

    pub fn depth(&self, im_id: u32) -> PathBuf {
        self.path.join("depth").join(format!("{im_id:06}.png"))
    }

    /// A mask of instance `gt_index` (its position in `scene_gt.json[im_id]`) in `folder`
    /// (`mask`, `mask_visib`, or a detector's folder).
    pub fn mask(&self, folder: &str, im_id: u32, gt_index: usize) -> PathBuf {
        self.path
            .join(folder)
            .join(format!("{im_id:06}_{gt_index:06}.png"))
    }
}

/// The scene ids of a split (folders whose name is a number), sorted.
pub fn list_scenes(dataset: &Path, split: &str) -> Result<Vec<u32>> {
    let dir = dataset.join(split);
    let entries = std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))?;
    let mut ids = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(&dir, e))?;
        if entry.path().is_dir() {
            if let Ok(id) = entry.file_name().to_string_lossy().parse::<u32>() {
                ids.push(id);
            }
        }
    }
    ids.sort_unstable();
    Ok(ids)
}

/// Parses a JSON object key that must be an image id. The key is the error's field; JSON keys
/// may hold line breaks, which [`Error::parse`] escapes like any other.
pub(crate) fn parse_im_key(path: &Path, key: &str) -> Result<u32> {
    key.parse()
        .map_err(|_| Error::parse(path, key, "key is not an image id (a non-negative integer)"))
}
