//! `bevheight calib show|check FILE`: parse any supported calibration and report on it.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Subcommand;

use crate::calib::{self, CalibrationFile};
use crate::geometry::frames::{GroundPlane, horizon_row};

/// Calibration subcommands.
#[derive(Debug, Subcommand)]
pub enum CalibCommand {
    /// Print K, pose, camera height, pitch/roll and the horizon row.
    Show {
        /// A bevheight/ROS YAML, DAIR-V2X-I JSON or Rope3D TXT calibration file.
        file: PathBuf,
    },
    /// Validate a calibration file; exit 1 on error.
    Check {
        /// A bevheight/ROS YAML, DAIR-V2X-I JSON or Rope3D TXT calibration file.
        file: PathBuf,
    },
}

/// Runs a calib subcommand.
pub fn run(cmd: CalibCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        CalibCommand::Show { file } => {
            let loaded = calib::load(&file)?;
            print!("{}", describe(&file, &loaded));
            Ok(ExitCode::SUCCESS)
        }
        CalibCommand::Check { file } => match calib::load(&file) {
            Ok(loaded) => {
                println!("{}: OK ({})", file.display(), loaded.format.name());
                for warning in warnings(&loaded) {
                    println!("warning: {warning}");
                }
                Ok(ExitCode::SUCCESS)
            }
            Err(err) => {
                println!("{}: INVALID", file.display());
                println!("error: {err}");
                Ok(ExitCode::from(1))
            }
        },
    }
}

/// Non-fatal observations about a valid calibration.
pub fn warnings(loaded: &CalibrationFile) -> Vec<String> {
    let mut out = Vec::new();
    if !loaded.intrinsics.distortion.is_zero() {
        out.push(
            "distortion coefficients are non-zero: BEVHeight assumes rectified images \
             (the official code ignores them too); feed rectified images"
                .to_string(),
        );
    }
    if loaded.extrinsics.is_none() {
        out.push("no extrinsics in this file: supply the camera pose by tf, parameters or a bevheight YAML".into());
    }
    if let Some(extr) = &loaded.extrinsics {
        let pitch = extr.optical_axis_pitch_deg();
        if pitch <= 0.0 {
            out.push(format!(
                "the camera looks {:.1}° above the horizontal: roadside cameras look down",
                -pitch
            ));
        }
    }
    out
}

/// The `calib show` report.
pub fn describe(file: &Path, loaded: &CalibrationFile) -> String {
    use std::fmt::Write;
    let intr = &loaded.intrinsics;
    let mut s = String::new();
    let _ = writeln!(s, "file:        {}", file.display());
    let _ = writeln!(s, "format:      {}", loaded.format.name());
    if let Some(name) = &loaded.camera_name {
        let _ = writeln!(s, "camera:      {name}");
    }
    let _ = writeln!(s, "image:       {}×{}", intr.width, intr.height);
    let k = &intr.k;
    let _ = writeln!(
        s,
        "K:           [{:.4}, {:.4}, {:.4}]",
        k[(0, 0)],
        k[(0, 1)],
        k[(0, 2)]
    );
    let _ = writeln!(
        s,
        "             [{:.4}, {:.4}, {:.4}]",
        k[(1, 0)],
        k[(1, 1)],
        k[(1, 2)]
    );
    let _ = writeln!(
        s,
        "             [{:.4}, {:.4}, {:.4}]",
        k[(2, 0)],
        k[(2, 1)],
        k[(2, 2)]
    );
    let _ = writeln!(
        s,
        "distortion:  {} {:?}",
        intr.distortion.model.ros_name(),
        intr.distortion.coefficients
    );
    match &loaded.extrinsics {
        None => {
            let _ = writeln!(s, "pose:        (none in this file)");
        }
        Some(extr) => {
            let pose = extr.pose();
            let plane = GroundPlane::from_extrinsics(extr);
            let m = extr.camera_to_road_matrix();
            let _ = writeln!(
                s,
                "camera→road: [{:.6}, {:.6}, {:.6}, {:.4}]",
                m[(0, 0)],
                m[(0, 1)],
                m[(0, 2)],
                m[(0, 3)]
            );
            let _ = writeln!(
                s,
                "             [{:.6}, {:.6}, {:.6}, {:.4}]",
                m[(1, 0)],
                m[(1, 1)],
                m[(1, 2)],
                m[(1, 3)]
            );
            let _ = writeln!(
                s,
                "             [{:.6}, {:.6}, {:.6}, {:.4}]",
                m[(2, 0)],
                m[(2, 1)],
                m[(2, 2)],
                m[(2, 3)]
            );
            let _ = writeln!(
                s,
                "position:    x {:.4} m, y {:.4} m, z {:.4} m",
                pose.x, pose.y, pose.z
            );
            let _ = writeln!(
                s,
                "rpy:         roll {:.3}°, pitch {:.3}° (down), yaw {:.3}°",
                pose.roll_deg, pose.pitch_deg, pose.yaw_deg
            );
            let _ = writeln!(
                s,
                "height:      {:.4} m above the reference plane",
                plane.reference_height()
            );
            let d = plane.denorm();
            let _ = writeln!(
                s,
                "denorm:      {:.6} {:.6} {:.6} {:.6}",
                d[0], d[1], d[2], d[3]
            );
            let _ = writeln!(
                s,
                "axis pitch:  {:.3}° below horizontal",
                extr.optical_axis_pitch_deg()
            );
            match horizon_row(intr, extr, intr.cx()) {
                Some(v) => {
                    let _ = writeln!(
                        s,
                        "horizon row: {v:.1} px at column cx (rows above it never reach the road)"
                    );
                }
                None => {
                    let _ = writeln!(s, "horizon row: none (horizon not crossing column cx)");
                }
            }
        }
    }
    for warning in warnings(loaded) {
        let _ = writeln!(s, "warning:     {warning}");
    }
    s
}
