//! The netfilter queue (`-j NFQUEUE`) over netlink: just what `lab netem` needs.
//!
//! The kernel sends each queued packet's id (copy mode "meta": no payload), and
//! the program sends back a verdict, accept or drop, by id and in any order. The
//! messages are built and parsed by pure functions ([`config`], [`verdict`],
//! [`parse`]); [`Socket`] is the netlink socket around them (Linux only).
//!
//! Message layout (include/uapi/linux/netfilter/nfnetlink_queue.h): a netlink
//! header, a `nfgenmsg` (family, version, queue number big-endian), then
//! attributes, each `u16 len, u16 type` and its value, padded to 4 bytes.

/// `NFNL_SUBSYS_QUEUE << 8 | NFQNL_MSG_*`.
const MSG_PACKET: u16 = 3 << 8;
const MSG_VERDICT: u16 = 3 << 8 | 1;
const MSG_CONFIG: u16 = 3 << 8 | 2;

const NLMSG_ERROR: u16 = 2;
const NLM_F_REQUEST: u16 = 1;
const NLM_F_ACK: u16 = 4;

const NFQA_PACKET_HDR: u16 = 1;
const NFQA_VERDICT_HDR: u16 = 2;
const NFQA_CFG_CMD: u16 = 1;
const NFQA_CFG_PARAMS: u16 = 2;
const NFQA_CFG_QUEUE_MAXLEN: u16 = 3;
const NFQA_CFG_MASK: u16 = 4;
const NFQA_CFG_FLAGS: u16 = 5;
/// The attribute type bits (the top two are flags).
const NLA_TYPE_MASK: u16 = 0x3fff;

const CMD_BIND: u8 = 1;
const CMD_UNBIND: u8 = 2;
const COPY_META: u8 = 1;
const CFG_F_FAIL_OPEN: u32 = 1;

const NF_DROP: u32 = 0;
const NF_ACCEPT: u32 = 1;

const NLMSG_HDRLEN: usize = 16;
const NFGENMSG_LEN: usize = 4;

/// A configuration request for a queue.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Config {
    /// Take the queue's packets.
    Bind,
    /// Let go of the queue.
    Unbind,
    /// Send each packet's metadata only, no payload.
    CopyMeta,
    /// How many packets the kernel holds for the program at most.
    MaxLen(u32),
    /// When the queue is full, let packets through instead of dropping them.
    FailOpen,
}

/// What to do with a packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Accept,
    Drop,
}

fn align4(n: usize) -> usize {
    (n + 3) & !3
}

/// A netlink message: header, `nfgenmsg`, attributes.
struct Builder {
    buf: Vec<u8>,
}

impl Builder {
    fn new(kind: u16, flags: u16, seq: u32, queue: u16) -> Self {
        let mut buf = Vec::with_capacity(64);
        buf.extend_from_slice(&0u32.to_ne_bytes()); // length, set by finish
        buf.extend_from_slice(&kind.to_ne_bytes());
        buf.extend_from_slice(&(flags | NLM_F_REQUEST).to_ne_bytes());
        buf.extend_from_slice(&seq.to_ne_bytes());
        buf.extend_from_slice(&0u32.to_ne_bytes()); // port id: the kernel's is 0
        buf.push(0); // AF_UNSPEC
        buf.push(0); // NFNETLINK_V0
        buf.extend_from_slice(&queue.to_be_bytes());
        Builder { buf }
    }

    fn attr(mut self, kind: u16, value: &[u8]) -> Self {
        let len = 4 + value.len();
        self.buf.extend_from_slice(&(len as u16).to_ne_bytes());
        self.buf.extend_from_slice(&kind.to_ne_bytes());
        self.buf.extend_from_slice(value);
        self.buf.resize(align4(self.buf.len()), 0);
        self
    }

    fn finish(mut self) -> Vec<u8> {
        let len = self.buf.len() as u32;
        self.buf[..4].copy_from_slice(&len.to_ne_bytes());
        self.buf
    }
}

/// The configuration message for `queue`, asking the kernel for an ack.
pub fn config(queue: u16, seq: u32, what: Config) -> Vec<u8> {
    let b = Builder::new(MSG_CONFIG, NLM_F_ACK, seq, queue);
    match what {
        // struct nfqnl_msg_config_cmd { u8 command; u8 pad; be16 pf; }
        Config::Bind => b.attr(NFQA_CFG_CMD, &[CMD_BIND, 0, 0, 0]),
        Config::Unbind => b.attr(NFQA_CFG_CMD, &[CMD_UNBIND, 0, 0, 0]),
        // struct nfqnl_msg_config_params { be32 copy_range; u8 copy_mode; } (packed)
        Config::CopyMeta => {
            let mut v = 0u32.to_be_bytes().to_vec();
            v.push(COPY_META);
            b.attr(NFQA_CFG_PARAMS, &v)
        }
        Config::MaxLen(n) => b.attr(NFQA_CFG_QUEUE_MAXLEN, &n.to_be_bytes()),
        Config::FailOpen => b
            .attr(NFQA_CFG_MASK, &CFG_F_FAIL_OPEN.to_be_bytes())
            .attr(NFQA_CFG_FLAGS, &CFG_F_FAIL_OPEN.to_be_bytes()),
    }
    .finish()
}

/// The verdict on packet `id` of `queue`.
pub fn verdict(queue: u16, id: u32, verdict: Verdict) -> Vec<u8> {
    let v = match verdict {
        Verdict::Accept => NF_ACCEPT,
        Verdict::Drop => NF_DROP,
    };
    // struct nfqnl_msg_verdict_hdr { be32 verdict; be32 id; }
    let mut value = v.to_be_bytes().to_vec();
    value.extend_from_slice(&id.to_be_bytes());
    Builder::new(MSG_VERDICT, 0, 0, queue)
        .attr(NFQA_VERDICT_HDR, &value)
        .finish()
}

/// What one datagram from the kernel held.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct Received {
    /// The queued packets' ids, in the order they came.
    pub packets: Vec<u32>,
    /// Acks and errors: (sequence number, errno; 0 is an ack).
    pub acks: Vec<(u32, i32)>,
}

/// Parses a datagram from the kernel; whatever does not parse is skipped.
pub fn parse(mut data: &[u8]) -> Received {
    let mut out = Received::default();
    while data.len() >= NLMSG_HDRLEN {
        let len = u32::from_ne_bytes(data[0..4].try_into().unwrap()) as usize;
        if len < NLMSG_HDRLEN || len > data.len() {
            break;
        }
        let kind = u16::from_ne_bytes(data[4..6].try_into().unwrap());
        let seq = u32::from_ne_bytes(data[8..12].try_into().unwrap());
        let body = &data[NLMSG_HDRLEN..len];
        if kind == NLMSG_ERROR && body.len() >= 4 {
            let errno = i32::from_ne_bytes(body[0..4].try_into().unwrap());
            out.acks.push((seq, -errno));
        } else if kind == MSG_PACKET && body.len() >= NFGENMSG_LEN {
            if let Some(id) = packet_id(&body[NFGENMSG_LEN..]) {
                out.packets.push(id);
            }
        }
        data = &data[align4(len).min(data.len())..];
    }
    out
}

/// The id in a packet message's attributes (`NFQA_PACKET_HDR`, its first be32).
fn packet_id(mut attrs: &[u8]) -> Option<u32> {
    while attrs.len() >= 4 {
        let len = u16::from_ne_bytes(attrs[0..2].try_into().unwrap()) as usize;
        let kind = u16::from_ne_bytes(attrs[2..4].try_into().unwrap()) & NLA_TYPE_MASK;
        if len < 4 || len > attrs.len() {
            return None;
        }
        if kind == NFQA_PACKET_HDR && len >= 8 {
            return Some(u32::from_be_bytes(attrs[4..8].try_into().unwrap()));
        }
        attrs = &attrs[align4(len).min(attrs.len())..];
    }
    None
}

#[cfg(target_os = "linux")]
pub use socket::Socket;

#[cfg(target_os = "linux")]
mod socket {
    use std::io;
    use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
    use std::time::{Duration, Instant};

    use super::{config, parse, verdict, Config, Received, Verdict};

    /// How long the kernel gets to acknowledge a configuration request.
    const ACK_WAIT: Duration = Duration::from_secs(5);

    /// The kernel's netlink address (port id 0).
    fn kernel() -> libc::sockaddr_nl {
        // SAFETY: sockaddr_nl is plain data; all zeroes is a valid value.
        let mut addr: libc::sockaddr_nl = unsafe { std::mem::zeroed() };
        addr.nl_family = libc::AF_NETLINK as libc::sa_family_t;
        addr
    }

    /// A netlink socket bound to one netfilter queue.
    pub struct Socket {
        fd: OwnedFd,
        queue: u16,
        seq: u32,
        buf: Vec<u8>,
    }

    impl Socket {
        /// Opens the socket and takes `queue`'s packets (metadata only; the
        /// kernel holds at most `max_len` of them; fail open when it is full).
        pub fn bind(queue: u16, max_len: u32) -> io::Result<Self> {
            // SAFETY: socket(2) with constant arguments; the fd is owned below.
            let raw = unsafe {
                libc::socket(
                    libc::AF_NETLINK,
                    libc::SOCK_RAW | libc::SOCK_CLOEXEC,
                    libc::NETLINK_NETFILTER,
                )
            };
            if raw < 0 {
                return Err(io::Error::last_os_error());
            }
            // SAFETY: `raw` is a fresh fd nobody else owns.
            let fd = unsafe { OwnedFd::from_raw_fd(raw) };
            // Port id 0 here lets the kernel pick this socket's.
            let addr = kernel();
            // SAFETY: bind(2) with a sockaddr_nl of the right size.
            let rc = unsafe {
                libc::bind(
                    fd.as_raw_fd(),
                    (&addr as *const libc::sockaddr_nl).cast(),
                    std::mem::size_of::<libc::sockaddr_nl>() as libc::socklen_t,
                )
            };
            if rc < 0 {
                return Err(io::Error::last_os_error());
            }
            let mut s = Socket {
                fd,
                queue,
                seq: 0,
                buf: vec![0; 1 << 16],
            };
            // Room for bursts: a packet whose message finds the buffer full is lost.
            s.set_int(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, 8 << 20)
                .or_else(|_| s.set_int(libc::SOL_SOCKET, libc::SO_RCVBUF, 8 << 20))?;
            s.request(Config::Bind)?;
            s.request(Config::CopyMeta)?;
            s.request(Config::MaxLen(max_len))?;
            s.request(Config::FailOpen)?;
            Ok(s)
        }

        fn set_int(&self, level: i32, name: i32, value: i32) -> io::Result<()> {
            // SAFETY: setsockopt(2) with a c_int value of the right size.
            let rc = unsafe {
                libc::setsockopt(
                    self.fd.as_raw_fd(),
                    level,
                    name,
                    (&value as *const i32).cast(),
                    std::mem::size_of::<i32>() as libc::socklen_t,
                )
            };
            if rc < 0 {
                return Err(io::Error::last_os_error());
            }
            Ok(())
        }

        fn send(&self, msg: &[u8]) -> io::Result<()> {
            let addr = kernel();
            // SAFETY: sendto(2) with a valid buffer and a sockaddr_nl of the right size.
            let rc = unsafe {
                libc::sendto(
                    self.fd.as_raw_fd(),
                    msg.as_ptr().cast(),
                    msg.len(),
                    0,
                    (&addr as *const libc::sockaddr_nl).cast(),
                    std::mem::size_of::<libc::sockaddr_nl>() as libc::socklen_t,
                )
            };
            if rc < 0 {
                return Err(io::Error::last_os_error());
            }
            Ok(())
        }

        /// Sends a configuration request and waits up to [`ACK_WAIT`] for its ack.
        /// Packets that arrive meanwhile are let through (they come only while
        /// binding or unbinding).
        fn request(&mut self, what: Config) -> io::Result<()> {
            self.seq += 1;
            let seq = self.seq;
            self.send(&config(self.queue, seq, what))?;
            let deadline = Instant::now() + ACK_WAIT;
            loop {
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    return Err(io::Error::new(
                        io::ErrorKind::TimedOut,
                        format!("the kernel did not answer {what:?} within {ACK_WAIT:?}"),
                    ));
                }
                let got = self.recv(Some(left))?;
                for id in got.packets {
                    self.verdict(id, Verdict::Accept)?;
                }
                if let Some((_, errno)) = got.acks.iter().find(|(s, _)| *s == seq) {
                    if *errno == 0 {
                        return Ok(());
                    }
                    return Err(io::Error::from_raw_os_error(*errno));
                }
            }
        }

        /// Waits up to `timeout` (forever if `None`) for a datagram from the
        /// kernel; an empty [`Received`] if none came or a signal interrupted.
        pub fn recv(&mut self, timeout: Option<Duration>) -> io::Result<Received> {
            let mut pfd = libc::pollfd {
                fd: self.fd.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            let ms = timeout.map_or(-1, |t| {
                t.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32
            });
            // SAFETY: poll(2) on one pollfd.
            let rc = unsafe { libc::poll(&mut pfd, 1, ms) };
            if rc < 0 {
                let e = io::Error::last_os_error();
                return if e.kind() == io::ErrorKind::Interrupted {
                    Ok(Received::default())
                } else {
                    Err(e)
                };
            }
            if rc == 0 {
                return Ok(Received::default());
            }
            // SAFETY: recv(2) into our own buffer of the given length.
            let n = unsafe {
                libc::recv(
                    self.fd.as_raw_fd(),
                    self.buf.as_mut_ptr().cast(),
                    self.buf.len(),
                    libc::MSG_DONTWAIT,
                )
            };
            if n < 0 {
                let e = io::Error::last_os_error();
                return match e.kind() {
                    io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => {
                        Ok(Received::default())
                    }
                    _ => Err(e),
                };
            }
            Ok(parse(&self.buf[..n as usize]))
        }

        pub fn verdict(&self, id: u32, v: Verdict) -> io::Result<()> {
            self.send(&verdict(self.queue, id, v))
        }

        /// Lets go of the queue (packets then bypass it, with `--queue-bypass`).
        pub fn unbind(mut self) -> io::Result<()> {
            self.request(Config::Unbind)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn u16_at(b: &[u8], i: usize) -> u16 {
        u16::from_ne_bytes(b[i..i + 2].try_into().unwrap())
    }

    #[test]
    fn a_verdict_carries_the_queue_the_verdict_and_the_id_big_endian() {
        let m = verdict(7, 0x0102_0304, Verdict::Accept);
        assert_eq!(m.len(), 16 + 4 + 4 + 8);
        assert_eq!(
            u32::from_ne_bytes(m[0..4].try_into().unwrap()),
            m.len() as u32
        );
        assert_eq!(u16_at(&m, 4), 3 << 8 | 1);
        assert_eq!(u16_at(&m, 6), NLM_F_REQUEST);
        assert_eq!(&m[16..20], &[0, 0, 0, 7]);
        assert_eq!(u16_at(&m, 20), 12);
        assert_eq!(u16_at(&m, 22), NFQA_VERDICT_HDR);
        assert_eq!(&m[24..32], &[0, 0, 0, 1, 1, 2, 3, 4]);
        let d = verdict(7, 9, Verdict::Drop);
        assert_eq!(&d[24..28], &[0, 0, 0, 0]);
    }

    #[test]
    fn config_messages_ask_for_an_ack_and_pad_their_attributes() {
        let m = config(1, 42, Config::CopyMeta);
        assert_eq!(u16_at(&m, 6), NLM_F_REQUEST | NLM_F_ACK);
        assert_eq!(u32::from_ne_bytes(m[8..12].try_into().unwrap()), 42);
        // 5 bytes of params, padded to 8.
        assert_eq!(u16_at(&m, 20), 9);
        assert_eq!(m.len(), 16 + 4 + 12);
        assert_eq!(m[28], COPY_META);
        let f = config(1, 43, Config::FailOpen);
        assert_eq!(f.len(), 16 + 4 + 8 + 8);
        assert_eq!(&config(1, 1, Config::Bind)[24..28], &[CMD_BIND, 0, 0, 0]);
    }

    /// A packet message as the kernel sends it (packet header, then another attribute).
    fn packet(id: u32, seq: u32) -> Vec<u8> {
        let mut hdr = id.to_be_bytes().to_vec();
        hdr.extend_from_slice(&[0x08, 0x00, 3]); // hw protocol, hook
        Builder::new(MSG_PACKET, 0, seq, 0)
            .attr(NFQA_PACKET_HDR, &hdr)
            .attr(11, &[1, 2, 3, 4])
            .finish()
    }

    fn ack(seq: u32, errno: i32) -> Vec<u8> {
        let mut m = Vec::new();
        m.extend_from_slice(&36u32.to_ne_bytes());
        m.extend_from_slice(&NLMSG_ERROR.to_ne_bytes());
        m.extend_from_slice(&0u16.to_ne_bytes());
        m.extend_from_slice(&seq.to_ne_bytes());
        m.extend_from_slice(&0u32.to_ne_bytes());
        m.extend_from_slice(&(-errno).to_ne_bytes());
        m.resize(36, 0);
        m
    }

    const EPERM: i32 = 1;

    #[test]
    fn a_datagram_of_several_messages_gives_every_id_and_ack_in_order() {
        let mut d = packet(5, 0);
        d.extend(packet(6, 0));
        d.extend(ack(3, 0));
        d.extend(ack(4, EPERM));
        d.extend(packet(0xdead_beef, 0));
        let got = parse(&d);
        assert_eq!(got.packets, vec![5, 6, 0xdead_beef]);
        assert_eq!(got.acks, vec![(3, 0), (4, EPERM)]);
    }

    #[test]
    fn truncated_or_garbled_datagrams_give_what_parses_and_never_panic() {
        let whole = packet(5, 0);
        for cut in 0..whole.len() {
            let got = parse(&whole[..cut]);
            assert!(got.packets.is_empty(), "cut at {cut}");
        }
        let mut bad = packet(5, 0);
        bad[20] = 2; // attribute length below its header
        assert!(parse(&bad).packets.is_empty());
        let mut huge = packet(5, 0);
        huge[0..4].copy_from_slice(&u32::MAX.to_ne_bytes());
        assert!(parse(&huge).packets.is_empty());
        // Every byte string of a few lengths, from a simple generator.
        let mut x = 1u32;
        for len in 0..200 {
            let junk: Vec<u8> = (0..len)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 17;
                    x ^= x << 5;
                    x as u8
                })
                .collect();
            let _ = parse(&junk);
        }
    }
}
