//! The GPU engine on wgpu (docs/ARCHITECTURE.md §10): device creation, WGSL kernels equal to their CPU twins,
//! and a scheduler that packs any number of instances into chunks within the adapter's limits.

pub mod certificate;
pub mod corrector;
pub mod depth_certificate;
pub mod device;
pub mod kernel;
pub mod loss_terms;
pub mod models;
pub mod nn;
pub mod profiler;
pub mod readback;
pub mod scheduler;
pub mod shaders;
pub mod types;

pub use device::GpuContext;
