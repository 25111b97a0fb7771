//! `bevheight bench …`: benchmarks that print a table of medians.

use std::process::ExitCode;
use std::time::Instant;

use clap::Subcommand;

use anyhow::{Context, bail};
use burn::tensor::{Device, Distribution, Tensor, TensorData};

use super::stats::percentiles;
use crate::calib::{Calibration, CameraPose, Extrinsics, Intrinsics};
use crate::detector::Backend;
use crate::geometry::{
    Axis, BevGrid, BinSpec, Frustum, Geometry, ImageTransform, LiftCamera, LiftKind, build_table,
};
use crate::model::config::ModelConfig;
use crate::model::fused::{Fmap, FusedBevHeight, is_flex_inference};
use crate::model::{BevHeight, HeightNetOutput, PoolIndex, TaskOutput, decode, task_maps};

/// The default cases of `bench model`: the golden's small network with its BEVHeight++ and
/// BEVDepth siblings, a mid-size R50 and the official R50 DAIR-V2X-I preset at 864×1536.
pub const DEFAULT_MODEL_CASES: [&str; 5] = [
    "bevheight_golden_small",
    "bevheight_plus_small",
    "bevdepth_small",
    "bevheight_r50_dair_102_128x128@448x768",
    "bevheight_r50_dair_102_128x128",
];

/// Benchmark subcommands.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Lift-table build time for the official input sizes.
    Geometry {
        /// Timed repetitions per case (after one warm-up).
        #[arg(long, default_value_t = 30)]
        iterations: usize,
    },
    /// Per-stage forward time of the BEVHeight network (random weights, batch 1) on each
    /// backend asked for (flex CPU by default); flex's threads follow `RAYON_NUM_THREADS`
    /// (default: all cores).
    Model {
        /// Cases, comma-separated or repeated: a shipped preset name (`config/models/*.yaml`)
        /// or a preset YAML path, with an optional `@HxW` network input size (multiples of 32,
        /// the image backbone's output stride).
        #[arg(long = "preset", alias = "presets", value_name = "P[@HxW]", value_delimiter = ',',
              default_values = DEFAULT_MODEL_CASES)]
        presets: Vec<String>,
        /// Timed forward passes per case (after the warm-up).
        #[arg(long, default_value_t = 5)]
        iterations: usize,
        /// Untimed forward passes per case before timing.
        #[arg(long, default_value_t = 1)]
        warmup: usize,
        /// Backends, comma-separated or repeated: flex (CPU), or wgpu / cuda when built with
        /// that feature; every case runs on each, one row per case and backend.
        #[arg(long = "backend", value_delimiter = ',', default_value = "flex")]
        backends: Vec<Backend>,
        /// On flex, time only the fused CPU rewrite (what the detector runs), not also burn's
        /// module tree op by op.
        #[arg(long)]
        fused_only: bool,
    },
    /// The machine's sgemm rate through the `gemm` crate the kernels use (`n × n × n`,
    /// rayon's threads: `RAYON_NUM_THREADS`), the peak the model's GFLOP/s are compared with.
    Sgemm {
        /// Matrix size.
        #[arg(long, default_value_t = 2048)]
        n: usize,
        /// Timed products (the best is reported).
        #[arg(long, default_value_t = 7)]
        iterations: usize,
    },
    /// Bag read throughput (MB/s, messages/s) for MCAP and sqlite3, with the rosbags Python
    /// reader timed on the same bags (scripts/bench_rosbags_read.py).
    Bag {
        /// Payload size of the generated bags, MB (1000 for the 1 GB run).
        #[arg(long, default_value_t = 64)]
        size_mb: u64,
        /// Timed reads per reader (median reported).
        #[arg(long, default_value_t = 3)]
        repetitions: usize,
        /// Where to write the bags (default: a temporary folder).
        #[arg(long)]
        dir: Option<std::path::PathBuf>,
        /// Keep the generated bags.
        #[arg(long)]
        keep: bool,
    },
    /// Ingest latency and delivered rate of 1080p frames from rclpy into the node.
    RosIngest(super::bench_ros::RosIngestArgs),
    /// The node with the embedded model under a 1080p camera stream and pose changes, from an
    /// rclpy peer: published fraction and stamp-to-detection latency.
    RosNode(super::bench_ros::RosNodeArgs),
    /// The node under a long 1080p JPEG stream with a flapping pose parameter: resident
    /// memory, open descriptors, latency and every input accounted for, per minute.
    Soak(super::bench_soak::SoakArgs),
    /// Fuzz harnesses over every parser of outside bytes (CDR inputs, calibration and
    /// parameter files, bag readers, weight loaders): cases, typed rejections, panics, hangs
    /// and peak allocation per target.
    Fuzz(super::bench_fuzz::FuzzArgs),
    /// Per-frame detector time of the embedded model in one pass and with test-time views.
    Detect(super::bench_detect::DetectBenchArgs),
    /// The frame path at 1080p: decode (raw bgr8 / rgb8, JPEG), resize to the network input,
    /// normalise.
    Frame(super::bench_frame::FrameBenchArgs),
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
        BenchCommand::Model {
            presets,
            iterations,
            warmup,
            backends,
            fused_only,
        } => {
            let cases = presets
                .iter()
                .map(|p| model_case(p))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let devices = backends
                .iter()
                .map(|b| Ok((*b, b.device()?)))
                .collect::<anyhow::Result<Vec<_>>>()?;
            bench_model(&cases, &devices, iterations.max(1), warmup, !fused_only);
            Ok(ExitCode::SUCCESS)
        }
        BenchCommand::Sgemm { n, iterations } => {
            bench_sgemm(n.max(1), iterations.max(1));
            Ok(ExitCode::SUCCESS)
        }
        BenchCommand::Bag {
            size_mb,
            repetitions,
            dir,
            keep,
        } => super::bench_bag::run(size_mb, repetitions, dir, keep),
        BenchCommand::RosIngest(args) => super::bench_ros::run(&args),
        BenchCommand::RosNode(args) => super::bench_ros::run_node(&args),
        BenchCommand::Soak(args) => super::bench_soak::run(&args),
        BenchCommand::Fuzz(args) => super::bench_fuzz::run(&args),
        BenchCommand::Detect(args) => super::bench_detect::run(&args),
        BenchCommand::Frame(args) => super::bench_frame::run(&args),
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

/// Resolves `P[@HxW]` of `bench model` to a validated configuration and its label.
///
/// # Errors
/// An unknown preset (naming the shipped ones), an unreadable or invalid YAML file, a
/// malformed `@HxW`, or a size the network cannot take.
pub fn model_case(spec: &str) -> anyhow::Result<(String, ModelConfig)> {
    let (name, size) = match spec.split_once('@') {
        Some((n, s)) => (n, Some(s)),
        None => (spec, None),
    };
    let mut cfg = match ModelConfig::preset(name) {
        Some(cfg) => cfg,
        None if std::path::Path::new(name).is_file() => {
            let text = std::fs::read_to_string(name).with_context(|| format!("reading {name}"))?;
            ModelConfig::from_yaml(&text).with_context(|| format!("preset file {name}"))?
        }
        None => {
            let known: Vec<&str> = crate::model::config::PRESETS.iter().map(|p| p.0).collect();
            bail!(
                "--preset {name}: not a shipped preset ({}) nor a YAML file",
                known.join(", ")
            )
        }
    };
    if let Some(size) = size {
        let parsed = size
            .split_once('x')
            .and_then(|(h, w)| Some((h.parse::<usize>().ok()?, w.parse::<usize>().ok()?)));
        let Some((h, w)) = parsed else {
            bail!("--preset {spec}: the size after `@` must be HxW in pixels, e.g. @448x768");
        };
        cfg.input.height = h;
        cfg.input.width = w;
        cfg.validate()
            .with_context(|| format!("--preset {spec}: input size {h}x{w}"))?;
    }
    let label = format!(
        "{name} {}x{} R{} BEV {}x{}",
        cfg.input.height,
        cfg.input.width,
        cfg.img_backbone.depth,
        cfg.grid.ny(),
        cfg.grid.nx()
    );
    Ok((label, cfg))
}

/// Forces the backend to finish `t` by reading its sum to the host.
fn sync(t: &Tensor<4>) -> f32 {
    t.clone().sum().into_scalar::<f32>()
}

/// Stage names of `bench model` (and of `scripts/bench_torch.py`), in order.
pub const MODEL_STAGES: [&str; 7] = [
    "backbone",
    "neck",
    "height net",
    "lift+pool (+fusion)",
    "BEV trunk+head",
    "decode",
    "total",
];

/// Stage laps of one timed forward pass, milliseconds per [`MODEL_STAGES`] entry.
struct StageClock {
    start: Instant,
    lap: Instant,
    ms: [f64; 7],
    next: usize,
}

impl StageClock {
    fn new() -> Self {
        let now = Instant::now();
        Self {
            start: now,
            lap: now,
            ms: [0.0; 7],
            next: 0,
        }
    }

    /// Ends the current stage.
    fn lap(&mut self) {
        self.ms[self.next] = self.lap.elapsed().as_secs_f64() * 1e3;
        self.next += 1;
        self.lap = Instant::now();
    }

    /// The stage times and the total.
    fn finish(mut self) -> [f64; 7] {
        self.ms[6] = self.start.elapsed().as_secs_f64() * 1e3;
        self.ms
    }
}

/// The stages after the height net, the same for both engines: lift + pool, the BEV head
/// (`head`), decode.
fn timed_tail(
    clock: &mut StageClock,
    model: &BevHeight,
    cfg: &ModelConfig,
    hn: &HeightNetOutput,
    pools: &[PoolIndex],
    head: impl Fn(Tensor<4>) -> Vec<TaskOutput>,
) {
    std::hint::black_box(sync(&hn.height_logits) + sync(&hn.context));
    clock.lap();
    let bev = model.lift_and_pool(hn, pools).bev_feat;
    std::hint::black_box(sync(&bev));
    clock.lap();
    let tasks = head(bev);
    tasks.iter().for_each(|t| {
        t.named().iter().for_each(|(_, m)| {
            std::hint::black_box(sync(m));
        })
    });
    clock.lap();
    let boxes = decode::decode(&task_maps(&tasks, 0), &cfg.decode);
    std::hint::black_box(boxes);
    clock.lap();
}

/// One timed forward pass of burn's module tree, stage by stage.
fn timed_forward(
    model: &BevHeight,
    cfg: &ModelConfig,
    img: &Tensor<4>,
    mlp: &Tensor<2>,
    pools: &[PoolIndex],
) -> [f64; 7] {
    let mut clock = StageClock::new();
    let feats = model.backbone.img_backbone.forward(img.clone());
    feats.iter().for_each(|f| {
        std::hint::black_box(sync(f));
    });
    clock.lap();
    let img_feats = model.backbone.img_neck.forward(&feats);
    std::hint::black_box(sync(&img_feats));
    clock.lap();
    let hn = model.backbone.height_net.forward(img_feats, mlp.clone());
    timed_tail(&mut clock, model, cfg, &hn, pools, |bev| {
        model.head.forward(bev)
    });
    clock.finish()
}

/// One engine's timed forward pass (stage milliseconds).
type TimedRun<'a> = Box<dyn Fn() -> [f64; 7] + 'a>;

/// [`timed_forward`] for the fused CPU rewrite, same stages.
fn timed_forward_fused(
    net: &FusedBevHeight,
    cfg: &ModelConfig,
    img: &Tensor<4>,
    mlp: &Tensor<2>,
    pools: &[PoolIndex],
) -> [f64; 7] {
    let mut clock = StageClock::new();
    let feats = net.backbone(&Fmap::from_tensor(img.clone()));
    std::hint::black_box(&feats);
    clock.lap();
    let img_feats = net.neck(&feats);
    std::hint::black_box(&img_feats);
    clock.lap();
    let hn = net.height_net(&img_feats, mlp.clone());
    timed_tail(&mut clock, net.model(), cfg, &hn, pools, |bev| {
        net.head(bev)
    });
    clock.finish()
}

fn bench_model(
    cases: &[(String, ModelConfig)],
    devices: &[(Backend, Device)],
    iterations: usize,
    warmup: usize,
    modules: bool,
) {
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| {
        std::thread::available_parallelism()
            .map(|n| format!("{n} (all cores)"))
            .unwrap_or_else(|_| "?".into())
    });
    let names: Vec<&str> = devices.iter().map(|(b, _)| b.name()).collect();
    println!(
        "bench model: BEVHeight forward, burn backends {}, batch 1, random weights",
        names.join(", ")
    );
    println!(
        "flex threads: {threads}; {warmup} warm-up + {iterations} timed runs per case; median ms"
    );
    println!("each stage ends by reading a scalar of its outputs to the host\n");
    let calib = roadside_calibration();
    print!("| case | backend |");
    MODEL_STAGES.iter().for_each(|s| print!(" {s} |"));
    println!();
    println!("|---|---|{}", "---:|".repeat(MODEL_STAGES.len()));
    let mut notes = Vec::new();
    for (label, cfg) in cases {
        let geo = Geometry::build(&calib, &cfg.geometry_config(), 0)
            .expect("invariant: validated preset has a valid lift geometry");
        for (i, (backend, device)) in devices.iter().enumerate() {
            let model = BevHeight::new(cfg, device);
            let pools: Vec<PoolIndex> = geo
                .tables
                .iter()
                .map(|t| PoolIndex::new(t, device))
                .collect();
            let mlp: Tensor<2> =
                Tensor::from_data(TensorData::new(geo.mlp_input.to_vec(), [1, 27]), device);
            let img: Tensor<4> = Tensor::random(
                [1, 3, cfg.input.height, cfg.input.width],
                Distribution::Normal(0.0, 1.0),
                device,
            );
            let fused = is_flex_inference(device).then(|| FusedBevHeight::new(&model));
            let mut engines: Vec<(String, TimedRun)> = Vec::new();
            if modules || fused.is_none() {
                engines.push((
                    backend.name().to_string(),
                    Box::new(|| timed_forward(&model, cfg, &img, &mlp, &pools)),
                ));
            }
            if let Some(f) = &fused {
                engines.push((
                    format!("{} fused", backend.name()),
                    Box::new(|| timed_forward_fused(f, cfg, &img, &mlp, &pools)),
                ));
            }
            for (engine, run) in &engines {
                for _ in 0..warmup {
                    run();
                }
                let runs: Vec<[f64; 7]> = (0..iterations).map(|_| run()).collect();
                print!("| {label} | {engine} |");
                for i in 0..MODEL_STAGES.len() {
                    let (median, _, _) = percentiles(runs.iter().map(|r| r[i]).collect());
                    print!(" {median:.1} |");
                }
                println!();
            }
            if i == 0 {
                notes.push(format!(
                    "{label}: {} kept lift points in {} (cell, pixel) pairs; lift table + pool \
                     index built once per calibration, untimed above",
                    pools.iter().map(|p| p.num_points).sum::<usize>(),
                    pools.iter().map(|p| p.num_pairs).sum::<usize>()
                ));
            }
        }
    }
    println!();
    notes.iter().for_each(|n| println!("{n}"));
}

/// Times `n³` sgemm products and prints the best rate.
fn bench_sgemm(n: usize, iterations: usize) {
    let a: Vec<f32> = (0..n * n).map(|i| (i % 17) as f32 / 17.0 - 0.5).collect();
    let b: Vec<f32> = (0..n * n).map(|i| (i % 13) as f32 / 13.0 - 0.5).collect();
    let mut c = vec![0.0f32; n * n];
    let threads = rayon::current_num_threads();
    let mut run = || {
        let t = Instant::now();
        // SAFETY: three n×n row-major buffers, strides within them.
        unsafe {
            gemm::gemm(
                n,
                n,
                n,
                c.as_mut_ptr(),
                1,
                n as isize,
                false,
                a.as_ptr(),
                1,
                n as isize,
                b.as_ptr(),
                1,
                n as isize,
                0.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::Rayon(threads),
            );
        }
        t.elapsed().as_secs_f64()
    };
    run();
    let best = (0..iterations).map(|_| run()).fold(f64::INFINITY, f64::min);
    let rate = 2.0 * (n as f64).powi(3) / best / 1e9;
    println!(
        "bench sgemm: {n}x{n}x{n}, {threads} threads, best of {iterations}: {rate:.1} GFLOP/s"
    );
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
    let samples = load_samples(data, &cfg, &targets, Split::All, &device, false, false)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_case_resolves_sizes_and_names_bad_input() {
        let (label, cfg) = model_case("bevheight_r50_dair_102_128x128@448x768").expect("mid case");
        assert_eq!((cfg.input.height, cfg.input.width), (448, 768));
        assert!(label.contains("448x768 R50 BEV 128x128"), "{label}");
        let (_, full) = model_case("bevheight_r50_dair_102_128x128").expect("full case");
        assert_eq!((full.input.height, full.input.width), (864, 1536));
        for case in DEFAULT_MODEL_CASES {
            model_case(case).unwrap_or_else(|e| panic!("{case}: {e:#}"));
        }
        let err = format!(
            "{:#}",
            model_case("bevheight_r50_dair_102_128x128@432x768").unwrap_err()
        );
        assert!(
            err.contains("432x768") && err.contains("multiples of 32"),
            "{err}"
        );
        let err = model_case("bevheight_golden_small@288by512")
            .unwrap_err()
            .to_string();
        assert!(err.contains("HxW"), "{err}");
        let err = model_case("no_such_preset").unwrap_err().to_string();
        assert!(err.contains("bevheight_golden_small"), "{err}");
    }
}
