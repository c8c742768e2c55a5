//! Loading what one image contributes: its camera, depth and the masks of the instances whose
//! objects were estimated, from a mask folder (instances from `scene_gt.json`) or a detections
//! file (instances are the detections; `scene_gt.json` is not read). Scene-level files are
//! read once per scene and cached. Missing or inconsistent files are errors naming the file
//! and field; an empty mask is not an error here (the estimate matched to it is skipped).
//!
//! [`SceneReader`] is the one way through a split: `certipose correct`/`certify`, `render`,
//! the depth-noise estimate and the Python loader read images through it, and
//! [`ImageData::depth_mm`] is the one conversion of stored depth to millimetres.

use std::collections::{BTreeMap, HashSet};
use std::path::Path;
use std::sync::Arc;

use super::{
    read_depth, read_detections, read_mask, read_scene_camera, read_scene_gt, DepthImage,
    DetectionSet, GtInstance, ImageCamera, SceneDir,
};
use crate::error::{Error, Result};
use crate::scene::{Camera, DepthMap, MaskRegion};

/// Where the masks come from.
#[derive(Clone, Debug)]
pub enum MaskSource {
    /// PNGs `<folder>/<im_id:06>_<gt_index:06>.png` in each scene, one per `scene_gt.json`
    /// instance (`mask_visib`, `mask`, a detector's folder).
    Folder(String),
    /// A detections file (COCO RLE, [`crate::bop::detections`]); detections scoring below
    /// `score_min` are left out. The instances of an image are its detections.
    Detections {
        set: Arc<DetectionSet>,
        score_min: f32,
    },
}

impl MaskSource {
    /// Reads a detections file as a mask source.
    pub fn detections(path: &Path, score_min: f32) -> Result<Self> {
        if !score_min.is_finite() {
            return Err(Error::invalid(
                "command line",
                "--det-score-min",
                "not a finite number",
            ));
        }
        Ok(MaskSource::Detections {
            set: Arc::new(read_detections(path)?),
            score_min,
        })
    }

    /// Whether `scene_gt.json` is where the instances come from.
    pub fn uses_scene_gt(&self) -> bool {
        matches!(self, MaskSource::Folder(_))
    }

    /// Names the mask of instance `g` of image `im_id` in messages.
    pub fn mask_name(&self, im_id: u32, g: usize) -> String {
        match self {
            MaskSource::Folder(f) => format!("mask {f}/{im_id:06}_{g:06}.png"),
            MaskSource::Detections { .. } => format!("the mask of detection {g} of image {im_id}"),
        }
    }

    /// Why an estimate of `obj_id` found no instance in its image.
    pub fn no_instance(&self, obj_id: u32) -> String {
        match self {
            MaskSource::Folder(_) => {
                format!("no instance of obj_id {obj_id} in scene_gt.json for this image")
            }
            MaskSource::Detections { score_min, .. } => {
                format!("no detection of obj_id {obj_id} with score ≥ {score_min} in this image")
            }
        }
    }

    /// The images with at least one instance in scene `scene_id`, when the source lists them
    /// (detections); `None` for folders (`scene_gt.json` does).
    pub fn image_ids(&self, scene_id: u32) -> Option<Vec<u32>> {
        match self {
            MaskSource::Folder(_) => None,
            MaskSource::Detections { set, .. } => Some(
                set.images
                    .range((scene_id, 0)..=(scene_id, u32::MAX))
                    .map(|(&(_, im), _)| im)
                    .collect(),
            ),
        }
    }
}

/// One scene's annotation files.
pub struct SceneFiles {
    pub dir: SceneDir,
    pub cameras: BTreeMap<u32, ImageCamera>,
    pub gt: BTreeMap<u32, Vec<GtInstance>>,
}

impl SceneFiles {
    /// Reads `scene_camera.json` and `scene_gt.json` (obj_ids; poses with `with_poses`).
    pub fn load(dataset: &Path, split: &str, scene_id: u32, with_poses: bool) -> Result<Self> {
        let mut files = Self::cameras_only(dataset, split, scene_id)?;
        files.gt = read_scene_gt(&files.dir.scene_gt(), with_poses)?;
        Ok(files)
    }

    /// What `source` needs: with a mask folder as [`SceneFiles::load`] (poses with
    /// `with_poses`); with detections only `scene_camera.json` (`gt` stays empty).
    pub fn load_for(
        dataset: &Path,
        split: &str,
        scene_id: u32,
        source: &MaskSource,
        with_poses: bool,
    ) -> Result<Self> {
        if source.uses_scene_gt() {
            Self::load(dataset, split, scene_id, with_poses)
        } else {
            Self::cameras_only(dataset, split, scene_id)
        }
    }

    /// The scene folder (which must exist) with its `scene_camera.json`.
    fn cameras_only(dataset: &Path, split: &str, scene_id: u32) -> Result<Self> {
        let dir = SceneDir::new(dataset, split, scene_id);
        if !dir.path.is_dir() {
            return Err(Error::io(
                &dir.path,
                std::io::Error::new(std::io::ErrorKind::NotFound, "scene folder not found"),
            ));
        }
        let cameras = read_scene_camera(&dir.scene_camera())?;
        Ok(SceneFiles {
            dir,
            cameras,
            gt: BTreeMap::new(),
        })
    }

    /// The instances of image `im_id`.
    pub fn instances(&self, im_id: u32) -> Result<&[GtInstance]> {
        self.gt
            .get(&im_id)
            .map(|v| v.as_slice())
            .ok_or_else(|| Error::parse(self.dir.scene_gt(), im_id.to_string(), "image missing"))
    }
}

/// An image ready for matching and back-projection.
pub struct ImageData {
    pub camera: Camera,
    pub depth: DepthImage,
    pub depth_scale: f32,
    pub instances: Vec<GtInstance>,
    /// Masks of the instances whose obj_id is wanted (`None` for the others).
    pub masks: Vec<Option<MaskRegion>>,
}

impl ImageData {
    /// The observed depth in millimetres (stored value × `depth_scale`; 0 = missing).
    pub fn depth_mm(&self) -> DepthMap {
        self.depth.to_mm(self.depth_scale)
    }
}

/// Reads the images of one split of a dataset, in any order, with the masks of one source;
/// the annotation files of the last scene read are kept (runs go scene by scene).
pub struct SceneReader<'a> {
    dataset: &'a Path,
    split: &'a str,
    source: &'a MaskSource,
    with_poses: bool,
    scene: Option<SceneFiles>,
}

impl<'a> SceneReader<'a> {
    /// A reader of `dataset/split` with the masks of `source` (ground-truth poses not read).
    pub fn new(dataset: &'a Path, split: &'a str, source: &'a MaskSource) -> Self {
        SceneReader {
            dataset,
            split,
            source,
            with_poses: false,
            scene: None,
        }
    }

    /// Also reads the ground-truth poses of `scene_gt.json` (mask folders only: detections
    /// have no ground truth).
    pub fn with_poses(mut self, with_poses: bool) -> Self {
        self.with_poses = with_poses;
        self
    }

    /// The annotation files of scene `scene_id`.
    pub fn scene(&mut self, scene_id: u32) -> Result<&SceneFiles> {
        if self.scene.as_ref().map(|s| s.dir.scene_id) != Some(scene_id) {
            let (d, s) = (self.dataset, self.split);
            self.scene = Some(SceneFiles::load_for(
                d,
                s,
                scene_id,
                self.source,
                self.with_poses,
            )?);
        }
        Ok(self.scene.as_ref().expect("loaded above"))
    }

    /// Image `im_id` of scene `scene_id` with the masks of the instances whose obj_id is in
    /// `wanted` ([`load_image`]).
    pub fn image(&mut self, scene_id: u32, im_id: u32, wanted: &HashSet<u32>) -> Result<ImageData> {
        let source = self.source;
        let files = self.scene(scene_id)?;
        load_image(files, im_id, source, wanted)
    }
}

/// Loads image `im_id` of `scene` with the masks from `source` of the instances whose obj_id
/// is in `wanted`.
pub fn load_image(
    scene: &SceneFiles,
    im_id: u32,
    source: &MaskSource,
    wanted: &HashSet<u32>,
) -> Result<ImageData> {
    let cam = scene.cameras.get(&im_id).ok_or_else(|| {
        Error::parse(scene.dir.scene_camera(), im_id.to_string(), "image missing")
    })?;
    let depth = read_depth(&scene.dir.depth(im_id))?;
    Camera::check_k(&cam.k, Some((depth.width, depth.height)))
        .map_err(|e| Error::parse(scene.dir.scene_camera(), format!("{im_id}.cam_K"), e))?;
    let camera = Camera::from_k(cam.k, depth.width, depth.height);
    let (instances, masks) = match source {
        MaskSource::Folder(folder) => {
            let instances = scene.instances(im_id)?.to_vec();
            let masks = instances
                .iter()
                .enumerate()
                .map(|(g, inst)| {
                    if wanted.contains(&inst.obj_id) {
                        read_mask(&scene.dir.mask(folder, im_id, g), depth.width, depth.height)
                            .map(Some)
                    } else {
                        Ok(None)
                    }
                })
                .collect::<Result<Vec<_>>>()?;
            (instances, masks)
        }
        MaskSource::Detections { set, score_min } => {
            let dets = set
                .images
                .get(&(scene.dir.scene_id, im_id))
                .map(Vec::as_slice)
                .unwrap_or_default();
            let instances = dets
                .iter()
                .map(|d| GtInstance {
                    obj_id: d.obj_id,
                    pose: None,
                })
                .collect();
            let masks = dets
                .iter()
                .enumerate()
                .map(|(g, d)| {
                    if wanted.contains(&d.obj_id) && d.score >= *score_min {
                        d.region(&set.path, g, depth.width, depth.height).map(Some)
                    } else {
                        Ok(None)
                    }
                })
                .collect::<Result<Vec<_>>>()?;
            (instances, masks)
        }
    };
    Ok(ImageData {
        camera,
        depth,
        depth_scale: cam.depth_scale,
        instances,
        masks,
    })
}
