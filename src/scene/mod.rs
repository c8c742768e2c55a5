//! Cameras, observations, depth maps and CPU ray casting of posed meshes.

pub mod camera;
pub mod depth_map;
pub mod depth_noise;
pub mod observation;

pub use camera::Camera;
pub use depth_map::DepthMap;
pub use observation::{MaskRegion, Observation};
