//! `certipose eval`: ADD-S metrics of a results file.

use std::path::PathBuf;

use clap::Args;

use certipose::evaluation::{evaluate, format_table, EvalOptions};
use certipose::Result;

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
}

pub fn run(args: EvalArgs) -> Result<()> {
    let library = load_library(&args.dataset.models_dir())?;
    let opts = EvalOptions {
        dataset: args.dataset.dataset.clone(),
        split: args.dataset.split.clone(),
        results: args.results.clone(),
        certificates: args.certificates.clone(),
    };
    let report = evaluate(&opts, &library)?;
    print!("{}", format_table(&report));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report).expect("serialisable");
        certipose::io::write_atomic(path, text.as_bytes())?;
    }
    Ok(())
}
