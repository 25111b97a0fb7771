//! Every DDS endpoint of the node, created once at start with the node's remaps and namespace:
//! the inputs ([`Inputs`], handed to [`super::ingest`]) and the outputs ([`CameraOutputs`],
//! used by [`super::publish`]; `/diagnostics`).

use std::collections::BTreeMap;

use anyhow::{Context as _, anyhow};
use ros2_client::dds::rustdds::Topic;
use ros2_client::qos::Durability;
use ros2_client::{Gid, Log, MessageTypeName, Name, Node, Publisher, QosProfile, Subscription};

use super::NodeIdentity;
use super::publish::CameraOutputs;
use crate::msgs::RosMessage;
use crate::msgs::diagnostic_msgs::DiagnosticArray;
use crate::msgs::rosgraph_msgs::Clock;
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::tf2_msgs::TFMessage;
use crate::ros::args::remap;
use crate::ros::camera::Camera;
use crate::ros::config::{ImageTransport, NodeConfig};
use crate::ros::qos::qos;

/// One camera's subscriptions (the image streams `image_transport` chose).
pub(super) struct CameraInputs {
    /// `image`, unless `image_transport` is `compressed`.
    pub image: Option<Subscription<Image>>,
    /// `image/compressed`, unless `image_transport` is `raw`.
    pub compressed: Option<Subscription<CompressedImage>>,
    /// `camera_info`.
    pub info: Subscription<CameraInfo>,
}

/// The node's subscriptions.
pub(super) struct Inputs {
    /// `/tf`.
    pub tf: Subscription<TFMessage>,
    /// `/tf_static`.
    pub tf_static: Subscription<TFMessage>,
    /// The node's own `/tf_static` writer, whose samples ingest skips.
    pub own_tf_static: Option<Gid>,
    /// `/clock`, with `use_sim_time`.
    pub clock: Option<Subscription<Clock>>,
    /// Per camera, in `cameras` order.
    pub cameras: Vec<CameraInputs>,
}

/// Every endpoint.
pub(super) struct Endpoints {
    /// What ingest reads.
    pub inputs: Inputs,
    /// Per camera, its outputs.
    pub outputs: Vec<CameraOutputs>,
    /// `/diagnostics`.
    pub diagnostics: Publisher<DiagnosticArray>,
    /// `/rosout` (rclcpp's rosout QoS: reliable, transient local, keep last 1000).
    pub rosout: Publisher<Log>,
    /// `/tf_static` out (the cameras' own poses; reliable, transient local, keep last 1, as
    /// tf2's static broadcaster), with `publish_camera_tf`.
    pub tf_static_out: Option<Publisher<TFMessage>>,
    /// Per camera, its image topics (QoS and transport checks).
    pub image_topics: Vec<ImageTopics>,
}

/// One camera's image topics by their absolute names, and which of them it subscribes to.
#[derive(Debug, Clone)]
pub(super) struct ImageTopics {
    /// `image`.
    pub raw: String,
    /// `image/compressed`.
    pub compressed: String,
    /// What the camera subscribes to.
    pub transport: ImageTransport,
}

impl ImageTopics {
    /// `(topic, subscribed)` for both streams.
    pub fn each(&self) -> [(&str, bool); 2] {
        [
            (&self.raw, self.transport.raw()),
            (&self.compressed, self.transport.compressed()),
        ]
    }
}

impl Endpoints {
    /// Creates every subscription and publisher of these cameras.
    ///
    /// # Errors
    /// A topic name that does not parse, or a DDS failure, named.
    pub(super) fn create(
        node: &mut Node,
        identity: &NodeIdentity,
        cameras: &[std::sync::Arc<Camera>],
        stage_names: &[String],
        config: &NodeConfig,
    ) -> anyhow::Result<Self> {
        let image_reliable = config.image_reliability.is_reliable();
        let transport = config.image_transport;
        let reliable = |depth| qos(true, Durability::Volatile, depth);
        let sensor = |reliable_reader: bool| qos(reliable_reader, Durability::Volatile, 1);
        let mut w = Wiring { node, identity };
        let tf = w.subscription("/tf", reliable(100))?;
        let tf_static = w.subscription("/tf_static", qos(true, Durability::TransientLocal, 100))?;
        let tf_static_out: Option<Publisher<TFMessage>> = if config.publish_camera_tf {
            Some(w.publisher("/tf_static", qos(true, Durability::TransientLocal, 1))?)
        } else {
            None
        };
        let diagnostics = w.publisher("/diagnostics", reliable(10))?;
        let rosout = {
            let q = qos(true, Durability::TransientLocal, 1000);
            let name = w.name("/rosout")?;
            let t = w
                .node
                .create_topic(&name, MessageTypeName::new("rcl_interfaces", "Log"), &q)
                .context("topic /rosout")?;
            w.node
                .create_publisher(&t, Some(q))
                .context("publisher /rosout")?
        };
        // rclcpp's ClockQoS: best effort, depth 1.
        let clock = if config.use_sim_time {
            Some(w.subscription("/clock", qos(false, Durability::Volatile, 1))?)
        } else {
            None
        };
        let mut inputs = Vec::new();
        let mut outputs = Vec::new();
        let mut image_topics = Vec::new();
        for cam in cameras {
            let c = &cam.config;
            let image = if transport.raw() {
                Some(w.subscription(&c.topic("image"), sensor(image_reliable))?)
            } else {
                None
            };
            let compressed = if transport.compressed() {
                Some(w.subscription(&c.topic("image/compressed"), sensor(image_reliable))?)
            } else {
                None
            };
            inputs.push(CameraInputs {
                image,
                compressed,
                info: w.subscription(&c.topic("camera_info"), sensor(false))?,
            });
            image_topics.push(ImageTopics {
                raw: w.absolute(&c.topic("image")),
                compressed: w.absolute(&c.topic("image/compressed")),
                transport,
            });
            let mut stages = BTreeMap::new();
            for s in stage_names {
                let topic = c.topic(&format!("debug/processing_time/{s}_ms"));
                stages.insert(s.clone(), w.publisher(&topic, reliable(1))?);
            }
            outputs.push(CameraOutputs {
                label: c.label().to_owned(),
                detections: if config.output_format.vision_msgs() {
                    Some(w.publisher(&c.topic("detections"), reliable(10))?)
                } else {
                    None
                },
                objects: if config.output_format.autoware() {
                    Some(w.publisher(&c.topic("objects"), reliable(10))?)
                } else {
                    None
                },
                markers: w.publisher(&c.topic("markers"), reliable(1))?,
                markers_topic: w.absolute(&c.topic("markers")),
                label_info: w.publisher(
                    &c.topic("label_info"),
                    qos(true, Durability::TransientLocal, 1),
                )?,
                stages,
                latency: w.publisher(&c.topic("debug/pipeline_latency_ms"), reliable(1))?,
            });
        }
        Ok(Self {
            inputs: Inputs {
                tf,
                tf_static,
                own_tf_static: tf_static_out.as_ref().map(Publisher::gid),
                clock,
                cameras: inputs,
            },
            outputs,
            diagnostics,
            rosout,
            tf_static_out,
            image_topics,
        })
    }
}

/// Creates endpoints under the node's remaps and namespace.
struct Wiring<'a> {
    node: &'a mut Node,
    identity: &'a NodeIdentity,
}

impl Wiring<'_> {
    /// The topic's fully resolved name (remapped, then put under the node namespace when
    /// relative). Resolved here: ros2-client 0.12.1 would give `rt//image` for a relative name
    /// in the root namespace.
    fn name(&self, topic: &str) -> anyhow::Result<Name> {
        let full = self.absolute(topic);
        Name::parse(&full).map_err(|e| anyhow!("topic name {full:?}: {e:?}"))
    }

    /// The topic of message type `M` under its resolved name.
    fn topic<M: RosMessage>(
        &mut self,
        topic: &str,
        q: &QosProfile,
    ) -> anyhow::Result<(Topic, Name)> {
        let name = self.name(topic)?;
        let t = self
            .node
            .create_topic(&name, M::TYPE.ros2_client_type(), q)
            .with_context(|| format!("topic {name}"))?;
        Ok((t, name))
    }

    fn subscription<M: RosMessage + ros2_client::Message + 'static>(
        &mut self,
        topic: &str,
        q: QosProfile,
    ) -> anyhow::Result<Subscription<M>> {
        let (t, name) = self.topic::<M>(topic, &q)?;
        self.node
            .create_subscription(&t, Some(q))
            .with_context(|| format!("subscription {name}"))
    }

    fn publisher<M: RosMessage + ros2_client::Message>(
        &mut self,
        topic: &str,
        q: QosProfile,
    ) -> anyhow::Result<Publisher<M>> {
        let (t, name) = self.topic::<M>(topic, &q)?;
        self.node
            .create_publisher(&t, Some(q))
            .with_context(|| format!("publisher {name}"))
    }

    /// The DDS-level absolute name of a relative topic of this node.
    fn absolute(&self, topic: &str) -> String {
        let mapped = remap(&self.identity.remaps, topic);
        if mapped.starts_with('/') {
            mapped
        } else if self.identity.namespace == "/" {
            format!("/{mapped}")
        } else {
            format!("{}/{mapped}", self.identity.namespace)
        }
    }
}
