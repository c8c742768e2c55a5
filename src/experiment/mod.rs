//! Re-measuring the paper's claims with certipose on its own data: sweeps, CSV tables, SVG
//! plots and overlay pictures.

pub mod corrector;
pub mod overlay;
pub mod plot;
pub mod stats;

pub use corrector::{run_corrector_experiment, CorrectorExperiment};
