//! Loading a BOP `models/` folder: `obj_XXXXXX.ply` (or `.obj`), `models_info.json` for
//! diameters and `obj_XXXXXX.keypoints.json` for keypoints.

use rayon::prelude::*;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use serde::Deserialize;

use super::cad::{CadModel, CadModelOptions};
use super::keypoints::read_keypoints;
use super::mesh::Mesh;
use crate::error::{Error, Result};

/// Reads a mesh by extension (`.ply` or `.obj`).
pub fn load_mesh(path: &Path) -> Result<Mesh> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
    {
        Some(e) if e == "ply" => super::ply::read_ply(path),
        Some(e) if e == "obj" => super::obj::read_obj(path),
        _ => Err(Error::parse(
            path,
            "extension",
            "expected a .ply or .obj mesh",
        )),
    }
}

/// One entry of `models_info.json`: the diameter (mm) and, for the BOP19 errors, the
/// symmetries ([`super::symmetry`]); other keys are ignored.
#[derive(Clone, Debug, Deserialize)]
pub struct ModelInfo {
    pub diameter: Option<f64>,
    #[serde(default)]
    pub symmetries_discrete: Vec<Vec<f64>>,
    #[serde(default)]
    pub symmetries_continuous: Vec<super::symmetry::ContinuousSymmetry>,
}

/// Parses `models_info.json` content `bytes`: entries by object id as written (`"1"`);
/// `path` names the file in errors.
pub fn parse_models_info(path: &Path, bytes: &[u8]) -> Result<BTreeMap<String, ModelInfo>> {
    crate::io::parse_json(path, bytes)
}

/// All models of a dataset, by BOP object id.
#[derive(Debug, Default)]
pub struct ModelLibrary {
    pub models: Vec<CadModel>,
    by_id: HashMap<u32, usize>,
}

impl ModelLibrary {
    pub fn new(models: Vec<CadModel>) -> Self {
        let by_id = models.iter().enumerate().map(|(i, m)| (m.id, i)).collect();
        ModelLibrary { models, by_id }
    }

    /// Index of the model with BOP id `obj_id`.
    pub fn index_of(&self, obj_id: u32) -> Option<usize> {
        self.by_id.get(&obj_id).copied()
    }

    pub fn get(&self, obj_id: u32) -> Option<&CadModel> {
        self.index_of(obj_id).map(|i| &self.models[i])
    }
}

/// The obj_id of a models-folder file name `obj_XXXXXX.<ext>` (not of its keypoints file).
pub fn parse_obj_id(name: &str) -> Option<u32> {
    let stem = name.strip_prefix("obj_")?;
    let digits = stem.split('.').next()?;
    if stem[digits.len()..].contains("keypoints") {
        return None;
    }
    digits.parse().ok()
}

/// Loads every `obj_XXXXXX.{ply,obj}` in `dir` with `base` options (per-model diameter and
/// keypoints come from the folder's files when present).
pub fn load_models_dir(dir: &Path, base: &CadModelOptions) -> Result<ModelLibrary> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut meshes = BTreeMap::new();
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let lower = name.to_ascii_lowercase();
        if !(lower.ends_with(".ply") || lower.ends_with(".obj")) {
            continue;
        }
        if let Some(id) = parse_obj_id(&name) {
            // A .ply wins over an .obj of the same id.
            if lower.ends_with(".ply") || !meshes.contains_key(&id) {
                meshes.insert(id, entry.path());
            }
        }
    }
    if meshes.is_empty() {
        return Err(Error::parse(
            dir,
            "models",
            "no obj_XXXXXX.ply or .obj meshes found",
        ));
    }
    let info_path = dir.join("models_info.json");
    let info = if info_path.exists() {
        parse_models_info(&info_path, &crate::io::read(&info_path)?)?
    } else {
        BTreeMap::new()
    };
    // Each model's samples, grids, trees and BVH are built on their own thread; the models
    // come back in id order, and the first failing model (in id order) names the error, as a
    // sequential load would.
    let meshes: Vec<(u32, std::path::PathBuf)> = meshes.into_iter().collect();
    let built: Vec<Result<CadModel>> = meshes
        .par_iter()
        .map(|(id, path)| {
            let id = *id;
            let mesh = load_mesh(path)?;
            let kp_path = dir.join(format!("obj_{id:06}.keypoints.json"));
            let keypoints = if kp_path.exists() {
                Some(read_keypoints(&kp_path)?)
            } else {
                None
            };
            let diameter = info
                .get(&id.to_string())
                .and_then(|i| i.diameter)
                .map(|d| d as f32);
            let options = CadModelOptions {
                keypoints,
                diameter,
                ..base.clone()
            };
            CadModel::new(id, mesh, options, &path.display().to_string())
        })
        .collect();
    let models = built.into_iter().collect::<Result<Vec<_>>>()?;
    Ok(ModelLibrary::new(models))
}
