//! The `bevheight` command-line front door: one binary, one subcommand per job.

fn main() -> std::process::ExitCode {
    bevheight::cli::main()
}
