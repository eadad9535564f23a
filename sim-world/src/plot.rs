//! Plots of a run, drawn with plotters into PNG files, text in an embedded font.

use std::path::Path;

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

/// Writes the trajectory plot (like the paper's Figure 10) to `path`.
pub fn trajectories_png(plot: &TrajectoryPlot, path: &Path) -> anyhow::Result<()> {
    let _ = (plot, path);
    anyhow::bail!("the trajectory plot is not drawn yet")
}
