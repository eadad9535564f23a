//! The link watch: a standing link that has gone deaf one way is cut, so that
//! Zenoh makes it anew.
//!
//! Zenoh 1.10.2 can leave a link between two processes one-sided for good: when
//! both ends of a link are lost at the same instant and one end reconnects at
//! once, the process that accepts the new link can, while it still tears the old
//! one down, forget the peer (its session no longer lists it) and stop sending
//! it anything, though it still hears it (a close/reconnect race; upstream
//! eclipse-zenoh/zenoh#1886 and #2806). The peer holds a link that looks
//! healthy and never hears from the other side again. Nothing in Zenoh ends that
//! state: its keep-alives still flow both ways.
//!
//! So every session of the lab puts a beat on `<ns>/@link/<zid>` under its own
//! Zenoh id ([`socioform_wire::Keys::link`]) every [`BEAT`], declares a
//! liveliness token on the same key, and hears everyone else's. A process linked
//! directly to a session it has heard of (a beat, or the token, which a link
//! carries among its first declarations, so a link that splits before its first
//! beat is judged too), and has not heard from for [`GRACE`] while the link stood
//! all that time, is no longer sent anything by that session: it shuts the
//! link's TCP sockets down (its own end only, as a lost link would be), and
//! Zenoh's connector makes the link again, which ends the one-sided state on
//! both sides. The token's going is not what is judged: in the splits measured
//! with a token alone, the side that forgot its peer had sent its declarations
//! on the new link already, so its token stayed alive at the other end while its
//! messages stopped.
//!
//! The beats are put express, at the highest priority a message may have and
//! dropped rather than waited for under congestion, so that a link busy with a
//! lab's traffic still carries them. `@link` is a verbatim chunk: a subscriber to
//! `<ns>/**` (the recorder, a tool) does not hear them. They are put from a thread
//! of the watch's own, so they go out whatever the process's async tasks are
//! doing (a put that waits out congestion holds its task's thread).
//!
//! A session never heard of (a Zenoh tool, a process of another namespace) is
//! never cut. The watch judges the peers and routers a session is linked to,
//! which Zenoh lists; it does not list a router's clients, so a router judges
//! none of its clients' links, and a client judges its link to the router (in a
//! lab with access control the router also takes neither beat nor token from a
//! client, `crate::acl`).
//!
//! The grace is [`GRACE`], or twice the link lease if that is longer
//! ([`grace_for`]): a peer that stalls (stopped, or starved) is left to its lease,
//! which ends the link, before it could be cut as one-sided; and a watch that did
//! not look for a while (its own process stalled) judges its links afresh.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::anyhow;
use socioform_wire::Keys;
use zenoh::Session;

/// How long a linked session's beat may be missing before the link is cut, and
/// the shortest time between two cuts of the same link: eight beats, and a
/// fresh link's first beat comes within one.
pub const GRACE: Duration = Duration::from_secs(2);

/// How often a session beats, and how often the watch looks at its links.
pub const BEAT: Duration = Duration::from_millis(250);

/// A session neither linked nor heard for this long is forgotten.
const FORGET: Duration = Duration::from_secs(60);

/// What the watch knows, and the decision it makes: which links to cut. Pure:
/// it is told the instants.
#[derive(Debug)]
pub struct Watch {
    grace: Duration,
    /// When each session was last heard from (its beat, or its token), by
    /// Zenoh id.
    heard: HashMap<String, Instant>,
    /// The sessions linked at the last look, each since the first look that saw
    /// it linked without a break.
    linked: HashMap<String, Instant>,
    /// When each link was last cut.
    cut: HashMap<String, Instant>,
    /// When the watch last looked.
    looked: Option<Instant>,
}

impl Watch {
    pub fn new(grace: Duration) -> Watch {
        Watch {
            grace,
            heard: HashMap::new(),
            linked: HashMap::new(),
            cut: HashMap::new(),
            looked: None,
        }
    }

    /// Session `zid` was heard at `at`: its beat, or its token declared.
    pub fn heard(&mut self, zid: &str, at: Instant) {
        match self.heard.get_mut(zid) {
            Some(last) => *last = (*last).max(at),
            None => {
                self.heard.insert(zid.to_string(), at);
            }
        }
    }

    /// The sessions linked directly at `at`; those whose link is to be cut now.
    pub fn look(&mut self, linked: impl IntoIterator<Item = String>, at: Instant) -> Vec<String> {
        // A watch that did not look for long (its process stalled, or stopped
        // and resumed) has not heard for as long, whatever the links did: it
        // judges every link afresh from now.
        if self
            .looked
            .is_some_and(|l| at.saturating_duration_since(l) > self.grace / 2)
        {
            self.linked.clear();
        }
        self.looked = Some(at);
        let now: HashMap<String, Instant> = linked
            .into_iter()
            .map(|z| {
                let since = self.linked.get(&z).copied().unwrap_or(at);
                (z, since)
            })
            .collect();
        self.linked = now;
        let grace = self.grace;
        let held = |since: Instant| at.saturating_duration_since(since) >= grace;
        let mut cut = Vec::new();
        for (zid, &linked_since) in &self.linked {
            let Some(&last) = self.heard.get(zid) else {
                continue;
            };
            if held(last) && held(linked_since) && self.cut.get(zid).is_none_or(|&c| held(c)) {
                cut.push(zid.clone());
            }
        }
        for zid in &cut {
            self.cut.insert(zid.clone(), at);
        }
        // What can no longer matter: sessions neither linked nor heard for long.
        let linked = &self.linked;
        self.heard
            .retain(|z, &mut t| linked.contains_key(z) || at.saturating_duration_since(t) < FORGET);
        let heard = &self.heard;
        self.cut.retain(|z, _| heard.contains_key(z));
        cut.sort();
        cut
    }
}

/// The grace for a session whose links have a lease of `lease`: [`GRACE`], or
/// twice the lease if that is longer, so that a peer that stalls is left to its
/// lease (which ends the link) rather than cut as one-sided.
pub fn grace_for(lease: Duration) -> Duration {
    GRACE.max(2 * lease)
}

/// The running watch of one session; dropping it ends the watch (and lets go of
/// its handle to the session).
#[derive(Debug)]
pub struct Running {
    stop: Arc<AtomicBool>,
}

impl Drop for Running {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Declares this session's token and starts its beat and its watch, with the
/// given grace, on a thread of their own: they depend on no async runtime of the
/// process, so a process whose own tasks are blocked (a put waiting out
/// congestion) still beats. They run until the session is closed or the
/// [`Running`] returned is dropped.
pub async fn start(session: &Session, keys: &Keys, grace: Duration) -> anyhow::Result<Running> {
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = tokio::sync::oneshot::channel();
    let (session, keys, stopped) = (session.clone(), keys.clone(), stop.clone());
    std::thread::Builder::new()
        .name("link-watch".into())
        .spawn(move || {
            let declared = declare(&session, &keys);
            match declared {
                Ok(held) => {
                    let _ = ready_tx.send(Ok(()));
                    run(&session, held, grace, &stopped);
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            }
        })
        .map_err(|e| anyhow!("start the link watch's thread: {e}"))?;
    ready_rx
        .await
        .map_err(|_| anyhow!("the link watch's thread ended"))??;
    Ok(Running { stop })
}

/// What the watch holds while it runs: the beat's publisher, the token, the two
/// subscribers, and what they heard.
struct Held {
    me: String,
    beat: zenoh::pubsub::Publisher<'static>,
    _token: zenoh::liveliness::LivelinessToken,
    _beats: zenoh::pubsub::Subscriber<()>,
    _tokens: zenoh::pubsub::Subscriber<()>,
    heard: std::sync::mpsc::Receiver<(String, Instant)>,
}

fn declare(session: &Session, keys: &Keys) -> anyhow::Result<Held> {
    use zenoh::Wait;
    let me = session.zid().to_string();
    let key = keys.link(&me);
    let beat = session
        .declare_publisher(key.clone())
        .express(true)
        .priority(zenoh::qos::Priority::RealTime)
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .wait()
        .map_err(|e| anyhow!("publisher {key}: {e}"))?;
    let token = session
        .liveliness()
        .declare_token(key.clone())
        .wait()
        .map_err(|e| anyhow!("liveliness token {key}: {e}"))?;
    let (tx, heard) = std::sync::mpsc::channel();
    let on_heard = move |sample: zenoh::sample::Sample| {
        if sample.kind() == zenoh::sample::SampleKind::Put {
            if let Some(zid) = sample.key_expr().as_str().rsplit('/').next() {
                let _ = tx.send((zid.to_string(), Instant::now()));
            }
        }
    };
    let beats = session
        .declare_subscriber(keys.link_all())
        .callback(on_heard.clone())
        .wait()
        .map_err(|e| anyhow!("subscriber {}: {e}", keys.link_all()))?;
    let tokens = session
        .liveliness()
        .declare_subscriber(keys.link_all())
        .history(true)
        .callback(on_heard)
        .wait()
        .map_err(|e| anyhow!("liveliness subscriber {}: {e}", keys.link_all()))?;
    Ok(Held {
        me,
        beat,
        _token: token,
        _beats: beats,
        _tokens: tokens,
        heard,
    })
}

fn run(session: &Session, held: Held, grace: Duration, stop: &AtomicBool) {
    use zenoh::Wait;
    let mut watch = Watch::new(grace);
    let mut cuts: u64 = 0;
    let mut next = Instant::now();
    loop {
        next += BEAT;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
        if stop.load(Ordering::Relaxed) || session.is_closed() {
            break;
        }
        let _ = held.beat.put(Vec::<u8>::new()).wait();
        while let Ok((zid, at)) = held.heard.try_recv() {
            if zid != held.me {
                watch.heard(&zid, at);
            }
        }
        let info = session.info();
        let linked: Vec<String> = info
            .peers_zid()
            .wait()
            .chain(info.routers_zid().wait())
            .map(|z| z.to_string())
            .collect();
        for zid in watch.look(linked, Instant::now()) {
            let ends: Vec<(SocketAddr, SocketAddr)> = info
                .links()
                .wait()
                .filter(|l| l.zid().to_string() == zid)
                .filter_map(|l| Some((tcp_addr(l.src())?, tcp_addr(l.dst())?)))
                .collect();
            let shut = shut_down(&ends);
            if shut == 0 {
                tracing::debug!(
                    peer = %zid,
                    "the link to {zid} has been silent for {:.1} s, but no socket of it was \
                     found to shut down",
                    grace.as_secs_f64()
                );
                continue;
            }
            cuts += 1;
            tracing::warn!(
                peer = %zid,
                sockets = shut,
                cuts,
                "the link to {zid} is one-sided: it stands, but {zid} has sent nothing on it \
                 for {:.1} s (it no longer sends to this process); shutting the link's \
                 sockets down so that it is made anew",
                grace.as_secs_f64()
            );
        }
    }
}

/// The socket address of a TCP locator (`tcp/127.0.0.1:7447`).
fn tcp_addr(locator: &zenoh::config::Locator) -> Option<SocketAddr> {
    if locator.protocol().as_str() != "tcp" {
        return None;
    }
    locator.address().as_str().parse().ok()
}

/// Shuts down this process's TCP sockets whose (local, peer) addresses are among
/// `ends`; how many it shut down.
#[cfg(target_os = "linux")]
fn shut_down(ends: &[(SocketAddr, SocketAddr)]) -> usize {
    use std::os::fd::BorrowedFd;
    if ends.is_empty() {
        return 0;
    }
    let Ok(dir) = std::fs::read_dir("/proc/self/fd") else {
        return 0;
    };
    let mut shut = 0;
    for entry in dir.flatten() {
        let Some(fd) = entry
            .file_name()
            .to_str()
            .and_then(|s| s.parse::<i32>().ok())
        else {
            continue;
        };
        let socket = std::fs::read_link(entry.path())
            .is_ok_and(|target| target.to_string_lossy().starts_with("socket:"));
        if !socket || fd < 0 {
            continue;
        }
        // SAFETY: `fd` was open in this process a moment ago and is only borrowed
        // for the three calls below. If it has been closed since, they fail (EBADF);
        // if its number now names another socket, that socket's addresses tell it
        // apart, and only a socket of the link is shut down.
        let fd = unsafe { BorrowedFd::borrow_raw(fd) };
        let s = socket2::SockRef::from(&fd);
        let (Ok(local), Ok(peer)) = (s.local_addr(), s.peer_addr()) else {
            continue;
        };
        let (Some(local), Some(peer)) = (local.as_socket(), peer.as_socket()) else {
            continue;
        };
        if ends.contains(&(local, peer)) && s.shutdown(std::net::Shutdown::Both).is_ok() {
            shut += 1;
        }
    }
    shut
}

/// Elsewhere no socket is shut down: the watch only says, at debug level, that
/// it found none.
#[cfg(not(target_os = "linux"))]
fn shut_down(_ends: &[(SocketAddr, SocketAddr)]) -> usize {
    0
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: Duration = Duration::from_secs(2);

    fn s(ms: u64) -> Duration {
        Duration::from_millis(ms)
    }

    fn linked(zids: &[&str]) -> Vec<String> {
        zids.iter().map(|z| z.to_string()).collect()
    }

    /// Looks every 250 ms from `from` (ms after `t0`) up to, not including,
    /// `to`, with `zids` linked, and asserts that nothing is cut.
    fn quiet(w: &mut Watch, t0: Instant, zids: &[&str], from: u64, to: u64) {
        let mut at = from;
        while at < to {
            assert!(
                w.look(linked(zids), t0 + s(at)).is_empty(),
                "cut at {at} ms"
            );
            at += 250;
        }
    }

    #[test]
    fn a_link_that_stands_while_the_peers_beat_stays_missing_is_cut_once_per_grace() {
        let t0 = Instant::now();
        let mut w = Watch::new(G);
        w.heard("a", t0);
        // The last beat heard, at 1 s.
        quiet(&mut w, t0, &["a"], 0, 1000);
        w.heard("a", t0 + s(1000));
        quiet(&mut w, t0, &["a"], 1000, 3000);
        assert_eq!(w.look(linked(&["a"]), t0 + s(3000)), ["a"]);
        quiet(&mut w, t0, &["a"], 3250, 5000);
        assert_eq!(w.look(linked(&["a"]), t0 + s(5000)), ["a"], "still deaf");
        // It is heard again.
        for k in 0..16 {
            w.heard("a", t0 + s(5250 + 250 * k));
            assert!(w.look(linked(&["a"]), t0 + s(5250 + 250 * k)).is_empty());
        }
    }

    #[test]
    fn a_beat_heard_late_does_not_take_the_last_one_back() {
        let t0 = Instant::now();
        let mut w = Watch::new(G);
        w.heard("a", t0 + s(1000));
        w.heard("a", t0 + s(500));
        quiet(&mut w, t0, &["a"], 0, 3000);
        assert_eq!(w.look(linked(&["a"]), t0 + s(3000)), ["a"]);
    }

    #[test]
    fn a_session_never_heard_of_is_never_cut() {
        let t0 = Instant::now();
        let mut w = Watch::new(G);
        quiet(&mut w, t0, &["tool"], 0, 25_000);
    }

    #[test]
    fn a_link_made_again_gets_the_grace_to_beat_before_it_is_cut() {
        let t0 = Instant::now();
        let mut w = Watch::new(G);
        w.heard("a", t0);
        // The link is lost and stays down a while.
        quiet(&mut w, t0, &["a"], 0, 250);
        quiet(&mut w, t0, &[], 250, 5250);
        // Linked again at 5.25 s: its first beat may take until 7.25 s.
        quiet(&mut w, t0, &["a"], 5250, 7250);
        assert_eq!(w.look(linked(&["a"]), t0 + s(7250)), ["a"]);
    }

    #[test]
    fn a_session_gone_for_good_is_forgotten_and_others_are_judged_alone() {
        let t0 = Instant::now();
        let mut w = Watch::new(G);
        w.heard("gone", t0);
        w.heard("b", t0);
        // b stays linked and silent; "gone" left (its link went with its beat).
        quiet(&mut w, t0, &["gone", "b"], 0, 250);
        quiet(&mut w, t0, &["b"], 250, 2000);
        assert_eq!(w.look(linked(&["b"]), t0 + s(2000)), ["b"]);
        let forget = FORGET.as_millis() as u64;
        w.look(linked(&[]), t0 + s(2250));
        quiet(&mut w, t0, &[], 2500, forget + 250);
        assert!(w.heard.is_empty() && w.cut.is_empty(), "{w:?}");
    }

    #[test]
    fn a_watch_that_stalled_judges_its_links_afresh() {
        let t0 = Instant::now();
        let mut w = Watch::new(G);
        w.heard("a", t0);
        quiet(&mut w, t0, &["a"], 0, 250);
        // The process is stopped for 5 s; the link looks silent on resume, and
        // is judged from then: cut a grace later if it stays so.
        quiet(&mut w, t0, &["a"], 5250, 7250);
        assert_eq!(w.look(linked(&["a"]), t0 + s(7250)), ["a"]);
    }

    #[test]
    fn the_grace_outlasts_a_long_lease() {
        assert_eq!(grace_for(Duration::from_secs(1)), GRACE);
        assert_eq!(grace_for(Duration::from_secs(10)), Duration::from_secs(20));
    }
}
