//! The batch pipeline behind `certipose correct`, `certify` and `merge`: read a BOP split and
//! one or more estimators' predictions, match each estimate to its mask, back-project the
//! observed points, correct (or not) and certify through a [`crate::backend::Backend`], pick
//! the ensemble output, and write BOP results plus `certificates.jsonl` (docs/ARCHITECTURE.md §7, §11).

pub mod config;
pub mod inputs;
pub mod journal;
pub mod merge;
pub mod noise;
pub mod progress;
pub mod pseudo_labels;
pub mod records;
pub mod run;
pub mod shard;

pub use config::ParamsConfig;
pub use merge::merge_shards;
pub use progress::{reporter, Progress, Silent};
pub use records::{CertificateRecord, CertificateValues};
pub use run::{run, Mode, RunOptions, RunSummary};
pub use shard::Shard;
