//! The `bevheight` command-line front door: one binary, one subcommand per job.

use clap::Parser;

/// The system allocator, with the byte meter `bench fuzz` reads (off unless fuzzing).
#[global_allocator]
static ALLOCATOR: bevheight::heap::MeteredAllocator = bevheight::heap::MeteredAllocator;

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
