//! The fuzz targets, by name.

pub mod bag;
pub mod calib;
pub mod cdr;
pub mod weights;

use super::Target;

/// A target's name and how to build it (some build a model or write seed bags first).
pub type TargetMaker = (&'static str, fn() -> anyhow::Result<Target>);

/// Every target, in the order `bench fuzz` runs them.
pub const ALL: &[TargetMaker] = &[
    ("cdr.image", || Ok(cdr::image())),
    ("cdr.compressed_image", || Ok(cdr::compressed_image())),
    ("cdr.camera_info", || Ok(cdr::camera_info())),
    ("cdr.tf_message", || Ok(cdr::tf_message())),
    ("cdr.clock", || Ok(cdr::clock())),
    ("cdr.detection3d_array", || Ok(cdr::detection_array())),
    ("cdr.set_parameters", || Ok(cdr::set_parameters())),
    ("calib.bevheight_yaml", calib::bevheight_yaml),
    ("calib.camera_info_yaml", calib::camera_info_yaml),
    ("calib.dair_intrinsic", calib::dair_intrinsic),
    ("calib.dair_extrinsic", calib::dair_extrinsic),
    ("calib.rope3d_calib", calib::rope3d_calib),
    ("calib.rope3d_denorm", calib::rope3d_denorm),
    ("params.yaml", calib::params_yaml),
    ("bag.mcap", bag::mcap),
    ("bag.sqlite3_file", bag::sqlite3_file),
    ("bag.sqlite3_rows", bag::sqlite3_rows),
    ("bag.metadata_yaml", bag::metadata_yaml),
    ("weights.bpk", weights::bpk),
    ("weights.safetensors", weights::safetensors),
    ("weights.ckpt", weights::ckpt),
];

/// The maker of target `name`.
pub fn find(name: &str) -> Option<&'static TargetMaker> {
    ALL.iter().find(|(n, _)| *n == name)
}
