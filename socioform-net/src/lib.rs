//! socioform's Zenoh plumbing, shared by every networked process:
//!
//! - [`args`]: the Zenoh arguments flattened into every binary's CLI
//!   (`--config`, `--mode`, `--connect`, `--listen`, `--no-multicast-scouting`,
//!   `--cfg`, `--namespace`) and the session they open;
//! - [`clock`]: the clock a process follows — wall time, or the simulation clock
//!   on `<ns>/sim/clock` once it has been heard;
//! - [`bus`]: publishing and subscribing to typed messages through the wire codec,
//!   counting what is dropped;
//! - [`link_watch`]: every session's beat, and the cut of a link left
//!   one-sided (a Zenoh close/reconnect race) so that it is made anew;
//! - [`shutdown`]: SIGINT/SIGTERM as a future.

pub mod acl;
pub mod args;
pub mod bus;
pub mod cli;
pub mod clock;
pub mod link_watch;
pub mod shutdown;

pub use args::{Mode, ZenohArgs};
pub use bus::{Bus, Drops};
pub use clock::FollowedClock;
