//! Publishing one frame's result: `detections` and / or `objects` (as `output_format` chooses),
//! `markers` (only while someone subscribes), the per-stage times and the pipeline latency;
//! `label_info` once at start.

use std::collections::BTreeMap;

use ros2_client::{Node, Publisher};
use tracing::warn;

use crate::msgs::autoware_perception_msgs::DetectedObjects;
use crate::msgs::std_msgs::Float64;
use crate::msgs::vision_msgs::{Detection3DArray, LabelInfo};
use crate::msgs::visualization_msgs::MarkerArray;
use crate::ros::clock::NodeClock;
use crate::ros::step::StepOutput;
use crate::wire;

/// One camera's publishers.
pub(super) struct CameraOutputs {
    /// The camera's label for logs.
    pub label: String,
    /// `detections` (vision_msgs), unless `output_format` is `autoware`.
    pub detections: Option<Publisher<Detection3DArray>>,
    /// `objects` (autoware_perception_msgs), when `output_format` asks for it.
    pub objects: Option<Publisher<DetectedObjects>>,
    /// `markers`.
    pub markers: Publisher<MarkerArray>,
    /// The markers topic's absolute name: markers are built only while something subscribes.
    pub markers_topic: String,
    /// `label_info` (transient local).
    pub label_info: Publisher<LabelInfo>,
    /// `debug/processing_time/<stage>_ms`.
    pub stages: BTreeMap<String, Publisher<Float64>>,
    /// `debug/pipeline_latency_ms`.
    pub latency: Publisher<Float64>,
}

impl CameraOutputs {
    /// Publishes `label_info`: the class list and the score threshold.
    pub(super) fn publish_label_info(&self, road_frame: &str, classes: &[String], threshold: f32) {
        let msg = wire::label_info_msg(road_frame, classes, threshold);
        if let Err(e) = self.label_info.publish(msg) {
            warn!("{}: label_info: {e:?}", self.label);
        }
    }

    /// Publishes the result of the frame stamped `stamp`; returns the latency from the stamp to
    /// the published detections on the node's clock, nanoseconds (also published, in
    /// milliseconds), `None` while a simulated clock has no time.
    pub(super) fn publish(
        &self,
        node: &Node,
        clock: &NodeClock,
        road_frame: &str,
        stamp: i64,
        out: &StepOutput,
    ) -> Option<i64> {
        let boxes = &out.boxes;
        if let Some(p) = &self.detections
            && let Err(e) = p.publish(wire::detections_msg(stamp, road_frame, boxes))
        {
            warn!("{}: detections: {e:?}", self.label);
        }
        if let Some(p) = &self.objects
            && let Err(e) = p.publish(wire::objects_msg(stamp, road_frame, boxes))
        {
            warn!("{}: objects: {e:?}", self.label);
        }
        // By topic name: `Publisher::get_subscription_count` logs an ERROR for every call
        // until a first reader has matched, i.e. once per frame on a site without RViz.
        if node.subscription_count(&self.markers_topic) > 0
            && let Err(e) = self
                .markers
                .publish(wire::markers_msg(stamp, road_frame, boxes))
        {
            warn!("{}: markers: {e:?}", self.label);
        }
        for (stage, ms) in &out.stages_ms {
            if let Some(p) = self.stages.get(stage) {
                let _ = p.publish(Float64 { data: *ms });
            }
        }
        if !clock.has_time() {
            return None;
        }
        let latency_ns = clock.now_ns() - stamp;
        let _ = self.latency.publish(Float64 {
            data: latency_ns as f64 / 1e6,
        });
        Some(latency_ns)
    }
}
