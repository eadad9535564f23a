//! A TCP fault proxy under a test's control, in the manner of Toxiproxy: it sits
//! between one process and the rest of the lab (the process connects to the
//! proxy, the proxy to the real endpoint) and can cut the link, blackhole it,
//! delay it, add jitter, throttle it, and restore it, while the run goes on.
//!
//! It runs on its own tokio runtime (one worker thread), so a test that blocks its
//! own thread while it waits does not stall the link.
//!
//! - **cut**: every open connection is reset (closed with linger 0) and each new
//!   one is accepted and reset at once: the process sees its link die.
//! - **blackhole**: connections stay open and new ones are accepted, but every
//!   byte either way is swallowed: the link is silent, as a hung switch is.
//! - **delay** / **jitter**: every chunk is delivered `delay ± jitter` after it
//!   was read, in order (TCP does not reorder).
//! - **throttle**: at most so many bytes per second either way.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

/// Whether bytes pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    Open,
    Cut,
    Blackhole,
}

/// The link's behaviour now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    pub state: LinkState,
    pub delay: Duration,
    /// Each chunk's delay is drawn uniformly from `delay ± jitter`.
    pub jitter: Duration,
    /// Bytes per second either way; `None`: unthrottled.
    pub rate: Option<u64>,
}

impl Link {
    /// A plain link: open, no delay, no limit.
    pub fn open() -> Link {
        Link {
            state: LinkState::Open,
            delay: Duration::ZERO,
            jitter: Duration::ZERO,
            rate: None,
        }
    }
}

/// A running proxy; it stops when dropped.
pub struct FaultProxy {
    port: u16,
    ctl: watch::Sender<Link>,
    accepted: Arc<AtomicUsize>,
    rt: Option<tokio::runtime::Runtime>,
}

impl FaultProxy {
    /// Listens on a free loopback port and forwards each connection to `upstream`.
    pub fn start(upstream: SocketAddr) -> FaultProxy {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("fault-proxy")
            .enable_all()
            .build()
            .unwrap_or_else(|e| panic!("fault proxy runtime: {e}"));
        // Bound here, so the port is known at once; handed to the proxy's runtime
        // (a test may call this from inside its own runtime, which must not block).
        let std_listener = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.set_nonblocking(true).map(|_| l))
            .unwrap_or_else(|e| panic!("fault proxy bind: {e}"));
        let port = std_listener
            .local_addr()
            .unwrap_or_else(|e| panic!("fault proxy address: {e}"))
            .port();
        let (ctl, rx) = watch::channel(Link::open());
        let accepted = Arc::new(AtomicUsize::new(0));
        let count = accepted.clone();
        rt.spawn(async move {
            let Ok(listener) = TcpListener::from_std(std_listener) else {
                return;
            };
            let mut seed = 0x5eed_u64;
            loop {
                let Ok((client, _)) = listener.accept().await else {
                    continue;
                };
                let _ = client.set_nodelay(true);
                if rx.borrow().state == LinkState::Cut {
                    reset_on_close(&client);
                    drop(client);
                    continue;
                }
                count.fetch_add(1, Ordering::Relaxed);
                seed = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
                tokio::spawn(connection(client, upstream, rx.clone(), seed));
            }
        });
        FaultProxy {
            port,
            ctl,
            accepted,
            rt: Some(rt),
        }
    }

    /// The port the proxied process connects to.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The Zenoh endpoint of the proxy, `tcp/127.0.0.1:<port>`.
    pub fn endpoint(&self) -> String {
        format!("tcp/127.0.0.1:{}", self.port)
    }

    /// Connections accepted and forwarded so far.
    pub fn accepted(&self) -> usize {
        self.accepted.load(Ordering::Relaxed)
    }

    /// The link's behaviour now.
    pub fn link(&self) -> Link {
        *self.ctl.borrow()
    }

    /// Sets the link's behaviour.
    pub fn set(&self, link: Link) {
        self.ctl.send_replace(link);
    }

    /// Resets every connection and refuses new ones until restored.
    pub fn cut(&self) {
        self.set(Link {
            state: LinkState::Cut,
            ..self.link()
        });
    }

    /// Keeps connections open but forwards nothing.
    pub fn blackhole(&self) {
        self.set(Link {
            state: LinkState::Blackhole,
            ..self.link()
        });
    }

    /// Delays every chunk by `delay ± jitter`.
    pub fn delay(&self, delay: Duration, jitter: Duration) {
        self.set(Link {
            delay,
            jitter,
            ..self.link()
        });
    }

    /// At most `bytes_per_s` either way.
    pub fn throttle(&self, bytes_per_s: u64) {
        self.set(Link {
            rate: Some(bytes_per_s.max(1)),
            ..self.link()
        });
    }

    /// A plain open link again.
    pub fn restore(&self) {
        self.set(Link::open());
    }
}

impl Drop for FaultProxy {
    fn drop(&mut self) {
        if let Some(rt) = self.rt.take() {
            rt.shutdown_background();
        }
    }
}

async fn connection(
    client: TcpStream,
    upstream: SocketAddr,
    ctl: watch::Receiver<Link>,
    seed: u64,
) {
    let Ok(server) = TcpStream::connect(upstream).await else {
        reset_on_close(&client);
        return;
    };
    let _ = server.set_nodelay(true);
    // A cut resets the connection rather than closing it politely.
    reset_on_close(&client);
    reset_on_close(&server);
    let (cr, cw) = client.into_split();
    let (sr, sw) = server.into_split();
    let up = tokio::spawn(pump(cr, sw, ctl.clone(), seed));
    let down = tokio::spawn(pump(sr, cw, ctl, seed ^ 0xabcdef));
    let _ = up.await;
    let _ = down.await;
}

/// Reads from one side and writes to the other as the link says, until either side
/// closes or the link is cut.
async fn pump(
    mut from: OwnedReadHalf,
    to: OwnedWriteHalf,
    mut ctl: watch::Receiver<Link>,
    mut seed: u64,
) {
    let (tx, rx) = mpsc::unbounded_channel::<(Instant, Vec<u8>)>();
    let writer = tokio::spawn(deliver(rx, to, ctl.clone()));
    let mut buf = vec![0u8; 64 * 1024];
    let mut last_due = Instant::now();
    loop {
        if ctl.borrow_and_update().state == LinkState::Cut {
            break;
        }
        tokio::select! {
            r = from.read(&mut buf) => {
                let n = match r {
                    Ok(0) | Err(_) => break,
                    Ok(n) => n,
                };
                let link = *ctl.borrow();
                match link.state {
                    LinkState::Cut => break,
                    LinkState::Blackhole => continue,
                    LinkState::Open => {}
                }
                let now = Instant::now();
                let mut wait = link.delay;
                if !link.jitter.is_zero() {
                    seed = splitmix(seed);
                    let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
                    let j = link.jitter.as_secs_f64() * (2.0 * u - 1.0);
                    wait = Duration::from_secs_f64((link.delay.as_secs_f64() + j).max(0.0));
                }
                let mut due = (now + wait).max(last_due);
                if let Some(rate) = link.rate {
                    due = due.max(last_due) + Duration::from_secs_f64(n as f64 / rate as f64);
                }
                last_due = due;
                if tx.send((due, buf[..n].to_vec())).is_err() {
                    break;
                }
            }
            changed = ctl.changed() => {
                if changed.is_err() {
                    break;
                }
            }
        }
    }
    drop(tx);
    // On a cut the writer stops at once; on a close it delivers what it holds.
    let _ = writer.await;
}

async fn deliver(
    mut rx: mpsc::UnboundedReceiver<(Instant, Vec<u8>)>,
    mut to: OwnedWriteHalf,
    mut ctl: watch::Receiver<Link>,
) {
    loop {
        if ctl.borrow_and_update().state == LinkState::Cut {
            return;
        }
        tokio::select! {
            item = rx.recv() => {
                let Some((due, bytes)) = item else { return };
                tokio::select! {
                    _ = tokio::time::sleep_until(due) => {}
                    _ = wait_cut(&mut ctl) => return,
                }
                match ctl.borrow().state {
                    LinkState::Cut => return,
                    LinkState::Blackhole => continue,
                    LinkState::Open => {}
                }
                if to.write_all(&bytes).await.is_err() {
                    return;
                }
            }
            changed = ctl.changed() => {
                if changed.is_err() {
                    return;
                }
            }
        }
    }
}

async fn wait_cut(ctl: &mut watch::Receiver<Link>) {
    loop {
        if ctl.borrow_and_update().state == LinkState::Cut {
            return;
        }
        if ctl.changed().await.is_err() {
            std::future::pending::<()>().await;
        }
    }
}

/// Linger 0: closing the socket resets the connection (RST) instead of a polite
/// FIN, as a pulled cable or a dead host does to the peer. With a zero linger the
/// close never blocks, which is what the deprecation of `set_linger` warns about.
#[allow(deprecated)]
fn reset_on_close(s: &TcpStream) {
    let _ = s.set_linger(Some(Duration::ZERO));
}

fn splitmix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    /// An echo server on loopback (blocking, one thread per connection).
    fn echo() -> SocketAddr {
        let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
        let addr = l.local_addr().expect("addr");
        std::thread::spawn(move || {
            for s in l.incoming().flatten() {
                std::thread::spawn(move || {
                    let mut s = s;
                    let mut buf = [0u8; 4096];
                    while let Ok(n) = s.read(&mut buf) {
                        if n == 0 || s.write_all(&buf[..n]).is_err() {
                            break;
                        }
                    }
                });
            }
        });
        addr
    }

    fn client(p: &FaultProxy) -> std::net::TcpStream {
        let s = std::net::TcpStream::connect(("127.0.0.1", p.port())).expect("connect");
        s.set_read_timeout(Some(Duration::from_secs(5)))
            .expect("timeout");
        s
    }

    fn round_trip(s: &mut std::net::TcpStream, msg: &[u8]) -> std::io::Result<Vec<u8>> {
        s.write_all(msg)?;
        let mut got = vec![0u8; msg.len()];
        s.read_exact(&mut got)?;
        Ok(got)
    }

    #[test]
    fn the_proxy_forwards_cuts_blackholes_delays_and_restores() {
        let p = FaultProxy::start(echo());
        let mut s = client(&p);
        assert_eq!(round_trip(&mut s, b"hello").expect("echo"), b"hello");

        p.delay(Duration::from_millis(150), Duration::from_millis(20));
        let t = std::time::Instant::now();
        assert_eq!(round_trip(&mut s, b"slow").expect("echo"), b"slow");
        let rtt = t.elapsed();
        // Two crossings of the proxy, each at least 130 ms late.
        assert!(rtt >= Duration::from_millis(260), "round trip {rtt:?}");
        p.restore();

        p.blackhole();
        s.set_read_timeout(Some(Duration::from_millis(400)))
            .expect("timeout");
        let silent = round_trip(&mut s, b"lost");
        assert!(silent.is_err(), "a blackholed link answered: {silent:?}");
        p.restore();

        p.cut();
        s.set_read_timeout(Some(Duration::from_secs(2)))
            .expect("timeout");
        let mut buf = [0u8; 8];
        let r = s.write_all(b"x").and_then(|_| s.read(&mut buf));
        assert!(matches!(r, Ok(0) | Err(_)), "a cut link stayed open: {r:?}");
        let mut again = client(&p);
        let r = round_trip(&mut again, b"refused");
        assert!(r.is_err(), "a cut link took a new connection: {r:?}");

        p.restore();
        let mut back = client(&p);
        assert_eq!(round_trip(&mut back, b"back").expect("echo"), b"back");

        p.throttle(20_000);
        let big = vec![7u8; 20_000];
        let t = std::time::Instant::now();
        assert_eq!(round_trip(&mut back, &big).expect("echo"), big);
        assert!(
            t.elapsed() >= Duration::from_millis(900),
            "20 kB at 20 kB/s each way took {:?}",
            t.elapsed()
        );
    }
}
