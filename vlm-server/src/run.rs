//! The networked process: a source fills the latest-frame slot, one task takes the
//! newest frame, runs the [`Pipeline`], publishes the poses, writes debug frames,
//! logs a status line every `status_every` and a summary when it stops. A frame
//! from the network that the [`Gate`](crate::Gate) refuses (stamped ahead of the
//! followed clock, or far larger than the camera model's image) is dropped and
//! counted under `bad_input` (`frame/future-stamp`, `frame/too-large`) before its
//! image is copied, and never takes the place of the frame waiting in the slot; a
//! frame read here is judged by its stamp alone.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use socioform_net::{Bus, FollowedClock};
use socioform_wire::camera::{decode_frame_header, Frame, FrameHeader};
use socioform_wire::{Clock, Keys, PoseBatch};

use crate::source::{self, Source};
use crate::{debug, Pipeline};

/// Options of a run.
#[derive(Debug, Clone)]
pub struct Options {
    pub source: Source,
    /// Frames per second of an `images:` source.
    pub fps: f64,
    pub debug_out: Option<PathBuf>,
    /// Write every n-th frame to `debug_out`.
    pub debug_every: u64,
    pub status_every: Duration,
}

/// What the run did, printed as one JSON line when it stops.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    /// frames, poses, `dropped/<cause>` of detections, `superseded` frames.
    pub counts: BTreeMap<String, u64>,
    /// Messages and frames that did not decode or were refused, by kind and cause.
    pub bad_input: BTreeMap<String, u64>,
}

/// Drops and counts a frame that `gate` refuses, judged against `clock`.
fn refused(
    gate: &crate::Gate,
    h: &FrameHeader,
    clock: &FollowedClock,
    drops: &socioform_net::Drops,
) -> bool {
    match gate.check(h, clock.now()) {
        Ok(()) => false,
        Err(r) => {
            drops.drop_one("frame", r.cause, &r.detail);
            true
        }
    }
}

/// Runs until the source ends or `shutdown` resolves.
pub async fn run(
    bus: Bus,
    keys: Keys,
    mut pipeline: Pipeline,
    opts: Options,
    shutdown: impl std::future::Future<Output = ()>,
) -> anyhow::Result<Summary> {
    let (slot, mut latest) = source::slot();
    let clock = FollowedClock::default();
    let _clock_sub = {
        let (c, drops) = (clock.clone(), bus.drops.clone());
        bus.subscribe::<Clock, _>(&keys.sim_clock(), move |key, m| {
            if !c.tick(m.stamp, m.time_scale, m.running) {
                drops.drop_one("clock", "out-of-sequence", key);
            }
        })
        .await?
    };
    let stop = Arc::new(AtomicBool::new(false));
    let gate = pipeline.gate;
    let mut _frames_sub = None;
    let mut reader = None;
    match &opts.source {
        Source::Zenoh => {
            let (drops, clock) = (bus.drops.clone(), clock.clone());
            let slot = slot.clone();
            let key = keys.sim_camera();
            _frames_sub = Some(
                bus.session
                    .declare_subscriber(&key)
                    .callback(move |sample| {
                        if sample.kind() != zenoh::sample::SampleKind::Put {
                            return;
                        }
                        let bytes = sample.payload().to_bytes();
                        match decode_frame_header(&bytes) {
                            Ok((header, image)) => {
                                if !refused(&gate, &header, &clock, &drops) {
                                    let data = bytes[image..].to_vec();
                                    slot.put(Frame { header, data });
                                }
                            }
                            Err(e) => drops.drop_one("frame", e.cause(), &e.to_string()),
                        }
                    })
                    .await
                    .map_err(|e| anyhow::anyhow!("subscribe {key}: {e}"))?,
            );
            tracing::info!("waiting for frames on {key}");
        }
        other => {
            let (other, slot, stop, clock, fps, camera_fps) = (
                other.clone(),
                slot.clone(),
                stop.clone(),
                clock.clone(),
                opts.fps,
                pipeline.spec.fps,
            );
            reader = Some(std::thread::spawn(move || {
                let now = move || clock.now();
                let r = match &other {
                    Source::Images(dir) => source::images(dir, fps, slot, now, stop),
                    _ => source::capture(&other, camera_fps, slot, now, stop),
                };
                if let Err(e) = &r {
                    tracing::error!("source: {e:#}");
                }
                r
            }));
        }
    }
    drop(slot);
    // Alive once it listens: a frame sent after the token is seen is not lost.
    let _token = bus.alive(&keys.alive("vlm-server", "0")).await?;
    if let Some(d) = &opts.debug_out {
        std::fs::create_dir_all(d)?;
    }

    // The frame's batch is what an agent waits for: it leaves at once (express).
    let batch_pub = bus.express_publisher(&keys.pose_batch()).await?;
    let mut status = tokio::time::interval(opts.status_every);
    status.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    status.tick().await;
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            _ = status.tick() => {
                tracing::info!(counts = ?pipeline.counts, superseded = latest.superseded(), bad_input = ?bus.drops.snapshot(), "status");
                continue;
            }
            changed = latest.changed() => {
                if changed.is_err() {
                    // The source ended and its last frame has been processed.
                    break;
                }
            }
        }
        let Some(waiting) = latest.take() else {
            continue;
        };
        let frame = &waiting.frame;
        let h = &frame.header;
        // The network's frames were judged as they came; a capture's are judged
        // here, by their stamps only.
        if !matches!(opts.source, Source::Zenoh)
            && refused(&crate::Gate::stamps_only(), h, &clock, &bus.drops)
        {
            continue;
        }
        let pixels = if h.step == h.width {
            std::borrow::Cow::Borrowed(&frame.data[..])
        } else {
            std::borrow::Cow::Owned(
                frame
                    .data
                    .chunks(h.step as usize)
                    .flat_map(|row| &row[..h.width as usize])
                    .copied()
                    .collect::<Vec<u8>>(),
            )
        };
        let result =
            tokio::task::block_in_place(|| pipeline.process(h.stamp, &pixels, h.width, h.height));
        let (poses, outcome) = match result {
            Ok(r) => r,
            Err(e) => {
                bus.drops.drop_one("frame", "opencv", &e.to_string());
                continue;
            }
        };
        for d in &outcome.dropped {
            tracing::debug!(
                marker = d.marker,
                cause = d.cause,
                seq = h.seq,
                "dropped a marker"
            );
        }
        // The whole frame first (what an agent hosting many robots answers from),
        // then each pose on its own key.
        for batch in PoseBatch::split(h.stamp, &poses.robots, &poses.obstacles) {
            bus.send(&batch_pub, &batch).await?;
        }
        for p in &poses.robots {
            bus.put(&keys.robot_pose(p.id), p).await?;
        }
        for p in &poses.obstacles {
            bus.put(&keys.obstacle_pose(p.id), p).await?;
        }
        if let Some(dir) = &opts.debug_out {
            if h.seq % opts.debug_every.max(1) == 0 {
                let layout = pipeline.layout.clone();
                if let Err(e) = tokio::task::block_in_place(|| {
                    debug::write(
                        dir, h.seq, h.stamp, &pixels, h.width, h.height, &layout, &outcome,
                    )
                }) {
                    tracing::warn!("debug frame {}: {e:#}", h.seq);
                }
            }
        }
    }
    // Counted now: a frame put while the sources stop is never waited for.
    let superseded = latest.superseded();
    stop.store(true, Ordering::Relaxed);
    if let Some(r) = reader {
        let _ = tokio::task::spawn_blocking(move || r.join()).await;
    }
    let mut counts = pipeline.counts.clone();
    counts.insert("superseded".into(), superseded);
    let summary = Summary {
        counts,
        bad_input: bus.drops.snapshot(),
    };
    tracing::info!(counts = ?summary.counts, bad_input = ?summary.bad_input, "vlm-server stopping");
    Ok(summary)
}
