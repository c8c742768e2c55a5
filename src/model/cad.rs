//! The CAD model the corrector and certificates work with (docs/ARCHITECTURE.md §2): mesh, keypoints, dense
//! samples, diameter, and the model-frame acceleration structures (candidate grid, BVH) built
//! once per model.

use std::sync::OnceLock;

use glam::Vec3;

use super::bvh::MeshBvh;
use super::keypoints::{farthest_point_keypoints, DEFAULT_KEYPOINTS};
use super::mesh::Mesh;
use crate::error::{Error, Result};
use crate::nn::{CandidateGrid, KdTree, SampleIndex};

/// Number of dense surface samples C per model (authors' code).
pub const DEFAULT_DENSE_SAMPLES: usize = 1000;
/// Surface samples the 3D certificate measures distances to. Denser than the corrector's:
/// 1000 samples lie ~8 mm apart on the bundled mug, more than ε3D·D = 5 mm, so with them even
/// the true pose explains only ~80% of a clean cloud and is never certified.
pub const DEFAULT_CERTIFICATE_SAMPLES: usize = 4000;
/// Truncation radius of the default candidate grid, as a fraction of D (the corrector's c̄).
pub const DEFAULT_GRID_RADIUS: f32 = 0.1;
/// Radius of the certificate samples' second, finer grid (fraction of D): ICP's default
/// correspondence distance, above the 3D certificate's default ε3D (0.04). Its lists hold the
/// samples within this radius instead of [`DEFAULT_GRID_RADIUS`], about a quarter as many on a
/// surface, which is what the queries of points far from the model scan.
pub const FINE_GRID_RADIUS: f32 = 0.05;

/// How to assemble a [`CadModel`].
#[derive(Clone, Debug)]
pub struct CadModelOptions {
    /// Keypoints in mm; `None` → farthest-point sampling of [`DEFAULT_KEYPOINTS`] vertices.
    pub keypoints: Option<Vec<Vec3>>,
    /// Diameter in mm (BOP `models_info.json`); `None` → maximum vertex distance.
    pub diameter: Option<f32>,
    pub dense_samples: usize,
    /// Samples for the 3D certificate (see [`DEFAULT_CERTIFICATE_SAMPLES`]).
    pub certificate_samples: usize,
    pub sample_seed: u64,
    /// Candidate-grid radius as a fraction of D; must be ≥ every c̄ that will be used.
    pub grid_radius: f32,
}

impl Default for CadModelOptions {
    fn default() -> Self {
        CadModelOptions {
            keypoints: None,
            diameter: None,
            dense_samples: DEFAULT_DENSE_SAMPLES,
            certificate_samples: DEFAULT_CERTIFICATE_SAMPLES,
            sample_seed: 0,
            grid_radius: DEFAULT_GRID_RADIUS,
        }
    }
}

/// A CAD model with everything pose-independent precomputed.
pub struct CadModel {
    /// BOP object id.
    pub id: u32,
    pub mesh: Mesh,
    /// Semantic keypoints `b`, mm, model frame.
    pub keypoints: Vec<Vec3>,
    /// Dense surface samples C, mm, model frame.
    pub dense_samples: Vec<Vec3>,
    /// Diameter D, mm.
    pub diameter: f32,
    /// `dense_samples / D`: the coordinates the corrector and certificates compute in.
    pub samples_normalized: Vec<Vec3>,
    /// `keypoints / D`.
    pub keypoints_normalized: Vec<Vec3>,
    /// Candidate grid over `samples_normalized`, exact within `grid.radius` (units of D),
    /// built on first use ([`CadModel::grid`]).
    grid: OnceLock<Option<CandidateGrid>>,
    /// The 3D certificate's denser samples / D, and their grid.
    pub certificate_samples_normalized: Vec<Vec3>,
    /// Unit normal of the triangle each certificate sample lies on (model frame).
    pub certificate_normals: Vec<Vec3>,
    /// The certificate samples' grid at the model's grid radius, built on first use
    /// ([`CadModel::certificate_grid`]): the default runs search only the fine one below.
    certificate_grid: OnceLock<Option<CandidateGrid>>,
    grid_radius: f32,
    /// The certificate samples' grid at [`FINE_GRID_RADIUS`], for the queries truncated there
    /// ([`CadModel::certificate_index_within`]: the 3D certificate and the TLS refinement's
    /// nearest neighbours, on both backends).
    pub certificate_grid_fine: Option<CandidateGrid>,
    /// A k-d tree over the certificate samples / D, for nearest samples beyond the grid's
    /// radius (ICP at a correspondence distance above it).
    pub certificate_tree: KdTree,
    /// BVH over the triangles, for CPU ray casting.
    pub bvh: MeshBvh,
    /// k-d tree over the mesh vertices (model frame), for ADD-S.
    pub vertex_tree: KdTree,
    /// The candidate turns of [`super::turns`] with how far each moves the model, computed on
    /// first use ([`CadModel::turns`]).
    turns: OnceLock<Vec<super::turns::Turn>>,
}

impl std::fmt::Debug for CadModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CadModel")
            .field("id", &self.id)
            .field("vertices", &self.mesh.vertices.len())
            .field("triangles", &self.mesh.triangles.len())
            .field("keypoints", &self.keypoints.len())
            .field("diameter", &self.diameter)
            .finish()
    }
}

impl CadModel {
    /// Assembles a model; `what` names it in errors (usually the mesh file).
    pub fn new(id: u32, mesh: Mesh, options: CadModelOptions, what: &str) -> Result<Self> {
        mesh.validate(what)?;
        let diameter = match options.diameter {
            Some(d) if d.is_finite() && d > 0.0 => d,
            Some(d) => {
                return Err(Error::invalid(
                    what,
                    "diameter",
                    format!("must be a positive number, got {d}"),
                ))
            }
            None => mesh.vertex_diameter(),
        };
        if diameter.is_nan() || diameter <= 0.0 {
            return Err(Error::invalid(what, "diameter", "all vertices coincide"));
        }
        let keypoints = options
            .keypoints
            .unwrap_or_else(|| farthest_point_keypoints(&mesh.vertices, DEFAULT_KEYPOINTS));
        if keypoints.len() < 3 {
            return Err(Error::invalid(
                what,
                "keypoints",
                "need at least 3 keypoints",
            ));
        }
        if mesh.area() <= 0.0 {
            return Err(Error::invalid(what, "face", "every triangle has zero area"));
        }
        let dense_samples = mesh.sample_surface(
            options.dense_samples.max(1),
            options.sample_seed ^ id as u64,
        );
        let inv = 1.0 / diameter;
        let samples_normalized: Vec<Vec3> = dense_samples.iter().map(|p| *p * inv).collect();
        let keypoints_normalized = keypoints.iter().map(|p| *p * inv).collect();
        let certificate_faces = mesh.sample_surface_faces(
            options.certificate_samples.max(1),
            !(options.sample_seed ^ id as u64),
        );
        let certificate_samples_normalized: Vec<Vec3> =
            certificate_faces.iter().map(|(p, _)| *p * inv).collect();
        let certificate_normals: Vec<Vec3> = certificate_faces
            .iter()
            .map(|(_, f)| mesh.triangle_normal(*f))
            .collect();
        // Packed too: ICP pairs every observed point through it each iteration.
        let certificate_grid_fine = (FINE_GRID_RADIUS < options.grid_radius)
            .then(|| CandidateGrid::build(&certificate_samples_normalized, FINE_GRID_RADIUS))
            .flatten()
            .map(|g| g.packed(&certificate_samples_normalized));
        let certificate_tree = KdTree::new(&certificate_samples_normalized);
        let bvh = MeshBvh::new(&mesh);
        let vertex_tree = KdTree::new(&mesh.vertices);
        Ok(CadModel {
            id,
            mesh,
            keypoints,
            dense_samples,
            diameter,
            samples_normalized,
            keypoints_normalized,
            grid: OnceLock::new(),
            certificate_samples_normalized,
            certificate_normals,
            certificate_grid: OnceLock::new(),
            grid_radius: options.grid_radius,
            certificate_grid_fine,
            certificate_tree,
            bvh,
            vertex_tree,
            turns: OnceLock::new(),
        })
    }

    /// The candidate turns about the model's axes and how far each moves it
    /// ([`super::turns::turn_displacements`]), computed once per model.
    pub fn turns(&self) -> &[super::turns::Turn] {
        self.turns
            .get_or_init(|| super::turns::turn_displacements(self))
    }

    /// ADD-S of `estimate` against `truth` over the mesh vertices (mm).
    pub fn add_s(&self, estimate: &crate::math::Pose, truth: &crate::math::Pose) -> f32 {
        crate::metrics::add_s_with_tree(&self.mesh.vertices, &self.vertex_tree, estimate, truth)
    }

    /// The corrector's candidate grid over `samples_normalized` (packed for its SIMD search,
    /// `nn::grid`), built on first use: ICP and certificate-only runs never search it (on set
    /// A's four models the library loads in 0.073 s, against 0.115 s building it there).
    pub fn grid(&self) -> Option<&CandidateGrid> {
        self.grid
            .get_or_init(|| {
                CandidateGrid::build(&self.samples_normalized, self.grid_radius)
                    .map(|g| g.packed(&self.samples_normalized))
            })
            .as_ref()
    }

    /// The certificate samples' grid exact within the model's grid radius (0.1·D by default),
    /// built on first use: ICP, the 3D certificate and the TLS refinement at their default
    /// truncations search the fine grid alone, so a default run never builds it (half of
    /// the library's load time).
    pub fn certificate_grid(&self) -> Option<&CandidateGrid> {
        self.certificate_grid
            .get_or_init(|| {
                CandidateGrid::build(&self.certificate_samples_normalized, self.grid_radius)
            })
            .as_ref()
    }

    /// The 3D certificate's normalized samples with their grid.
    pub fn certificate_index(&self) -> SampleIndex<'_> {
        SampleIndex {
            samples: &self.certificate_samples_normalized,
            grid: self.certificate_grid(),
        }
    }

    /// The certificate samples with the finest grid exact within `r` (units of D): the same
    /// answers as [`Self::certificate_index`] for queries truncated at `r`, from shorter lists.
    pub fn certificate_index_within(&self, r: f32) -> SampleIndex<'_> {
        let fine = self
            .certificate_grid_fine
            .as_ref()
            .filter(|g| r <= g.radius);
        SampleIndex {
            samples: &self.certificate_samples_normalized,
            grid: fine.or_else(|| self.certificate_grid()),
        }
    }

    /// The normalized samples with their grid, for NN queries.
    pub fn sample_index(&self) -> SampleIndex<'_> {
        SampleIndex {
            samples: &self.samples_normalized,
            grid: self.grid(),
        }
    }
}
