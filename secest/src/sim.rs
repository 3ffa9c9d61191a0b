//! Scenarios, the design phase that every driver shares, and the in-process simulator.
//!
//! Rounds (spec "Rounds"): at round `k` the plant hands `y_i[k]` to every node; every node
//! sends `zhat_i[k]` stamped `k` to its out-neighbours (a compromised node sends what its
//! strategy says); the channel decides per link what arrives at `k`; every node updates to
//! `zhat_i[k+1]`; the reported error of round `k` is that of `xhat_i[k] = V^-1 zhat_i[k]`.
//! Deliveries reach a node ordered by (sender, send round).

use crate::adversary::{Adversary, Forged, Strategy, View};
use crate::channel::{ChannelModel, LinkCounts};
use crate::design::{f_local_violations, FLocalViolation, Medag};
use crate::graph::Graph;
use crate::model::{Analysis, System};
use crate::node::{
    ConsensusMode, Incoming, NodePlan, NodeState, NodeStats, PairBlock, Payload, SenderRow,
    StepError,
};
use crate::observer::{Observer, ObserverError};
use crate::rules::Rule;
use crate::shim::ReceiverShim;
use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// A complete experiment, validated by the `scenario` crate.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub name: String,
    pub system: System,
    pub graph: Graph,
    /// The adversary bound `f` the algorithm is designed for.
    pub f: usize,
    pub rule: Rule,
    /// The robustness multiplier: MEDAGs are built for the threshold `m f + 1`.
    pub m: usize,
    pub channel: ChannelModel,
    /// Compromised nodes and their strategies, ascending by node, unique.
    pub adversaries: Vec<(usize, Strategy)>,
    pub rounds: u64,
    pub seed: u64,
    /// Run even when the adversary set is not f-local (to see the failure).
    pub allow_non_f_local: bool,
    /// A run has converged when every regular node's final relative error is below this.
    pub tolerance: f64,
    /// The weights of the local observers' design.
    pub observer: ObserverWeights,
    /// The weights of SW-LFSE's trimmed average (the paper's Remark on weights).
    pub weights: TrimWeights,
}

/// How SW-LFSE weighs the values it keeps after trimming (the paper's Remark: "a degree of
/// freedom in choosing the weights"). docs/model.md, "Weights other than uniform".
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TrimWeights {
    /// The paper's average: every kept value counts the same.
    #[default]
    Uniform,
    /// Inverse-variance weights from the design phase: each neighbour's steady-state MSE for
    /// the mode as `msetheory` predicts it (its observer's exact Lyapunov value for a source,
    /// the hull bound for a consensus node), computed as if every node were regular (a
    /// receiver cannot know who is not), grown by the value's age (`|lambda|^(2 tau)` plus the
    /// process noise of those rounds). Nothing an adversary sends changes a weight. Needs a
    /// noisy plant and SW-LFSE; complex pairs keep uniform weights.
    InverseVariance,
}

/// The weights `Q`, `R` the local observers' steady-state gains are designed for
/// ([`crate::observer`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum ObserverWeights {
    /// `Q = I`, `R = I` for a noise-free plant; for a noisy one, its own covariances (with a
    /// floor: [`OBSERVER_Q_FLOOR`]).
    #[default]
    Auto,
    /// `Q = q I` on the node's detected modes (modal coordinates) and `R = r I`, both
    /// positive, whatever the noise.
    Scalar { q: f64, r: f64 },
}

impl Scenario {
    /// `m f + 1`.
    pub fn threshold(&self) -> usize {
        self.m.saturating_mul(self.f).saturating_add(1)
    }
    pub fn is_adversary(&self, node: usize) -> bool {
        self.adversaries.iter().any(|(a, _)| *a == node)
    }
    pub fn adversary_ids(&self) -> Vec<usize> {
        self.adversaries.iter().map(|(a, _)| *a).collect()
    }
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum DesignError {
    #[error("the system has sensors for {sensors} nodes but the graph has {graph} nodes")]
    NodeCount { sensors: usize, graph: usize },
    #[error("adversary node {node} does not exist (the graph has nodes 0..{n})")]
    AdversaryOutOfRange { node: usize, n: usize },
    #[error("node {node} is listed as an adversary twice")]
    DuplicateAdversary { node: usize },
    #[error("the adversary set is not {f}-local: {}; set `allow_non_f_local = true` in `[options]` (or `--set options.allow_non_f_local=true`) to run it anyway", describe_violations(.violations))]
    NotFLocal {
        f: usize,
        violations: Vec<FLocalViolation>,
    },
    #[error(transparent)]
    Observer(#[from] ObserverError),
    #[error("{0}")]
    Adversary(String),
    #[error("every one of the {nodes} nodes is an adversary: no regular node is left to estimate the state (a verdict over none would be vacuous); leave at least one node regular")]
    NoRegularNode { nodes: usize },
    #[error("rounds: with spectral radius {rho} the state grows like {rho}^k and leaves the f64 range after about {limit} rounds; use at most that many rounds or a slower plant")]
    Overflow { rho: f64, limit: u64 },
    #[error("rounds must be at least 1")]
    NoRounds,
    #[error("m must be at least 1")]
    BadM,
    /// A parameter out of its range (what the scenario files' parser refuses, for a
    /// scenario built in code).
    #[error("{0}")]
    Parameter(String),
    #[error("{0}")]
    Weights(String),
}

fn describe_violations(v: &[FLocalViolation]) -> String {
    let shown: Vec<String> = v
        .iter()
        .take(5)
        .map(|x| {
            format!(
                "node {} hears {} compromised nodes {:?}",
                x.node,
                x.compromised_neighbours.len(),
                x.compromised_neighbours
            )
        })
        .collect();
    let more = if v.len() > 5 {
        format!(" and {} more", v.len() - 5)
    } else {
        String::new()
    };
    format!("{}{more}", shown.join(", "))
}

/// The output of the design phase: identical in every process that reads the scenario.
#[derive(Clone, Debug)]
pub struct Design {
    pub analysis: Analysis,
    pub threshold: usize,
    /// One MEDAG per mode of `Omega_U`, in the order of `analysis.omega_u`.
    pub medags: Vec<Medag>,
    pub plans: Vec<NodePlan>,
    pub regular: Vec<bool>,
    /// Empty when the adversary set is f-local.
    pub f_local_violations: Vec<FLocalViolation>,
}

impl Design {
    pub fn new(sc: &Scenario) -> Result<Self, DesignError> {
        let nodes = sc.graph.len();
        if sc.system.nodes() != nodes {
            return Err(DesignError::NodeCount {
                sensors: sc.system.nodes(),
                graph: nodes,
            });
        }
        if sc.rounds == 0 {
            return Err(DesignError::NoRounds);
        }
        if sc.m == 0 {
            return Err(DesignError::BadM);
        }
        // What the scenario files' parser checks, for a scenario built in code: a library
        // user's p = 1.5 or NaN tolerance must be an error, not a run with a verdict.
        sc.channel.validate().map_err(DesignError::Parameter)?;
        let window = sc.channel.history_rounds();
        if window > MAX_WINDOW {
            return Err(DesignError::Parameter(format!(
                "the channel's T must be at most {MAX_WINDOW} (drivers keep T rounds of history), got {window}"
            )));
        }
        if !(sc.tolerance > 0.0 && sc.tolerance < 1.0) {
            return Err(DesignError::Parameter(format!(
                "the tolerance must be above 0 and below 1 (it is relative: at 1 or more, an estimate of 0 counts as converged), got {}",
                sc.tolerance
            )));
        }
        if sc.f > nodes {
            return Err(DesignError::Parameter(format!(
                "f is {}, but the graph has only {nodes} nodes",
                sc.f
            )));
        }
        if sc.m > MAX_M {
            return Err(DesignError::Parameter(format!(
                "m must be at most {MAX_M}, got {}",
                sc.m
            )));
        }
        if let ObserverWeights::Scalar { q, r } = sc.observer {
            if !(q.is_finite() && q > 0.0 && r.is_finite() && r > 0.0) {
                return Err(DesignError::Parameter(format!(
                    "the observer weights must be finite numbers > 0, got q = {q}, r = {r}"
                )));
            }
        }
        if let Some((a, s)) = sc.adversaries.iter().find(|(_, s)| !s.parameters_finite()) {
            return Err(DesignError::Parameter(format!(
                "adversary node {a} ({}): its parameters must be finite numbers (the garbage strategy sends NaN or inf)",
                s.name()
            )));
        }
        let rho = sc.system.spectral_radius();
        if rho > 1.0 {
            // |x[k]| <= ||V^-1|| ||V|| rho^k |x0|: the eigenvector basis can amplify.
            let m = sc.system.modal();
            let x0 = sc.system.x0().amax().max(1.0) * m.v.norm() * m.v_inv.norm();
            let limit = ((300.0 - x0.log10()) / rho.log10()).floor().max(0.0) as u64;
            if sc.rounds > limit {
                return Err(DesignError::Overflow { rho, limit });
            }
        }
        let mut regular = vec![true; nodes];
        for (a, _) in &sc.adversaries {
            if *a >= nodes {
                return Err(DesignError::AdversaryOutOfRange { node: *a, n: nodes });
            }
            if !regular[*a] {
                return Err(DesignError::DuplicateAdversary { node: *a });
            }
            regular[*a] = false;
        }
        for (a, strategy) in &sc.adversaries {
            if let Strategy::ConflictingSource { x0 } = strategy {
                if x0.len() != sc.system.dim() || x0.iter().any(|v| !v.is_finite()) {
                    return Err(DesignError::Adversary(format!(
                        "the conflicting-source `x0` of node {a} must have {} finite entries, got {x0:?}",
                        sc.system.dim()
                    )));
                }
            }
        }
        if !regular.iter().any(|&r| r) {
            return Err(DesignError::NoRegularNode { nodes });
        }
        let violations = f_local_violations(&sc.graph, &sc.adversary_ids(), sc.f);
        if !violations.is_empty() && !sc.allow_non_f_local {
            return Err(DesignError::NotFLocal {
                f: sc.f,
                violations,
            });
        }
        let analysis = sc.system.analyse();
        let threshold = sc.threshold();
        let medags: Vec<Medag> = analysis
            .omega_u
            .iter()
            .map(|&j| Medag::build(&sc.graph, j, &analysis.sources[j], threshold))
            .collect();
        let lambdas = sc.system.lambdas().to_vec();
        let modal = sc.system.modal();
        let pairs: Vec<PairBlock> = modal
            .blocks
            .iter()
            .filter_map(|b| match *b {
                crate::realform::Block::Pair { at, im, .. } => Some(PairBlock { at, im }),
                crate::realform::Block::Real { .. } => None,
            })
            .collect();
        let mut plans = Vec::with_capacity(nodes);
        for i in 0..nodes {
            let modes = analysis.detected(i);
            let cbar_full = sc.system.cbar(i);
            let cbar = cbar_full.select_columns(modes.iter());
            let lo: Vec<f64> = modes.iter().map(|&j| lambdas[j]).collect();
            // `M_O`: `diag(lambda)` for real modes (the same bits as `design_weighted`'s),
            // the 2x2 blocks of the node's detected pairs.
            let dynamics = modal.dynamics(&modes);
            let observer = match (sc.observer, sc.system.noise()) {
                (ObserverWeights::Scalar { q, r }, _) => {
                    let (d, rows) = (modes.len(), cbar.nrows());
                    Observer::design_dynamics(
                        i,
                        modes,
                        lo,
                        dynamics,
                        cbar,
                        &(DMatrix::identity(d, d) * q),
                        &(DMatrix::identity(rows, rows) * r),
                    )?
                }
                (ObserverWeights::Auto, None) => {
                    let (d, rows) = (modes.len(), cbar.nrows());
                    Observer::design_dynamics(
                        i,
                        modes,
                        lo,
                        dynamics,
                        cbar,
                        &DMatrix::identity(d, d),
                        &DMatrix::identity(rows, rows),
                    )?
                }
                (ObserverWeights::Auto, Some(noise)) => {
                    // The steady-state Kalman gain for the node's own modes: the modal
                    // process noise V Q V^T on them, with a small floor (a mode the noise
                    // does not drive would otherwise get a gain tending to 0: an observer
                    // that never forgets its initial error), and the node's R_i.
                    let qz = noise.modal_process(&sc.system.modal().v);
                    let mut q = qz.select_rows(modes.iter()).select_columns(modes.iter());
                    let r = noise.measurement[i].sigma.clone();
                    let floor =
                        OBSERVER_Q_FLOOR * r.diagonal().iter().fold(1.0_f64, |m, d| m.max(*d));
                    for d in 0..q.nrows() {
                        q[(d, d)] += floor;
                    }
                    Observer::design_dynamics(i, modes, lo, dynamics, cbar, &q, &r)?
                }
            };
            let consensus = analysis
                .undetected(i)
                .into_iter()
                .map(|j| {
                    let medag = medags
                        .iter()
                        .find(|m| m.mode == j)
                        .expect("every undetected mode is in Omega_U");
                    match medag.level[i] {
                        Some(q) => ConsensusMode {
                            mode: j,
                            neighbours: medag.neighbours[i].clone(),
                            level: Some(q),
                        },
                        None => ConsensusMode {
                            mode: j,
                            neighbours: sc.graph.in_neighbours(i).to_vec(),
                            level: None,
                        },
                    }
                })
                .collect();
            plans.push(NodePlan {
                id: i,
                lambdas: lambdas.clone(),
                pairs: pairs.clone(),
                observer,
                consensus,
                rule: sc.rule,
                f: sc.f,
                weights: None,
            });
        }
        let mut design = Self {
            analysis,
            threshold,
            medags,
            plans,
            regular,
            f_local_violations: violations,
        };
        if sc.weights == TrimWeights::InverseVariance {
            design.set_inverse_variance_weights(sc)?;
        }
        Ok(design)
    }

    /// [`TrimWeights::InverseVariance`]: every consensus entry of a real mode gets its
    /// neighbours' predicted steady-state MSEs (of the scenario with every node regular, so
    /// that nothing depends on who is compromised) and the mode's process-noise variance.
    fn set_inverse_variance_weights(&mut self, sc: &Scenario) -> Result<(), DesignError> {
        if sc.rule != Rule::SwLfse {
            return Err(DesignError::Weights(format!(
                "inverse-variance weights are defined for sw-lfse, not {}",
                sc.rule
            )));
        }
        let Some(noise) = sc.system.noise() else {
            return Err(DesignError::Weights(
                "inverse-variance weights need a noisy plant ([noise]): without noise there is no variance to weigh by".into(),
            ));
        };
        let mut honest = sc.clone();
        honest.adversaries.clear();
        honest.weights = TrimWeights::Uniform;
        let theory_design = Design::new(&honest)?;
        let theory = crate::msetheory::steady_mse_theory(&honest, &theory_design)
            .ok_or_else(|| DesignError::Weights("no noise model".into()))?;
        let qz = noise.modal_process(&sc.system.modal().v);
        let modal = sc.system.modal();
        for plan in &mut self.plans {
            let entries = plan
                .consensus
                .iter()
                .map(|c| {
                    let variances = c
                        .neighbours
                        .iter()
                        .map(|&l| {
                            theory
                                .get(l)
                                .and_then(|row| row.get(c.mode))
                                .and_then(|t| t.value())
                                .filter(|v| v.is_finite() && *v >= 0.0)
                                .unwrap_or(f64::MAX)
                        })
                        .collect();
                    crate::node::EntryWeights {
                        variances,
                        process: qz[(c.mode, c.mode)],
                        modulus: modal.modulus(c.mode),
                    }
                })
                .collect();
            plan.weights = Some(entries);
        }
        Ok(())
    }

    /// Strongly `threshold`-robust w.r.t. every `S_j`, `j` in `Omega_U`.
    pub fn is_robust(&self) -> bool {
        self.medags.iter().all(Medag::is_robust)
    }

    /// The MEDAG of `mode`, if it is in `Omega_U`.
    pub fn medag(&self, mode: usize) -> Option<&Medag> {
        self.medags.iter().find(|m| m.mode == mode)
    }
}

/// What a sink sees of round `k`, before the round's update.
#[derive(Clone, Copy, Debug)]
pub struct RoundView<'a> {
    pub round: u64,
    /// `x[k]`.
    pub x: &'a [f64],
    /// `z[k] = V x[k]`.
    pub z: &'a [f64],
    /// `zhat_i[k]` of every node (a compromised node's shadow), `n` values per node.
    pub estimates: &'a [f64],
    pub regular: &'a [bool],
}

/// Receives every round of a run.
pub trait Sink {
    fn round(&mut self, view: &RoundView<'_>);
}

impl Sink for () {
    fn round(&mut self, _: &RoundView<'_>) {}
}

impl<A: Sink, B: Sink> Sink for (A, B) {
    fn round(&mut self, view: &RoundView<'_>) {
        self.0.round(view);
        self.1.round(view);
    }
}

impl<S: Sink + ?Sized> Sink for &mut S {
    fn round(&mut self, view: &RoundView<'_>) {
        (**self).round(view);
    }
}

/// What a run did besides the per-round trace.
#[derive(Clone, Debug)]
pub struct Outcome {
    pub rounds: u64,
    /// Per link `(from, to)`, in graph edge order.
    pub links: Vec<((usize, usize), LinkCounts)>,
    pub node_stats: Vec<NodeStats>,
}

impl Outcome {
    pub fn channel_totals(&self) -> LinkCounts {
        let mut t = LinkCounts::default();
        for (_, c) in &self.links {
            t.add(c);
        }
        t
    }
}

#[derive(Debug, Error)]
pub enum SimError {
    #[error(transparent)]
    Step(#[from] StepError),
    #[error("{0}")]
    Adversary(String),
    #[error("every one of the {nodes} nodes is an adversary: no regular node is left to estimate the state (a verdict over none would be vacuous); leave at least one node regular")]
    NoRegularNode { nodes: usize },
    #[error("could not start the simulator's threads: {0}")]
    Threads(String),
    #[error("the simulator numbers nodes and adversaries in 32 bits: {0}")]
    TooLarge(String),
}

// Regular nodes are the common case; boxing them would add an indirection per step.
#[allow(clippy::large_enum_variant)]
enum Member {
    Regular(NodeState),
    Compromised(Box<Adversary>),
    /// A regular node whose rounds the network-wide engine computes ([`crate::batch`]): its
    /// number there.
    Batch(usize),
}

/// The plant: `x[k+1] = A x[k]`, `y_i[k] = C_i x[k]`. The in-process simulator and the
/// `plant` process both use it, so they compute the same bits.
#[derive(Clone, Debug)]
pub struct Plant {
    system: System,
    x: DVector<f64>,
    /// The seed of the noise draws, and the current round.
    seed: u64,
    k: u64,
}

impl Plant {
    /// At `x[0] = x0`; a noisy plant draws its noise with seed 0 ([`Plant::seeded`]).
    pub fn new(system: &System) -> Self {
        Self::seeded(system, 0)
    }
    /// At `x[0] = x0`, drawing its noise (if it has any) with the scenario's `seed`: `w[k]`
    /// and `v_i[k]` are pure functions of `(seed, component, k)` ([`crate::noise`]).
    pub fn seeded(system: &System, seed: u64) -> Self {
        Self {
            system: system.clone(),
            x: system.x0().clone(),
            seed,
            k: 0,
        }
    }
    /// `x[k]`.
    pub fn state(&self) -> &[f64] {
        self.x.as_slice()
    }
    /// `z[k] = V x[k]` into `out`.
    pub fn modal_state(&self, out: &mut Vec<f64>) {
        to_modal(&self.system, self.x.as_slice(), out);
    }
    /// `y_i[k] = C_i x[k] (+ v_i[k])` into `out`.
    pub fn measure(&self, node: usize, out: &mut Vec<f64>) {
        measure(
            &self.system,
            self.seed,
            self.k,
            node,
            self.x.as_slice(),
            out,
        );
    }
    /// `x[k+1] = A x[k] (+ w[k])`.
    pub fn advance(&mut self) {
        self.x = self.system.a() * &self.x;
        if let Some(noise) = self.system.noise() {
            if !noise.process.is_zero() {
                self.x += noise.process_at(self.seed, self.k);
            }
        }
        self.k += 1;
    }
}

/// `y_i[k] = C_i x (+ v_i[k], drawn with `seed`)` into `out`: the one way the plant, and the
/// centralized filter beside a noisy run ([`crate::trace::ErrorTrace::with_steady_mse`]),
/// measure.
pub fn measure(system: &System, seed: u64, k: u64, node: usize, x: &[f64], out: &mut Vec<f64>) {
    let c = system.c(node);
    out.clear();
    for r in 0..c.nrows() {
        let mut s = 0.0;
        for col in 0..x.len() {
            s += c[(r, col)] * x[col];
        }
        out.push(s);
    }
    if let Some(noise) = system.noise() {
        if !noise.measurement[node].is_zero() {
            let v = noise.measurement_at(seed, node, k);
            for (o, v) in out.iter_mut().zip(v.iter()) {
                *o += v;
            }
        }
    }
}

/// `z = V x` into `out`, the one way every driver computes it.
pub fn to_modal(system: &System, x: &[f64], out: &mut Vec<f64>) {
    let v = &system.modal().v;
    let n = x.len();
    out.clear();
    for r in 0..n {
        let mut s = 0.0;
        for c in 0..n {
            s += v[(r, c)] * x[c];
        }
        out.push(s);
    }
}

/// The floor added to the diagonal of a noisy plant's observer design `Q`, relative to the
/// largest measurement variance (at least 1).
pub const OBSERVER_Q_FLOOR: f64 = 1e-6;

/// The largest channel `T` (the drivers keep that many rounds of history).
pub const MAX_WINDOW: u64 = 10_000;
/// The largest `m`.
pub const MAX_M: usize = 10_000;

/// Runs the scenario in-process, round by round, on the calling thread.
pub fn simulate(sc: &Scenario, design: &Design, sink: &mut impl Sink) -> Result<Outcome, SimError> {
    run(sc, design, sink, None, Engine::Batch).map(|(o, _)| o)
}

/// What every node's step of round `k` reads: the round's and the window's estimates, the
/// adversaries' messages, the plant. Nothing in it changes while the nodes step.
pub(crate) struct RoundInput<'a> {
    pub(crate) k: u64,
    pub(crate) slot: usize,
    pub(crate) window: u64,
    pub(crate) n: usize,
    /// The window's estimates, `window` slots of `nodes * n` values.
    pub(crate) hist: &'a [f64],
    /// `nodes * n`.
    pub(crate) stride: usize,
    pub(crate) adv_msgs: &'a [Vec<Vec<(usize, Forged)>>],
    pub(crate) plant: &'a Plant,
}

impl<'a> RoundInput<'a> {
    /// What adversary `adversary` sent node `to` in the round the window holds at `slot`
    /// (its messages are sorted by recipient); `None`: nothing.
    #[inline(always)]
    pub(crate) fn forged(&self, slot: usize, adversary: u32, to: usize) -> Option<&'a Forged> {
        let msgs = self.adv_msgs.get(slot)?.get(adversary as usize)?;
        let p = msgs.binary_search_by_key(&to, |(r, _)| *r).ok()?;
        msgs.get(p).map(|(_, f)| f)
    }

    /// Where the window of estimates holds round `s`'s: `s % window` (a message is at most
    /// `window - 1` rounds old, so mostly without the division).
    #[inline(always)]
    pub(crate) fn slot_of(&self, s: u64) -> usize {
        let age = self.k.wrapping_sub(s);
        if age == 0 {
            self.slot
        } else if age <= self.slot as u64 {
            self.slot - age as usize
        } else if age < self.window {
            self.slot + (self.window - age) as usize
        } else {
            (s % self.window) as usize
        }
    }
}

/// One in-link as the simulator hands it to the receiver's shim (the shim's message type):
/// the sender, its adversary number (`REGULAR`: a regular node) and its row in the
/// receiver's sender table, looked up once before the first round.
#[derive(Clone, Copy, Debug)]
pub(crate) struct InLink {
    pub(crate) from: u32,
    pub(crate) adversary: u32,
    pub(crate) row: SenderRow,
}

pub(crate) const REGULAR: u32 = u32::MAX;

/// The payload of the message that `link`'s sender sent to `to` in the round `s`, stamped `s`
/// when regular; `None` when an adversary sent nothing to `to`.
#[inline(always)]
pub(crate) fn payload<'a>(
    input: &RoundInput<'a>,
    link: &InLink,
    to: usize,
    s: u64,
) -> Option<Payload<'a>> {
    let slot = input.slot_of(s);
    if link.adversary == REGULAR {
        let at = slot * input.stride + link.from as usize * input.n;
        return Some(Payload::Estimate {
            stamp: s,
            values: &input.hist[at..at + input.n],
        });
    }
    Some(match input.forged(slot, link.adversary, to)? {
        Forged::Estimate { stamp, values } => Payload::Estimate {
            stamp: *stamp,
            values,
        },
        Forged::Undecodable => Payload::Undecodable,
    })
}

/// A receiver: its channel shim and its in-links, in the shim's order.
struct Receiver {
    shim: ReceiverShim<InLink>,
    links: Vec<InLink>,
}

/// Round `k` for the nodes `first..first + members.len()`: the channel (each receiver's
/// shim), then the step. A node's step reads only the round's input and its own state, so
/// any split of the nodes over threads computes the same bits. A regular node takes each
/// message as the shim delivers it ([`Intake::receive_row`](crate::node::Intake), the pieces of
/// [`NodeState::step`]); an adversary's shadow gets the collected inbox.
fn step_nodes(
    input: &RoundInput<'_>,
    first: usize,
    members: &mut [Member],
    receivers: &mut [Receiver],
) -> Result<(), SimError> {
    let mut inbox: Vec<Incoming<'_>> = Vec::new();
    let mut y: Vec<f64> = Vec::new();
    for (off, (m, rx)) in members.iter_mut().zip(receivers.iter_mut()).enumerate() {
        step_node(input, first + off, m, rx, &mut inbox, &mut y)?;
    }
    Ok(())
}

/// The rounds of the nodes `outside` the network-wide engine (ascending), on this thread;
/// `y` is scratch.
fn step_outside(
    input: &RoundInput<'_>,
    outside: &[usize],
    members: &mut [Member],
    receivers: &mut [Receiver],
    y: &mut Vec<f64>,
) -> Result<(), SimError> {
    let mut inbox: Vec<Incoming<'_>> = Vec::new();
    for &i in outside {
        if let (Some(m), Some(rx)) = (members.get_mut(i), receivers.get_mut(i)) {
            step_node(input, i, m, rx, &mut inbox, y)?;
        }
    }
    Ok(())
}

/// Node `to`'s round outside the network-wide engine (whose nodes it leaves alone): the
/// channel, and its step. `inbox` and `y` are scratch.
fn step_node<'a>(
    input: &RoundInput<'a>,
    to: usize,
    m: &mut Member,
    rx: &mut Receiver,
    inbox: &mut Vec<Incoming<'a>>,
    y: &mut Vec<f64>,
) -> Result<(), SimError> {
    let k = input.k;
    if let Member::Batch(_) = m {
        return Ok(());
    }
    let links = &rx.links;
    // What each in-neighbour sent: an adversary may send nothing to `to`.
    let sent = |idx: usize| {
        let link = links[idx];
        let sends =
            link.adversary == REGULAR || input.forged(input.slot, link.adversary, to).is_some();
        sends.then_some(link)
    };
    input.plant.measure(to, y);
    match m {
        Member::Regular(node) => {
            node.check_measurement(y)?;
            let mut intake = node.intake(k);
            // The channel; deliveries come ordered by (sender, send round).
            rx.shim.round_each(
                k,
                sent,
                #[inline(always)]
                |_, s, link| {
                    if let Some(p) = payload(input, &link, to, s) {
                        intake.receive_row(link.row, p);
                    }
                },
            );
            let counts = intake.close();
            node.finish(k, y, &counts)?;
        }
        Member::Compromised(adv) => {
            inbox.clear();
            rx.shim.round_each(k, sent, |from, s, link| {
                if let Some(payload) = payload(input, &link, to, s) {
                    inbox.push(Incoming { from, payload });
                }
            });
            let fake = adv.measurement(y);
            adv.step(k, &fake, inbox)?;
        }
        Member::Batch(_) => {}
    }
    Ok(())
}

/// [`simulate`] with a round's node steps spread over `threads` threads (0: as many as the
/// machine has cores). The outcome and everything the sink sees are the same bits for any
/// number of threads: each node's step depends only on the previous rounds, never on the
/// order in which the nodes of a round run. The rounds are driven from one of the pool's
/// threads (so that handing a round's steps to the pool and back is a work-stealing join,
/// not a wake-up of the caller: from outside the pool that hand-off cost as much as the
/// second thread saved, BENCHMARKS.md); the sink and the adversaries' decisions run there,
/// always on that one thread, in round order, which is why the sink must be `Send`.
pub fn simulate_threads(
    sc: &Scenario,
    design: &Design,
    sink: &mut (impl Sink + Send),
    threads: usize,
) -> Result<Outcome, SimError> {
    simulate_engine(sc, design, sink, threads, Engine::Batch).map(|(o, _)| o)
}

/// Which implementation computes the regular nodes' rounds in [`simulate_engine`].
#[doc(hidden)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Engine {
    /// The network-wide engine ([`crate::batch`]) for every node it takes (see there),
    /// [`NodeState`] for the others: what [`simulate`] runs.
    Batch,
    /// [`NodeState`] for every node: the reference the engine is tested against.
    NodeState,
}

/// [`simulate_threads`] with the engine chosen, and how many nodes the network-wide engine
/// took: for the tests that hold the two implementations to the same bits.
#[doc(hidden)]
pub fn simulate_engine(
    sc: &Scenario,
    design: &Design,
    sink: &mut (impl Sink + Send),
    threads: usize,
    engine: Engine,
) -> Result<(Outcome, usize), SimError> {
    // More threads than nodes would only wait (a round is handed out in whole nodes).
    let threads = match threads {
        0 => 0,
        t => t.min(sc.graph.len().max(1)),
    };
    if threads == 1 {
        return run(sc, design, sink, None, engine);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| SimError::Threads(e.to_string()))?;
    if pool.current_num_threads() <= 1 {
        return run(sc, design, sink, None, engine);
    }
    pool.install(|| run(sc, design, sink, Some(&pool), engine))
}

/// The fewest nodes outside the network-wide engine worth handing to the thread pool.
const PARALLEL_OTHERS: usize = 64;

fn run(
    sc: &Scenario,
    design: &Design,
    sink: &mut impl Sink,
    parallel: Option<&rayon::ThreadPool>,
    engine: Engine,
) -> Result<(Outcome, usize), SimError> {
    let nodes = sc.graph.len();
    let n = sc.system.dim();
    let window = sc.channel.max_delay() as usize + 1;

    let mut members: Vec<Member> = Vec::with_capacity(nodes);
    let mut adv_index = vec![usize::MAX; nodes];
    let mut adv_count = 0;
    // The network-wide engine's nodes: regular ones whose plan it knows (`batch::eligible`),
    // in runs whose rounds fit its 32-bit stamps.
    let lambdas = sc.system.lambdas();
    let take = |i: usize| {
        engine == Engine::Batch
            && sc.rounds < u64::from(u32::MAX - 1)
            && design.regular.get(i) == Some(&true)
            && !sc.is_adversary(i)
            && crate::batch::eligible(&design.plans[i], sc.system.c(i).nrows(), lambdas)
    };
    let mut batched: Vec<bool> = (0..nodes).map(take).collect();
    let mut batch = if batched.iter().any(|&b| b) {
        // Adversaries are numbered in node order, as below.
        let mut numbers = vec![Some(REGULAR); nodes];
        let mut count = 0usize;
        for (i, number) in numbers.iter_mut().enumerate() {
            if sc.is_adversary(i) {
                *number = u32::try_from(count).ok().filter(|&a| a != REGULAR);
                count += 1;
            }
        }
        let adversary_of = |from: usize| numbers.get(from).copied().flatten();
        let mut list = Vec::new();
        for i in (0..nodes).filter(|&i| batched[i]) {
            let in_neighbours = sc.graph.in_neighbours(i);
            let Some(adversaries) = in_neighbours
                .iter()
                .map(|&from| adversary_of(from))
                .collect::<Option<Vec<u32>>>()
            else {
                list.clear();
                break;
            };
            list.push(crate::batch::Member {
                plan: &design.plans[i],
                in_neighbours,
                adversaries,
            });
        }
        (!list.is_empty())
            .then(|| crate::batch::Batch::new(&list, lambdas, sc.channel, sc.seed, sc.rule, sc.f))
            .flatten()
    } else {
        None
    };
    if batch.is_none() {
        // Numbers beyond the engine's 32-bit indices: every node as before.
        batched.iter_mut().for_each(|b| *b = false);
    }
    let mut batch_count = 0;
    for i in 0..nodes {
        if batched[i] {
            members.push(Member::Batch(batch_count));
            batch_count += 1;
            continue;
        }
        let plan = design.plans[i].clone();
        match sc.adversaries.iter().find(|(a, _)| *a == i) {
            Some((_, strategy)) => {
                let adv = Adversary::new(
                    plan,
                    strategy.clone(),
                    sc.graph.out_neighbours(i).to_vec(),
                    &sc.system,
                    sc.seed,
                    sc.channel,
                )
                .map_err(SimError::Adversary)?;
                adv_index[i] = adv_count;
                adv_count += 1;
                members.push(Member::Compromised(Box::new(adv)));
            }
            None => members.push(Member::Regular(NodeState::new(plan))),
        }
    }

    let mut receivers: Vec<Receiver> = Vec::with_capacity(nodes);
    for (i, member) in members.iter().enumerate() {
        let senders = sc.graph.in_neighbours(i);
        let mut links = Vec::with_capacity(senders.len());
        for &from in senders {
            let adversary = match adv_index[from] {
                usize::MAX => REGULAR,
                ai => u32::try_from(ai)
                    .ok()
                    .filter(|&a| a != REGULAR)
                    .ok_or_else(|| SimError::TooLarge(format!("adversary number {ai}")))?,
            };
            let row = match member {
                Member::Regular(node) => node.sender_row(from),
                Member::Compromised(_) | Member::Batch(_) => SenderRow::NONE,
            };
            let from =
                u32::try_from(from).map_err(|_| SimError::TooLarge(format!("node {from}")))?;
            links.push(InLink {
                from,
                adversary,
                row,
            });
        }
        receivers.push(match member {
            // The engine has its own channel state.
            Member::Batch(_) => Receiver {
                shim: ReceiverShim::new(sc.channel, sc.seed, i, &[]),
                links: Vec::new(),
            },
            _ => Receiver {
                shim: ReceiverShim::new(sc.channel, sc.seed, i, senders),
                links,
            },
        });
    }
    // The nodes outside the engine, in node order.
    let outside: Vec<usize> = (0..nodes)
        .filter(|&i| !matches!(members[i], Member::Batch(_)))
        .collect();
    let others = outside.len();
    let mut y: Vec<f64> = Vec::new();
    let stride = nodes * n;
    let mut hist = vec![0.0; window * stride];
    let mut adv_msgs: Vec<Vec<Vec<(usize, Forged)>>> = vec![vec![Vec::new(); adv_count]; window];
    // Nodes per parallel task: a few tasks per thread, so that the costlier nodes (sources,
    // adversaries) balance out.
    let chunk = parallel.map_or(nodes.max(1), |p| {
        nodes.div_ceil(4 * p.current_num_threads()).max(1)
    });

    let mut plant = Plant::seeded(&sc.system, sc.seed);
    let mut z: Vec<f64> = Vec::new();
    let mut scratch: Vec<(usize, Forged)> = Vec::new();

    for k in 0..sc.rounds {
        let slot = (k % window as u64) as usize;
        plant.modal_state(&mut z);
        for &i in &outside {
            let e = match &members[i] {
                Member::Regular(s) => s.estimate(),
                Member::Compromised(a) => a.shadow_estimate(),
                Member::Batch(_) => continue,
            };
            let at = slot * stride + i * n;
            hist[at..at + n].copy_from_slice(e);
        }
        if let Some(batch) = &batch {
            batch.write_estimates(&mut hist[slot * stride..(slot + 1) * stride]);
        }
        sink.round(&RoundView {
            round: k,
            x: plant.state(),
            z: &z,
            estimates: &hist[slot * stride..(slot + 1) * stride],
            regular: &design.regular,
        });

        // Adversaries decide, seeing everything.
        {
            let view = View {
                round: k,
                z: &z,
                estimates: &hist[slot * stride..(slot + 1) * stride],
                regular: &design.regular,
                plans: &design.plans,
            };
            for m in members.iter_mut() {
                if let Member::Compromised(a) = m {
                    let ai = adv_index[a.id()];
                    a.act(&view, &mut scratch);
                    std::mem::swap(&mut adv_msgs[slot][ai], &mut scratch);
                }
            }
        }

        // The channel and the updates, receiver by receiver.
        let input = RoundInput {
            k,
            slot,
            window: window as u64,
            n,
            hist: &hist,
            stride,
            adv_msgs: &adv_msgs,
            plant: &plant,
        };
        match parallel {
            // One thread, or few nodes outside the engine (adversaries, plans of other
            // shapes): on this thread, not a hand-off to the pool's (the same bits: a node
            // reads only the round's input and its own state).
            None => step_outside(&input, &outside, &mut members, &mut receivers, &mut y)?,
            Some(_) if others < PARALLEL_OTHERS => {
                step_outside(&input, &outside, &mut members, &mut receivers, &mut y)?
            }
            Some(pool) => {
                use rayon::prelude::*;
                let results: Vec<Result<(), SimError>> = pool.install(|| {
                    members
                        .par_chunks_mut(chunk)
                        .zip(receivers.par_chunks_mut(chunk))
                        .enumerate()
                        .map(|(c, (m, s))| step_nodes(&input, c * chunk, m, s))
                        .collect()
                });
                // The first failing node in node order, as one thread would report it.
                results.into_iter().collect::<Result<(), SimError>>()?;
            }
        }
        // The engine's nodes cannot fail (their measurement's length is checked when they
        // are taken), so which part runs first does not change the error reported.
        if let Some(batch) = batch.as_mut() {
            batch.step(&input, parallel);
        }
        plant.advance();
    }

    let node_stats = members
        .iter()
        .map(|m| match m {
            Member::Regular(s) => *s.stats(),
            Member::Compromised(_) => NodeStats::default(),
            Member::Batch(b) => batch
                .as_ref()
                .map_or_else(NodeStats::default, |x| x.stats(*b)),
        })
        .collect();
    let mut links = Vec::new();
    for (to, (rx, m)) in receivers.iter().zip(&members).enumerate() {
        let counts = match (m, &batch) {
            (Member::Batch(b), Some(batch)) => batch.counts(*b),
            _ => rx.shim.counts(),
        };
        links.extend(counts.into_iter().map(|(from, c)| ((from, to), c)));
    }
    Ok((
        Outcome {
            rounds: sc.rounds,
            links,
            node_stats,
        },
        batch_count,
    ))
}
