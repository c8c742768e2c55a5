//! `certipose merge`: join sharded outputs.

use std::path::PathBuf;

use clap::Args;

use certipose::pipeline::merge_shards;
use certipose::Result;

#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Output folder of the merged files.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The shards' output folders.
    #[arg(required = true, value_name = "SHARD_DIR")]
    pub shards: Vec<PathBuf>,
}

pub fn run(args: MergeArgs) -> Result<()> {
    for p in merge_shards(&args.shards, &args.out)? {
        say!("  {}", p.display());
    }
    Ok(())
}
