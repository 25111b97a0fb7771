//! The QoS profiles of bevheight's DDS endpoints, shared by the node and `replay --realtime`
//! (which must offer what the node requests).

use std::time::Duration;

use ros2_client::qos::{Durability, History, QosProfile, Reliability, WhenFull};

/// A keep-last profile: reliable (writers wait up to 20 ms when full) or best effort.
pub fn qos(reliable: bool, durability: Durability, depth: usize) -> QosProfile {
    QosProfile {
        reliability: if reliable {
            Reliability::Reliable {
                when_full: WhenFull::Wait(Duration::from_millis(20)),
            }
        } else {
            Reliability::BestEffort
        },
        durability,
        history: History::KeepLast { depth },
        ..QosProfile::subscription_default()
    }
}
