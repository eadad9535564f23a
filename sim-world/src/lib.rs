//! `sim-world`: socioform's stand-in for the robots.
//!
//! The library holds the deterministic in-process simulator and what scores and
//! shows a run; the binary wraps it in a CLI.
//!
//! - [`world`]: `World::step(dt)` over plain data, every robot running
//!   `socioform_core::control::step`, the same function the `agent` runs.
//! - [`grid`]: the spatial grid that finds nearby robots in O(1).
//! - [`metrics`]: separations, clearances, overlaps, goals, formation error → `report.json`.
//! - [`run`]: a scenario run to its end, with `trajectories.csv`, `report.json`, `trajectories.png`.
//! - [`plot`]: the plots.
//! - [`record`]: what goes into a run's `recording.mcap`, in process and live.
//! - [`score`]: `sim-world score`: the report and plots again, from a recording.
//! - [`bench`]: the hall benchmark (`sim-world bench`).
//! - [`vision`]: the overhead camera of a live run (`--localization vision`) and the
//!   score of vlm-server's poses against the truth.

pub mod bench;
pub mod drops;
pub mod foxglove;
pub mod grid;
pub mod latency;
pub mod live;
pub mod metrics;
pub mod plot;
pub mod record;
pub mod replay;
pub mod run;
pub mod score;
pub mod timeseries;
pub mod vision;
pub mod world;
