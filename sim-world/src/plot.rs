//! Plots of a run, drawn with plotters into PNG files, text in an embedded font.
//!
//! [`trajectories_png`] draws the figure a paper shows for a run (like Figure 10 of
//! Sadiyoko et al. 2015): every robot's path in its own colour, start and goal
//! markers, the obstacles with their safety margins, and the robot bodies at a few
//! instants. The axes are in metres with an equal aspect ratio (1 m on x is as long
//! as 1 m on y); the legend sits outside the plot area on the right so it never
//! hides a path. Text uses DejaVu Sans, embedded in the binary by the `dejavu`
//! crate, so no system font or fontconfig is needed.

use std::f64::consts::TAU;
use std::path::Path;
use std::sync::OnceLock;

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use socioform_core::social_force::Obstacle;

/// One robot's track for a plot.
#[derive(Debug, Clone)]
pub struct Track {
    pub id: u32,
    /// Legend text, e.g. "R1 (formation)".
    pub label: String,
    /// Samples (t, x, y, theta), in time order.
    pub samples: Vec<(f64, f64, f64, f64)>,
    /// The goal (end of its reference), marked on the plot.
    pub goal: (f64, f64),
}

/// Everything the trajectory plot shows.
#[derive(Debug, Clone)]
pub struct TrajectoryPlot {
    pub title: String,
    pub tracks: Vec<Track>,
    pub obstacles: Vec<Obstacle>,
    /// Robot body radius R (m).
    pub body_radius: f64,
    /// Obstacle safety distance R_safe (m, from the obstacle's surface), drawn as a dashed circle.
    pub obstacle_safe_distance: f64,
    /// Instants at which every robot body is drawn (s).
    pub snapshot_times: Vec<f64>,
}

// ---------------------------------------------------------------------------
// Look and layout
// ---------------------------------------------------------------------------

/// Image width (px).
const WIDTH: u32 = 1600;
/// Smallest and largest image height (px); between them the height follows the data.
const MIN_HEIGHT: u32 = 640;
const MAX_HEIGHT: u32 = 1800;
/// Padding around the data's bounding box (m).
const PAD_M: f64 = 0.5;
/// At most this many robots are named in the legend; the rest are summed up.
const LEGEND_MAX_TRACKS: usize = 12;

/// Title band at the top (px).
const TITLE_H: u32 = 64;
/// Top band without a title (px), room for the top tick label.
const NO_TITLE_H: u32 = 20;
/// Margins of the chart area around plot and axis labels (px).
const MARGIN_TOP: u32 = 6;
const MARGIN_BOTTOM: u32 = 8;
const MARGIN_LEFT: u32 = 10;
const MARGIN_RIGHT: u32 = 20;
/// Room for tick labels and axis description below and left of the plot (px).
const X_LABEL_AREA: u32 = 72;
const Y_LABEL_AREA: u32 = 88;
/// Legend panel width bounds (px) and its inner geometry.
const LEGEND_MIN_W: u32 = 230;
const LEGEND_MAX_W: u32 = 420;
const LEGEND_ROW_H: i32 = 32;
const LEGEND_PAD: i32 = 14;
const LEGEND_SAMPLE_W: i32 = 44;
const LEGEND_GAP: i32 = 12;
/// Space left and right of the legend box inside its panel (px).
const LEGEND_BOX_LEFT: i32 = 6;
const LEGEND_BOX_RIGHT: i32 = 14;
const LEGEND_BOX_INSET: i32 = LEGEND_BOX_LEFT + LEGEND_BOX_RIGHT;
/// Target distance between grid lines (px); the step is rounded to 1, 2 or 5 × 10^k m.
const TICK_TARGET_PX: f64 = 115.0;

const FONT: &str = "sans-serif";
const TITLE_SIZE: f64 = 34.0;
const AXIS_DESC_SIZE: f64 = 28.0;
const TICK_SIZE: f64 = 23.0;
const LEGEND_SIZE: f64 = 22.0;
const TIME_SIZE: f64 = 19.0;

const TEXT: RGBColor = RGBColor(30, 30, 30);
const MUTED_TEXT: RGBColor = RGBColor(100, 100, 100);
const GRID_BOLD: RGBColor = RGBColor(218, 218, 218);
const GRID_LIGHT: RGBColor = RGBColor(242, 242, 242);
const AXIS: RGBColor = RGBColor(90, 90, 90);
const OBSTACLE_FILL: RGBColor = RGBColor(185, 185, 185);
const OBSTACLE_EDGE: RGBColor = RGBColor(55, 55, 55);
const SAFETY: RGBColor = RGBColor(105, 105, 105);
const WALL: RGBColor = RGBColor(45, 45, 45);

/// Path line width (px).
const PATH_W: u32 = 2;
/// Wall line width (px).
const WALL_W: u32 = 5;
/// Dash length and gap of the safety outlines (px).
const DASH: f64 = 9.0;
const DASH_GAP: f64 = 6.0;
/// Start marker radius and goal cross half-size (px).
const START_R: i32 = 7;
const GOAL_R: i32 = 8;
/// Fill opacity of the robot bodies.
const BODY_ALPHA: f64 = 0.28;

/// matplotlib's tab10 without its grey (grey is the obstacles' colour).
const PALETTE: [RGBColor; 9] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The colour of the `i`-th track: the palette first, then hues spread by the golden angle.
fn track_color(i: usize) -> RGBColor {
    if let Some(c) = PALETTE.get(i) {
        return *c;
    }
    let k = (i - PALETTE.len()) as f64;
    let hue = (0.07 + k * 0.618_033_988_75).fract();
    let light = if (i / 3) % 2 == 0 { 0.42 } else { 0.52 };
    hsl_to_rgb(hue, 0.65, light)
}

fn hsl_to_rgb(h: f64, s: f64, l: f64) -> RGBColor {
    let c = (1.0 - (2.0 * l - 1.0).abs()) * s;
    let hp = h * 6.0;
    let x = c * (1.0 - (hp % 2.0 - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = l - c / 2.0;
    let to = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    RGBColor(to(r), to(g), to(b))
}

/// A darker shade of `c`, for the heading ticks drawn over a path of colour `c`.
fn darken(c: RGBColor) -> RGBColor {
    let f = |v: u8| (v as f64 * 0.5).round() as u8;
    RGBColor(f(c.0), f(c.1), f(c.2))
}

/// Registers the embedded DejaVu Sans as "sans-serif" (once per process).
pub(crate) fn ensure_fonts() -> Result<()> {
    static FONTS: OnceLock<Result<(), String>> = OnceLock::new();
    FONTS
        .get_or_init(|| {
            plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
                .map_err(|_| "DejaVu Sans (regular) is not a valid font".to_string())?;
            plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold())
                .map_err(|_| "DejaVu Sans (bold) is not a valid font".to_string())?;
            plotters::style::register_font(FONT, FontStyle::Oblique, dejavu::sans::oblique())
                .map_err(|_| "DejaVu Sans (oblique) is not a valid font".to_string())?;
            Ok(())
        })
        .clone()
        .map_err(anyhow::Error::msg)
        .context("registering the embedded font for the plots")
}

fn font(size: f64) -> FontDesc<'static> {
    FontDesc::new(FontFamily::Name(FONT), size, FontStyle::Normal)
}

/// Width of `text` in `font` (px).
fn text_width(font: &FontDesc<'_>, text: &str) -> Result<u32> {
    font.box_size(text)
        .map(|(w, _)| w)
        .map_err(|e| anyhow::anyhow!("{e:?}"))
        .with_context(|| format!("measuring the text {text:?}"))
}

/// `text`, shortened with "…" until it is at most `max_w` px wide.
fn fit_text(font: &FontDesc<'_>, text: &str, max_w: u32) -> Result<String> {
    if text_width(font, text)? <= max_w {
        return Ok(text.to_string());
    }
    let chars: Vec<char> = text.chars().collect();
    let mut n = chars.len();
    while n > 0 {
        n -= 1;
        let s: String = chars[..n].iter().collect::<String>() + "…";
        if text_width(font, &s)? <= max_w {
            return Ok(s);
        }
    }
    Ok("…".to_string())
}

// ---------------------------------------------------------------------------
// Geometry
// ---------------------------------------------------------------------------

type P = (f64, f64);

fn finite(p: P) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

/// An axis-aligned box that grows with the points it sees.
#[derive(Debug, Clone, Copy)]
struct Bounds {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Bounds {
    fn empty() -> Self {
        Self {
            x0: f64::INFINITY,
            x1: f64::NEG_INFINITY,
            y0: f64::INFINITY,
            y1: f64::NEG_INFINITY,
        }
    }
    fn is_empty(&self) -> bool {
        !(self.x0 <= self.x1 && self.y0 <= self.y1)
    }
    /// Adds the disc of radius `r` around `p` (non-finite input is ignored).
    fn add(&mut self, p: P, r: f64) {
        if !finite(p) {
            return;
        }
        let r = if r.is_finite() { r.max(0.0) } else { 0.0 };
        self.x0 = self.x0.min(p.0 - r);
        self.x1 = self.x1.max(p.0 + r);
        self.y0 = self.y0.min(p.1 - r);
        self.y1 = self.y1.max(p.1 + r);
    }
}

/// A non-negative length, 0 when not finite.
fn length(v: f64) -> f64 {
    if v.is_finite() {
        v.max(0.0)
    } else {
        0.0
    }
}

/// Points of a circle, closed (first point repeated at the end).
fn circle_points(c: P, r: f64, n: usize) -> Vec<P> {
    (0..=n)
        .map(|i| {
            let a = TAU * i as f64 / n as f64;
            (c.0 + r * a.cos(), c.1 + r * a.sin())
        })
        .collect()
}

/// Outline of the set of points within `d` of the segment a–b (a "stadium"), closed.
fn stadium_points(a: P, b: P, d: f64, n_cap: usize) -> Vec<P> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = dx.hypot(dy);
    let base = if len > 1e-12 { dy.atan2(dx) } else { 0.0 };
    let mut pts = Vec::with_capacity(2 * n_cap + 3);
    // Cap around b from +normal to -normal through the direction a→b, then around a.
    for (c, start) in [(b, base + TAU / 4.0), (a, base - TAU / 4.0)] {
        for i in 0..=n_cap {
            let ang = start - TAU / 2.0 * i as f64 / n_cap as f64;
            pts.push((c.0 + d * ang.cos(), c.1 + d * ang.sin()));
        }
    }
    pts.push(pts[0]);
    pts
}

/// The finite runs of a track's positions (a NaN sample breaks the path).
fn finite_runs(samples: &[(f64, f64, f64, f64)]) -> Vec<Vec<P>> {
    let mut runs = Vec::new();
    let mut cur: Vec<P> = Vec::new();
    for &(_, x, y, _) in samples {
        if finite((x, y)) {
            cur.push((x, y));
        } else if !cur.is_empty() {
            runs.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        runs.push(cur);
    }
    runs
}

/// The sample nearest to time `t` (finite time and position), if `t` lies within the
/// track's time span (widened by one mean sample interval).
fn sample_near(samples: &[(f64, f64, f64, f64)], t: f64) -> Option<(f64, f64, f64, f64)> {
    let valid = samples
        .iter()
        .filter(|s| s.0.is_finite() && finite((s.1, s.2)));
    let mut best: Option<(f64, (f64, f64, f64, f64))> = None;
    let (mut t_min, mut t_max, mut n) = (f64::INFINITY, f64::NEG_INFINITY, 0usize);
    for s in valid {
        t_min = t_min.min(s.0);
        t_max = t_max.max(s.0);
        n += 1;
        let d = (s.0 - t).abs();
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, *s));
        }
    }
    let (_, s) = best?;
    let slack = if n > 1 {
        (t_max - t_min) / (n - 1) as f64
    } else {
        1e-9
    };
    (t >= t_min - slack && t <= t_max + slack).then_some(s)
}

/// The smallest step of 1, 2 or 5 × 10^k that is at least `raw`.
fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let mag = 10f64.powf(raw.log10().floor());
    for m in [1.0, 2.0, 5.0, 10.0] {
        if m * mag >= raw * (1.0 - 1e-9) {
            return m * mag;
        }
    }
    10.0 * mag
}

/// Number of multiples of `step` in [lo, hi].
fn ticks_in(lo: f64, hi: f64, step: f64) -> usize {
    let n = (hi / step + 1e-9).floor() - (lo / step - 1e-9).ceil() + 1.0;
    if n.is_finite() && n >= 1.0 {
        (n as usize).min(1000)
    } else {
        1
    }
}

/// Decimals needed to print multiples of `step`.
fn decimals(step: f64) -> usize {
    if step >= 1.0 || !step.is_finite() || step <= 0.0 {
        0
    } else {
        ((-step.log10()).ceil().max(0.0) as usize).min(9)
    }
}

/// A tick label with `dec` decimals and a typographic minus ("−1", never "-0").
fn format_tick(v: f64, dec: usize) -> String {
    let s = format!("{v:.dec$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        Some(rest) => format!("\u{2212}{rest}"),
        None => s,
    }
}

fn format_time(t: f64) -> String {
    if (t - t.round()).abs() < 1e-6 {
        format!("t={}s", t.round())
    } else if (t * 10.0 - (t * 10.0).round()).abs() < 1e-6 {
        format!("t={t:.1}s")
    } else {
        format!("t={t:.2}s")
    }
}

/// Image size and data ranges, with equal aspect.
#[derive(Debug, Clone, Copy)]
struct Layout {
    height: u32,
    legend_w: u32,
    x: (f64, f64),
    y: (f64, f64),
    plot_w: u32,
    /// Plot area height (px); the tests check the aspect with it.
    #[cfg_attr(not(test), allow(dead_code))]
    plot_h: u32,
    step: f64,
}

fn layout(b: Bounds, title_h: u32, legend_w: u32, legend_h: u32) -> Layout {
    let (mut x0, mut x1, mut y0, mut y1) = if b.is_empty() {
        (-1.0, 1.0, -1.0, 1.0)
    } else {
        (b.x0 - PAD_M, b.x1 + PAD_M, b.y0 - PAD_M, b.y1 + PAD_M)
    };
    if !((x1 - x0).is_finite() && (y1 - y0).is_finite() && x1 > x0 && y1 > y0) {
        (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
    }
    let plot_w = WIDTH - legend_w - MARGIN_LEFT - MARGIN_RIGHT - Y_LABEL_AREA;
    let fixed_v = title_h + MARGIN_TOP + MARGIN_BOTTOM + X_LABEL_AREA;
    let min_h = MIN_HEIGHT.max(title_h + MARGIN_TOP + legend_h + 20);
    let ideal_h = fixed_v as f64 + plot_w as f64 * (y1 - y0) / (x1 - x0);
    let height = if ideal_h.is_finite() {
        (ideal_h.round() as u32).clamp(min_h, MAX_HEIGHT.max(min_h))
    } else {
        min_h
    };
    let plot_h = height - fixed_v;
    // Widen the range that has room to spare so that both axes show the same m/px.
    let mpp = ((x1 - x0) / plot_w as f64).max((y1 - y0) / plot_h as f64);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (hw, hh) = (mpp * plot_w as f64 / 2.0, mpp * plot_h as f64 / 2.0);
    Layout {
        height,
        legend_w,
        x: (cx - hw, cx + hw),
        y: (cy - hh, cy + hh),
        plot_w,
        plot_h,
        step: nice_step(TICK_TARGET_PX * mpp),
    }
}

// ---------------------------------------------------------------------------
// Legend
// ---------------------------------------------------------------------------

enum LegendEntry {
    Track { color: RGBColor, label: String },
    More(usize),
    Start,
    Goal,
    Obstacle,
    Wall,
    Safety,
    Body,
}

impl LegendEntry {
    fn text(&self) -> String {
        match self {
            LegendEntry::Track { label, .. } => label.clone(),
            LegendEntry::More(n) => format!("… {n} more"),
            LegendEntry::Start => "start".into(),
            LegendEntry::Goal => "goal".into(),
            LegendEntry::Obstacle => "obstacle".into(),
            LegendEntry::Wall => "wall".into(),
            LegendEntry::Safety => "safety margin".into(),
            LegendEntry::Body => "robot at time t".into(),
        }
    }
}

/// Legend entries: the robots (at most [`LEGEND_MAX_TRACKS`]) and a key of the symbols.
fn legend_entries(plot: &TrajectoryPlot, drawn_bodies: bool) -> (Vec<LegendEntry>, usize) {
    let mut entries = Vec::new();
    for (i, t) in plot.tracks.iter().enumerate().take(LEGEND_MAX_TRACKS) {
        let label = if t.label.trim().is_empty() {
            format!("R{}", t.id)
        } else {
            t.label.clone()
        };
        entries.push(LegendEntry::Track {
            color: track_color(i),
            label,
        });
    }
    if plot.tracks.len() > LEGEND_MAX_TRACKS {
        entries.push(LegendEntry::More(plot.tracks.len() - LEGEND_MAX_TRACKS));
    }
    let n_robot_rows = entries.len();
    if !plot.tracks.is_empty() {
        entries.push(LegendEntry::Start);
        entries.push(LegendEntry::Goal);
    }
    let circles = plot
        .obstacles
        .iter()
        .any(|o| matches!(o, Obstacle::Circle { .. }));
    let walls = plot
        .obstacles
        .iter()
        .any(|o| matches!(o, Obstacle::Wall { .. }));
    if circles {
        entries.push(LegendEntry::Obstacle);
    }
    if walls {
        entries.push(LegendEntry::Wall);
    }
    if !plot.obstacles.is_empty() && length(plot.obstacle_safe_distance) > 0.0 {
        entries.push(LegendEntry::Safety);
    }
    if drawn_bodies {
        entries.push(LegendEntry::Body);
    }
    (entries, n_robot_rows)
}

/// A closed circle of radius `r` px around `c`, in pixels.
fn px_ring(c: (i32, i32), r: f64) -> Vec<(i32, i32)> {
    circle_points((c.0 as f64, c.1 as f64), r, 48)
        .into_iter()
        .map(|(x, y)| (x.round() as i32, y.round() as i32))
        .collect()
}

fn legend_height(n_entries: usize, has_separator: bool) -> u32 {
    if n_entries == 0 {
        return 0;
    }
    let sep = if has_separator { LEGEND_ROW_H / 2 } else { 0 };
    (2 * LEGEND_PAD + n_entries as i32 * LEGEND_ROW_H + sep) as u32
}

fn draw_legend(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    entries: &[LegendEntry],
    n_robot_rows: usize,
    top: i32,
) -> Result<()> {
    if entries.is_empty() {
        return Ok(());
    }
    let has_sep = n_robot_rows > 0 && n_robot_rows < entries.len();
    let (w, _) = area.dim_in_pixel();
    let box_x0 = LEGEND_BOX_LEFT;
    let box_x1 = w as i32 - LEGEND_BOX_RIGHT;
    let box_y1 = top + legend_height(entries.len(), has_sep) as i32;
    area.draw(&Rectangle::new(
        [(box_x0, top), (box_x1, box_y1)],
        WHITE.filled(),
    ))?;
    area.draw(&Rectangle::new(
        [(box_x0, top), (box_x1, box_y1)],
        RGBColor(170, 170, 170).stroke_width(1),
    ))?;
    let label_font = font(LEGEND_SIZE);
    let max_text_w =
        (box_x1 - box_x0 - 2 * LEGEND_PAD - LEGEND_SAMPLE_W - LEGEND_GAP).max(10) as u32;
    let sx0 = box_x0 + LEGEND_PAD;
    let sx1 = sx0 + LEGEND_SAMPLE_W;
    let scx = (sx0 + sx1) / 2;
    let mut y = top + LEGEND_PAD + LEGEND_ROW_H / 2;
    for (i, e) in entries.iter().enumerate() {
        if i == n_robot_rows && has_sep {
            let ly = y - LEGEND_ROW_H / 2 + LEGEND_ROW_H / 4;
            area.draw(&PathElement::new(
                vec![(sx0, ly), (box_x1 - LEGEND_PAD, ly)],
                RGBColor(210, 210, 210).stroke_width(1),
            ))?;
            y += LEGEND_ROW_H / 2;
        }
        let mut text_color = TEXT;
        match e {
            LegendEntry::Track { color, .. } => {
                area.draw(&PathElement::new(
                    vec![(sx0, y), (sx1, y)],
                    color.stroke_width(PATH_W + 1),
                ))?;
            }
            LegendEntry::More(_) => text_color = MUTED_TEXT,
            LegendEntry::Start => {
                let ring = px_ring((scx, y), START_R as f64);
                area.draw(&Polygon::new(ring.clone(), MUTED_TEXT.filled()))?;
                area.draw(&PathElement::new(ring, BLACK.stroke_width(1)))?;
            }
            LegendEntry::Goal => {
                area.draw(&Cross::new((scx, y), GOAL_R, MUTED_TEXT.stroke_width(3)))?;
            }
            LegendEntry::Obstacle => {
                let ring = px_ring((scx, y), 10.0);
                area.draw(&Polygon::new(ring.clone(), OBSTACLE_FILL.filled()))?;
                area.draw(&PathElement::new(ring, OBSTACLE_EDGE.stroke_width(2)))?;
            }
            LegendEntry::Wall => {
                area.draw(&PathElement::new(
                    vec![(sx0 + 4, y), (sx1 - 4, y)],
                    WALL.stroke_width(WALL_W),
                ))?;
            }
            LegendEntry::Safety => {
                area.draw(&DashedPathElement::new(
                    px_ring((scx, y), 13.0),
                    5.0,
                    4.0,
                    SAFETY.stroke_width(2),
                ))?;
            }
            LegendEntry::Body => {
                let ring = px_ring((scx, y), 12.0);
                area.draw(&Polygon::new(
                    ring.clone(),
                    MUTED_TEXT.mix(BODY_ALPHA).filled(),
                ))?;
                area.draw(&PathElement::new(ring, MUTED_TEXT.stroke_width(1)))?;
                area.draw(&PathElement::new(
                    vec![(scx, y), (scx + 12, y)],
                    darken(MUTED_TEXT).stroke_width(2),
                ))?;
            }
        }
        let text = fit_text(&label_font, &e.text(), max_text_w)?;
        let cap = cap_height(LEGEND_SIZE);
        draw_text_at(
            area,
            &text,
            &label_font,
            &text_color,
            ((sx1 + LEGEND_GAP) as f64, y as f64 - cap / 2.0),
            None,
        )?;
        y += LEGEND_ROW_H;
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// Text placement
// ---------------------------------------------------------------------------

/// Height of a capital letter (and of digits) in the embedded font drawn at `size`.
///
/// plotters' ab_glyph backend scales a font so that ascent − descent = `size`; DejaVu
/// Sans has ascent 0.928 em, descent 0.236 em and cap height 0.729 em.
fn cap_height(size: f64) -> f64 {
    size * 0.729 / 1.164
}

/// Draws `text` with the top-left corner of its cap-height box at `top_left` (px in
/// `area`), optionally on a white box `pad` px larger.
///
/// plotters' ab_glyph backend puts the baseline half a font size below the anchor of
/// [`VPos::Top`] text, so the anchor is placed from the baseline we want.
fn draw_text_at<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    font: &FontDesc<'_>,
    color: &RGBColor,
    top_left: (f64, f64),
    pad: Option<i32>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let size = font.get_size();
    let cap = cap_height(size);
    let (x, y) = top_left;
    if let Some(pad) = pad {
        let w = text_width(font, text)? as f64;
        area.draw(&Rectangle::new(
            [
                (x.round() as i32 - pad, y.round() as i32 - pad),
                ((x + w).round() as i32 + pad, (y + cap).round() as i32 + pad),
            ],
            WHITE.mix(0.85).filled(),
        ))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let baseline = y + cap;
    area.draw(&Text::new(
        text.to_string(),
        (x.round() as i32, (baseline - size / 2.0).round() as i32),
        font.color(color).pos(Pos::new(HPos::Left, VPos::Top)),
    ))
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// What is already drawn in the plot area, in pixels, to place labels where they
/// cover the least.
struct Clutter {
    /// Plot area (x0, y0, x1, y1).
    area: [f64; 4],
    /// Points along lines, with a weight.
    points: Vec<(f64, f64, f64)>,
    /// Discs (centre, radius) that a label must not cover.
    discs: Vec<(f64, f64, f64)>,
    /// Labels already placed.
    rects: Vec<[f64; 4]>,
}

impl Clutter {
    fn new((xr, yr): (std::ops::Range<i32>, std::ops::Range<i32>)) -> Self {
        Self {
            area: [
                xr.start as f64,
                yr.start as f64,
                xr.end as f64,
                yr.end as f64,
            ],
            points: Vec::new(),
            discs: Vec::new(),
            rects: Vec::new(),
        }
    }

    fn add_polyline(&mut self, pts: impl IntoIterator<Item = (f64, f64)>, weight: f64) {
        let mut last: Option<(f64, f64)> = None;
        for p in pts {
            if !finite(p) {
                last = None;
                continue;
            }
            match last {
                None => self.points.push((p.0, p.1, weight)),
                Some(q) => {
                    let d = (p.0 - q.0).hypot(p.1 - q.1);
                    if d < 2.0 {
                        continue;
                    }
                    let n = (d / 3.0).ceil().min(10_000.0) as usize;
                    for k in 1..=n {
                        let s = k as f64 / n as f64;
                        self.points
                            .push((q.0 + (p.0 - q.0) * s, q.1 + (p.1 - q.1) * s, weight));
                    }
                }
            }
            last = Some(p);
        }
    }

    fn add_disc(&mut self, c: (f64, f64), r: f64) {
        if finite(c) && r.is_finite() {
            self.discs.push((c.0, c.1, r.max(0.0)));
        }
    }

    fn add_rect(&mut self, r: [f64; 4]) {
        self.rects.push(r);
    }

    fn cost(&self, r: [f64; 4]) -> f64 {
        let m = 3.0;
        let [x0, y0, x1, y1] = [r[0] - m, r[1] - m, r[2] + m, r[3] + m];
        let mut cost = 0.0;
        let a = self.area;
        if r[0] < a[0] || r[1] < a[1] || r[2] > a[2] || r[3] > a[3] {
            cost += 1e6;
        }
        for &(x, y, w) in &self.points {
            if x >= x0 && x <= x1 && y >= y0 && y <= y1 {
                cost += w;
            }
        }
        for &(cx, cy, rad) in &self.discs {
            let dx = (x0 - cx).max(0.0).max(cx - x1);
            let dy = (y0 - cy).max(0.0).max(cy - y1);
            if dx.hypot(dy) < rad {
                cost += 40.0;
            }
        }
        for q in &self.rects {
            if q[0] < x1 && x0 < q[2] && q[1] < y1 && y0 < q[3] {
                cost += 1e4;
            }
        }
        cost
    }

    /// The cap-height box (x0, y0, x1, y1) of a label of size `(w, h)` placed around
    /// the point `c` at distance `gap`, on the side that covers the least.
    fn best_label_rect(&self, c: (f64, f64), gap: f64, (w, h): (f64, f64)) -> [f64; 4] {
        let d = gap * std::f64::consts::FRAC_1_SQRT_2;
        // Upper right first: it wins ties.
        let candidates = [
            (c.0 + d, c.1 - d - h),
            (c.0 + gap, c.1 - h / 2.0),
            (c.0 + d, c.1 + d),
            (c.0 - w / 2.0, c.1 - gap - h),
            (c.0 - w / 2.0, c.1 + gap),
            (c.0 - d - w, c.1 - d - h),
            (c.0 - gap - w, c.1 - h / 2.0),
            (c.0 - d - w, c.1 + d),
        ];
        let mut best = [0.0; 4];
        let mut best_cost = f64::INFINITY;
        for (x, y) in candidates {
            let r = [x, y, x + w, y + h];
            let cost = self.cost(r);
            if cost < best_cost {
                best_cost = cost;
                best = r;
            }
        }
        // Keep it inside the plot area if no side fits.
        let a = self.area;
        let sx = (a[0] - best[0]).max(0.0) + (a[2] - best[2]).min(0.0);
        let sy = (a[1] - best[1]).max(0.0) + (a[3] - best[3]).min(0.0);
        [best[0] + sx, best[1] + sy, best[2] + sx, best[3] + sy]
    }
}

// ---------------------------------------------------------------------------
// The plot
// ---------------------------------------------------------------------------

/// A robot body to draw at a snapshot.
struct Body {
    track: usize,
    t: f64,
    x: f64,
    y: f64,
    theta: f64,
}

/// Writes the trajectory plot (like the paper's Figure 10) to `path`.
///
/// The image is [`WIDTH`] px wide and as high as the data's aspect ratio asks
/// (clamped to [`MIN_HEIGHT`]..[`MAX_HEIGHT`], the range on one axis widened to keep
/// the aspect equal). Non-finite samples, goals or obstacles are skipped; an empty
/// plot draws just the axes.
pub fn trajectories_png(plot: &TrajectoryPlot, path: &Path) -> Result<()> {
    let is_png = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    anyhow::ensure!(
        is_png,
        "the trajectory plot is a PNG, but {} does not end in .png",
        path.display()
    );
    ensure_fonts()?;
    png_atomic(path, |partial| draw_trajectories(plot, partial))
        .with_context(|| format!("drawing the trajectory plot {}", path.display()))
}

/// Draws a PNG with `draw` into a hidden file beside `path` (its name ending in
/// `.png` too, as the bitmap backend picks the format by it), then renames it to
/// `path`: a run stopped while it draws, however it stops, leaves either the
/// whole new picture or none, never half of one.
pub fn png_atomic(path: &Path, draw: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let partial =
        partial_path(path).with_context(|| format!("{} has no file name", path.display()))?;
    let drawn = draw(&partial);
    if drawn.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    drawn?;
    crate::run::replace_durably(&partial, path)
}

/// The hidden file [`png_atomic`] draws `path` into; `None` for a path without a
/// file name.
pub fn partial_path(path: &Path) -> Option<std::path::PathBuf> {
    let name = path.file_name()?.to_str()?;
    Some(path.with_file_name(format!(".{name}.partial.png")))
}

fn draw_trajectories(plot: &TrajectoryPlot, path: &Path) -> Result<()> {
    let body_r = length(plot.body_radius);
    let safe = length(plot.obstacle_safe_distance);

    // Snapshot bodies: the sample nearest each requested instant.
    let mut snapshot_times: Vec<f64> = plot
        .snapshot_times
        .iter()
        .copied()
        .filter(|t| t.is_finite())
        .collect();
    snapshot_times.sort_by(f64::total_cmp);
    snapshot_times.dedup();
    let mut bodies: Vec<Body> = Vec::new();
    for &ts in &snapshot_times {
        for (i, tr) in plot.tracks.iter().enumerate() {
            if let Some((_, x, y, theta)) = sample_near(&tr.samples, ts) {
                bodies.push(Body {
                    track: i,
                    t: ts,
                    x,
                    y,
                    theta,
                });
            }
        }
    }

    // Bounding box of everything drawn.
    let mut bounds = Bounds::empty();
    for tr in &plot.tracks {
        for &(_, x, y, _) in &tr.samples {
            bounds.add((x, y), 0.0);
        }
        bounds.add(tr.goal, 0.0);
    }
    for b in &bodies {
        bounds.add((b.x, b.y), body_r);
    }
    for o in &plot.obstacles {
        match *o {
            Obstacle::Circle { center, radius } => {
                bounds.add((center.x, center.y), length(radius) + safe)
            }
            Obstacle::Wall { a, b } => {
                bounds.add((a.x, a.y), safe);
                bounds.add((b.x, b.y), safe);
            }
        }
    }

    // Legend and image size.
    let (entries, n_robot_rows) = legend_entries(plot, !bodies.is_empty());
    let has_sep = n_robot_rows > 0 && n_robot_rows < entries.len();
    let label_font = font(LEGEND_SIZE);
    let mut widest = 0;
    for e in &entries {
        widest = widest.max(text_width(&label_font, &e.text())?);
    }
    let legend_w = if entries.is_empty() {
        0
    } else {
        (widest + (2 * LEGEND_PAD + LEGEND_SAMPLE_W + LEGEND_GAP + LEGEND_BOX_INSET + 12) as u32)
            .clamp(LEGEND_MIN_W, LEGEND_MAX_W)
    };
    let title_h = if plot.title.trim().is_empty() {
        NO_TITLE_H
    } else {
        TITLE_H
    };
    let lay = layout(
        bounds,
        title_h,
        legend_w,
        legend_height(entries.len(), has_sep),
    );

    let root = BitMapBackend::new(path, (WIDTH, lay.height)).into_drawing_area();
    root.fill(&WHITE)?;

    // Title, centred over the plot area.
    let (title_area, body_area) = root.split_vertically(title_h);
    let title_font = FontDesc::new(FontFamily::Name(FONT), TITLE_SIZE, FontStyle::Bold);
    let plot_cx = (MARGIN_LEFT + Y_LABEL_AREA + lay.plot_w / 2) as i32;
    let title_max_w = WIDTH - 40;
    let title = fit_text(&title_font, plot.title.trim(), title_max_w)?;
    let title_w = text_width(&title_font, &title)? as f64;
    let title_x = (plot_cx as f64 - title_w / 2.0)
        .min(WIDTH as f64 - title_w - 20.0)
        .max(20.0);
    let title_y = (title_h as f64 - cap_height(TITLE_SIZE)) / 2.0 + 3.0;
    draw_text_at(
        &title_area,
        &title,
        &title_font,
        &TEXT,
        (title_x, title_y),
        None,
    )?;

    let (chart_area, legend_area) = body_area.split_horizontally(WIDTH - lay.legend_w);

    let dec = decimals(lay.step);
    let n_x = ticks_in(lay.x.0, lay.x.1, lay.step);
    let n_y = ticks_in(lay.y.0, lay.y.1, lay.step);
    let mut chart = ChartBuilder::on(&chart_area)
        .margin_top(MARGIN_TOP)
        .margin_bottom(MARGIN_BOTTOM)
        .margin_left(MARGIN_LEFT)
        .margin_right(MARGIN_RIGHT)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(lay.x.0..lay.x.1, lay.y.0..lay.y.1)?;
    let tick_fmt = |v: &f64| format_tick(*v, dec);
    // The y tick labels are drawn below, centred on their grid lines (plotters' own
    // sit a few pixels high with the ab_glyph backend).
    let no_label = |_: &f64| String::new();
    chart
        .configure_mesh()
        .x_labels(n_x)
        .y_labels(n_y)
        .max_light_lines(if lay.step >= 1.0 { 4 } else { 1 })
        .bold_line_style(GRID_BOLD.stroke_width(1))
        .light_line_style(GRID_LIGHT.stroke_width(1))
        .axis_style(AXIS.stroke_width(1))
        .x_label_formatter(&tick_fmt)
        .y_label_formatter(&no_label)
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style(font(TICK_SIZE).color(&TEXT))
        .axis_desc_style(font(AXIS_DESC_SIZE).color(&TEXT))
        .draw()?;
    let tick_font = font(TICK_SIZE);
    let tick_cap = cap_height(TICK_SIZE);
    let k0 = (lay.y.0 / lay.step - 1e-9).ceil() as i64;
    let k1 = (lay.y.1 / lay.step + 1e-9).floor() as i64;
    for k in k0..=k1.min(k0 + 1000) {
        let v = k as f64 * lay.step;
        let text = format_tick(v, dec);
        let (px, py) = chart.backend_coord(&(lay.x.0, v));
        let w = text_width(&tick_font, &text)? as f64;
        draw_text_at(
            &root,
            &text,
            &tick_font,
            &TEXT,
            (px as f64 - 10.0 - w, py as f64 - tick_cap / 2.0),
            None,
        )?;
    }

    // Obstacles: safety outlines first, bodies on top.
    for o in &plot.obstacles {
        match *o {
            Obstacle::Circle { center, radius } => {
                let c = (center.x, center.y);
                if !finite(c) || !radius.is_finite() {
                    continue;
                }
                if safe > 0.0 {
                    chart.draw_series(std::iter::once(DashedPathElement::new(
                        circle_points(c, radius.max(0.0) + safe, 144),
                        DASH,
                        DASH_GAP,
                        SAFETY.stroke_width(2),
                    )))?;
                }
            }
            Obstacle::Wall { a, b } => {
                let (a, b) = ((a.x, a.y), (b.x, b.y));
                if !finite(a) || !finite(b) {
                    continue;
                }
                if safe > 0.0 {
                    chart.draw_series(std::iter::once(DashedPathElement::new(
                        stadium_points(a, b, safe, 48),
                        DASH,
                        DASH_GAP,
                        SAFETY.stroke_width(2),
                    )))?;
                }
            }
        }
    }
    for o in &plot.obstacles {
        match *o {
            Obstacle::Circle { center, radius } => {
                let c = (center.x, center.y);
                if !finite(c) || !radius.is_finite() {
                    continue;
                }
                let r = radius.max(0.0);
                let pts = circle_points(c, r, 96);
                chart.draw_series(std::iter::once(Polygon::new(
                    pts.clone(),
                    OBSTACLE_FILL.filled(),
                )))?;
                chart.draw_series(std::iter::once(PathElement::new(
                    pts,
                    OBSTACLE_EDGE.stroke_width(2),
                )))?;
            }
            Obstacle::Wall { a, b } => {
                let (a, b) = ((a.x, a.y), (b.x, b.y));
                if !finite(a) || !finite(b) {
                    continue;
                }
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![a, b],
                    WALL.stroke_width(WALL_W),
                )))?;
            }
        }
    }

    // Paths.
    for (i, tr) in plot.tracks.iter().enumerate() {
        let color = track_color(i);
        for run in finite_runs(&tr.samples) {
            if run.len() >= 2 {
                chart.draw_series(LineSeries::new(run, color.stroke_width(PATH_W)))?;
            }
        }
    }

    // Robot bodies at the snapshot instants, each with a heading tick.
    let px_per_m = lay.plot_w as f64 / (lay.x.1 - lay.x.0);
    let body_px = body_r * px_per_m;
    for b in &bodies {
        let color = track_color(b.track);
        let c = (b.x, b.y);
        if body_px >= 3.0 {
            let pts = circle_points(c, body_r, 48);
            chart.draw_series(std::iter::once(Polygon::new(
                pts.clone(),
                color.mix(BODY_ALPHA).filled(),
            )))?;
            chart.draw_series(std::iter::once(PathElement::new(
                pts,
                color.stroke_width(1),
            )))?;
        } else {
            chart.draw_series(std::iter::once(Circle::new(c, 3, color.mix(0.6).filled())))?;
        }
        if b.theta.is_finite() {
            let tick = body_r.max(6.0 / px_per_m);
            let tip = (c.0 + tick * b.theta.cos(), c.1 + tick * b.theta.sin());
            chart.draw_series(std::iter::once(PathElement::new(
                vec![c, tip],
                darken(color).stroke_width(2),
            )))?;
        }
    }

    // Starts and goals.
    for (i, tr) in plot.tracks.iter().enumerate() {
        let color = track_color(i);
        if let Some(&(_, x, y, _)) = tr.samples.iter().find(|s| finite((s.1, s.2))) {
            chart.draw_series(std::iter::once(Circle::new(
                (x, y),
                START_R,
                color.filled(),
            )))?;
            chart.draw_series(std::iter::once(Circle::new(
                (x, y),
                START_R,
                BLACK.stroke_width(1),
            )))?;
        }
        if finite(tr.goal) {
            chart.draw_series(std::iter::once(Cross::new(
                tr.goal,
                GOAL_R,
                color.stroke_width(3),
            )))?;
        }
    }

    // Time labels next to the first robot's body at each instant, on the side where
    // they cover the least.
    let time_font = font(TIME_SIZE);
    let mut clutter = Clutter::new(chart.plotting_area().get_pixel_range());
    let to_px = |p: P| {
        let (x, y) = chart.backend_coord(&p);
        (x as f64, y as f64)
    };
    for tr in &plot.tracks {
        for run in finite_runs(&tr.samples) {
            clutter.add_polyline(run.iter().map(|&p| to_px(p)), 1.0);
        }
        if let Some(&(_, x, y, _)) = tr.samples.iter().find(|s| finite((s.1, s.2))) {
            clutter.add_disc(to_px((x, y)), START_R as f64);
        }
        if finite(tr.goal) {
            clutter.add_disc(to_px(tr.goal), GOAL_R as f64);
        }
    }
    for b in &bodies {
        clutter.add_disc(to_px((b.x, b.y)), body_px.max(3.0));
    }
    for o in &plot.obstacles {
        match *o {
            Obstacle::Circle { center, radius } => {
                let c = (center.x, center.y);
                if finite(c) && radius.is_finite() {
                    clutter.add_disc(to_px(c), radius.max(0.0) * px_per_m);
                    if safe > 0.0 {
                        let ring = circle_points(c, radius.max(0.0) + safe, 144);
                        clutter.add_polyline(ring.into_iter().map(to_px), 1.0);
                    }
                }
            }
            Obstacle::Wall { a, b } => {
                let (a, b) = ((a.x, a.y), (b.x, b.y));
                if finite(a) && finite(b) {
                    clutter.add_polyline([a, b].into_iter().map(to_px), 4.0);
                    if safe > 0.0 {
                        let band = stadium_points(a, b, safe, 48);
                        clutter.add_polyline(band.into_iter().map(to_px), 1.0);
                    }
                }
            }
        }
    }
    let cap = cap_height(TIME_SIZE);
    let gap = body_px.max(3.0) + 5.0;
    for &ts in &snapshot_times {
        let Some(b) = bodies.iter().find(|b| b.t == ts) else {
            continue;
        };
        let text = format_time(ts);
        let tw = text_width(&time_font, &text)? as f64;
        let c = to_px((b.x, b.y));
        let rect = clutter.best_label_rect(c, gap, (tw, cap));
        clutter.add_rect(rect);
        draw_text_at(&root, &text, &time_font, &TEXT, (rect[0], rect[1]), Some(3))?;
    }

    // Legend, its top aligned with the plot area's top.
    draw_legend(&legend_area, &entries, n_robot_rows, MARGIN_TOP as i32)?;

    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use socioform_core::Vec2;
    use std::path::PathBuf;

    fn temp_png(name: &str) -> PathBuf {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        std::env::temp_dir().join(format!(
            "socioform-plot-{name}-{}-{nanos}.png",
            std::process::id()
        ))
    }

    /// Width and height from a PNG's IHDR chunk, after checking the signature.
    fn png_size(bytes: &[u8]) -> (u32, u32) {
        assert!(bytes.len() > 33, "too short for a PNG");
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
        assert_eq!(&bytes[12..16], b"IHDR");
        let w = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
        let h = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
        (w, h)
    }

    /// A track from `from` to `to`, bent sideways by `bend` (m) around x = `bend_x`.
    fn track(id: u32, from: P, to: P, bend: f64, bend_x: f64, duration: f64) -> Track {
        let n = 400;
        let samples = (0..=n)
            .map(|k| {
                let s = k as f64 / n as f64;
                let x = from.0 + (to.0 - from.0) * s;
                let g = (-((x - bend_x) / 0.8).powi(2)).exp();
                let y = from.1 + (to.1 - from.1) * s + bend * g;
                (s * duration, x, y, 0.0)
            })
            .collect::<Vec<_>>();
        // Headings from the path direction.
        let mut samples = samples;
        for k in 0..samples.len() {
            let (a, b) = if k + 1 < samples.len() {
                (samples[k], samples[k + 1])
            } else {
                (samples[k - 1], samples[k])
            };
            samples[k].3 = (b.2 - a.2).atan2(b.1 - a.1);
        }
        Track {
            id,
            label: format!("R{id}"),
            samples,
            goal: to,
        }
    }

    fn example() -> TrajectoryPlot {
        TrajectoryPlot {
            title: "Formation of 3 robots avoiding an obstacle, 1 robot crossing".into(),
            tracks: vec![
                Track {
                    label: "R1 (formation)".into(),
                    ..track(1, (0.0, 0.4), (6.7, 0.4), -0.55, 2.0, 40.0)
                },
                Track {
                    label: "R2 (formation)".into(),
                    ..track(2, (0.7, 0.8), (6.7, 0.8), 0.45, 2.0, 40.0)
                },
                Track {
                    label: "R3 (formation)".into(),
                    ..track(3, (0.0, 1.2), (6.7, 1.2), 0.35, 2.0, 40.0)
                },
                Track {
                    label: "R4 (crossing)".into(),
                    ..track(4, (7.2, 0.44), (0.0, 0.6), -0.75, 2.0, 40.0)
                },
            ],
            obstacles: vec![Obstacle::Circle {
                center: Vec2::new(2.0, 0.6),
                radius: 0.15,
            }],
            body_radius: 0.12,
            obstacle_safe_distance: 0.6,
            snapshot_times: vec![0.0, 10.0, 20.0, 30.0],
        }
    }

    #[test]
    fn plot_draws_a_png_of_the_right_width() {
        let mut plot = example();
        plot.tracks.truncate(3);
        plot.obstacles.push(Obstacle::Wall {
            a: Vec2::new(0.0, 2.4),
            b: Vec2::new(6.0, 2.4),
        });
        let path = temp_png("small");
        trajectories_png(&plot, &path).expect("plot drawn");
        let bytes = std::fs::read(&path).expect("png written");
        let _ = std::fs::remove_file(&path);
        assert!(bytes.len() > 10_000, "only {} bytes", bytes.len());
        let (w, h) = png_size(&bytes);
        assert_eq!(w, WIDTH);
        assert!((MIN_HEIGHT..=MAX_HEIGHT).contains(&h), "height {h}");
    }

    #[test]
    fn plot_example_for_eyes() {
        // The realistic example, under a name of its own per run (two runs at
        // once never draw into one file); kept to look at, its path printed, with
        // SOCIOFORM_KEEP_PLOTS set.
        let path = temp_png("example");
        trajectories_png(&example(), &path).expect("plot drawn");
        let bytes = std::fs::read(&path).expect("png written");
        if std::env::var_os("SOCIOFORM_KEEP_PLOTS").is_some() {
            println!("the example plot: {}", path.display());
        } else {
            let _ = std::fs::remove_file(&path);
        }
        assert_eq!(png_size(&bytes).0, WIDTH);
    }

    #[test]
    fn plot_edge_cases_do_not_panic() {
        let nan = f64::NAN;
        let base = TrajectoryPlot {
            title: String::new(),
            tracks: vec![],
            obstacles: vec![],
            body_radius: 0.12,
            obstacle_safe_distance: 0.6,
            snapshot_times: vec![],
        };
        let mut cases = vec![base.clone()];
        // A single sample, and every sample at the same place (zero-size box).
        cases.push(TrajectoryPlot {
            tracks: vec![Track {
                id: 1,
                label: "one".into(),
                samples: vec![(0.0, 1.0, 1.0, 0.0)],
                goal: (1.0, 1.0),
            }],
            snapshot_times: vec![0.0, 5.0],
            ..base.clone()
        });
        // NaN everywhere.
        cases.push(TrajectoryPlot {
            tracks: vec![
                Track {
                    id: 1,
                    label: String::new(),
                    samples: vec![
                        (0.0, 0.0, 0.0, nan),
                        (nan, nan, 1.0, 0.0),
                        (2.0, 1.0, nan, 0.0),
                        (3.0, 2.0, 1.0, 0.5),
                        (4.0, 3.0, 1.0, 0.5),
                    ],
                    goal: (nan, nan),
                },
                Track {
                    id: 2,
                    label: "all NaN".into(),
                    samples: vec![(nan, nan, nan, nan); 3],
                    goal: (nan, 1.0),
                },
                Track {
                    id: 3,
                    label: "empty".into(),
                    samples: vec![],
                    goal: (0.0, 0.0),
                },
            ],
            obstacles: vec![
                Obstacle::Circle {
                    center: Vec2::new(nan, 0.0),
                    radius: 0.2,
                },
                Obstacle::Circle {
                    center: Vec2::new(1.0, 0.0),
                    radius: nan,
                },
                Obstacle::Wall {
                    a: Vec2::new(1.0, 1.0),
                    b: Vec2::new(1.0, 1.0),
                },
            ],
            body_radius: nan,
            obstacle_safe_distance: f64::INFINITY,
            snapshot_times: vec![nan, 3.0, -1.0],
            ..base.clone()
        });
        // Many tracks: the legend is cut short.
        cases.push(TrajectoryPlot {
            tracks: (0..120)
                .map(|i| {
                    let y = i as f64 * 0.1;
                    track(i, (0.0, y), (5.0, y + 1.0), 0.2, 2.5, 20.0)
                })
                .collect(),
            snapshot_times: vec![10.0],
            ..base.clone()
        });
        for (k, plot) in cases.iter().enumerate() {
            let path = temp_png(&format!("edge{k}"));
            trajectories_png(plot, &path).expect("plot drawn");
            let bytes = std::fs::read(&path).expect("png written");
            let _ = std::fs::remove_file(&path);
            assert_eq!(png_size(&bytes).0, WIDTH, "case {k}");
        }
        assert!(trajectories_png(&base, Path::new("/tmp/not-a-png.txt")).is_err());
    }

    #[test]
    fn plot_layout_has_equal_aspect() {
        for (w, h) in [(8.0, 1.0), (1.0, 8.0), (3.0, 2.0), (0.0, 0.0), (100.0, 0.1)] {
            let mut b = Bounds::empty();
            b.add((0.0, 0.0), 0.0);
            b.add((w, h), 0.0);
            let l = layout(b, TITLE_H, 300, 400);
            let mx = (l.x.1 - l.x.0) / l.plot_w as f64;
            let my = (l.y.1 - l.y.0) / l.plot_h as f64;
            assert!((mx - my).abs() < 1e-9 * mx, "{w}x{h}: {mx} vs {my}");
            assert!(l.x.0 <= -PAD_M + 1e-9 && l.x.1 >= w + PAD_M - 1e-9);
            assert!(l.y.0 <= -PAD_M + 1e-9 && l.y.1 >= h + PAD_M - 1e-9);
            assert!((MIN_HEIGHT..=MAX_HEIGHT).contains(&l.height));
        }
    }

    #[test]
    fn plot_helpers() {
        assert_eq!(nice_step(0.82), 1.0);
        assert_eq!(nice_step(1.3), 2.0);
        assert!((nice_step(0.031) - 0.05).abs() < 1e-12);
        assert_eq!(decimals(1.0), 0);
        assert_eq!(decimals(0.5), 1);
        assert_eq!(decimals(0.05), 2);
        assert_eq!(format_tick(-0.0, 1), "0.0");
        assert_eq!(format_tick(-0.04, 1), "0.0");
        assert_eq!(format_tick(-1.0, 0), "\u{2212}1");
        assert_eq!(format_tick(2.5, 1), "2.5");
        assert_eq!(format_time(20.0), "t=20s");
        assert_eq!(format_time(2.5), "t=2.5s");
        let s = vec![
            (0.0, 0.0, 0.0, 0.0),
            (1.0, 1.0, 0.0, 0.0),
            (2.0, 2.0, 0.0, 0.0),
        ];
        assert_eq!(sample_near(&s, 1.4).map(|s| s.1), Some(1.0));
        assert_eq!(sample_near(&s, 9.0), None);
        let runs = finite_runs(&[
            (0.0, 0.0, 0.0, 0.0),
            (1.0, f64::NAN, 0.0, 0.0),
            (2.0, 1.0, 1.0, 0.0),
        ]);
        assert_eq!(runs.len(), 2);
    }
}
