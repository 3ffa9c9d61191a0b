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
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex};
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

    /// The Zenoh endpoint `e` listens on.
    pub fn locator(&self, e: Endpoint) -> Result<String, BusError> {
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
        Ok(match addr.parse::<std::net::IpAddr>() {
            Ok(std::net::IpAddr::V6(a)) => format!("tcp/[{a}]:{port}"),
            _ => format!("tcp/{addr}:{port}"),
        })
    }
}

/// A process's Zenoh session.
pub struct Net {
    session: zenoh::Session,
    plan: Arc<NetPlan>,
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
        Ok(Some(Self {
            session,
            plan: Arc::new(plan.clone()),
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
                if q.push(from.map(|f| slot(f, nodes)), &bytes, cap, limit) {
                    bells.ring(me, ring);
                }
            })
            .wait()
            .map_err(zerr(&format!("subscribing to {key}")))?;
        Ok(NetInbox {
            queue,
            _sub: sub,
            _session: self.session.clone(),
        })
    }

    /// A sender from `from` into `to`'s inbox over Zenoh.
    pub(crate) fn outbox(&self, from: Endpoint, to: Endpoint) -> Result<NetOut, BusError> {
        let key = format!("inbox/{}/{}", key_name(to), key_name(from));
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(zerr(&format!("declaring a publisher on {key}")))?;
        Ok(NetOut {
            publisher,
            seq: Cell::new(0),
            _session: self.session.clone(),
        })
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
    fn push(&self, from: Option<usize>, payload: &[u8], cap: usize, limit: usize) -> bool {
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
            if seq > *next {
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
    _sub: zenoh::pubsub::Subscriber<()>,
    _session: zenoh::Session,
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
    publisher: zenoh::pubsub::Publisher<'static>,
    seq: Cell<u64>,
    _session: zenoh::Session,
}

impl NetOut {
    /// Puts one frame (blocking while the link is congested: nothing is dropped).
    pub(crate) fn send(&self, bytes: &[u8]) -> Result<(), BusError> {
        let mut payload = Vec::with_capacity(bytes.len() + 8);
        payload.extend_from_slice(&self.seq.get().to_le_bytes());
        payload.extend_from_slice(bytes);
        self.publisher
            .put(payload)
            .wait()
            .map_err(zerr(&format!("putting on {}", self.publisher.key_expr())))?;
        self.seq.set(self.seq.get() + 1);
        Ok(())
    }

    /// Whether the recipient's subscriber is known to this session.
    pub(crate) fn connected(&self) -> bool {
        self.publisher
            .matching_status()
            .wait()
            .is_ok_and(|m| m.matching())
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
        assert!(q.push(Some(0), &p(0, b"a"), 3, 10));
        assert!(
            q.push(Some(0), &p(3, b"b"), 3, 10),
            "two frames went missing"
        );
        assert_eq!(q.lost.load(Relaxed), 2);
        assert!(
            q.push(Some(1), &p(0, b"c"), 3, 10),
            "links are counted apart"
        );
        assert_eq!(q.lost.load(Relaxed), 2);
        assert!(!q.push(Some(1), &p(1, b"d"), 3, 10), "full");
        assert!(!q.push(None, b"short", 9, 10), "no sequence number");
        assert_eq!(q.lost.load(Relaxed), 4);
        let _ = q.inner.lock().map(|mut i| i.frames.clear());
        assert!(!q.push(Some(2), &p(0, &[0; 11]), 9, 10), "oversized");
        assert_eq!(q.lost.load(Relaxed), 5);
    }
}
