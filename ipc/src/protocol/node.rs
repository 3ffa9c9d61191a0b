//! One node's side of the round protocol.

use super::{key_of, reads_estimates, Gate, Keys, Transmit, Wanted};
use crate::wire::{encode, seal_encoded, Body, BodyRef, Endpoint, Key, WireLink, WireStats};
use secest::adversary::{Adversary, Forged, View};
use secest::node::{Incoming, NodeState, Payload};
use secest::shim::ReceiverShim;
use secest::sim::{to_modal, Design, Plant, Scenario};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::Arc;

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
    pending: Vec<f64>,
    pending_from: u64,
    sent: Option<u64>,
    stats_sent: bool,
    out: VecDeque<Pending>,
    forged: Vec<(usize, Forged)>,
    z: Vec<f64>,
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
            pending: Vec::new(),
            pending_from: 0,
            sent: None,
            stats_sent: false,
            out: VecDeque::new(),
            forged: Vec::new(),
            z: Vec::new(),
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
                if self.in_nbrs.binary_search(&j).is_err() {
                    return;
                }
                let msg = match body {
                    Ok(Body::Estimate { stamp, values }) => Some(Msg::Estimate { stamp, values }),
                    Ok(Body::Nothing) => None,
                    _ => Some(Msg::Undecodable),
                };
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
            if !self.stats_sent {
                self.out.push_back(Pending::Stats);
                self.stats_sent = true;
            }
            self.done = true;
            return Ok(());
        }
        while self.k < self.rounds {
            if !self.round()? {
                break;
            }
        }
        if self.k == self.rounds && !self.stats_sent {
            self.out.push_back(Pending::Stats);
            self.stats_sent = true;
        }
        Ok(())
    }

    /// One step of round `k` as far as it goes; whether round `k` was completed.
    fn round(&mut self) -> Result<bool, String> {
        let k = self.k;
        if !self.meas.contains_key(&k) {
            return Ok(false);
        }
        if self.reported != Some(k) {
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
            if (k + 1).is_multiple_of(self.report_batch) || k + 1 == self.rounds {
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
        // Checked above; a missing one would be refused by the step as of the wrong length.
        let y = self.meas.remove(&k).unwrap_or_default();
        match &mut self.role {
            Role::Regular(s) => s.step(k, &y, &inbox).map_err(|e| e.to_string())?,
            Role::Compromised(adv) => {
                let fake = adv.measurement(&y);
                adv.step(k, &fake, &inbox).map_err(|e| e.to_string())?;
            }
        }
        drop(inbox);
        self.omni.remove(&k);
        self.frames.retain(|(r, _), _| *r > k);
        if let Some(p) = &mut self.own_plant {
            p.advance();
        }
        self.k += 1;
        Ok(true)
    }

    /// Packs the reports of `rounds` aligned rounds into one `Report` frame (default 1; every
    /// process of a run uses [`report_batch`](super::report_batch), and so must the
    /// recorder's [`Recorder::set_report_batch`](super::Recorder::set_report_batch)). Call it
    /// before the first [`drive`](Self::drive).
    pub fn set_report_batch(&mut self, rounds: u64) {
        self.report_batch = rounds.clamp(1, super::REPORT_BATCH);
    }

    /// What this node waits for before [`drive`](Self::drive) can do anything new: its
    /// measurement of the round, the orchestrator's view (a compromised node whose strategy
    /// reads estimates), or the round's frames of its live in-neighbours that are not in.
    pub fn wanted(&self) -> Wanted {
        let k = self.k;
        if self.done || self.stop || k >= self.rounds {
            return Wanted::ORCHESTRATOR;
        }
        if !self.meas.contains_key(&k) {
            // Frames of other nodes cannot help before it.
            return Wanted {
                frames: usize::MAX,
                plant: true,
            };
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
        match self.out.pop_front()? {
            Pending::Frame(t) => Some(t),
            Pending::Stats => {
                let bytes = seal_encoded(
                    &self.orch_key,
                    self.run,
                    self.rounds,
                    self.me,
                    Endpoint::Orchestrator,
                    &encode(&self.final_stats()),
                );
                Some((Endpoint::Orchestrator, bytes))
            }
        }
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

    /// The next round this node will step.
    pub fn round_now(&self) -> u64 {
        self.k
    }

    /// The runtime's counters so far (refused frames; losses are added in `Stats`).
    pub fn wire_stats(&self) -> WireStats {
        self.stats
    }
}
