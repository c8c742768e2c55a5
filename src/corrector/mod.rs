//! The robust corrector (DESIGN §5) and the baselines it is compared with: Naive, Naive + ICP,
//! and the non-robust corrector (`CorrectorParams::non_robust`).

pub mod icp;
pub mod multistart;
pub mod objective;
pub mod params;
pub mod solve;

pub use icp::{icp, IcpParams};
pub use multistart::MultistartParams;
pub use params::{CorrectorParams, StopRule};
pub use solve::{backward_delta, correct, keypoints_from_pose, naive_pose, Correction};

use serde::{Deserialize, Serialize};

/// Which correction a run applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Robust (TLS) corrector.
    #[default]
    Robust,
    /// Non-robust corrector (ρ = z², C3PO).
    Nonrobust,
    /// Kabsch of the detected keypoints, no correction.
    Naive,
    /// Naive followed by point-to-point ICP.
    Icp,
    /// Beyond the paper: the robust corrector from 13 starting hypotheses, the best run to
    /// convergence, then a TLS point-to-point refinement ([`multistart`]).
    Multistart,
}
