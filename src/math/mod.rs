//! Small, dependency-free math shared by every stage: the seeded RNG, the 3×3 Jacobi SVD,
//! Kabsch registration and rigid poses. The SVD and Kabsch are written so that
//! `shaders/shared/svd3.wgsl` and `shaders/shared/kabsch.wgsl` are line-by-line ports.

pub mod isa;
pub mod kabsch;
pub mod pose;
pub mod rng;
pub mod svd3;

pub use kabsch::{kabsch, kabsch_of_pairs, kabsch_of_sums, Kabsch, PairSums};
pub use pose::Pose;
pub use rng::Rng;
pub use svd3::{svd3, Svd3};
