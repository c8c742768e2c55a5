//! `certificates.jsonl`: one JSON object per estimate (docs/ARCHITECTURE.md §11), with the keys the spec
//! requires plus `row` (the estimate's row in its predictions file), `gt_index` (the matched
//! mask), the certified pose `R`/`t`, point and mask counts, and `skipped` (null, or the
//! reason the estimate could not be processed).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// One line of `certificates.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CertificateRecord {
    pub scene_id: u32,
    pub im_id: u32,
    pub obj_id: u32,
    /// Position of the estimator in `--predictions` (0-based).
    pub estimator: usize,
    /// Row of the estimate in its predictions file (0-based, header not counted).
    pub row: usize,
    /// Instance index of the matched mask in `scene_gt.json`.
    pub gt_index: Option<usize>,
    pub frac3d: Option<f32>,
    pub oc3d: bool,
    pub ratio2d: Option<f32>,
    pub oc2d: bool,
    pub oc: bool,
    /// Final corrector objective F (null without correction).
    pub objective: Option<f32>,
    /// Corrector iterations (0 without correction).
    pub iterations: u32,
    /// n, observed points.
    pub points: u32,
    /// |M|, detected mask pixels.
    pub mask_pixels: u32,
    /// The certified pose, R row-major.
    #[serde(rename = "R")]
    pub r: Option<[f32; 9]>,
    /// The certified pose, t in mm.
    pub t: Option<[f32; 3]>,
    /// Why the estimate was not processed (null when it was).
    pub skipped: Option<String>,
    /// The corrector diverged on this estimate: it is skipped (its input pose kept in the
    /// corrected CSV) and never certified. Absent in files written before the field existed.
    #[serde(default)]
    pub diverged: bool,
}

/// Serializes records, one per line.
pub fn format_records(records: &[CertificateRecord]) -> String {
    let mut s = String::with_capacity(records.len() * 320);
    for r in records {
        s.push_str(&serde_json::to_string(r).expect("serialisable"));
        s.push('\n');
    }
    s
}

/// Writes `certificates.jsonl` atomically.
pub fn write_records(path: &Path, records: &[CertificateRecord]) -> Result<()> {
    crate::io::write_atomic(path, format_records(records).as_bytes())
}

/// Reads a `certificates.jsonl` (lines numbered from 1 in errors).
pub fn read_records(path: &Path) -> Result<Vec<CertificateRecord>> {
    let bytes = crate::io::read(path)?;
    let text = String::from_utf8(bytes).map_err(|_| Error::parse(path, "encoding", "not UTF-8"))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map_err(|e| Error::parse(path, format!("line {}", i + 1), e.to_string()))
        })
        .collect()
}
