//! Camera TF out: the effective `road_frame ← camera` pose of every camera whose extrinsics come
//! from parameters or a calibration file, on `/tf_static` (transient local, so RViz and nodes
//! that start later see it), republished when it changes. A pose that came from TF is never
//! echoed back, and the node ignores its own `/tf_static` on the way in.

use std::sync::Arc;
use std::time::Duration;

use ros2_client::Publisher;
use tracing::{info, warn};

use super::Shutdown;
use crate::live::{Source, StampedTransform};
use crate::msgs::tf2_msgs::TFMessage;
use crate::ros::camera::{Camera, lock};
use crate::ros::clock::NodeClock;
use crate::wire;

/// How often the cameras' poses are checked for a change.
const POLL: Duration = Duration::from_millis(100);

/// Publishes the cameras' own poses on `/tf_static`.
pub(super) struct TfBroadcaster {
    /// `/tf_static`, transient local.
    pub publisher: Publisher<TFMessage>,
    /// The cameras.
    pub cameras: Vec<Arc<Camera>>,
    /// The parent frame of every camera pose.
    pub road_frame: String,
    /// Stamps the transforms.
    pub clock: Arc<NodeClock>,
}

/// A camera's pose as broadcast: its optical frame, translation and quaternion `[x, y, z, w]`.
type OwnPose = (String, [f64; 3], [f64; 4]);

/// A camera's pose to broadcast (`camera_to_road`), when the extrinsics in effect come from
/// parameters or a file and the frame is known.
fn own_pose(cam: &Camera) -> Option<OwnPose> {
    let source = cam.store.status().extrinsics_source?;
    if !matches!(source, Source::Parameters | Source::File) {
        return None;
    }
    let geometry = cam.store.current()?;
    let frame = lock(&cam.camera_frame).clone()?;
    let iso = geometry.calibration.extrinsics.camera_to_road;
    let (t, q) = (iso.translation.vector, iso.rotation.coords);
    Some((frame, [t.x, t.y, t.z], [q.x, q.y, q.z, q.w]))
}

impl TfBroadcaster {
    /// Every [`POLL`], the set of own poses; published whole (one `TFMessage`, as a static
    /// broadcaster latches one sample) whenever it differs from the last one sent.
    pub(super) async fn run(self, shutdown: Shutdown) {
        let mut last: Vec<Option<OwnPose>> = vec![None; self.cameras.len()];
        let mut tick = tokio::time::interval(POLL);
        while !shutdown.is_set() {
            tick.tick().await;
            let now: Vec<_> = self.cameras.iter().map(|c| own_pose(c)).collect();
            if now == last {
                continue;
            }
            let stamp = self.clock.now_ns();
            let transforms: Vec<StampedTransform> = now
                .iter()
                .flatten()
                .map(|(frame, t, q)| StampedTransform {
                    parent: self.road_frame.clone(),
                    child: frame.clone(),
                    stamp_ns: stamp,
                    translation: *t,
                    rotation: *q,
                })
                .collect();
            match self.publisher.publish(wire::tf_message(&transforms)) {
                Ok(()) => {
                    let frames: Vec<&str> = transforms.iter().map(|t| t.child.as_str()).collect();
                    info!(
                        "/tf_static: {} ← {}",
                        self.road_frame,
                        if frames.is_empty() {
                            "nothing (every pose comes from TF now)".to_owned()
                        } else {
                            frames.join(", ")
                        }
                    );
                    last = now;
                }
                Err(e) => warn!("/tf_static: {e:?}"),
            }
        }
    }
}
