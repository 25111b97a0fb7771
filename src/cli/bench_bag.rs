//! `bevheight bench bag`: bag read throughput (MB/s of payload, messages/s) of our MCAP and
//! sqlite3 readers on a generated bag, with the `rosbags` Python reader
//! (`scripts/bench_rosbags_read.py`) timed on the same files in the same run.
//!
//! The generated bag mimics a camera recording: per frame one 192 KiB incompressible payload
//! on `/camera/image/compressed` (JPEG-like: zstd cannot shrink it) and a `CameraInfo`, until
//! the payload reaches `--size-mb`. Each reader streams every message once per repetition
//! (no CDR decoding); the table shows medians.

#![deny(missing_docs)]

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::Instant;

use crate::bag::{BagReader, BagWriter, ReadFilter, StorageFormat, WriterOptions};
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage};
use crate::wire;

/// Payload bytes of one generated image message.
pub const IMAGE_BYTES: usize = 192 * 1024;

/// The `rosbags` timing script, relative to the repository root.
pub const ROSBAGS_SCRIPT: &str =
    concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/bench_rosbags_read.py");

/// Writes the benchmark bag at `path` with about `size_mb` MB of payload; returns
/// (messages, payload bytes, seconds).
pub fn generate(
    path: &Path,
    storage: StorageFormat,
    size_mb: u64,
) -> anyhow::Result<(u64, u64, f64)> {
    let start = Instant::now();
    let mut w = BagWriter::create(path, WriterOptions::new(storage))?;
    let img = w.add_topic::<CompressedImage>("/camera/image/compressed")?;
    let info = w.add_topic::<CameraInfo>("/camera/camera_info")?;
    let target = size_mb * 1_000_000;
    let (mut bytes, mut count, mut state) = (0u64, 0u64, 0x2545_F491_4F6C_DD1Du64);
    let mut data = vec![0u8; IMAGE_BYTES];
    let mut frame = 0i64;
    while bytes < target {
        for chunk in data.chunks_mut(8) {
            // xorshift64*: incompressible, deterministic.
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            let v = state.wrapping_mul(0x2545_F491_4F6C_DD1D).to_le_bytes();
            chunk.copy_from_slice(&v[..chunk.len()]);
        }
        let stamp = 1_700_000_000_000_000_000 + frame * 100_000_000;
        let msg = CompressedImage {
            header: wire::header(stamp, "camera_optical"),
            format: "jpeg".into(),
            data: std::mem::take(&mut data),
        };
        w.write(img, stamp as u64, &msg)?;
        data = msg.data;
        let ci = CameraInfo {
            header: wire::header(stamp, "camera_optical"),
            width: 1920,
            height: 1080,
            k: [2000.0, 0.0, 960.0, 0.0, 2000.0, 540.0, 0.0, 0.0, 1.0],
            ..Default::default()
        };
        w.write(info, stamp as u64, &ci)?;
        bytes += IMAGE_BYTES as u64;
        count += 2;
        frame += 1;
    }
    w.finish()?;
    Ok((count, bytes, start.elapsed().as_secs_f64()))
}

/// One timed read with our reader: (seconds, messages, payload bytes).
pub fn read_once(path: &Path) -> anyhow::Result<(f64, u64, u64)> {
    let start = Instant::now();
    let reader = BagReader::open(path)?;
    let (mut n, mut b) = (0u64, 0u64);
    for m in reader.messages(&ReadFilter::default())? {
        let m = m?;
        n += 1;
        b += m.data.len() as u64;
    }
    Ok((start.elapsed().as_secs_f64(), n, b))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// `rosbags` timing of `path`: (median seconds, messages, bytes), or why it could not run.
fn rosbags_time(path: &Path, reps: usize) -> Result<(f64, u64, u64), String> {
    let py = super::python_interpreter();
    let out = Command::new(&py)
        .arg(ROSBAGS_SCRIPT)
        .arg(path)
        .arg(reps.to_string())
        .output()
        .map_err(|e| format!("{py}: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!(
            "{py} {ROSBAGS_SCRIPT} failed (pip install rosbags?): {}",
            err.lines().last().unwrap_or("")
        ));
    }
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).map_err(|e| format!("bad JSON from script: {e}"))?;
    match (
        v["seconds"].as_f64(),
        v["messages"].as_u64(),
        v["bytes"].as_u64(),
    ) {
        (Some(s), Some(n), Some(b)) => Ok((s, n, b)),
        _ => Err("script JSON lacks seconds/messages/bytes".into()),
    }
}

/// Runs the benchmark and prints the table.
pub fn run(
    size_mb: u64,
    repetitions: usize,
    dir: Option<PathBuf>,
    keep: bool,
) -> anyhow::Result<ExitCode> {
    let reps = repetitions.max(1);
    // A folder of our own is removed afterwards; a given one is left (only our bags go).
    let (dir, own_dir) = match dir {
        Some(d) => (d, false),
        None => (
            std::env::temp_dir().join(format!("bevheight-bench-bag-{}", std::process::id())),
            true,
        ),
    };
    std::fs::create_dir_all(&dir)?;
    println!(
        "bag read throughput, {size_mb} MB of payload ({} KiB images + CameraInfo), median of {reps}",
        IMAGE_BYTES / 1024
    );
    println!(
        "{:<9} {:<22} {:>9} {:>10} {:>10} {:>12}",
        "storage", "reader", "messages", "seconds", "MB/s", "messages/s"
    );
    let result = (|| -> anyhow::Result<()> {
        for storage in [StorageFormat::Mcap, StorageFormat::Sqlite3] {
            let path = dir.join(format!("bench_{}", storage.identifier()));
            if path.exists() {
                std::fs::remove_dir_all(&path)?;
            }
            let (count, bytes, write_s) = generate(&path, storage, size_mb)?;
            let row = |reader: &str, s: f64, n: u64, b: u64| {
                println!(
                    "{:<9} {:<22} {:>9} {:>10.3} {:>10.1} {:>12.0}",
                    storage.identifier(),
                    reader,
                    n,
                    s,
                    b as f64 / 1e6 / s,
                    n as f64 / s
                );
            };
            anyhow::ensure!(bytes >= size_mb * 1_000_000, "generated {bytes} bytes");
            let mut times = Vec::with_capacity(reps);
            let mut seen = (0, 0);
            for _ in 0..reps {
                let (s, n, b) = read_once(&path)?;
                anyhow::ensure!(n == count, "read {n} messages, wrote {count}");
                times.push(s);
                seen = (n, b);
            }
            // MB/s of every message's CDR payload (images, CameraInfo, headers), as read.
            let payload = seen.1;
            row("bevheight (write)", write_s, count, payload);
            row("bevheight (read)", median(times), seen.0, payload);
            match rosbags_time(&path, reps) {
                Ok((s, n, b)) => {
                    anyhow::ensure!(n == count, "rosbags read {n} messages, wrote {count}");
                    row("rosbags (Python read)", s, n, b);
                }
                Err(why) => println!(
                    "{:<9} {:<22} not run: {why}",
                    storage.identifier(),
                    "rosbags"
                ),
            }
            if !keep {
                std::fs::remove_dir_all(&path)?;
            }
        }
        Ok(())
    })();
    if !keep {
        if own_dir {
            let _ = std::fs::remove_dir(&dir);
        }
    } else {
        println!("bags kept in {}", dir.display());
    }
    result?;
    Ok(ExitCode::SUCCESS)
}
