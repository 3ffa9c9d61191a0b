//! The orchestrator's side of the round protocol: the recorder and supervisor of a run.

use super::node::insert_new;
use super::{key_of, reads_estimates, Gate, Keys, Timing, Transmit, Wanted};
use crate::wire::{
    encode, seal_encoded, Body, Endpoint, Key, NetLink, Refusals, WireLink, WireStats,
};
use secest::channel::LinkCounts;
use secest::node::NodeStats;
use secest::sim::{to_modal, Design, Plant, RoundView, Scenario, Sink};
use secest::trace::ErrorTrace;
use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;
use std::time::Duration;

/// What the recorder tells its driver.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RecorderEvent {
    /// Rounds `0..recorded` are recorded (progress bars, status files).
    Recorded(u64),
    /// A node process died; it is silent from `round` on and everyone has been told.
    NodeDead {
        node: usize,
        round: u64,
        status: String,
    },
}

/// What a run produced, once it is over.
pub struct RecordOutcome {
    pub trace: ErrorTrace,
    pub rounds_completed: u64,
    pub interrupted: bool,
    /// Why the run ended early, if it did.
    pub aborted: Option<String>,
    /// Nodes that died, with the first round they did not report.
    pub crashed: Vec<(usize, u64)>,
    /// Every process's refusals (the recorder's, the plant's, every node's that reported):
    /// frames that failed authentication ([`Refusals::auth_failures`]) and frames refused
    /// for what they are ([`Refusals::bad_frames`]).
    pub auth_failures: u64,
    pub bad_frames: u64,
    /// The same, by cause, summed over every process.
    pub refused: Refusals,
    /// Each process's refusals: the orchestrator's, the plant's (when it reported them) and
    /// every node's that sent its `Stats`.
    pub refused_by: Vec<(Endpoint, Refusals)>,
    pub ipc_losses: u64,
    /// Per link `(from, to)`, in the order of each recipient's in-neighbours.
    pub links: Vec<((usize, usize), LinkCounts)>,
    pub node_stats: Vec<NodeStats>,
    /// Deadline timing only: what the network did, and the reports that missed their round.
    pub deadline: Option<DeadlineOutcome>,
}

/// What a deadline-timed run measured (see [`Timing`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DeadlineOutcome {
    pub period: Duration,
    /// The late window in rounds.
    pub window: u64,
    /// Per link `(from, to)` whose receiver sent its counts, in the order of each
    /// recipient's in-neighbours: on time, late by how many rounds, lost.
    pub links: Vec<((usize, usize), NetLink)>,
    /// Nodes that sent no network counts (stopped, or dead), or counts of only some of
    /// their in-links.
    pub unreported_links: Vec<usize>,
    /// Per node: rounds recorded without its report (it was not in by the round's recording
    /// deadline).
    pub missing_reports: Vec<u64>,
    /// Per node: whether its report of the last recorded round was missing.
    pub missing_at_end: Vec<bool>,
    /// Reports that came after their round was recorded.
    pub late_reports: u64,
    /// Rounds whose plant state frame was not in by the recording deadline (recorded with
    /// the recorder's own copy of the plant, the same bits).
    pub truth_missing: u64,
    /// Per node: the rounds it closed with its observer's prediction for a measurement that
    /// never came (its frame dropped by a full inbox while it was stopped or slow); `None`
    /// for a node that sent no counts.
    pub predicted_measurements: Vec<Option<u64>>,
}

/// The recorder's state in deadline timing.
struct RecDeadline {
    period_ns: u64,
    window: u64,
    net: BTreeMap<usize, (Vec<NetLink>, u64)>,
    missing: Vec<u64>,
    missing_at_end: Vec<bool>,
    late_reports: u64,
    truth_missing: u64,
}

impl RecDeadline {
    /// When round `r` is recorded with what is in: once every node's late window for it has
    /// closed, `(r + 1 + window) period` after the epoch.
    fn record_at(&self, r: u64) -> Duration {
        Duration::from_nanos(
            r.saturating_add(1)
                .saturating_add(self.window)
                .saturating_mul(self.period_ns),
        )
    }
    /// After the last round is recorded, how long the live nodes' counters are waited for.
    fn stats_grace(&self) -> Duration {
        Duration::from_nanos(self.window.saturating_add(1).saturating_mul(self.period_ns) * 2)
            .max(Duration::from_millis(500))
    }
}

/// Records round `k` into the [`ErrorTrace`] when it has `x[k]` from the plant and the
/// report of every live node, then sends each live compromised node whose strategy reads
/// estimates ([`reads_estimates`](super::reads_estimates)) its omniscient view of round `k`,
/// and the plant one `Progress` for the last round recorded (one per batch of rounds
/// recorded together). A node's death (told by the driver, which sees its
/// process exit) is recorded with the round it stopped at and announced to everyone; the
/// plant's death before the last round, an interrupt, or no recorded round for
/// `stall_timeout` (the deadline of [`poll_timeout`](Self::poll_timeout)) end the run. The
/// run is over when every round is recorded and every live node has sent its `Stats`; then
/// [`begin_stop`](Self::begin_stop) sends `Stop` and collects the stragglers' `Stats`.
pub struct Recorder {
    run: u64,
    nodes: usize,
    n: usize,
    rounds: u64,
    sc: Arc<Scenario>,
    regular: Vec<bool>,
    /// The compromised nodes that get the omniscient view (their strategy reads estimates).
    viewers: Vec<usize>,
    gate: Gate,
    outbound: BTreeMap<Endpoint, Key>,
    stall: Duration,
    trace: ErrorTrace,
    /// Per round: every node's report (`nodes x n`, zeros where missing) and which are in.
    reports: BTreeMap<u64, (Vec<f64>, Vec<bool>)>,
    /// Rounds per `Report` frame (see [`set_report_batch`](Self::set_report_batch)).
    report_batch: u64,
    /// How many rounds past the recorder's a report may begin ([`set_timing`](Self::set_timing)):
    /// an honest node is never further ahead than the plant's window, and a compromised one
    /// (it holds its key) must not make the recorder buffer every node's slot of every
    /// round of the run.
    ahead: u64,
    truth: BTreeMap<u64, Vec<f64>>,
    stats: BTreeMap<usize, (WireStats, Vec<WireLink>)>,
    dead_at: BTreeMap<usize, u64>,
    reported_rounds: Vec<u64>,
    crashed: Vec<(usize, u64)>,
    next: u64,
    last_move: Duration,
    own_losses: u64,
    refused: Refusals,
    /// The plant's refusals, sent on `Stop`.
    plant_refused: Option<Refusals>,
    /// The frames the plant's outboxes lost, as it said on `Stop`.
    plant_losses: u64,
    plant_dead: bool,
    /// `--kill-at plant:R`: no round from `R` on is recorded (the plant is killed once
    /// round `R - 1` is; it has run ahead of it by then).
    plant_halt: u64,
    interrupted: bool,
    aborted: Option<String>,
    finished: bool,
    stopping: bool,
    out: VecDeque<Transmit>,
    events: VecDeque<RecorderEvent>,
    /// Deadline timing (`None`: lockstep).
    deadline: Option<RecDeadline>,
    /// When the last round was recorded.
    last_recorded_at: Option<Duration>,
    /// Deadline timing: a copy of the plant at round `next`, for a state whose frame was lost.
    own_plant: Option<Plant>,
}

impl Recorder {
    /// The recorder of a run, started at `now`; `keys` are the orchestrator's pairs.
    pub fn new(
        sc: Arc<Scenario>,
        design: &Design,
        run: u64,
        keys: &Keys,
        trace: ErrorTrace,
        stall_timeout: Duration,
        now: Duration,
    ) -> Result<Self, String> {
        let nodes = sc.graph.len();
        let me = Endpoint::Orchestrator;
        let mut outbound = BTreeMap::new();
        for e in (0..nodes)
            .map(|i| Endpoint::Node(i as u32))
            .chain([Endpoint::Plant])
        {
            outbound.insert(e, key_of(keys, me, e)?);
        }
        let gate = Gate::new(&sc, run, me, keys);
        let viewers = sc
            .adversaries
            .iter()
            .filter(|(_, s)| reads_estimates(s))
            .map(|(a, _)| *a)
            .collect();
        Ok(Self {
            run,
            nodes,
            n: sc.system.dim(),
            rounds: sc.rounds,
            sc,
            regular: design.regular.clone(),
            viewers,
            gate,
            outbound,
            stall: stall_timeout,
            // The verdict's rounding floors are the design's, whoever built the trace.
            trace: trace.with_observers(design),
            reports: BTreeMap::new(),
            report_batch: 1,
            ahead: u64::MAX,
            truth: BTreeMap::new(),
            stats: BTreeMap::new(),
            dead_at: BTreeMap::new(),
            reported_rounds: vec![0; nodes],
            crashed: Vec::new(),
            next: 0,
            last_move: now,
            own_losses: 0,
            refused: Refusals::default(),
            plant_refused: None,
            plant_losses: 0,
            plant_dead: false,
            plant_halt: u64::MAX,
            interrupted: false,
            aborted: None,
            finished: false,
            stopping: false,
            out: VecDeque::new(),
            events: VecDeque::new(),
            deadline: None,
            last_recorded_at: None,
            own_plant: None,
        })
    }

    /// Records in deadline timing ([`Timing`]) with the nodes' late window `window`: round
    /// `r` is recorded when every live report is in, or at `(r + 1 + window) period` with
    /// what is in (a missing report is recorded as missing: that node counts as not
    /// regular in that round, and `missing_reports` says how often); a report that comes
    /// after its round was recorded is counted (`late_reports`), not refused. Once the last
    /// round is recorded the live nodes' counters are waited for at most
    /// `max(2 (window + 1) period, 0.5 s)`. Reports then come every round. Call it before
    /// the first frame.
    pub fn set_timing(&mut self, timing: Timing, window: u64) {
        // Lockstep: the plant publishes rounds below `next + window`, and a node reports a
        // round only once it has that round's measurement. Deadline timing: a node reports
        // round `r` from `r period` on, and rounds are recorded `window + 1` periods after
        // theirs (counted from the clock's round, below). Twice that, so that an honest
        // node (or a clock a little ahead) is never refused.
        self.ahead = window.max(1).saturating_mul(2).saturating_add(2);
        self.own_plant = match timing {
            Timing::Lockstep => None,
            Timing::Deadline { .. } => Some(Plant::seeded(&self.sc.system, self.sc.seed)),
        };
        self.deadline = match timing {
            Timing::Lockstep => None,
            Timing::Deadline { period_ns, .. } => {
                self.report_batch = 1;
                Some(RecDeadline {
                    period_ns: period_ns.max(1),
                    window: window.max(1),
                    net: BTreeMap::new(),
                    missing: vec![0; self.nodes],
                    missing_at_end: vec![false; self.nodes],
                    late_reports: 0,
                    truth_missing: 0,
                })
            }
        };
    }

    /// Takes one frame as the transport delivered it at `now`. A refused frame is counted by
    /// cause (the protocol's `Gate`), a replayed one too (an authentic frame for a round already recorded,
    /// or already received from that sender).
    pub fn handle_frame(&mut self, bytes: &[u8], now: Duration) {
        if self.stopping {
            self.handle_late(bytes);
            return;
        }
        let Some(f) = self.gate.admit(bytes, &mut self.refused) else {
            return;
        };
        let n = self.n;
        // Truth and reports are buffered by round: one of a round the run does not have
        // would be kept forever (a compromised node holds its key to the orchestrator).
        let body = f.open();
        if matches!(body, Ok(Body::Truth(_)) | Ok(Body::Report(_))) && f.round >= self.rounds {
            self.refused.wrong_run += 1;
            return;
        }
        match (f.from, body) {
            (Endpoint::Plant, Ok(Body::Truth(x))) if x.len() == n => {
                if f.round < self.next || !insert_new(&mut self.truth, f.round, x) {
                    self.refused.replayed += 1;
                }
            }
            // The reports of `count` consecutive rounds from `f.round` on.
            (Endpoint::Node(i), Ok(Body::Report(z)))
                if n > 0
                    && z.len().is_multiple_of(n)
                    && (1..=super::REPORT_BATCH as usize).contains(&(z.len() / n))
                    && f.round.saturating_add((z.len() / n) as u64) <= self.rounds
                    && (i as usize) < self.nodes =>
            {
                let (i, nodes) = (i as usize, self.nodes);
                let count = (z.len() / n) as u64;
                // A report of a round already recorded or already in is a replay (or the
                // last frames of a node declared dead): authentic, but too late.
                let seen = (f.round..f.round + count)
                    .any(|r| self.reports.get(&r).is_some_and(|(_, have)| have[i]));
                if f.round < self.next && !seen && f.round >= self.reported_rounds[i] {
                    if let Some(d) = self.deadline.as_mut() {
                        // Deadline timing: the round was recorded without it.
                        d.late_reports += 1;
                        self.reported_rounds[i] = f.round + count;
                        return;
                    }
                }
                if f.round < self.next || seen {
                    self.refused.replayed += 1;
                    return;
                }
                let clock_round = self
                    .deadline
                    .as_ref()
                    .map_or(0, |d| (now.as_nanos() / u128::from(d.period_ns)) as u64);
                if f.round >= self.next.max(clock_round).saturating_add(self.ahead) {
                    // Further ahead than any honest node can be: not buffered.
                    self.refused.wrong_run += 1;
                    return;
                }
                for (r, zr) in (f.round..).zip(z.chunks_exact(n)) {
                    let (values, have) = self
                        .reports
                        .entry(r)
                        .or_insert_with(|| (vec![0.0; nodes * n], vec![false; nodes]));
                    values[i * n..(i + 1) * n].copy_from_slice(zr);
                    have[i] = true;
                }
                self.reported_rounds[i] = self.reported_rounds[i].max(f.round + count);
            }
            (Endpoint::Node(i), Ok(Body::Stats { stats, links })) if (i as usize) < self.nodes => {
                if !insert_new(&mut self.stats, i as usize, (stats, links)) {
                    self.refused.replayed += 1;
                }
            }
            (
                Endpoint::Node(i),
                Ok(Body::NetStats {
                    links,
                    predicted_measurements,
                }),
            ) if (i as usize) < self.nodes && self.deadline.is_some() => {
                if let Some(d) = self.deadline.as_mut() {
                    if !insert_new(&mut d.net, i as usize, (links, predicted_measurements)) {
                        self.refused.replayed += 1;
                    }
                }
            }
            _ => self.refused.undecodable += 1,
        }
        self.record(now);
        self.check_finished(now);
    }

    /// After `Stop`: only the counters of nodes that had not finished, and the plant's, are
    /// still wanted.
    fn handle_late(&mut self, bytes: &[u8]) {
        let mut ignored = Refusals::default();
        let Some(f) = self.gate.admit(bytes, &mut ignored) else {
            return;
        };
        match (f.from, f.open()) {
            (Endpoint::Node(i), Ok(Body::Stats { stats, links })) if (i as usize) < self.nodes => {
                self.stats.entry(i as usize).or_insert((stats, links));
            }
            (Endpoint::Plant, Ok(Body::Refused(r))) => {
                self.plant_refused.get_or_insert(r);
            }
            (Endpoint::Plant, Ok(Body::PlantLosses(n))) => {
                self.plant_losses = self.plant_losses.max(n);
            }
            (
                Endpoint::Node(i),
                Ok(Body::NetStats {
                    links,
                    predicted_measurements,
                }),
            ) if (i as usize) < self.nodes => {
                if let Some(d) = self.deadline.as_mut() {
                    d.net
                        .entry(i as usize)
                        .or_insert((links, predicted_measurements));
                }
            }
            _ => {}
        }
    }

    /// Records every complete round.
    fn record(&mut self, now: Duration) {
        let (nodes, n) = (self.nodes, self.n);
        let first = self.next;
        while self.next < self.rounds.min(self.plant_halt) {
            let next = self.next;
            let x: Vec<f64> = match self.truth.get(&next) {
                Some(x) => x.clone(),
                None => match (&mut self.deadline, &self.own_plant) {
                    // Deadline timing: the plant's frame of the round was lost (a full inbox
                    // while this process was slow): the recorder's own copy of the plant
                    // (the simulator's `Plant`, the same bits) has `x[k]`.
                    (Some(d), Some(p)) if now >= d.record_at(next) => {
                        d.truth_missing += 1;
                        p.state().to_vec()
                    }
                    _ => break,
                },
            };
            let x = &x;
            let have = |i: usize| {
                self.reports
                    .get(&next)
                    .is_some_and(|(_, have)| have.get(i).copied().unwrap_or(false))
            };
            let complete =
                (0..nodes).all(|i| self.dead_at.get(&i).is_some_and(|&d| d <= next) || have(i));
            let due = self
                .deadline
                .as_ref()
                .is_some_and(|d| now >= d.record_at(next));
            if !complete && !due {
                break;
            }
            if let Some(d) = self.deadline.as_mut() {
                for i in 0..nodes {
                    let missing = !have(i) && self.dead_at.get(&i).is_none_or(|&r| r > next);
                    if missing {
                        d.missing[i] += 1;
                    }
                    d.missing_at_end[i] = missing;
                }
            }
            let mut regular = self.regular.clone();
            for (i, reg) in regular.iter_mut().enumerate() {
                if !have(i) || self.dead_at.get(&i).is_some_and(|&d| d <= next) {
                    *reg = false;
                }
            }
            // Only dead nodes can be missing (zeros in their place).
            let estimates = match self.reports.remove(&next) {
                Some((values, _)) => values,
                None => vec![0.0; nodes * n],
            };
            let mut z = Vec::new();
            to_modal(&self.sc.system, x, &mut z);
            self.trace.round(&RoundView {
                round: next,
                x,
                z: &z,
                estimates: &estimates,
                regular: &regular,
            });
            if !self.viewers.is_empty() {
                let x = x.clone();
                for a in &self.viewers {
                    if self.dead_at.contains_key(a) {
                        continue;
                    }
                    let e = Endpoint::Node(*a as u32);
                    let body = Body::Omniscient {
                        x: x.clone(),
                        estimates: estimates.clone(),
                    };
                    if let Some(t) = self.seal(e, next, &body) {
                        self.out.push_back(t);
                    }
                }
            }
            self.truth.remove(&next);
            if let Some(p) = &mut self.own_plant {
                p.advance();
            }
            self.next += 1;
            self.last_move = now;
            self.last_recorded_at = Some(now);
            self.events.push_back(RecorderEvent::Recorded(self.next));
        }
        // One `Progress` for every round recorded now (the plant keeps the latest).
        if self.next > first {
            if let Some(t) = self.seal(Endpoint::Plant, self.next - 1, &Body::Progress) {
                self.out.push_back(t);
            }
        }
    }

    /// Takes reports in frames of `rounds` aligned rounds, as the nodes send them
    /// ([`report_batch`](super::report_batch)); only [`wanted`](Self::wanted) depends on it
    /// (frames of any length up to [`REPORT_BATCH`](super::REPORT_BATCH) are taken).
    pub fn set_report_batch(&mut self, rounds: u64) {
        self.report_batch = rounds.clamp(1, super::REPORT_BATCH);
    }

    /// What the recorder waits for: the reports and the plant's states still missing from
    /// the next `ahead` rounds (at least one; one round when a compromised node waits for its
    /// omniscient view every round), or, once the rounds are recorded, the live nodes'
    /// `Stats`. Nodes can always deliver up to the plant's window ahead, so with `ahead` at
    /// most the window the recorder is woken once per `ahead` rounds, not once per report.
    pub fn wanted(&self, ahead: u64) -> Wanted {
        if self.next >= self.rounds || self.is_over() {
            let missing = (0..self.nodes)
                .filter(|i| !self.dead_at.contains_key(i) && !self.stats.contains_key(i))
                .count();
            return Wanted {
                frames: missing.max(1),
                plant: false,
            };
        }
        let ahead = if self.viewers.is_empty() { ahead } else { 1 };
        let end = self.next.saturating_add(ahead.max(1)).min(self.rounds);
        let b = self.report_batch.max(1);
        let mut missing = 0;
        // Each missing report is in some frame; a node's frame never spans two aligned
        // blocks of `report_batch` rounds: count the blocks, not the rounds.
        let mut last_block = vec![u64::MAX; self.nodes];
        for r in self.next..end {
            missing += usize::from(!self.truth.contains_key(&r));
            let row = self.reports.get(&r);
            for (i, last) in last_block.iter_mut().enumerate() {
                let absent = self.dead_at.get(&i).is_none_or(|&d| d > r)
                    && row.is_none_or(|(_, have)| !have[i]);
                if absent && *last != r / b {
                    *last = r / b;
                    missing += 1;
                }
            }
        }
        Wanted {
            frames: missing.max(1),
            plant: false,
        }
    }

    fn seal(&self, to: Endpoint, round: u64, body: &Body) -> Option<Transmit> {
        let key = self.outbound.get(&to)?;
        let bytes = seal_encoded(
            key,
            self.run,
            round,
            Endpoint::Orchestrator,
            to,
            &encode(body),
        );
        Some((to, bytes))
    }

    /// `body` to every live node and the plant.
    fn notify_all(&mut self, body: &Body, round: u64) {
        let targets: Vec<Endpoint> = self
            .outbound
            .keys()
            .copied()
            .filter(
                |e| !matches!(e, Endpoint::Node(i) if self.dead_at.contains_key(&(*i as usize))),
            )
            .collect();
        for e in targets {
            if let Some(t) = self.seal(e, round, body) {
                self.out.push_back(t);
            }
        }
    }

    fn check_finished(&mut self, now: Duration) {
        if self.is_over() || self.next < self.rounds {
            return;
        }
        let alive_without_stats = (0..self.nodes)
            .filter(|i| !self.dead_at.contains_key(i) && !self.stats.contains_key(i))
            .count();
        // Deadline timing waits for no process: a node that is stopped never sends them.
        let waited = match (&self.deadline, self.last_recorded_at) {
            (Some(d), Some(at)) => now >= at.saturating_add(d.stats_grace()),
            _ => false,
        };
        if alive_without_stats == 0 || waited {
            self.finished = true;
        }
    }

    /// The process of `who` exited (`status`: how, for the messages) at `now`.
    pub fn child_exited(&mut self, who: Endpoint, status: &str, now: Duration) {
        if who == Endpoint::Plant {
            self.plant_dead = true;
        }
        if self.is_over() {
            return;
        }
        match who {
            Endpoint::Plant if self.next < self.rounds => {
                self.aborted = Some(format!(
                    "the plant process died ({status}) at round {}",
                    self.next
                ));
            }
            Endpoint::Node(i) => {
                let i = i as usize;
                // Its `Stats` mean it finished only when its reports are all in (deadline
                // timing: whatever it reported; nobody waits for a node there). A node that
                // sent them early and died is dead: everyone waits for it otherwise.
                if i >= self.nodes {
                    return;
                }
                let finished = self.stats.contains_key(&i)
                    && (self.deadline.is_some() || self.reported_rounds[i] >= self.rounds);
                if finished || self.dead_at.contains_key(&i) {
                    return;
                }
                let round = self.reported_rounds[i].max(self.next);
                self.dead_at.insert(i, round);
                self.crashed.push((i, round));
                self.events.push_back(RecorderEvent::NodeDead {
                    node: i,
                    round,
                    status: status.to_string(),
                });
                self.notify_all(&Body::Dead { node: i as u32 }, self.next);
                self.record(now);
                self.check_finished(now);
            }
            _ => {}
        }
    }

    /// Ctrl-C: the run ends with what it has.
    pub fn interrupt(&mut self) {
        if !self.is_over() {
            self.interrupted = true;
            self.aborted = Some(format!("interrupted at round {}", self.next));
        }
    }

    /// When the stall watchdog fires, unless a round is recorded before.
    pub fn poll_timeout(&self) -> Option<Duration> {
        if self.is_over() {
            return None;
        }
        let stall = self.last_move.saturating_add(self.stall);
        let Some(d) = &self.deadline else {
            return Some(stall);
        };
        // Deadline timing: the next round's recording deadline (once its state is in), or
        // the end of the wait for the counters.
        let next = if self.next >= self.rounds {
            self.last_recorded_at
                .map(|t| t.saturating_add(d.stats_grace()))
        } else {
            Some(d.record_at(self.next))
        };
        Some(next.map_or(stall, |t| t.min(stall)))
    }

    /// The time is `now`: a run that has not moved for longer than the stall timeout ends.
    pub fn handle_timeout(&mut self, now: Duration) {
        if self.deadline.is_some() && !self.is_over() {
            self.record(now);
            self.check_finished(now);
        }
        if self.is_over() || now.saturating_sub(self.last_move) <= self.stall {
            return;
        }
        let waiting: Vec<usize> = (0..self.nodes)
            .filter(|&i| !self.dead_at.contains_key(&i) && self.reported_rounds[i] <= self.next)
            .collect();
        // Without the plant's state of the round nobody can go on: say so first (the nodes
        // are then waiting for their measurements, not at fault).
        let what = if !self.truth.contains_key(&self.next) {
            format!(
                "waiting for the plant's state of round {} (the nodes wait for their measurements)",
                self.next
            )
        } else {
            format!("waiting for the reports of nodes {waiting:?}")
        };
        self.aborted = Some(format!(
            "no progress for {} s at round {}; {what}",
            self.stall.as_secs(),
            self.next
        ));
    }

    /// Finished, aborted or interrupted: time to [`begin_stop`](Self::begin_stop).
    pub fn is_over(&self) -> bool {
        self.finished || self.aborted.is_some()
    }

    /// Sends `Stop` to everyone alive; from now on only `Stats` frames are taken.
    pub fn begin_stop(&mut self) {
        if !self.stopping {
            self.stopping = true;
            self.notify_all(&Body::Stop, self.next);
        }
    }

    /// Some live node, or the live plant, has not sent its counters yet.
    pub fn awaiting_stats(&self) -> bool {
        (0..self.nodes).any(|i| !self.dead_at.contains_key(&i) && !self.stats.contains_key(&i))
            || (self.stopping && !self.plant_dead && self.plant_refused.is_none())
    }

    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        self.out.pop_front()
    }

    pub fn poll_event(&mut self) -> Option<RecorderEvent> {
        self.events.pop_front()
    }

    /// A frame to `to` that the transport did not deliver although `to` listens (sends of
    /// `Stop` are not counted: the run is over).
    pub fn lost(&mut self, _to: Endpoint) {
        if !self.stopping {
            self.own_losses += 1;
        }
    }

    /// Whether `who` is a node whose death has been recorded.
    pub fn is_dead(&self, who: Endpoint) -> bool {
        matches!(who, Endpoint::Node(i) if self.dead_at.contains_key(&(i as usize)))
    }

    /// `--kill-at plant:R`: the run ends at round `R` exactly (the plant's death, once it
    /// comes, is reported at that round), however far the plant and the nodes ran ahead.
    pub fn set_plant_halt(&mut self, round: u64) {
        self.plant_halt = round;
    }

    /// Rounds recorded so far.
    pub fn recorded(&self) -> u64 {
        self.next
    }

    /// The recorder's own refusals so far.
    pub fn refusals(&self) -> Refusals {
        self.refused
    }

    /// The trace and the counters of the run.
    pub fn finish(mut self) -> RecordOutcome {
        super::wipe_keys(self.outbound.values_mut());
        let mut links = Vec::new();
        let mut node_stats = vec![NodeStats::default(); self.nodes];
        let mut losses = self.own_losses.saturating_add(self.plant_losses);
        let mut refused_by = vec![(Endpoint::Orchestrator, self.refused)];
        if let Some(r) = self.plant_refused {
            refused_by.push((Endpoint::Plant, r));
        }
        for (to, slot) in node_stats.iter_mut().enumerate() {
            let in_links = self
                .stats
                .get(&to)
                .map(|(_, l)| l.as_slice())
                .unwrap_or(&[]);
            for &from in self.sc.graph.in_neighbours(to) {
                let c = in_links
                    .iter()
                    .find(|l| l.from as usize == from)
                    .map(|l| l.counts)
                    .unwrap_or_default();
                links.push(((from, to), c));
            }
            if let Some((s, _)) = self.stats.get(&to) {
                *slot = s.node;
                refused_by.push((Endpoint::Node(to as u32), s.refused));
                // Saturating: the counts are another process's (u64::MAX overflowed).
                losses = losses.saturating_add(s.ipc_losses);
            }
        }
        let mut refused = Refusals::default();
        for (_, r) in &refused_by {
            refused.add(r);
        }
        let deadline = self.deadline.take().map(|d| {
            let mut links = Vec::new();
            let mut unreported = Vec::new();
            for to in 0..self.nodes {
                let Some((in_links, _)) = d.net.get(&to) else {
                    unreported.push(to);
                    continue;
                };
                let mut all = true;
                for &from in self.sc.graph.in_neighbours(to) {
                    match in_links.iter().find(|l| l.from as usize == from) {
                        Some(l) => links.push(((from, to), l.clone())),
                        None => all = false,
                    }
                }
                // Counts of only some in-links (a build that is not this one): the others
                // are unknown, as an unreported node's.
                if !all {
                    unreported.push(to);
                }
            }
            DeadlineOutcome {
                period: Duration::from_nanos(d.period_ns),
                window: d.window,
                links,
                unreported_links: unreported,
                missing_reports: d.missing,
                missing_at_end: d.missing_at_end,
                late_reports: d.late_reports,
                truth_missing: d.truth_missing,
                predicted_measurements: (0..self.nodes)
                    .map(|i| d.net.get(&i).map(|(_, p)| *p))
                    .collect(),
            }
        });
        RecordOutcome {
            deadline,
            trace: self.trace,
            rounds_completed: self.next,
            interrupted: self.interrupted,
            aborted: self.aborted,
            crashed: self.crashed,
            auth_failures: refused.auth_failures(),
            bad_frames: refused.bad_frames(),
            refused,
            refused_by,
            ipc_losses: losses,
            links,
            node_stats,
        }
    }
}
