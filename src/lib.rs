//! certipose: correct object pose estimates against depth and certify which corrected
//! estimates are observably correct (Talak et al., RSS 2023), on the GPU with wgpu and with a
//! CPU twin of every kernel.
//!
//! Stages, in the order data flows through them:
//! - [`model`]: CAD models (mesh, keypoints, dense samples, diameter, acceleration structures);
//! - [`math`]: Kabsch registration on a fixed-sweep Jacobi SVD;
//! - [`nn`]: brute-force and candidate-grid nearest neighbours in the model frame;
//! - [`corrector`]: the robust corrector and the baselines;
//! - [`certificate`]: 3D and 2D certificates of observable correctness;
//! - [`metrics`]: ADD, ADD-S, accuracy and AUC;
//! - [`training`]: the batched training step of ensemble self-training (losses, gradients).

pub mod backend;
pub mod batch;
pub mod bench;
pub mod bop;
pub mod centroid;
pub mod certificate;
pub mod correction;
pub mod corrector;
pub mod ensemble;
pub mod error;
pub mod evaluation;
pub mod experiment;
pub mod gpu;
pub mod io;
pub mod math;
pub mod metrics;
pub mod model;
pub mod multistart;
pub mod nn;
pub mod pipeline;
pub mod scene;
pub mod synth;
pub mod training;

pub use error::{Error, Result};
