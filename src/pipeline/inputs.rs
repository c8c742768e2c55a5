//! The estimators of a run: each a BOP results CSV and, optionally, its detected keypoints.
//! Checks that hold for a whole file are made here and are errors (unknown obj_id, keypoints
//! not lining up with the rows); per-estimate problems are left for the run to skip.

use std::path::{Path, PathBuf};

use crate::bop::{read_keypoint_entries, read_results, KeypointEntry, ResultRow};
use crate::error::{Error, Result};
use crate::model::ModelLibrary;

/// One estimator's input.
#[derive(Clone, Debug)]
pub struct EstimatorInput {
    pub path: PathBuf,
    pub rows: Vec<ResultRow>,
    /// Detected keypoints per row; `None` → hallucinated from the pose (`ỹ = T̃·b`).
    pub keypoints: Option<Vec<KeypointEntry>>,
}

/// Loads `predictions[k]` with `keypoints[k]` (missing or `None`: pose-only).
pub fn load_estimators(
    predictions: &[PathBuf],
    keypoints: &[Option<PathBuf>],
    library: &ModelLibrary,
) -> Result<Vec<EstimatorInput>> {
    if predictions.is_empty() {
        return Err(Error::invalid(
            "command line",
            "--predictions",
            "at least one file is needed",
        ));
    }
    if keypoints.len() > predictions.len() {
        return Err(Error::invalid(
            "command line",
            "--keypoints",
            format!(
                "{} keypoint files for {} predictions files",
                keypoints.len(),
                predictions.len()
            ),
        ));
    }
    predictions
        .iter()
        .enumerate()
        .map(|(k, path)| {
            let rows = read_results(path)?;
            check_obj_ids(path, &rows, library)?;
            let kp = match keypoints.get(k).cloned().flatten() {
                Some(p) => Some(read_keypoint_entries(&p, &rows)?),
                None => None,
            };
            Ok(EstimatorInput {
                path: path.clone(),
                rows,
                keypoints: kp,
            })
        })
        .collect()
}

fn check_obj_ids(path: &Path, rows: &[ResultRow], library: &ModelLibrary) -> Result<()> {
    for (i, r) in rows.iter().enumerate() {
        if library.index_of(r.obj_id).is_none() {
            let mut known: Vec<u32> = library.models.iter().map(|m| m.id).collect();
            known.sort_unstable();
            return Err(Error::parse(
                path,
                format!("row {i}: obj_id"),
                format!(
                    "unknown obj_id {} (the models folder has {known:?})",
                    r.obj_id
                ),
            ));
        }
    }
    Ok(())
}
