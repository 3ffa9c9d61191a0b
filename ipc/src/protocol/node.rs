//! One node's side of the round protocol.

use super::staleness::AgeWindow;
use super::{key_of, reads_estimates, Gate, Keys, Timing, Transmit, Wanted};
use crate::wire::{
    encode, seal_encoded, Body, BodyRef, Endpoint, Key, NetLink, WireLink, WireStats, LATE_CLASSES,
    MEASUREMENT_BATCH,
};
use secest::adversary::{Adversary, Forged, View};
use secest::node::{Incoming, NodeState, Payload};
use secest::shim::ReceiverShim;
use secest::sim::{to_modal, Design, Plant, Scenario};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::Arc;
use std::time::Duration;

/// What arrived from an in-neighbour for one round.
#[derive(Clone, Debug)]
enum Msg {
    Estimate { stamp: u64, values: Vec<f64> },
    Undecodable,
}

// One per node: the size difference does not matter.
#[allow(clippy::large_enum_variant)]
enum Role {
    Regular(NodeState),
    Compromised(Box<Adversary>),
}

/// What waits to be sent: a sealed frame, or the `Stats` frame, built when it is polled so
/// that it counts every send failure fed back before it.
enum Pending {
    Frame(Transmit),
    Stats,
    /// Deadline timing: what the network did on every in-link (before `Stats`).
    NetStats,
}

/// How a compromised node misbehaves on the transport in deadline timing (on top of its
/// strategy, which decides what its frames say): the adversaries a lockstep run cannot have,
/// because they would stall it or be indistinguishable from a slow network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum TransportFault {
    /// Alive, reporting to the orchestrator, but sends its out-neighbours nothing at all.
    Silent,
    /// Sends every frame `copies` times (each extra copy is a replay its receivers refuse).
    Flood { copies: u32 },
    /// Sends its frame of every round, and again its own frame of `age` rounds ago
    /// (authentic, old: a late frame within the window, else an expired one).
    Replay { age: u64 },
    /// Sends its frame of round `k` only `rounds` rounds later (on purpose inside the
    /// memory window: stale values that the memory takes as delayed messages).
    Late { rounds: u64 },
}

impl std::fmt::Display for TransportFault {
    /// What it does, in words, after its `--transport-adversary` form.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Silent => write!(f, "silent: sends its out-neighbours nothing"),
            Self::Flood { copies } => write!(f, "flood:{copies}: sends every frame {copies} times"),
            Self::Replay { age } => write!(
                f,
                "replay:{age}: sends every round's frame and again its frame of {age} rounds ago"
            ),
            Self::Late { rounds } => {
                write!(
                    f,
                    "late:{rounds}: sends the frame of round k at round k + {rounds}"
                )
            }
        }
    }
}

impl TransportFault {
    /// `silent`, `flood:COPIES`, `replay:AGE`, `late:ROUNDS`.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (kind, arg) = s.split_once(':').unwrap_or((s, ""));
        let num = |what: &str| -> Result<u64, String> {
            arg.parse::<u64>()
                .ok()
                .filter(|v| (1..=4096).contains(v))
                .ok_or_else(|| format!("{s}: {kind} needs {what} from 1 to 4096 ({kind}:N)"))
        };
        match kind {
            "silent" if arg.is_empty() => Ok(Self::Silent),
            "flood" => Ok(Self::Flood {
                copies: num("a number of copies")? as u32,
            }),
            "replay" => Ok(Self::Replay {
                age: num("an age in rounds")?,
            }),
            "late" => Ok(Self::Late {
                rounds: num("a lateness in rounds")?,
            }),
            _ => Err(format!(
                "{s}: expected silent, flood:COPIES, replay:AGE or late:ROUNDS"
            )),
        }
    }
}

/// A node's state in deadline timing.
struct Deadline {
    period_ns: u64,
    /// The late window in rounds (at least 1): a frame of round `s` is used until the node
    /// closes round `s + window`.
    window: u64,
    /// Per in-link (the position in `in_nbrs`): what the network did.
    net: Vec<NetLink>,
    /// Per in-link: the rounds whose frame has arrived, from `k + 1 - window` on (at most
    /// `2 window + 1`: frames more than `window` rounds ahead are not kept).
    seen: Vec<BTreeSet<u64>>,
    /// Per in-link: the freshest frame that arrived late (after its round closed), handed
    /// over at the close of the current round unless that round's own frame is in.
    late: Vec<Option<(u64, Option<Msg>)>>,
    /// Per in-link: the ages of the freshest values delivered, round by round
    /// ([`NetLink::age_bound`]).
    ages: Vec<AgeWindow>,
    /// A compromised node's transport misbehaviour, and the frames it holds for it (at most
    /// `age + 1` or `rounds + 1` rounds of them).
    fault: Option<TransportFault>,
    held: VecDeque<(u64, Vec<Transmit>)>,
    /// Rounds closed with the observer's prediction for a lost measurement.
    predicted: u64,
    /// The driver has told the time since the epoch ([`NodeMachine::handle_timeout`]):
    /// round 0 has begun. Before, nothing goes out (round 0's frames sent at the process's
    /// start, 1.5 s early, were lost over UDP to a peer whose socket was not bound yet).
    clock: bool,
}

impl Deadline {
    /// When round `k` closes: `(k + 1) period` after the epoch.
    fn close_at(&self, k: u64) -> Duration {
        Duration::from_nanos(k.saturating_add(1).saturating_mul(self.period_ns))
    }
}

/// Inserts `v` at `k` unless something is there already; whether it was inserted.
pub(crate) fn insert_new<K: Ord, V>(map: &mut BTreeMap<K, V>, k: K, v: V) -> bool {
    match map.entry(k) {
        std::collections::btree_map::Entry::Vacant(e) => {
            e.insert(v);
            true
        }
        std::collections::btree_map::Entry::Occupied(_) => false,
    }
}

/// The bytes a garbage adversary sends: they do not decode as a body.
const UNDECODABLE: [u8; 5] = [0xff, 0xfe, 0xfd, 0x00, 0x13];

/// Node `i` at round `k`: wait for `y_i[k]`; report `zhat_i[k]`; send the round-`k` frame to
/// every live out-neighbour (a compromised node whose strategy reads the other nodes'
/// estimates first waits for the orchestrator's omniscient view of round `k`; any other
/// compromised node takes the true state from its own copy of the plant); wait until every
/// live in-neighbour's round-`k` frame is in; hand them to the [`ReceiverShim`] and call
/// [`NodeState::step`] (or the adversary's). After the last round, or on `Stop`, it sends its
/// `Stats`.
///
/// Feed it with [`handle_frame`](Self::handle_frame), then [`drive`](Self::drive), and send
/// what [`poll_transmit`](Self::poll_transmit) gives, reporting failed sends with
/// [`lost`](Self::lost); [`wanted`](Self::wanted) says what to sleep for. Nothing an input
/// frame holds can make it panic.
pub struct NodeMachine {
    run: u64,
    me: Endpoint,
    rounds: u64,
    /// `--kill-at`: the round this node does not start ([`NodeMachine::set_halt_at`]);
    /// `u64::MAX` for none.
    halt: u64,
    sc: Arc<Scenario>,
    design: Arc<Design>,
    /// The checks of every frame that arrives (size, encoding, run, MAC).
    gate: Gate,
    outs: Vec<(usize, Key)>,
    orch_key: Key,
    in_nbrs: Vec<usize>,
    /// Rows of this node's measurement.
    rows: usize,
    role: Role,
    /// A compromised node whose strategy does not read the other nodes' estimates: its own
    /// copy of the plant, at round `k` (the true state without the orchestrator's view).
    own_plant: Option<Plant>,
    shim: ReceiverShim<Msg>,
    meas: BTreeMap<u64, Vec<f64>>,
    frames: BTreeMap<(u64, usize), Option<Msg>>,
    omni: BTreeMap<u64, (Vec<f64>, Vec<f64>)>,
    dead: BTreeSet<usize>,
    stats: WireStats,
    /// Failed sends by recipient (`usize::MAX`: the orchestrator).
    losses: BTreeMap<usize, u64>,
    stop: bool,
    done: bool,
    k: u64,
    reported: Option<u64>,
    /// Rounds of reports per `Report` frame, and the reports not sent yet (from
    /// `pending_from` on).
    report_batch: u64,
    /// Lockstep: how many rounds past this node's an in-neighbour's frame may be to be kept
    /// ([`set_timing`](Self::set_timing)). An honest one is less than the plant's window
    /// ahead (it needs its measurement of the round, and the plant publishes below the
    /// recorded rounds plus the window, which this node's reports bound); a compromised one
    /// holds its key and must not make this node keep a frame for every round of the run.
    ahead: u64,
    pending: Vec<f64>,
    pending_from: u64,
    sent: Option<u64>,
    stats_sent: bool,
    out: VecDeque<Pending>,
    forged: Vec<(usize, Forged)>,
    z: Vec<f64>,
    /// Deadline timing (`None`: lockstep).
    deadline: Option<Deadline>,
}

impl Drop for NodeMachine {
    fn drop(&mut self) {
        super::wipe_keys(self.outs.iter_mut().map(|(_, k)| k));
        crate::wire::wipe(&mut self.orch_key);
    }
}

impl NodeMachine {
    /// Node `me` of a run, holding the keys of the pairs it is part of.
    pub fn new(
        sc: Arc<Scenario>,
        design: Arc<Design>,
        run: u64,
        me: usize,
        keys: &Keys,
    ) -> Result<Self, String> {
        if me >= sc.graph.len() || me >= design.plans.len() {
            return Err(format!("node {me} does not exist in the scenario"));
        }
        let me_ep = Endpoint::Node(me as u32);
        let recipients: Vec<usize> = sc.graph.out_neighbours(me).to_vec();
        let mut outs = Vec::with_capacity(recipients.len());
        for &j in &recipients {
            outs.push((j, key_of(keys, me_ep, Endpoint::Node(j as u32))?));
        }
        let orch_key = key_of(keys, me_ep, Endpoint::Orchestrator)?;
        let gate = Gate::new(&sc, run, me_ep, keys);
        let in_nbrs: Vec<usize> = sc.graph.in_neighbours(me).to_vec();
        let strategy = sc
            .adversaries
            .iter()
            .find(|(a, _)| *a == me)
            .map(|(_, s)| s);
        let own_plant = strategy
            .filter(|s| !reads_estimates(s))
            .map(|_| Plant::seeded(&sc.system, sc.seed));
        let role = match sc.adversaries.iter().find(|(a, _)| *a == me) {
            Some((_, strategy)) => Role::Compromised(Box::new(Adversary::new(
                design.plans[me].clone(),
                strategy.clone(),
                recipients,
                &sc.system,
                sc.seed,
                sc.channel,
            )?)),
            None => Role::Regular(NodeState::new(design.plans[me].clone())),
        };
        let shim = ReceiverShim::new(sc.channel, sc.seed, me, &in_nbrs);
        let rows = sc.system.c(me).nrows();
        Ok(Self {
            run,
            me: me_ep,
            rounds: sc.rounds,
            halt: u64::MAX,
            sc,
            design,
            gate,
            outs,
            orch_key,
            in_nbrs,
            rows,
            role,
            own_plant,
            shim,
            meas: BTreeMap::new(),
            frames: BTreeMap::new(),
            omni: BTreeMap::new(),
            dead: BTreeSet::new(),
            stats: WireStats::default(),
            losses: BTreeMap::new(),
            stop: false,
            done: false,
            k: 0,
            reported: None,
            report_batch: 1,
            ahead: u64::MAX,
            pending: Vec::new(),
            pending_from: 0,
            sent: None,
            stats_sent: false,
            out: VecDeque::new(),
            forged: Vec::new(),
            z: Vec::new(),
            deadline: None,
        })
    }

    /// Takes one frame as the transport delivered it: verifies it (size, encoding, run,
    /// addressee, MAC: the protocol's `Gate`) and buffers what it carries by round. A refused frame is
    /// counted by cause, a replayed one too (an authentic frame for a round already closed,
    /// or already received from that sender).
    pub fn handle_frame(&mut self, bytes: &[u8]) {
        let Some(frame) = self.gate.admit(bytes, &mut self.stats.refused) else {
            return;
        };
        let body = frame.open();
        // What is buffered by round must be of a round the run has: an authentic sender (a
        // Byzantine in-neighbour holds its key) could otherwise make this node keep a frame
        // for every round up to 2^64 (counted with the frames of another run).
        let (n, nodes) = (self.sc.system.dim(), self.sc.graph.len());
        let buffered = matches!(
            (frame.from, &body),
            (Endpoint::Node(_), _)
                | (_, Ok(Body::Measurement(_)))
                | (_, Ok(Body::Measurements { .. }))
                | (_, Ok(Body::Omniscient { .. }))
        );
        if buffered && frame.round >= self.rounds {
            self.stats.refused.wrong_run += 1;
            return;
        }
        let fresh = match frame.from {
            // Bodies of the wrong shape are refused here, not when the round is stepped:
            // `x` of the wrong length made `to_modal` index out of bounds (a panic), a
            // measurement of the wrong length made `drive` fail.
            Endpoint::Plant => match body {
                Ok(Body::Measurement(y)) if y.len() == self.rows => {
                    frame.round >= self.k && insert_new(&mut self.meas, frame.round, y)
                }
                // 2 to `MEASUREMENT_BATCH` rounds from the frame's on, every one of the run.
                Ok(Body::Measurements { rounds, values })
                    if (2..=MEASUREMENT_BATCH).contains(&rounds)
                        && values.len() == self.rows * rounds as usize
                        && frame.round.saturating_add(rounds) <= self.rounds =>
                {
                    // Fresh if any of its rounds is (a replay brings only rounds it has).
                    let mut fresh = false;
                    for r in 0..rounds as usize {
                        let round = frame.round + r as u64;
                        if round >= self.k {
                            let y = values
                                .get(r * self.rows..(r + 1) * self.rows)
                                .map(<[f64]>::to_vec)
                                .unwrap_or_default();
                            fresh |= insert_new(&mut self.meas, round, y);
                        }
                    }
                    fresh
                }
                _ => {
                    self.stats.refused.undecodable += 1;
                    true
                }
            },
            Endpoint::Orchestrator => match body {
                Ok(Body::Omniscient { x, estimates })
                    if x.len() == n && estimates.len() == n * nodes =>
                {
                    frame.round >= self.k && insert_new(&mut self.omni, frame.round, (x, estimates))
                }
                Ok(Body::Dead { node }) if (node as usize) < nodes => {
                    self.dead.insert(node as usize)
                }
                Ok(Body::Stop) => !std::mem::replace(&mut self.stop, true),
                _ => {
                    self.stats.refused.undecodable += 1;
                    true
                }
            },
            Endpoint::Node(j) => {
                let j = j as usize;
                let Ok(idx) = self.in_nbrs.binary_search(&j) else {
                    return;
                };
                let msg = match body {
                    Ok(Body::Estimate { stamp, values }) => Some(Msg::Estimate { stamp, values }),
                    Ok(Body::Nothing) => None,
                    _ => Some(Msg::Undecodable),
                };
                if self.deadline.is_some() {
                    self.deadline_frame(idx, j, frame.round, msg);
                    return;
                }
                if frame.round >= self.k.saturating_add(self.ahead) {
                    self.stats.refused.wrong_run += 1;
                    return;
                }
                frame.round >= self.k && insert_new(&mut self.frames, (frame.round, j), msg)
            }
        };
        if !fresh {
            self.stats.refused.replayed += 1;
        }
    }

    /// Runs rounds as far as the buffered inputs allow (or, after `Stop`, sends the final
    /// counters and ends). An error is a bug of the run, not something a frame can cause
    /// (a measurement of the wrong length is refused when it arrives).
    pub fn drive(&mut self) -> Result<(), String> {
        if self.done {
            return Ok(());
        }
        if self.stop {
            // An early stop (Ctrl-C, an aborted run) still reports what this node saw.
            self.queue_stats();
            self.done = true;
            return Ok(());
        }
        if let Some(d) = &self.deadline {
            // Rounds close on the clock (`handle_timeout`); here only round `k` begins, once
            // the clock has started (round 0 begins at the epoch, not at the launch).
            if d.clock {
                self.begin_round();
            }
            if self.k == self.rounds {
                self.queue_stats();
            }
            return Ok(());
        }
        while self.k < self.last() {
            if !self.round()? {
                break;
            }
        }
        if self.k == self.rounds {
            self.queue_stats();
        }
        Ok(())
    }

    /// Queues the final counters once (in deadline timing the network's counts first).
    fn queue_stats(&mut self) {
        if !self.stats_sent {
            if self.deadline.is_some() {
                self.out.push_back(Pending::NetStats);
            }
            self.out.push_back(Pending::Stats);
            self.stats_sent = true;
        }
    }

    /// Queues `zhat_i[k]` for the orchestrator (sent when its block of rounds is complete).
    fn report(&mut self, k: u64) {
        if self.reported == Some(k) {
            return;
        }
        let estimate = match &self.role {
            Role::Regular(s) => s.estimate(),
            Role::Compromised(a) => a.shadow_estimate(),
        };
        if self.pending.is_empty() {
            self.pending_from = k;
        }
        self.pending.extend_from_slice(estimate);
        self.reported = Some(k);
        // The block of rounds is complete (or the run is).
        if (k + 1).is_multiple_of(self.report_batch) || k + 1 == self.last() {
            let bytes = seal_encoded(
                &self.orch_key,
                self.run,
                self.pending_from,
                self.me,
                Endpoint::Orchestrator,
                &encode(&BodyRef::Report(&self.pending)),
            );
            self.pending.clear();
            self.out
                .push_back(Pending::Frame((Endpoint::Orchestrator, bytes)));
        }
    }

    /// Runs rounds with deadline timing (`timing` not lockstep) and the late window `window`
    /// (rounds, at least 1; the driver passes its `--window`): see [`Timing`]. Reports then
    /// go out every round. Call it before the first [`drive`](Self::drive).
    pub fn set_timing(&mut self, timing: Timing, window: u64) {
        let Timing::Deadline { period_ns, .. } = timing else {
            self.deadline = None;
            // Twice the bound, so that no honest frame is ever refused.
            self.ahead = window.max(1).saturating_mul(2).saturating_add(2);
            return;
        };
        let window = window.max(1);
        let links = self.in_nbrs.len();
        let classes = usize::try_from(window)
            .unwrap_or(LATE_CLASSES)
            .min(LATE_CLASSES);
        self.report_batch = 1;
        self.deadline = Some(Deadline {
            period_ns: period_ns.max(1),
            window,
            net: self
                .in_nbrs
                .iter()
                .map(|&j| NetLink {
                    from: j as u32,
                    late: vec![0; classes],
                    ..NetLink::default()
                })
                .collect(),
            seen: vec![BTreeSet::new(); links],
            late: (0..links).map(|_| None).collect(),
            ages: vec![AgeWindow::default(); links],
            fault: None,
            held: VecDeque::new(),
            predicted: 0,
            clock: false,
        });
    }

    /// `--kill-at N:R`: this node runs rounds `0..R` only, reports them all, and then
    /// [`halted`](Self::halted) says the driver is to kill its process (so that it falls
    /// silent at round `R` exactly, not when the orchestrator gets to it).
    pub fn set_halt_at(&mut self, round: u64) {
        self.halt = round;
    }

    /// The round of [`set_halt_at`](Self::set_halt_at) is reached: every earlier round has
    /// run and is queued for sending.
    pub fn halted(&self) -> bool {
        self.k >= self.halt && self.k < self.rounds
    }

    /// The rounds this node runs: up to the end, or to its halt.
    fn last(&self) -> u64 {
        self.rounds.min(self.halt)
    }

    /// Deadline timing: this compromised node misbehaves on the transport as `fault` says.
    /// Refused for a regular node, and in lockstep (where such a node would only stall its
    /// out-neighbours until the stall timeout).
    pub fn set_transport_fault(&mut self, fault: TransportFault) -> Result<(), String> {
        if !matches!(self.role, Role::Compromised(_)) {
            return Err(format!(
                "{}: a transport adversary must be a compromised node of the scenario",
                self.me
            ));
        }
        match self.deadline.as_mut() {
            Some(d) => {
                d.fault = Some(fault);
                Ok(())
            }
            None => Err(format!(
                "{}: transport adversaries need --timing deadline",
                self.me
            )),
        }
    }

    /// Deadline timing: a frame of round `s` from the in-neighbour at `idx` (`j`), as it is
    /// read (its arrival is judged against the round this node is in). Frames of rounds more
    /// than `window` ahead are not kept (a receiver that fell behind, or a flood): counted
    /// as expired, like frames after their round's late window; a second frame of a round
    /// is a replay.
    fn deadline_frame(&mut self, idx: usize, j: usize, s: u64, msg: Option<Msg>) {
        let k = self.k;
        let Some(d) = self.deadline.as_mut() else {
            return;
        };
        let (Some(net), Some(seen), Some(late)) =
            (d.net.get_mut(idx), d.seen.get_mut(idx), d.late.get_mut(idx))
        else {
            return;
        };
        if s.saturating_add(d.window) < k || s > k.saturating_add(d.window) {
            net.expired = net.expired.saturating_add(1);
            return;
        }
        if !seen.insert(s) {
            self.stats.refused.replayed += 1;
            return;
        }
        if s >= k {
            self.frames.insert((s, j), msg);
            return;
        }
        let class = usize::try_from(k - s)
            .unwrap_or(usize::MAX)
            .min(net.late.len());
        if let Some(c) = class.checked_sub(1).and_then(|c| net.late.get_mut(c)) {
            *c = c.saturating_add(1);
        }
        if late.as_ref().is_none_or(|(r, _)| *r < s) {
            *late = Some((s, msg));
        }
    }

    /// Deadline timing: round `k` begins (its report and frames go out), once.
    fn begin_round(&mut self) {
        let k = self.k;
        if k >= self.last() || self.sent == Some(k) {
            return;
        }
        self.report(k);
        // A strategy that would wait for the orchestrator's view is refused before the run
        // (`check_timing`); were one here, it would be silent.
        let before = self.out.len();
        let _ = self.send_round(k);
        self.sent = Some(k);
        let Some(fault) = self.deadline.as_ref().and_then(|d| d.fault) else {
            return;
        };
        // This round's frames to nodes (the report stays).
        let mut mine = Vec::new();
        let mut keep = VecDeque::new();
        for (i, p) in std::mem::take(&mut self.out).into_iter().enumerate() {
            match p {
                Pending::Frame((to @ Endpoint::Node(_), b)) if i >= before => mine.push((to, b)),
                other => keep.push_back(other),
            }
        }
        self.out = keep;
        let Some(d) = self.deadline.as_mut() else {
            return;
        };
        match fault {
            TransportFault::Silent => {}
            TransportFault::Flood { copies } => {
                for t in &mine {
                    for _ in 0..copies.max(1) {
                        self.out.push_back(Pending::Frame(t.clone()));
                    }
                }
            }
            TransportFault::Replay { age } => {
                for t in &mine {
                    self.out.push_back(Pending::Frame(t.clone()));
                }
                d.held.push_back((k, mine));
                while let Some((r, old)) = d.held.pop_front() {
                    if r + age > k {
                        d.held.push_front((r, old));
                        break;
                    }
                    if r + age == k {
                        self.out.extend(old.into_iter().map(Pending::Frame));
                    }
                }
            }
            TransportFault::Late { rounds } => {
                d.held.push_back((k, mine));
                while let Some((r, old)) = d.held.pop_front() {
                    if r + rounds > k {
                        d.held.push_front((r, old));
                        break;
                    }
                    self.out.extend(old.into_iter().map(Pending::Frame));
                }
            }
        }
    }

    /// Deadline timing: the time is `now` (since the run's epoch; a driver calls this from the
    /// epoch on, and round 0 begins with the first call). Closes every round whose deadline
    /// has passed and whose measurement is in (a node waits for its own sensor, never for
    /// another process), each with what has arrived, and begins the next. No-op in lockstep.
    pub fn handle_timeout(&mut self, now: Duration) -> Result<(), String> {
        if self.done || self.stop {
            return Ok(());
        }
        let Some(d) = self.deadline.as_mut() else {
            return Ok(());
        };
        d.clock = true;
        self.begin_round();
        while self.k < self.last()
            && self.measured(self.k)
            && self
                .deadline
                .as_ref()
                .is_some_and(|d| now >= d.close_at(self.k))
        {
            self.close_deadline_round()?;
            self.begin_round();
        }
        if self.k == self.rounds {
            self.queue_stats();
        }
        Ok(())
    }

    /// Deadline timing: when [`handle_timeout`](Self::handle_timeout) has something to do
    /// next (the current round's deadline), unless the node waits for its measurement (the
    /// plant's frame wakes it) or is done.
    pub fn poll_timeout(&self) -> Option<Duration> {
        let d = self.deadline.as_ref()?;
        (!self.done && !self.stop && self.k < self.last() && self.measured(self.k))
            .then(|| d.close_at(self.k))
    }

    /// Deadline timing: the measurement of round `k` is in, or known lost (a later one is in:
    /// the plant's frames to a node come in order, so a gap is a frame its full inbox
    /// dropped while it was stopped or slow). The round then closes with the observer's
    /// prediction in its place (no innovation), not never.
    fn measured(&self, k: u64) -> bool {
        self.meas.range(k..).next().is_some()
    }

    /// The measurement of round `k`, or (deadline timing, where it was lost) the local
    /// observer's prediction `Cbar zhat` (the innovation is then 0 up to rounding: the
    /// observer runs open loop for that round).
    fn measurement(&mut self, k: u64) -> Vec<f64> {
        if let Some(y) = self.meas.remove(&k) {
            return y;
        }
        if let Some(d) = self.deadline.as_mut() {
            d.predicted += 1;
        }
        let Endpoint::Node(me) = self.me else {
            return Vec::new();
        };
        let Some(plan) = self.design.plans.get(me as usize) else {
            return Vec::new();
        };
        let zhat = match &self.role {
            Role::Regular(s) => s.estimate(),
            Role::Compromised(a) => a.shadow_estimate(),
        };
        let obs = &plan.observer;
        (0..obs.cbar.nrows())
            .map(|r| {
                obs.modes
                    .iter()
                    .enumerate()
                    .map(|(c, &j)| obs.cbar[(r, c)] * zhat.get(j).copied().unwrap_or(0.0))
                    .sum()
            })
            .collect()
    }

    /// Deadline timing: closes round `k` with what has arrived. Per in-link the round's own
    /// frame if it is in, else the freshest late one (a delayed message, with its stamp);
    /// then the scenario's channel (the shim) on top, and the step.
    fn close_deadline_round(&mut self) -> Result<(), String> {
        let k = self.k;
        let Some(d) = self.deadline.as_mut() else {
            return Ok(());
        };
        let mut handed: Vec<Option<Msg>> = Vec::with_capacity(self.in_nbrs.len());
        for (idx, j) in self.in_nbrs.iter().enumerate() {
            let late = d.late.get_mut(idx).and_then(Option::take);
            let on_time = self.frames.remove(&(k, *j));
            let (Some(net), Some(seen)) = (d.net.get_mut(idx), d.seen.get_mut(idx)) else {
                handed.push(None);
                continue;
            };
            match on_time {
                Some(m) => {
                    net.on_time = net.on_time.saturating_add(1);
                    handed.push(m);
                }
                None => handed.push(late.and_then(|(_, m)| m)),
            }
            // The late window of round `k - window` closes now.
            if let Some(s) = k.checked_sub(d.window) {
                if !seen.contains(&s) {
                    net.lost = net.lost.saturating_add(1);
                }
            }
            let keep = (k + 1).saturating_sub(d.window);
            *seen = seen.split_off(&keep);
        }
        let mut deliveries = Vec::new();
        self.shim.round(
            k,
            |idx| handed.get_mut(idx).and_then(Option::take),
            &mut deliveries,
        );
        let n = self.sc.system.dim();
        for (from, _, m) in &deliveries {
            let (Some(idx), Msg::Estimate { stamp, values }) =
                (self.in_nbrs.iter().position(|j| j == from), m)
            else {
                continue;
            };
            // Only what the memory takes (`secest::node::Intake`): it refuses a stamp after
            // the round (a sender's lie), a vector of the wrong length, and a non-finite value
            // (per mode; here the whole frame, so a bound can only come out larger).
            if *stamp <= k && values.len() == n && values.iter().all(|v| v.is_finite()) {
                if let Some(a) = d.ages.get_mut(idx) {
                    a.delivered(*stamp);
                }
            }
        }
        for a in &mut d.ages {
            a.closed(k);
        }
        self.step(k, &deliveries)
    }

    /// Hands what arrived at round `k` to the node's step (or the adversary's shadow step)
    /// and moves to round `k + 1`.
    fn step(&mut self, k: u64, deliveries: &[(usize, u64, Msg)]) -> Result<(), String> {
        let inbox: Vec<Incoming<'_>> = deliveries
            .iter()
            .map(|(from, _, m)| Incoming {
                from: *from,
                payload: match m {
                    Msg::Estimate { stamp, values } => Payload::Estimate {
                        stamp: *stamp,
                        values,
                    },
                    Msg::Undecodable => Payload::Undecodable,
                },
            })
            .collect();
        let y = self.measurement(k);
        match &mut self.role {
            Role::Regular(s) => s.step(k, &y, &inbox).map_err(|e| e.to_string())?,
            Role::Compromised(adv) => {
                let fake = adv.measurement(&y);
                adv.step(k, &fake, &inbox).map_err(|e| e.to_string())?;
            }
        }
        drop(inbox);
        self.omni.remove(&k);
        // What is left of rounds up to `k` (the map is ordered by round first): removed from
        // the front, without visiting the later rounds' frames.
        while let Some(e) = self.frames.first_entry() {
            if e.key().0 > k {
                break;
            }
            e.remove();
        }
        if let Some(p) = &mut self.own_plant {
            p.advance();
        }
        self.k += 1;
        Ok(())
    }

    /// One step of round `k` as far as it goes; whether round `k` was completed.
    fn round(&mut self) -> Result<bool, String> {
        let k = self.k;
        if !self.meas.contains_key(&k) {
            return Ok(false);
        }
        self.report(k);
        if self.sent != Some(k) {
            if !self.send_round(k) {
                return Ok(false);
            }
            self.sent = Some(k);
        }
        // Round k from every live in-neighbour?
        let complete = self
            .in_nbrs
            .iter()
            .all(|j| self.frames.contains_key(&(k, *j)) || self.dead.contains(j));
        if !complete {
            return Ok(false);
        }
        let mut deliveries = Vec::new();
        let (frames, in_nbrs) = (&mut self.frames, &self.in_nbrs);
        self.shim.round(
            k,
            |idx| {
                in_nbrs
                    .get(idx)
                    .and_then(|j| frames.remove(&(k, *j)))
                    .flatten()
            },
            &mut deliveries,
        );
        // The measurement was checked above.
        self.step(k, &deliveries)?;
        Ok(true)
    }

    /// Packs the reports of `rounds` aligned rounds into one `Report` frame (default 1; every
    /// process of a run uses [`report_batch`](super::report_batch), and so must the
    /// recorder's [`Recorder::set_report_batch`](super::Recorder::set_report_batch)). Call it
    /// before the first [`drive`](Self::drive).
    pub fn set_report_batch(&mut self, rounds: u64) {
        // Deadline timing reports every round.
        if self.deadline.is_none() {
            self.report_batch = rounds.clamp(1, super::REPORT_BATCH);
        }
    }

    /// What this node waits for before [`drive`](Self::drive) can do anything new: its
    /// measurement of the round, the orchestrator's view (a compromised node whose strategy
    /// reads estimates), or the round's frames of its live in-neighbours that are not in.
    pub fn wanted(&self) -> Wanted {
        let k = self.k;
        if self.done || self.stop || k >= self.rounds {
            return Wanted::ORCHESTRATOR;
        }
        let measured = if self.deadline.is_some() {
            self.measured(k)
        } else {
            self.meas.contains_key(&k)
        };
        if !measured {
            // Frames of other nodes cannot help before it.
            return Wanted {
                frames: usize::MAX,
                plant: true,
            };
        }
        if self.deadline.is_some() {
            // Only the clock closes the round: frames are read when it does.
            return Wanted::ORCHESTRATOR;
        }
        if matches!(self.role, Role::Compromised(_))
            && self.own_plant.is_none()
            && !self.omni.contains_key(&k)
        {
            return Wanted::ORCHESTRATOR;
        }
        let missing = self
            .in_nbrs
            .iter()
            .filter(|j| !self.frames.contains_key(&(k, **j)) && !self.dead.contains(j))
            .count();
        Wanted {
            frames: missing.max(1),
            plant: false,
        }
    }

    /// Queues the round-`k` frame to every live out-neighbour; `false` when a compromised
    /// node still waits for its omniscient view.
    fn send_round(&mut self, k: u64) -> bool {
        let mut bodies: Vec<(usize, Vec<u8>)> = Vec::new();
        match &mut self.role {
            Role::Regular(s) => {
                // One body for every recipient.
                let body = encode(&BodyRef::Estimate {
                    stamp: k,
                    values: s.estimate(),
                });
                for (j, key) in &self.outs {
                    if self.dead.contains(j) {
                        continue;
                    }
                    let to = Endpoint::Node(*j as u32);
                    let bytes = seal_encoded(key, self.run, k, self.me, to, &body);
                    self.out.push_back(Pending::Frame((to, bytes)));
                }
                return true;
            }
            Role::Compromised(adv) => {
                let (x, estimates): (&[f64], &[f64]) = match (&self.own_plant, self.omni.get(&k)) {
                    // The strategy reads no estimate: the view's are left empty.
                    (Some(p), _) => (p.state(), &[]),
                    (None, Some((x, e))) => (x, e),
                    (None, None) => return false,
                };
                to_modal(&self.sc.system, x, &mut self.z);
                let view = View {
                    round: k,
                    z: &self.z,
                    estimates,
                    regular: &self.design.regular,
                    plans: &self.design.plans,
                };
                adv.act(&view, &mut self.forged);
                for (j, _) in &self.outs {
                    let bytes = match self.forged.iter().find(|(r, _)| r == j).map(|(_, m)| m) {
                        Some(Forged::Estimate { stamp, values }) => encode(&BodyRef::Estimate {
                            stamp: *stamp,
                            values,
                        }),
                        Some(Forged::Undecodable) => UNDECODABLE.to_vec(),
                        None => encode(&Body::Nothing),
                    };
                    bodies.push((*j, bytes));
                }
            }
        }
        for ((j, body), (_, key)) in bodies.into_iter().zip(&self.outs) {
            if self.dead.contains(&j) {
                continue;
            }
            let to = Endpoint::Node(j as u32);
            let bytes = seal_encoded(key, self.run, k, self.me, to, &body);
            self.out.push_back(Pending::Frame((to, bytes)));
        }
        true
    }

    /// The next frame to send.
    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        let body = match self.out.pop_front()? {
            Pending::Frame(t) => return Some(t),
            Pending::Stats => self.final_stats(),
            Pending::NetStats => Body::NetStats {
                links: self.net_links(),
                predicted_measurements: self.predicted_measurements(),
            },
        };
        let bytes = seal_encoded(
            &self.orch_key,
            self.run,
            self.rounds,
            self.me,
            Endpoint::Orchestrator,
            &encode(&body),
        );
        Some((Endpoint::Orchestrator, bytes))
    }

    /// Deadline timing: what the network did on every in-link so far; the rounds closed
    /// whose late window is still open count as lost when their frame is not in (the run
    /// ended before it came). Empty in lockstep.
    pub fn net_links(&self) -> Vec<NetLink> {
        let Some(d) = &self.deadline else {
            return Vec::new();
        };
        let k = self.k;
        d.net
            .iter()
            .zip(&d.seen)
            .zip(&d.ages)
            .map(|((n, seen), ages)| {
                let mut n = n.clone();
                n.age_bound = ages.window();
                let open = k.saturating_sub(d.window)..k;
                let missing = open.filter(|s| !seen.contains(s)).count() as u64;
                n.lost = n.lost.saturating_add(missing);
                n
            })
            .collect()
    }

    /// Deadline timing: the rounds closed with the observer's prediction in place of a
    /// measurement that never came (0 in lockstep).
    pub fn predicted_measurements(&self) -> u64 {
        self.deadline.as_ref().map_or(0, |d| d.predicted)
    }

    /// A frame to `to` that the transport did not deliver although `to` listens.
    pub fn lost(&mut self, to: Endpoint) {
        let j = match to {
            Endpoint::Node(j) => j as usize,
            _ => usize::MAX,
        };
        *self.losses.entry(j).or_insert(0) += 1;
    }

    /// The `Stats` frame body: refusal counters and per-in-link channel counts.
    fn final_stats(&self) -> Body {
        let mut stats = self.stats;
        stats.node = match &self.role {
            Role::Regular(s) => *s.stats(),
            Role::Compromised(_) => Default::default(),
        };
        stats.ipc_losses = self
            .losses
            .iter()
            .filter(|(j, _)| **j == usize::MAX || !self.dead.contains(j))
            .map(|(_, c)| c)
            .sum();
        let links = self
            .shim
            .counts()
            .iter()
            .map(|(from, c)| WireLink {
                from: *from as u32,
                counts: *c,
            })
            .collect();
        Body::Stats { stats, links }
    }

    /// Stopped (after `Stop`): the driver exits once the queue is empty.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Whether `to` is a node this node has been told is dead (the driver then drops what
    /// it holds for it).
    pub fn is_dead(&self, to: Endpoint) -> bool {
        matches!(to, Endpoint::Node(j) if self.dead.contains(&(j as usize)))
    }

    /// Frames of in-neighbours held for rounds not closed yet (bounded by `window + 1` per
    /// in-link in deadline timing).
    pub fn buffered_frames(&self) -> usize {
        self.frames.len()
    }

    /// The next round this node will step.
    pub fn round_now(&self) -> u64 {
        self.k
    }

    /// The runtime's counters so far (refused frames; losses are added in `Stats`).
    pub fn wire_stats(&self) -> WireStats {
        self.stats
    }
}
