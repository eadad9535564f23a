//! Where frames come from. Every source writes each frame into one latest-frame slot
//! (a `tokio::sync::watch` channel): a frame that arrives while the pipeline is busy
//! replaces the one waiting, so the server always works on the newest frame and
//! never builds a queue. A frame replaced that way before the pipeline took it is
//! counted (`superseded`); a frame the source never put (refused, unreadable, lost
//! on the way) is not.
//!
//! - `zenoh`: the sim camera on `<ns>/sim/camera` (stamped by sim-world's clock);
//!   frames that do not decode are dropped and counted by cause.
//! - `v4l2:/dev/videoN`: a webcam through OpenCV's VideoCapture (V4L2 back end).
//! - `file:PATH`: a video file, read at its own frame rate, or at the camera
//!   model's when the file's is unknown or outside [`FILE_FPS`].
//! - `images:DIR`: the images of a directory in name order, at `--fps`.
//!
//! Camera, video and image frames are stamped with the followed clock when they are
//! read (wall time on a real lab).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use opencv::core::Mat;
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc, videoio};
use socioform_wire::Frame;
use tokio::sync::watch;

/// A frame in the slot, and whether the pipeline has taken it.
#[derive(Debug)]
pub struct Waiting {
    pub frame: Frame,
    taken: AtomicBool,
}

/// The slot's sending side: a frame put replaces the one waiting. Every clone puts
/// into the same slot; the slot closes when the last one is dropped.
#[derive(Debug, Clone)]
pub struct Slot {
    tx: watch::Sender<Option<Arc<Waiting>>>,
    superseded: Arc<AtomicU64>,
}

/// The slot's taking side: the pipeline's.
#[derive(Debug)]
pub struct Taker {
    rx: watch::Receiver<Option<Arc<Waiting>>>,
    superseded: Arc<AtomicU64>,
}

/// An empty slot.
pub fn slot() -> (Slot, Taker) {
    let (tx, rx) = watch::channel(None);
    let superseded = Arc::new(AtomicU64::new(0));
    (
        Slot {
            tx,
            superseded: superseded.clone(),
        },
        Taker { rx, superseded },
    )
}

impl Slot {
    /// Puts `frame` in the slot; the frame it replaces, if the pipeline never took
    /// it, is counted superseded.
    pub fn put(&self, frame: Frame) {
        let old = self.tx.send_replace(Some(Arc::new(Waiting {
            frame,
            taken: AtomicBool::new(false),
        })));
        if old.is_some_and(|w| !w.taken.load(Ordering::Acquire)) {
            self.superseded.fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl Taker {
    /// Waits for a frame not yet taken; an error once every [`Slot`] is dropped
    /// and the last frame was taken.
    pub async fn changed(&mut self) -> Result<(), watch::error::RecvError> {
        self.rx.changed().await
    }

    /// The frame waiting, marked taken. It is marked while the slot is held, so a
    /// frame put at the same moment either replaces it before (and it counts as
    /// superseded, this returning the new one) or after (and it does not).
    pub fn take(&mut self) -> Option<Arc<Waiting>> {
        let held = self.rx.borrow_and_update();
        let w = held.clone()?;
        w.taken.store(true, Ordering::Release);
        Some(w)
    }

    /// Frames replaced in the slot before they were taken, so far.
    pub fn superseded(&self) -> u64 {
        self.superseded.load(Ordering::Relaxed)
    }
}

/// A source named on the command line.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    Zenoh,
    V4l2(PathBuf),
    File(PathBuf),
    Images(PathBuf),
}

impl std::str::FromStr for Source {
    type Err = String;
    fn from_str(s: &str) -> Result<Source, String> {
        let path = |p: &str, what: &str| {
            if p.is_empty() {
                Err(format!("`{s}`: give the {what} after the colon"))
            } else {
                Ok(PathBuf::from(p))
            }
        };
        match s.split_once(':') {
            None if s == "zenoh" => Ok(Source::Zenoh),
            Some(("v4l2", p)) => path(p, "device, e.g. v4l2:/dev/video0").map(Source::V4l2),
            Some(("file", p)) => path(p, "video file").map(Source::File),
            Some(("images", p)) => path(p, "directory").map(Source::Images),
            _ => Err(format!(
                "`{s}`: expected zenoh, v4l2:/dev/videoN, file:PATH or images:DIR"
            )),
        }
    }
}

/// A mono8 copy of an OpenCV image (grey or BGR).
pub fn to_mono8(img: &Mat) -> anyhow::Result<(u32, u32, Vec<u8>)> {
    let grey = if img.channels() == 1 {
        img.clone()
    } else {
        let mut g = Mat::default();
        let code = if img.channels() == 4 {
            imgproc::COLOR_BGRA2GRAY
        } else {
            imgproc::COLOR_BGR2GRAY
        };
        imgproc::cvt_color_def(img, &mut g, code)?;
        g
    };
    let grey = if grey.is_continuous() {
        grey
    } else {
        grey.try_clone()?
    };
    let data = grey.data_bytes()?.to_vec();
    Ok((grey.cols() as u32, grey.rows() as u32, data))
}

/// The frame rates (Hz) a video file's own is taken from: above the first, at
/// most the second. Outside, the file's rate is not believed.
pub const FILE_FPS: (f64, f64) = (0.1, 1000.0);

/// The interval between a video file's frames: one over its own rate `reported`
/// when that lies in [`FILE_FPS`], else over `fallback` (the camera model's rate;
/// 10 Hz if that is not in the range either), with a warning.
pub fn file_pace(reported: f64, fallback: f64) -> Duration {
    let sane = |f: f64| f > FILE_FPS.0 && f <= FILE_FPS.1;
    let fps = if sane(reported) {
        reported
    } else {
        let fps = if sane(fallback) { fallback } else { 10.0 };
        tracing::warn!(
            "the video's frame rate ({reported} Hz) is unknown or out of ({}, {}] Hz: read at {fps} Hz",
            FILE_FPS.0,
            FILE_FPS.1
        );
        fps
    };
    Duration::from_secs_f64(1.0 / fps)
}

/// Reads a camera or a video file on this thread until it ends or `stop` is set;
/// `now` stamps each frame. A video file whose frame rate is not known is read at
/// `camera_fps` (the camera model's).
pub fn capture(
    source: &Source,
    camera_fps: f64,
    slot: Slot,
    now: impl Fn() -> f64,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<()> {
    let (mut cap, pace) = match source {
        Source::V4l2(dev) => {
            let cap =
                videoio::VideoCapture::from_file(dev.display().to_string(), videoio::CAP_V4L2)
                    .with_context(|| format!("open {}", dev.display()))?;
            (cap, None)
        }
        Source::File(path) => {
            let cap =
                videoio::VideoCapture::from_file(path.display().to_string(), videoio::CAP_ANY)
                    .with_context(|| format!("open {}", path.display()))?;
            let fps = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
            (cap, Some(file_pace(fps, camera_fps)))
        }
        _ => bail!("not a capture source"),
    };
    if !cap.is_opened()? {
        bail!("cannot open {source:?}");
    }
    let mut seq = 0u64;
    let mut img = Mat::default();
    let started = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if !cap.read(&mut img)? || img.empty() {
            tracing::info!(frames = seq, "the source ended");
            break;
        }
        let (w, h, data) = to_mono8(&img)?;
        slot.put(Frame::mono8(now(), seq, "camera", w, h, data));
        seq += 1;
        if let Some(p) = pace {
            let due = started + p * seq as u32;
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
    }
    Ok(())
}

/// Reads the images of `dir` in name order at `fps` on this thread.
pub fn images(
    dir: &std::path::Path,
    fps: f64,
    slot: Slot,
    now: impl Fn() -> f64,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<()> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("read {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                ["png", "jpg", "jpeg", "bmp", "pgm", "tif", "tiff"]
                    .contains(&e.to_ascii_lowercase().as_str())
            })
        })
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("no images (png, jpg, bmp, pgm, tif) in {}", dir.display());
    }
    let pace = Duration::from_secs_f64(1.0 / fps.clamp(0.1, 1000.0));
    let started = Instant::now();
    for (seq, f) in files.iter().enumerate() {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let img = imgcodecs::imread(f.display().to_string(), imgcodecs::IMREAD_GRAYSCALE)
            .map_err(|e| anyhow!("{}: {e}", f.display()))?;
        if img.empty() {
            tracing::warn!("{}: not an image; skipped", f.display());
            continue;
        }
        let (w, h, data) = to_mono8(&img)?;
        slot.put(Frame::mono8(now(), seq as u64, "images", w, h, data));
        let due = started + pace * (seq as u32 + 1);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    tracing::info!(images = files.len(), "every image was read");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_parse() {
        assert_eq!("zenoh".parse::<Source>(), Ok(Source::Zenoh));
        assert_eq!(
            "v4l2:/dev/video0".parse::<Source>(),
            Ok(Source::V4l2("/dev/video0".into()))
        );
        assert_eq!(
            "file:a.mp4".parse::<Source>(),
            Ok(Source::File("a.mp4".into()))
        );
        assert_eq!("images:d".parse::<Source>(), Ok(Source::Images("d".into())));
        for bad in ["", "usb", "file:", "rtsp:x"] {
            assert!(bad.parse::<Source>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_video_read_at_an_unbelievable_rate_is_read_at_the_cameras() {
        let ms = |d: Duration| d.as_secs_f64() * 1000.0;
        assert!((ms(file_pace(25.0, 10.0)) - 40.0).abs() < 1e-9);
        assert!((ms(file_pace(1000.0, 10.0)) - 1.0).abs() < 1e-9);
        for bad in [
            0.0,
            -5.0,
            1e-300,
            0.1,
            1000.5,
            1e300,
            f64::NAN,
            f64::INFINITY,
        ] {
            assert!((ms(file_pace(bad, 20.0)) - 50.0).abs() < 1e-9, "{bad}");
        }
        // A camera rate out of the range too: 10 Hz.
        assert!((ms(file_pace(1e-300, 0.0)) - 100.0).abs() < 1e-9);
    }

    fn frame(seq: u64) -> Frame {
        Frame::mono8(seq as f64, seq, "test", 2, 2, vec![0; 4])
    }

    #[tokio::test]
    async fn only_frames_replaced_before_they_were_taken_are_superseded() {
        let (slot, mut taker) = super::slot();
        assert!(taker.take().is_none());
        // Seq gaps are not superseded frames: 5 and 9 were never put.
        slot.put(frame(4));
        slot.put(frame(6));
        slot.put(frame(10));
        assert_eq!(taker.superseded(), 2);
        taker.changed().await.unwrap();
        assert_eq!(taker.take().unwrap().frame.header.seq, 10);
        // Taken, then replaced: not superseded.
        slot.put(frame(11));
        assert_eq!(taker.superseded(), 2);
        taker.changed().await.unwrap();
        assert_eq!(taker.take().unwrap().frame.header.seq, 11);
        slot.put(frame(12));
        let other = slot.clone();
        other.put(frame(13));
        assert_eq!(taker.superseded(), 3);
        drop((slot, other));
        taker.changed().await.unwrap();
        assert_eq!(taker.take().unwrap().frame.header.seq, 13);
        assert!(
            taker.changed().await.is_err(),
            "closed once every slot is gone"
        );
    }
}
