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
    /// Ingest latency and delivered rate of 1080p frames from rclpy into the node.
    RosIngest(super::bench_ros::RosIngestArgs),
}

/// Runs a bench subcommand.
pub fn run(cmd: BenchCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        BenchCommand::Geometry { iterations } => {
            bench_geometry(iterations.max(1));
            Ok(ExitCode::SUCCESS)
        }
        BenchCommand::RosIngest(args) => super::bench_ros::run(&args),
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
