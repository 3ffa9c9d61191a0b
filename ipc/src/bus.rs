//! The iceoryx2 layer: one inbox (publish-subscribe of byte slices plus a wake-up event)
//! per endpoint, and one publisher per (sender, recipient) pair.
//!
//! Every process of a run builds its config in code with the run's own prefix and root path
//! (never the global config file), so two runs never see each other. Inbox capacities are
//! computed by [`InboxCaps::for_endpoint`] from the scenario alone, so every opener asks for
//! the same service. Buffers are sized for the worst lag the round protocol allows (the plant
//! runs at most `window` rounds ahead), publishers discard instead of blocking, and a send
//! that reaches fewer subscribers than are connected is reported as an IPC loss: the tests
//! assert there is none.

pub use crate::protocol::max_frame_len;
use crate::wire::Endpoint;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PsFactory;
use secest::graph::Graph;
use std::collections::VecDeque;
use std::time::{Duration, Instant};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum BusError {
    #[error("iceoryx2: {0}")]
    Ipc(String),
    #[error("timed out after {secs} s waiting for {what}")]
    Timeout { what: String, secs: u64 },
}

fn ipc<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> BusError + '_ {
    move |e| BusError::Ipc(format!("{what}: {e:?}"))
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
    // The orchestrator cleans up dead processes itself (after a crash and at the end).
    cfg.global.node.cleanup_dead_nodes_on_destruction = false;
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
    /// `me`'s own inbox.
    pub fn mailbox(&self, bus: &Bus, me: Endpoint) -> Result<Mailbox, BusError> {
        bus.mailbox(me, self.caps(me))
    }
    /// A sender from `from` into `to`'s inbox.
    pub fn outbox(&self, bus: &Bus, from: Endpoint, to: Endpoint) -> Result<Outbox, BusError> {
        bus.outbox(to, self.caps(to), self.frame_len(from, to))
    }
}

type Factories = (
    PsFactory<ipc::Service, [u8], ()>,
    EventFactory<ipc::Service>,
);

/// A process's attachment to the bus.
pub struct Bus {
    node: Node<ipc::Service>,
}

impl Bus {
    pub fn new(cfg: &Config, name: &str) -> Result<Self, BusError> {
        let node = NodeBuilder::new()
            .name(&NodeName::new(name).map_err(ipc("node name"))?)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .config(cfg)
            .create::<ipc::Service>()
            .map_err(ipc("creating the node"))?;
        Ok(Self { node })
    }

    /// Opens (or creates) the inbox services, retrying for a while: another process may be
    /// creating the same service right now (`HangsInCreation`), which takes long on a loaded
    /// machine.
    fn services(&self, to: Endpoint, caps: InboxCaps) -> Result<Factories, BusError> {
        let start = Instant::now();
        loop {
            match self.try_services(to, caps) {
                Ok(f) => return Ok(f),
                Err(e) if start.elapsed() < Duration::from_secs(30) => {
                    let _ = e;
                    std::thread::sleep(Duration::from_millis(20));
                }
                Err(e) => return Err(e),
            }
        }
    }

    fn try_services(&self, to: Endpoint, caps: InboxCaps) -> Result<Factories, BusError> {
        let ps = self
            .node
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
            .map_err(ipc("opening an inbox"))?;
        let ev = self
            .node
            .service_builder(&ServiceName::new(&to.wakeup()).map_err(ipc("service name"))?)
            .event()
            .max_notifiers(caps.publishers)
            .max_listeners(2)
            .max_nodes(caps.nodes)
            .open_or_create()
            .map_err(ipc("opening a wake-up event"))?;
        Ok((ps, ev))
    }

    /// This endpoint's own inbox.
    pub fn mailbox(&self, me: Endpoint, caps: InboxCaps) -> Result<Mailbox, BusError> {
        let (ps, ev) = self.services(me, caps)?;
        let sub = ps
            .subscriber_builder()
            .buffer_size(caps.buffer)
            .create()
            .map_err(ipc("creating the subscriber"))?;
        let listener = ev
            .listener_builder()
            .create()
            .map_err(ipc("creating the listener"))?;
        Ok(Mailbox {
            sub,
            listener,
            _ps: ps,
            _ev: ev,
        })
    }

    /// A sender into `to`'s inbox, for frames of at most `max_len` bytes.
    pub fn outbox(
        &self,
        to: Endpoint,
        caps: InboxCaps,
        max_len: usize,
    ) -> Result<Outbox, BusError> {
        let (ps, ev) = self.services(to, caps)?;
        let publisher = ps
            .publisher_builder()
            .initial_max_slice_len(max_len)
            .allocation_strategy(AllocationStrategy::Static)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .max_loaned_samples(2)
            .create()
            .map_err(ipc("creating a publisher"))?;
        let notifier = ev
            .notifier_builder()
            .create()
            .map_err(ipc("creating a notifier"))?;
        Ok(Outbox {
            to,
            publisher,
            notifier,
            ps,
            _ev: ev,
            held: VecDeque::new(),
            open: false,
        })
    }
}

/// An endpoint's inbox.
pub struct Mailbox {
    sub: Subscriber<ipc::Service, [u8], ()>,
    listener: Listener<ipc::Service>,
    _ps: PsFactory<ipc::Service, [u8], ()>,
    _ev: EventFactory<ipc::Service>,
}

impl Mailbox {
    /// Hands every waiting payload to `f`; returns how many there were. A receive error
    /// (a dead publisher's segment being cleaned up under us) ends this drain; the next one
    /// goes on.
    pub fn drain(&self, mut f: impl FnMut(&[u8])) -> Result<usize, BusError> {
        let mut count = 0;
        while let Ok(Some(sample)) = self.sub.receive() {
            f(sample.payload());
            count += 1;
        }
        Ok(count)
    }

    /// Sleeps until someone notifies this inbox or `timeout` passes.
    /// A signal (Ctrl-C) ends the wait like a notification: the caller checks its flags.
    pub fn wait(&self, timeout: Duration) -> Result<(), BusError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(BusError::Ipc(format!("waiting: {e:?}"))),
        }
    }
}

/// A sender into one inbox.
///
/// Ports connect lazily: a sample sent before the recipient has opened its inbox would be
/// lost. Instead of blocking until it does (the recipient may be dead, or die before it
/// opens it), an outbox holds what is sent before the recipient's subscriber exists and sends
/// it, in order, as soon as it does ([`post`](Self::post), [`flush`](Self::flush)); when the
/// recipient is known to be dead, [`forget`](Self::forget) drops it. What is held is bounded
/// by the round protocol (the plant runs at most `window` rounds ahead).
pub struct Outbox {
    pub to: Endpoint,
    publisher: Publisher<ipc::Service, [u8], ()>,
    notifier: Notifier<ipc::Service>,
    ps: PsFactory<ipc::Service, [u8], ()>,
    _ev: EventFactory<ipc::Service>,
    held: VecDeque<Vec<u8>>,
    /// The recipient's subscriber has been seen: from now on sends go out at once.
    open: bool,
}

impl Outbox {
    /// Sends `bytes` now if the recipient's inbox is open (after whatever is held), else
    /// holds them. Returns how many sends reached no subscriber although one was connected
    /// (IPC-layer losses).
    pub fn post(&mut self, bytes: Vec<u8>) -> u64 {
        self.held.push_back(bytes);
        self.flush()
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
            if !self.send(&b).unwrap_or(false) {
                lost += 1;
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

    /// Sends one payload and wakes the recipient; `Ok(false)` when it reached no subscriber
    /// although one is connected (an IPC-layer loss).
    pub fn send(&self, bytes: &[u8]) -> Result<bool, BusError> {
        let sample = self
            .publisher
            .loan_slice_uninit(bytes.len())
            .map_err(ipc("loaning a sample"))?
            .write_from_slice(bytes);
        let reached = sample.send().map_err(ipc("sending"))?;
        let _ = self.notifier.notify();
        Ok(reached >= 1 || self.ps.dynamic_config().number_of_subscribers() == 0)
    }

    pub fn connected(&self) -> bool {
        self.ps.dynamic_config().number_of_subscribers() >= 1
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
