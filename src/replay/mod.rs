//! Offline replay: runs the detector on every image of a bag, deterministically and as fast
//! as the machine allows, and writes the detections (`vision_msgs/Detection3DArray` on
//! `/detections`, cube markers on `/markers`) with the original stamps to a new bag.
//!
//! - [`folder`]: the detector over a DAIR-V2X-I folder instead of a bag (`eval model`, `demo`).
//! - [`perturb`]: the robustness protocol's per-frame roll/pitch perturbations.
//! - [`record`]: `bevheight_replay.json`, what a replay did (written into the output bag).
//! - [`run`]: the replay loop.
//! - [`realtime`]: `--realtime`, the bag played over DDS (with `/clock`) into a running node
//!   and its output recorded.

#![deny(missing_docs)]

pub mod folder;
pub mod perturb;
pub mod realtime;
pub mod record;
pub mod run;

pub use perturb::PerturbSpec;
pub use realtime::{RealtimeOptions, RealtimeSummary, RecordTopic, play_realtime};
pub use record::{RECORD_FILE, ReplayFrame, ReplayRecord};
pub use run::{ReplayError, ReplayOptions, replay};
