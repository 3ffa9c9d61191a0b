//! f-local Byzantine adversaries.
//!
//! A compromised node runs the same harness as a regular one (a *shadow* [`NodeState`] fed
//! with its measurements and inbox, so it always has an honest-looking estimate), but sends
//! what its [`Strategy`] says, possibly a different message to each out-neighbour. It is
//! omniscient: it sees the true modal state, every node's estimate of the round and every
//! node's plan. It also knows the channel ("completely aware of the network topology and
//! any variations to such topology due to communication drop-outs"): it is given the
//! channel model and the seed at construction, and since every channel decision is a pure
//! function of `(seed, from, to, round)` ([`ChannelModel::decide`]) it computes, for any link
//! and round, exactly what the receiver-side shim will do, in every driver alike.
//! Deviations are scaled by `s_j = max(|z_j[k]|, 1)` so that an attack stays meaningful
//! however fast an unstable plant grows. Randomised strategies draw from the counter-based
//! stream `(seed, adversary, recipient)` at index `k n + j`.

use crate::channel::{ChannelModel, LinkChannel};
use crate::model::System;
use crate::node::{Incoming, NodePlan, NodeState, StepError};
use crate::rng::{link_stream, symmetric, KeyedHash, Purpose};
use nalgebra::DVector;
use std::collections::{BTreeMap, VecDeque};
use std::fmt;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    High,
    Low,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GarbageKind {
    /// Every value NaN.
    Nan,
    /// Every value infinite (alternating sign by mode).
    Inf,
    /// Bytes that do not decode.
    Bytes,
    /// NaN, inf and bytes in turn, round by round.
    Mixed,
}

/// What a compromised node does.
#[derive(Clone, Debug, PartialEq)]
pub enum Strategy {
    /// Follows the algorithm (a control experiment).
    Honest,
    /// Never sends.
    Silent,
    /// Honest until round `at`, silent from then on (a crash fault).
    Crash { at: u64 },
    /// Sends `value` for every mode.
    Constant { value: f64 },
    /// Sends `z_j + offset s_j`.
    Bias { offset: f64 },
    /// Sends `z_j + scale s_j u`, `u` uniform in `[-1, 1)`, fresh per recipient, mode and round.
    Random { scale: f64 },
    /// Sends `z_j + slope k s_j`: a deviation that grows with the round.
    Ramp { slope: f64 },
    /// Sends `z_j + offset s_j` to its even-positioned out-neighbours and `z_j - offset s_j`
    /// to the others.
    TwoFaced { offset: f64 },
    /// Stays inside the honest range so that trimming keeps it: sends each recipient the
    /// largest (`High`) or smallest (`Low`) current estimate among that recipient's regular
    /// MEDAG neighbours.
    Stealthy { side: Side },
    /// A fresh stamp on a stale value: the true state of round `k - age`, stamped `k`; before
    /// round `age`, the oldest state it has, `z[0]`, stamped `k`.
    FreshStale { age: u64 },
    /// A stamp `ahead` rounds in the future on a wrong value (regular nodes refuse it).
    FutureStamp { ahead: u64 },
    /// Stamp `k / 2` (ever older, yet newer every round, so it replaces the recipient's
    /// memory) on a value that rescales to `z_j + offset s_j` at round `k`, or `f64::MAX` once
    /// that cannot be expressed (then the rescaling overflows and the value counts as 0):
    /// tries to abuse the rescaling.
    AncientStamp { offset: f64 },
    /// Non-finite values or undecodable bytes.
    Garbage { kind: GarbageKind },
    /// Example 1: a compromised source that runs the honest algorithm on the measurements of
    /// a plant started at `x0` instead of the real one.
    ConflictingSource { x0: Vec<f64> },
    /// Uses the channel: for each recipient and each mode the recipient runs consensus on,
    /// sends `z_j + offset s_j` (stamped `k`) exactly on the rounds when fewer than `quorum`
    /// of that recipient's regular MEDAG neighbours (for that mode) get their round-`k`
    /// estimate to it at `k` (the others' links are down: dropped or late), so the recipient
    /// has few fresh regular values to compare it with; its honest estimate otherwise.
    /// `quorum = 1`: only when every such link is down.
    Opportunist { offset: f64, quorum: usize },
    /// Uses the channel to always hold the freshest stamp: each message is stamped with the
    /// round at which the recipient will first get it (its arrival round under the channel,
    /// `k` on time, `k + d` when `d` rounds late, the replay round of an erasure-delay
    /// round; `k` when it never arrives) and carries `z_j[a] + offset s_j[a]`, the true
    /// state at that arrival round `a` (`lambda_j^(a-k) z_j[k]`) pushed by `offset`. So the
    /// recipient never rescales it and never holds it stale, while the regular neighbours'
    /// entries are as old as the channel makes them.
    Freshest { offset: f64 },
    /// A strategy written outside this crate ([`CustomStrategy`]); in-process only (a
    /// scenario file cannot name it, so the process runtime never runs one).
    Custom(Custom),
}

impl Strategy {
    /// Whether its numbers are finite (NaN and infinities are `Garbage`'s to send, not a
    /// parameter of another strategy). Every variant is named, so that a new strategy with a
    /// number must say here whether it is finite.
    pub fn parameters_finite(&self) -> bool {
        match self {
            Strategy::Constant { value } => value.is_finite(),
            Strategy::Bias { offset }
            | Strategy::TwoFaced { offset }
            | Strategy::AncientStamp { offset }
            | Strategy::Opportunist { offset, .. }
            | Strategy::Freshest { offset } => offset.is_finite(),
            Strategy::Random { scale } => scale.is_finite(),
            Strategy::Ramp { slope } => slope.is_finite(),
            Strategy::ConflictingSource { x0 } => x0.iter().all(|v| v.is_finite()),
            Strategy::Honest
            | Strategy::Silent
            | Strategy::Crash { .. }
            | Strategy::Stealthy { .. }
            | Strategy::FreshStale { .. }
            | Strategy::FutureStamp { .. }
            | Strategy::Garbage { .. }
            | Strategy::Custom(_) => true,
        }
    }

    /// The strategy's family name, as written in scenario files.
    pub fn name(&self) -> &'static str {
        match self {
            Strategy::Honest => "honest",
            Strategy::Silent => "silent",
            Strategy::Crash { .. } => "crash",
            Strategy::Constant { .. } => "constant",
            Strategy::Bias { .. } => "bias",
            Strategy::Random { .. } => "random",
            Strategy::Ramp { .. } => "ramp",
            Strategy::TwoFaced { .. } => "two-faced",
            Strategy::Stealthy { .. } => "stealthy",
            Strategy::FreshStale { .. } => "fresh-stale",
            Strategy::FutureStamp { .. } => "future-stamp",
            Strategy::AncientStamp { .. } => "ancient-stamp",
            Strategy::Garbage { .. } => "garbage",
            Strategy::ConflictingSource { .. } => "conflicting-source",
            Strategy::Custom(_) => "custom",
            Strategy::Opportunist { .. } => "opportunist",
            Strategy::Freshest { .. } => "freshest",
        }
    }
}

/// A parameter as a person reads it: plainly from 1e-4 to 1e6 (and 0), else in scientific
/// notation (`1e200`, not two hundred digits).
fn num(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-4..1e6).contains(&a) || !a.is_finite() {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

impl fmt::Display for Strategy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Strategy::Crash { at } => write!(f, "crash at round {at}"),
            Strategy::Constant { value } => write!(f, "constant {}", num(*value)),
            Strategy::Bias { offset } => write!(f, "bias {}", num(*offset)),
            Strategy::Random { scale } => write!(f, "random, scale {}", num(*scale)),
            Strategy::Ramp { slope } => write!(f, "ramp, slope {}", num(*slope)),
            Strategy::TwoFaced { offset } => write!(f, "two-faced ±{}", num(*offset)),
            Strategy::Stealthy { side } => write!(
                f,
                "stealthy ({})",
                if *side == Side::High { "high" } else { "low" }
            ),
            Strategy::FreshStale { age } => write!(f, "fresh stamp on a value {age} rounds old"),
            Strategy::FutureStamp { ahead } => write!(f, "stamps {ahead} rounds in the future"),
            Strategy::AncientStamp { offset } => {
                write!(f, "ancient stamps, offset {}", num(*offset))
            }
            Strategy::Garbage { kind } => write!(f, "garbage ({kind:?})"),
            Strategy::ConflictingSource { x0 } => write!(
                f,
                "conflicting source, x0 = [{}]",
                x0.iter().map(|v| num(*v)).collect::<Vec<_>>().join(", ")
            ),
            Strategy::Opportunist { offset, quorum } => write!(
                f,
                "opportunist, offset {} when fewer than {quorum} regular links are up",
                num(*offset)
            ),
            Strategy::Freshest { offset } => {
                write!(f, "freshest stamp (arrival round), offset {}", num(*offset))
            }
            Strategy::Custom(c) => write!(f, "custom: {}", c.0.describe()),
            other => f.write_str(other.name()),
        }
    }
}

/// What a [`CustomStrategy`] sees when it decides one message.
#[derive(Debug)]
pub struct CustomContext<'a> {
    /// The round, the true state, every estimate and every plan.
    pub view: &'a View<'a>,
    /// This compromised node.
    pub me: usize,
    /// The recipient, and its position among this node's out-neighbours.
    pub to: usize,
    pub position: usize,
    /// The shadow's honest-looking estimate `zhat_me[k]` (what an honest node would send).
    pub honest: &'a [f64],
    /// The channel and the seed: `channel.decide(seed, from, to, round)` is what every link
    /// does, the same pure function the receivers apply.
    pub channel: &'a ChannelModel,
    pub seed: u64,
}

/// An adversary strategy of one's own, for in-process experiments: implement it and put it in
/// a scenario as `Strategy::Custom(Custom::new(...))` (examples/custom_sink.rs does). It
/// decides, per recipient and round, what to send; it must be a pure function of what it
/// is given (and of its own fields) for runs to stay reproducible.
pub trait CustomStrategy: Send + Sync + fmt::Debug {
    /// A short description for summaries.
    fn describe(&self) -> String;
    /// The message for `ctx.to` at round `ctx.view.round`; `None` sends nothing.
    fn message(&self, ctx: &CustomContext<'_>) -> Option<Forged>;
}

/// A shared [`CustomStrategy`] (compared by identity).
#[derive(Clone, Debug)]
pub struct Custom(pub std::sync::Arc<dyn CustomStrategy>);

impl Custom {
    pub fn new(s: impl CustomStrategy + 'static) -> Self {
        Self(std::sync::Arc::new(s))
    }
}

impl PartialEq for Custom {
    fn eq(&self, other: &Self) -> bool {
        std::sync::Arc::ptr_eq(&self.0, &other.0)
    }
}

/// What an adversary sends to one recipient.
#[derive(Clone, Debug, PartialEq)]
pub enum Forged {
    Estimate { stamp: u64, values: Vec<f64> },
    Undecodable,
}

/// What an omniscient adversary sees at round `k`, before anyone sends.
///
/// The channel's decisions of the round (and of any other round) are not carried here: the
/// adversary was given the channel model and the seed by [`Adversary::new`] and computes
/// them itself ([`Adversary::link`]), the same pure function the receivers' shims apply.
#[derive(Clone, Copy, Debug)]
pub struct View<'a> {
    pub round: u64,
    /// The true modal state `z[k]`.
    pub z: &'a [f64],
    /// `zhat_l[k]` of every node, `n` values per node.
    pub estimates: &'a [f64],
    pub regular: &'a [bool],
    pub plans: &'a [NodePlan],
}

/// A compromised node.
#[derive(Clone, Debug)]
pub struct Adversary {
    id: usize,
    strategy: Strategy,
    shadow: NodeState,
    recipients: Vec<usize>,
    rngs: Vec<KeyedHash>,
    fake: Option<(DVector<f64>, System)>,
    history: VecDeque<Vec<f64>>,
    channel: ChannelModel,
    seed: u64,
    /// The links whose decisions this adversary has asked for, `(from, to)`.
    links: BTreeMap<(usize, usize), LinkChannel>,
}

/// The decisions of the link `from -> to`, built on first use.
fn link_of(
    links: &mut BTreeMap<(usize, usize), LinkChannel>,
    channel: ChannelModel,
    seed: u64,
    from: usize,
    to: usize,
) -> &mut LinkChannel {
    links
        .entry((from, to))
        .or_insert_with(|| LinkChannel::new(channel, seed, from, to))
}

impl Adversary {
    /// `recipients` are the node's out-neighbours; `system` is the real plant; `channel` and
    /// `seed` are the scenario's, so the adversary knows every link's decisions.
    pub fn new(
        plan: NodePlan,
        strategy: Strategy,
        recipients: Vec<usize>,
        system: &System,
        seed: u64,
        channel: ChannelModel,
    ) -> Result<Self, String> {
        let id = plan.id;
        let fake = match &strategy {
            Strategy::ConflictingSource { x0 } => {
                if x0.len() != system.dim() {
                    return Err(format!(
                        "conflicting-source `x0` of node {id} has {} entries, expected {}",
                        x0.len(),
                        system.dim()
                    ));
                }
                if x0.iter().any(|v| !v.is_finite()) {
                    return Err(format!(
                        "conflicting-source `x0` of node {id} has a non-finite entry"
                    ));
                }
                Some((DVector::from_vec(x0.clone()), system.clone()))
            }
            _ => None,
        };
        let rngs = recipients
            .iter()
            .map(|&r| KeyedHash::new(seed, Purpose::Adversary, link_stream(id, r)))
            .collect();
        Ok(Self {
            id,
            strategy,
            shadow: NodeState::new(plan),
            recipients,
            rngs,
            fake,
            history: VecDeque::new(),
            channel,
            seed,
            links: BTreeMap::new(),
        })
    }

    /// The channel's decisions on the link `from -> to` (any link of the network), exactly
    /// as the receiver's shim applies them.
    pub fn link(&mut self, from: usize, to: usize) -> &mut LinkChannel {
        link_of(&mut self.links, self.channel, self.seed, from, to)
    }

    pub fn id(&self) -> usize {
        self.id
    }
    pub fn strategy(&self) -> &Strategy {
        &self.strategy
    }
    pub fn recipients(&self) -> &[usize] {
        &self.recipients
    }
    /// The shadow's honest-looking estimate.
    pub fn shadow_estimate(&self) -> &[f64] {
        self.shadow.estimate()
    }

    /// The measurement the shadow observer should get this round: the real one, or the
    /// fake plant's for the conflicting-source attack.
    pub fn measurement(&self, real: &[f64]) -> Vec<f64> {
        match &self.fake {
            Some((x, sys)) => (sys.c(self.id) * x).iter().copied().collect(),
            None => real.to_vec(),
        }
    }

    /// The messages of round `view.round`: `(recipient, message)` for every recipient that
    /// gets one, ascending.
    pub fn act(&mut self, view: &View<'_>, out: &mut Vec<(usize, Forged)>) {
        out.clear();
        let k = view.round;
        let z = view.z;
        let n = z.len();
        let scale = |j: usize| z[j].abs().max(1.0);
        if let Strategy::FreshStale { age } = self.strategy {
            self.history.push_back(z.to_vec());
            while self.history.len() as u64 > age.saturating_add(1) {
                self.history.pop_front();
            }
        }
        for (pos, &to) in self.recipients.iter().enumerate() {
            let honest = || self.shadow.estimate().to_vec();
            let shifted = |delta: &dyn Fn(usize) -> f64| {
                (0..n)
                    .map(|j| z[j] + delta(j) * scale(j))
                    .collect::<Vec<f64>>()
            };
            let msg = match &self.strategy {
                Strategy::Custom(c) => {
                    let honest = self.shadow.estimate();
                    c.0.message(&CustomContext {
                        view,
                        me: self.id,
                        to,
                        position: pos,
                        honest,
                        channel: &self.channel,
                        seed: self.seed,
                    })
                }
                Strategy::Honest | Strategy::ConflictingSource { .. } => Some(Forged::Estimate {
                    stamp: k,
                    values: honest(),
                }),
                Strategy::Silent => None,
                Strategy::Crash { at } => (k < *at).then(|| Forged::Estimate {
                    stamp: k,
                    values: honest(),
                }),
                Strategy::Constant { value } => Some(Forged::Estimate {
                    stamp: k,
                    values: vec![*value; n],
                }),
                Strategy::Bias { offset } => Some(Forged::Estimate {
                    stamp: k,
                    values: shifted(&|_| *offset),
                }),
                Strategy::Random { scale: s } => {
                    let rng = &mut self.rngs[pos];
                    let draws: Vec<f64> = (0..n)
                        .map(|j| symmetric(rng.at(k * n as u64 + j as u64)))
                        .collect();
                    Some(Forged::Estimate {
                        stamp: k,
                        values: shifted(&|j| s * draws[j]),
                    })
                }
                Strategy::Ramp { slope } => Some(Forged::Estimate {
                    stamp: k,
                    values: shifted(&|_| slope * k as f64),
                }),
                Strategy::TwoFaced { offset } => {
                    let sign = if pos % 2 == 0 { 1.0 } else { -1.0 };
                    Some(Forged::Estimate {
                        stamp: k,
                        values: shifted(&|_| sign * offset),
                    })
                }
                Strategy::Stealthy { side } => {
                    let mut values = honest();
                    if let Some(plan) = view.plans.get(to) {
                        for cm in &plan.consensus {
                            let honest_vals = cm
                                .neighbours
                                .iter()
                                .filter(|&&l| view.regular.get(l).copied().unwrap_or(false))
                                .filter_map(|&l| view.estimates.get(l * n + cm.mode).copied());
                            let pick = match side {
                                Side::High => honest_vals.fold(f64::NEG_INFINITY, f64::max),
                                Side::Low => honest_vals.fold(f64::INFINITY, f64::min),
                            };
                            if pick.is_finite() {
                                values[cm.mode] = pick;
                            }
                        }
                    }
                    Some(Forged::Estimate { stamp: k, values })
                }
                // The history holds z[max(k - age, 0)..=k]: its front is z[k - age], or z[0]
                // before round `age` (it is never empty: this round's state was just pushed).
                Strategy::FreshStale { .. } => Some(Forged::Estimate {
                    stamp: k,
                    values: self.history.front().cloned().unwrap_or_else(|| z.to_vec()),
                }),
                Strategy::FutureStamp { ahead } => Some(Forged::Estimate {
                    stamp: k.saturating_add((*ahead).max(1)),
                    values: shifted(&|_| 10.0),
                }),
                Strategy::AncientStamp { offset } => {
                    let plan = self.shadow.plan();
                    let lambdas = &plan.lambdas;
                    let mut values: Vec<f64> = (0..n)
                        .map(|j| {
                            let target = z[j] + offset * scale(j);
                            let p = crate::rules::rescale(lambdas[j], k - k / 2, 1.0);
                            let v = target / p;
                            if p != 0.0 && v.is_finite() {
                                v
                            } else {
                                f64::MAX
                            }
                        })
                        .collect();
                    // A complex pair: the 2-vector whose rescaling `B^(k - k/2)` lands on
                    // the target, `B^-(k - k/2) target`.
                    for pair in &plan.pairs {
                        let (at, Some(&re)) = (pair.at, lambdas.get(pair.at)) else {
                            continue;
                        };
                        if at + 1 >= n {
                            continue;
                        }
                        let target = [
                            z[at] + offset * scale(at),
                            z[at + 1] + offset * scale(at + 1),
                        ];
                        let p = crate::blockrules::pair_power(
                            nalgebra::Complex::new(re, pair.im),
                            k - k / 2,
                        );
                        let v = crate::blockrules::rotate(p.inv(), target);
                        let ok = p.norm_sqr() != 0.0 && v.iter().all(|x| x.is_finite());
                        values[at] = if ok { v[0] } else { f64::MAX };
                        values[at + 1] = if ok { v[1] } else { f64::MAX };
                    }
                    Some(Forged::Estimate {
                        stamp: k / 2,
                        values,
                    })
                }
                Strategy::Opportunist { offset, quorum } => {
                    let mut values = honest();
                    if let Some(plan) = view.plans.get(to) {
                        for cm in &plan.consensus {
                            if cm.mode >= n {
                                continue;
                            }
                            let (links, channel, seed) = (&mut self.links, self.channel, self.seed);
                            let up = cm
                                .neighbours
                                .iter()
                                .filter(|&&l| view.regular.get(l).copied().unwrap_or(false))
                                .filter(|&&l| {
                                    link_of(links, channel, seed, l, to).decide(k).on_time()
                                })
                                .count();
                            if up < *quorum {
                                values[cm.mode] = z[cm.mode] + offset * scale(cm.mode);
                            }
                        }
                    }
                    Some(Forged::Estimate { stamp: k, values })
                }
                Strategy::Freshest { offset } => {
                    let arrival = link_of(&mut self.links, self.channel, self.seed, self.id, to)
                        .first_arrival(k)
                        .unwrap_or(k);
                    let plan = self.shadow.plan();
                    let lambdas = &plan.lambdas;
                    // z[a] = lambda^(a - k) z[k] in modal coordinates (`B^(a - k)` for a
                    // complex pair's 2-vector).
                    let ahead: Option<Vec<f64>> = i32::try_from(arrival - k).ok().and_then(|tau| {
                        let mut zk: Vec<f64> = (0..n)
                            .map(|j| Some(lambdas.get(j)?.powi(tau) * z[j]))
                            .collect::<Option<_>>()?;
                        for pair in &plan.pairs {
                            let (at, re) = (pair.at, *lambdas.get(pair.at)?);
                            let p = crate::blockrules::pair_power(
                                nalgebra::Complex::new(re, pair.im),
                                u64::try_from(tau).ok()?,
                            );
                            let r = crate::blockrules::rotate(p, [z[at], *z.get(at + 1)?]);
                            zk[at] = r[0];
                            zk[at + 1] = r[1];
                        }
                        zk.into_iter()
                            .map(|zj| {
                                let v = zj + offset * zj.abs().max(1.0);
                                v.is_finite().then_some(v)
                            })
                            .collect()
                    });
                    Some(match ahead {
                        Some(values) => Forged::Estimate {
                            stamp: arrival,
                            values,
                        },
                        None => Forged::Estimate {
                            stamp: k,
                            values: shifted(&|_| *offset),
                        },
                    })
                }
                Strategy::Garbage { kind } => {
                    let kind = match kind {
                        GarbageKind::Mixed => {
                            [GarbageKind::Nan, GarbageKind::Inf, GarbageKind::Bytes]
                                [(k % 3) as usize]
                        }
                        other => *other,
                    };
                    Some(match kind {
                        GarbageKind::Nan => Forged::Estimate {
                            stamp: k,
                            values: vec![f64::NAN; n],
                        },
                        GarbageKind::Inf => Forged::Estimate {
                            stamp: k,
                            values: (0..n)
                                .map(|j| {
                                    if j % 2 == 0 {
                                        f64::INFINITY
                                    } else {
                                        f64::NEG_INFINITY
                                    }
                                })
                                .collect(),
                        },
                        _ => Forged::Undecodable,
                    })
                }
            };
            if let Some(m) = msg {
                out.push((to, m));
            }
        }
    }

    /// Advances the shadow (and the fake plant) by one round.
    pub fn step(&mut self, k: u64, y: &[f64], inbox: &[Incoming<'_>]) -> Result<(), StepError> {
        self.shadow.step(k, y, inbox)?;
        if let Some((x, sys)) = &mut self.fake {
            *x = sys.a() * &*x;
        }
        Ok(())
    }
}

#[cfg(test)]
mod display_tests {
    use super::Strategy;

    #[test]
    fn huge_and_tiny_parameters_are_printed_in_scientific_notation() {
        let s = |st: Strategy| st.to_string();
        assert_eq!(s(Strategy::Constant { value: 1e200 }), "constant 1e200");
        assert_eq!(s(Strategy::Bias { offset: -2.5e-9 }), "bias -2.5e-9");
        assert_eq!(s(Strategy::TwoFaced { offset: 5.0 }), "two-faced ±5");
        assert_eq!(s(Strategy::Bias { offset: 0.0 }), "bias 0");
        assert_eq!(
            s(Strategy::ConflictingSource {
                x0: vec![-5.0, 1e300]
            }),
            "conflicting source, x0 = [-5, 1e300]"
        );
    }
}
