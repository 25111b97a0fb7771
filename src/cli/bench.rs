//! `bevheight bench …`: benchmarks that print a table of medians.

use std::process::ExitCode;
use std::time::Instant;

use clap::Subcommand;

use crate::calib::{Calibration, CameraPose, Extrinsics, Intrinsics};
use crate::geometry::{
    Axis, BevGrid, BinSpec, Frustum, ImageTransform, LiftCamera, LiftKind, build_table,
};

/// Benchmark subcommands.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Lift-table build time for the official input sizes.
    Geometry {
        /// Timed repetitions per case (after one warm-up).
        #[arg(long, default_value_t = 30)]
        iterations: usize,
    },
    /// Training-step time (forward, loss, backward, AdamW) of a preset on a DAIR-V2X-I folder,
    /// e.g. the output of `bevheight synth`.
    TrainStep {
        /// Model preset name or YAML path.
        #[arg(long, default_value = "bevheight_synth_tiny")]
        preset: String,
        /// DAIR-V2X-I folder.
        #[arg(long)]
        data: std::path::PathBuf,
        /// Samples per step.
        #[arg(long, default_value_t = 4)]
        batch_size: usize,
        /// Timed steps (after one warm-up step).
        #[arg(long, default_value_t = 10)]
        iterations: usize,
    },
}

/// Runs a bench subcommand.
pub fn run(cmd: BenchCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        BenchCommand::Geometry { iterations } => {
            bench_geometry(iterations.max(1));
            Ok(ExitCode::SUCCESS)
        }
        BenchCommand::TrainStep {
            preset,
            data,
            batch_size,
            iterations,
        } => {
            bench_train_step(&preset, &data, batch_size.max(1), iterations.max(1))?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// Median, 10th and 90th percentile of a set of durations in milliseconds.
pub fn percentiles(mut ms: Vec<f64>) -> (f64, f64, f64) {
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.1), at(0.9))
}

fn roadside_calibration() -> Calibration {
    let intrinsics = Intrinsics::pinhole(2180.5, 2176.75, 957.25, 545.5, 1920, 1080);
    let pose = CameraPose {
        x: 0.35,
        y: -0.42,
        z: 6.1,
        roll_deg: 1.3,
        pitch_deg: 12.0,
        yaw_deg: 2.0,
    };
    Calibration {
        intrinsics,
        extrinsics: Extrinsics::from_pose(&pose),
    }
}

fn bench_geometry(iterations: usize) {
    let calib = roadside_calibration();
    let ida = ImageTransform::official_test(1920, 1080, 1536, 864);
    let camera = LiftCamera::from_calibration(&calib, ida);
    let grid_128 = BevGrid::dair_102_128();
    let grid_256 = BevGrid {
        x: Axis::new(0.0, 102.4, 0.4),
        y: Axis::new(-51.2, 51.2, 0.4),
        z: Axis::new(-5.0, 3.0, 8.0),
    };
    let height_90 = Frustum::new(1536, 864, 16, &BinSpec::dair_height());
    let height_80 = Frustum::new(
        1536,
        864,
        16,
        &BinSpec::Height {
            min: -2.0,
            max: 0.0,
            count: 80,
            alpha: 1.0,
        },
    );
    let depth_202 = Frustum::new(
        1536,
        864,
        16,
        &BinSpec::Depth {
            min: 1.0,
            max: 102.0,
            step: 0.5,
        },
    );

    println!(
        "bench geometry: lift-table build, camera 1920×1080 → input 1536×864, stride 16, one thread"
    );
    println!("{iterations} timed runs per case after one warm-up\n");
    println!("| case | points | kept | median ms | p10 ms | p90 ms | target ms | median/target |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    type Case<'a> = (&'a str, Vec<(&'a Frustum, LiftKind)>, &'a BevGrid, f64);
    let cases: Vec<Case> = vec![
        (
            "BEVHeight 90 h-bins, 128×128",
            vec![(&height_90, LiftKind::Height)],
            &grid_128,
            5.0,
        ),
        (
            "BEVHeight++ 202 d + 80 h bins, 256×256",
            vec![
                (&depth_202, LiftKind::Depth),
                (&height_80, LiftKind::Height),
            ],
            &grid_256,
            15.0,
        ),
    ];
    for (name, lifts, grid, target) in cases {
        let points: usize = lifts.iter().map(|(f, _)| f.shape().len()).sum();
        let build = || {
            lifts
                .iter()
                .map(|(f, k)| build_table(&camera, f, grid, *k))
                .collect::<Vec<_>>()
        };
        let kept: usize = build().iter().map(|t| t.kept()).sum();
        let times: Vec<f64> = (0..iterations)
            .map(|_| {
                let start = Instant::now();
                let tables = build();
                let elapsed = start.elapsed().as_secs_f64() * 1e3;
                std::hint::black_box(tables);
                elapsed
            })
            .collect();
        let (median, p10, p90) = percentiles(times);
        println!(
            "| {name} | {points} | {kept} | {median:.2} | {p10:.2} | {p90:.2} | {target:.0} | {:.2} |",
            median / target
        );
    }
}

fn bench_train_step(
    preset: &str,
    data: &std::path::Path,
    batch_size: usize,
    iterations: usize,
) -> anyhow::Result<()> {
    use crate::train::trainer::{StepContext, initial_model, load_samples, train_step};
    use crate::train::{Split, TargetConfig, TrainOptions};
    let cfg = super::train::resolve_preset(preset)?;
    let targets = TargetConfig::from_model(&cfg)?;
    let device = burn::tensor::Device::flex().autodiff();
    let mut model = initial_model(&cfg, &TrainOptions::default(), &device)?;
    let samples = load_samples(data, &cfg, &targets, Split::All, &device, false)?;
    let mut optim = burn::optim::AdamWConfig::new().init();
    let ctx = StepContext {
        cfg: &cfg,
        targets: &targets,
        device: &device,
        grad_clip: 5.0,
    };
    let batch = |i: usize| -> Vec<&crate::train::Sample> {
        (0..batch_size)
            .map(|k| &samples[(i * batch_size + k) % samples.len()])
            .collect()
    };
    let mut times = Vec::with_capacity(iterations);
    for i in 0..=iterations {
        let start = Instant::now();
        let (next, _) = train_step(model, &mut optim, &batch(i), 1e-4, &ctx)?;
        model = next;
        if i > 0 {
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    let (median, p10, p90) = percentiles(times);
    println!(
        "bench train-step: {preset}, input {}×{}, BEV {}×{}, {} frames from {}",
        cfg.input.width,
        cfg.input.height,
        cfg.grid.nx(),
        cfg.grid.ny(),
        samples.len(),
        data.display()
    );
    println!("{iterations} timed steps after one warm-up (flex CPU backend)\n");
    println!("| batch | median ms/step | p10 ms | p90 ms | samples/s (median) |");
    println!("|---:|---:|---:|---:|---:|");
    println!(
        "| {batch_size} | {median:.0} | {p10:.0} | {p90:.0} | {:.2} |",
        batch_size as f64 / (median / 1e3)
    );
    Ok(())
}
