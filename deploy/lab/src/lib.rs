//! The part of `lab` that socioform's tests share: how a lab's port is picked
//! ([`port`]). The launcher itself is the `lab` binary (`main.rs`).

pub mod port;
