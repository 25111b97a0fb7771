//! `bevheight replay`: the detector on every image of a bag, as fast as possible, into a new
//! bag (detections and markers with the original stamps); or, with `--realtime`, the bag
//! played over DDS at its pace (with `/clock`) into a running node whose output is recorded.
//! See [`crate::replay`].

#![deny(missing_docs)]

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use crate::bag::{BagReader, StorageFormat};
use crate::cli::model_args::{ModelArgs, load_detector};
use crate::replay::PerturbSpec;
use crate::replay::realtime::{DdsTarget, RealtimeOptions, RecordTopic, play_realtime};
use crate::replay::run::{ReplayOptions, replay};

/// Arguments of `bevheight replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Input bag (directory or .mcap / .db3 file).
    pub bag: PathBuf,
    /// The network.
    #[command(flatten)]
    pub model: ModelArgs,
    /// Output bag directory (must not exist).
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
    /// Image topic (Image or CompressedImage); default: the bag's only one.
    #[arg(long)]
    pub image_topic: Option<String>,
    /// CameraInfo topic; default: the bag's only one.
    #[arg(long)]
    pub camera_info_topic: Option<String>,
    /// Road frame: the tf target the camera pose is looked up in, and the detections' frame.
    #[arg(long, default_value = crate::data::sidecar::ROAD_FRAME)]
    pub road_frame: String,
    /// Copy every input message to the output bag too.
    #[arg(long)]
    pub copy_inputs: bool,
    /// Do not write /markers.
    #[arg(long)]
    pub no_markers: bool,
    /// Fixed extrinsic perturbation, degrees: `roll=1,pitch=1[,yaw=0]` (image warped to match).
    #[arg(long, conflicts_with = "perturb_noise")]
    pub perturb: Option<String>,
    /// Per-frame normal perturbation, degrees: `sigma=1.67` or `roll=2,pitch=0.67`.
    #[arg(long)]
    pub perturb_noise: Option<String>,
    /// Seed of --perturb-noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output storage plugin.
    #[arg(long, value_enum, default_value = "mcap")]
    pub storage: StorageFormat,
    /// rosbag2 compression of the output bag, zstd (as `ros2 bag record --compression-mode`):
    /// `file` compresses the storage file when the bag is finished, `message` every payload.
    #[arg(long = "compression-mode", value_enum, default_value = "none")]
    pub compression_mode: crate::bag::BagCompression,
    /// Replay at most this many images.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Play the bag over DDS at its recorded pace into a running node (`bevheight node`, or
    /// any node on the domain) and record the node's output instead of running a model here.
    #[arg(long)]
    pub realtime: bool,
    /// --realtime: playback speed (1 = as recorded, 0.5 = half speed).
    #[arg(long, default_value_t = 1.0, requires = "realtime")]
    pub rate: f64,
    /// --realtime: `/clock` rate in Hz from the bag's time line (0 = no /clock).
    #[arg(long, default_value_t = 40.0, requires = "realtime")]
    pub clock: f64,
    /// --realtime: a topic to record, `TOPIC` or `TOPIC=pkg/msg/Type` (repeatable; default
    /// /detections). The type follows from names ending in detections, markers, diagnostics.
    #[arg(long, requires = "realtime")]
    pub record: Vec<String>,
    /// --realtime: the SROS2 enclave the player joins with (`/player`), under
    /// `ROS_SECURITY_ENABLE=true` and `ROS_SECURITY_KEYSTORE`, as a node's `--enclave`.
    #[arg(long, requires = "realtime")]
    pub enclave: Option<String>,
    /// --realtime: seconds to wait for the node to subscribe and publish.
    #[arg(long, default_value_t = 15.0, requires = "realtime")]
    pub wait_for_node: f64,
    /// --realtime: seconds to wait once the node's topics are matched, before the first
    /// message (like `ros2 bag play --delay`): best-effort subscriptions such as
    /// `camera_info` drop what arrives before their side of the match is complete.
    #[arg(long, default_value_t = 1.0, requires = "realtime")]
    pub delay: f64,
    /// --realtime: after the last message, stop once the first --record topic was quiet this
    /// many seconds.
    #[arg(long, default_value_t = 2.0, requires = "realtime")]
    pub drain: f64,
}

impl ReplayArgs {
    /// The perturbation the flags ask for.
    ///
    /// # Errors
    /// A malformed `--perturb` / `--perturb-noise`.
    pub fn perturbation(&self) -> anyhow::Result<PerturbSpec> {
        Ok(match (&self.perturb, &self.perturb_noise) {
            (Some(p), _) => PerturbSpec::parse_fixed(p).map_err(anyhow::Error::msg)?,
            (None, Some(n)) => {
                PerturbSpec::parse_noise(n, self.seed).map_err(anyhow::Error::msg)?
            }
            (None, None) => PerturbSpec::None,
        })
    }
}

/// A flag SIGINT and SIGTERM set, so that replay finishes its bag (metadata written, every
/// message so far readable) instead of dying mid-write; a second signal ends the process.
fn stop_on_signal() -> anyhow::Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        // Registered first: when the flag is already set, the second signal exits (code 1).
        signal_hook::flag::register_conditional_shutdown(signal, 1, std::sync::Arc::clone(&flag))?;
        signal_hook::flag::register(signal, std::sync::Arc::clone(&flag))?;
    }
    Ok(flag)
}

/// The exit code of a replay that a signal stopped (128 + SIGINT, as shells report it).
const INTERRUPTED: u8 = 130;

/// Runs `bevheight replay`.
pub fn run(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    if args.realtime {
        return run_realtime(&args);
    }
    let perturb = args.perturbation()?;
    let detector = load_detector(&args.model)?;
    let options = ReplayOptions {
        image_topic: args.image_topic.clone(),
        camera_info_topic: args.camera_info_topic.clone(),
        road_frame: args.road_frame.clone(),
        copy_inputs: args.copy_inputs,
        markers: !args.no_markers,
        perturb,
        storage: args.storage,
        bag_compression: args.compression_mode,
        limit: args.limit,
        stop: Some(stop_on_signal()?),
        ..ReplayOptions::default()
    };
    // The bar's length: the image topic's message count, where the bag says.
    let total = BagReader::open(&args.bag).ok().and_then(|r| {
        r.topics()
            .iter()
            .filter(|t| {
                args.image_topic.as_deref().map_or(
                    t.type_name.ends_with("/CompressedImage") || t.type_name.ends_with("/Image"),
                    |name| t.name == name,
                )
            })
            .map(|t| t.message_count)
            .sum::<Option<u64>>()
    });
    let total = match (total, args.limit) {
        (Some(t), Some(l)) => Some(t.min(l as u64)),
        (t, _) => t,
    };
    let bar = ProgressBar::new(total.unwrap_or(0));
    bar.set_style(ProgressStyle::with_template(
        "{bar:40} {pos}/{len} frames {per_sec} elapsed {elapsed} eta {eta}",
    )?);
    let record = replay(
        &args.bag,
        &args.out,
        &detector,
        &args.model.describe(),
        &options,
        |n| bar.set_position(n),
    )?;
    bar.finish_and_clear();
    let n = record.frames.len();
    tracing::info!(
        frames = n,
        skipped = record.skipped_without_calibration,
        seconds = record.seconds,
        fps = n as f64 / record.seconds.max(1e-9),
        perturbation = %record.perturbation,
        "wrote {}",
        args.out.display()
    );
    if options
        .stop
        .as_ref()
        .is_some_and(|s| s.load(std::sync::atomic::Ordering::SeqCst))
    {
        println!(
            "interrupted: {} wrote {n} frames, a complete bag up to there",
            args.out.display()
        );
        return Ok(ExitCode::from(INTERRUPTED));
    }
    Ok(ExitCode::SUCCESS)
}

fn seconds(flag: &str, s: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(s)
        .map_err(|_| anyhow::anyhow!("{flag} {s}: must be a non-negative number of seconds"))
}

/// `replay --realtime`: the node on the domain runs the model, so the model flags are refused.
fn run_realtime(args: &ReplayArgs) -> anyhow::Result<ExitCode> {
    let m = &args.model;
    if m.model.is_some() || m.weights.is_some() || m.random_weights {
        anyhow::bail!(
            "--realtime plays the bag into a running node, which has its own model: drop              --model/--weights/--random-weights (or drop --realtime to run the model here)"
        );
    }
    if args.perturb.is_some() || args.perturb_noise.is_some() || args.copy_inputs {
        anyhow::bail!(
            "--perturb, --perturb-noise and --copy-inputs are offline-replay flags; --realtime \
             plays the bag as recorded"
        );
    }
    let record = if args.record.is_empty() {
        vec![crate::eval::bag::DETECTIONS_TOPIC.to_owned()]
    } else {
        args.record.clone()
    };
    let record = record
        .iter()
        .map(|r| RecordTopic::parse(r).map_err(|e| anyhow::anyhow!("--record {e}")))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let (domain_id, localhost_only) = crate::ros::node::domain_from_env()?;
    let security = crate::ros::security::DdsSecurity::from_env(args.enclave.as_deref())
        .map_err(|e| anyhow::anyhow!(e))?;
    if let crate::ros::security::DdsSecurity::Unsecured { reason } = &security {
        tracing::warn!("{reason}");
    }
    let options = RealtimeOptions {
        rate: args.rate,
        clock_hz: args.clock,
        record,
        wait_for_node: seconds("--wait-for-node", args.wait_for_node)?,
        delay: seconds("--delay", args.delay)?,
        drain: seconds("--drain", args.drain)?,
        limit: args.limit,
        storage: args.storage,
        bag_compression: args.compression_mode,
        stop: Some(stop_on_signal()?),
        dds: DdsTarget {
            domain_id,
            localhost_only,
            security,
        },
    };
    let bar = ProgressBar::new(0);
    bar.set_style(ProgressStyle::with_template(
        "{pos} images played {per_sec} elapsed {elapsed}",
    )?);
    let summary = play_realtime(&args.bag, &args.out, &options, |n| bar.set_position(n))?;
    bar.finish_and_clear();
    println!(
        "played {} images in {:.1} s (rate {}) into ROS_DOMAIN_ID={domain_id}; wrote {}",
        summary.images,
        summary.playback_s,
        args.rate,
        summary.output.display()
    );
    println!("{:<40} {:>10}", "published topic", "messages");
    for (t, n) in &summary.published {
        println!("{t:<40} {n:>10}");
    }
    println!("{:<40} {:>10}", "recorded topic", "messages");
    for (t, n) in &summary.recorded {
        println!("{t:<40} {n:>10}");
    }
    for (t, ty) in &summary.skipped_topics {
        println!("not played: {t} ({ty} is not in msg/)");
    }
    if summary.undecodable > 0 {
        println!("not played: {} undecodable messages", summary.undecodable);
    }
    if summary.interrupted {
        println!("interrupted: the recorded bag is complete up to there");
        return Ok(ExitCode::from(INTERRUPTED));
    }
    Ok(ExitCode::SUCCESS)
}
