//! The transport: one inbox per endpoint, one outbox per (sender, recipient) pair, and the
//! run's doorbells (a futex per endpoint in a small shared file) to sleep on and wake each
//! other with.
//!
//! The interface the processes use is small: [`Bus`] (a process's attachment, from
//! [`Bus::new`] and, in a run that spans hosts, [`Layout::attach_net`]); [`Layout::mailbox`]
//! (its inbox: [`Mailbox::drain`], [`Mailbox::wait`], [`Mailbox::lost`]) and
//! [`Layout::outbox`] (a sender: [`Outbox::post`], [`Outbox::flush`], [`Outbox::send`],
//! [`Outbox::connected`], [`Outbox::wait_connected`], [`Outbox::forget`]). It has two
//! implementations behind the same types, chosen per link by where the two endpoints run:
//!
//! - on one host (the default, and every link of a one-host run): an iceoryx2
//!   publish-subscribe service of byte slices per inbox, one publisher per sender, and the
//!   sender rings the recipient's doorbell;
//! - across hosts: Zenoh ([`crate::net`]); the recipient's subscriber callback queues the
//!   frame in its mailbox and rings its own doorbell, so [`Mailbox::wait`] is one code path.
//!
//! Frames, MACs and the round protocol are the same over both. A mailbox of a run that
//! spans hosts has both halves (local senders over iceoryx2, remote ones over Zenoh).
//!
//! Every process of a run builds its config in code with the run's own prefix and root path
//! (never the global config file), so two runs never see each other. Inbox capacities are
//! computed by [`InboxCaps::for_endpoint`] from the scenario alone, so every opener asks for
//! the same service. Buffers are sized for the worst lag the round protocol allows (the plant
//! runs at most `window` rounds ahead), publishers discard instead of blocking, and a send
//! that reaches fewer subscribers than are connected is reported as an IPC loss: the tests
//! assert there is none.

use crate::net::{endpoint_of, Net, NetInbox, NetOut, NetPlan};
pub use crate::protocol::max_frame_len;
pub use crate::protocol::Wanted;
use crate::wire::Endpoint;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PsFactory;
use secest::graph::Graph;
use std::cell::Cell;
use std::collections::VecDeque;
use std::sync::atomic::Ordering::{Relaxed, SeqCst};
use std::sync::atomic::{AtomicU32, AtomicU64};
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum BusError {
    #[error("iceoryx2: {0}")]
    Ipc(String),
    #[error("zenoh: {0}")]
    Net(String),
    #[error("timed out after {secs} s waiting for {what}")]
    Timeout { what: String, secs: u64 },
}

impl BusError {
    /// The process was out of file descriptors ([`fd_hint`]): no retry helps.
    pub fn is_fd_limit(&self) -> bool {
        matches!(self, BusError::Ipc(m) if m.contains(FD_LIMIT))
    }
}

/// How [`fd_hint`] starts.
const FD_LIMIT: &str = " (too many open files:";

fn ipc<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> BusError + '_ {
    move |e| BusError::Ipc(format!("{what}: {e:?}{}", fd_hint()))
}

/// When this process is at its limit of open files (iceoryx2 then reports only that it
/// could not create a service's file, `UnableToCreateServiceTag` and the like), what the
/// limit is and how to raise it; empty otherwise. Read right after the failed call: its
/// `errno` (`EMFILE`) is still this thread's, and at the limit not even `/proc/self/fd` can
/// be opened to count.
pub fn fd_hint() -> String {
    let errno = std::io::Error::last_os_error().raw_os_error();
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `getrlimit` writes the limit into `lim`, a valid `rlimit`.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) } != 0 {
        return String::new();
    }
    let open = std::fs::read_dir("/proc/self/fd").map(|d| d.count() as u64);
    let at_limit = matches!(errno, Some(libc::EMFILE) | Some(libc::ENFILE))
        || open.as_ref().is_err()
        || open
            .as_ref()
            .is_ok_and(|&n| lim.rlim_cur != libc::RLIM_INFINITY && n + 8 >= lim.rlim_cur);
    if !at_limit {
        return String::new();
    }
    let limit = |l: libc::rlim_t| {
        if l == libc::RLIM_INFINITY {
            "unlimited".to_string()
        } else {
            l.to_string()
        }
    };
    format!(
        "{FD_LIMIT} this process's limit is {} (`ulimit -n`; hard limit {}), and every process of a run opens a few files per peer: raise it, e.g. `ulimit -n {}`, or run fewer nodes)",
        limit(lim.rlim_cur),
        limit(lim.rlim_max),
        (lim.rlim_cur.saturating_mul(4)).clamp(4096, 1 << 20)
    )
}

/// iceoryx2 logs at warning level by default, and its warnings (a dead peer's resources being
/// cleaned up, a service being created) print whole config dumps: only errors are shown, unless
/// `IOX2_LOG_LEVEL` says otherwise (e.g. `IOX2_LOG_LEVEL=debug` when investigating).
pub fn quiet() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// The iceoryx2 config of one run (every process builds it first: it also quiets iceoryx2).
pub fn run_config(prefix: &str, root: &str) -> Result<Config, BusError> {
    quiet();
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(prefix.as_bytes()).map_err(ipc("prefix"))?;
    cfg.global
        .set_root_path(&Path::new(root.as_bytes()).map_err(ipc("root path"))?);
    // Processes of a run exit together; racing each other's cleanup only produces warnings.
    // The orchestrator cleans up dead processes itself (when it sees one die, before anyone
    // is told, and at the end), so no process scans for dead ones when it creates its node
    // or opens a service: those scans read every node's and every service's files, and made
    // up a third of a 40-node run's launch.
    cfg.global.node.cleanup_dead_nodes_on_destruction = false;
    cfg.global.node.cleanup_dead_nodes_on_creation = false;
    cfg.global.service.cleanup_dead_nodes_on_open = false;
    // Dozens of processes opening services at once on 2 cores: give creation time.
    cfg.global.creation_timeout = Duration::from_secs(10);
    Ok(cfg)
}

/// The QoS of one endpoint's inbox.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InboxCaps {
    pub publishers: usize,
    pub buffer: usize,
    pub nodes: usize,
}

impl InboxCaps {
    /// One spare publisher slot everywhere (a test uses it to try forging messages).
    pub fn for_endpoint(graph: &Graph, to: Endpoint, window: u64) -> Self {
        // iceoryx2 gives every (publisher, subscriber) connection its own queue of this
        // size, so it must hold what one sender can have outstanding: `window + 2` rounds of
        // frames, plus, from the orchestrator, one `Dead` notice per node and a `Stop`.
        let lag = window as usize + 4;
        let n = graph.len();
        let (publishers, buffer) = match to {
            Endpoint::Node(i) => (graph.in_neighbours(i as usize).len() + 3, lag + n + 2),
            Endpoint::Orchestrator => (n + 2, lag + 2),
            Endpoint::Plant => (2, lag + n + 2),
        };
        Self {
            publishers,
            buffer,
            nodes: publishers + 2,
        }
    }
}

/// How big every inbox and every frame of a run are: computed from the scenario alone, so
/// every process of the run opens the same services.
#[derive(Clone, Debug)]
pub struct Layout {
    graph: Graph,
    n: usize,
    rows: usize,
    window: u64,
}

impl Layout {
    pub fn new(sc: &secest::sim::Scenario, window: u64) -> Self {
        Self {
            graph: sc.graph.clone(),
            n: sc.system.dim(),
            rows: (0..sc.graph.len())
                .map(|i| sc.system.c(i).nrows())
                .max()
                .unwrap_or(0),
            window,
        }
    }
    pub fn caps(&self, to: Endpoint) -> InboxCaps {
        InboxCaps::for_endpoint(&self.graph, to, self.window)
    }
    pub fn frame_len(&self, from: Endpoint, to: Endpoint) -> usize {
        max_frame_len(&self.graph, self.n, self.rows, from, to)
    }
    /// `me`'s own inbox (and, when the bus has a Zenoh session, its Zenoh half).
    pub fn mailbox(&self, bus: &Bus, me: Endpoint) -> Result<Mailbox, BusError> {
        let caps = self.caps(me);
        let mut mb = bus.mailbox(me, caps)?;
        if let Some(net) = &bus.net {
            let nodes = self.graph.len();
            let longest = (0..nodes + 2)
                .map(|s| self.frame_len(endpoint_of(s, nodes), me))
                .max()
                .unwrap_or(0);
            mb.net = Some(net.inbox(
                me,
                bus.bells.clone(),
                caps.publishers.saturating_mul(caps.buffer),
                longest,
            )?);
        }
        Ok(mb)
    }
    /// A sender from `from` into `to`'s inbox: over Zenoh when the bus has a session and
    /// `to` runs on another host, else over iceoryx2, ringing as [`Ring::between`] says.
    pub fn outbox(&self, bus: &Bus, from: Endpoint, to: Endpoint) -> Result<Outbox, BusError> {
        if let Some(net) = bus.net.as_ref().filter(|n| !n.plan().same_host(from, to)) {
            return Ok(Outbox {
                to,
                link: Link::Net(net.outbox(from, to)?),
                held: VecDeque::new(),
                cap: self.caps(to).buffer,
                open: false,
                delivered: false,
            });
        }
        bus.outbox(
            to,
            self.caps(to),
            self.frame_len(from, to),
            Ring::between(from, to),
        )
    }

    /// Everyone `me` exchanges frames with in a run: a node its in- and out-neighbours, the
    /// plant and the orchestrator; the plant and the orchestrator everyone.
    pub fn peers(&self, me: Endpoint) -> Vec<Endpoint> {
        let n = self.graph.len();
        let all = || (0..n).map(|i| Endpoint::Node(i as u32));
        let mut v: Vec<Endpoint> = match me {
            Endpoint::Node(i) => {
                let i = i as usize;
                let mut v: Vec<Endpoint> = self
                    .graph
                    .in_neighbours(i)
                    .iter()
                    .chain(self.graph.out_neighbours(i))
                    .map(|&j| Endpoint::Node(j as u32))
                    .collect();
                v.extend([Endpoint::Plant, Endpoint::Orchestrator]);
                v
            }
            Endpoint::Plant => all().chain([Endpoint::Orchestrator]).collect(),
            Endpoint::Orchestrator => all().chain([Endpoint::Plant]).collect(),
        };
        v.sort();
        v.dedup();
        v
    }

    /// In a run that spans hosts (`plan`), gives `me`'s bus a Zenoh session when it has a
    /// peer on another host; otherwise (or without a plan) the bus stays iceoryx2 only.
    pub fn attach_net(
        &self,
        mut bus: Bus,
        plan: Option<&NetPlan>,
        me: Endpoint,
    ) -> Result<Bus, BusError> {
        if let Some(plan) = plan {
            if plan.nodes() != self.graph.len() {
                return Err(BusError::Ipc(format!(
                    "the launch's host plan is for {} nodes, the scenario has {}",
                    plan.nodes(),
                    self.graph.len()
                )));
            }
            bus.net = Net::open(plan, me, &self.peers(me))?;
        }
        Ok(bus)
    }
}

type PsService = PsFactory<ipc::Service, [u8], ()>;

/// A process's attachment to the bus: its iceoryx2 node, the run's doorbells on its host
/// and, in a run that spans hosts, its Zenoh session.
pub struct Bus {
    node: Node<ipc::Service>,
    bells: Arc<Doorbells>,
    net: Option<Net>,
}

impl Bus {
    pub fn new(cfg: &Config, name: &str, bells: Arc<Doorbells>) -> Result<Self, BusError> {
        let node = NodeBuilder::new()
            .name(&NodeName::new(name).map_err(ipc("node name"))?)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .config(cfg)
            .create::<ipc::Service>()
            .map_err(ipc("creating the node"))?;
        Ok(Self {
            node,
            bells,
            net: None,
        })
    }

    /// Opens (or creates) the inbox service, retrying for a while: another process may be
    /// creating the same service right now (`HangsInCreation`), which takes long on a loaded
    /// machine.
    fn service(&self, to: Endpoint, caps: InboxCaps) -> Result<PsService, BusError> {
        let start = Instant::now();
        loop {
            match self.try_service(to, caps) {
                Ok(f) => return Ok(f),
                Err(e) if !e.is_fd_limit() && start.elapsed() < Duration::from_secs(30) => {
                    let _ = e;
                    std::thread::sleep(Duration::from_millis(2));
                }
                Err(e) => return Err(e),
            }
        }
    }

    fn try_service(&self, to: Endpoint, caps: InboxCaps) -> Result<PsService, BusError> {
        self.node
            .service_builder(&ServiceName::new(&to.inbox()).map_err(ipc("service name"))?)
            .publish_subscribe::<[u8]>()
            .max_publishers(caps.publishers)
            .max_subscribers(2)
            .max_nodes(caps.nodes)
            .history_size(0)
            .subscriber_max_buffer_size(caps.buffer)
            .subscriber_max_borrowed_samples(4)
            .enable_safe_overflow(false)
            .open_or_create()
            .map_err(ipc("opening an inbox"))
    }

    /// This endpoint's own inbox.
    pub fn mailbox(&self, me: Endpoint, caps: InboxCaps) -> Result<Mailbox, BusError> {
        let slot = self.bells.index(me)?;
        let ps = self.service(me, caps)?;
        let sub = ps
            .subscriber_builder()
            .buffer_size(caps.buffer)
            .create()
            .map_err(ipc("creating the subscriber"))?;
        Ok(Mailbox {
            sub,
            _ps: ps,
            bells: self.bells.clone(),
            slot,
            seen: Cell::new(0),
            net: None,
        })
    }

    /// A sender into `to`'s inbox over iceoryx2, for frames of at most `max_len` bytes, that
    /// rings `to`'s doorbell as `ring` says.
    pub fn outbox(
        &self,
        to: Endpoint,
        caps: InboxCaps,
        max_len: usize,
        ring: Ring,
    ) -> Result<Outbox, BusError> {
        let slot = self.bells.index(to)?;
        let ps = self.service(to, caps)?;
        let publisher = ps
            .publisher_builder()
            .initial_max_slice_len(max_len)
            .allocation_strategy(AllocationStrategy::Static)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .max_loaned_samples(2)
            .create()
            .map_err(ipc("creating a publisher"))?;
        Ok(Outbox {
            to,
            link: Link::Shm(ShmOut {
                publisher,
                ps,
                bells: self.bells.clone(),
                slot,
                ring,
            }),
            held: VecDeque::new(),
            cap: caps.buffer,
            open: false,
            delivered: false,
        })
    }
}

/// An endpoint's inbox.
pub struct Mailbox {
    sub: Subscriber<ipc::Service, [u8], ()>,
    _ps: PsService,
    bells: Arc<Doorbells>,
    slot: usize,
    /// The doorbell's counters when the last drain began.
    seen: Cell<u64>,
    /// The Zenoh half, in a run that spans hosts.
    net: Option<NetInbox>,
}

impl Mailbox {
    /// Hands every waiting payload to `f`; returns how many there were. A receive error
    /// (a dead publisher's segment being cleaned up under us) ends this drain; the next one
    /// goes on. The doorbell's counters are read first: [`wait`](Self::wait) counts what
    /// arrived since.
    pub fn drain(&self, mut f: impl FnMut(&[u8])) -> Result<usize, BusError> {
        self.seen
            .set(self.bells.slot(self.slot).counts.load(SeqCst));
        let mut count = 0;
        while let Ok(Some(sample)) = self.sub.receive() {
            f(sample.payload());
            count += 1;
        }
        if let Some(net) = &self.net {
            count += net.drain(&mut f);
        }
        Ok(count)
    }

    /// Frames the transport lost on the way here so far, as the receiver sees them: over
    /// Zenoh, gaps in the per-link sequence numbers and frames this inbox dropped (full, or
    /// oversized); over iceoryx2 the sender counts its losses itself, so 0.
    pub fn lost(&self) -> u64 {
        self.net.as_ref().map_or(0, NetInbox::lost)
    }

    /// Sleeps until what `want` describes has arrived since the last drain began (or
    /// `timeout` passes): `want.frames` frames rung as [`Ring::Count`], one rung as
    /// [`Ring::Soft`] when `want.plant`, or one rung as [`Ring::Always`]. A signal ends the wait early like a
    /// wake-up: the caller checks its flags. Whether it slept (rather than finding what it
    /// waits for while it yielded its core): a driver checks its parent after a sleep, which is
    /// what it does when nobody rings.
    pub fn wait(&self, want: Wanted, timeout: Duration) -> Result<bool, BusError> {
        Ok(self
            .bells
            .slot(self.slot)
            .sleep(self.seen.get(), want, timeout))
    }
}

/// A sender into one inbox.
///
/// Ports connect lazily: a sample sent before the recipient has opened its inbox would be
/// lost. Instead of blocking until it does (the recipient may be dead, or die before it
/// opens it), an outbox holds what is sent before the recipient's subscriber exists and sends
/// it, in order, as soon as it does ([`post`](Self::post), [`flush`](Self::flush)); when the
/// recipient is known to be dead, [`forget`](Self::forget) drops it. What is held is bounded
/// by the round protocol in lockstep (the plant runs at most `window` rounds ahead), and in
/// any case by the recipient's queue of this link ([`InboxCaps::buffer`] frames, which a
/// flush could not deliver more of at once): past it, the oldest held frame is dropped and
/// counted as an IPC loss ([`post`](Self::post)). That happens only when the recipient's
/// inbox stays closed, or its connection is never set up, while the sender goes on (deadline
/// timing): the run then reports the losses instead of growing without end.
pub struct Outbox {
    pub to: Endpoint,
    link: Link,
    held: VecDeque<Vec<u8>>,
    /// The most frames held (at least one).
    cap: usize,
    /// The recipient's subscriber has been seen: from now on sends go out at once.
    open: bool,
    /// A send has reached the recipient: from now on a send that reaches no subscriber is a
    /// loss. Before, it is the connection still being set up (the publisher sees the
    /// subscriber before it can deliver to it): the frame stays held and goes out on a later
    /// flush. (A 40-node run lost a node's first report that way, about once in a hundred
    /// runs under load, and stalled at round 0.)
    delivered: bool,
}

impl Outbox {
    /// Sends `bytes` now if the recipient's inbox is open (after whatever is held), else
    /// holds them. Returns the IPC-layer losses: sends that reached no subscriber although
    /// one was connected, and held frames dropped because more than the recipient's queue
    /// holds were waiting (the oldest go).
    pub fn post(&mut self, bytes: Vec<u8>) -> u64 {
        self.held.push_back(bytes);
        let mut lost = 0;
        while self.held.len() > self.cap.max(1) {
            self.held.pop_front();
            lost += 1;
        }
        lost + self.flush()
    }

    /// Sends what is held if the recipient's inbox is open now; returns the losses.
    pub fn flush(&mut self) -> u64 {
        if !self.open {
            if !self.connected() {
                return 0;
            }
            self.open = true;
        }
        let mut lost = 0;
        while let Some(b) = self.held.pop_front() {
            match self.send(&b) {
                Ok(true) => self.delivered = true,
                Ok(false) if !self.delivered => {
                    // Not connected yet: again on the next flush, in order.
                    self.held.push_front(b);
                    break;
                }
                _ => lost += 1,
            }
        }
        lost
    }

    /// The recipient is dead: drop what is held and hold nothing more.
    pub fn forget(&mut self) {
        self.held.clear();
        self.open = true;
    }

    /// Frames held until the recipient opens its inbox.
    pub fn held(&self) -> usize {
        self.held.len()
    }

    /// Sends one payload and rings the recipient's doorbell; `Ok(false)` when it reached no subscriber
    /// although one is connected (an IPC-layer loss). Over Zenoh the sender cannot know
    /// (`Ok(true)`): the receiver counts gaps ([`Mailbox::lost`]).
    pub fn send(&self, bytes: &[u8]) -> Result<bool, BusError> {
        match &self.link {
            Link::Shm(s) => s.send(bytes),
            Link::Net(n) => n.send(bytes).map(|()| true),
        }
    }

    /// Whether the recipient's inbox is open (over Zenoh: its subscriber is known here).
    pub fn connected(&self) -> bool {
        match &self.link {
            Link::Shm(s) => s.ps.dynamic_config().number_of_subscribers() >= 1,
            Link::Net(n) => n.connected(),
        }
    }

    /// Waits until the recipient's subscriber exists (ports connect lazily: a message sent
    /// before that would be lost).
    pub fn wait_connected(&self, timeout: Duration) -> Result<(), BusError> {
        let start = Instant::now();
        while !self.connected() {
            if start.elapsed() > timeout {
                return Err(BusError::Timeout {
                    what: format!("{} to open its inbox", self.to),
                    secs: timeout.as_secs(),
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }
}

/// The link behind an outbox.
enum Link {
    /// iceoryx2, on one host.
    Shm(ShmOut),
    /// Zenoh, to another host.
    Net(NetOut),
}

/// An iceoryx2 publisher into one inbox, and the recipient's doorbell.
struct ShmOut {
    publisher: Publisher<ipc::Service, [u8], ()>,
    ps: PsService,
    bells: Arc<Doorbells>,
    slot: usize,
    ring: Ring,
}

impl ShmOut {
    fn send(&self, bytes: &[u8]) -> Result<bool, BusError> {
        let sample = self
            .publisher
            .loan_slice_uninit(bytes.len())
            .map_err(ipc("loaning a sample"))?
            .write_from_slice(bytes);
        let reached = sample.send().map_err(ipc("sending"))?;
        self.bells.slot(self.slot).ring(self.ring);
        Ok(reached >= 1 || self.ps.dynamic_config().number_of_subscribers() == 0)
    }
}

/// How a send rings its recipient's doorbell (what the recipient's [`Wanted`] is measured
/// against).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ring {
    /// Counts towards `Wanted::frames`: frames between nodes, and to the orchestrator (what
    /// a node or the recorder waits for, one by one).
    Count,
    /// Wakes the recipient only when it waits for the plant (`Wanted::plant`): the plant's
    /// measurements, which a node mostly has in advance (the plant runs ahead).
    Soft,
    /// Always wakes the recipient: the orchestrator's frames (`Dead`, `Stop`, omniscient
    /// views, `Progress`) and anything a test process sends.
    Always,
}

impl Ring {
    /// How the run's own senders ring.
    pub fn between(from: Endpoint, to: Endpoint) -> Self {
        match (from, to) {
            (Endpoint::Orchestrator, _) => Ring::Always,
            (Endpoint::Plant, Endpoint::Node(_)) => Ring::Soft,
            _ => Ring::Count,
        }
    }
    /// What one ring adds to a doorbell's counters.
    fn increment(self) -> u64 {
        match self {
            Ring::Count => 1,
            Ring::Soft => 1 << FIELD,
            Ring::Always => 1 << (2 * FIELD),
        }
    }
}

/// How many times a waiter yields its core (looking for what it waits for each time)
/// before it sleeps. Measured on 2 cores with 22 to 42 processes: 3 yields cut the sleeps
/// from one per node and round to a few per round in all, and the CPU time per round by
/// 10-40 %; spinning without yielding starves the processes being waited for.
const SPIN_YIELDS: u32 = 3;

/// Bits per counter of a doorbell (three counters share one `u64`: counted, soft, always).
const FIELD: u32 = 21;
const MASK: u64 = (1 << FIELD) - 1;
/// The waiter is asleep (or about to be).
const SLEEPING: u64 = 1 << 63;
/// The waiter waits for a soft ring (the plant's).
const PLANT: u64 = 1 << 62;

fn field(v: u64, i: u32) -> u64 {
    (v >> (i * FIELD)) & MASK
}

/// One endpoint's doorbell: what has been rung, what its owner waits for, and the futex it
/// sleeps on. Senders ring with one atomic add and one load, and make a system call only when
/// the owner sleeps and what it waits for has come, so a node that waits for three frames is
/// woken once, by the third.
#[repr(C, align(64))]
struct Slot {
    /// Three counters of [`FIELD`] bits (counted, soft, always rings): they wrap, and only
    /// differences are used.
    counts: AtomicU64,
    /// `SLEEPING | PLANT | frames << 32 | counted base`, or 0 when awake.
    wait: AtomicU64,
    /// The futex word: bumped by the waker before it wakes the owner.
    gen: AtomicU32,
    /// How many times the owner went to sleep (a diagnostic: wake-ups per round).
    sleeps: AtomicU64,
}

impl Slot {
    /// Whether what `want` waits for has come between `seen` and `now`.
    fn ready(seen: u64, now: u64, frames: u64, plant: bool) -> bool {
        field(now, 2) != field(seen, 2)
            || (plant && field(now, 1) != field(seen, 1))
            || field(now.wrapping_sub(seen), 0) >= frames
    }

    /// Whether it slept on the futex.
    fn sleep(&self, seen: u64, want: Wanted, timeout: Duration) -> bool {
        let frames = want.frames.clamp(1, 0xffff) as u64;
        // A bounded spin first: give the core to whoever is runnable (most often a process
        // of the run about to send what this one waits for), and look again when it comes
        // back. A sleep and a wake-up cost both sides a system call and a context switch; a
        // yield that finds what was waited for costs one switch, and a yield with nobody else
        // to run returns at once.
        for _ in 0..SPIN_YIELDS {
            if Self::ready(seen, self.counts.load(SeqCst), frames, want.plant) {
                return false;
            }
            // SAFETY: sched_yield has no memory effects.
            unsafe { libc::sched_yield() };
        }
        self.wait
            .store(Self::sleeping(seen, frames, want.plant), SeqCst);
        let gen = self.gen.load(SeqCst);
        // Anything rung between the drain and now was missed by its sender (it saw no
        // sleeper): check before sleeping.
        let slept = !Self::ready(seen, self.counts.load(SeqCst), frames, want.plant);
        if slept {
            self.sleeps.fetch_add(1, Relaxed);
            futex_wait(&self.gen, gen, timeout);
        }
        self.wait.store(0, SeqCst);
        slept
    }

    /// The wait word of an owner that sleeps for `frames` counted rings since `seen` (and a
    /// soft one if `plant`).
    fn sleeping(seen: u64, frames: u64, plant: bool) -> u64 {
        SLEEPING | if plant { PLANT } else { 0 } | frames << 32 | (seen & MASK)
    }

    fn ring(&self, how: Ring) {
        let inc = how.increment();
        let now = self.counts.fetch_add(inc, SeqCst).wrapping_add(inc);
        let w = self.wait.load(SeqCst);
        if w & SLEEPING == 0 {
            return;
        }
        let wake = match how {
            Ring::Always => true,
            Ring::Soft => w & PLANT != 0,
            Ring::Count => field(now.wrapping_sub(w), 0) >= (w >> 32) & 0xffff,
        };
        // One waker per sleep: whoever clears the word makes the system call.
        if wake && self.wait.compare_exchange(w, 0, SeqCst, SeqCst).is_ok() {
            self.gen.fetch_add(1, SeqCst);
            futex_wake(&self.gen);
        }
    }
}

fn futex_wait(word: &AtomicU32, expected: u32, timeout: Duration) {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs().min(3600) as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `word` is a valid, aligned u32 in a shared mapping that outlives the call; the
    // kernel only reads it and the timespec. A shared (not private) futex: the waker is
    // another process.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT,
            expected,
            &ts as *const libc::timespec,
        );
    }
}

fn futex_wake(word: &AtomicU32) {
    // SAFETY: as in `futex_wait`; FUTEX_WAKE only reads the address.
    unsafe {
        libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAKE, 1);
    }
}

/// The run's doorbells: one `Slot` per endpoint (nodes `0..n`, the plant, the
/// orchestrator) in a file of the run directory (`doorbells`, mode 0600) that every process
/// of the run maps shared. The orchestrator creates it before it starts anyone; a process of
/// the same uid that scribbles on it can cause spurious or missed wake-ups, which the
/// drivers' wait timeouts bound (it can stall a run, as it can through iceoryx2's own
/// segments, never forge a frame).
pub struct Doorbells {
    base: *mut Slot,
    slots: usize,
}

// SAFETY: the mapping is only accessed through atomics.
unsafe impl Send for Doorbells {}
// SAFETY: as above.
unsafe impl Sync for Doorbells {}

impl Doorbells {
    /// The file's name in the run directory.
    pub const FILE: &'static str = "doorbells";

    fn len(slots: usize) -> usize {
        slots * std::mem::size_of::<Slot>()
    }

    /// Creates the doorbells of a run of `nodes` nodes (the orchestrator, before it starts
    /// anyone).
    pub fn create(path: &std::path::Path, nodes: usize) -> Result<Arc<Self>, BusError> {
        use std::os::unix::fs::OpenOptionsExt;
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(path)
            .map_err(|e| BusError::Ipc(format!("creating {}: {e}", path.display())))?;
        file.set_len(Self::len(nodes + 2) as u64)
            .map_err(|e| BusError::Ipc(format!("sizing {}: {e}", path.display())))?;
        Self::map(&file, nodes + 2, path)
    }

    /// Opens the doorbells of a run of `nodes` nodes (every child).
    pub fn open(path: &std::path::Path, nodes: usize) -> Result<Arc<Self>, BusError> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(|e| BusError::Ipc(format!("opening {}: {e}", path.display())))?;
        let len = file
            .metadata()
            .map_err(|e| BusError::Ipc(format!("{}: {e}", path.display())))?
            .len();
        if len != Self::len(nodes + 2) as u64 {
            return Err(BusError::Ipc(format!(
                "{} has {len} bytes, not {}",
                path.display(),
                Self::len(nodes + 2)
            )));
        }
        Self::map(&file, nodes + 2, path)
    }

    fn map(
        file: &std::fs::File,
        slots: usize,
        path: &std::path::Path,
    ) -> Result<Arc<Self>, BusError> {
        use std::os::fd::AsRawFd;
        // SAFETY: a fresh shared mapping of the whole file; it stays valid until `Drop`
        // unmaps it, and is only accessed through the atomics of `Slot` (all-zero bytes are
        // a valid `Slot`).
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                Self::len(slots),
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(BusError::Ipc(format!(
                "mapping {}: {}",
                path.display(),
                std::io::Error::last_os_error()
            )));
        }
        Ok(Arc::new(Self {
            base: p.cast(),
            slots,
        }))
    }

    /// Rings `e`'s doorbell (a Zenoh subscriber rings its own endpoint's).
    pub(crate) fn ring(&self, e: Endpoint, how: Ring) {
        if let Ok(i) = self.index(e) {
            self.slot(i).ring(how);
        }
    }

    /// The slot of `e`.
    fn index(&self, e: Endpoint) -> Result<usize, BusError> {
        let nodes = self.slots - 2;
        match e {
            Endpoint::Node(i) if (i as usize) < nodes => Ok(i as usize),
            Endpoint::Node(i) => Err(BusError::Ipc(format!("no doorbell for node {i}"))),
            Endpoint::Plant => Ok(nodes),
            Endpoint::Orchestrator => Ok(nodes + 1),
        }
    }

    /// How many times the nodes (all together), the plant and the orchestrator have gone
    /// to sleep so far (a diagnostic; a process of the same uid could write anything there).
    pub fn sleeps(&self) -> [u64; 3] {
        let nodes = self.slots - 2;
        let of = |i: usize| self.slot(i).sleeps.load(Relaxed);
        [
            (0..nodes).map(of).fold(0, u64::wrapping_add),
            of(nodes),
            of(nodes + 1),
        ]
    }

    fn slot(&self, i: usize) -> &Slot {
        assert!(i < self.slots);
        // SAFETY: `i` is in range and the mapping lives as long as `self`.
        unsafe { &*self.base.add(i) }
    }
}

impl Drop for Doorbells {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, unmapped once.
        unsafe {
            libc::munmap(self.base.cast(), Self::len(self.slots));
        }
    }
}

/// Deadline timing: the time since the run's epoch (a UNIX time in nanoseconds, the same for
/// every process of the run), 0 before it. The one clock reading of the drivers' deadline
/// timing; the machines get its value.
pub fn since_epoch(epoch_unix_ns: u64) -> Duration {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    now.saturating_sub(Duration::from_nanos(epoch_unix_ns))
}

/// Deadline timing: how long until the epoch, `None` once it has come (a driver tells its
/// machine the time only from then on: round 0 begins at the epoch).
pub fn until_epoch(epoch_unix_ns: u64) -> Option<Duration> {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    let left = Duration::from_nanos(epoch_unix_ns).saturating_sub(now);
    (!left.is_zero()).then_some(left)
}

/// Deadline timing: how long a driver may sleep before its machine's next deadline `next`
/// (since the epoch), at most `most`.
pub fn until(next: Option<Duration>, epoch_unix_ns: u64, most: Duration) -> Duration {
    next.map_or(most, |t| {
        t.saturating_sub(since_epoch(epoch_unix_ns)).min(most)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slot() -> Slot {
        Slot {
            counts: AtomicU64::new(0),
            wait: AtomicU64::new(0),
            gen: AtomicU32::new(0),
            sleeps: AtomicU64::new(0),
        }
    }

    /// Whether the last ring woke the sleeper: it bumped the futex and cleared the word (a
    /// sleeper not woken keeps its word).
    fn woke(s: &Slot, gen: &mut u32) -> bool {
        let now = s.gen.load(SeqCst);
        let w = now != *gen;
        if w {
            assert_eq!(s.wait.load(SeqCst), 0);
        }
        *gen = now;
        w
    }

    #[test]
    fn a_sleeper_is_woken_by_the_ring_that_brings_what_it_waits_for() {
        let s = slot();
        let mut gen = 0;
        // Some rings before the owner's drain: they do not count.
        s.ring(Ring::Count);
        s.ring(Ring::Soft);
        let seen = s.counts.load(SeqCst);
        s.wait.store(Slot::sleeping(seen, 3, false), SeqCst);
        s.ring(Ring::Count);
        assert!(!woke(&s, &mut gen));
        assert_ne!(s.wait.load(SeqCst), 0, "still asleep");
        s.ring(Ring::Soft);
        assert!(!woke(&s, &mut gen), "it does not wait for the plant");
        s.ring(Ring::Count);
        assert!(!woke(&s, &mut gen));
        s.ring(Ring::Count);
        assert!(woke(&s, &mut gen), "the third counted ring");
        assert!(Slot::ready(seen, s.counts.load(SeqCst), 3, false));
        // Awake: rings make no system call and change nothing but the counts.
        s.ring(Ring::Always);
        assert!(!woke(&s, &mut gen));

        // Waiting for the plant: a soft ring wakes, counted ones short of `frames` do not.
        let seen = s.counts.load(SeqCst);
        s.wait.store(Slot::sleeping(seen, 0xffff, true), SeqCst);
        s.ring(Ring::Count);
        assert!(!woke(&s, &mut gen));
        assert!(!Slot::ready(seen, s.counts.load(SeqCst), 0xffff, true));
        s.ring(Ring::Soft);
        assert!(woke(&s, &mut gen));
        assert!(Slot::ready(seen, s.counts.load(SeqCst), 0xffff, true));

        // The orchestrator's rings always wake.
        let seen = s.counts.load(SeqCst);
        s.wait.store(Slot::sleeping(seen, 5, false), SeqCst);
        s.ring(Ring::Always);
        assert!(woke(&s, &mut gen));
        assert!(Slot::ready(seen, s.counts.load(SeqCst), 5, false));
        assert!(!Slot::ready(seen, seen, 1, true));
    }

    #[test]
    fn counts_wrap_without_losing_a_wake_up() {
        let s = slot();
        let mut gen = 0;
        // The counted field just below its wrap, and a sleeper that wants two more.
        s.counts.store(MASK - 1, SeqCst);
        let seen = s.counts.load(SeqCst);
        s.wait.store(Slot::sleeping(seen, 2, false), SeqCst);
        s.ring(Ring::Count);
        assert!(!woke(&s, &mut gen));
        s.ring(Ring::Count);
        assert!(woke(&s, &mut gen));
    }

    #[test]
    fn doorbells_are_a_file_of_slots_every_process_maps() {
        let dir = std::env::temp_dir().join(format!("secest-bells-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let path = dir.join(Doorbells::FILE);
        let _ = std::fs::remove_file(&path);
        let a = Doorbells::create(&path, 3).unwrap_or_else(|e| panic!("{e}"));
        assert!(Doorbells::create(&path, 3).is_err(), "created once");
        assert!(
            Doorbells::open(&path, 4).is_err(),
            "the size says how many nodes"
        );
        let b = Doorbells::open(&path, 3).unwrap_or_else(|e| panic!("{e}"));
        // A ring through one mapping is seen through the other.
        let i = b.index(Endpoint::Plant).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(i, 3);
        b.slot(i).ring(Ring::Count);
        assert_eq!(a.slot(i).counts.load(SeqCst), 1);
        assert!(a.index(Endpoint::Node(3)).is_err());
        assert_eq!(a.index(Endpoint::Orchestrator).ok(), Some(4));
        // Sleeping with what it waits for already rung returns at once.
        a.slot(i).sleep(
            0,
            Wanted {
                frames: 1,
                plant: false,
            },
            Duration::from_secs(3600),
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// An outbox whose recipient never opens its inbox holds at most the recipient's queue
    /// of frames: past it, the oldest are dropped and counted as losses, and what is held
    /// goes out in order once the inbox opens.
    #[test]
    fn an_outbox_holds_at_most_the_recipients_queue() {
        let dir = std::env::temp_dir().join(format!("secest-held-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        let bells =
            Doorbells::create(&dir.join(Doorbells::FILE), 2).unwrap_or_else(|e| panic!("{e}"));
        let prefix = format!("secest_held_{}_", std::process::id());
        let root = format!("{}/", dir.display());
        let cfg = run_config(&prefix, &root).unwrap_or_else(|e| panic!("{e}"));
        let bus = Bus::new(&cfg, "sender", bells).unwrap_or_else(|e| panic!("{e}"));
        let caps = InboxCaps {
            publishers: 2,
            buffer: 5,
            nodes: 4,
        };
        let to = Endpoint::Node(1);
        let mut out = bus
            .outbox(to, caps, 16, Ring::Always)
            .unwrap_or_else(|e| panic!("{e}"));
        let mut lost = 0;
        for i in 0..12u8 {
            lost += out.post(vec![i; 3]);
            assert_eq!(out.held(), usize::from(i + 1).min(5), "after frame {i}");
        }
        assert_eq!(lost, 7, "the seven oldest frames are lost");
        let inbox = bus.mailbox(to, caps).unwrap_or_else(|e| panic!("{e}"));
        // (A connection that is still being set up keeps the frames held: flushed again.)
        for _ in 0..200 {
            assert_eq!(out.flush(), 0, "nothing lost once the inbox is open");
            if out.held() == 0 {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(out.held(), 0);
        let mut got = Vec::new();
        inbox
            .drain(|b| got.push(b[0]))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(got, vec![7, 8, 9, 10, 11], "the newest, in order");
        drop((inbox, out, bus));
        // The run's resources, iceoryx2's management segment in `/dev/shm` among them (it
        // lives outside the run's root, and was left behind once per run of this test).
        crate::cleanup::remove_run(&prefix, &dir);
        assert_eq!(
            crate::cleanup::leftovers(&prefix),
            Vec::<std::path::PathBuf>::new(),
            "nothing of the test is left in /dev/shm"
        );
    }
}
