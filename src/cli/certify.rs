//! `certipose certify`: certificates of given poses, no correction.

use clap::Args;

use certipose::pipeline::Mode;
use certipose::Result;

use super::correct::{execute, RunArgs};

#[derive(Debug, Args)]
pub struct CertifyArgs {
    #[command(flatten)]
    pub run: RunArgs,
}

pub fn run(args: CertifyArgs) -> Result<()> {
    execute(&args.run, Vec::new(), Mode::Certify)
}
