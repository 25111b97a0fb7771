//! The `bevheight` command-line front door: one binary, one subcommand per job.

use clap::Parser;

fn main() -> std::process::ExitCode {
    bevheight::cli::retain_freed_memory();
    bevheight::cli::init_tracing();
    let cli = bevheight::cli::Cli::parse();
    match bevheight::cli::run(cli) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::from(1)
        }
    }
}
