//! One node's step function: the single implementation that every driver calls.
//!
//! A node is a function of (its state, the round, its measurement, what arrived) that
//! yields its next estimate. The in-process simulator and the `node` process both call
//! [`NodeState::step`], so they cannot drift apart.
//!
//! What a node refuses (counted in [`NodeStats`], never a panic): bytes that do not decode,
//! a value vector of the wrong length, a time-stamp after the current round, a non-finite
//! value. Refused data counts as no value. A message from a node outside `N_i^(j)` is
//! ignored for mode `j` (the first stage of filtering). When two messages from one neighbour
//! carry the same stamp, the first one in the inbox wins: drivers hand the inbox ordered by
//! (sender, send round). A node never holds a non-finite estimate: an update that would
//! produce one runs open loop instead, `lambda zhat`, and keeps the previous value only when
//! even that is not finite (counted as `held_updates`).
//!
//! Beyond Assumption 1, a complex pair `re ± im i` occupies two coordinates `at`, `at + 1`
//! with the 2x2 block `B = [[re, im], [-im, re]]` ([`PairBlock`]): the observer applies
//! `B` to the pair, and a pair in `UO_i` is one consensus entry of two coordinates, updated
//! by [`crate::blockrules`]'s rule (a stored 2-vector rescaled by `B^tau`, trimmed and
//! averaged per coordinate, then `B`). The open loop of a pair is `B zhat`. docs/model.md,
//! "Complex eigenvalue pairs", has why this keeps the paper's guarantees.

use crate::blockrules::{inverse_variance_trimmed_mean, pair_power, rescaled_variance, rotate};
use crate::observer::Observer;
use crate::rules::{mean, median, rescale, trimmed_mean, Rule};
use nalgebra::Complex;
use thiserror::Error;

/// How node `i` estimates one mode in `UO_i`.
#[derive(Clone, Debug, PartialEq)]
pub struct ConsensusMode {
    pub mode: usize,
    /// `N_i^(j)`, sorted. For a node the design phase could not place, all its
    /// in-neighbours (no guarantee applies then; `check` says so).
    pub neighbours: Vec<usize>,
    /// The node's MEDAG level for this mode, `None` when unplaced.
    pub level: Option<usize>,
}

/// A complex pair of the plant's real modal form: the coordinates `at` and `at + 1` with
/// the block `[[lambdas[at], im], [-im, lambdas[at]]]` (`lambdas[at] = lambdas[at + 1]` is
/// the real part).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairBlock {
    pub at: usize,
    pub im: f64,
}

/// Everything a node knows from the design phase. Immutable during a run.
#[derive(Clone, Debug, PartialEq)]
pub struct NodePlan {
    pub id: usize,
    /// `lambda_j` of every mode (for a complex pair, the real part at both coordinates).
    pub lambdas: Vec<f64>,
    /// The complex pairs among the modes, ascending by `at`; empty for a real spectrum. A
    /// pair whose two coordinates are both in `UO_i` is estimated as one 2-vector; its
    /// second coordinate's consensus entry then takes the first's neighbours.
    pub pairs: Vec<PairBlock>,
    pub observer: Observer,
    /// The modes in `UO_i`, ascending.
    pub consensus: Vec<ConsensusMode>,
    pub rule: Rule,
    pub f: usize,
    /// SW-LFSE's weights after trimming, per consensus entry (in the order of `consensus`);
    /// `None`: uniform, the paper's average.
    pub weights: Option<Vec<EntryWeights>>,
}

/// The inverse-variance weights of one consensus entry (beyond the paper: its Remark on
/// weights; [`crate::sim::TrimWeights::InverseVariance`]).
#[derive(Clone, Debug, PartialEq)]
pub struct EntryWeights {
    /// Per neighbour (in the order of the entry's `neighbours`): the variance its value
    /// carries when fresh.
    pub variances: Vec<f64>,
    /// The mode's process-noise variance per round (modal coordinates).
    pub process: f64,
    /// `|lambda|` of the mode.
    pub modulus: f64,
}

/// What arrived in a message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Payload<'a> {
    /// A time-stamped estimate of every mode.
    Estimate { stamp: u64, values: &'a [f64] },
    /// Bytes that did not decode (or failed authentication).
    Undecodable,
}

/// One delivered message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Incoming<'a> {
    pub from: usize,
    pub payload: Payload<'a>,
}

/// Counters of what a node refused or could not do.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct NodeStats {
    /// Messages handed to the node.
    pub messages: u64,
    pub undecodable: u64,
    /// Value vectors of the wrong length.
    pub malformed: u64,
    /// Messages stamped after the current round.
    pub future_stamps: u64,
    /// Non-finite values (per mode).
    pub non_finite_values: u64,
    /// Mode updates that ran open loop (too few values for the rule): one count per round
    /// and consensus mode, so a run has at most `rounds x` (the node's consensus modes);
    /// the open-loop fraction of the sweeps and the deadline summaries divides by that.
    pub open_loop_updates: u64,
    /// Mode updates whose result was not finite: replaced by the open loop `lambda zhat`
    /// (or the previous value when that too is not finite).
    pub held_updates: u64,
}

impl NodeStats {
    pub fn add(&mut self, o: &NodeStats) {
        self.messages += o.messages;
        self.undecodable += o.undecodable;
        self.malformed += o.malformed;
        self.future_stamps += o.future_stamps;
        self.non_finite_values += o.non_finite_values;
        self.open_loop_updates += o.open_loop_updates;
        self.held_updates += o.held_updates;
    }
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum StepError {
    #[error("node {node} got a measurement of {got} entries, expected {expected}")]
    MeasurementLength {
        node: usize,
        got: usize,
        expected: usize,
    },
}

/// Where a sender's entry for a mode it is not a neighbour for points: the sink slot past
/// the end of the memory, which receives writes and is never read.
const SINK: u32 = u32::MAX;

/// The largest rescaling age whose `lambda^tau` is tabulated per mode.
pub(crate) const POW_TABLE: usize = 16;

/// A memory slot's value (`v`, stamped `s1 - 1`; `s1 = 0`: empty) rescaled to round `now`:
/// `rescale` with `lambda^tau` looked up in `powers` for `tau < POW_TABLE` (`tau = 0`:
/// `1 v = v`); an empty slot gives 0. The one place both `NodeState` and the simulator's
/// network-wide engine take it from, so that they give the same bits.
#[inline(always)]
pub(crate) fn slot_rescaled(
    powers: &[f64; POW_TABLE],
    lambda: f64,
    s1: u64,
    v: f64,
    now: u64,
) -> f64 {
    // `k - stamp` (a stamp is at most the round).
    let tau = now.wrapping_sub(s1);
    if s1 == 0 {
        0.0
    } else if tau < POW_TABLE as u64 {
        let r = powers[tau as usize] * v;
        if r.is_finite() {
            r
        } else {
            0.0
        }
    } else {
        rescale(lambda, tau, v)
    }
}

/// A sender's row in a node's sender table ([`NodeState::sender_row`]): what
/// [`Intake::receive`] looks up for each message. A driver that knows its senders in
/// advance can look them up once and hand messages over with [`Intake::receive_row`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct SenderRow(u32);

impl SenderRow {
    /// Not a neighbour for any consensus mode: the message is counted and ignored.
    pub const NONE: SenderRow = SenderRow(u32::MAX);
}

/// A node's evolving state.
///
/// The MEDAG memory is one array of 16-byte slots, per consensus mode and neighbour
/// position: the latest value's stamp plus one (0 before anything arrived) and the value, side
/// by side (an update touches one cache line). This round's values (the memoryless rules) are the entries whose stamp is this
/// round: a node refuses stamps after the current round, so a value stamped `k` can only
/// have arrived in round `k`, and the first one wins in the memory as it would in a separate
/// "fresh" array.
#[derive(Clone, Debug)]
pub struct NodeState {
    plan: NodePlan,
    zhat: Vec<f64>,
    next: Vec<f64>,
    /// Every node that is a neighbour for some consensus mode, ascending (the union of the
    /// `N_i^(j)`).
    senders: Vec<usize>,
    /// The consensus modes, in the order of `plan.consensus`.
    modes: Vec<usize>,
    /// `positions[u * modes + ci]`: where `senders[u]`'s entry for consensus mode `ci` is in
    /// the memory (`offsets[ci]` plus its position in that mode's neighbour list), or the
    /// sink slot (the last one) when it is not a neighbour for that mode.
    positions: Vec<u32>,
    /// Where each consensus mode's entries start in the memory (`modes + 1` offsets).
    offsets: Vec<usize>,
    /// Per memory slot, and the sink slot last: the latest value.
    memory: Vec<Slot>,
    /// Per consensus mode: `lambda.powi(tau)` for `tau` in `0..POW_TABLE` (the same call
    /// [`rescale`] makes, so the same bits; `lambda^0 = 1` and `1 x = x`).
    powers: Vec<[f64; POW_TABLE]>,
    innovation: Vec<f64>,
    /// The values of a mode with more than `STACK_VALUES` neighbours.
    scratch: Vec<f64>,
    stats: NodeStats,
    /// Complex pairs: the observer's off-diagonal terms, the pairs in `UO_i`, and which
    /// consensus entries and coordinates they take (all empty for a real spectrum).
    pairs: Pairs,
    /// Inverse-variance weights (`NodePlan::weights`), laid out like the memory.
    weighted: Option<Weighted>,
}

/// [`EntryWeights`] in the memory's layout.
#[derive(Clone, Debug)]
struct Weighted {
    /// Per memory slot: the variance of the neighbour's fresh value.
    variances: Vec<f64>,
    /// Per consensus entry.
    process: Vec<f64>,
    modulus: Vec<f64>,
    /// `(value, variance)` of one entry's update.
    values: Vec<(f64, f64)>,
}

/// What a node keeps for the complex pairs of its plan.
#[derive(Clone, Debug, Default)]
struct Pairs {
    /// `(j, partner, coefficient)`: the observer adds `coefficient zhat[partner]` to
    /// coordinate `j`'s prediction (`B`'s off-diagonal entry).
    cross: Vec<(usize, usize, f64)>,
    /// The pairs estimated by consensus.
    consensus: Vec<PairConsensus>,
    /// Per consensus entry: taken by a pair (not updated as a real mode).
    entry_paired: Vec<bool>,
    /// Per coordinate: part of a pair (its open loop is the block's).
    coordinate_paired: Vec<bool>,
    /// `(at, lambda)` of every pair: the open loop `B zhat` of a non-finite update.
    all: Vec<(usize, Complex<f64>)>,
    /// The per-coordinate values of one pair's update.
    xs: Vec<f64>,
    ys: Vec<f64>,
}

/// A pair in `UO_i`: its two consensus entries (same neighbours, so the same slots line up).
#[derive(Clone, Debug)]
struct PairConsensus {
    /// The consensus entries of coordinates `at` and `at + 1`.
    first: usize,
    second: usize,
    at: usize,
    lambda: Complex<f64>,
    /// `lambda^tau` for `tau` in `0..POW_TABLE` ([`pair_power`]).
    powers: [Complex<f64>; POW_TABLE],
}

/// A memory slot: the latest value's stamp plus one (0: nothing yet) and the value.
#[derive(Clone, Copy, Debug, Default)]
struct Slot {
    stamp1: u64,
    value: f64,
}

/// The most values a consensus mode aggregates on the stack; more go through a vector.
const STACK_VALUES: usize = 32;

impl NodeState {
    /// A node with all estimates 0.
    pub fn new(mut plan: NodePlan) -> Self {
        let n = plan.lambdas.len();
        let pairs = Pairs::of(&mut plan);
        let modes = plan.consensus.len();
        let mut senders: Vec<usize> = plan
            .consensus
            .iter()
            .flat_map(|c| c.neighbours.iter().copied())
            .collect();
        senders.sort_unstable();
        senders.dedup();
        let mut offsets = Vec::with_capacity(modes + 1);
        offsets.push(0);
        for c in &plan.consensus {
            offsets.push(offsets[offsets.len() - 1] + c.neighbours.len());
        }
        let total = offsets[modes];
        let sink = u32::try_from(total).unwrap_or(SINK);
        let mut positions = vec![sink; senders.len() * modes];
        for (u, from) in senders.iter().enumerate() {
            for (ci, cm) in plan.consensus.iter().enumerate() {
                // The first stage of filtering, as a binary search would find it.
                if let Ok(pos) = cm.neighbours.binary_search(from) {
                    positions[u * modes + ci] = u32::try_from(offsets[ci] + pos).unwrap_or(sink);
                }
            }
        }
        let powers = plan
            .consensus
            .iter()
            .map(|c| {
                let lambda = plan.lambdas.get(c.mode).copied().unwrap_or(0.0);
                let mut p = [1.0; POW_TABLE];
                for (tau, v) in p.iter_mut().enumerate().skip(1) {
                    *v = lambda.powi(tau as i32);
                }
                p
            })
            .collect();
        let rows = plan.observer.cbar.nrows();
        let consensus_modes = plan.consensus.iter().map(|c| c.mode).collect();
        // Weights that do not match the entries (a hand-made plan) are ignored: uniform.
        let weighted = plan.weights.as_ref().and_then(|w| {
            let fits = w.len() == plan.consensus.len()
                && w.iter()
                    .zip(&plan.consensus)
                    .all(|(w, c)| w.variances.len() == c.neighbours.len());
            fits.then(|| Weighted {
                variances: w.iter().flat_map(|e| e.variances.iter().copied()).collect(),
                process: w.iter().map(|e| e.process).collect(),
                modulus: w.iter().map(|e| e.modulus).collect(),
                values: Vec::new(),
            })
        });
        Self {
            plan,
            zhat: vec![0.0; n],
            next: vec![0.0; n],
            modes: consensus_modes,
            senders,
            positions,
            offsets,
            memory: vec![Slot::default(); total + 1],
            powers,
            innovation: vec![0.0; rows],
            scratch: Vec::new(),
            stats: NodeStats::default(),
            pairs,
            weighted,
        }
    }

    pub fn plan(&self) -> &NodePlan {
        &self.plan
    }

    /// `zhat_i[k]` in modal coordinates: what the node sends and reports this round.
    pub fn estimate(&self) -> &[f64] {
        &self.zhat
    }

    pub fn stats(&self) -> &NodeStats {
        &self.stats
    }

    /// Round `k`: takes `y_i[k]` and the messages delivered at `k`, and moves to
    /// `zhat_i[k+1]`.
    pub fn step(&mut self, k: u64, y: &[f64], inbox: &[Incoming<'_>]) -> Result<(), StepError> {
        self.check_measurement(y)?;
        let mut intake = self.intake(k);
        for msg in inbox {
            intake.receive(msg.from, msg.payload);
        }
        let counts = intake.close();
        self.finish(k, y, &counts)
    }

    /// The measurement must have one entry per row of `C_i`.
    pub(crate) fn check_measurement(&self, y: &[f64]) -> Result<(), StepError> {
        let rows = self.plan.observer.cbar.nrows();
        if y.len() != rows {
            return Err(StepError::MeasurementLength {
                node: self.plan.id,
                got: y.len(),
                expected: rows,
            });
        }
        Ok(())
    }

    /// The start of round `k`'s intake. [`NodeState::step`] is `intake`, then
    /// [`Intake::receive`] for every message of the inbox in order, then [`Intake::close`]
    /// and [`NodeState::finish`]; the simulator calls them itself to hand messages over as
    /// the channel delivers them, without collecting an inbox.
    #[inline(always)]
    pub(crate) fn intake(&mut self, k: u64) -> Intake<'_> {
        Intake {
            k,
            width: self.zhat.len(),
            senders: &self.senders,
            modes: &self.modes,
            positions: &self.positions,
            sink: self.memory.len() - 1,
            memory: &mut self.memory,
            cursor: 0,
            last_from: 0,
            counts: NodeStats::default(),
        }
    }

    /// `from`'s row in the sender table, [`SenderRow::NONE`] when it is a neighbour for no
    /// consensus mode.
    pub(crate) fn sender_row(&self, from: usize) -> SenderRow {
        match self.senders.binary_search(&from) {
            Ok(u) => u32::try_from(u).map_or(SenderRow::NONE, SenderRow),
            Err(_) => SenderRow::NONE,
        }
    }

    /// The end of round `k`: the local observer on `y_i[k]` and the consensus on what was
    /// received (see [`NodeState::intake`]). `y` has been checked
    /// ([`NodeState::check_measurement`]).
    pub(crate) fn finish(
        &mut self,
        k: u64,
        y: &[f64],
        intake: &NodeStats,
    ) -> Result<(), StepError> {
        self.check_measurement(y)?;
        self.stats.add(intake);
        let obs = &self.plan.observer;
        let n = self.plan.lambdas.len();
        // Local observer on O_i.
        for (r, inn) in self.innovation.iter_mut().enumerate() {
            let mut s = y[r];
            for (c, &j) in obs.modes.iter().enumerate() {
                s -= obs.cbar[(r, c)] * self.zhat[j];
            }
            *inn = s;
        }
        for (c, &j) in obs.modes.iter().enumerate() {
            let mut v = obs.lambdas[c] * self.zhat[j];
            for (r, inn) in self.innovation.iter().enumerate() {
                v += obs.gain[(c, r)] * inn;
            }
            self.next[j] = v;
        }
        for &(j, partner, coefficient) in &self.pairs.cross {
            self.next[j] += coefficient * self.zhat[partner];
        }

        // Consensus on UO_i.
        let f = self.plan.f;
        let rule = self.plan.rule;
        let now = k.wrapping_add(1);
        let mut stack = [0.0f64; STACK_VALUES];
        for (ci, &mode) in self.modes.iter().enumerate() {
            if self.pairs.entry_paired.get(ci) == Some(&true) {
                continue;
            }
            let lambda = self.plan.lambdas[mode];
            let (lo, hi) = (self.offsets[ci], self.offsets[ci + 1]);
            let m = hi - lo;
            let memory = &self.memory[lo..hi];
            let buf: &mut [f64] = if m <= STACK_VALUES {
                &mut stack[..m]
            } else {
                self.scratch.clear();
                self.scratch.resize(m, 0.0);
                &mut self.scratch
            };
            let used = match rule {
                Rule::SwLfse | Rule::Median | Rule::Mean => {
                    let powers = &self.powers[ci];
                    for (
                        out,
                        &Slot {
                            stamp1: s1,
                            value: v,
                        },
                    ) in buf.iter_mut().zip(memory)
                    {
                        *out = slot_rescaled(powers, lambda, s1, v, now);
                    }
                    m
                }
                Rule::Lfse => {
                    for (
                        out,
                        &Slot {
                            stamp1: s1,
                            value: v,
                        },
                    ) in buf.iter_mut().zip(memory)
                    {
                        *out = if s1 == now { v } else { 0.0 };
                    }
                    m
                }
                Rule::ErasureLfse => {
                    // Compacted without a branch (under erasures freshness is a coin toss):
                    // every value is written at `used`, which moves on only past a fresh one.
                    let mut used = 0;
                    for &Slot {
                        stamp1: s1,
                        value: v,
                    } in memory
                    {
                        if let Some(out) = buf.get_mut(used) {
                            *out = v;
                        }
                        used += usize::from(s1 == now);
                    }
                    used
                }
            };
            let buf = &mut buf[..used];
            let agg = match (rule, self.weighted.as_mut()) {
                (Rule::SwLfse, Some(w)) => {
                    // The same rescaled values, each with its variance grown by its age;
                    // nothing received yet: the largest variance (the smallest weight).
                    w.values.clear();
                    for (p, (&v, slot)) in buf.iter().zip(memory).enumerate() {
                        let var = if slot.stamp1 == 0 {
                            f64::MAX
                        } else {
                            rescaled_variance(
                                w.variances[lo + p],
                                w.modulus[ci],
                                now.wrapping_sub(slot.stamp1),
                                w.process[ci],
                            )
                        };
                        w.values.push((v, var));
                    }
                    inverse_variance_trimmed_mean(&mut w.values, f).map(|(m, _)| m)
                }
                (Rule::SwLfse | Rule::Lfse | Rule::ErasureLfse, _) => trimmed_mean(buf, f),
                (Rule::Median, _) => median(buf, f),
                (Rule::Mean, _) => mean(buf),
            };
            self.next[mode] = match agg {
                Some(a) => lambda * a,
                None => {
                    self.stats.open_loop_updates += 1;
                    lambda * self.zhat[mode]
                }
            };
        }
        self.pair_consensus(now);
        for j in 0..n {
            if self.pairs.coordinate_paired.get(j) == Some(&true) {
                continue;
            }
            if !self.next[j].is_finite() {
                self.stats.held_updates += 1;
                // The paper's open loop, `lambda zhat`; the previous value only when even
                // that overflows.
                let open = self.plan.lambdas[j] * self.zhat[j];
                self.next[j] = if open.is_finite() { open } else { self.zhat[j] };
            }
        }
        for &(at, lambda) in &self.pairs.all {
            let next = [self.next[at], self.next[at + 1]];
            if !(next[0].is_finite() && next[1].is_finite()) {
                self.stats.held_updates += 1;
                let z = [self.zhat[at], self.zhat[at + 1]];
                let open = rotate(lambda, z);
                let keep = if open[0].is_finite() && open[1].is_finite() {
                    open
                } else {
                    z
                };
                self.next[at] = keep[0];
                self.next[at + 1] = keep[1];
            }
        }
        std::mem::swap(&mut self.zhat, &mut self.next);
        Ok(())
    }

    /// The consensus update of every pair in `UO_i` (round `now - 1` closing): a
    /// neighbour's stored 2-vector counts when both coordinates carry the same stamp (a
    /// message whose value for one coordinate was refused updates only the other: that
    /// neighbour then counts as no value, 0 or not fresh, until its next whole message).
    fn pair_consensus(&mut self, now: u64) {
        let (f, rule) = (self.plan.f, self.plan.rule);
        let pairs = &mut self.pairs;
        for pc in &pairs.consensus {
            let (lo, hi) = (self.offsets[pc.first], self.offsets[pc.first + 1]);
            let lo2 = self.offsets[pc.second];
            let (xs, ys) = (&mut pairs.xs, &mut pairs.ys);
            xs.clear();
            ys.clear();
            for p in 0..hi - lo {
                let (a, b) = (self.memory[lo + p], self.memory[lo2 + p]);
                let whole = a.stamp1 != 0 && a.stamp1 == b.stamp1;
                let v = [a.value, b.value];
                let value = match rule {
                    Rule::SwLfse | Rule::Median | Rule::Mean => {
                        let tau = now.wrapping_sub(a.stamp1);
                        if !whole {
                            Some([0.0, 0.0])
                        } else if tau == 0 {
                            Some(v)
                        } else {
                            let p = match pc.powers.get(tau as usize) {
                                Some(&p) => p,
                                None => pair_power(pc.lambda, tau),
                            };
                            let r = rotate(p, v);
                            // An ancient stamp whose rescaling overflows is no value, as for
                            // a real mode.
                            Some(if r[0].is_finite() && r[1].is_finite() {
                                r
                            } else {
                                [0.0, 0.0]
                            })
                        }
                    }
                    Rule::Lfse => Some(if whole && a.stamp1 == now {
                        v
                    } else {
                        [0.0, 0.0]
                    }),
                    Rule::ErasureLfse => (whole && a.stamp1 == now).then_some(v),
                };
                if let Some([x, y]) = value {
                    xs.push(x);
                    ys.push(y);
                }
            }
            let aggregate = |vals: &mut Vec<f64>| match rule {
                Rule::SwLfse | Rule::Lfse | Rule::ErasureLfse => trimmed_mean(vals, f),
                Rule::Median => median(vals, f),
                Rule::Mean => mean(vals),
            };
            let out = match (aggregate(xs), aggregate(ys)) {
                (Some(x), Some(y)) => rotate(pc.lambda, [x, y]),
                _ => {
                    self.stats.open_loop_updates += 1;
                    rotate(pc.lambda, [self.zhat[pc.at], self.zhat[pc.at + 1]])
                }
            };
            self.next[pc.at] = out[0];
            self.next[pc.at + 1] = out[1];
        }
    }
}

impl Pairs {
    /// The pair data of `plan`; a pair in `UO_i` gets its second coordinate's consensus
    /// entry aligned with the first's (same neighbours and level), so that their memory
    /// slots line up neighbour by neighbour.
    fn of(plan: &mut NodePlan) -> Self {
        let n = plan.lambdas.len();
        let mut out = Pairs {
            entry_paired: vec![false; plan.consensus.len()],
            coordinate_paired: vec![false; n],
            ..Pairs::default()
        };
        for pair in &plan.pairs {
            let (at, im) = (pair.at, pair.im);
            let Some(&re) = plan.lambdas.get(at) else {
                continue;
            };
            if at + 1 >= n || !im.is_finite() {
                continue;
            }
            let lambda = Complex::new(re, im);
            out.coordinate_paired[at] = true;
            out.coordinate_paired[at + 1] = true;
            out.all.push((at, lambda));
            let obs = &plan.observer.modes;
            if obs.contains(&at) && obs.contains(&(at + 1)) {
                out.cross.push((at, at + 1, im));
                out.cross.push((at + 1, at, -im));
            }
            let first = plan.consensus.iter().position(|c| c.mode == at);
            let second = plan.consensus.iter().position(|c| c.mode == at + 1);
            if let (Some(first), Some(second)) = (first, second) {
                let (neighbours, level) = {
                    let c = &plan.consensus[first];
                    (c.neighbours.clone(), c.level)
                };
                plan.consensus[second].neighbours = neighbours;
                plan.consensus[second].level = level;
                out.entry_paired[first] = true;
                out.entry_paired[second] = true;
                let mut powers = [Complex::new(1.0, 0.0); POW_TABLE];
                for (tau, p) in powers.iter_mut().enumerate() {
                    *p = pair_power(lambda, tau as u64);
                }
                out.consensus.push(PairConsensus {
                    first,
                    second,
                    at,
                    lambda,
                    powers,
                });
            } else if first.is_some() || second.is_some() {
                // One coordinate in `O_i`, the other in `UO_i` (a hand-made plan: the design
                // phase puts a pair's block on one side): no block update applies; the
                // coordinates run as real modes of diagonal `re`.
                out.coordinate_paired[at] = false;
                out.coordinate_paired[at + 1] = false;
                out.all.pop();
            }
        }
        out
    }
}

/// One message's values into the memory slots `at` of the consensus modes `modes` (the sink
/// slot for a mode the sender is not a neighbour for): the latest stamp wins; of equal
/// stamps, the first one.
#[inline(always)]
fn update<const M: usize>(
    modes: [usize; M],
    at: [u32; M],
    stamp1: u64,
    values: &[f64],
    memory: &mut [Slot],
    counts: &mut NodeStats,
    sink: usize,
) {
    for (mode, at) in modes.into_iter().zip(at) {
        let Some(&v) = values.get(mode) else { continue };
        let at = at as usize;
        if !v.is_finite() {
            if at < sink {
                counts.non_finite_values += 1;
            }
            continue;
        }
        let Some(slot) = memory.get_mut(at) else {
            continue;
        };
        // A mask rather than a branch: under a random channel the outcome is a coin toss.
        let take = 0u64.wrapping_sub(u64::from(stamp1 > slot.stamp1));
        slot.stamp1 ^= (slot.stamp1 ^ stamp1) & take;
        let bits = slot.value.to_bits();
        slot.value = f64::from_bits(bits ^ ((bits ^ v.to_bits()) & take));
    }
}

/// Round `k`'s intake: a node's memory, borrowed while the round's messages arrive
/// ([`NodeState::intake`]), with the counts kept apart until [`Intake::close`].
pub(crate) struct Intake<'a> {
    k: u64,
    /// `n`: the length of a well-formed value vector.
    width: usize,
    senders: &'a [usize],
    modes: &'a [usize],
    positions: &'a [u32],
    /// The sink slot (the last one).
    sink: usize,
    memory: &'a mut [Slot],
    /// The position in `senders` and the last sender seen.
    cursor: usize,
    last_from: usize,
    counts: NodeStats,
}

impl Intake<'_> {
    /// One message of round `k`'s inbox.
    #[inline]
    pub(crate) fn receive(&mut self, from: usize, payload: Payload<'_>) {
        // Drivers hand the inbox ordered by sender: a cursor into `senders` that only moves
        // forward finds each one in a step or two; a sender out of order is searched for.
        // (The cursor only speeds the search up: the row found is the same from anywhere.)
        let mut cursor = self.cursor;
        if from < self.last_from {
            cursor = self.senders.partition_point(|&s| s < from);
        } else {
            while cursor < self.senders.len() && self.senders[cursor] < from {
                cursor += 1;
            }
        }
        self.cursor = cursor;
        self.last_from = from;
        let row = if self.senders.get(cursor) == Some(&from) {
            u32::try_from(cursor).map_or(SenderRow::NONE, SenderRow)
        } else {
            SenderRow::NONE
        };
        self.receive_row(row, payload);
    }

    /// One message of round `k`'s inbox from the sender whose row is `row`
    /// ([`NodeState::sender_row`]): what [`Intake::receive`] does once it has found the row.
    #[inline(always)]
    pub(crate) fn receive_row(&mut self, row: SenderRow, payload: Payload<'_>) {
        self.counts.messages += 1;
        let (stamp, values) = match payload {
            Payload::Undecodable => {
                self.counts.undecodable += 1;
                return;
            }
            Payload::Estimate { stamp, values } => (stamp, values),
        };
        if values.len() != self.width {
            self.counts.malformed += 1;
            return;
        }
        if stamp > self.k {
            self.counts.future_stamps += 1;
            return;
        }
        if row == SenderRow::NONE {
            return;
        }
        let modes = self.modes.len();
        let start = row.0 as usize * modes;
        let Some(row) = self.positions.get(start..start + modes) else {
            return;
        };
        // `stamp <= k < u64::MAX` (rounds are counted in a `u64`), so `stamp + 1` is exact.
        let stamp1 = stamp.saturating_add(1);
        let (memory, counts, sink) = (&mut *self.memory, &mut self.counts, self.sink);
        // One or two consensus modes are the common case: unrolled (the same updates).
        match (self.modes, row) {
            (&[m0], &[a0]) => update([m0], [a0], stamp1, values, memory, counts, sink),
            (&[m0, m1], &[a0, a1]) => {
                update([m0, m1], [a0, a1], stamp1, values, memory, counts, sink);
            }
            (modes, row) => {
                for (&mode, &at) in modes.iter().zip(row) {
                    update([mode], [at], stamp1, values, memory, counts, sink);
                }
            }
        }
    }

    /// The end of the intake: what it counted.
    #[inline(always)]
    pub(crate) fn close(self) -> NodeStats {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    pub(crate) fn consensus_node(
        neighbours: Vec<usize>,
        rule: Rule,
        f: usize,
        lambda: f64,
    ) -> NodeState {
        let observer = Observer::design(99, vec![], vec![], DMatrix::zeros(0, 0)).unwrap();
        NodeState::new(NodePlan {
            id: 99,
            lambdas: vec![lambda],
            pairs: Vec::new(),
            observer,
            consensus: vec![ConsensusMode {
                mode: 0,
                neighbours,
                level: Some(1),
            }],
            rule,
            f,
            weights: None,
        })
    }

    fn est(from: usize, stamp: u64, v: &[f64]) -> Incoming<'_> {
        Incoming {
            from,
            payload: Payload::Estimate { stamp, values: v },
        }
    }

    #[test]
    fn sw_lfse_rescales_stale_values_and_trims() {
        let mut node = consensus_node(vec![1, 2, 3, 4, 5], Rule::SwLfse, 1, 2.0);
        let (a, b, c, d, e) = ([1.0], [3.0], [100.0], [-50.0], [2.0]);
        node.step(
            0,
            &[],
            &[
                est(1, 0, &a),
                est(2, 0, &b),
                est(3, 0, &c),
                est(4, 0, &d),
                est(5, 0, &e),
            ],
        )
        .unwrap();
        // Trim 100 and -50: mean of 1, 3, 2 is 2, times lambda.
        assert_eq!(node.estimate(), &[4.0]);
        // Round 1: nothing new; all memories are one round old: rescaled by 2.
        node.step(1, &[], &[]).unwrap();
        assert_eq!(node.estimate(), &[8.0]);
    }

    #[test]
    fn refused_inputs_count_as_no_value() {
        let mut node = consensus_node(vec![1, 2, 3], Rule::SwLfse, 1, 1.0);
        let good = [5.0];
        let nan = [f64::NAN];
        let wrong_len = [1.0, 2.0];
        node.step(
            3,
            &[],
            &[
                est(1, 3, &good),
                est(2, 4, &good),
                est(3, 3, &nan),
                est(3, 3, &wrong_len),
                Incoming {
                    from: 2,
                    payload: Payload::Undecodable,
                },
                est(7, 3, &good),
            ],
        )
        .unwrap();
        let s = node.stats();
        assert_eq!(
            (
                s.future_stamps,
                s.non_finite_values,
                s.malformed,
                s.undecodable
            ),
            (1, 1, 1, 1)
        );
        // Only node 1 delivered: values [5, 0, 0], median-ish trimmed mean = 0.
        assert_eq!(node.estimate(), &[0.0]);
    }

    #[test]
    fn erasure_lfse_runs_open_loop_without_enough_values() {
        let mut node = consensus_node(vec![1, 2, 3], Rule::ErasureLfse, 1, 2.0);
        let v = [1.0];
        node.step(0, &[], &[est(1, 0, &v), est(2, 0, &v), est(3, 0, &v)])
            .unwrap();
        assert_eq!(node.estimate(), &[2.0]);
        // Stale stamps do not count for the erasure rule.
        node.step(1, &[], &[est(1, 0, &v), est(2, 1, &v), est(3, 1, &v)])
            .unwrap();
        assert_eq!(node.estimate(), &[4.0]);
        assert_eq!(node.stats().open_loop_updates, 1);
    }

    #[test]
    fn lfse_uses_zero_for_missing_values() {
        let mut node = consensus_node(vec![1, 2, 3], Rule::Lfse, 1, 1.0);
        let v = [6.0];
        node.step(0, &[], &[est(1, 0, &v), est(2, 0, &v), est(3, 0, &v)])
            .unwrap();
        assert_eq!(node.estimate(), &[6.0]);
        node.step(1, &[], &[est(1, 1, &v)]).unwrap();
        assert_eq!(node.estimate(), &[0.0]);
    }

    #[test]
    fn an_overflowing_update_runs_open_loop_and_holds_only_when_that_overflows() {
        // lambda = 2 times a finite value near f64::MAX overflows.
        let (one, big) = ([1.0], [f64::MAX]);
        let mut node = consensus_node(vec![1], Rule::SwLfse, 0, 2.0);
        node.step(0, &[], &[est(1, 0, &one)]).unwrap();
        assert_eq!(node.estimate(), &[2.0]);
        node.step(1, &[], &[est(1, 1, &big)]).unwrap();
        assert_eq!(node.estimate(), &[4.0], "lambda zhat, not the previous 2");
        assert_eq!(node.stats().held_updates, 1);
        // When even lambda zhat overflows, the previous value is kept.
        let mut node = consensus_node(vec![1], Rule::SwLfse, 0, 2.0);
        node.step(0, &[], &[est(1, 0, &[8e307])]).unwrap();
        assert_eq!(node.estimate(), &[1.6e308]);
        node.step(1, &[], &[est(1, 1, &big)]).unwrap();
        assert_eq!(node.estimate(), &[1.6e308]);
        assert_eq!(node.stats().held_updates, 1);
    }

    /// A node estimating the pair `lambda = re ± im i` (coordinates 0 and 1) by consensus.
    fn pair_node(neighbours: Vec<usize>, rule: Rule, f: usize, lambda: Complex<f64>) -> NodeState {
        let observer = Observer::design(99, vec![], vec![], DMatrix::zeros(0, 0)).unwrap();
        let entry = |mode| ConsensusMode {
            mode,
            neighbours: neighbours.clone(),
            level: Some(1),
        };
        NodeState::new(NodePlan {
            id: 99,
            lambdas: vec![lambda.re, lambda.re],
            pairs: vec![PairBlock {
                at: 0,
                im: lambda.im,
            }],
            observer,
            consensus: vec![entry(0), entry(1)],
            rule,
            f,
            weights: None,
        })
    }

    /// The node's pair update is `blockrules::pair_update` (rescale by `B^tau`, trim per
    /// coordinate, average, `B`) on what its memory holds, bit for bit; a neighbour whose
    /// last message had one refused coordinate counts as the zero vector.
    #[test]
    fn a_pairs_update_is_the_block_rule_on_the_memory() {
        let l = Complex::new(1.05 * 0.5, 1.05 * 3f64.sqrt() / 2.0);
        let mut node = pair_node(vec![1, 2, 3, 4, 5], Rule::SwLfse, 1, l);
        let vals = [
            [1.0, 2.0],
            [3.0, -1.0],
            [100.0, -50.0],
            [-0.5, 0.25],
            [2.0, 2.0],
        ];
        let inbox: Vec<Incoming<'_>> = (0..5).map(|u| est(u + 1, 3, &vals[u])).collect();
        node.step(3, &[], &inbox).unwrap();
        // Round 5: neighbours 1 and 2 send again; 3's new message has a NaN coordinate.
        let (new1, new2, bad) = ([0.5, 0.5], [1.5, -2.0], [f64::NAN, 7.0]);
        node.step(4, &[], &[]).unwrap();
        node.step(
            5,
            &[],
            &[est(1, 5, &new1), est(2, 4, &new2), est(3, 5, &bad)],
        )
        .unwrap();
        assert_eq!(node.stats().non_finite_values, 1);
        // What the memory holds at round 5, with each value's power lambda^(5 - stamp).
        let p = |tau| pair_power(l, tau);
        let stored = [
            (new1, p(0)),
            (new2, p(1)),
            ([0.0, 0.0], p(0)),
            (vals[3], p(2)),
            (vals[4], p(2)),
        ];
        let want = crate::blockrules::pair_update(&stored, l, 1, &mut Vec::new(), &mut Vec::new())
            .unwrap();
        let got = node.estimate();
        assert_eq!(
            [got[0].to_bits(), got[1].to_bits()],
            [want[0].to_bits(), want[1].to_bits()]
        );
    }

    #[test]
    fn a_pair_without_enough_values_runs_its_block_open_loop() {
        let l = Complex::new(0.6, 0.8);
        let mut node = pair_node(vec![1, 2, 3], Rule::ErasureLfse, 1, l);
        let v = [1.0, 0.0];
        node.step(0, &[], &[est(1, 0, &v), est(2, 0, &v), est(3, 0, &v)])
            .unwrap();
        // B (1, 0) = (re, -im).
        assert_eq!(node.estimate(), &[0.6, -0.8]);
        node.step(1, &[], &[est(1, 1, &v)]).unwrap();
        assert_eq!(node.stats().open_loop_updates, 1);
        let want = rotate(l, [0.6, -0.8]);
        assert_eq!(node.estimate(), &want[..]);
    }

    #[test]
    fn wrong_measurement_length_is_an_error_not_a_panic() {
        let mut node = consensus_node(vec![1], Rule::Mean, 0, 1.0);
        assert!(node.step(0, &[1.0], &[]).is_err());
    }
}
