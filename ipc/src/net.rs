//! The transport across hosts: Zenoh in peer mode over TCP, behind the same
//! [`Mailbox`](crate::bus::Mailbox) and [`Outbox`](crate::bus::Outbox) as iceoryx2.
//!
//! A run that spans hosts carries a [`NetPlan`] in every launch spec: the host of every
//! endpoint, and where each host's processes listen. Two endpoints on one host talk over
//! iceoryx2 as in a one-host run; two on different hosts over Zenoh:
//!
//! - every process with a peer on another host opens one Zenoh session: peer mode, multicast
//!   scouting and gossip off, listening on exactly its own endpoint (`tcp/ADDR:BASE+SLOT`,
//!   slot `i` for node `i`, `n` for the plant, `n + 1` for the orchestrator) and connecting
//!   to exactly the remote peers it talks to whose slot is higher than its own (so every pair
//!   is dialled once, towards the orchestrator, which starts first); a dial to a peer that
//!   is not up yet is retried in the background;
//! - every key is under the run's namespace (`secest/<run id>`): two runs never see each
//!   other's keys even if their processes were connected;
//! - a frame from `a` to `b` is put on `inbox/<b>/<a>`, with congestion control `Block`
//!   (lockstep allows no loss), express (not batched), as 8 bytes of a per-link sequence
//!   number (little-endian, from 0) followed by the frame's bytes, unchanged;
//! - `b`'s subscriber on `inbox/<b>/*` (a callback on Zenoh's thread) checks the sequence
//!   number (a gap is a frame the network lost: Zenoh cannot tell a sender whether a message
//!   arrived), appends the frame to the mailbox's queue and rings `b`'s own doorbell as the
//!   sender would have over iceoryx2, so a driver's wait is one code path for both.
//!
//! The queue is bounded by what the iceoryx2 inbox of the same endpoint holds, and a payload
//! by twice the longest frame any sender can send there (plus a kilobyte): beyond that a
//! payload is dropped and counted with the gaps, so a flooding peer costs memory only up to
//! those bounds.

use crate::bus::{BusError, Doorbells, Ring};
use crate::wire::Endpoint;
use serde::{Deserialize, Serialize};
use std::cell::Cell;
use std::collections::VecDeque;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

fn zerr<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> BusError + '_ {
    move |e| BusError::Net(format!("{what}: {e}"))
}

/// Where every process of a run spanning hosts is, and where each host's processes listen:
/// part of every launch spec of such a run. Its strings are decoded in place, as the launch
/// spec's (`wire::string_in_place`: a claimed length is never allocated before it is checked).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetPlan {
    /// The run's Zenoh namespace: every key of the run is under it.
    #[serde(deserialize_with = "crate::wire::string_in_place")]
    pub namespace: String,
    /// The host (an index into `hosts`) of every endpoint, by [`slot`].
    pub host_of: Vec<u16>,
    /// Per host: where its processes listen.
    pub hosts: Vec<HostAddr>,
    /// Deadline timing only (the hosts file's `frames = "udp"`): frames from a node to a
    /// node on another host travel as UDP datagrams, best effort, one frame per datagram
    /// (see `Datagram` in this module); everything else stays on Zenoh over TCP.
    pub datagrams: bool,
}

/// The IP address a host's processes listen on, and the base port (the process of slot `s`
/// listens on `base_port + s`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct HostAddr {
    #[serde(deserialize_with = "crate::wire::string_in_place")]
    pub addr: String,
    pub base_port: u16,
}

/// The slot of an endpoint in a run of `nodes` nodes: node `i` is `i`, the plant `nodes`, the
/// orchestrator `nodes + 1`.
pub fn slot(e: Endpoint, nodes: usize) -> usize {
    match e {
        Endpoint::Node(i) => i as usize,
        Endpoint::Plant => nodes,
        Endpoint::Orchestrator => nodes + 1,
    }
}

/// The endpoint of a slot (the inverse of [`slot`]).
pub fn endpoint_of(s: usize, nodes: usize) -> Endpoint {
    if s < nodes {
        Endpoint::Node(s as u32)
    } else if s == nodes {
        Endpoint::Plant
    } else {
        Endpoint::Orchestrator
    }
}

/// An endpoint's name in a key: `node-3`, `plant`, `orchestrator`.
fn key_name(e: Endpoint) -> String {
    match e {
        Endpoint::Node(i) => format!("node-{i}"),
        Endpoint::Plant => "plant".into(),
        Endpoint::Orchestrator => "orchestrator".into(),
    }
}

fn parse_key_name(s: &str) -> Option<Endpoint> {
    match s {
        "plant" => Some(Endpoint::Plant),
        "orchestrator" => Some(Endpoint::Orchestrator),
        _ => s
            .strip_prefix("node-")
            .and_then(|i| i.parse::<u32>().ok())
            .map(Endpoint::Node),
    }
}

impl NetPlan {
    /// How many nodes the run has.
    pub fn nodes(&self) -> usize {
        self.host_of.len().saturating_sub(2)
    }

    /// The host of `e` (host 0 for an endpoint the plan does not know).
    pub fn host(&self, e: Endpoint) -> usize {
        self.host_of
            .get(slot(e, self.nodes()))
            .map_or(0, |&h| h as usize)
    }

    /// Whether `a` and `b` are on one host (and so talk over iceoryx2).
    pub fn same_host(&self, a: Endpoint, b: Endpoint) -> bool {
        self.host(a) == self.host(b)
    }

    /// The address and port `e` listens on (TCP for Zenoh; the same port over UDP for
    /// datagrams).
    pub fn socket_addr(&self, e: Endpoint) -> Result<SocketAddr, BusError> {
        let s = slot(e, self.nodes());
        let HostAddr {
            addr,
            base_port: base,
        } = self
            .hosts
            .get(self.host(e))
            .ok_or_else(|| BusError::Net(format!("the plan has no host for {e}")))?;
        let port = (*base as usize)
            .checked_add(s)
            .filter(|&p| p <= u16::MAX as usize)
            .ok_or_else(|| BusError::Net(format!("{e}: port {base} + {s} is out of range")))?;
        let ip: IpAddr = addr
            .parse()
            .map_err(|_| BusError::Net(format!("{e}: {addr:?} is not an IP address")))?;
        Ok(SocketAddr::new(ip, port as u16))
    }

    /// The Zenoh endpoint `e` listens on.
    pub fn locator(&self, e: Endpoint) -> Result<String, BusError> {
        Ok(format!("tcp/{}", self.socket_addr(e)?))
    }

    /// Whether frames from `from` to `to` travel as datagrams: both nodes, on different
    /// hosts, in a plan with [`datagrams`](Self::datagrams).
    pub fn datagram_link(&self, from: Endpoint, to: Endpoint) -> bool {
        self.datagrams
            && matches!(from, Endpoint::Node(_))
            && matches!(to, Endpoint::Node(_))
            && !self.same_host(from, to)
    }

    /// The run's tag in every datagram: the first 8 bytes of BLAKE3 of the namespace, so a
    /// datagram of another run (or anything else) sent to this port is ignored.
    fn tag(&self) -> [u8; 8] {
        let mut t = [0u8; 8];
        t.copy_from_slice(&blake3::hash(self.namespace.as_bytes()).as_bytes()[..8]);
        t
    }
}

/// A process's Zenoh session (and, with [`NetPlan::datagrams`], a node's datagram sockets).
pub struct Net {
    session: zenoh::Session,
    plan: Arc<NetPlan>,
    udp: Option<Udp>,
}

/// A node's datagram sockets: `recv` bound to its own address and port (UDP), `send` to its
/// host's address and a port of the kernel's choice, non-blocking (a datagram that does not
/// fit the socket's buffer is dropped, as congestion control `Drop` would).
struct Udp {
    recv: UdpSocket,
    send: Arc<UdpSocket>,
}

impl Net {
    /// Opens `me`'s session: listens on its own endpoint and dials the peers of `peers` on
    /// other hosts whose slot is above its own. `None` when no peer is on another host (the
    /// process then uses iceoryx2 only).
    pub fn open(
        plan: &NetPlan,
        me: Endpoint,
        peers: &[Endpoint],
    ) -> Result<Option<Self>, BusError> {
        let remote: Vec<Endpoint> = peers
            .iter()
            .copied()
            .filter(|&p| !plan.same_host(me, p))
            .collect();
        if remote.is_empty() {
            return Ok(None);
        }
        let n = plan.nodes();
        let mine = slot(me, n);
        let mut dial = Vec::new();
        for p in remote.iter().filter(|&&p| slot(p, n) > mine) {
            dial.push(plan.locator(*p)?);
        }
        let listen = plan.locator(me)?;
        let json = |v: &Vec<String>| {
            format!(
                "[{}]",
                v.iter()
                    .map(|s| format!("\"{s}\""))
                    .collect::<Vec<_>>()
                    .join(",")
            )
        };
        let mut cfg = zenoh::Config::default();
        let settings = [
            ("mode", "\"peer\"".to_string()),
            ("listen/endpoints", json(&vec![listen.clone()])),
            ("connect/endpoints", json(&dial)),
            ("scouting/multicast/enabled", "false".into()),
            ("scouting/gossip/enabled", "false".into()),
            ("namespace", format!("\"{}\"", plan.namespace)),
            // Peers start in any order: retry a dial soon, and often.
            (
                "connect/retry",
                "{period_init_ms: 10, period_max_ms: 200, period_increase_factor: 2.0}".into(),
            ),
            // Return at once: an outbox holds its frames until the recipient's subscriber is
            // known, so nothing waits for the dials to complete here.
            ("open/return_conditions/connect_scouted", "false".into()),
        ];
        for (k, v) in &settings {
            cfg.insert_json5(k, v)
                .map_err(zerr(&format!("config {k} = {v}")))?;
        }
        // Zenoh starts its runtime from `ZENOH_RUNTIME` on first use and panics on a value
        // it cannot parse: that is user input, so it becomes an error naming the variable.
        let session = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
            zenoh::open(cfg).wait()
        }))
            .map_err(|_| {
                BusError::Net(format!(
                    "Zenoh could not start its runtime: is ZENOH_RUNTIME ({:?}) valid? (unset it for the default)",
                    std::env::var("ZENOH_RUNTIME").unwrap_or_default()
                ))
            })?
            .map_err(zerr(&format!("opening a session listening on {listen}")))?;
        let udp = if plan.datagrams
            && remote
                .iter()
                .any(|&p| plan.datagram_link(me, p) || plan.datagram_link(p, me))
        {
            Some(Udp::bind(plan, me)?)
        } else {
            None
        };
        Ok(Some(Self {
            session,
            plan: Arc::new(plan.clone()),
            udp,
        }))
    }

    pub fn plan(&self) -> &NetPlan {
        &self.plan
    }

    /// `me`'s inbox over Zenoh: frames of at most `max_len` bytes, at most `cap` waiting.
    pub(crate) fn inbox(
        &self,
        me: Endpoint,
        bells: Arc<Doorbells>,
        cap: usize,
        max_len: usize,
    ) -> Result<NetInbox, BusError> {
        let nodes = self.plan.nodes();
        let queue = Arc::new(Queue {
            inner: Mutex::new(QueueInner {
                frames: VecDeque::new(),
                next_seq: vec![0; nodes + 2],
            }),
            lost: AtomicU64::new(0),
        });
        let q = queue.clone();
        let rx_bells = bells.clone();
        let limit = max_len.saturating_mul(2).saturating_add(1024);
        let key = format!("inbox/{}/*", key_name(me));
        let sub = self
            .session
            .declare_subscriber(&key)
            .callback(move |sample| {
                let from = sample
                    .key_expr()
                    .as_str()
                    .rsplit('/')
                    .next()
                    .and_then(parse_key_name)
                    .filter(|&e| slot(e, nodes) < nodes + 2);
                let bytes = sample.payload().to_bytes();
                let ring = from.map_or(Ring::Always, |f| Ring::between(f, me));
                if q.push(from.map(|f| slot(f, nodes)), &bytes, cap, limit, true) {
                    bells.ring(me, ring);
                }
            })
            .wait()
            .map_err(zerr(&format!("subscribing to {key}")))?;
        let stop = Arc::new(AtomicBool::new(false));
        if let Some(udp) = &self.udp {
            let sock = udp
                .recv
                .try_clone()
                .map_err(|e| BusError::Net(format!("the datagram socket of {me}: {e}")))?;
            let rx = DatagramRx {
                sock,
                tag: self.plan.tag(),
                me,
                nodes,
                queue: queue.clone(),
                bells: rx_bells,
                cap,
                limit,
                stop: stop.clone(),
            };
            std::thread::Builder::new()
                .name("secest-udp-rx".into())
                .spawn(move || rx.run())
                .map_err(|e| BusError::Net(format!("starting {me}'s datagram receiver: {e}")))?;
        }
        Ok(NetInbox {
            queue,
            stop,
            _sub: sub,
            _session: self.session.clone(),
        })
    }

    /// A sender from `from` into `to`'s inbox over Zenoh, or as datagrams when the plan says
    /// so for this link ([`NetPlan::datagram_link`]).
    pub(crate) fn outbox(&self, from: Endpoint, to: Endpoint) -> Result<NetOut, BusError> {
        if let (true, Some(udp)) = (self.plan.datagram_link(from, to), &self.udp) {
            let mut head = [0u8; DATAGRAM_HEAD];
            head[..8].copy_from_slice(&self.plan.tag());
            head[8..12].copy_from_slice(&(slot(from, self.plan.nodes()) as u32).to_le_bytes());
            return Ok(NetOut {
                link: OutLink::Datagram(Datagram {
                    socket: udp.send.clone(),
                    to: self.plan.socket_addr(to)?,
                    head,
                }),
                seq: Cell::new(0),
            });
        }
        let key = format!("inbox/{}/{}", key_name(to), key_name(from));
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(zerr(&format!("declaring a publisher on {key}")))?;
        Ok(NetOut {
            link: OutLink::Zenoh {
                publisher,
                _session: self.session.clone(),
            },
            seq: Cell::new(0),
        })
    }
}

/// A datagram's head: the run's tag (8 bytes), the sender's slot (u32, little-endian); then
/// the link's sequence number (u64, little-endian) and the frame's bytes, unchanged.
const DATAGRAM_HEAD: usize = 12;

/// The most a datagram may carry (IPv4's UDP payload limit; the kernel fragments above the
/// interface's MTU, and a lost fragment loses the datagram).
const DATAGRAM_MAX: usize = 65_507;

impl Udp {
    fn bind(plan: &NetPlan, me: Endpoint) -> Result<Self, BusError> {
        let at = plan.socket_addr(me)?;
        let recv = UdpSocket::bind(at)
            .map_err(|e| BusError::Net(format!("{me}: binding udp/{at} for datagrams: {e}")))?;
        // A short timeout, so that the receiving thread sees its inbox dropped.
        recv.set_read_timeout(Some(Duration::from_millis(50)))
            .map_err(|e| BusError::Net(format!("{me}: udp/{at}: {e}")))?;
        let send = UdpSocket::bind(SocketAddr::new(at.ip(), 0)).map_err(|e| {
            BusError::Net(format!("{me}: binding a UDP socket on {}: {e}", at.ip()))
        })?;
        send.set_nonblocking(true)
            .map_err(|e| BusError::Net(format!("{me}: UDP on {}: {e}", at.ip())))?;
        Ok(Self {
            recv,
            send: Arc::new(send),
        })
    }
}

/// A node's receiving thread for datagrams: checks the head (this run's tag, a node's slot
/// other than its own), queues the frame as the Zenoh subscriber does and rings the doorbell;
/// ignores anything else. Ends when its inbox is dropped.
struct DatagramRx {
    sock: UdpSocket,
    tag: [u8; 8],
    me: Endpoint,
    nodes: usize,
    queue: Arc<Queue>,
    bells: Arc<Doorbells>,
    cap: usize,
    limit: usize,
    stop: Arc<AtomicBool>,
}

impl DatagramRx {
    fn run(self) {
        let mine = slot(self.me, self.nodes);
        let mut buf = vec![0u8; DATAGRAM_MAX + 1];
        while !self.stop.load(Relaxed) {
            let n = match self.sock.recv(&mut buf) {
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    continue
                }
                Err(_) => {
                    std::thread::sleep(Duration::from_millis(1));
                    continue;
                }
            };
            let Some(d) = buf.get(..n) else { continue };
            let (Some(tag), Some(from), Some(payload)) =
                (d.get(..8), d.get(8..DATAGRAM_HEAD), d.get(DATAGRAM_HEAD..))
            else {
                continue;
            };
            let mut f = [0u8; 4];
            f.copy_from_slice(from);
            let from = u32::from_le_bytes(f) as usize;
            if tag != self.tag || from >= self.nodes || from == mine {
                continue;
            }
            // Gaps are not counted: over UDP a frame the network lost is that round's
            // erasure, which the node counts per link (and datagrams may come out of order).
            if self
                .queue
                .push(Some(from), payload, self.cap, self.limit, false)
            {
                self.bells.ring(
                    self.me,
                    Ring::between(endpoint_of(from, self.nodes), self.me),
                );
            }
        }
    }
}

struct QueueInner {
    frames: VecDeque<Vec<u8>>,
    /// The next sequence number expected from each sender, by slot.
    next_seq: Vec<u64>,
}

/// What the subscriber's callback fills and the owner drains.
struct Queue {
    inner: Mutex<QueueInner>,
    /// Frames the network lost (sequence gaps) or this inbox dropped (full, oversized,
    /// without a sequence number).
    lost: AtomicU64,
}

impl Queue {
    /// Takes one payload (sequence number, then frame) from the sender of slot `from`;
    /// whether a frame was queued.
    /// `gaps`: count sequence gaps as losses (Zenoh over TCP, where only the receiver can
    /// know; not for datagrams).
    fn push(
        &self,
        from: Option<usize>,
        payload: &[u8],
        cap: usize,
        limit: usize,
        gaps: bool,
    ) -> bool {
        let (Some(head), Some(frame)) = (payload.get(..8), payload.get(8..)) else {
            self.lost.fetch_add(1, Relaxed);
            return false;
        };
        let mut seq = [0u8; 8];
        seq.copy_from_slice(head);
        let seq = u64::from_le_bytes(seq);
        let Ok(mut q) = self.inner.lock() else {
            return false;
        };
        if let Some(next) = from.and_then(|s| q.next_seq.get_mut(s)) {
            if gaps && seq > *next {
                self.lost.fetch_add(seq - *next, Relaxed);
            }
            *next = (*next).max(seq.saturating_add(1));
        }
        if q.frames.len() >= cap || frame.len() > limit {
            self.lost.fetch_add(1, Relaxed);
            return false;
        }
        q.frames.push_back(frame.to_vec());
        true
    }
}

/// The Zenoh half of a mailbox.
pub(crate) struct NetInbox {
    queue: Arc<Queue>,
    /// Tells the datagram receiver (if any) to end.
    stop: Arc<AtomicBool>,
    _sub: zenoh::pubsub::Subscriber<()>,
    _session: zenoh::Session,
}

impl Drop for NetInbox {
    fn drop(&mut self) {
        self.stop.store(true, Relaxed);
    }
}

impl NetInbox {
    /// Hands every queued frame to `f`; returns how many there were.
    pub(crate) fn drain(&self, f: &mut impl FnMut(&[u8])) -> usize {
        let frames = match self.queue.inner.lock() {
            Ok(mut q) => std::mem::take(&mut q.frames),
            Err(_) => return 0,
        };
        for b in &frames {
            f(b);
        }
        frames.len()
    }

    pub(crate) fn lost(&self) -> u64 {
        self.queue.lost.load(Relaxed)
    }
}

/// The Zenoh half of an outbox.
pub(crate) struct NetOut {
    link: OutLink,
    seq: Cell<u64>,
}

enum OutLink {
    /// Zenoh, congestion control `Block`: nothing is dropped.
    Zenoh {
        publisher: zenoh::pubsub::Publisher<'static>,
        _session: zenoh::Session,
    },
    /// Datagrams, best effort.
    Datagram(Datagram),
}

/// Frames from a node to a node on another host as UDP datagrams: one frame per datagram
/// (never batched), so a datagram lost on the wire is exactly one lost frame; nothing is
/// retransmitted, and a datagram the sending socket has no room for is dropped.
pub(crate) struct Datagram {
    socket: Arc<UdpSocket>,
    to: SocketAddr,
    head: [u8; DATAGRAM_HEAD],
}

impl NetOut {
    /// Puts one frame: over Zenoh blocking while the link is congested (nothing is dropped);
    /// as a datagram at once (what the network or a full socket buffer drops is lost: the
    /// receiver's round closes without it). A frame too long for a datagram is an error.
    pub(crate) fn send(&self, bytes: &[u8]) -> Result<(), BusError> {
        let mut payload = Vec::with_capacity(bytes.len() + 8 + DATAGRAM_HEAD);
        match &self.link {
            OutLink::Zenoh { publisher, .. } => {
                payload.extend_from_slice(&self.seq.get().to_le_bytes());
                payload.extend_from_slice(bytes);
                publisher
                    .put(payload)
                    .wait()
                    .map_err(zerr(&format!("putting on {}", publisher.key_expr())))?;
            }
            OutLink::Datagram(d) => {
                payload.extend_from_slice(&d.head);
                payload.extend_from_slice(&self.seq.get().to_le_bytes());
                payload.extend_from_slice(bytes);
                if payload.len() > DATAGRAM_MAX {
                    return Err(BusError::Net(format!(
                        "a frame of {} bytes does not fit a UDP datagram to {} (at most {} bytes): leave out frames = \"udp\" for this scenario",
                        bytes.len(),
                        d.to,
                        DATAGRAM_MAX - DATAGRAM_HEAD - 8
                    )));
                }
                // Best effort: an error (no buffer space, no route) is a frame the network
                // did not carry.
                let _ = d.socket.send_to(&payload, d.to);
            }
        }
        self.seq.set(self.seq.get() + 1);
        Ok(())
    }

    /// Whether the recipient's subscriber is known to this session (a datagram link has no
    /// connection: always; what is sent before the recipient listens is lost).
    pub(crate) fn connected(&self) -> bool {
        match &self.link {
            OutLink::Zenoh { publisher, .. } => publisher
                .matching_status()
                .wait()
                .is_ok_and(|m| m.matching()),
            OutLink::Datagram(_) => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn host(addr: &str, base_port: u16) -> HostAddr {
        HostAddr {
            addr: addr.into(),
            base_port,
        }
    }

    #[test]
    fn slots_and_keys_round_trip() {
        for e in [
            Endpoint::Node(0),
            Endpoint::Node(4),
            Endpoint::Plant,
            Endpoint::Orchestrator,
        ] {
            assert_eq!(endpoint_of(slot(e, 5), 5), e);
            assert_eq!(parse_key_name(&key_name(e)), Some(e));
        }
        assert_eq!(parse_key_name("node-x"), None);
        assert_eq!(parse_key_name(""), None);
    }

    #[test]
    fn locators_are_base_plus_slot() {
        let plan = NetPlan {
            namespace: "secest/1".into(),
            host_of: vec![0, 1, 1, 0, 0],
            hosts: vec![host("10.0.0.1", 7000), host("::1", 8000)],
            datagrams: false,
        };
        assert_eq!(plan.nodes(), 3);
        assert_eq!(
            plan.locator(Endpoint::Node(0)).ok().as_deref(),
            Some("tcp/10.0.0.1:7000")
        );
        assert_eq!(
            plan.locator(Endpoint::Node(2)).ok().as_deref(),
            Some("tcp/[::1]:8002")
        );
        assert_eq!(
            plan.locator(Endpoint::Orchestrator).ok().as_deref(),
            Some("tcp/10.0.0.1:7004")
        );
        assert!(plan.same_host(Endpoint::Plant, Endpoint::Orchestrator));
        assert!(!plan.same_host(Endpoint::Node(1), Endpoint::Orchestrator));
    }

    /// Two runs whose sessions are connected (a process of run B dials run A's) still never
    /// see each other: every key is under the run's namespace. The control: a process of
    /// run A itself, connected the same way, reaches the same inbox.
    #[test]
    fn runs_never_see_each_other_even_when_connected() {
        let base = 30_000 + (std::process::id() % 500) as u16 * 60;
        let dir = std::env::temp_dir().join(format!("secest-ns-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        let bells =
            Doorbells::create(&dir.join(Doorbells::FILE), 2).unwrap_or_else(|e| panic!("{e}"));
        // Two nodes, node 0 on host 0 and node 1 on host 1, both on loopback.
        let plan = |ns: &str, base0: u16| NetPlan {
            namespace: ns.into(),
            host_of: vec![0, 1, 0, 0],
            hosts: vec![host("127.0.0.1", base0), host("127.0.0.1", base + 10)],
            datagrams: false,
        };
        let open = |p: &NetPlan, me: Endpoint| {
            Net::open(p, me, &[Endpoint::Node(0), Endpoint::Node(1)])
                .unwrap_or_else(|e| panic!("{e}"))
                .unwrap_or_else(|| panic!("a remote peer"))
        };
        // Run A's node 1 (listens on base + 11, dials no one: node 0's slot is lower).
        let a1 = open(&plan("secest/a", base), Endpoint::Node(1));
        let inbox = a1
            .inbox(Endpoint::Node(1), bells.clone(), 64, 64)
            .unwrap_or_else(|e| panic!("{e}"));
        let wait_for = |what: &str, f: &dyn Fn() -> bool| {
            let start = std::time::Instant::now();
            while !f() {
                assert!(start.elapsed().as_secs() < 20, "watchdog: {what}");
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
        };
        // The control: run A's node 0 dials it and reaches its inbox.
        let a0 = open(&plan("secest/a", base), Endpoint::Node(0));
        let same = a0
            .outbox(Endpoint::Node(0), Endpoint::Node(1))
            .unwrap_or_else(|e| panic!("{e}"));
        wait_for("the same run's outbox connects", &|| same.connected());
        // Run B's node 0 (listening elsewhere) dials run A's node 1 too.
        let b0 = open(&plan("secest/b", base + 5), Endpoint::Node(0));
        let other = b0
            .outbox(Endpoint::Node(0), Endpoint::Node(1))
            .unwrap_or_else(|e| panic!("{e}"));
        // Not vacuous: the two runs' sessions are connected.
        let a1_id = a1.session.zid();
        wait_for("run B's session connects to run A's", &|| {
            b0.session.info().peers_zid().wait().any(|z| z == a1_id)
        });
        let got = std::cell::RefCell::new(Vec::new());
        let drained = || {
            inbox.drain(&mut |b: &[u8]| got.borrow_mut().push(b.to_vec()));
            got.borrow().len()
        };
        for round in 0..20u8 {
            other.send(&[b'b', round]).unwrap_or_else(|e| panic!("{e}"));
            same.send(&[b'a', round]).unwrap_or_else(|e| panic!("{e}"));
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        wait_for("run A's 20 frames arrive", &|| drained() >= 20);
        std::thread::sleep(std::time::Duration::from_millis(100));
        drained();
        assert!(!other.connected(), "run B sees run A's subscriber");
        let got = got.into_inner();
        assert_eq!(got.len(), 20, "run B's frames reached run A");
        assert!(got.iter().all(|b| b[0] == b'a'));
        assert_eq!(inbox.lost(), 0);
        drop((inbox, same, other, a0, a1, b0));
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// With `datagrams`, a node's frames to a node on another host are UDP datagrams, one per
    /// frame, which the recipient queues as the Zenoh ones; a datagram of another run (another
    /// tag), from a non-node slot or claiming to come from the recipient itself is ignored;
    /// the orchestrator's frames still go over Zenoh.
    #[test]
    fn datagrams_carry_node_frames_and_ignore_strangers() {
        let base = 30_000 + (std::process::id() % 500) as u16 * 60 + 30;
        let dir = std::env::temp_dir().join(format!("secest-dg-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        let bells =
            Doorbells::create(&dir.join(Doorbells::FILE), 2).unwrap_or_else(|e| panic!("{e}"));
        let plan = NetPlan {
            namespace: "secest/dg".into(),
            host_of: vec![0, 1, 0, 0],
            hosts: vec![host("127.0.0.1", base), host("127.0.0.1", base + 10)],
            datagrams: true,
        };
        let peers = [Endpoint::Node(0), Endpoint::Node(1), Endpoint::Orchestrator];
        let open = |me: Endpoint| {
            Net::open(&plan, me, &peers)
                .unwrap_or_else(|e| panic!("{e}"))
                .unwrap_or_else(|| panic!("a remote peer"))
        };
        let n1 = open(Endpoint::Node(1));
        assert!(n1.udp.is_some());
        let inbox = n1
            .inbox(Endpoint::Node(1), bells.clone(), 64, 64)
            .unwrap_or_else(|e| panic!("{e}"));
        let n0 = open(Endpoint::Node(0));
        let out = n0
            .outbox(Endpoint::Node(0), Endpoint::Node(1))
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(matches!(out.link, OutLink::Datagram(_)));
        assert!(out.connected());
        let orch = open(Endpoint::Orchestrator);
        assert!(orch.udp.is_none(), "the orchestrator sends no datagrams");
        let control = orch
            .outbox(Endpoint::Orchestrator, Endpoint::Node(1))
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(matches!(control.link, OutLink::Zenoh { .. }));
        // Strangers, sent straight to node 1's port.
        let to = plan
            .socket_addr(Endpoint::Node(1))
            .unwrap_or_else(|e| panic!("{e}"));
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("{e}"));
        let mut other = NetPlan {
            namespace: "secest/other".into(),
            ..plan.clone()
        }
        .tag()
        .to_vec();
        other.extend_from_slice(&0u32.to_le_bytes());
        let mut own = plan.tag().to_vec();
        own.extend_from_slice(&1u32.to_le_bytes());
        let mut orchestrator = plan.tag().to_vec();
        orchestrator.extend_from_slice(&3u32.to_le_bytes());
        for head in [&other, &own, &orchestrator] {
            let d = [&head[..], &0u64.to_le_bytes(), b"x?"].concat();
            raw.send_to(&d, to).unwrap_or_else(|e| panic!("{e}"));
        }
        raw.send_to(b"short", to).unwrap_or_else(|e| panic!("{e}"));
        for round in 0..20u8 {
            out.send(&[b'a', round]).unwrap_or_else(|e| panic!("{e}"));
        }
        let got = std::cell::RefCell::new(Vec::new());
        let start = std::time::Instant::now();
        while got.borrow().len() < 20 {
            assert!(
                start.elapsed().as_secs() < 20,
                "watchdog: {:?}",
                got.borrow()
            );
            inbox.drain(&mut |b: &[u8]| got.borrow_mut().push(b.to_vec()));
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
        inbox.drain(&mut |b: &[u8]| got.borrow_mut().push(b.to_vec()));
        let got = got.into_inner();
        assert_eq!(got.len(), 20, "{got:?}");
        assert!(got.iter().enumerate().all(|(i, b)| b == &[b'a', i as u8]));
        assert_eq!(inbox.lost(), 0);
        // Too long for a datagram: an error that names the way out.
        let e = out
            .send(&vec![0; DATAGRAM_MAX])
            .err()
            .unwrap_or_else(|| panic!("an oversized datagram was sent"));
        assert!(e.to_string().contains("does not fit a UDP datagram"), "{e}");
        drop((inbox, out, control, n0, n1, orch));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_receiver_counts_gaps_and_bounds_its_queue() {
        let q = Queue {
            inner: Mutex::new(QueueInner {
                frames: VecDeque::new(),
                next_seq: vec![0; 3],
            }),
            lost: AtomicU64::new(0),
        };
        let p = |seq: u64, body: &[u8]| [&seq.to_le_bytes()[..], body].concat();
        assert!(q.push(Some(0), &p(0, b"a"), 3, 10, true));
        assert!(
            q.push(Some(0), &p(3, b"b"), 3, 10, true),
            "two frames went missing"
        );
        assert_eq!(q.lost.load(Relaxed), 2);
        assert!(
            q.push(Some(1), &p(0, b"c"), 3, 10, true),
            "links are counted apart"
        );
        assert_eq!(q.lost.load(Relaxed), 2);
        assert!(!q.push(Some(1), &p(1, b"d"), 3, 10, true), "full");
        assert!(!q.push(None, b"short", 9, 10, true), "no sequence number");
        assert_eq!(q.lost.load(Relaxed), 4);
        let _ = q.inner.lock().map(|mut i| i.frames.clear());
        assert!(!q.push(Some(2), &p(0, &[0; 11]), 9, 10, true), "oversized");
        assert_eq!(q.lost.load(Relaxed), 5);
        // Datagrams: a gap is the network's (the round's erasure), not the inbox's loss.
        assert!(q.push(Some(2), &p(7, b"e"), 9, 10, false));
        assert_eq!(q.lost.load(Relaxed), 5);
    }
}
