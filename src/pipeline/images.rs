//! Loading what one image contributes: its camera, depth and the masks of the instances whose
//! objects were estimated. Scene-level files are read once per scene and cached. Missing or
//! inconsistent files are errors naming the file and field; an empty mask is not an error
//! here (the estimate matched to it is skipped).

use std::collections::{BTreeMap, HashSet};
use std::path::Path;

use crate::bop::{
    read_depth, read_mask, read_scene_camera, read_scene_gt, DepthImage, GtInstance, ImageCamera,
    SceneDir,
};
use crate::error::{Error, Result};
use crate::scene::{Camera, MaskRegion};

/// One scene's annotation files.
pub struct SceneFiles {
    pub dir: SceneDir,
    pub cameras: BTreeMap<u32, ImageCamera>,
    pub gt: BTreeMap<u32, Vec<GtInstance>>,
}

impl SceneFiles {
    /// Reads `scene_camera.json` and `scene_gt.json` (obj_ids; poses with `with_poses`).
    pub fn load(dataset: &Path, split: &str, scene_id: u32, with_poses: bool) -> Result<Self> {
        let dir = SceneDir::new(dataset, split, scene_id);
        if !dir.path.is_dir() {
            return Err(Error::io(
                &dir.path,
                std::io::Error::new(std::io::ErrorKind::NotFound, "scene folder not found"),
            ));
        }
        let cameras = read_scene_camera(&dir.scene_camera())?;
        let gt = read_scene_gt(&dir.scene_gt(), with_poses)?;
        Ok(SceneFiles { dir, cameras, gt })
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

/// Loads image `im_id` of `scene` with the masks in `mask_folder` of the instances whose
/// obj_id is in `wanted`.
pub fn load_image(
    scene: &SceneFiles,
    im_id: u32,
    mask_folder: &str,
    wanted: &HashSet<u32>,
) -> Result<ImageData> {
    let cam = scene.cameras.get(&im_id).ok_or_else(|| {
        Error::parse(scene.dir.scene_camera(), im_id.to_string(), "image missing")
    })?;
    let depth = read_depth(&scene.dir.depth(im_id))?;
    let camera = Camera::from_k(cam.k, depth.width, depth.height);
    let instances = scene.instances(im_id)?.to_vec();
    let masks = instances
        .iter()
        .enumerate()
        .map(|(g, inst)| {
            if wanted.contains(&inst.obj_id) {
                read_mask(
                    &scene.dir.mask(mask_folder, im_id, g),
                    depth.width,
                    depth.height,
                )
                .map(Some)
            } else {
                Ok(None)
            }
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(ImageData {
        camera,
        depth,
        depth_scale: cam.depth_scale,
        instances,
        masks,
    })
}
