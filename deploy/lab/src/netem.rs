//! `lab netem`: packet loss and a fixed delay on a link, for kernels without
//! `sch_netem`.
//!
//! The compose lab's lossy-link fault asks for `tc qdisc add dev eth0 root netem
//! loss 30% delay 100ms` in one agent's network namespace. Some kernels (the
//! micro-VM kernels of shared CI machines among them) ship without `sch_netem`,
//! and iptables alone can drop packets but not delay them. `lab netem` does what
//! netem would, from user space: iptables hands it the packets (`-j NFQUEUE
//! --queue-num N --queue-bypass`), it drops each with the given probability and
//! lets the rest through after the delay, in the order they came. Run it in the
//! namespace (`nsenter -t PID -n lab netem …`); SIGTERM or SIGINT lets every
//! held packet through and ends it. With `--queue-bypass`, packets pass
//! untouched whenever it is not running.
//!
//! [`Link`] is the pure part (which packet is dropped, when each is due); the
//! loop around the netfilter queue is [`run`].

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use clap::Args;
use socioform_core::rng::SplitMix;

/// `lab netem`'s command line.
#[derive(Debug, Clone, Args)]
pub struct NetemArgs {
    /// The netfilter queue iptables sends the packets to (`-j NFQUEUE --queue-num N`)
    #[arg(long, default_value_t = 0)]
    pub queue: u16,
    /// How long every packet that is not dropped is held, in milliseconds
    #[arg(long, default_value_t = 100.0, value_parser = non_negative_finite)]
    pub delay_ms: f64,
    /// The probability that a packet is dropped, in [0, 1]
    #[arg(long, default_value_t = 0.3, value_parser = probability)]
    pub loss: f64,
    /// Seed of the loss draws (default: from the clock)
    #[arg(long)]
    pub seed: Option<u64>,
}

fn non_negative_finite(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{s:?} is not a finite number ≥ 0")),
    }
}

fn probability(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not a probability in [0, 1]")),
    }
}

/// What happens to one packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fate {
    /// Dropped at once.
    Drop,
    /// Let through at this instant.
    PassAt(Instant),
}

/// The emulated link: loss draws and the delay, without any I/O.
#[derive(Debug)]
pub struct Link {
    delay: Duration,
    loss: f64,
    rng: SplitMix,
    last_due: Option<Instant>,
}

impl Link {
    pub fn new(delay: Duration, loss: f64, seed: u64) -> Self {
        Link {
            delay,
            loss: loss.clamp(0.0, 1.0),
            rng: SplitMix::new(seed),
            last_due: None,
        }
    }

    /// The fate of a packet that arrived at `now`. A packet is never due before
    /// the one that came before it, so the link keeps their order even if the
    /// clock is read out of order.
    pub fn admit(&mut self, now: Instant) -> Fate {
        if self.rng.next_f64() < self.loss {
            return Fate::Drop;
        }
        let mut due = now + self.delay;
        if let Some(last) = self.last_due {
            due = due.max(last);
        }
        self.last_due = Some(due);
        Fate::PassAt(due)
    }
}

/// How many packets went which way.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    pub seen: u64,
    pub dropped: u64,
    pub passed: u64,
}

/// Held packets, oldest first.
#[derive(Debug)]
pub struct Held<T> {
    queue: VecDeque<(Instant, T)>,
}

impl<T> Default for Held<T> {
    fn default() -> Self {
        Held {
            queue: VecDeque::new(),
        }
    }
}

impl<T> Held<T> {
    pub fn push(&mut self, due: Instant, item: T) {
        self.queue.push_back((due, item));
    }

    /// The packets due at `now`, oldest first.
    pub fn take_due(&mut self, now: Instant) -> Vec<T> {
        let mut out = Vec::new();
        while self.queue.front().is_some_and(|(due, _)| *due <= now) {
            out.extend(self.queue.pop_front().map(|(_, item)| item));
        }
        out
    }

    /// Every packet still held, oldest first.
    pub fn take_all(&mut self) -> Vec<T> {
        self.queue.drain(..).map(|(_, item)| item).collect()
    }

    /// When the oldest held packet is due.
    pub fn next_due(&self) -> Option<Instant> {
        self.queue.front().map(|(due, _)| *due)
    }

    pub fn len(&self) -> usize {
        self.queue.len()
    }

    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }
}

#[cfg(target_os = "linux")]
mod queue {
    use std::process::ExitCode;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

    use anyhow::Context;

    use super::{Counts, Fate, Held, Link, NetemArgs};
    use crate::nfqueue::{Socket, Verdict};

    static STOP: AtomicBool = AtomicBool::new(false);

    extern "C" fn on_signal(_: libc::c_int) {
        STOP.store(true, Ordering::SeqCst);
    }

    /// The longest wait for the kernel between looks at the stop flag.
    const PATIENCE: Duration = Duration::from_millis(100);

    pub fn run(args: NetemArgs) -> ExitCode {
        match serve(&args) {
            Ok(counts) => {
                eprintln!(
                    "lab netem: stopped; {} packets seen, {} dropped, {} passed",
                    counts.seen, counts.dropped, counts.passed
                );
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("lab netem: error: {e:#}");
                ExitCode::FAILURE
            }
        }
    }

    fn admit(
        q: &Socket,
        ids: Vec<u32>,
        link: &mut Link,
        held: &mut Held<u32>,
        counts: &mut Counts,
    ) -> anyhow::Result<()> {
        let now = Instant::now();
        for id in ids {
            counts.seen += 1;
            match link.admit(now) {
                Fate::Drop => {
                    counts.dropped += 1;
                    q.verdict(id, Verdict::Drop)?;
                }
                Fate::PassAt(due) => held.push(due, id),
            }
        }
        Ok(())
    }

    fn pass(q: &Socket, ids: Vec<u32>, counts: &mut Counts) -> anyhow::Result<()> {
        for id in ids {
            q.verdict(id, Verdict::Accept)?;
            counts.passed += 1;
        }
        Ok(())
    }

    fn serve(args: &NetemArgs) -> anyhow::Result<Counts> {
        // SAFETY: the handler only stores to an atomic. Installed without
        // SA_RESTART, so a signal also ends the wait in poll(2).
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as *const () as libc::sighandler_t;
            libc::sigaction(libc::SIGTERM, &sa, std::ptr::null_mut());
            libc::sigaction(libc::SIGINT, &sa, std::ptr::null_mut());
        }
        let mut q = Socket::bind(args.queue, 8192).with_context(|| {
            format!(
                "binding netfilter queue {} (needs CAP_NET_ADMIN in this network namespace)",
                args.queue
            )
        })?;
        let seed = args.seed.unwrap_or_else(|| {
            SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| d.as_nanos() as u64)
                .unwrap_or(1)
        });
        let mut link = Link::new(
            Duration::from_secs_f64(args.delay_ms / 1e3),
            args.loss,
            seed,
        );
        let mut held: Held<u32> = Held::default();
        let mut counts = Counts::default();
        eprintln!(
            "lab netem: queue {}, delay {} ms, loss {}, seed {seed}",
            args.queue, args.delay_ms, args.loss
        );

        while !STOP.load(Ordering::SeqCst) {
            let wait = held.next_due().map_or(PATIENCE, |due| {
                due.saturating_duration_since(Instant::now()).min(PATIENCE)
            });
            let got = q.recv(Some(wait)).context("reading the netfilter queue")?;
            admit(&q, got.packets, &mut link, &mut held, &mut counts)?;
            pass(&q, held.take_due(Instant::now()), &mut counts)?;
        }
        // What the kernel queued before the stop still gets its fate.
        loop {
            let got = q
                .recv(Some(Duration::ZERO))
                .context("reading the netfilter queue")?;
            if got.packets.is_empty() {
                break;
            }
            admit(&q, got.packets, &mut link, &mut held, &mut counts)?;
        }
        if !held.is_empty() {
            eprintln!("lab netem: letting the {} held packets through", held.len());
        }
        pass(&q, held.take_all(), &mut counts)?;
        q.unbind().context("unbinding the netfilter queue")?;
        Ok(counts)
    }
}

/// Serve the netfilter queue until SIGTERM or SIGINT.
#[cfg(target_os = "linux")]
pub fn run(args: NetemArgs) -> std::process::ExitCode {
    queue::run(args)
}

#[cfg(not(target_os = "linux"))]
pub fn run(_args: NetemArgs) -> std::process::ExitCode {
    eprintln!("lab netem: netfilter queues exist only on Linux");
    std::process::ExitCode::FAILURE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn about_the_asked_share_of_packets_is_dropped_and_the_rest_is_due_after_the_delay() {
        let delay = Duration::from_millis(100);
        let mut link = Link::new(delay, 0.3, 7);
        let t0 = Instant::now();
        let n = 100_000;
        let mut dropped = 0;
        for i in 0..n {
            let now = t0 + Duration::from_micros(i);
            match link.admit(now) {
                Fate::Drop => dropped += 1,
                Fate::PassAt(due) => assert_eq!(due, now + delay),
            }
        }
        let share = dropped as f64 / n as f64;
        assert!((share - 0.3).abs() < 0.01, "dropped {share}");
    }

    #[test]
    fn no_loss_drops_nothing_and_full_loss_drops_everything() {
        let t0 = Instant::now();
        let mut none = Link::new(Duration::ZERO, 0.0, 1);
        let mut all = Link::new(Duration::ZERO, 1.0, 1);
        for _ in 0..10_000 {
            assert_ne!(none.admit(t0), Fate::Drop);
            assert_eq!(all.admit(t0), Fate::Drop);
        }
    }

    #[test]
    fn packets_leave_in_the_order_they_came_even_if_the_clock_steps_back() {
        let delay = Duration::from_millis(100);
        let mut link = Link::new(delay, 0.0, 3);
        let t0 = Instant::now() + Duration::from_secs(1);
        let Fate::PassAt(first) = link.admit(t0) else {
            panic!("dropped")
        };
        let Fate::PassAt(second) = link.admit(t0 - Duration::from_millis(5)) else {
            panic!("dropped")
        };
        assert!(second >= first);

        let mut held = Held::default();
        held.push(first, 'a');
        held.push(second, 'b');
        held.push(second + Duration::from_millis(1), 'c');
        assert_eq!(held.next_due(), Some(first));
        assert!(held.take_due(first - Duration::from_millis(1)).is_empty());
        assert_eq!(held.take_due(second), vec!['a', 'b']);
        assert_eq!(held.len(), 1);
        assert_eq!(held.take_all(), vec!['c']);
        assert!(held.is_empty());
    }

    #[test]
    fn the_same_seed_draws_the_same_losses() {
        let t0 = Instant::now();
        let mut a = Link::new(Duration::ZERO, 0.5, 42);
        let mut b = Link::new(Duration::ZERO, 0.5, 42);
        let fa: Vec<_> = (0..1000).map(|_| a.admit(t0) == Fate::Drop).collect();
        let fb: Vec<_> = (0..1000).map(|_| b.admit(t0) == Fate::Drop).collect();
        assert_eq!(fa, fb);
        assert!(fa.iter().any(|d| *d) && fa.iter().any(|d| !*d));
    }
}
