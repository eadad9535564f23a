//! `timeseries.png`: three panels over simulated time — formation error per group,
//! the smallest robot–robot distance with the collision line (two body radii,
//! 0.40 m for the NAO), and every robot's commanded speed (or their mean and
//! largest above eight robots).

use std::path::Path;

use anyhow::Result;
use plotters::prelude::*;

use crate::score::TimeSeries;

const WIDTH: u32 = 1600;
const PANEL_H: u32 = 420;
const FONT: &str = "sans-serif";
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
const COLLISION: RGBColor = RGBColor(200, 30, 30);

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("{e:?}")
}

/// The largest finite value of the series, at least `floor`.
fn top(values: impl Iterator<Item = f64>, floor: f64) -> f64 {
    values.filter(|v| v.is_finite()).fold(floor, f64::max) * 1.1
}

type Line = (String, Vec<(f64, f64)>);

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    y_desc: &str,
    t_end: f64,
    y_top: f64,
    lines: &[Line],
    threshold: Option<(f64, String)>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 28))
        .margin(14)
        .x_label_area_size(56)
        .y_label_area_size(90)
        .build_cartesian_2d(0.0..t_end.max(1e-3), 0.0..y_top.max(1e-3))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("simulated time (s)")
        .y_desc(y_desc)
        .label_style((FONT, 20))
        .axis_desc_style((FONT, 22))
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()
        .map_err(err)?;
    for (i, (label, pts)) in lines.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        // Break the line where a value is missing.
        let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
        for &(t, v) in pts {
            if t.is_finite() && v.is_finite() {
                if let Some(r) = runs.last_mut() {
                    r.push((t, v));
                }
            } else if runs.last().is_some_and(|r| !r.is_empty()) {
                runs.push(Vec::new());
            }
        }
        for (k, run) in runs.into_iter().enumerate() {
            let s = chart
                .draw_series(LineSeries::new(run, c.stroke_width(2)))
                .map_err(err)?;
            if k == 0 {
                s.label(label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 30, y)], c.stroke_width(3))
                });
            }
        }
    }
    if let Some((y, label)) = threshold {
        chart
            .draw_series(LineSeries::new(
                vec![(0.0, y), (t_end, y)],
                COLLISION.stroke_width(2),
            ))
            .map_err(err)?
            .label(label)
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 30, y)], COLLISION.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 20))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .draw()
        .map_err(err)?;
    Ok(())
}

/// Draws `s` into the PNG at `path`.
pub fn draw(s: &TimeSeries, title: &str, path: &Path) -> Result<()> {
    crate::plot::ensure_fonts()?;
    let t_end = s.t.last().copied().unwrap_or(0.0).max(
        s.commanded_speed
            .iter()
            .filter_map(|(_, v)| v.last().map(|p| p.0))
            .fold(0.0, f64::max),
    );
    let root = BitMapBackend::new(path, (WIDTH, 3 * PANEL_H + 70)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (head, body) = root.split_vertically(70);
    head.draw(&Text::new(
        format!("{title} — time series"),
        (24, 18),
        (FONT, 34).into_font().color(&RGBColor(30, 30, 30)),
    ))
    .map_err(err)?;
    let panels = body.split_evenly((3, 1));

    let formation: Vec<Line> = s
        .formation
        .iter()
        .map(|(g, v)| {
            (
                format!("group {g}"),
                s.t.iter().copied().zip(v.iter().copied()).collect(),
            )
        })
        .collect();
    let f_top = top(
        formation.iter().flat_map(|(_, v)| v.iter().map(|p| p.1)),
        0.05,
    );
    panel(
        &panels[0],
        "Formation error (shape RMS) per group",
        "error (m)",
        t_end,
        f_top,
        &formation,
        None,
    )?;

    let sep: Vec<Line> = vec![(
        "closest two robots".into(),
        s.t.iter()
            .copied()
            .zip(s.min_separation.iter().copied())
            .collect(),
    )];
    let s_top = top(s.min_separation.iter().copied(), s.collision_distance * 1.5);
    panel(
        &panels[1],
        "Smallest robot–robot distance (centres)",
        "distance (m)",
        t_end,
        s_top,
        &sep,
        Some((
            s.collision_distance,
            format!("collision ({:.2} m)", s.collision_distance),
        )),
    )?;

    let speed: Vec<Line> = if s.commanded_speed.len() <= 8 {
        s.commanded_speed.clone()
    } else {
        mean_and_max(&s.commanded_speed)
    };
    let v_top = top(speed.iter().flat_map(|(_, v)| v.iter().map(|p| p.1)), 0.05);
    panel(
        &panels[2],
        "Commanded speed (step length / step period)",
        "speed (m/s)",
        t_end,
        v_top,
        &speed,
        None,
    )?;
    root.present().map_err(err)?;
    Ok(())
}

/// The mean and largest commanded speed over robots at each stamp.
fn mean_and_max(per_robot: &[Line]) -> Vec<Line> {
    let mut at: std::collections::BTreeMap<u64, (f64, f64, usize)> = Default::default();
    for (_, v) in per_robot {
        for &(t, s) in v {
            let e = at.entry(t.to_bits()).or_insert((0.0, 0.0, 0));
            e.0 += s;
            e.1 = e.1.max(s);
            e.2 += 1;
        }
    }
    let mut pts: Vec<(f64, f64, f64)> = at
        .into_iter()
        .map(|(t, (sum, max, n))| (f64::from_bits(t), sum / n as f64, max))
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    vec![
        (
            "mean over robots".into(),
            pts.iter().map(|p| (p.0, p.1)).collect(),
        ),
        ("largest".into(), pts.iter().map(|p| (p.0, p.2)).collect()),
    ]
}
