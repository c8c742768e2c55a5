//! The ensemble of estimators (paper §IV, docs/ARCHITECTURE.md §7): selection of the output among K corrected
//! estimates, the self-training losses, pseudo-labels, and the outlier-robust point-cloud
//! processing (robust pooling) of §V.

pub mod losses;
pub mod pooling;
pub mod select;
pub mod terms;

pub use losses::{loss_self, loss_sup};
pub use pooling::RobustPooling;
pub use select::select_output;
