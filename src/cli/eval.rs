//! `certipose eval`: ADD-S metrics of a results file, and with `--bop19` bop_toolkit's BOP19
//! average recalls.

use std::path::PathBuf;

use clap::Args;

use certipose::backend::BackendKind;
use certipose::evaluation::{evaluate, evaluate_with, format_table, Bop19Options, EvalOptions};
use certipose::Result;

use super::backend::choose_backend;
use super::common::{load_library, DatasetArgs};

#[derive(Debug, Args)]
pub struct EvalArgs {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// BOP results CSV to evaluate (e.g. corrected_0.csv or ensemble.csv).
    #[arg(long, value_name = "CSV")]
    pub results: PathBuf,
    /// Also write the scores as JSON ({"overall": {...}, "per_object": {...}}).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// certificates.jsonl of the run that wrote the results: adds the certified fraction and
    /// the accuracy of certified estimates.
    #[arg(long, value_name = "JSONL")]
    pub certificates: Option<PathBuf>,
    /// Also the BOP19 average recall AR = (AR_VSD + AR_MSSD + AR_MSPD) / 3 as bop_toolkit
    /// computes it (6D localisation: VSD δ 15 mm, τ and thresholds 0.05..0.5, MSSD 0.05..0.5·D,
    /// MSPD 5..50 px × width/640, symmetries of models_info.json), per object and overall.
    /// Reads the depth images (VSD).
    #[arg(long)]
    pub bop19: bool,
    /// BOP19 targets (scene_id, im_id, obj_id, inst_count); default DATASET/test_targets_bop19.json
    /// when it exists, else every annotated instance with visib_fract >= 0.1.
    #[arg(long, value_name = "JSON", requires = "bop19")]
    pub targets: Option<PathBuf>,
    /// Write the BOP19 errors of every evaluated estimate against every ground truth of its
    /// object, one JSON object per line (row, gt_id, vsd per tau, mssd mm or null when
    /// infinite, mspd px).
    #[arg(long, value_name = "JSONL", requires = "bop19")]
    pub bop19_errors: Option<PathBuf>,
    /// Where BOP19's depth renders (VSD) run: gpu (the depth certificate's kernel) or cpu (its
    /// twin); default: a hardware GPU, else the CPU. Both give the same z-buffers.
    #[arg(long, value_parser = super::choices::backend(), requires = "bop19")]
    pub backend: Option<BackendKind>,
}

pub fn run(args: EvalArgs) -> Result<()> {
    let library = load_library(&args.dataset.models_dir())?;
    let opts = EvalOptions {
        dataset: args.dataset.dataset.clone(),
        split: args.dataset.split.clone(),
        results: args.results.clone(),
        certificates: args.certificates.clone(),
        bop19: args.bop19.then(|| {
            (
                args.dataset.models_dir(),
                Bop19Options {
                    targets: args.targets.clone(),
                    ..Default::default()
                },
            )
        }),
    };
    let report = if args.bop19 {
        evaluate_with(&opts, &library, choose_backend(args.backend)?.as_ref())?
    } else {
        evaluate(&opts, &library)?
    };
    print!("{}", format_table(&report));
    if let (Some(path), Some(b)) = (&args.bop19_errors, &report.bop19) {
        certipose::io::write_atomic_with(path, |w| {
            for e in &b.errors {
                serde_json::to_writer(&mut *w, e).map_err(std::io::Error::other)?;
                w.write_all(b"\n")?;
            }
            Ok(())
        })?;
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report).expect("serialisable");
        certipose::io::write_atomic(path, text.as_bytes())?;
    }
    Ok(())
}
