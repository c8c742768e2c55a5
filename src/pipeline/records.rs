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
    /// The certificate's values under the names of its kind.
    #[serde(flatten)]
    pub values: CertificateValues,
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

/// A certificate's values, named by its kind (docs/ARCHITECTURE.md §6), in `certificates.jsonl`
/// and the pseudo-labels. Lines written before the depth certificate had its own names hold
/// `frac3d`, `oc3d`, `ratio2d`, `oc2d` under either kind; they still read (as `Paper`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum CertificateValues {
    /// The depth certificate (docs/ARCHITECTURE.md §18): agree / (agree + violation) over the
    /// rendered silhouette's pixels, and the fraction of the detected mask's pixels with depth
    /// that agree with the render (null when the estimate was skipped).
    Depth {
        depth_agreement: Option<f32>,
        oc_depth: bool,
        mask_agreement: Option<f32>,
        oc_mask: bool,
    },
    /// The paper's 3D certificate (fraction of points within ε3D·D) and 2D certificate
    /// (|M ∩ M̂| / |M|); null when the estimate was skipped.
    Paper {
        frac3d: Option<f32>,
        oc3d: bool,
        ratio2d: Option<f32>,
        oc2d: bool,
    },
}

impl CertificateValues {
    /// A skipped estimate's: nothing measured (written under the paper's names, as before).
    pub const NONE: CertificateValues = CertificateValues::Paper {
        frac3d: None,
        oc3d: false,
        ratio2d: None,
        oc2d: false,
    };

    /// The values of certificate `c` of kind `kind`.
    pub fn of(
        kind: crate::certificate::CertificateKind,
        c: &crate::certificate::Certificate,
    ) -> Self {
        match kind {
            crate::certificate::CertificateKind::Depth => CertificateValues::Depth {
                depth_agreement: Some(c.frac3d),
                oc_depth: c.oc3d,
                mask_agreement: Some(c.ratio2d),
                oc_mask: c.oc2d,
            },
            _ => CertificateValues::Paper {
                frac3d: Some(c.frac3d),
                oc3d: c.oc3d,
                ratio2d: Some(c.ratio2d),
                oc2d: c.oc2d,
            },
        }
    }
}

impl CertificateRecord {
    /// The first field holding a number that is not finite. serde reads a JSON number beyond
    /// f32's range as infinity, which the writer would turn into null: such a line is refused
    /// rather than read as a value no run writes.
    fn non_finite_field(&self) -> Option<&'static str> {
        let [first, second] = match self.values {
            CertificateValues::Depth {
                depth_agreement,
                mask_agreement,
                ..
            } => [
                ("depth_agreement", depth_agreement),
                ("mask_agreement", mask_agreement),
            ],
            CertificateValues::Paper {
                frac3d, ratio2d, ..
            } => [("frac3d", frac3d), ("ratio2d", ratio2d)],
        };
        let r = self.r.iter().flatten().map(|&x| ("R", Some(x)));
        let t = self.t.iter().flatten().map(|&x| ("t", Some(x)));
        [first, second, ("objective", self.objective)]
            .into_iter()
            .chain(r)
            .chain(t)
            .find(|(_, x)| x.is_some_and(|x| !x.is_finite()))
            .map(|(name, _)| name)
    }
}

/// Writes records to `w`, one per line.
pub fn write_lines(
    w: &mut dyn std::io::Write,
    records: &[CertificateRecord],
) -> std::io::Result<()> {
    for r in records {
        serde_json::to_writer(&mut *w, r)?;
        w.write_all(b"\n")?;
    }
    Ok(())
}

/// Serializes records, one per line.
pub fn format_records(records: &[CertificateRecord]) -> String {
    let mut bytes = Vec::with_capacity(records.len() * 320);
    write_lines(&mut bytes, records).expect("writing to memory");
    String::from_utf8(bytes).expect("JSON text")
}

/// Writes `certificates.jsonl` atomically, streaming.
pub fn write_records(path: &Path, records: &[CertificateRecord]) -> Result<()> {
    crate::io::write_atomic_with(path, |w| write_lines(w, records))
}

/// Reads a `certificates.jsonl` (lines numbered from 1 in errors). A folder that holds an
/// interrupted run's journal is refused: the file beside it is not that run's.
pub fn read_records(path: &Path) -> Result<Vec<CertificateRecord>> {
    super::journal::refuse_interrupted(parent_dir(path))?;
    parse_records(path, &crate::io::read(path)?)
}

/// The folder of `path` (`.` for a bare file name).
pub(crate) fn parent_dir(path: &Path) -> &Path {
    path.parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// Parses the text `bytes` of the `certificates.jsonl` file `path` (named in errors).
pub fn parse_records(path: &Path, bytes: &[u8]) -> Result<Vec<CertificateRecord>> {
    let text =
        std::str::from_utf8(bytes).map_err(|_| Error::parse(path, "encoding", "not UTF-8"))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let line = format!("line {}", i + 1);
            let r: CertificateRecord =
                serde_json::from_str(l).map_err(|e| Error::parse(path, &line, e.to_string()))?;
            match r.non_finite_field() {
                Some(field) => Err(Error::parse(
                    path,
                    format!("{line}: {field}"),
                    "a number beyond the range of a 32-bit float",
                )),
                None => Ok(r),
            }
        })
        .collect()
}
