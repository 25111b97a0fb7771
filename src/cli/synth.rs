//! `bevheight synth`: writes synthetic roadside scenes as a DAIR-V2X-I folder.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Result, bail};
use indicatif::{ProgressBar, ProgressStyle};

use crate::data::synth::{self, SynthConfig, writer};

/// Arguments of `bevheight synth`.
#[derive(Debug, Clone, clap::Args)]
pub struct SynthArgs {
    /// Number of scenes to generate.
    #[arg(long, default_value_t = 100)]
    pub scenes: usize,
    /// Base seed; the same seed gives byte-identical output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder (the DAIR-V2X-I `single-infrastructure-side` root).
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
    /// Image width in pixels.
    #[arg(long, default_value_t = 1920)]
    pub width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = 1080)]
    pub height: u32,
    /// Fraction of scenes put in the `val` split.
    #[arg(long, default_value_t = 0.2)]
    pub val_fraction: f64,
    /// Minimum objects per scene.
    #[arg(long, default_value_t = 6)]
    pub min_objects: usize,
    /// Maximum objects per scene.
    #[arg(long, default_value_t = 40)]
    pub max_objects: usize,
    /// JPEG quality (1–100).
    #[arg(long, default_value_t = 95)]
    pub jpeg_quality: u8,
    /// Also write `preview/{id}.png` with the label boxes drawn.
    #[arg(long)]
    pub preview: bool,
}

impl SynthArgs {
    /// The generator configuration these arguments describe.
    pub fn config(&self) -> SynthConfig {
        let mut cfg = SynthConfig {
            width: self.width,
            height: self.height,
            ..SynthConfig::default()
        };
        cfg.placement.count = [self.min_objects, self.max_objects];
        cfg
    }
}

/// Runs the job.
pub fn run(args: &SynthArgs) -> Result<ExitCode> {
    if args.width < 16 || args.height < 16 {
        bail!(
            "image size {}x{} is too small (16x16 at least)",
            args.width,
            args.height
        );
    }
    if args.min_objects > args.max_objects {
        bail!(
            "--min-objects {} is above --max-objects {}",
            args.min_objects,
            args.max_objects
        );
    }
    if !(1..=100).contains(&args.jpeg_quality) {
        bail!("--jpeg-quality must be 1..=100, got {}", args.jpeg_quality);
    }
    let cfg = args.config();
    let root = &args.out;
    writer::create_layout(root)?;
    if args.preview {
        std::fs::create_dir_all(root.join("preview"))?;
    }
    let bar = ProgressBar::new(args.scenes as u64);
    bar.set_style(ProgressStyle::with_template(
        "{bar:40} {pos}/{len} scenes {elapsed} eta {eta}",
    )?);
    let start = Instant::now();
    let mut entries = Vec::with_capacity(args.scenes);
    let mut n_labels = 0usize;
    for i in 0..args.scenes {
        let scene = synth::generate(&cfg, synth::scene_seed(args.seed, i as u64));
        let id = writer::frame_id(i);
        entries.push(writer::write_scene(root, &id, &scene, args.jpeg_quality)?);
        if args.preview {
            writer::preview(&scene).save(root.join("preview").join(format!("{id}.png")))?;
        }
        n_labels += scene.labels.len();
        bar.inc(1);
    }
    bar.finish_and_clear();
    let split = writer::split_ids(args.scenes, args.val_fraction);
    writer::write_index(root, &entries, &split)?;
    tracing::info!(
        scenes = args.scenes,
        labels = n_labels,
        train = split.train.len(),
        val = split.val.len(),
        seconds = start.elapsed().as_secs_f64(),
        "wrote {}",
        root.display()
    );
    Ok(ExitCode::SUCCESS)
}
