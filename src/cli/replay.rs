//! `bevheight replay`: the detector on every image of a bag, as fast as possible, into a new
//! bag (detections and markers with the original stamps); see [`crate::replay`].

#![deny(missing_docs)]

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use crate::bag::{BagReader, StorageFormat};
use crate::cli::model_args::{ModelArgs, load_detector};
use crate::replay::PerturbSpec;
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
    /// Replay at most this many images.
    #[arg(long)]
    pub limit: Option<usize>,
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

/// Runs `bevheight replay`.
pub fn run(args: ReplayArgs) -> anyhow::Result<ExitCode> {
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
        limit: args.limit,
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
    Ok(ExitCode::SUCCESS)
}
