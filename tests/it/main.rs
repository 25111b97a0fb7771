//! The one integration-test binary (ripgrep style): one module per feature.

mod bag_errors;
mod bag_interop;
mod bag_roundtrip;
mod py;
