//! CAD models: meshes from PLY/OBJ, keypoints, dense samples, diameter, the per-model BVH for
//! ray casting, and the BOP `models/` folder loader.

pub mod bvh;
pub mod cad;
pub mod keypoints;
pub mod library;
pub mod mesh;
pub mod obj;
pub mod ply;
pub mod symmetry;
pub mod turns;

pub use bvh::MeshBvh;
pub use cad::{CadModel, CadModelOptions};
pub use library::{load_mesh, load_models_dir, ModelLibrary};
pub use mesh::Mesh;
