//! BOP dataset input and output (bop_toolkit's formats), one file per format: the folder
//! layout, `scene_camera.json`, uint16 depth PNGs, mask PNGs, `scene_gt.json`, BOP results
//! CSVs, keypoint JSON files, the BOP19 evaluation targets and COCO-style detections with RLE masks, plus matching an estimate to its mask and back-projecting the
//! observed points. Every reader names the file and the field in its errors.

pub mod camera;
pub mod depth;
pub mod detections;
pub mod gt;
pub mod keypoints;
pub mod layout;
pub mod mask;
pub mod matching;
pub mod points;
pub mod results;
pub mod rle;
pub mod scene;
pub mod targets;

pub use camera::{read_scene_camera, write_scene_camera, ImageCamera};
pub use depth::{read_depth, write_depth, DepthImage};
pub use detections::{read_detections, write_detections, Detection, DetectionSet, RleForm};
pub use gt::{read_scene_gt, write_scene_gt, GtInstance};
pub use keypoints::{read_keypoint_entries, write_keypoint_entries, KeypointEntry};
pub use layout::SceneDir;
pub use mask::{read_mask, write_mask};
pub use matching::{assign_masks, match_mask};
pub use points::observed_points;
pub use results::{read_results, write_results, ResultRow};
pub use scene::{load_image, ImageData, MaskSource, SceneFiles, SceneReader};
pub use targets::{read_targets, read_visib_fract, Target, TARGETS_FILE};
