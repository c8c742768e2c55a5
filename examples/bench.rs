//! `cargo run --release --example bench -- [--backend gpu,cpu] [--batches 1,64,1024] [--json F]`:
//! the engine benchmark until the `certipose bench` subcommand is wired to the same code.

use clap::Parser;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    opts: certipose::bench::BenchOptions,
}

fn main() {
    let cli = Cli::parse();
    match certipose::bench::run(&cli.opts) {
        Ok(rows) => certipose::bench::print_table(&rows),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
