//! `certipose bench`: the engine benchmark (`certipose::bench`) with its command-line defaults,
//! then its table and, when the CPU was timed, its roofline (docs/PERFORMANCE.md).

use std::path::PathBuf;

use clap::Args;

use certipose::backend::BackendKind;
use certipose::bench::{print_roofline, print_table, run as run_bench, BenchOptions};

/// Options of `certipose bench`.
#[derive(Clone, Debug, Args)]
pub struct BenchArgs {
    /// Backends to time, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "gpu,cpu", value_parser = super::choices::backend())]
    pub backend: Vec<BackendKind>,
    /// Batch sizes (instances per call), comma separated.
    #[arg(long, value_delimiter = ',', default_value = "1,64,1024")]
    pub batches: Vec<usize>,
    /// Write the rows as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Fewer repetitions and at most 64 instances per batch (smoke test).
    #[arg(long)]
    pub quick: bool,
    /// Folder with the bundled models.
    #[arg(long, default_value = "assets/models")]
    pub models: PathBuf,
    /// Seed of the synthetic instances.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Observations per training step (× 2 estimators), comma separated; 0 for none (only the
    /// corrector and certificate rows).
    #[arg(long, value_delimiter = ',', default_value = "20,1024")]
    pub training_batches: Vec<usize>,
}

pub fn run(a: BenchArgs) -> certipose::Result<()> {
    let opts = BenchOptions {
        backend: a.backend,
        batches: a.batches,
        json: a.json,
        quick: a.quick,
        models: a.models,
        seed: a.seed,
        training_batches: a.training_batches.into_iter().filter(|&b| b > 0).collect(),
    };
    let (rows, machine) = run_bench(&opts)?;
    print_table(&rows);
    if let Some(m) = &machine {
        println!();
        print_roofline(&rows, m);
    }
    Ok(())
}
