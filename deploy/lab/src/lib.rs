//! The part of `lab` that socioform's tests share: how a lab's ports are picked and
//! its processes linked ([`port`]). The launcher itself is the `lab` binary (`main.rs`).

pub mod port;
