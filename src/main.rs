//! The `certipose` command line: `demo`, `synth`, `correct`, `certify`, `eval`, `merge`,
//! `experiment`, `bench`, `render`. Every failure prints one line `error: …` naming the file and
//! field and exits with status 1.

mod cli;

use clap::Parser;

fn main() {
    certipose::gpu::device::ensure_runtime_dir();
    let args = cli::Cli::parse();
    if let Err(e) = cli::run(args) {
        // One line, whatever the underlying parser's message looks like.
        let message = e.to_string();
        let parts: Vec<&str> = message
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .collect();
        eprintln!("error: {}", parts.join("; "));
        std::process::exit(1);
    }
}
