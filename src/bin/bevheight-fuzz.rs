//! `bevheight` with the heap meter installed: `bevheight-fuzz bench fuzz …` checks every fuzz
//! case's peak allocation against its bound.
//!
//! The meter is a separate binary so that the node and the benchmarks never pay for counting
//! every allocation; the main binary runs without it and `bench fuzz` there reports no
//! allocation figures.

/// The system allocator, with the byte meter `bench fuzz` reads.
#[global_allocator]
static ALLOCATOR: bevheight::heap::MeteredAllocator = bevheight::heap::MeteredAllocator;

fn main() -> std::process::ExitCode {
    bevheight::cli::main()
}
