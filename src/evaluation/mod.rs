//! `certipose eval`: ADD-S of BOP results against `scene_gt.json`, summarized as accuracy at
//! 0.05·D, VOCap AUC at 0.1·D and at 100 mm, per object and overall (DESIGN §9, §11), with the
//! certified fraction and the accuracy of certified estimates when a `certificates.jsonl` is
//! given.

pub mod adds;
pub mod kdtree;
pub mod report;

pub use adds::AddsIndex;
pub use kdtree::KdTree;
pub use report::{evaluate, format_table, EvalOptions, EvalReport, Metrics};
