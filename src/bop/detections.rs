//! Detector output as a mask source: the COCO-style JSON list the BOP challenge's default
//! detections and detectors such as Mask R-CNN or CNOS write,
//!
//! ```json
//! [{"scene_id": 1, "image_id": 3, "category_id": 5, "score": 0.98, "bbox": [x, y, w, h],
//!   "segmentation": {"size": [h, w], "counts": "<compressed RLE>" | [n0, n1, ...]}}, ...]
//! ```
//!
//! `category_id` is the obj_id; other keys (`time`, ...) are ignored. A detection's index is its
//! position among the detections of its image in file order (kept when `--det-score-min`
//! drops some), and stands where a `scene_gt.json` instance index would: `gt_index` in
//! `certificates.jsonl`. Masks are decoded only when their image is loaded, against the
//! depth image's size ([`Rle::check`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde_json::json;

use super::rle::{decode_counts, encode_counts, Rle};
use crate::error::{Error, Result};
use crate::scene::MaskRegion;

/// One detection.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    pub scene_id: u32,
    pub im_id: u32,
    pub obj_id: u32,
    pub score: f32,
    /// `[x, y, w, h]` in pixels (informational; the mask is what is used).
    pub bbox: [f32; 4],
    pub mask: Rle,
}

/// The detections of a file, grouped by image in file order.
#[derive(Clone, Debug, Default)]
pub struct DetectionSet {
    pub path: PathBuf,
    pub images: BTreeMap<(u32, u32), Vec<Detection>>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawCounts {
    Compressed(String),
    Uncompressed(Vec<u64>),
}

#[derive(Deserialize)]
struct RawSegmentation {
    size: Vec<u64>,
    counts: RawCounts,
}

#[derive(Deserialize)]
struct RawDetection {
    scene_id: u64,
    image_id: u64,
    category_id: u64,
    score: f64,
    #[serde(default)]
    bbox: Option<Vec<f64>>,
    segmentation: RawSegmentation,
}

fn id(path: &Path, field: &str, v: u64) -> Result<u32> {
    u32::try_from(v).map_err(|_| Error::parse(path, field, format!("{v} is not a 32-bit id")))
}

fn convert(path: &Path, i: usize, raw: RawDetection) -> Result<Detection> {
    let field = |f: &str| format!("[{i}].{f}");
    if !raw.score.is_finite() {
        return Err(Error::parse(path, field("score"), "not a finite number"));
    }
    let bbox = match raw.bbox {
        None => [0.0; 4],
        Some(b) => {
            let b: [f64; 4] = b.try_into().map_err(|b: Vec<f64>| {
                Error::parse(
                    path,
                    field("bbox"),
                    format!("expected [x, y, w, h], found {} numbers", b.len()),
                )
            })?;
            b.map(|x| x as f32)
        }
    };
    let [h, w]: [u64; 2] = raw.segmentation.size.as_slice().try_into().map_err(|_| {
        Error::parse(
            path,
            field("segmentation.size"),
            format!(
                "expected [height, width], found {} numbers",
                raw.segmentation.size.len()
            ),
        )
    })?;
    let height = id(path, &field("segmentation.size"), h)?;
    let width = id(path, &field("segmentation.size"), w)?;
    let counts = match raw.segmentation.counts {
        RawCounts::Compressed(s) => {
            decode_counts(&s).map_err(|m| Error::parse(path, field("segmentation.counts"), m))?
        }
        RawCounts::Uncompressed(v) => v
            .iter()
            .enumerate()
            .map(|(j, &c)| {
                u32::try_from(c).map_err(|_| {
                    Error::parse(
                        path,
                        field("segmentation.counts"),
                        format!("count {j} = {c} is larger than any image"),
                    )
                })
            })
            .collect::<Result<Vec<u32>>>()?,
    };
    let mask = Rle {
        height,
        width,
        counts,
    };
    // The size is checked against the depth image on load; the runs must at least cover the
    // size they claim.
    mask.check(width, height)
        .map_err(|m| Error::parse(path, field("segmentation.counts"), m))?;
    Ok(Detection {
        scene_id: id(path, &field("scene_id"), raw.scene_id)?,
        im_id: id(path, &field("image_id"), raw.image_id)?,
        obj_id: id(path, &field("category_id"), raw.category_id)?,
        score: raw.score as f32,
        bbox,
        mask,
    })
}

/// Parses the text of a detections file; `path` names it in errors.
pub fn parse_detections(path: &Path, text: &str) -> Result<DetectionSet> {
    let raw: Vec<RawDetection> = serde_json::from_str(text).map_err(|e| {
        Error::parse(
            path,
            "detections",
            format!(
                "{e} (expected a list of {{scene_id, image_id, category_id, score, bbox, segmentation: {{size, counts}}}})"
            ),
        )
    })?;
    let mut images: BTreeMap<(u32, u32), Vec<Detection>> = BTreeMap::new();
    for (i, r) in raw.into_iter().enumerate() {
        let d = convert(path, i, r)?;
        images.entry((d.scene_id, d.im_id)).or_default().push(d);
    }
    Ok(DetectionSet {
        path: path.to_path_buf(),
        images,
    })
}

/// Reads a detections file.
pub fn read_detections(path: &Path) -> Result<DetectionSet> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_detections(path, &text)
}

/// How [`write_detections`] writes `counts`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RleForm {
    /// COCO's compressed string (what detectors write).
    Compressed,
    /// The list of run lengths.
    Uncompressed,
}

/// Writes `detections` as a JSON list, atomically.
pub fn write_detections(path: &Path, detections: &[Detection], form: RleForm) -> Result<()> {
    let list: Vec<serde_json::Value> = detections
        .iter()
        .map(|d| {
            let counts = match form {
                RleForm::Compressed => json!(encode_counts(&d.mask.counts)),
                RleForm::Uncompressed => json!(d.mask.counts),
            };
            json!({
                "scene_id": d.scene_id,
                "image_id": d.im_id,
                "category_id": d.obj_id,
                "score": d.score,
                "bbox": d.bbox,
                "segmentation": {"size": [d.mask.height, d.mask.width], "counts": counts},
            })
        })
        .collect();
    let text = serde_json::to_string(&list).expect("serialisable");
    crate::io::write_atomic(path, text.as_bytes())
}

impl Detection {
    /// A detection of `mask` in an image of `width × height`, its bbox the mask's bounds.
    pub fn from_region(
        scene_id: u32,
        im_id: u32,
        obj_id: u32,
        score: f32,
        mask: &MaskRegion,
        width: u32,
        height: u32,
    ) -> Detection {
        let rle = Rle::from_region(mask, width, height);
        let (mut u0, mut v0, mut u1, mut v1) = (u32::MAX, u32::MAX, 0, 0);
        for (u, v) in mask.pixels() {
            (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u + 1), v1.max(v + 1));
        }
        let bbox = if u0 == u32::MAX {
            [0.0; 4]
        } else {
            [u0 as f32, v0 as f32, (u1 - u0) as f32, (v1 - v0) as f32]
        };
        Detection {
            scene_id,
            im_id,
            obj_id,
            score,
            bbox,
            mask: rle,
        }
    }

    /// The mask, checked against the depth image's size; errors name the file and entry.
    pub fn region(&self, set: &Path, index: usize, width: u32, height: u32) -> Result<MaskRegion> {
        self.mask.check(width, height).map_err(|m| {
            Error::parse(
                set,
                format!(
                    "scene {} image {} detection {index}: segmentation",
                    self.scene_id, self.im_id
                ),
                m,
            )
        })?;
        Ok(self.mask.to_region())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_count_forms_parse_to_the_same_mask() {
        let p = Path::new("d.json");
        let text = r#"[
            {"scene_id": 1, "image_id": 2, "category_id": 3, "score": 0.5, "bbox": [0,0,3,4],
             "segmentation": {"size": [4, 3], "counts": "351L1"}, "time": 0.1},
            {"scene_id": 1, "image_id": 2, "category_id": 3, "score": 0.9, "bbox": [0,0,3,4],
             "segmentation": {"size": [4, 3], "counts": [3, 5, 1, 1, 2]}},
            {"scene_id": 1, "image_id": 7, "category_id": 1, "score": 1,
             "segmentation": {"size": [4, 3], "counts": [12]}}
        ]"#;
        let set = parse_detections(p, text).unwrap();
        let d = &set.images[&(1, 2)];
        assert_eq!(d.len(), 2);
        assert_eq!(d[0].mask, d[1].mask);
        assert_eq!(d[0].mask.counts, vec![3, 5, 1, 1, 2]);
        assert_eq!((d[1].obj_id, d[1].score), (3, 0.9));
        assert_eq!(
            set.images[&(1, 7)][0].region(p, 0, 3, 4).unwrap().count(),
            0
        );
    }

    #[test]
    fn errors_name_the_entry_and_field() {
        let p = Path::new("det.json");
        let one = |seg: &str| {
            format!(
                r#"[{{"scene_id": 1, "image_id": 2, "category_id": 3, "score": 0.5, "segmentation": {seg}}}]"#
            )
        };
        let err = |seg: &str| parse_detections(p, &one(seg)).unwrap_err().to_string();
        let e = err(r#"{"size": [4, 3], "counts": [3, 5]}"#);
        assert!(
            e.starts_with("det.json: [0].segmentation.counts: counts sum to 8"),
            "{e}"
        );
        let e = err(r#"{"size": [4], "counts": [12]}"#);
        assert!(
            e.contains("[0].segmentation.size: expected [height, width]"),
            "{e}"
        );
        let e = err(r#"{"size": [4, 3], "counts": "3\u0001"}"#);
        assert!(e.contains("[0].segmentation.counts: character 1"), "{e}");
        let e = err(r#"{"size": [4, 3], "counts": [4294967296, 0]}"#);
        assert!(e.contains("larger than any image"), "{e}");
        let e = parse_detections(p, r#"[{"scene_id": 1}]"#)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("det.json: detections: missing field"), "{e}");
        let set = parse_detections(p, &one(r#"{"size": [4, 3], "counts": [12]}"#)).unwrap();
        let e = set.images[&(1, 2)][0].region(p, 0, 320, 240).unwrap_err();
        assert!(e
            .to_string()
            .contains("scene 1 image 2 detection 0: segmentation: size is [4, 3]"));
    }

    #[test]
    fn write_read_round_trip() {
        let dir = std::env::temp_dir().join(format!("certipose_det_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut m = MaskRegion::empty(2, 1, 3, 3);
        m.set(2, 1);
        m.set(4, 3);
        m.set(3, 2);
        let d = Detection::from_region(1, 2, 3, 0.75, &m, 8, 6);
        assert_eq!(d.bbox, [2.0, 1.0, 3.0, 3.0]);
        for form in [RleForm::Compressed, RleForm::Uncompressed] {
            let path = dir.join("d.json");
            write_detections(&path, std::slice::from_ref(&d), form).unwrap();
            let back = read_detections(&path).unwrap();
            let b = &back.images[&(1, 2)][0];
            assert_eq!(b, &d);
            assert_eq!(b.region(&path, 0, 8, 6).unwrap(), m);
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
