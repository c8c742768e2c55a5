//! Pseudo-labels (docs/ARCHITECTURE.md §7): the certified ensemble outputs written as BOP ground truth, so
//! any BOP-trained estimator can be retrained on them. `pseudo_labels/<scene_id:06>/
//! scene_gt.json` holds, per image, `{"obj_id", "cam_R_m2c", "cam_t_m2c"}` entries (BOP keys)
//! plus `"certificate": {"estimator", "row", "gt_index", …}` with the certificate's values under
//! its kind's names (`frac3d`, `oc3d`, `ratio2d`, `oc2d`, or the depth certificate's
//! `depth_agreement`, `oc_depth`, `mask_agreement`, `oc_mask`), which BOP readers ignore. Per observation (image, matched instance) the label is the first certified
//! estimate in the estimators' order, as in `ensemble.csv`; observations with no certified
//! estimate get no label.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::records::{CertificateRecord, CertificateValues};
use crate::error::Result;

/// One label: BOP's scene_gt keys plus the certificate that admitted it. Written from f32 so
/// the numbers read exactly as in `certificates.jsonl`.
#[derive(Serialize)]
#[expect(non_snake_case, reason = "BOP's key names")]
struct Label {
    obj_id: u32,
    cam_R_m2c: [f32; 9],
    cam_t_m2c: [f32; 3],
    certificate: LabelCertificate,
}

#[derive(Serialize)]
struct LabelCertificate {
    estimator: usize,
    row: usize,
    gt_index: usize,
    #[serde(flatten)]
    values: CertificateValues,
}

/// Writes the pseudo-labels of `records` under `out/pseudo_labels/`; returns the files.
pub fn write_pseudo_labels(out: &Path, records: &[CertificateRecord]) -> Result<Vec<PathBuf>> {
    // (scene, image, instance) → the certified record of the lowest estimator index.
    let mut best: BTreeMap<(u32, u32, usize), &CertificateRecord> = BTreeMap::new();
    for r in records.iter().filter(|r| r.oc && r.skipped.is_none()) {
        let (Some(g), Some(_), Some(_)) = (r.gt_index, r.r, r.t) else {
            continue;
        };
        let slot = best.entry((r.scene_id, r.im_id, g)).or_insert(r);
        if (r.estimator, r.row) < (slot.estimator, slot.row) {
            *slot = r;
        }
    }
    let mut scenes: BTreeMap<u32, BTreeMap<u32, Vec<Label>>> = BTreeMap::new();
    for ((scene, im, g), r) in &best {
        let entry = Label {
            obj_id: r.obj_id,
            cam_R_m2c: r.r.expect("filtered"),
            cam_t_m2c: r.t.expect("filtered"),
            certificate: LabelCertificate {
                estimator: r.estimator,
                row: r.row,
                gt_index: *g,
                values: r.values,
            },
        };
        scenes
            .entry(*scene)
            .or_default()
            .entry(*im)
            .or_default()
            .push(entry);
    }
    let mut written = Vec::new();
    for (scene, images) in scenes {
        // Keys in numeric image order, as BOP writes them.
        let ordered: Vec<(u32, Vec<Label>)> = images.into_iter().collect();
        let mut text = String::from("{\n");
        for (i, (im, entries)) in ordered.iter().enumerate() {
            let sep = if i + 1 < ordered.len() { "," } else { "" };
            text.push_str(&format!(
                "  \"{im}\": {}{sep}\n",
                serde_json::to_string(entries).expect("serialisable")
            ));
        }
        text.push_str("}\n");
        let path = out
            .join("pseudo_labels")
            .join(format!("{scene:06}"))
            .join("scene_gt.json");
        crate::io::write_atomic(&path, text.as_bytes())?;
        written.push(path);
    }
    Ok(written)
}
