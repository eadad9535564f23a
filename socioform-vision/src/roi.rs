//! Searching where the markers are expected: `aruco::detect_markers` over the whole
//! frame now and then, and in between only in small windows around each marker's
//! predicted place.
//!
//! A marker found in one frame is predicted into the next from its corners and
//! their velocity in pixels (constant velocity over the frames' stamps). Each
//! prediction's bounding box, grown by the marker's side on every side, is a
//! window; overlapping windows are merged until none overlap, so one marker image
//! lies wholly in at most one window and is never reported twice. Windows where
//! markers look smaller than [`FinderParams::upscale_below_px`] are enlarged twice
//! (bilinear) before detection: a marker of 11 pixels is decoded far more surely
//! at 22.
//!
//! The whole frame is searched:
//! - on the first frame, and when the frame's size changes;
//! - when [`FinderParams::full_scan_every_s`] of stamp time have passed since the
//!   last whole-frame search (a marker that comes into view, or a copy of a marker
//!   held up elsewhere, is found within that time);
//! - on the frame after a window lost its marker (whose window is still searched,
//!   predicted on, for [`COAST_FRAMES`] frames);
//! - when the stamps go backward or jump more than [`FinderParams::max_gap_s`]
//!   (predictions would be guesses);
//! - when nothing is tracked.
//!
//! What comes out is the same [`Raw`] list as a whole-frame search gives, in the
//! frame's pixel coordinates, so every check after it (unknown, duplicate,
//! at-border, wrong size) is unchanged.

use opencv::core::{Mat, Size};
use opencv::imgproc;
use opencv::prelude::*;

use crate::detect::{Detector, Raw};
use crate::CvError;

/// How the finder searches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FinderParams {
    /// Stamp time (s) between whole-frame searches; 0 searches every frame whole.
    /// Default 1.
    pub full_scan_every_s: f64,
    /// A stamp gap longer than this (s) searches the whole frame. Default 0.5.
    pub max_gap_s: f64,
    /// Each window reaches this many marker sides beyond the predicted marker.
    /// Default 1.
    pub margin_sides: f64,
    /// Windows whose marker's side is under this (pixels) are enlarged twice.
    /// Default 20.
    pub upscale_below_px: f64,
    /// A whole-frame search tries again, in enlarged windows, up to this many of
    /// the candidates OpenCV rejected that have about a marker's size (a small
    /// marker whose bits did not decode at its size). Default 32; 0 never.
    pub retry_rejected: usize,
}

impl Default for FinderParams {
    fn default() -> Self {
        FinderParams {
            full_scan_every_s: 1.0,
            max_gap_s: 0.5,
            margin_sides: 1.0,
            upscale_below_px: 20.0,
            retry_rejected: 32,
        }
    }
}

/// How one frame was searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scan {
    /// The whole frame.
    Full,
    /// Only this many windows.
    Windows(usize),
}

fn centre_of(corners: &[(f64, f64); 4]) -> (f64, f64) {
    let (mut u, mut v) = (0.0, 0.0);
    for c in corners {
        u += c.0 / 4.0;
        v += c.1 / 4.0;
    }
    (u, v)
}

fn side_of(corners: &[(f64, f64); 4]) -> f64 {
    let d = |a: (f64, f64), b: (f64, f64)| ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
    (0..4)
        .map(|k| d(corners[k], corners[(k + 1) % 4]))
        .sum::<f64>()
        / 4.0
}

/// A marker found in the last frame.
#[derive(Debug, Clone, Copy)]
struct Seen {
    marker: i32,
    corners: [(f64, f64); 4],
    /// The stamp of the frame the corners were found in.
    at: f64,
    /// Pixels per second of its centre (zero until seen twice).
    velocity: (f64, f64),
    /// Frames since, in which it was not found (its window is kept for
    /// [`COAST_FRAMES`] of them).
    missed: u32,
}

/// Frames a lost marker's window is still searched (predicted on by its velocity),
/// beside the whole-frame search its loss asks for: a marker blurred or shaded for
/// a frame or two is found again there.
pub const COAST_FRAMES: u32 = 3;

impl Seen {
    fn centre(&self) -> (f64, f64) {
        centre_of(&self.corners)
    }
}

/// A window of the frame: `[x0, x1) × [y0, y1)` in pixels, and the side of the
/// smallest marker predicted in it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Window {
    x0: i32,
    y0: i32,
    x1: i32,
    y1: i32,
    side: f64,
}

impl Window {
    fn overlaps(&self, o: &Window) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }

    fn union(&self, o: &Window) -> Window {
        Window {
            x0: self.x0.min(o.x0),
            y0: self.y0.min(o.y0),
            x1: self.x1.max(o.x1),
            y1: self.y1.max(o.y1),
            side: self.side.min(o.side),
        }
    }
}

/// Merges windows until no two overlap.
fn merge(mut ws: Vec<Window>) -> Vec<Window> {
    loop {
        let mut merged = false;
        'outer: for i in 0..ws.len() {
            for j in i + 1..ws.len() {
                if ws[i].overlaps(&ws[j]) {
                    let u = ws[i].union(&ws[j]);
                    ws.swap_remove(j);
                    ws[i] = u;
                    merged = true;
                    break 'outer;
                }
            }
        }
        if !merged {
            return ws;
        }
    }
}

/// Counts of what the finder did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FinderCounts {
    pub full_scans: u64,
    pub window_scans: u64,
    pub windows: u64,
    /// Markers a window did not find again.
    pub lost: u64,
    /// Markers found again in their window by the three-threshold search, at the
    /// window's scale or the other.
    pub second_tries: u64,
    /// Rejected candidates tried again, and the markers found that way.
    pub retried: u64,
    pub recovered: u64,
}

/// Finds markers, searching where they are expected.
pub struct Finder {
    full: Detector,
    window: Detector,
    /// Three thresholds instead of one, for the window of a marker the first
    /// search there lost.
    fallback: Detector,
    pub params: FinderParams,
    size: Option<(u32, u32)>,
    last_stamp: Option<f64>,
    last_full: Option<f64>,
    need_full: bool,
    seen: Vec<Seen>,
    /// The median side (pixels) of the markers of the last whole-frame search.
    expected_side: Option<f64>,
    pub counts: FinderCounts,
}

impl Finder {
    pub fn new(params: FinderParams) -> Result<Finder, CvError> {
        let mut fallback = Detector::new(true)?;
        fallback.set_threshold_windows(5, 21, 8);
        Ok(Finder {
            full: Detector::new(true)?,
            window: Detector::new(true)?,
            fallback,
            params,
            size: None,
            last_stamp: None,
            last_full: None,
            need_full: true,
            seen: Vec::new(),
            expected_side: None,
            counts: FinderCounts::default(),
        })
    }

    /// Forgets every marker: the next frame is searched whole.
    pub fn reset(&mut self) {
        self.need_full = true;
        self.seen.clear();
    }

    fn full_due(&self, stamp: f64, width: u32, height: u32) -> bool {
        let p = &self.params;
        let (Some(last), Some(full)) = (self.last_stamp, self.last_full) else {
            return true;
        };
        let dt = stamp - last;
        self.need_full
            || self.seen.is_empty()
            || self.size != Some((width, height))
            || p.full_scan_every_s <= 0.0
            || !(dt > 0.0 && dt <= p.max_gap_s)
            || stamp - full >= p.full_scan_every_s - 1e-9
    }

    /// The markers of one `width × height` mono8 frame taken at `stamp`; `keep`
    /// says which marker ids are followed between frames (the lab's own).
    pub fn find(
        &mut self,
        stamp: f64,
        pixels: &[u8],
        width: u32,
        height: u32,
        keep: impl Fn(i32) -> bool,
    ) -> Result<(Vec<Raw>, Scan), CvError> {
        if !stamp.is_finite() {
            return Err(CvError(format!("frame stamp {stamp}")));
        }
        let (raws, scan) = if self.full_due(stamp, width, height) {
            let (mut raws, rejected) = self.full.raw_and_rejected(pixels, width, height)?;
            if self.params.retry_rejected > 0 {
                let extra = self.retry(&raws, &rejected, pixels, width, height)?;
                self.counts.recovered += extra.len() as u64;
                raws.extend(extra);
            }
            self.counts.full_scans += 1;
            self.last_full = Some(stamp);
            self.need_full = false;
            (raws, Scan::Full)
        } else {
            let windows = self.windows(stamp, width, height);
            let mut raws = Vec::new();
            for w in &windows {
                raws.extend(search_in(
                    &mut self.window,
                    &self.params,
                    w,
                    pixels,
                    width,
                    false,
                )?);
            }
            self.counts.window_scans += 1;
            self.counts.windows += windows.len() as u64;
            // A marker the windows lost is looked for once more in its own window
            // with three thresholds (a dimmer or blurred frame often decodes
            // there), and if not found, once more at the other scale: a marker of
            // 15–20 pixels square to the image fails to decode in some frames
            // enlarged and not at its size, or the other way round.
            let missing: Vec<Seen> = self
                .seen
                .iter()
                .filter(|s| !raws.iter().any(|r| r.marker == s.marker))
                .copied()
                .collect();
            for s in &missing {
                let Some(win) = self.predicted_window(s, stamp, width, height) else {
                    continue;
                };
                let mut found =
                    search_in(&mut self.fallback, &self.params, &win, pixels, width, false)?;
                if !found.iter().any(|r| r.marker == s.marker) {
                    found = search_in(&mut self.fallback, &self.params, &win, pixels, width, true)?;
                }
                for r in found.into_iter().filter(|r| r.marker == s.marker) {
                    let c = centre_of(&r.corners);
                    let again = raws.iter().any(|o| {
                        let (u, v) = centre_of(&o.corners);
                        (u - c.0).hypot(v - c.1) < side_of(&r.corners) / 2.0
                    });
                    if !again {
                        self.counts.second_tries += 1;
                        raws.push(r);
                    }
                }
            }
            // Markers lost in this frame for the first time.
            let lost = self
                .seen
                .iter()
                .filter(|s| s.missed == 0 && !raws.iter().any(|r| r.marker == s.marker))
                .count();
            if lost > 0 {
                self.counts.lost += lost as u64;
                self.need_full = true;
            }
            (raws, Scan::Windows(windows.len()))
        };
        let previous = std::mem::take(&mut self.seen);
        for r in raws.iter().filter(|r| keep(r.marker)) {
            let mut s = Seen {
                marker: r.marker,
                corners: r.corners,
                at: stamp,
                velocity: (0.0, 0.0),
                missed: 0,
            };
            let mut before = previous.iter().filter(|p| p.marker == r.marker);
            if let (Some(p), None) = (before.next(), before.next()) {
                let dt = stamp - p.at;
                if dt > 0.0 && dt <= self.params.max_gap_s {
                    let (a, b) = (p.centre(), s.centre());
                    s.velocity = ((b.0 - a.0) / dt, (b.1 - a.1) / dt);
                }
            }
            self.seen.push(s);
        }
        // Markers not found in this frame keep their window for a few frames.
        let max_gap = self.params.max_gap_s;
        for mut p in previous {
            let found = raws.iter().any(|r| r.marker == p.marker);
            p.missed += 1;
            if !found && keep(p.marker) && p.missed <= COAST_FRAMES && stamp - p.at <= max_gap {
                self.seen.push(p);
            }
        }
        self.size = Some((width, height));
        self.last_stamp = Some(stamp);
        Ok((raws, scan))
    }

    /// The window around `corners` moved by `(du, dv)`: `margin_sides` of the
    /// marker's side beyond its bounding box, within the frame.
    fn window_around(
        &self,
        corners: &[(f64, f64); 4],
        (du, dv): (f64, f64),
        width: u32,
        height: u32,
    ) -> Option<Window> {
        let (w, h) = (width as i32, height as i32);
        let side = side_of(corners).max(4.0);
        let us = corners.iter().map(|c| c.0 + du);
        let vs = corners.iter().map(|c| c.1 + dv);
        let (u0, u1) = us.fold((f64::MAX, f64::MIN), |(a, b), u| (a.min(u), b.max(u)));
        let (v0, v1) = vs.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
        if !(u0.is_finite() && u1.is_finite() && v0.is_finite() && v1.is_finite()) {
            return None;
        }
        let m = side * self.params.margin_sides + 4.0;
        let win = Window {
            x0: ((u0 - m).floor().clamp(0.0, f64::from(w))) as i32,
            y0: ((v0 - m).floor().clamp(0.0, f64::from(h))) as i32,
            x1: ((u1 + m).ceil() + 1.0).clamp(0.0, f64::from(w)) as i32,
            y1: ((v1 + m).ceil() + 1.0).clamp(0.0, f64::from(h)) as i32,
            side,
        };
        (win.x1 - win.x0 >= 8 && win.y1 - win.y0 >= 8).then_some(win)
    }

    /// The window of a marker seen, its corners moved on by its velocity to `stamp`.
    fn predicted_window(&self, s: &Seen, stamp: f64, width: u32, height: u32) -> Option<Window> {
        let dt = stamp - s.at;
        let moved = (s.velocity.0 * dt, s.velocity.1 * dt);
        self.window_around(&s.corners, moved, width, height)
    }

    /// The windows of the markers seen, predicted on to `stamp`.
    fn windows(&self, stamp: f64, width: u32, height: u32) -> Vec<Window> {
        let ws = self
            .seen
            .iter()
            .filter_map(|s| self.predicted_window(s, stamp, width, height))
            .collect();
        merge(ws)
    }

    /// The rejected candidates of a whole-frame search that have about a marker's
    /// size, searched again in their windows: the markers found there that the
    /// whole-frame search did not give.
    fn retry(
        &mut self,
        found: &[Raw],
        rejected: &[[(f64, f64); 4]],
        pixels: &[u8],
        width: u32,
        height: u32,
    ) -> Result<Vec<Raw>, CvError> {
        let mut sides: Vec<f64> = found.iter().map(|r| side_of(&r.corners)).collect();
        sides.sort_by(f64::total_cmp);
        if let Some(&s) = sides.get(sides.len() / 2) {
            self.expected_side = Some(s);
        }
        // Without a marker seen yet, any candidate a small marker could be.
        let (lo, hi, mid) = match self.expected_side {
            Some(s) => (0.6 * s, 1.6 * s, s),
            None => (5.0, 40.0, 12.0),
        };
        let near_found = |c: (f64, f64), side: f64| {
            found.iter().any(|r| {
                let (u, v) = centre_of(&r.corners);
                (u - c.0).hypot(v - c.1) < side.max(side_of(&r.corners))
            })
        };
        let mut candidates: Vec<(&[(f64, f64); 4], f64)> = rejected
            .iter()
            .map(|q| (q, side_of(q)))
            .filter(|&(q, side)| side >= lo && side <= hi && !near_found(centre_of(q), side))
            .collect();
        candidates.sort_by(|a, b| (a.1 - mid).abs().total_cmp(&(b.1 - mid).abs()));
        candidates.truncate(self.params.retry_rejected);
        self.counts.retried += candidates.len() as u64;
        let windows = merge(
            candidates
                .iter()
                .filter_map(|(q, _)| self.window_around(q, (0.0, 0.0), width, height))
                .collect(),
        );
        let mut extra: Vec<Raw> = Vec::new();
        for w in &windows {
            for r in search_in(&mut self.window, &self.params, w, pixels, width, false)? {
                let c = centre_of(&r.corners);
                let side = side_of(&r.corners);
                let again = found.iter().chain(extra.iter()).any(|o| {
                    let (u, v) = centre_of(&o.corners);
                    (u - c.0).hypot(v - c.1) < side / 2.0
                });
                if !again {
                    extra.push(r);
                }
            }
        }
        Ok(extra)
    }
}

/// `detect_markers` by `detector` in one window; corners in the frame's pixels.
/// The window is enlarged twice when its marker is under
/// [`FinderParams::upscale_below_px`] and it has at most 2¹⁸ pixels; `other_scale`
/// turns that choice round, and finds nothing when the window would not be
/// enlarged for being too big or its marker at least twice that size.
fn search_in(
    detector: &mut Detector,
    params: &FinderParams,
    win: &Window,
    pixels: &[u8],
    width: u32,
    other_scale: bool,
) -> Result<Vec<Raw>, CvError> {
    let (ww, wh) = ((win.x1 - win.x0) as usize, (win.y1 - win.y0) as usize);
    let fits = ww * wh <= 1 << 18;
    let enlarge = win.side < params.upscale_below_px && fits;
    if other_scale && !enlarge && !(fits && win.side < 2.0 * params.upscale_below_px) {
        // Too big a window to enlarge, or a marker big enough at its size.
        return Ok(Vec::new());
    }
    let scale = if enlarge != other_scale { 2.0 } else { 1.0 };
    let mut crop = Vec::with_capacity(ww * wh);
    for y in win.y0 as usize..win.y1 as usize {
        let row = y * width as usize;
        crop.extend_from_slice(&pixels[row + win.x0 as usize..row + win.x1 as usize]);
    }
    let (sw, sh) = ((ww as f64 * scale) as u32, (wh as f64 * scale) as u32);
    // Candidates of about the predicted marker's perimeter only: OpenCV's
    // perimeter rates are relative to the image's larger side.
    let perimeter = 4.0 * win.side * scale;
    let larger = f64::from(sw.max(sh));
    detector.set_perimeter_rates(
        0.5 * perimeter / larger,
        (2.0 * perimeter / larger).min(4.0),
    );
    let found = if scale > 1.0 {
        let src = Mat::new_rows_cols_with_data(wh as i32, ww as i32, &crop)?;
        let mut big = Mat::default();
        imgproc::resize(
            &src,
            &mut big,
            Size::new(sw as i32, sh as i32),
            0.0,
            0.0,
            imgproc::INTER_LINEAR,
        )?;
        let bytes = big.data_bytes()?;
        detector.raw(bytes, sw, sh)?
    } else {
        detector.raw(&crop, sw, sh)?
    };
    // Pixel centres: a pixel k of the enlarged image samples (k + 0.5) / 2 − 0.5.
    let back = |c: f64, o: i32| (c + 0.5) / scale - 0.5 + f64::from(o);
    Ok(found
        .into_iter()
        .map(|r| Raw {
            marker: r.marker,
            corners: r.corners.map(|(u, v)| (back(u, win.x0), back(v, win.y0))),
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn w(x0: i32, y0: i32, x1: i32, y1: i32) -> Window {
        Window {
            x0,
            y0,
            x1,
            y1,
            side: 10.0,
        }
    }

    #[test]
    fn merged_windows_do_not_overlap_and_cover_every_window() {
        let ws = vec![
            w(0, 0, 10, 10),
            w(5, 5, 20, 20),
            w(30, 30, 40, 40),
            w(19, 0, 31, 3),
            w(100, 100, 110, 110),
        ];
        let m = merge(ws.clone());
        for (i, a) in m.iter().enumerate() {
            for b in &m[i + 1..] {
                assert!(!a.overlaps(b), "{a:?} overlaps {b:?}");
            }
        }
        for a in &ws {
            assert!(
                m.iter()
                    .any(|b| b.x0 <= a.x0 && b.y0 <= a.y0 && b.x1 >= a.x1 && b.y1 >= a.y1),
                "{a:?} not covered by {m:?}"
            );
        }
        assert_eq!(m.len(), 3, "{m:?}");
    }

    #[test]
    fn touching_windows_stay_apart() {
        let m = merge(vec![w(0, 0, 10, 10), w(10, 0, 20, 10)]);
        assert_eq!(m.len(), 2);
    }
}
