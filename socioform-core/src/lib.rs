//! The pure core of socioform: the control law of Sadiyoko et al. (2015) — consensus
//! formation control on a virtual structure plus the social force model with a field
//! of view — and the NAO walking model, as plain functions over plain data.
//!
//! Nothing here reads a clock, a socket, a file or a random source: time and inputs
//! come in as arguments, and missing inputs are data. The `agent` process and the
//! in-process simulator (`sim-world`) call the same [`control::step`].
//!
//! How the modules fit:
//! - [`geometry`]: vectors, poses, angles, closest points.
//! - [`params`]: every gain and limit, the `paper` and `helbing1995` presets, checks.
//! - [`virtual_structure`]: stage 1 and 2 — a group's virtual center walking its
//!   path, and each robot's reference r_i^d, ṙ_i^d from its formation offset.
//! - [`consensus`]: stage 3 — consensus tracking of the reference (eq. 8).
//! - [`social_force`]: the repulsive potentials and forces (eq. 4–6), faded at the
//!   edge of the safety region.
//! - [`safety`]: the half-plane safety layer that keeps bodies apart.
//! - [`walking`]: world velocity → NAO steps within the limits, and integration.
//! - [`control`]: one robot's control step (eq. 9) built from all of the above.
//! - [`camera`]: the overhead camera: pinhole, radial distortion, pose; pixels to
//!   points of a plane at a height and back.
//! - [`scenario`]: scenario files (TOML text) → a checked [`scenario::Scenario`].
//! - [`coverage`]: what a scenario's camera can localize (markers, the image's
//!   extent along every robot's path), checked before a vision run.
//! - [`error`]: the configuration errors.
//! - [`rng`]: a small seeded generator (SplitMix64), for what the callers draw.

pub mod camera;
pub mod consensus;
pub mod control;
pub mod coverage;
pub mod error;
pub mod estimate;
pub mod geometry;
pub mod params;
pub mod rng;
pub mod run_limits;
pub mod safety;
pub mod scenario;
pub mod social_force;
pub mod virtual_structure;
pub mod walking;

pub use geometry::{Pose, Vec2};
pub use params::Params;
