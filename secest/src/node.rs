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

use crate::observer::Observer;
use crate::rules::{mean, median, rescale, trimmed_mean, Rule};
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

/// Everything a node knows from the design phase. Immutable during a run.
#[derive(Clone, Debug, PartialEq)]
pub struct NodePlan {
    pub id: usize,
    /// `lambda_j` of every mode.
    pub lambdas: Vec<f64>,
    pub observer: Observer,
    /// The modes in `UO_i`, ascending.
    pub consensus: Vec<ConsensusMode>,
    pub rule: Rule,
    pub f: usize,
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
    /// Mode updates that ran open loop (too few values for the rule).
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

#[derive(Clone, Copy, Debug, Default)]
struct Slot {
    filled: bool,
    stamp: u64,
    value: f64,
}

/// Where an entry of the position table says "not a neighbour for this mode".
const NOT_A_NEIGHBOUR: u32 = u32::MAX;

/// The largest rescaling age whose `lambda^tau` is tabulated per mode.
const POW_TABLE: usize = 16;

/// A node's evolving state.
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
    /// `memory` and `fresh` (`offsets[ci]` plus its position in that mode's neighbour
    /// list), or `NOT_A_NEIGHBOUR`.
    positions: Vec<u32>,
    /// Where each consensus mode's entries start in `memory` and `fresh` (`modes + 1`
    /// offsets).
    offsets: Vec<usize>,
    /// Per consensus mode, per neighbour position: the latest value.
    memory: Vec<Slot>,
    /// Per consensus mode, per neighbour position: this round's value.
    fresh: Vec<Option<f64>>,
    /// Per consensus mode: `lambda.powi(tau)` for `tau` in `0..POW_TABLE` (the same call
    /// [`rescale`] makes, so the same bits).
    powers: Vec<[f64; POW_TABLE]>,
    /// The intake's position in `senders` and the last sender seen (this round).
    cursor: usize,
    last_from: usize,
    innovation: Vec<f64>,
    scratch: Vec<f64>,
    stats: NodeStats,
}

impl NodeState {
    /// A node with all estimates 0.
    pub fn new(plan: NodePlan) -> Self {
        let n = plan.lambdas.len();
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
        let mut positions = vec![NOT_A_NEIGHBOUR; senders.len() * modes];
        for (u, from) in senders.iter().enumerate() {
            for (ci, cm) in plan.consensus.iter().enumerate() {
                // The first stage of filtering, as a binary search would find it.
                if let Ok(pos) = cm.neighbours.binary_search(from) {
                    positions[u * modes + ci] =
                        u32::try_from(offsets[ci] + pos).unwrap_or(NOT_A_NEIGHBOUR);
                }
            }
        }
        let total = offsets[modes];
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
        Self {
            plan,
            zhat: vec![0.0; n],
            next: vec![0.0; n],
            modes: consensus_modes,
            senders,
            positions,
            offsets,
            memory: vec![Slot::default(); total],
            fresh: vec![None; total],
            powers,
            cursor: 0,
            last_from: 0,
            innovation: vec![0.0; rows],
            scratch: Vec::new(),
            stats: NodeStats::default(),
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
        self.begin(k);
        for msg in inbox {
            self.receive(k, msg.from, msg.payload);
        }
        self.finish(k, y)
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

    /// The start of round `k`'s intake. [`NodeState::step`] is `begin`, then
    /// [`NodeState::receive`] for every message of the inbox in order, then
    /// [`NodeState::finish`]; the simulator calls them itself to hand messages over as the
    /// channel delivers them, without collecting an inbox.
    #[inline]
    pub(crate) fn begin(&mut self, _k: u64) {
        if matches!(self.plan.rule, Rule::Lfse | Rule::ErasureLfse) {
            self.fresh.iter_mut().for_each(|v| *v = None);
        }
        self.cursor = 0;
        self.last_from = 0;
    }

    /// One message of round `k`'s inbox (see [`NodeState::begin`]).
    #[inline]
    pub(crate) fn receive(&mut self, k: u64, from: usize, payload: Payload<'_>) {
        self.stats.messages += 1;
        let (stamp, values) = match payload {
            Payload::Undecodable => {
                self.stats.undecodable += 1;
                return;
            }
            Payload::Estimate { stamp, values } => (stamp, values),
        };
        if values.len() != self.zhat.len() {
            self.stats.malformed += 1;
            return;
        }
        if stamp > k {
            self.stats.future_stamps += 1;
            return;
        }
        // Drivers hand the inbox ordered by sender: a cursor into `senders` that only moves
        // forward finds each one in a step or two; a sender out of order is searched for.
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
        if self.senders.get(cursor) != Some(&from) {
            return;
        }
        let track_fresh = matches!(self.plan.rule, Rule::Lfse | Rule::ErasureLfse);
        let modes = self.modes.len();
        let row = &self.positions[cursor * modes..(cursor + 1) * modes];
        for (&mode, &at) in self.modes.iter().zip(row) {
            if at == NOT_A_NEIGHBOUR {
                continue;
            }
            let v = values[mode];
            if !v.is_finite() {
                self.stats.non_finite_values += 1;
                continue;
            }
            let at = at as usize;
            let slot = &mut self.memory[at];
            if !slot.filled || stamp > slot.stamp {
                *slot = Slot {
                    filled: true,
                    stamp,
                    value: v,
                };
            }
            if track_fresh && stamp == k && self.fresh[at].is_none() {
                self.fresh[at] = Some(v);
            }
        }
    }

    /// The end of round `k`: the local observer on `y_i[k]` and the consensus on what was
    /// received (see [`NodeState::begin`]). `y` has been checked
    /// ([`NodeState::check_measurement`]).
    pub(crate) fn finish(&mut self, k: u64, y: &[f64]) -> Result<(), StepError> {
        self.check_measurement(y)?;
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

        // Consensus on UO_i.
        let f = self.plan.f;
        for (ci, cm) in self.plan.consensus.iter().enumerate() {
            let lambda = self.plan.lambdas[cm.mode];
            let range = self.offsets[ci]..self.offsets[ci + 1];
            self.scratch.clear();
            match self.plan.rule {
                Rule::SwLfse | Rule::Median | Rule::Mean => {
                    let powers = &self.powers[ci];
                    let memory = &self.memory[range];
                    self.scratch.resize(memory.len(), 0.0);
                    for (out, s) in self.scratch.iter_mut().zip(memory) {
                        *out = if !s.filled {
                            0.0
                        } else {
                            let tau = k - s.stamp;
                            if tau == 0 {
                                s.value
                            } else if let Some(p) = powers.get(tau as usize) {
                                // `rescale` with the power looked up.
                                let r = p * s.value;
                                if r.is_finite() {
                                    r
                                } else {
                                    0.0
                                }
                            } else {
                                rescale(lambda, tau, s.value)
                            }
                        };
                    }
                }
                Rule::Lfse => self
                    .scratch
                    .extend(self.fresh[range].iter().map(|v| v.unwrap_or(0.0))),
                Rule::ErasureLfse => self.scratch.extend(self.fresh[range].iter().flatten()),
            }
            let agg = match self.plan.rule {
                Rule::SwLfse | Rule::Lfse | Rule::ErasureLfse => trimmed_mean(&mut self.scratch, f),
                Rule::Median => median(&mut self.scratch, f),
                Rule::Mean => mean(&self.scratch),
            };
            let open = lambda * self.zhat[cm.mode];
            self.next[cm.mode] = match agg {
                Some(a) => lambda * a,
                None => {
                    self.stats.open_loop_updates += 1;
                    open
                }
            };
        }
        for j in 0..n {
            if !self.next[j].is_finite() {
                self.stats.held_updates += 1;
                // The paper's open loop, `lambda zhat`; the previous value only when even
                // that overflows.
                let open = self.plan.lambdas[j] * self.zhat[j];
                self.next[j] = if open.is_finite() { open } else { self.zhat[j] };
            }
        }
        std::mem::swap(&mut self.zhat, &mut self.next);
        Ok(())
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
            observer,
            consensus: vec![ConsensusMode {
                mode: 0,
                neighbours,
                level: Some(1),
            }],
            rule,
            f,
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

    #[test]
    fn wrong_measurement_length_is_an_error_not_a_panic() {
        let mut node = consensus_node(vec![1], Rule::Mean, 0, 1.0);
        assert!(node.step(0, &[1.0], &[]).is_err());
    }
}
