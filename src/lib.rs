//! bevheight: roadside monocular 3D detection (BEVHeight / BEVHeight++) for ROS 2.
//!
//! Data flows one way: message → frame → tensors → BEV → boxes → message. Everything
//! above the `ros` module is ROS-agnostic and shared by the node and every CLI front end.

pub mod bag;
pub mod calib;
pub mod cli;
pub mod data;
pub mod detector;
pub mod eval;
pub mod frame;
pub mod fuzz;
pub mod geometry;
pub mod heap;
pub mod live;
pub mod model;
pub mod msgs;
pub mod parity;
pub mod replay;
pub mod ros;
pub mod train;
pub mod viz;
pub mod wire;
