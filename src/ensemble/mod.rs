//! The ensemble of estimators (paper §IV, docs/ARCHITECTURE.md §7): selection of the output
//! among K corrected estimates, the self-training losses (the CPU reference of the paper's
//! equations, [`losses`], and the batched loss terms of the training step, [`terms`]). The
//! robust pooling of §V is the PyTorch layer of `certipose.selftrain` (docs/ARCHITECTURE.md §8).

pub mod losses;
pub mod select;
pub mod terms;

pub use losses::{loss_self, loss_sup};
pub use select::select_output;
