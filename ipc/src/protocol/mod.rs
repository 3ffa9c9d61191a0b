//! The round protocol as pure state machines, after quinn-proto: **no iceoryx2, no clock, no
//! threads, no IO here.** A machine is fed the bytes that arrived (frames as the transport
//! delivers them), the time as a plain [`Duration`] since the start of the run (injected,
//! never read) and deaths; it hands back frames to send ([`NodeMachine::poll_transmit`] and
//! its siblings: `(recipient, bytes)`), the next deadline it cares about
//! ([`Recorder::poll_timeout`]) and events ([`RecorderEvent`]). Send failures are fed back
//! (`lost`) so the IPC-loss counters stay the machine's.
//!
//! - [`NodeMachine`]: one node (regular or compromised): verification (MAC, run id,
//!   addressee, size), buffering by round, the lockstep round rule, the adversary's actions,
//!   `Dead`, `Stop`, the final `Stats`;
//! - [`PlantMachine`]: the plant and its window (it runs at most `window` rounds ahead of
//!   the last `Progress`);
//! - [`Recorder`]: the orchestrator's supervisor: records rounds into an
//!   [`ErrorTrace`](secest::trace::ErrorTrace), sends `Progress` and the omniscient views,
//!   handles deaths, the stall deadline, `Stop` and the final counters;
//! - [`harness`]: a third driver, in-process and deterministic, over a simulated transport
//!   with a seeded delivery order and injectable faults.
//!
//! The drivers (`secest-node`, `secest-plant`, the orchestrator's `run`) open the transport
//! (`crate::bus`), feed the machines and sleep; every decision is here, once.

pub mod harness;
mod node;
mod plant;
mod recorder;
mod staleness;

pub use node::{NodeMachine, TransportFault};
pub use plant::PlantMachine;
pub use recorder::{DeadlineOutcome, RecordOutcome, Recorder, RecorderEvent};

use crate::wire::{peek_route, Endpoint, FrameView, Key, Refusals};
use secest::graph::Graph;
use std::collections::BTreeMap;
use std::time::Duration;

/// What a machine waits for before it can make progress; its driver sleeps until that has
/// come (or a deadline passes). Frames from the orchestrator (`Dead`, `Stop`, omniscient
/// views, `Progress`) always wake it, whatever it waits for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Wanted {
    /// This many more frames from its peers (for a node: from other nodes; for the
    /// recorder: reports, the plant's state, `Stats`); `usize::MAX`: none of theirs helps.
    pub frames: usize,
    /// A frame of the plant (a node that waits for its measurement).
    pub plant: bool,
}

impl Wanted {
    /// Only a frame of the orchestrator helps.
    pub const ORCHESTRATOR: Wanted = Wanted {
        frames: usize::MAX,
        plant: false,
    };
}

/// The most rounds of reports a node packs into one `Report` frame.
pub const REPORT_BATCH: u64 = 4;

/// How many rounds of reports a node packs into one `Report` frame in a run of `sc` whose
/// plant runs at most `window` rounds ahead: blocks of [`REPORT_BATCH`] aligned rounds
/// (`[0, 4)`, `[4, 8)`, ...; the last one shorter), sent when their last round is reported.
/// One round when a compromised node waits for the omniscient view every round (it needs
/// every report of the round at once), and never more than the window (the reports of the
/// slowest node's block must be able to reach the recorder before the plant stops).
pub fn report_batch(sc: &secest::sim::Scenario, window: u64) -> u64 {
    if sc.adversaries.iter().any(|(_, s)| reads_estimates(s)) {
        1
    } else {
        REPORT_BATCH.min(window).max(1)
    }
}

/// Whether a compromised node with this strategy reads the other nodes' estimates: it then
/// waits every round for the orchestrator's omniscient view (`x[k]` and every `zhat[k]`).
/// Every other strategy needs only the true state, which the node computes with its own
/// copy of the plant (the simulator's [`Plant`](secest::sim::Plant): the same bits as the
/// plant process), so the orchestrator stays off the round's critical path. No wildcard: a
/// new strategy must be classified here.
pub fn reads_estimates(s: &secest::adversary::Strategy) -> bool {
    use secest::adversary::Strategy as S;
    match s {
        S::Stealthy { .. } | S::Custom(_) => true,
        S::Honest
        | S::Silent
        | S::Crash { .. }
        | S::Constant { .. }
        | S::Bias { .. }
        | S::Random { .. }
        | S::Ramp { .. }
        | S::TwoFaced { .. }
        | S::FreshStale { .. }
        | S::FutureStamp { .. }
        | S::AncientStamp { .. }
        | S::Garbage { .. }
        | S::ConflictingSource { .. }
        | S::Opportunist { .. }
        | S::Freshest { .. } => false,
    }
}

/// How rounds are paced.
///
/// - `Lockstep` (the default): a node closes round `k` when every live in-neighbour's frame
///   of round `k` is in, the plant runs at most `window` rounds ahead of the last recorded
///   round; a run computes `simulate`'s bits.
/// - `Deadline`: rounds close on the clock. Round `k` runs from `k period` to
///   `(k + 1) period` after the run's epoch (a UNIX time in nanoseconds, the same for every
///   process of the run; the machines get the time as a [`Duration`] since it, never read
///   it). The plant publishes `y[k]` at `k period`; a node sends its round-`k` frame when round
///   `k` begins (right after closing `k - 1`) and closes round `k` at `(k + 1) period` with
///   what has arrived; a frame of round `s` that arrives in the receiver's round `s + d`,
///   `1 <= d <= window`, is a delayed message (handed over with its stamp), a later one or
///   none an erasure. Nobody waits for anyone but a node for its own measurement. Not
///   bit-reproducible by nature. See docs/runtime.md, "Deadline timing".
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Timing {
    #[default]
    Lockstep,
    Deadline {
        /// The round period in nanoseconds (at least 0.1 ms).
        period_ns: u64,
        /// Round 0 begins at this UNIX time (ns).
        epoch_unix_ns: u64,
    },
}

impl Timing {
    /// The round period of deadline timing.
    pub fn period(&self) -> Option<Duration> {
        match *self {
            Timing::Lockstep => None,
            Timing::Deadline { period_ns, .. } => Some(Duration::from_nanos(period_ns.max(1))),
        }
    }
}

/// The shortest round period deadline timing accepts.
pub const MIN_PERIOD: Duration = Duration::from_micros(100);

/// Whether `sc` can run under `timing`: deadline timing refuses strategies that read the
/// other nodes' estimates (they would wait every round for the orchestrator's view, and a
/// round that waits for a process is what deadline timing exists to avoid), and periods
/// under [`MIN_PERIOD`].
pub fn check_timing(sc: &secest::sim::Scenario, timing: Timing) -> Result<(), String> {
    let Some(p) = timing.period() else {
        return Ok(());
    };
    if p < MIN_PERIOD {
        return Err(format!(
            "--period {} ms: deadline timing needs a period of at least {} ms",
            p.as_secs_f64() * 1e3,
            MIN_PERIOD.as_secs_f64() * 1e3
        ));
    }
    if let Some((a, s)) = sc.adversaries.iter().find(|(_, s)| reads_estimates(s)) {
        return Err(format!(
            "node {a}'s strategy ({}) reads the other nodes' estimates every round, which \
             deadline timing cannot give it without waiting for the orchestrator: use \
             --timing lockstep",
            s.name()
        ));
    }
    Ok(())
}

/// The keys a machine holds, by `(sender, recipient)`.
pub type Keys = BTreeMap<(Endpoint, Endpoint), Key>;

/// A frame to send: its recipient and its bytes (a bincode [`crate::wire::Frame`]).
pub type Transmit = (Endpoint, Vec<u8>);

/// The key of `a -> b`, or an error naming the pair.
pub(crate) fn key_of(keys: &Keys, a: Endpoint, b: Endpoint) -> Result<Key, String> {
    keys.get(&(a, b))
        .copied()
        .ok_or_else(|| format!("no key for {a} -> {b}"))
}

/// Every key of a run: one per link, and one per pair with the plant and the orchestrator,
/// each drawn by `draw` in a fixed order.
pub fn run_keys(graph: &Graph, mut draw: impl FnMut() -> Key) -> Keys {
    let mut keys = Keys::new();
    for (from, to) in graph.edges() {
        keys.insert(
            (Endpoint::Node(from as u32), Endpoint::Node(to as u32)),
            draw(),
        );
    }
    for i in 0..graph.len() {
        let e = Endpoint::Node(i as u32);
        keys.insert((Endpoint::Plant, e), draw());
        keys.insert((e, Endpoint::Orchestrator), draw());
        keys.insert((Endpoint::Orchestrator, e), draw());
    }
    keys.insert((Endpoint::Plant, Endpoint::Orchestrator), draw());
    keys.insert((Endpoint::Orchestrator, Endpoint::Plant), draw());
    keys
}

/// The keys of the pairs `role` is part of (a compromised node gets only its own).
pub fn keys_for(keys: &Keys, role: Endpoint) -> Keys {
    keys.iter()
        .filter(|((a, b), _)| *a == role || *b == role)
        .map(|(p, k)| (*p, *k))
        .collect()
}

/// The largest frame `from` ever sends to `to` in a run of `graph` with state dimension `n`
/// (bincode is compact: 16 bytes per f64 and 64 per link counter leave a wide margin).
/// Publishers use static segments of this size: a segment that grows (iceoryx2's dynamic
/// allocation) can lose a sample when its publisher exits right after sending.
pub fn max_frame_len(graph: &Graph, n: usize, rows: usize, from: Endpoint, to: Endpoint) -> usize {
    let base = 256;
    match (from, to) {
        // A batch of reports, or the final `Stats` (64 bytes per link), or in deadline
        // timing the `NetStats` (at most 22 varints of 10 bytes per link).
        (Endpoint::Node(i), Endpoint::Orchestrator) => {
            base + 16 * n * REPORT_BATCH as usize + 256 * graph.in_neighbours(i as usize).len()
        }
        (Endpoint::Orchestrator, Endpoint::Node(_)) => base + 16 * n * (graph.len() + 1),
        // Up to `MEASUREMENT_BATCH` rounds of measurements.
        (Endpoint::Plant, Endpoint::Node(_)) => {
            base + 16 * rows.max(n) * crate::wire::MEASUREMENT_BATCH as usize
        }
        _ => base + 16 * n,
    }
}

/// What every receiver checks before it takes a frame, in this order: the payload's length
/// against the largest frame any sender of the run can put into its inbox, then (from the
/// frame's first bytes, nothing allocated) against the largest its claimed sender can send
/// it (`oversized`); that it decodes (`undecodable`); run and addressee (`wrong_run`); the
/// MAC under the key of the claimed pair (`bad_mac`). Each refusal is counted by cause.
pub(crate) struct Gate {
    me: Endpoint,
    run: u64,
    keys: BTreeMap<Endpoint, Key>,
    max_any: usize,
    max_from: BTreeMap<Endpoint, usize>,
}

impl Gate {
    /// The gate of `me`, accepting frames from the senders of `keys` (the pairs `me` is the
    /// recipient of).
    pub(crate) fn new(sc: &secest::sim::Scenario, run: u64, me: Endpoint, keys: &Keys) -> Self {
        let (g, n, rows) = (&sc.graph, sc.system.dim(), max_rows(sc));
        let keys: BTreeMap<Endpoint, Key> = keys
            .iter()
            .filter(|((_, b), _)| *b == me)
            .map(|((a, _), k)| (*a, *k))
            .collect();
        let max_from = keys
            .keys()
            .map(|&from| (from, max_frame_len(g, n, rows, from, me)))
            .collect();
        Self {
            me,
            run,
            keys,
            max_any: max_inbound_len(sc, me),
            max_from,
        }
    }

    /// The frame, if `bytes` pass every check; else the refusal is counted in `refused`.
    pub(crate) fn admit<'a>(
        &self,
        bytes: &'a [u8],
        refused: &mut Refusals,
    ) -> Option<FrameView<'a>> {
        if bytes.len() > self.max_any {
            refused.oversized += 1;
            return None;
        }
        if let Some((from, _)) = peek_route(bytes) {
            if self.max_from.get(&from).is_some_and(|&m| bytes.len() > m) {
                refused.oversized += 1;
                return None;
            }
        }
        let Ok(f) = FrameView::decode(bytes) else {
            refused.undecodable += 1;
            return None;
        };
        if f.run != self.run || f.to != self.me {
            refused.wrong_run += 1;
            return None;
        }
        match self.keys.get(&f.from) {
            Some(k) if f.verify(k) => Some(f),
            _ => {
                refused.bad_mac += 1;
                None
            }
        }
    }
}

impl Drop for Gate {
    fn drop(&mut self) {
        for k in self.keys.values_mut() {
            crate::wire::wipe(k);
        }
    }
}

/// Wipes every key of a map (the machines' outbound keys, when they are dropped).
pub(crate) fn wipe_keys<'a>(keys: impl IntoIterator<Item = &'a mut Key>) {
    for k in keys {
        crate::wire::wipe(k);
    }
}

/// The most measurement rows of any node (the plant's largest `Measurement`).
fn max_rows(sc: &secest::sim::Scenario) -> usize {
    (0..sc.graph.len())
        .map(|i| sc.system.c(i).nrows())
        .max()
        .unwrap_or(0)
}

/// The largest frame any sender of a run can put into `to`'s inbox: a longer one cannot come
/// from the transport of a run and is refused unread.
pub fn max_inbound_len(sc: &secest::sim::Scenario, to: Endpoint) -> usize {
    let (g, n, rows) = (&sc.graph, sc.system.dim(), max_rows(sc));
    let senders = (0..g.len())
        .map(|i| Endpoint::Node(i as u32))
        .chain([Endpoint::Plant, Endpoint::Orchestrator]);
    senders
        .map(|from| max_frame_len(g, n, rows, from, to))
        .max()
        .unwrap_or(0)
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod deadline_tests;
