//! Command-line interface: argument definitions and dispatch to each job.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub mod average;
pub mod bench;
pub mod bench_bag;
pub mod bench_detect;
pub mod bench_frame;
pub mod bench_fuzz;
pub mod bench_ros;
pub mod bench_soak;
pub mod calib;
pub mod convert;
pub mod demo;
pub mod detect;
pub mod eval;
pub mod eval_model;
pub mod eval_output;
pub mod import;
pub mod model_args;
pub mod node;
pub mod parity;
pub mod preset;
pub mod replay;
pub mod stats;
pub mod synth;
pub mod train;

/// The Python interpreter of the benchmarks that run a Python peer or reader: `BEVHEIGHT_PYTHON`
/// when set, else the repository's `.venv` (made by `scripts/test.sh`) when run from the clone,
/// else `python3`.
pub fn python_interpreter() -> String {
    if let Ok(py) = std::env::var("BEVHEIGHT_PYTHON") {
        return py;
    }
    let venv = std::path::Path::new(".venv/bin/python");
    if venv.exists() {
        return venv.display().to_string();
    }
    "python3".to_string()
}

/// Keeps freed memory in the process instead of handing it back to the kernel after every
/// forward pass (glibc: no `mmap` for large blocks, no heap trimming). The network's feature
/// maps are megabytes each and are freed and allocated again every frame; returned to the
/// kernel, every new buffer costs a page fault per 4 KiB on first touch. Measured with
/// `bench model` on one core: golden small 155 → 123 ms, R50 448×768 1546 → 1382 ms; peak RSS
/// unchanged (the working set recurs every frame anyway). Elsewhere a no-op.
pub fn retain_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator tuning; called before any other thread runs.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

/// The whole program of both binaries (`bevheight` and `bevheight-fuzz`, which differ only in
/// their global allocator): allocator tuning, logging, the parsed command, its exit status.
pub fn main() -> std::process::ExitCode {
    retain_freed_memory();
    init_tracing();
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::from(1)
        }
    }
}

/// Top-level arguments of the `bevheight` binary.
#[derive(Debug, Parser)]
#[command(
    name = "bevheight",
    version,
    about = "Roadside BEVHeight / BEVHeight++ 3D detection"
)]
pub struct Cli {
    /// The job to run.
    #[command(subcommand)]
    pub command: Command,
}

/// Every job of the binary.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the ROS 2 node.
    Node(crate::ros::NodeArgs),
    /// Detect 3D boxes in one image.
    Detect(detect::DetectArgs),
    /// Replay a rosbag2 through the detector.
    Replay(replay::ReplayArgs),
    /// Evaluate detections (KITTI / DAIR-V2X-I AP).
    Eval(eval::EvalArgs),
    /// Convert a dataset to a rosbag2.
    #[command(subcommand)]
    Convert(convert::ConvertCommand),
    /// Generate synthetic roadside scenes.
    Synth(synth::SynthArgs),
    /// Train a model in burn.
    Train(train::TrainArgs),
    /// Import an official PyTorch checkpoint into a `.bpk` model package.
    Import(import::ImportArgs),
    /// Average several trained copies of one preset into one `.bpk` package.
    Average(average::AverageArgs),
    /// Compare the network with an official golden (tensor table; exit 1 on failure).
    Parity(parity::ParityArgs),
    /// Model presets.
    #[command(subcommand)]
    Preset(preset::PresetCommand),
    /// Benchmarks that print a table.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Inspect and validate calibration files.
    #[command(subcommand)]
    Calib(calib::CalibCommand),
    /// Run the embedded model on generated held-out scenes: annotated image, BEV plot,
    /// detections JSON and the model's AP (the README's main job; no arguments needed).
    Demo(demo::DemoArgs),
}

/// Sets up `tracing` logs on stderr (and on `/rosout` once a node attaches), filtered by
/// `RUST_LOG` (default `info`, with the DDS stack's own chatter at `error`).
pub fn init_tracing() {
    use tracing_subscriber::layer::SubscriberExt as _;
    use tracing_subscriber::util::SubscriberInitExt as _;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| log_filter(tracing::Level::INFO));
    let (filter, handle) = tracing_subscriber::reload::Layer::new(filter);
    let fmt = tracing_subscriber::fmt::layer().with_writer(std::io::stderr);
    if tracing_subscriber::registry()
        .with(filter)
        .with(fmt)
        .with(crate::ros::rosout::RosoutLayer)
        .try_init()
        .is_ok()
    {
        let _ = LOG_FILTER.set(handle);
    }
}

/// The reload handle of the filter [`init_tracing`] installed.
static LOG_FILTER: std::sync::OnceLock<
    tracing_subscriber::reload::Handle<tracing_subscriber::EnvFilter, tracing_subscriber::Registry>,
> = std::sync::OnceLock::new();

/// Our records at `level` and above; the DDS stack's (RustDDS, ros2-client) at ERROR only,
/// so their per-second warnings (e.g. RustDDS's `try_send_to_locator: Message size`) stay
/// below the default level.
fn log_filter(level: tracing::Level) -> tracing_subscriber::EnvFilter {
    let level = level.to_string().to_ascii_lowercase();
    tracing_subscriber::EnvFilter::new(format!("{level},rustdds=error,ros2_client=error"))
}

/// Sets the log level at run time (`--ros-args --log-level`); `RUST_LOG`, when set, wins.
pub fn set_log_level(level: tracing::Level) {
    if std::env::var_os("RUST_LOG").is_some() {
        return;
    }
    if let Some(handle) = LOG_FILTER.get() {
        let _ = handle.reload(log_filter(level));
    }
}

/// Dispatches a parsed command line to its job and returns the process exit code.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Synth(args) => synth::run(&args),
        Command::Node(args) => node::run(&args),
        Command::Detect(args) => detect::run(&args),
        Command::Replay(args) => replay::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Convert(cmd) => convert::run(cmd),
        Command::Train(args) => train::run(&args),
        Command::Import(args) => import::run(&args),
        Command::Average(args) => average::run(&args),
        Command::Preset(cmd) => preset::run(&cmd),
        Command::Parity(args) => parity::run(&args),
        Command::Bench(cmd) => bench::run(cmd),
        Command::Calib(cmd) => calib::run(cmd),
        Command::Demo(args) => demo::run(&args),
    }
}
