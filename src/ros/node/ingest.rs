//! Ingest: one task per subscription. Transforms go into the shared TF buffer (and each
//! camera's store follows them); images go to their camera's newest-wins slot, `camera_info`
//! to its calibration; defects are refused and counted.

use std::sync::{Arc, Mutex};

use futures::StreamExt;
use tracing::warn;

use super::diagnostics::SharedInputs;
use super::endpoints::Inputs;
use crate::live::{Rejection, TfBuffer};
use crate::ros::camera::{Camera, lock};
use crate::ros::clock::NodeClock;
use crate::wire::{self, BadStamp};

/// Spawns the ingest tasks on `runtime`.
pub(super) fn spawn(
    runtime: &tokio::runtime::Runtime,
    inputs: Inputs,
    cameras: &[Arc<Camera>],
    tf: &Arc<Mutex<TfBuffer>>,
    shared_inputs: &Arc<Mutex<SharedInputs>>,
    road_frame: &Arc<str>,
    clock: &Arc<NodeClock>,
) {
    let Inputs {
        tf: tf_sub,
        tf_static: tf_static_sub,
        own_tf_static,
        clock: clock_sub,
        cameras: subs,
    } = inputs;
    if let Some(sub) = clock_sub {
        let clock = Arc::clone(clock);
        runtime.spawn(async move {
            let stream = sub.async_stream();
            futures::pin_mut!(stream);
            while let Some(r) = stream.next().await {
                match r.map(|(msg, _)| wire::time_to_ns(&msg.clock)) {
                    Ok(Ok(ns)) => clock.set_sim_ns(ns),
                    Ok(Err(e)) => warn!("/clock: {e}"),
                    Err(e) => warn!("/clock: undecodable: {e:?}"),
                }
            }
        });
    }
    for (is_static, sub) in [(false, tf_sub), (true, tf_static_sub)] {
        let (tf, cams, diag, road) = (
            Arc::clone(tf),
            cameras.to_vec(),
            Arc::clone(shared_inputs),
            Arc::clone(road_frame),
        );
        runtime.spawn(async move {
            let stream = sub.async_stream();
            futures::pin_mut!(stream);
            while let Some(r) = stream.next().await {
                let Ok((msg, info)) = r else { continue };
                // The node's own camera poses (`super::tf_out`) are not a TF source.
                if Some(info.publisher_gid()) == own_tf_static {
                    continue;
                }
                let mut buffer = lock(&tf);
                lock(&diag).count_transforms(msg.transforms.len());
                for t in wire::tf_transforms(&msg) {
                    let res = t
                        .map_err(|e| Rejection::new(BadStamp::CAUSE, format!("tf: {e}")))
                        .and_then(|t| {
                            buffer
                                .set_transform(&t, is_static)
                                .map_err(|e| Rejection::new(e.cause(), e.to_string()))
                        });
                    if let Err(r) = res {
                        warn!("tf: {}", r.reason);
                        lock(&diag).refuse(r.cause);
                    }
                }
                for cam in &cams {
                    cam.update_from_tf(&buffer, &road, 0);
                }
            }
        });
    }
    for (cam, sub) in cameras.iter().zip(subs) {
        let (image, compressed, info) = (sub.image, sub.compressed, sub.info);
        if let Some(image) = image {
            let (c, t, r) = (Arc::clone(cam), Arc::clone(tf), Arc::clone(road_frame));
            runtime.spawn(async move {
                let stream = image.async_stream();
                futures::pin_mut!(stream);
                while let Some(m) = stream.next().await {
                    match m {
                        Ok((msg, _)) => c.on_image(msg, &t, &r),
                        Err(e) => c.refuse(&Rejection::new("image_undecodable", format!("{e:?}"))),
                    }
                }
            });
        }
        if let Some(compressed) = compressed {
            let (c, t, r) = (Arc::clone(cam), Arc::clone(tf), Arc::clone(road_frame));
            runtime.spawn(async move {
                let stream = compressed.async_stream();
                futures::pin_mut!(stream);
                while let Some(m) = stream.next().await {
                    match m {
                        Ok((msg, _)) => c.on_compressed(msg, &t, &r),
                        Err(e) => {
                            c.refuse(&Rejection::new("compressed_undecodable", format!("{e:?}")))
                        }
                    }
                }
            });
        }
        let c = Arc::clone(cam);
        runtime.spawn(async move {
            let stream = info.async_stream();
            futures::pin_mut!(stream);
            while let Some(m) = stream.next().await {
                match m {
                    Ok((msg, _)) => c.on_camera_info(&msg),
                    Err(e) => {
                        c.refuse(&Rejection::new("camera_info_undecodable", format!("{e:?}")))
                    }
                }
            }
        });
    }
}
