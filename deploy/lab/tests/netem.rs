//! `lab netem` on a real netfilter queue, in a network namespace this test makes:
//! iptables queues every packet leaving the namespace's loopback to it, and UDP
//! datagrams sent across that loopback show the delay and the loss.
//!
//! It needs root (a network namespace, iptables) and the `ip` and `iptables`
//! commands; without them it says so and checks nothing. CI runs as root.

#![cfg(target_os = "linux")]

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::os::fd::AsRawFd;
use std::process::{Child, ChildStderr, Command, Stdio};
use std::time::{Duration, Instant};

const LAB: &str = env!("CARGO_BIN_EXE_lab");

/// A network namespace with its loopback up; deleted (and its `lab netem`
/// stopped) on drop.
struct Namespace {
    name: String,
    netem: Option<Child>,
}

impl Namespace {
    fn new(tag: &str) -> Self {
        let name = format!("socioform-netem-{tag}-{}", std::process::id());
        let _ = Command::new("ip").args(["netns", "del", &name]).status();
        run("ip", &["netns", "add", &name]);
        let ns = Namespace { name, netem: None };
        ns.exec(&["ip", "link", "set", "lo", "up"]);
        ns.exec(&[
            "iptables",
            "-I",
            "OUTPUT",
            "-o",
            "lo",
            "-j",
            "NFQUEUE",
            "--queue-num",
            "0",
            "--queue-bypass",
        ]);
        ns
    }

    fn exec(&self, cmd: &[&str]) {
        let mut args = vec!["netns", "exec", &self.name];
        args.extend_from_slice(cmd);
        run("ip", &args);
    }

    /// Starts `lab netem` in the namespace and waits until it serves the queue.
    fn start_netem(&mut self, args: &[&str]) -> ChildStderr {
        let mut child = Command::new("ip")
            .args(["netns", "exec", &self.name, LAB, "netem", "--queue", "0"])
            .args(args)
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawning lab netem");
        let mut err = BufReader::new(child.stderr.take().expect("stderr"));
        let mut line = String::new();
        err.read_line(&mut line)
            .expect("reading lab netem's first line");
        assert!(
            line.starts_with("lab netem: queue 0"),
            "lab netem did not start: {line:?}"
        );
        self.netem = Some(child);
        err.into_inner()
    }

    /// SIGTERM to `lab netem`; its last line (the counts) once it has exited.
    fn stop_netem(&mut self, err: ChildStderr) -> String {
        let mut child = self.netem.take().expect("lab netem runs");
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        let status = child.wait().expect("waiting for lab netem");
        let rest: Vec<String> = BufReader::new(err).lines().map_while(Result::ok).collect();
        assert!(status.success(), "lab netem failed: {status:?}: {rest:?}");
        rest.last().cloned().unwrap_or_default()
    }

    /// Runs `f` on a thread that has entered the namespace.
    fn inside<T: Send + 'static>(&self, f: impl FnOnce() -> T + Send + 'static) -> T {
        let path = format!("/run/netns/{}", self.name);
        std::thread::spawn(move || {
            let file = std::fs::File::open(&path).expect("opening the namespace");
            // SAFETY: setns(2) on this thread only, with a namespace file we hold open.
            let rc = unsafe { libc::setns(file.as_raw_fd(), libc::CLONE_NEWNET) };
            assert_eq!(rc, 0, "setns: {}", std::io::Error::last_os_error());
            f()
        })
        .join()
        .expect("the thread in the namespace panicked")
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        if let Some(mut child) = self.netem.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
        let _ = Command::new("ip")
            .args(["netns", "del", &self.name])
            .status();
    }
}

fn run(cmd: &str, args: &[&str]) {
    let status = Command::new(cmd).args(args).status();
    assert!(
        status.as_ref().is_ok_and(|s| s.success()),
        "{cmd} {args:?}: {status:?}"
    );
}

/// Root, and the commands this test drives.
fn can_run() -> bool {
    // SAFETY: geteuid(2) has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    let have = |c: &str| Command::new(c).arg("--version").output().is_ok();
    if !(root && have("ip") && have("iptables")) {
        eprintln!("skipped: lab netem's test needs root, ip and iptables (root: {root})");
        return false;
    }
    true
}

fn pair() -> (UdpSocket, UdpSocket) {
    let a = UdpSocket::bind("127.0.0.1:0").expect("bind a");
    let b = UdpSocket::bind("127.0.0.1:0").expect("bind b");
    a.connect(b.local_addr().unwrap()).expect("connect");
    (a, b)
}

#[test]
fn every_datagram_arrives_no_sooner_than_the_delay_and_in_order() {
    if !can_run() {
        return;
    }
    let mut ns = Namespace::new("delay");
    let err = ns.start_netem(&["--delay-ms", "100", "--loss", "0"]);
    let delays = ns.inside(|| {
        let (a, b) = pair();
        b.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let mut out = Vec::new();
        for i in 0..10u8 {
            let sent = Instant::now();
            a.send(&[i]).expect("send");
            let mut buf = [0u8; 8];
            let n = b
                .recv(&mut buf)
                .expect("the datagram did not arrive within 10 s");
            out.push((buf[..n].to_vec(), sent.elapsed()));
        }
        out
    });
    let last = ns.stop_netem(err);
    for (i, (payload, delay)) in delays.iter().enumerate() {
        assert_eq!(payload, &vec![i as u8], "out of order");
        assert!(
            *delay >= Duration::from_millis(100),
            "datagram {i} arrived after {delay:?}, before the 100 ms delay"
        );
    }
    assert!(
        last.contains("10 packets seen, 0 dropped, 10 passed"),
        "{last}"
    );
}

#[test]
fn about_the_asked_share_is_dropped_and_every_other_datagram_arrives() {
    if !can_run() {
        return;
    }
    let mut ns = Namespace::new("loss");
    let err = ns.start_netem(&["--delay-ms", "0", "--loss", "0.3", "--seed", "9"]);
    let sent = 2000u32;
    // A socket stays in the namespace it was made in, wherever it is used.
    let b = ns.inside(move || {
        let (a, b) = pair();
        // Room for every datagram, so none is lost to a full buffer.
        let size: libc::c_int = 16 << 20;
        // SAFETY: setsockopt(2) with a c_int option value of the right size.
        let rc = unsafe {
            libc::setsockopt(
                b.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVBUFFORCE,
                (&size as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        assert_eq!(rc, 0, "SO_RCVBUFFORCE: {}", std::io::Error::last_os_error());
        for i in 0..sent {
            a.send(&i.to_le_bytes()).expect("send");
        }
        b
    });
    // lab netem lets every held datagram through before it exits.
    let last = ns.stop_netem(err);
    b.set_nonblocking(true).unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 8];
    while let Ok(n) = b.recv(&mut buf) {
        assert_eq!(n, 4);
        got.push(u32::from_le_bytes(buf[..4].try_into().unwrap()));
    }
    let counts: Vec<u64> = last
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|s| s.parse().ok())
        .collect();
    let [seen, dropped, passed] = counts[..] else {
        panic!("no counts in {last:?}")
    };
    assert_eq!(seen, u64::from(sent), "{last}");
    assert_eq!(seen, dropped + passed, "{last}");
    let share = dropped as f64 / seen as f64;
    assert!((share - 0.3).abs() < 0.04, "dropped {share}: {last}");
    assert_eq!(
        got.len() as u64,
        passed,
        "every datagram let through arrives"
    );
    assert!(got.windows(2).all(|w| w[0] < w[1]), "out of order");
}
