//! Batches of instances in structure-of-arrays form with CSR offsets for the variable-length
//! parts (point clouds, keypoints), as the GPU consumes them (DESIGN §2). No padding
//! sentinels: instance `i` owns `points[point_offsets[i]..point_offsets[i + 1]]`.

use glam::Vec3;

use crate::corrector::solve::check_problem;
use crate::error::Result;
use crate::math::Pose;
use crate::model::ModelLibrary;
use crate::scene::{Camera, MaskRegion};

/// (observation, estimate) pairs to correct.
#[derive(Clone, Debug, Default)]
pub struct CorrectionBatch {
    /// Index into [`ModelLibrary::models`], per instance.
    pub model: Vec<u32>,
    pub point_offsets: Vec<u32>,
    /// Observed points, camera frame, mm.
    pub points: Vec<Vec3>,
    pub keypoint_offsets: Vec<u32>,
    /// Detected keypoints ỹ, camera frame, mm.
    pub keypoints: Vec<Vec3>,
}

impl CorrectionBatch {
    pub fn new() -> Self {
        CorrectionBatch {
            point_offsets: vec![0],
            keypoint_offsets: vec![0],
            ..Default::default()
        }
    }

    /// Appends an instance after checking it (points present, keypoint count matches).
    pub fn push(
        &mut self,
        library: &ModelLibrary,
        model: usize,
        points: &[Vec3],
        keypoints: &[Vec3],
    ) -> Result<()> {
        check_problem(&library.models[model], points, keypoints)?;
        self.model.push(model as u32);
        self.points.extend_from_slice(points);
        self.point_offsets.push(self.points.len() as u32);
        self.keypoints.extend_from_slice(keypoints);
        self.keypoint_offsets.push(self.keypoints.len() as u32);
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.model.len()
    }

    pub fn is_empty(&self) -> bool {
        self.model.is_empty()
    }

    pub fn points_of(&self, i: usize) -> &[Vec3] {
        &self.points[self.point_offsets[i] as usize..self.point_offsets[i + 1] as usize]
    }

    pub fn keypoints_of(&self, i: usize) -> &[Vec3] {
        &self.keypoints[self.keypoint_offsets[i] as usize..self.keypoint_offsets[i + 1] as usize]
    }
}

/// Poses to certify against observations.
#[derive(Clone, Debug, Default)]
pub struct CertificateBatch {
    pub model: Vec<u32>,
    pub poses: Vec<Pose>,
    pub cameras: Vec<Camera>,
    /// Detected masks, cropped to their bounding boxes.
    pub masks: Vec<MaskRegion>,
    pub point_offsets: Vec<u32>,
    pub points: Vec<Vec3>,
}

impl CertificateBatch {
    pub fn new() -> Self {
        CertificateBatch {
            point_offsets: vec![0],
            ..Default::default()
        }
    }

    pub fn push(
        &mut self,
        model: usize,
        pose: Pose,
        camera: Camera,
        mask: MaskRegion,
        points: &[Vec3],
    ) {
        self.model.push(model as u32);
        self.poses.push(pose);
        self.cameras.push(camera);
        self.masks.push(mask);
        self.points.extend_from_slice(points);
        self.point_offsets.push(self.points.len() as u32);
    }

    pub fn len(&self) -> usize {
        self.model.len()
    }

    pub fn is_empty(&self) -> bool {
        self.model.is_empty()
    }

    pub fn points_of(&self, i: usize) -> &[Vec3] {
        &self.points[self.point_offsets[i] as usize..self.point_offsets[i + 1] as usize]
    }
}
