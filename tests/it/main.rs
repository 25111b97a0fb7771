//! The one integration-test binary: one module per feature (linking the crate once).

mod bag_errors;
mod bag_interop;
mod bag_roundtrip;
mod calib_files;
mod cli_calib;
mod convert_bag;
mod detector;
mod dh_fusion_torch;
mod eval_cli;
mod eval_dair;
mod eval_golden;
mod frame_decode;
mod geometry_golden;
mod geometry_random;
mod live_calibration;
mod malformed_inputs;
mod model_family;
mod model_parity;
mod py;
mod replay_bag;
mod resnet_bottleneck;
mod ros_node;
mod support;
mod synth;
mod tf_buffer;
mod train_smoke;
