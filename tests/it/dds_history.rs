//! The vendored RustDDS writer keeps the History depth it was given when no reliable reader
//! is matched (`vendor/rustdds/README.md`): before the patch a reliable keep-last-N writer
//! that nobody read reliably kept every sample up to an 8192-sample backstop (the node's
//! `/rosout` and `/diagnostics` grew for minutes in `bench soak`). A transient-local reader
//! that joins late sees what the writer kept: exactly the last N.

use std::time::{Duration, Instant};

use bevheight::msgs::RosMessage;
use bevheight::msgs::std_msgs::Float64;
use bevheight::ros::qos::qos;
use bevheight::ros::security::{DdsSecurity, participant};
use ros2_client::qos::Durability;
use ros2_client::{Context, Name, NodeName, NodeOptions};

const DOMAIN: u16 = 78;
const DEPTH: usize = 20;
const WRITTEN: usize = 300;

fn context() -> Context {
    let p = participant(DOMAIN, true, &DdsSecurity::Off).expect("DDS participant");
    Context::from_domain_participant(p).expect("ROS 2 context")
}

#[test]
fn a_late_transient_local_reader_gets_only_the_writers_history_depth() {
    let writer_context = context();
    let mut writer_node = writer_context
        .new_node(
            NodeName::new("/", "history_writer").expect("name"),
            NodeOptions::new().enable_rosout(false),
        )
        .expect("writer node");
    let name = Name::parse("/history_probe").expect("topic name");
    let offered = qos(true, Durability::TransientLocal, DEPTH);
    let topic = writer_node
        .create_topic(&name, Float64::TYPE.ros2_client_type(), &offered)
        .expect("topic");
    let publisher = writer_node
        .create_publisher::<Float64>(&topic, Some(offered.clone()))
        .expect("publisher");
    for i in 0..WRITTEN {
        publisher
            .publish(Float64 { data: i as f64 })
            .expect("publish with no reader matched");
    }
    // The writer trims its history every 6 s.
    std::thread::sleep(Duration::from_secs(8));

    let reader_context = context();
    let mut reader_node = reader_context
        .new_node(
            NodeName::new("/", "history_reader").expect("name"),
            NodeOptions::new().enable_rosout(false),
        )
        .expect("reader node");
    let requested = qos(true, Durability::TransientLocal, 1000);
    let topic = reader_node
        .create_topic(&name, Float64::TYPE.ros2_client_type(), &requested)
        .expect("topic");
    let subscription = reader_node
        .create_subscription::<Float64>(&topic, Some(requested))
        .expect("subscription");
    let mut received = Vec::new();
    let start = Instant::now();
    let mut last_new = Instant::now();
    while start.elapsed() < Duration::from_secs(30) {
        match subscription.take() {
            Ok(Some((m, _))) => {
                received.push(m.data as usize);
                last_new = Instant::now();
            }
            Ok(None) => {
                if !received.is_empty() && last_new.elapsed() > Duration::from_secs(3) {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => panic!("take: {e:?}"),
        }
    }
    let expected: Vec<usize> = (WRITTEN - DEPTH..WRITTEN).collect();
    assert_eq!(
        received,
        expected,
        "the late reader got {} samples (first {:?}); the writer should have kept its last {DEPTH}",
        received.len(),
        received.first()
    );
}
