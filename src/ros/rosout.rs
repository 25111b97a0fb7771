//! `/rosout`: every log record of ours at or above the node's level, published as
//! `rcl_interfaces/Log` under the node's logger name, as rclcpp's rosout sink does.
//!
//! [`RosoutLayer`] sits in the process's `tracing` stack behind the level filter (so
//! `--ros-args --log-level` and `RUST_LOG` apply to `/rosout` as to stderr). It publishes nothing
//! until the node [`attach`]es its rosout writer, and nothing after [`detach`]. Records of the DDS
//! stack itself (RustDDS, ros2-client) never go to `/rosout`: they are its own noise, and a record
//! about publishing to `/rosout` must not publish again.

use std::cell::Cell;
use std::fmt::Write as _;
use std::sync::{Arc, Mutex};

use ros2_client::builtin_interfaces::Time;
use ros2_client::{Log, Publisher};
use tracing::field::{Field, Visit};
use tracing_subscriber::layer::Context;

use super::clock::NodeClock;

/// Where records go once a node is attached.
struct Sink {
    writer: Publisher<Log>,
    logger: String,
    clock: Arc<NodeClock>,
}

static SINK: Mutex<Option<Sink>> = Mutex::new(None);

thread_local! {
    /// Set while this thread publishes a record (a record logged from inside the publish is
    /// dropped, not published again).
    static PUBLISHING: Cell<bool> = const { Cell::new(false) };
}

/// The logger name of a node, as rcl forms it: the namespace's segments and the name, joined
/// by `.` (`/bevheight` → `bevheight`, `/site/a/bevheight` → `site.a.bevheight`).
pub fn logger_name(namespace: &str, name: &str) -> String {
    namespace
        .split('/')
        .filter(|s| !s.is_empty())
        .chain([name])
        .collect::<Vec<_>>()
        .join(".")
}

/// Starts publishing records through this `/rosout` writer under the node's logger name,
/// stamped on `clock`.
pub fn attach(writer: Publisher<Log>, logger: String, clock: Arc<NodeClock>) {
    *SINK
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(Sink {
        writer,
        logger,
        clock,
    });
}

/// Stops publishing (before the node goes away).
pub fn detach() {
    SINK.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .take();
}

/// The `tracing` layer that publishes to `/rosout` (see the module doc).
#[derive(Debug, Default, Clone, Copy)]
pub struct RosoutLayer;

/// `rcl_interfaces/Log` severity of a tracing level (TRACE goes out as DEBUG).
fn severity(level: tracing::Level) -> u8 {
    match level {
        tracing::Level::ERROR => Log::ERROR,
        tracing::Level::WARN => Log::WARN,
        tracing::Level::INFO => Log::INFO,
        _ => Log::DEBUG,
    }
}

/// The record's text: its message, then its other fields as `key=value`.
#[derive(Default)]
struct Text(String);

impl Visit for Text {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let rest = std::mem::take(&mut self.0);
            let _ = write!(self.0, "{value:?}");
            self.0.push_str(&rest);
        } else {
            let _ = write!(self.0, " {}={value:?}", field.name());
        }
    }
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for RosoutLayer {
    fn on_event(&self, event: &tracing::Event<'_>, _ctx: Context<'_, S>) {
        let meta = event.metadata();
        let target = meta.target();
        if target.starts_with("rustdds") || target.starts_with("ros2_client") {
            return;
        }
        if PUBLISHING.with(Cell::get) {
            return;
        }
        let sink = SINK
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let Some(sink) = sink.as_ref() else { return };
        let mut text = Text::default();
        event.record(&mut text);
        PUBLISHING.with(|p| p.set(true));
        let _ = sink.writer.publish(Log {
            stamp: Time::from_nanos(sink.clock.now_ns()),
            level: severity(*meta.level()),
            name: sink.logger.clone(),
            msg: text.0,
            file: meta.file().unwrap_or_default().to_owned(),
            function: meta.module_path().unwrap_or(target).to_owned(),
            line: meta.line().unwrap_or(0),
        });
        PUBLISHING.with(|p| p.set(false));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logger_names_follow_rcl() {
        assert_eq!(logger_name("/", "bevheight"), "bevheight");
        assert_eq!(logger_name("/site/a", "bevheight"), "site.a.bevheight");
    }

    #[test]
    fn levels_map_to_rcl_severities() {
        assert_eq!(severity(tracing::Level::ERROR), 40);
        assert_eq!(severity(tracing::Level::WARN), 30);
        assert_eq!(severity(tracing::Level::INFO), 20);
        assert_eq!(severity(tracing::Level::TRACE), 10);
    }
}
