//! The TCP ports `lab up` gives its processes to listen on, picked so that no
//! other socket is handed them first, and how the processes link up through
//! them; socioform's tests pick and link their labs' ports the same way.

use std::net::{Ipv4Addr, TcpListener, UdpSocket};

/// A TCP port on 127.0.0.1 for sim-world to listen on: free now, and claimed
/// for as long as the returned socket is kept.
///
/// A port found by binding port 0 lies in the kernel's ephemeral range, and
/// before sim-world binds it the kernel may hand it to another socket (a
/// listener on port 0, an outgoing connection); sim-world then cannot listen.
/// So the port comes from just outside that range, where the kernel hands out
/// none by itself, and the UDP port of the same number is held as a claim
/// against other `lab` processes and socioform's tests, which pick ports the
/// same way: only one socket can bind it, and it is freed when `lab` exits.
/// Where the range cannot be read, a port of the range is taken as before.
pub fn free_port() -> std::io::Result<(u16, Option<UdpSocket>)> {
    let Some((low, high)) = ports_outside_the_ephemeral_range() else {
        let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0))?;
        return Ok((listener.local_addr()?.port(), None));
    };
    let span = u32::from(high - low) + 1;
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    let first = nanos.wrapping_add(std::process::id().wrapping_mul(7919)) % span;
    for i in 0..span {
        let port = low + ((first + i) % span) as u16;
        let Ok(claim) = UdpSocket::bind((Ipv4Addr::LOCALHOST, port)) else {
            continue;
        };
        if TcpListener::bind((Ipv4Addr::LOCALHOST, port)).is_ok() {
            return Ok((port, Some(claim)));
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::AddrInUse,
        format!("every port in {low}-{high} is taken"),
    ))
}

/// Up to 8192 ports just below the kernel's ephemeral range, or just above it
/// when there is no room below; `None` when neither has room or the range is
/// unknown.
pub fn ports_outside_the_ephemeral_range() -> Option<(u16, u16)> {
    let text = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range").ok()?;
    let mut it = text.split_whitespace().map(|w| w.parse::<u16>().ok());
    let (first, last) = (it.next()??, it.next()??);
    const ROOM: u16 = 8192;
    if first >= 1024 + ROOM {
        Some((first - ROOM, first - 1))
    } else if last <= u16::MAX - ROOM {
        Some((last + 1, last + ROOM))
    } else {
        None
    }
}

/// Turns off Zenoh's gossip autoconnect in a process of the mesh: every link
/// of the mesh is a configured one already. Left on, a process that hears of a
/// newcomer by gossip connects to it while the newcomer connects to the
/// process; when the gossip link wins, the newcomer's configured connection is
/// refused (one link per pair) and Zenoh tries it again every 4 s for as long as
/// the gossip link lasts: a TCP connection opened and refused every 4 s per such
/// pair, for the whole run. Gossip itself stays on, so a tool that connects to
/// one port still learns of every process (and its own autoconnect links it).
pub const MESH_NO_AUTOCONNECT: &str = "scouting/gossip/autoconnect:[]";

/// Tries a refused link of the mesh again after 50 ms (Zenoh's default: 1 s), the
/// wait doubling up to Zenoh's 4 s between failed attempts (a lost link is tried
/// at once, then on the same schedule). The processes start together, so a
/// process's connection to one started just before it is often refused because
/// that one is not listening yet; at 1 s the retry came after the 0.5 s that
/// opening a peer's session waits for its links, which then logged "Scouting delay
/// elapsed before start conditions are met" and started without them. Measured on
/// the paper run with the truth (three alternating runs each): 2–5 of the 5
/// processes that connect logged it with the default, 0–1 with this, and the clock
/// started 0.31–0.74 s after the first process opened its session instead of
/// 1.24–1.26 s. (Where it is still logged, the session waited its 0.5 s out on
/// another of Zenoh's start conditions that never completes: with a 2 s
/// `scouting/delay` the same processes logged it exactly 2 s after opening; a
/// race in Zenoh's bookkeeping of its connections, the peer's declarations in
/// before the connecting task has the peer's id: README, The lab over Zenoh.) A user's `--cfg`
/// comes after it and wins, but only as the whole object: Zenoh refuses
/// `connect/retry/period_init_ms` alone.
pub const MESH_FAST_RETRY: &str =
    "connect/retry:{period_init_ms:50,period_max_ms:4000,period_increase_factor:2}";

/// The Zenoh endpoints of the `i`-th process of a loopback lab whose processes
/// listen on `ports` in the order they start (sim-world, on `ports[0]`, first):
/// it listens on its own port and connects to the port of every process started
/// before it, with gossip autoconnect off ([`MESH_NO_AUTOCONNECT`]) and a refused
/// link retried soon ([`MESH_FAST_RETRY`]). Every pair
/// of processes is so linked by the one connection that the later of them was
/// told to make, and Zenoh makes it again whenever it is lost. Links that peers
/// find by gossip only are never made again once lost (a stall past the 1 s
/// lease under load is enough), and peers do not forward for each other: two
/// processes would stop hearing each other for the rest of the run.
pub fn mesh_endpoints(ports: &[u16], i: usize) -> Vec<String> {
    let mut args = Vec::with_capacity(2 * i + 4);
    for p in &ports[..i.min(ports.len())] {
        args.extend(["--connect".to_string(), format!("tcp/127.0.0.1:{p}")]);
    }
    if let Some(p) = ports.get(i) {
        args.extend(["--listen".to_string(), format!("tcp/127.0.0.1:{p}")]);
    }
    for cfg in [MESH_NO_AUTOCONNECT, MESH_FAST_RETRY] {
        args.extend(["--cfg".to_string(), cfg.to_string()]);
    }
    args
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_free_port_can_be_bound_lies_outside_the_ephemeral_range_and_is_claimed() {
        let (port, claim) = free_port().expect("a port");
        assert!(port > 0);
        assert!(TcpListener::bind((Ipv4Addr::LOCALHOST, port)).is_ok());
        if let Some((low, high)) = ports_outside_the_ephemeral_range() {
            assert!((low..=high).contains(&port), "{port} not in {low}-{high}");
            assert!(claim.is_some());
            // While the claim is held, no other lab or test takes the port.
            assert!(UdpSocket::bind((Ipv4Addr::LOCALHOST, port)).is_err());
            let (other, _claim) = free_port().expect("another port");
            assert_ne!(other, port);
            drop(claim);
            assert!(UdpSocket::bind((Ipv4Addr::LOCALHOST, port)).is_ok());
        }
    }
}
