//! The plant's side of the round protocol.

use super::{key_of, Gate, Keys, Timing, Transmit, Wanted};
use crate::wire::{
    encode, seal_encoded, Body, BodyRef, Endpoint, Key, Refusals, MEASUREMENT_BATCH,
};
use secest::sim::{Plant, Scenario};
use std::collections::{BTreeSet, VecDeque};
use std::time::Duration;

/// Runs `x[k+1] = A x[k]` ([`Plant`], the simulator's code): each round it sends every live
/// node its own `y_i[k]` and the orchestrator `x[k]`, at most `window` rounds ahead of the
/// last round the orchestrator reported recorded (`Progress`). It accepts only authentic
/// frames of its run from the orchestrator; anything else is refused and counted, and the
/// counts go to the orchestrator on `Stop`.
pub struct PlantMachine {
    run: u64,
    rounds: u64,
    window: u64,
    nodes: usize,
    plant: Plant,
    node_keys: Vec<Key>,
    orch_key: Key,
    gate: Gate,
    refused: Refusals,
    /// Frames the process' outboxes lost ([`PlantMachine::note_losses`]).
    losses: u64,
    done: Option<u64>,
    dead: BTreeSet<usize>,
    stop: bool,
    k: u64,
    out: VecDeque<Transmit>,
    /// Deadline timing: the round period (ns); the plant then publishes round `k` at
    /// `k period`, whatever the orchestrator has recorded.
    period_ns: Option<u64>,
}

impl Drop for PlantMachine {
    fn drop(&mut self) {
        super::wipe_keys(self.node_keys.iter_mut());
        crate::wire::wipe(&mut self.orch_key);
    }
}

impl PlantMachine {
    pub fn new(sc: &Scenario, run: u64, window: u64, keys: &Keys) -> Result<Self, String> {
        let nodes = sc.graph.len();
        let mut node_keys = Vec::with_capacity(nodes);
        for i in 0..nodes {
            node_keys.push(key_of(keys, Endpoint::Plant, Endpoint::Node(i as u32))?);
        }
        Ok(Self {
            run,
            rounds: sc.rounds,
            window,
            nodes,
            plant: Plant::seeded(&sc.system, sc.seed),
            node_keys,
            orch_key: key_of(keys, Endpoint::Plant, Endpoint::Orchestrator)?,
            gate: {
                key_of(keys, Endpoint::Orchestrator, Endpoint::Plant)?;
                Gate::new(sc, run, Endpoint::Plant, keys)
            },
            refused: Refusals::default(),
            losses: 0,
            done: None,
            dead: BTreeSet::new(),
            stop: false,
            k: 0,
            out: VecDeque::new(),
            period_ns: None,
        })
    }

    /// Takes one frame as the transport delivered it. Refused frames are counted by cause
    /// (replays too: a `Progress` it already had, a second `Dead` or `Stop`), and sent to the
    /// orchestrator on `Stop`.
    pub fn handle_frame(&mut self, bytes: &[u8]) {
        let Some(f) = self.gate.admit(bytes, &mut self.refused) else {
            return;
        };
        let fresh = match f.open() {
            Ok(Body::Progress) => {
                let fresh = self.done.is_none_or(|d| f.round > d);
                self.done = Some(self.done.map_or(f.round, |d| d.max(f.round)));
                fresh
            }
            Ok(Body::Dead { node }) if (node as usize) < self.nodes => {
                self.dead.insert(node as usize)
            }
            Ok(Body::Stop) => {
                if self.stop {
                    false
                } else {
                    self.stop = true;
                    if self.losses > 0 {
                        let body = encode(&Body::PlantLosses(self.losses));
                        self.seal_to(Endpoint::Orchestrator, &body);
                    }
                    let body = encode(&Body::Refused(self.refused));
                    self.seal_to(Endpoint::Orchestrator, &body);
                    true
                }
            }
            _ => {
                self.refused.undecodable += 1;
                true
            }
        };
        if !fresh {
            self.refused.replayed += 1;
        }
    }

    /// Seals `body` for `to` (a node or the orchestrator) with round `k` and queues it.
    fn seal_to(&mut self, to: Endpoint, body: &[u8]) {
        self.seal_round(to, self.k, body);
    }

    /// Seals `body` for `to` with round `round` and queues it.
    fn seal_round(&mut self, to: Endpoint, round: u64, body: &[u8]) {
        let key = match to {
            Endpoint::Node(i) => &self.node_keys[i as usize],
            _ => &self.orch_key,
        };
        let bytes = seal_encoded(key, self.run, round, Endpoint::Plant, to, body);
        self.out.push_back((to, bytes));
    }

    /// The frames refused so far.
    pub fn refusals(&self) -> Refusals {
        self.refused
    }

    /// Counts frames the process lost on their way out (what `Outbox::post` and `flush`
    /// return); they go to the orchestrator on `Stop`, with the IPC losses.
    pub fn note_losses(&mut self, lost: u64) {
        self.losses = self.losses.saturating_add(lost);
    }

    /// Publishes on the clock (deadline timing, see [`Timing`]) instead of within the window
    /// of the last recorded round. Call it before the first [`drive`](Self::drive).
    pub fn set_timing(&mut self, timing: Timing) {
        self.period_ns = match timing {
            Timing::Lockstep => None,
            Timing::Deadline { period_ns, .. } => Some(period_ns.max(1)),
        };
    }

    /// Deadline timing: the time is `now` (since the run's epoch): publishes every round
    /// that has begun. No-op in lockstep.
    pub fn handle_timeout(&mut self, now: Duration) {
        let Some(p) = self.period_ns else {
            return;
        };
        let begun = u64::try_from(now.as_nanos() / u128::from(p))
            .unwrap_or(u64::MAX)
            .saturating_add(1);
        self.produce(begun);
    }

    /// Deadline timing: when the next round begins (`None` in lockstep, or when done).
    pub fn poll_timeout(&self) -> Option<Duration> {
        let p = self.period_ns?;
        (!self.stop && self.k < self.rounds).then(|| Duration::from_nanos(self.k.saturating_mul(p)))
    }

    /// Produces every round the window allows (lockstep; in deadline timing the clock
    /// decides, [`handle_timeout`](Self::handle_timeout)).
    pub fn drive(&mut self) {
        if self.period_ns.is_some() {
            return;
        }
        let limit = self
            .done
            .map_or(0, |d| d.saturating_add(1))
            .saturating_add(self.window);
        self.produce(limit);
    }

    /// Produces rounds up to (not including) `limit`: `x[k]` to the orchestrator every round,
    /// and to every live node its measurements of up to [`MEASUREMENT_BATCH`] rounds produced
    /// together in one frame (one round: a `Measurement`, as in deadline timing, where rounds
    /// are produced one by one; more: `Measurements`).
    fn produce(&mut self, limit: u64) {
        if self.stop {
            return;
        }
        let mut y = Vec::new();
        let mut ys: Vec<Vec<f64>> = vec![Vec::new(); self.nodes];
        while self.k < self.rounds && self.k < limit {
            let first = self.k;
            let last = limit
                .min(self.rounds)
                .min(first.saturating_add(MEASUREMENT_BATCH));
            while self.k < last {
                for (i, v) in ys.iter_mut().enumerate() {
                    if !self.dead.contains(&i) {
                        self.plant.measure(i, &mut y);
                        v.extend_from_slice(&y);
                    }
                }
                let body = encode(&BodyRef::Truth(self.plant.state()));
                self.seal_to(Endpoint::Orchestrator, &body);
                self.plant.advance();
                self.k += 1;
            }
            for (i, v) in ys.iter_mut().enumerate() {
                let v = std::mem::take(v);
                if self.dead.contains(&i) {
                    continue;
                }
                let body = if last - first == 1 {
                    encode(&BodyRef::Measurement(&v))
                } else {
                    encode(&Body::Measurements {
                        rounds: last - first,
                        values: v,
                    })
                };
                self.seal_round(Endpoint::Node(i as u32), first, &body);
            }
        }
    }

    /// What the plant waits for: the orchestrator's `Progress` (or `Dead`, `Stop`).
    pub fn wanted(&self) -> Wanted {
        Wanted::ORCHESTRATOR
    }

    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        self.out.pop_front()
    }

    /// Whether `to` is a node the plant has been told is dead.
    pub fn is_dead(&self, to: Endpoint) -> bool {
        matches!(to, Endpoint::Node(j) if self.dead.contains(&(j as usize)))
    }

    /// Told to stop: the driver exits.
    pub fn is_stopped(&self) -> bool {
        self.stop
    }

    /// Rounds produced so far.
    pub fn produced(&self) -> u64 {
        self.k
    }
}
