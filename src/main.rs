//! The `certipose` command line: `demo`, `synth`, `correct`, `certify`, `eval`, `merge`. Every
//! failure prints one line `error: …` naming the file and field and exits with status 1.

mod cli;

use clap::Parser;

fn main() {
    let args = cli::Cli::parse();
    if let Err(e) = cli::run(args) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
