//! `bevheight convert`: datasets → rosbag2 (images as stored, camera_info, `/tf_static`,
//! ground truth and its JSON side channel); see [`crate::data::convert`].

#![deny(missing_docs)]

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use crate::bag::StorageFormat;
use crate::data::convert::{self, ConvertOptions, DatasetFrame, dair, rope3d};

/// Dataset formats.
#[derive(Debug, Subcommand)]
pub enum ConvertCommand {
    /// A DAIR-V2X-I `single-infrastructure-side` folder.
    #[command(name = "dair-v2x-i")]
    DairV2xI(DairConvertArgs),
    /// A Rope3D split folder (image_2/, calib/, denorm/, label_2/).
    Rope3d(Rope3dConvertArgs),
}

/// Options every converter shares.
#[derive(Debug, Args)]
pub struct CommonArgs {
    /// Output bag directory (must not exist).
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
    /// Storage plugin.
    #[arg(long, value_enum, default_value = "mcap")]
    pub storage: StorageFormat,
    /// rosbag2 compression of the output bag, zstd (as `ros2 bag record --compression-mode`):
    /// `file` compresses the storage file when the bag is finished, `message` every payload.
    #[arg(long = "compression-mode", value_enum, default_value = "none")]
    pub compression_mode: crate::bag::BagCompression,
    /// Stamp of the first frame, ns since the epoch.
    #[arg(long, default_value_t = 1_700_000_000_000_000_000)]
    pub start_ns: i64,
    /// Frame rate of the stamps, Hz.
    #[arg(long, default_value_t = 10.0)]
    pub rate_hz: f64,
    /// Convert at most this many frames (the first ones in id order).
    #[arg(long)]
    pub limit: Option<usize>,
}

/// Arguments of `convert dair-v2x-i`.
#[derive(Debug, Args)]
pub struct DairConvertArgs {
    /// The DAIR-V2X-I root (image/, calib/, label/, data_info.json).
    pub dir: PathBuf,
    /// Shared options.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Label folder to read.
    #[arg(long, value_enum, default_value = "auto")]
    pub labels: dair::LabelSource,
    /// Keep only this split (`train`, `val` or `test`) of the split file.
    #[arg(long)]
    pub split: Option<String>,
    /// Split file (default `DIR/single-infrastructure-split-data.json`).
    #[arg(long, requires = "split")]
    pub split_file: Option<PathBuf>,
}

/// Arguments of `convert rope3d`.
#[derive(Debug, Args)]
pub struct Rope3dConvertArgs {
    /// The Rope3D folder.
    pub dir: PathBuf,
    /// Shared options.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Runs `bevheight convert …`.
pub fn run(cmd: ConvertCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        ConvertCommand::DairV2xI(a) => {
            let mut ids = dair::frame_ids(&a.dir, a.split.as_deref(), a.split_file.as_deref())?;
            truncate(&mut ids, a.common.limit);
            let frames = ids.iter().map(|id| dair::read_frame(&a.dir, id, a.labels));
            convert_frames(frames, ids.len(), &a.common, "dair-v2x-i", &a.dir)
        }
        ConvertCommand::Rope3d(a) => {
            let mut ids = rope3d::frame_ids(&a.dir)?;
            truncate(&mut ids, a.common.limit);
            let frames = ids.iter().map(|id| rope3d::read_frame(&a.dir, id));
            convert_frames(frames, ids.len(), &a.common, "rope3d", &a.dir)
        }
    }
}

fn truncate(ids: &mut Vec<String>, limit: Option<usize>) {
    if let Some(n) = limit {
        ids.truncate(n);
    }
}

fn convert_frames(
    frames: impl Iterator<Item = convert::Result<DatasetFrame>>,
    total: usize,
    common: &CommonArgs,
    dataset: &str,
    dir: &std::path::Path,
) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        common.rate_hz.is_finite() && common.rate_hz > 0.0 && common.rate_hz <= 1e9,
        "--rate-hz must be a positive number up to 1e9, got {}",
        common.rate_hz
    );
    let options = ConvertOptions {
        storage: common.storage,
        bag_compression: common.compression_mode,
        start_ns: common.start_ns,
        period_ns: (1e9 / common.rate_hz).round() as i64,
        ..ConvertOptions::default()
    };
    let bar = ProgressBar::new(total as u64);
    bar.set_style(ProgressStyle::with_template(
        "{bar:40} {pos}/{len} frames {per_sec} eta {eta}",
    )?);
    let summary = convert::write_bag(frames, &common.out, &options, dataset, dir, |_| bar.inc(1))?;
    bar.finish_and_clear();
    tracing::info!(
        frames = summary.frames,
        objects = summary.objects,
        tf_static = summary.tf_messages,
        sidecar = %summary.sidecar.display(),
        "wrote {}",
        summary.bag.display()
    );
    Ok(ExitCode::SUCCESS)
}
