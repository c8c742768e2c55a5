//! Cameras, observations and CPU ray casting of posed meshes.

pub mod camera;
pub mod observation;
pub mod raycast;
pub mod simulate;

pub use camera::Camera;
pub use observation::{MaskRegion, Observation};
pub use raycast::MeshBvh;
