//! Batches of instances in structure-of-arrays form with CSR offsets for the variable-length
//! parts (point clouds, keypoints), as the GPU consumes them (docs/ARCHITECTURE.md §2). No padding
//! sentinels: instance `i` owns `points[point_offsets[i]..point_offsets[i + 1]]`.

use std::sync::Arc;

use glam::Vec3;

use crate::corrector::solve::check_problem;
use crate::error::Result;
use crate::math::Pose;
use crate::model::ModelLibrary;
use crate::nn::NnMethod;
use crate::scene::{Camera, DepthMap, MaskRegion};

/// Variable-length rows in one buffer: row `i` is `values[offsets[i]..offsets[i + 1]]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Csr<T> {
    pub offsets: Vec<u32>,
    pub values: Vec<T>,
}

impl<T> Default for Csr<T> {
    fn default() -> Self {
        Csr {
            offsets: vec![0],
            values: Vec::new(),
        }
    }
}

impl<T: Clone> Csr<T> {
    /// Appends a row.
    pub fn push(&mut self, row: &[T]) {
        self.values.extend_from_slice(row);
        self.offsets.push(self.values.len() as u32);
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[T] {
        &self.values[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.offsets.len() - 1
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// (observation, estimate) pairs to correct.
#[derive(Clone, Debug, Default)]
pub struct CorrectionBatch {
    /// Index into [`ModelLibrary::models`], per instance.
    pub model: Vec<u32>,
    /// Observed points, camera frame, mm.
    pub points: Csr<Vec3>,
    /// Detected keypoints ỹ, camera frame, mm.
    pub keypoints: Csr<Vec3>,
}

impl CorrectionBatch {
    pub fn new() -> Self {
        Self::default()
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
        self.points.push(points);
        self.keypoints.push(keypoints);
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.model.len()
    }

    pub fn is_empty(&self) -> bool {
        self.model.is_empty()
    }

    pub fn points_of(&self, i: usize) -> &[Vec3] {
        self.points.row(i)
    }

    pub fn keypoints_of(&self, i: usize) -> &[Vec3] {
        self.keypoints.row(i)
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
    pub points: Csr<Vec3>,
    /// The observed depth of each instance's image (shared by its instances); needed by the
    /// depth certificate only.
    pub depth: Vec<Option<Arc<DepthMap>>>,
}

impl CertificateBatch {
    pub fn new() -> Self {
        Self::default()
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
        self.points.push(points);
        self.depth.push(None);
    }

    /// Attaches the observed depth of the last pushed instance's image.
    pub fn with_depth(&mut self, depth: Arc<DepthMap>) -> &mut Self {
        if let Some(d) = self.depth.last_mut() {
            *d = Some(depth);
        }
        self
    }

    pub fn len(&self) -> usize {
        self.model.len()
    }

    pub fn is_empty(&self) -> bool {
        self.model.is_empty()
    }

    pub fn points_of(&self, i: usize) -> &[Vec3] {
        self.points.row(i)
    }
}

/// Posed point clouds to query (CSR, like the other batches).
#[derive(Clone, Debug, Default)]
pub struct NnBatch {
    pub model: Vec<u32>,
    pub poses: Vec<Pose>,
    /// Exactness radius in units of D (∞ → brute force).
    pub max_dist: Vec<f32>,
    pub method: Vec<NnMethod>,
    /// Camera frame, mm.
    pub points: Csr<Vec3>,
}

impl NnBatch {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(
        &mut self,
        model: usize,
        pose: Pose,
        max_dist: f32,
        method: NnMethod,
        points: &[Vec3],
    ) {
        self.model.push(model as u32);
        self.poses.push(pose);
        self.max_dist.push(max_dist);
        self.method.push(method);
        self.points.push(points);
    }

    pub fn len(&self) -> usize {
        self.model.len()
    }

    pub fn is_empty(&self) -> bool {
        self.model.is_empty()
    }

    pub fn points_of(&self, i: usize) -> &[Vec3] {
        self.points.row(i)
    }
}

/// Which samples of each model the queries are answered against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Samples {
    /// The corrector's dense samples ([`crate::model::CadModel::sample_index`]).
    Corrector,
    /// The 3D certificate's samples ([`crate::model::CadModel::certificate_index`]).
    Certificate,
}

/// One depth render: a model of the library at a pose, seen by a camera over the region
/// `(u0, v0, width, height)` of its image.
#[derive(Clone, Copy, Debug)]
pub struct DepthRender {
    pub model: usize,
    pub pose: crate::math::Pose,
    pub camera: crate::scene::Camera,
    pub region: (u32, u32, u32, u32),
}
