//! `certipose eval`: ADD-S of BOP results against `scene_gt.json`, summarized as accuracy at
//! 0.05·D, VOCap AUC at 0.1·D and at 100 mm, per object and overall (docs/ARCHITECTURE.md §9, §11), with the
//! certified fraction and the accuracy of certified estimates when a `certificates.jsonl` is
//! given. ADD-S uses the models' vertex k-d trees ([`crate::model::CadModel::add_s`]). With
//! BOP19 options, also bop_toolkit's average recalls AR_VSD, AR_MSSD, AR_MSPD ([`bop19`]).

pub mod bop19;
pub mod pose_error;
pub mod report;

pub use bop19::{evaluate_bop19, Bop19Options, Bop19Report};
pub use report::{evaluate, evaluate_with, format_table, EvalOptions, EvalReport, Metrics};
