//! A third driver: every machine of a run (the plant, every node, the recorder) in one
//! process, over a simulated transport. Frames in flight wait in one pool; a seeded
//! [`CounterRng`] picks which one is delivered next, so every interleaving the real transport
//! allows (per-sender order is not even kept) can be explored, and the same seed gives the
//! same run. Time is logical: a delivery takes none, and when nothing is in flight and the run
//! is not over the clock jumps to the recorder's stall deadline.
//!
//! Faults ([`Faults`]): dropped (the sender is told, as iceoryx2 tells a publisher),
//! duplicated and replayed frames, garbage bytes, forged frames (a made-up key), oversized
//! frames, and a node's death at any step, start-up included (its machine stops, what it sent
//! stays in flight, frames to it vanish, and the recorder is told as the orchestrator is when a
//! child exits).

use super::{
    keys_for, max_inbound_len, run_keys, Keys, NodeMachine, PlantMachine, RecordOutcome, Recorder,
    RecorderEvent, Timing, Transmit,
};
use crate::wire::{encode, Body, Endpoint, Frame};
use secest::rng::{CounterRng, Purpose};
use secest::sim::{Design, Scenario};
use secest::trace::ErrorTrace;
use std::sync::Arc;
use std::time::Duration;

/// What goes wrong in a harness run. Rates are per mille of deliveries.
#[derive(Clone, Debug, Default)]
pub struct Faults {
    pub drop_per_mille: u32,
    pub duplicate_per_mille: u32,
    pub replay_per_mille: u32,
    /// Frames of random bytes, put in flight at the start to random endpoints.
    pub garbage: u32,
    /// Well-formed frames in a node's name sealed with a made-up key.
    pub forged: u32,
    /// Frames longer than anything the recipient's senders can send.
    pub oversized: u32,
    /// `(node, step)`: the node dies before delivery number `step` (0: at start-up), if it has
    /// not finished its rounds by then.
    pub death: Option<(usize, u64)>,
}

/// How a harness run went.
pub struct HarnessRun {
    pub outcome: RecordOutcome,
    pub events: Vec<RecorderEvent>,
    pub delivered: u64,
    pub dropped: u64,
    /// Hostile frames (garbage, forged, oversized) delivered to a live node or the recorder
    /// while it was counting, and how many of those it counted as refused.
    pub hostile_delivered: u64,
    pub hostile_refused: u64,
    /// Replays (authentic frames delivered before, delivered again) that reached a live
    /// recipient while it was counting, and how many of those it counted as refused.
    pub replays_delivered: u64,
    pub replays_refused: u64,
    /// The round the recorder had reached when the death was applied.
    pub killed_at: Option<u64>,
}

struct Flight {
    from: Endpoint,
    to: Endpoint,
    bytes: Vec<u8>,
    hostile: bool,
    replay: bool,
}

/// The stall timeout of a harness run (logical time).
pub const STALL: Duration = Duration::from_secs(60);
const MAX_DELIVERIES: u64 = 200_000_000;
const HISTORY: usize = 512;

struct Sim {
    plant: PlantMachine,
    nodes: Vec<Option<NodeMachine>>,
    rec: Recorder,
    queue: Vec<Flight>,
    history: Vec<(Endpoint, Endpoint, Vec<u8>)>,
    rng: CounterRng,
    draws: u64,
    now: Duration,
    events: Vec<RecorderEvent>,
}

/// The keys of a harness run: a pure function of `seed`.
pub fn harness_keys(graph: &secest::graph::Graph, seed: u64) -> Keys {
    let mut rng = CounterRng::new(seed ^ 0x6b65_7973, Purpose::Adversary, u64::MAX);
    let mut i = 0u64;
    run_keys(graph, || {
        let mut k = [0u8; 32];
        for chunk in k.chunks_mut(8) {
            chunk.copy_from_slice(&rng.at(i).to_le_bytes());
            i += 1;
        }
        k
    })
}

impl Sim {
    fn draw(&mut self) -> u64 {
        let w = self.rng.at(self.draws);
        self.draws += 1;
        w
    }

    fn chance(&mut self, per_mille: u32) -> bool {
        per_mille > 0 && self.draw() % 1000 < u64::from(per_mille)
    }

    fn alive(&self, e: Endpoint) -> bool {
        match e {
            Endpoint::Node(i) => self.nodes.get(i as usize).is_some_and(|m| m.is_some()),
            _ => true,
        }
    }

    fn enqueue(&mut self, from: Endpoint, t: Option<Transmit>) -> bool {
        let Some((to, bytes)) = t else {
            return false;
        };
        // A send to a dead node's inbox reaches nobody and is no loss.
        if self.alive(to) {
            self.queue.push(Flight {
                from,
                to,
                bytes,
                hostile: false,
                replay: false,
            });
        }
        true
    }

    /// Moves what `who` wants to send into flight.
    fn collect(&mut self, who: Endpoint) {
        match who {
            Endpoint::Plant => {
                while let Some(t) = self.plant.poll_transmit() {
                    self.enqueue(who, Some(t));
                }
            }
            Endpoint::Orchestrator => {
                while let Some(t) = self.rec.poll_transmit() {
                    self.enqueue(who, Some(t));
                }
                while let Some(e) = self.rec.poll_event() {
                    self.events.push(e);
                }
            }
            Endpoint::Node(i) => loop {
                let t = match self.nodes.get_mut(i as usize) {
                    Some(Some(m)) => m.poll_transmit(),
                    _ => None,
                };
                if !self.enqueue(who, t) {
                    break;
                }
            },
        }
    }

    fn tell_lost(&mut self, from: Endpoint, to: Endpoint) {
        match from {
            Endpoint::Node(i) => {
                if let Some(Some(m)) = self.nodes.get_mut(i as usize) {
                    m.lost(to);
                }
            }
            Endpoint::Orchestrator => self.rec.lost(to),
            Endpoint::Plant => {}
        }
    }

    /// The refusal counter of `to` (every cause), while it counts.
    fn refusals(&self, to: Endpoint) -> Option<u64> {
        match to {
            Endpoint::Node(i) => match self.nodes.get(i as usize) {
                Some(Some(m)) => Some(m.wire_stats().refused.total()),
                _ => None,
            },
            Endpoint::Orchestrator => Some(self.rec.refusals().total()),
            Endpoint::Plant => Some(self.plant.refusals().total()),
        }
    }

    /// Hands one frame to its recipient; `Some(refused)` for a counting recipient.
    fn deliver(&mut self, f: &Flight) -> Result<Option<bool>, String> {
        let before = self.refusals(f.to);
        match f.to {
            Endpoint::Plant => {
                self.plant.handle_frame(&f.bytes);
                self.plant.drive();
            }
            Endpoint::Orchestrator => self.rec.handle_frame(&f.bytes, self.now),
            Endpoint::Node(i) => {
                if let Some(Some(m)) = self.nodes.get_mut(i as usize) {
                    m.handle_frame(&f.bytes);
                    m.drive()?;
                }
            }
        }
        let after = self.refusals(f.to);
        self.collect(f.to);
        Ok(before.zip(after).map(|(b, a)| a > b))
    }

    fn kill(&mut self, v: usize) {
        if let Some(slot) = self.nodes.get_mut(v) {
            *slot = None;
        }
        let to = Endpoint::Node(v as u32);
        self.queue.retain(|f| f.to != to);
        self.rec.child_exited(to, "killed by the harness", self.now);
        self.collect(Endpoint::Orchestrator);
    }
}

/// Runs `sc` with every machine in this process; `seed` picks the delivery order and the
/// faults.
pub fn run(
    sc: &Scenario,
    design: &Design,
    seed: u64,
    faults: &Faults,
) -> Result<HarnessRun, String> {
    let sc = Arc::new(sc.clone());
    let design = Arc::new(design.clone());
    let nodes = sc.graph.len();
    let run_id = seed.rotate_left(17) ^ 0x5ec0_e57a;
    let keys = harness_keys(&sc.graph, seed);
    let window = 16;
    let trace = ErrorTrace::new(&sc, &design);
    let batch = super::report_batch(&sc, window);
    let mut machines = Vec::with_capacity(nodes);
    for i in 0..nodes {
        let k = keys_for(&keys, Endpoint::Node(i as u32));
        let mut m = NodeMachine::new(sc.clone(), design.clone(), run_id, i, &k)?;
        m.set_report_batch(batch);
        m.set_timing(Timing::Lockstep, window);
        machines.push(Some(m));
    }
    let mut rec = Recorder::new(
        sc.clone(),
        &design,
        run_id,
        &keys_for(&keys, Endpoint::Orchestrator),
        trace,
        STALL,
        Duration::ZERO,
    )?;
    rec.set_report_batch(batch);
    rec.set_timing(Timing::Lockstep, window);
    let mut sim = Sim {
        plant: PlantMachine::new(&sc, run_id, window, &keys_for(&keys, Endpoint::Plant))?,
        nodes: machines,
        rec,
        queue: Vec::new(),
        history: Vec::new(),
        rng: CounterRng::new(seed, Purpose::Adversary, u64::MAX - 1),
        draws: 0,
        now: Duration::ZERO,
        events: Vec::new(),
    };
    inject(&mut sim, &sc, run_id, faults);
    sim.plant.drive();
    sim.collect(Endpoint::Plant);
    for i in 0..nodes {
        if let Some(Some(m)) = sim.nodes.get_mut(i) {
            m.drive()?;
        }
        sim.collect(Endpoint::Node(i as u32));
    }

    let (mut delivered, mut dropped, mut hostile_delivered, mut hostile_refused) = (0, 0, 0, 0);
    let (mut replays_delivered, mut replays_refused) = (0, 0);
    let mut killed_at = None;
    let mut step = 0u64;
    let mut death = faults.death;
    while !sim.rec.is_over() {
        if let Some((v, at)) = death {
            if step >= at {
                let unfinished =
                    matches!(sim.nodes.get(v), Some(Some(m)) if m.round_now() < sc.rounds);
                if unfinished {
                    killed_at = Some(sim.rec.recorded());
                    sim.kill(v);
                }
                death = None;
                continue;
            }
        }
        if sim.queue.is_empty() {
            // Nothing in flight: nothing will happen until the stall watchdog fires.
            let deadline = sim.rec.poll_timeout().unwrap_or(sim.now);
            sim.now = deadline.max(sim.now) + Duration::from_millis(1);
            sim.rec.handle_timeout(sim.now);
            continue;
        }
        step += 1;
        if step > MAX_DELIVERIES {
            return Err("the harness run does not end".into());
        }
        let idx = (sim.draw() % sim.queue.len() as u64) as usize;
        let f = sim.queue.swap_remove(idx);
        if !f.hostile && sim.chance(faults.drop_per_mille) {
            dropped += 1;
            sim.tell_lost(f.from, f.to);
            continue;
        }
        if !f.hostile && sim.chance(faults.duplicate_per_mille) {
            sim.queue.push(Flight {
                from: f.from,
                to: f.to,
                bytes: f.bytes.clone(),
                hostile: false,
                replay: false,
            });
        }
        if !sim.history.is_empty() && sim.chance(faults.replay_per_mille) {
            let h = (sim.draw() % sim.history.len() as u64) as usize;
            let (from, to, bytes) = sim.history[h].clone();
            if sim.alive(to) {
                sim.queue.push(Flight {
                    from,
                    to,
                    bytes,
                    hostile: false,
                    replay: true,
                });
            }
        }
        delivered += 1;
        let refused = sim.deliver(&f)?;
        if f.hostile {
            if let Some(r) = refused {
                hostile_delivered += 1;
                hostile_refused += u64::from(r);
            }
        } else if f.replay {
            if let Some(r) = refused {
                replays_delivered += 1;
                replays_refused += u64::from(r);
            }
        } else if faults.replay_per_mille > 0 {
            if sim.history.len() >= HISTORY {
                let h = (sim.draw() % HISTORY as u64) as usize;
                sim.history[h] = (f.from, f.to, f.bytes);
            } else {
                sim.history.push((f.from, f.to, f.bytes));
            }
        }
    }

    // Stop everyone and collect the stragglers' counters, as the orchestrator does.
    sim.rec.begin_stop();
    sim.collect(Endpoint::Orchestrator);
    while !sim.queue.is_empty() && sim.rec.awaiting_stats() {
        let idx = (sim.draw() % sim.queue.len() as u64) as usize;
        let f = sim.queue.swap_remove(idx);
        delivered += 1;
        sim.deliver(&f)?;
    }
    Ok(HarnessRun {
        outcome: sim.rec.finish(),
        events: sim.events,
        delivered,
        dropped,
        hostile_delivered,
        hostile_refused,
        replays_delivered,
        replays_refused,
        killed_at,
    })
}

/// Puts the hostile frames of `faults` in flight.
fn inject(sim: &mut Sim, sc: &Scenario, run_id: u64, faults: &Faults) {
    let nodes = sc.graph.len() as u64;
    let n = sc.system.dim();
    let target = |sim: &mut Sim| -> Endpoint {
        let w = sim.draw() % (nodes + 2);
        match w {
            w if w < nodes => Endpoint::Node(w as u32),
            w if w == nodes => Endpoint::Plant,
            _ => Endpoint::Orchestrator,
        }
    };
    for _ in 0..faults.garbage {
        let to = target(sim);
        let len = (sim.draw() % 96) as usize;
        let bytes: Vec<u8> = (0..len).map(|_| sim.draw() as u8).collect();
        push_hostile(sim, to, bytes);
    }
    for _ in 0..faults.forged {
        let to = target(sim);
        let from = Endpoint::Node((sim.draw() % nodes.max(1)) as u32);
        let round = sim.draw() % sc.rounds.max(1);
        let body = match sim.draw() % 3 {
            0 => Body::Estimate {
                stamp: round,
                values: vec![1e9; n],
            },
            1 => Body::Report(vec![f64::NAN; n]),
            _ => Body::Stop,
        };
        let f = Frame::seal(&[0x42; 32], run_id, round, from, to, &body);
        push_hostile(sim, to, encode(&f));
    }
    for _ in 0..faults.oversized {
        let to = target(sim);
        let len = max_inbound_len(sc, to) + 1 + (sim.draw() % 4096) as usize;
        let f = Frame::seal_bytes(&[0x42; 32], run_id, 0, Endpoint::Plant, to, vec![0; len]);
        push_hostile(sim, to, encode(&f));
    }
}

fn push_hostile(sim: &mut Sim, to: Endpoint, bytes: Vec<u8>) {
    sim.queue.push(Flight {
        from: Endpoint::Orchestrator,
        to,
        bytes,
        hostile: true,
        replay: false,
    });
}

/// What the network does in a deadline-timed harness run ([`run_deadline`]). Time is
/// logical; every frame takes a seeded latency in `[0, period / 4)`, plus what is set here.
#[derive(Clone, Debug)]
pub struct DeadlineNet {
    /// The round period (logical time).
    pub period: Duration,
    /// The late window in rounds (the runtime's `--window`).
    pub window: u64,
    /// Links `(from, to)` whose frames arrive this many periods late.
    pub late_links: Vec<((usize, usize), u64)>,
    /// Frames between nodes lost by the network, per mille (keyed by the seeded draws).
    pub loss_per_mille: u32,
    /// Nodes stopped (SIGSTOP) from the start of round `from` until round `until` (`None`:
    /// to the end): they read nothing, send nothing, and what is sent to them waits in their
    /// inbox, which holds at most `inbox` frames (the rest is lost).
    pub stopped: Vec<(usize, u64, Option<u64>)>,
    pub inbox: usize,
    /// Compromised nodes that misbehave on the transport.
    pub transport: Vec<(usize, super::TransportFault)>,
    /// The plant's frames to the orchestrator lost, per mille (a slow orchestrator's full
    /// inbox).
    pub truth_loss_per_mille: u32,
}

impl DeadlineNet {
    /// A network without faults.
    pub fn clean(period: Duration, window: u64) -> Self {
        Self {
            period,
            window,
            late_links: Vec::new(),
            loss_per_mille: 0,
            stopped: Vec::new(),
            inbox: 64,
            transport: Vec::new(),
            truth_loss_per_mille: 0,
        }
    }
}

/// How a deadline-timed harness run went.
pub struct DeadlineRun {
    pub outcome: RecordOutcome,
    pub events: Vec<RecorderEvent>,
    /// Frames between nodes the network dropped (loss and full inboxes).
    pub net_dropped: u64,
    /// Frames between nodes put on the network.
    pub net_sent: u64,
    /// The logical time at which the run was over.
    pub ended_at: Duration,
}

struct Timed {
    at: Duration,
    seq: u64,
    from: Endpoint,
    to: Endpoint,
    bytes: Vec<u8>,
}

/// Runs `sc` in deadline timing with every machine in this process, over a simulated network
/// with logical time (`net`); `seed` draws latencies, losses and the order of simultaneous
/// deliveries. Nothing here waits for a machine: a stopped node simply does not run.
pub fn run_deadline(
    sc: &Scenario,
    design: &Design,
    seed: u64,
    net: &DeadlineNet,
) -> Result<DeadlineRun, String> {
    let timing = super::Timing::Deadline {
        period_ns: u64::try_from(net.period.as_nanos()).unwrap_or(u64::MAX),
        epoch_unix_ns: 0,
    };
    super::check_timing(sc, timing)?;
    let sc = Arc::new(sc.clone());
    let design = Arc::new(design.clone());
    let nodes = sc.graph.len();
    let run_id = seed.rotate_left(17) ^ 0x5ec0_e57a;
    let keys = harness_keys(&sc.graph, seed);
    let window = net.window.max(1);
    let trace = ErrorTrace::new(&sc, &design);
    let mut machines = Vec::with_capacity(nodes);
    for i in 0..nodes {
        let k = keys_for(&keys, Endpoint::Node(i as u32));
        let mut m = NodeMachine::new(sc.clone(), design.clone(), run_id, i, &k)?;
        m.set_timing(timing, window);
        if let Some((_, f)) = net.transport.iter().find(|(v, _)| *v == i) {
            m.set_transport_fault(*f)?;
        }
        machines.push(m);
    }
    let mut rec = Recorder::new(
        sc.clone(),
        &design,
        run_id,
        &keys_for(&keys, Endpoint::Orchestrator),
        trace,
        STALL,
        Duration::ZERO,
    )?;
    rec.set_timing(timing, window);
    let mut plant = PlantMachine::new(&sc, run_id, window, &keys_for(&keys, Endpoint::Plant))?;
    plant.set_timing(timing);
    let period_ns = u64::try_from(net.period.as_nanos())
        .unwrap_or(u64::MAX)
        .max(4);
    let stopped_at = |i: usize, now: Duration| {
        let r = u64::try_from(now.as_nanos() / u128::from(period_ns)).unwrap_or(u64::MAX);
        net.stopped
            .iter()
            .any(|&(v, from, until)| v == i && r >= from && until.is_none_or(|u| r < u))
    };
    let mut w = Wire {
        net,
        period_ns,
        rng: CounterRng::new(seed, Purpose::Adversary, u64::MAX - 2),
        draws: 0,
        flights: Vec::new(),
        seq: 0,
        dropped: 0,
        sent: 0,
    };
    let mut waiting: Vec<Vec<Timed>> = (0..nodes).map(|_| Vec::new()).collect();
    let mut events = Vec::new();
    let mut now = Duration::ZERO;
    let mut steps = 0u64;
    // Start: everyone drives once at time 0.
    plant.handle_timeout(now);
    while let Some(t) = plant.poll_transmit() {
        w.send(Endpoint::Plant, t, now);
    }
    for (i, m) in machines.iter_mut().enumerate() {
        m.drive()?;
        m.handle_timeout(now)?;
        while let Some(t) = m.poll_transmit() {
            w.send(Endpoint::Node(i as u32), t, now);
        }
    }
    while !rec.is_over() {
        steps += 1;
        if steps > MAX_DELIVERIES {
            return Err("the deadline harness run does not end".into());
        }
        // The next moment anything happens.
        let mut next = w.flights.iter().map(|f| f.at).min();
        let mut consider = |t: Option<Duration>| {
            if let Some(t) = t {
                next = Some(next.map_or(t, |n: Duration| n.min(t)));
            }
        };
        consider(plant.poll_timeout());
        consider(rec.poll_timeout());
        for (i, m) in machines.iter().enumerate() {
            if !stopped_at(i, now) {
                consider(m.poll_timeout());
            }
        }
        for s in &net.stopped {
            if let Some(u) = s.2 {
                let t = Duration::from_nanos(u.saturating_mul(period_ns));
                if t > now {
                    consider(Some(t));
                }
            }
        }
        let Some(t) = next else {
            return Err("nothing left to happen but the run is not over".into());
        };
        now = now.max(t);
        // Deliveries due now, in a seeded order.
        let mut due: Vec<Timed> = Vec::new();
        let mut k = 0;
        while k < w.flights.len() {
            if w.flights[k].at <= now {
                due.push(w.flights.swap_remove(k));
            } else {
                k += 1;
            }
        }
        due.sort_by_key(|f| (f.at, f.seq));
        // Resumed nodes read what waited in their inbox first.
        for (i, w) in waiting.iter_mut().enumerate() {
            if !w.is_empty() && !stopped_at(i, now) {
                let mut first = std::mem::take(w);
                first.append(&mut due);
                due = first;
            }
        }
        for f in due {
            match f.to {
                Endpoint::Plant => plant.handle_frame(&f.bytes),
                Endpoint::Orchestrator => rec.handle_frame(&f.bytes, now),
                Endpoint::Node(i) => {
                    let i = i as usize;
                    if stopped_at(i, now) {
                        if waiting[i].len() < net.inbox {
                            waiting[i].push(f);
                        } else if matches!(f.from, Endpoint::Node(_)) {
                            w.dropped += 1;
                        }
                        continue;
                    }
                    if let Some(m) = machines.get_mut(i) {
                        m.handle_frame(&f.bytes);
                        m.drive()?;
                    }
                }
            }
        }
        plant.handle_timeout(now);
        while let Some(t) = plant.poll_transmit() {
            w.send(Endpoint::Plant, t, now);
        }
        for (i, m) in machines.iter_mut().enumerate() {
            if stopped_at(i, now) {
                continue;
            }
            m.drive()?;
            m.handle_timeout(now)?;
            while let Some(t) = m.poll_transmit() {
                w.send(Endpoint::Node(i as u32), t, now);
            }
        }
        rec.handle_timeout(now);
        while let Some(t) = rec.poll_transmit() {
            w.send(Endpoint::Orchestrator, t, now);
        }
        while let Some(e) = rec.poll_event() {
            events.push(e);
        }
    }
    let ended_at = now;
    rec.begin_stop();
    while let Some(t) = rec.poll_transmit() {
        w.send(Endpoint::Orchestrator, t, now);
    }
    // The stragglers' counters, as the orchestrator collects them (a stopped node has none).
    w.flights.sort_by_key(|f| (f.at, f.seq));
    let mut rounds = 0;
    while !w.flights.is_empty() && rec.awaiting_stats() && rounds < 16 {
        rounds += 1;
        for f in std::mem::take(&mut w.flights) {
            match f.to {
                Endpoint::Orchestrator => rec.handle_frame(&f.bytes, now),
                Endpoint::Plant => plant.handle_frame(&f.bytes),
                Endpoint::Node(i) => {
                    let i = i as usize;
                    if stopped_at(i, now) {
                        continue;
                    }
                    if let Some(m) = machines.get_mut(i) {
                        m.handle_frame(&f.bytes);
                        m.drive()?;
                        while let Some(t) = m.poll_transmit() {
                            w.send(Endpoint::Node(i as u32), t, now);
                        }
                    }
                }
            }
        }
        while let Some(t) = plant.poll_transmit() {
            w.send(Endpoint::Plant, t, now);
        }
    }
    Ok(DeadlineRun {
        outcome: rec.finish(),
        events,
        net_dropped: w.dropped,
        net_sent: w.sent,
        ended_at,
    })
}

/// The simulated network of [`run_deadline`].
struct Wire<'a> {
    net: &'a DeadlineNet,
    period_ns: u64,
    rng: CounterRng,
    draws: u64,
    flights: Vec<Timed>,
    seq: u64,
    dropped: u64,
    sent: u64,
}

impl Wire<'_> {
    fn draw(&mut self) -> u64 {
        self.draws += 1;
        self.rng.at(self.draws)
    }

    /// Puts a frame sent at `now` in flight (or loses it).
    fn send(&mut self, from: Endpoint, t: Transmit, now: Duration) {
        let (to, bytes) = t;
        let mut at = now + Duration::from_nanos(self.draw() % (self.period_ns / 4));
        let truth_loss = self.net.truth_loss_per_mille;
        if (from, to) == (Endpoint::Plant, Endpoint::Orchestrator)
            && truth_loss > 0
            && self.draw() % 1000 < u64::from(truth_loss)
        {
            return;
        }
        if let (Endpoint::Node(a), Endpoint::Node(b)) = (from, to) {
            self.sent += 1;
            let loss = self.net.loss_per_mille;
            if loss > 0 && self.draw() % 1000 < u64::from(loss) {
                self.dropped += 1;
                return;
            }
            let late = self
                .net
                .late_links
                .iter()
                .find(|((x, y), _)| *x == a as usize && *y == b as usize);
            if let Some((_, d)) = late {
                at += Duration::from_nanos(d.saturating_mul(self.period_ns));
            }
        }
        self.seq += 1;
        self.flights.push(Timed {
            at,
            seq: self.seq,
            from,
            to,
            bytes,
        });
    }
}
