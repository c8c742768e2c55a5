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
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        // Mesa warns on every device creation without one.
        let dir = std::env::temp_dir().join("certipose-xdg");
        if std::fs::create_dir_all(&dir).is_ok() {
            use std::os::unix::fs::PermissionsExt;
            let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
    match certipose::bench::run(&cli.opts) {
        Ok(rows) => certipose::bench::print_table(&rows),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
