//! `bevheight` with the heap meter installed: `bevheight-fuzz bench fuzz …` checks every fuzz
//! case's peak allocation against its bound.
//!
//! The meter is a separate binary because counting every allocation costs the network dearly
//! (`bench model`, golden small on one core: 111 → 180 ms per frame); the main binary runs
//! without it and `bench fuzz` there reports no allocation figures.

use clap::Parser;

/// The system allocator, with the byte meter `bench fuzz` reads.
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
