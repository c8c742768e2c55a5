//! The robust corrector (docs/ARCHITECTURE.md §5) and the baselines it is compared with: Naive, Naive + ICP,
//! and the non-robust corrector (`CorrectorParams::non_robust`).

pub mod icp;
pub mod objective;
pub mod params;
pub mod point_block;
pub mod point_block16;
pub mod point_block8;
pub mod refine;
pub mod search_memory;
pub mod solve;

pub use icp::{icp, IcpEstimation, IcpParams};
pub use params::{CorrectorParams, StopRule};
pub use solve::{
    backward_delta, correct, correct_on, correct_remembering, diverged, keypoints_from_pose,
    naive_pose, Correction, DIVERGENCE_FACTOR,
};

use serde::{Deserialize, Serialize};

/// Which correction a run applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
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
    /// convergence, then a TLS point-to-plane refinement; with a depth image, depth-checked
    /// ([`crate::multistart`]).
    Multistart,
}

impl Method {
    /// Every method, in the order `--help` lists them.
    pub const ALL: [Method; 5] = [
        Method::Robust,
        Method::Nonrobust,
        Method::Naive,
        Method::Icp,
        Method::Multistart,
    ];

    /// The corrector parameters multistart sets itself in every stage (the rest, κ, θ, c̄ and
    /// the step, it takes from the run's corrector parameters).
    pub const MULTISTART_SETS: [&'static str; 5] =
        ["max_iterations", "tolerance", "stop", "momentum", "robust"];

    /// Whether the method ignores corrector parameter `key`, and why: the one rule behind the
    /// warnings of `--config` and Python (a config shared by several methods stays valid).
    pub fn ignores(&self, key: &str) -> Option<&'static str> {
        match self {
            Method::Naive | Method::Icp => Some("the method runs no corrector"),
            Method::Multistart if Method::MULTISTART_SETS.contains(&key) => {
                Some("multistart sets its stages' schedules itself (see its multistart settings)")
            }
            Method::Robust | Method::Nonrobust if key == "robust" => Some("set by method"),
            _ => None,
        }
    }

    /// Whether the method runs the corrector (and so has an objective): not Naive nor ICP.
    pub fn runs_corrector(&self) -> bool {
        !matches!(self, Method::Naive | Method::Icp)
    }

    /// The method's name on the command line, in configs and in Python.
    pub fn name(&self) -> &'static str {
        match self {
            Method::Robust => "robust",
            Method::Nonrobust => "nonrobust",
            Method::Naive => "naive",
            Method::Icp => "icp",
            Method::Multistart => "multistart",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;

    /// The method [`Method::name`] names; the error lists them all.
    fn from_str(s: &str) -> Result<Self, String> {
        crate::error::from_name(s, &Method::ALL, Method::name, "method")
    }
}
