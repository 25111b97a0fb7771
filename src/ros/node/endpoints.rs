//! Every DDS endpoint of the node, created once at start with the node's remaps and namespace:
//! the inputs ([`Inputs`], handed to [`super::ingest`]) and the outputs ([`CameraOutputs`],
//! used by [`super::publish`]; `/diagnostics`).

use std::collections::BTreeMap;

use anyhow::{Context as _, anyhow};
use ros2_client::dds::rustdds::Topic;
use ros2_client::qos::Durability;
use ros2_client::{Name, Node, Publisher, QosProfile, Subscription};

use super::NodeIdentity;
use super::publish::CameraOutputs;
use crate::msgs::RosMessage;
use crate::msgs::diagnostic_msgs::DiagnosticArray;
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::tf2_msgs::TFMessage;
use crate::ros::args::remap;
use crate::ros::camera::Camera;
use crate::ros::qos::qos;

/// One camera's subscriptions.
pub(super) struct CameraInputs {
    /// `image`.
    pub image: Subscription<Image>,
    /// `image/compressed`.
    pub compressed: Subscription<CompressedImage>,
    /// `camera_info`.
    pub info: Subscription<CameraInfo>,
}

/// The node's subscriptions.
pub(super) struct Inputs {
    /// `/tf`.
    pub tf: Subscription<TFMessage>,
    /// `/tf_static`.
    pub tf_static: Subscription<TFMessage>,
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
    /// Per camera, the absolute names of `image` and `image/compressed` (QoS checks).
    pub image_topics: Vec<(String, String)>,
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
        image_reliable: bool,
    ) -> anyhow::Result<Self> {
        let reliable = |depth| qos(true, Durability::Volatile, depth);
        let sensor = |reliable_reader: bool| qos(reliable_reader, Durability::Volatile, 1);
        let mut w = Wiring { node, identity };
        let tf = w.subscription("/tf", reliable(100))?;
        let tf_static = w.subscription("/tf_static", qos(true, Durability::TransientLocal, 100))?;
        let diagnostics = w.publisher("/diagnostics", reliable(10))?;
        let mut inputs = Vec::new();
        let mut outputs = Vec::new();
        let mut image_topics = Vec::new();
        for cam in cameras {
            let c = &cam.config;
            inputs.push(CameraInputs {
                image: w.subscription(&c.topic("image"), sensor(image_reliable))?,
                compressed: w.subscription(&c.topic("image/compressed"), sensor(image_reliable))?,
                info: w.subscription(&c.topic("camera_info"), sensor(false))?,
            });
            image_topics.push((
                w.absolute(&c.topic("image")),
                w.absolute(&c.topic("image/compressed")),
            ));
            let mut stages = BTreeMap::new();
            for s in stage_names {
                let topic = c.topic(&format!("debug/processing_time/{s}_ms"));
                stages.insert(s.clone(), w.publisher(&topic, reliable(1))?);
            }
            outputs.push(CameraOutputs {
                label: c.label().to_owned(),
                detections: w.publisher(&c.topic("detections"), reliable(10))?,
                markers: w.publisher(&c.topic("markers"), reliable(1))?,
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
                cameras: inputs,
            },
            outputs,
            diagnostics,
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
