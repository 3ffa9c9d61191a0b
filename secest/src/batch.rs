//! The simulator's network-wide engine for regular nodes: the same round as
//! [`NodeState::step`](crate::node::NodeState::step) behind a [`ReceiverShim`], computed for
//! all the nodes it takes at once, from structure-of-arrays state.
//!
//! Why a second implementation of a node's round: the per-node state of
//! [`NodeState`](crate::node::NodeState) (its own memory slots, sender table and shim, about
//! 3.5 KB touched a round at in-degree 20) is what every driver shares, and a simulated round
//! of 10,000 nodes does not fit in cache that way. Here every node's MEDAG memory is in a few
//! network-wide arrays (32-bit stamps apart from the values), the per-mode powers
//! `lambda^tau` are one table per mode rather than one per node, and on the perfect channel
//! a regular sender's value is read straight from the round's estimates (it is the sender's
//! estimate of this round, stamped this round, in every case), so no memory is kept for it.
//! The aggregation calls the same functions ([`rules::trimmed_mean`](crate::rules), `median`,
//! `mean`) on the values in the same order, so every result is the same bits;
//! `secest/tests/reference_driver.rs` checks that against a driver built from
//! `ReceiverShim::round` and `NodeState::step` on every channel, rule and adversary family,
//! and against the simulator with this engine switched off.
//!
//! Which nodes it takes ([`eligible`]): regular nodes whose plan it knows the shape of (real
//! modes: `M_O` diagonal; the observer's and the consensus modes together cover every mode
//! once; a measurement of the length the observer expects). Adversaries, and every node whose
//! plan is of another shape (complex pairs, inverse-variance weights), go through `NodeState` as before. The channel is
//! the same [`ReceiverShim`] for every lossy model; on the perfect channel a regular sender's
//! message always arrives on time, so only the adversaries' links are looked at.

use crate::channel::{ChannelModel, Fate, LinkChannel, LinkCounts, Schedule};
use crate::decide::{decide, Coins, Decided, Simd};
use crate::intake::{self, update, Seen};
use crate::node::{ConsensusMode, NodePlan, NodeStats, Payload};
use crate::observer::Observer;
use crate::rules::{mean, median, trimmed_mean, Rule};
use crate::shim::ReceiverShim;
use crate::sim::{payload, InLink, RoundInput, REGULAR};
use nalgebra::DMatrix;
use std::hint::select_unpredictable;

// `lambda^tau` tabulated for `tau < POW_TABLE`, as `NodeState` does (the same `powi` calls).
use crate::node::POW_TABLE;

/// A slot's source on the perfect channel: the value is in the memory (an adversary's link).
const MEMORY: u32 = u32::MAX;

/// A link's position for a consensus mode its sender is no neighbour for.
const NONE: u32 = u32::MAX;

/// The most values aggregated on the stack; more go through a vector.
const STACK_VALUES: usize = 32;

/// Whether the engine computes `plan`'s rounds exactly as `NodeState` does: the plan has the
/// shape it knows (every field is named below, so that a new field does not compile until
/// someone decides whether the engine handles it), `M_O` is `diag(lambdas)`, the observer's
/// modes and the consensus modes together are every mode once, and the measurement has the
/// observer's `rows`.
pub(crate) fn eligible(plan: &NodePlan, rows: usize, lambdas: &[f64]) -> bool {
    let NodePlan {
        id: _,
        lambdas: plan_lambdas,
        pairs,
        observer,
        consensus,
        rule: _,
        f: _,
        weights,
    } = plan;
    let Observer {
        modes: obs_modes,
        lambdas: obs_lambdas,
        cbar,
        gain,
        spectral_radius: _,
        dynamics,
    } = observer;
    let n = lambdas.len();
    // Complex pairs (2x2 blocks) and weights other than uniform are NodeState's.
    if !pairs.is_empty() || weights.is_some() {
        return false;
    }
    if plan_lambdas.as_slice() != lambdas
        || obs_modes.len() != obs_lambdas.len()
        || cbar.nrows() != rows
        || cbar.ncols() != obs_modes.len()
        || gain.shape() != (obs_modes.len(), rows)
        || !diagonal(dynamics, obs_lambdas)
    {
        return false;
    }
    let mut covered = vec![false; n];
    let modes = obs_modes
        .iter()
        .copied()
        .chain(consensus.iter().map(|c| c.mode));
    for j in modes {
        match covered.get_mut(j) {
            Some(c) if !*c => *c = true,
            _ => return false,
        }
    }
    if covered.iter().any(|c| !c) {
        return false;
    }
    for c in consensus {
        let ConsensusMode {
            mode: _,
            neighbours,
            level: _,
        } = c;
        if neighbours.windows(2).any(|w| w[0] >= w[1]) {
            return false;
        }
    }
    true
}

/// `m` is `diag(d)`, bit for bit.
fn diagonal(m: &DMatrix<f64>, d: &[f64]) -> bool {
    m.shape() == (d.len(), d.len())
        && (0..d.len()).all(|r| {
            (0..d.len()).all(|c| {
                let v = m[(r, c)];
                if r == c {
                    v.to_bits() == d[r].to_bits()
                } else {
                    v == 0.0
                }
            })
        })
}

/// A consensus mode of one node: the global mode and its memory slots `lo..hi`.
#[derive(Clone, Copy, Debug)]
struct Mode {
    mode: u32,
    lo: u32,
    hi: u32,
    /// The perfect channel, every neighbour regular: the values are the senders' estimates
    /// of this round, fresh, rescaled by `lambda^0` (whatever the rule).
    direct: bool,
    /// The rule trims and the mode has `2f < slots <= STACK_VALUES`: its trimmed mean may
    /// wait in the lanes (on the fast path every slot goes there: for the memoryless erasure
    /// rule the unfilled ones as `+inf`, which the lane does not keep).
    lanes: bool,
}

/// A node with sensors: its observer's `Cbar_iO` and `L_i`.
#[derive(Clone, Debug)]
struct Sensor {
    cbar: DMatrix<f64>,
    gain: DMatrix<f64>,
}

/// One node the engine takes.
#[derive(Clone, Copy, Debug)]
struct Node {
    id: u32,
    /// Its consensus modes, `modes[m0..m1]`.
    m0: u32,
    m1: u32,
    /// Its observer's modes and eigenvalues, `obs_*[o0..o1]`.
    o0: u32,
    o1: u32,
    /// `sensors[sensor]`, or `NONE` for a node that measures nothing.
    sensor: u32,
    /// The perfect channel: its adversaries' links, `adv_links[a0..a1]`.
    a0: u32,
    a1: u32,
    /// The perfect channel: its regular in-links (each delivers every round).
    regular_links: u32,
    /// Its first in-link and where that link's `positions` start (each link has one per
    /// consensus mode of the node).
    l0: u32,
    p0: u32,
    /// The lossy channels: its regular in-links, `reg_keys[r0..r1]`, when it takes the fast
    /// path (`fast`: the channels `crate::decide` takes; the memory pass, `crate::intake`,
    /// fills their slots).
    r0: u32,
    r1: u32,
    fast: bool,
    /// Its step is all in its part's [`Plan`] (and the observer of a node without a
    /// sensor): no sensor, every consensus mode planned ([`planned`]; on the perfect channel
    /// every sender regular, on a lossy one the fast path, whose memory pass has run for it
    /// when its part has regular links).
    quiet: bool,
}

/// One in-link, in the shim's order.
#[derive(Clone, Copy, Debug)]
struct Link {
    from: u32,
    /// The adversary number, or `REGULAR`.
    adversary: u32,
}

/// What does not change during a run.
struct Config {
    n: usize,
    f: usize,
    rule: Rule,
    /// The rule is a trimmed mean (`SwLfse`, `Lfse`, `ErasureLfse`).
    trims: bool,
    perfect: bool,
    kind: Kind,
    /// The erasure probability (erasure-delay: `e`), or the random schedule's up
    /// probability.
    coin: f64,
    /// The random schedule's `T`.
    t: u64,
    /// `T + 1`: the rounds a message can be late by, plus one.
    window: u64,
    /// `lambda_j` and `lambda_j^tau` for `tau < POW_TABLE`, per mode.
    lambdas: Vec<f64>,
    powers: Vec<[f64; POW_TABLE]>,
    nodes: Vec<Node>,
    modes: Vec<Mode>,
    /// The perfect channel, per memory slot: where the round's estimates hold its value
    /// (`from n + mode`), or `MEMORY`.
    src: Vec<u32>,
    /// Per node, `link_start[b]..link_start[b + 1]`: its in-links.
    links: Vec<Link>,
    link_start: Vec<u32>,
    /// Per in-link, per consensus mode of the receiver: the memory slot, or `NONE`.
    positions: Vec<u32>,
    /// Per node, `slot_start[b]..slot_start[b + 1]`: its memory slots.
    slot_start: Vec<u32>,
    /// The links of adversaries (indices into `links`), per node `adv_links[a0..a1]`.
    adv_links: Vec<u32>,
    obs_modes: Vec<u32>,
    obs_lambdas: Vec<f64>,
    /// Per node, `n` values: the `lambda` its step applies to `zhat_ij` without a
    /// measurement (its observer's for the modes it observes, the mode's for the others).
    open_lambdas: Vec<f64>,
    sensors: Vec<Sensor>,
    /// The lossy channels: per regular in-link of the nodes with `Node::fast`, the key of
    /// its per-round stream, `reg_keys[i]`, and (the random schedule) of its stream of
    /// guaranteed slots, `block_keys[i]` ([`crate::decide`] reads the two).
    reg_keys: Vec<u64>,
    block_keys: Vec<u64>,
    /// The vector instructions the decisions, the memory pass and the delay channel's
    /// arrivals run with.
    simd: Simd,
    /// Per in-link: its index in `reg_keys`, or `NONE`.
    link_reg: Vec<u32>,
    /// Per memory slot: the index in `reg_keys` of the fast-path link that delivers into it, or
    /// `NONE` (an adversary's slot, a slot of a node off the fast path), and where
    /// its mode's powers start in `pow_flat` ([`crate::intake`] reads the two beside
    /// `src`).
    slot_link: Vec<u32>,
    slot_pow: Vec<u32>,
    /// `powers`, one table after the other.
    pow_flat: Vec<f64>,
}

impl Config {
    /// Round `k`'s decisions on the fast path's links ([`crate::decide`]); `None` for the
    /// channels that draw none, and for numbers past the 32 bits it takes (which
    /// [`Batch::new`] refuses).
    fn coins(&self, k: u64) -> Option<Coins> {
        match self.kind {
            Kind::Erasure | Kind::ErasureMasked => Some(Coins::erasure(self.coin)),
            Kind::RandomSchedule => {
                Coins::random_schedule(self.coin, crate::channel::words::block(self.t), k)
            }
            Kind::Delay => Coins::delay(self.window - 1),
            Kind::ErasureDelay => Coins::erasure_delay(self.coin, self.window - 1),
            Kind::Perfect | Kind::NowOrNever => None,
        }
    }
}

/// How a lossy channel treats a regular sender's link (which sends every round).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Perfect,
    /// The periodic schedule: this round's message arrives now or never.
    NowOrNever,
    /// The erasure channel (`Config::coin` = p): now or never, a branch on the coin (for a
    /// lopsided one, p = 0.1, the predictor gets it right).
    Erasure,
    /// The same for a coin near even (`0.2 <= p <= 0.8`), where a branch would often be
    /// mispredicted: a mask picks instead. The same bits either way.
    ErasureMasked,
    /// The random schedule (`Config::coin` = the up probability, `Config::t`): now or never,
    /// a mask picks.
    RandomSchedule,
    /// Every message arrives `0..=T` rounds late.
    Delay,
    /// This round's message now, or (erased) a replay of one `1..=T` rounds old.
    ErasureDelay,
}

/// The network-wide state of the engine's nodes.
pub(crate) struct Batch {
    cfg: Config,
    /// `zhat_i[k]` of every node, `n` values each, and the next round's.
    zhat: Vec<f64>,
    next: Vec<f64>,
    stats: Vec<NodeStats>,
    /// Per memory slot: the latest value's stamp plus one (0: nothing yet) and the value.
    stamp1: Vec<u32>,
    value: Vec<f64>,
    /// The lossy channels: per node, a shim for its adversaries' links (the message is the
    /// link's index among them).
    shims: Vec<ReceiverShim<u32>>,
    /// The perfect channel: per link, the rounds its sender (an adversary) sent nothing.
    silent: Vec<u64>,
    /// The lossy channels, per link: its decisions (the periodic schedule's regular links
    /// and the delay channel's counts at the end read them) and, off the fast path, the
    /// messages that arrived on time.
    chans: Vec<LinkChannel>,
    on_time: Vec<u32>,
    /// Per link of the fast path (`Config::reg_keys`), in its order: the messages that
    /// arrived on time, the late ones (replays) received, and (the delay channel) the
    /// rows of messages due (per part of a round, `window` rows of an entry per link of
    /// the part, [`intake::delay_arrivals`]).
    reg_on_time: Vec<u32>,
    reg_late: Vec<u32>,
    reg_due: Vec<u32>,
    /// The random schedule: per link of the fast path, its guaranteed slot in the block
    /// `slot_block` (taken again at the first round of another block).
    reg_slot: Vec<u32>,
    slot_block: Option<u64>,
    rounds: u64,
    /// The number of parts a round is split into (a thread's task each), fixed at the first
    /// round: a part's arrays (the delay channel's rows of messages due, in `reg_due`) are
    /// laid out for its links.
    parts: Option<usize>,
    /// Per part of a round.
    scratch: Vec<Scratch>,
}

/// What a part of a round (a thread's task) keeps from round to round, so that a round
/// allocates nothing: the nodes waiting to be sorted side by side, the fast path's
/// decisions, and the memory pass's ages and values as seen.
struct Scratch {
    lanes: Lanes,
    decided: Vec<u32>,
    ages: Vec<usize>,
    seen: Vec<f64>,
    /// The part's trimmed means whose values are the same slots every round ([`Plan`]),
    /// laid out at its first round.
    plan: Option<Plan>,
}

/// One node for [`Batch::new`]: its plan, in-neighbours (ascending) and their adversary
/// numbers (`REGULAR` for a regular one).
pub(crate) struct Member<'a> {
    pub plan: &'a NodePlan,
    pub in_neighbours: &'a [usize],
    pub adversaries: Vec<u32>,
}

/// The mutable state of a run of consecutive nodes, `b0..b0 + next.len() / n`.
struct Chunk<'a> {
    b0: usize,
    next: &'a mut [f64],
    stats: &'a mut [NodeStats],
    slot0: usize,
    stamp1: &'a mut [u32],
    value: &'a mut [f64],
    shims: &'a mut [ReceiverShim<u32>],
    link0: usize,
    silent: &'a mut [u64],
    chans: &'a mut [LinkChannel],
    on_time: &'a mut [u32],
    reg0: usize,
    reg_on_time: &'a mut [u32],
    reg_late: &'a mut [u32],
    reg_due: &'a mut [u32],
    reg_slot: &'a mut [u32],
    /// Whether `reg_slot` is to be taken again this round.
    refresh: bool,
    scratch: &'a mut Scratch,
}

impl Batch {
    /// The engine for `members` (ascending by node, each [`eligible`]). `None` when a number
    /// does not fit its 32-bit indices (the caller then runs every node as before).
    pub(crate) fn new(
        members: &[Member<'_>],
        lambdas: &[f64],
        channel: ChannelModel,
        seed: u64,
        rule: Rule,
        f: usize,
    ) -> Option<Self> {
        let n = lambdas.len();
        let perfect = channel == ChannelModel::Perfect;
        let kind = match channel {
            ChannelModel::Perfect => Kind::Perfect,
            ChannelModel::Erasure { p } if (0.2..=0.8).contains(&p) => Kind::ErasureMasked,
            ChannelModel::Erasure { .. } => Kind::Erasure,
            ChannelModel::Schedule(Schedule::Random { .. }) => Kind::RandomSchedule,
            ChannelModel::Schedule(Schedule::Periodic { .. }) => Kind::NowOrNever,
            ChannelModel::Delay { .. } => Kind::Delay,
            ChannelModel::ErasureDelay { .. } => Kind::ErasureDelay,
        };
        let window = channel.max_delay().checked_add(1)?;
        let (coin, t) = match channel {
            ChannelModel::Erasure { p } => (p, 0),
            ChannelModel::Schedule(Schedule::Random { t, up_probability }) => (up_probability, t),
            ChannelModel::ErasureDelay { e, .. } => (e, 0),
            _ => (0.0, 0),
        };
        if (matches!(
            kind,
            Kind::NowOrNever | Kind::Erasure | Kind::ErasureMasked | Kind::RandomSchedule
        ) && window != 1)
            || window > 1 << 16
        {
            return None;
        }
        let powers = lambdas
            .iter()
            .map(|&lambda| {
                let mut p = [1.0; POW_TABLE];
                for (tau, v) in p.iter_mut().enumerate().skip(1) {
                    *v = lambda.powi(tau as i32);
                }
                p
            })
            .collect();
        let u = |x: usize| u32::try_from(x).ok().filter(|&v| v != u32::MAX);
        let mut cfg = Config {
            n,
            f,
            rule,
            trims: matches!(rule, Rule::SwLfse | Rule::Lfse | Rule::ErasureLfse),
            perfect,
            kind,
            coin,
            t,
            window,
            lambdas: lambdas.to_vec(),
            powers,
            nodes: Vec::with_capacity(members.len()),
            modes: Vec::new(),
            src: Vec::new(),
            links: Vec::new(),
            link_start: vec![0],
            positions: Vec::new(),
            slot_start: vec![0],
            adv_links: Vec::new(),
            obs_modes: Vec::new(),
            obs_lambdas: Vec::new(),
            open_lambdas: Vec::new(),
            sensors: Vec::new(),
            reg_keys: Vec::new(),
            block_keys: Vec::new(),
            simd: Simd::detect(),
            link_reg: Vec::new(),
            slot_link: Vec::new(),
            slot_pow: Vec::new(),
            pow_flat: Vec::new(),
        };
        if !matches!(kind, Kind::Perfect | Kind::NowOrNever) && cfg.coins(0).is_none() {
            return None;
        }
        let mut shims = Vec::new();
        let mut chans = Vec::new();
        // The fast path's slots and the index of the link (in `reg_keys`) that fills each.
        let mut reg_slots: Vec<(u32, u32)> = Vec::new();
        for m in members {
            let plan = m.plan;
            if plan.rule != rule || plan.f != f || m.adversaries.len() != m.in_neighbours.len() {
                return None;
            }
            let obs = &plan.observer;
            let o0 = u(cfg.obs_modes.len())?;
            for (&j, &l) in obs.modes.iter().zip(&obs.lambdas) {
                cfg.obs_modes.push(u(j)?);
                cfg.obs_lambdas.push(l);
            }
            let sensor = if obs.cbar.nrows() == 0 {
                NONE
            } else {
                cfg.sensors.push(Sensor {
                    cbar: obs.cbar.clone(),
                    gain: obs.gain.clone(),
                });
                u(cfg.sensors.len() - 1)?
            };
            let m0 = u(cfg.modes.len())?;
            for c in &plan.consensus {
                let lo = u(cfg.src.len())?;
                for &from in &c.neighbours {
                    let p = m.in_neighbours.binary_search(&from).ok();
                    let regular = p.is_some_and(|p| m.adversaries[p] == REGULAR);
                    cfg.src.push(if regular {
                        u(from.checked_mul(n)?.checked_add(c.mode)?)?
                    } else {
                        MEMORY
                    });
                    cfg.slot_pow.push(u(c.mode.checked_mul(POW_TABLE)?)?);
                }
                let regular = cfg.src[lo as usize..].iter().all(|&s| s != MEMORY);
                let hi = u(cfg.src.len())?;
                let len = (hi - lo) as usize;
                cfg.modes.push(Mode {
                    mode: u(c.mode)?,
                    lo,
                    hi,
                    direct: perfect && regular,
                    lanes: cfg.trims && len > 2 * f && len <= STACK_VALUES,
                });
            }
            let m1 = u(cfg.modes.len())?;
            // The lossy channels' fast path: the channels `crate::decide` takes.
            let mc = plan.consensus.len();
            let fast = matches!(
                kind,
                Kind::Erasure
                    | Kind::ErasureMasked
                    | Kind::RandomSchedule
                    | Kind::Delay
                    | Kind::ErasureDelay
            );
            let r0 = u(cfg.reg_keys.len())?;
            let a0 = u(cfg.adv_links.len())?;
            let l0 = u(cfg.links.len())?;
            let p0 = u(cfg.positions.len())?;
            let mut regular_links = 0u32;
            for (&from, &adversary) in m.in_neighbours.iter().zip(&m.adversaries) {
                let li = u(cfg.links.len())?;
                cfg.links.push(Link {
                    from: u(from)?,
                    adversary,
                });
                for (ci, c) in plan.consensus.iter().enumerate() {
                    let at = match c.neighbours.binary_search(&from) {
                        Ok(p) => cfg.modes[m0 as usize + ci].lo.checked_add(u(p)?)?,
                        Err(_) => NONE,
                    };
                    cfg.positions.push(at);
                }
                if adversary == REGULAR {
                    regular_links += 1;
                } else {
                    cfg.adv_links.push(li);
                }
                if !perfect {
                    let chan = LinkChannel::new(channel, seed, from, plan.id);
                    if fast && adversary == REGULAR {
                        let r = u(cfg.reg_keys.len())?;
                        let p = &cfg.positions[cfg.positions.len() - mc..];
                        reg_slots.extend(p.iter().filter(|&&at| at != NONE).map(|&at| (at, r)));
                        let (rounds, blocks) = chan.streams().unwrap_or_default();
                        cfg.link_reg.push(r);
                        cfg.reg_keys.push(rounds.key());
                        cfg.block_keys.push(blocks.key());
                    } else {
                        cfg.link_reg.push(NONE);
                    }
                    chans.push(chan);
                }
            }
            let a1 = u(cfg.adv_links.len())?;
            cfg.link_start.push(u(cfg.links.len())?);
            cfg.slot_start.push(u(cfg.src.len())?);
            cfg.nodes.push(Node {
                id: u(plan.id)?,
                m0,
                m1,
                o0,
                o1: u(cfg.obs_modes.len())?,
                sensor,
                a0,
                a1,
                regular_links,
                l0,
                p0,
                r0,
                r1: u(cfg.reg_keys.len())?,
                fast,
                quiet: sensor == NONE
                    && cfg.modes[m0 as usize..m1 as usize]
                        .iter()
                        .all(|m| planned(m, !perfect && fast))
                    && if perfect { a0 == a1 } else { fast },
            });
            if !perfect {
                let adv_from: Vec<usize> = m
                    .in_neighbours
                    .iter()
                    .zip(&m.adversaries)
                    .filter(|(_, &a)| a != REGULAR)
                    .map(|(&from, _)| from)
                    .collect();
                shims.push(ReceiverShim::new(channel, seed, plan.id, &adv_from));
            }
        }
        let (nodes, slots, links) = (cfg.nodes.len(), cfg.src.len(), cfg.links.len());
        let regs = cfg.reg_keys.len();
        // Each slot of a regular sender's link is that link's alone (and its `src` is where
        // the round's estimates hold its value).
        cfg.slot_link = vec![NONE; slots];
        for (at, r) in reg_slots {
            let at = at as usize;
            if cfg.src.get(at).is_some_and(|&s| s != MEMORY) {
                cfg.slot_link[at] = r;
            }
        }
        cfg.pow_flat = cfg.powers.iter().flatten().copied().collect();
        cfg.open_lambdas = Vec::with_capacity(nodes * n);
        for node in &cfg.nodes {
            let at = cfg.open_lambdas.len();
            cfg.open_lambdas.extend_from_slice(&cfg.lambdas);
            let (o0, o1) = (node.o0 as usize, node.o1 as usize);
            for (&j, &l) in cfg.obs_modes[o0..o1].iter().zip(&cfg.obs_lambdas[o0..o1]) {
                cfg.open_lambdas[at + j as usize] = l;
            }
        }
        Some(Self {
            cfg,
            zhat: vec![0.0; nodes * n],
            next: vec![0.0; nodes * n],
            stats: vec![NodeStats::default(); nodes],
            stamp1: vec![0; slots],
            value: vec![0.0; slots],
            shims,
            silent: if perfect { vec![0; links] } else { Vec::new() },
            chans,
            on_time: if perfect { Vec::new() } else { vec![0; links] },
            reg_on_time: vec![0; regs],
            reg_late: vec![0; regs],
            reg_due: if kind == Kind::Delay {
                vec![0; regs * window as usize]
            } else {
                Vec::new()
            },
            reg_slot: if kind == Kind::RandomSchedule {
                vec![0; regs]
            } else {
                Vec::new()
            },
            slot_block: None,
            rounds: 0,
            parts: None,
            scratch: Vec::new(),
        })
    }

    /// Every node's `zhat_i[k]` into its row of `out` (`n` values per node of the network, in
    /// node order): a run of nodes with consecutive numbers is one copy (not a call of
    /// `memcpy` per node).
    pub(crate) fn write_estimates(&self, out: &mut [f64]) {
        let n = self.cfg.n;
        let nodes = &self.cfg.nodes;
        let mut b = 0;
        while b < nodes.len() {
            let id = nodes[b].id as usize;
            let mut e = b + 1;
            while e < nodes.len() && nodes[e].id as usize == id + (e - b) {
                e += 1;
            }
            if let (Some(dst), Some(src)) = (
                out.get_mut(id * n..(id + e - b) * n),
                self.zhat.get(b * n..e * n),
            ) {
                dst.copy_from_slice(src);
            }
            b = e;
        }
    }

    pub(crate) fn stats(&self, b: usize) -> NodeStats {
        let mut s = self.stats[b];
        if !self.cfg.perfect {
            // The regular senders' receptions, counted per link.
            let (l0, l1) = (self.cfg.link_start[b] as usize, self.cfg.link_start[b + 1]);
            for l in l0..l1 as usize {
                if self.cfg.links[l].adversary == REGULAR {
                    s.messages += self.regular_counts(l).delivered();
                }
            }
        }
        s
    }

    /// Per in-link counts of the `b`-th node, `(from, counts)`, as its shim would report them.
    pub(crate) fn counts(&self, b: usize) -> Vec<(usize, LinkCounts)> {
        let cfg = &self.cfg;
        let (l0, l1) = (cfg.link_start[b] as usize, cfg.link_start[b + 1] as usize);
        let mut adversaries = self.shims.get(b).map(|s| s.counts().into_iter());
        (l0..l1)
            .map(|l| {
                let from = cfg.links[l].from as usize;
                if cfg.perfect {
                    let sent = self.rounds.saturating_sub(self.silent[l]);
                    let c = LinkCounts {
                        sent,
                        on_time: sent,
                        ..LinkCounts::default()
                    };
                    return (from, c);
                }
                if cfg.links[l].adversary != REGULAR {
                    // The adversaries' shim holds them in the same order.
                    let c = adversaries.as_mut().and_then(|a| a.next());
                    return (from, c.map_or_else(LinkCounts::default, |(_, c)| c));
                }
                (from, self.regular_counts(l))
            })
            .collect()
    }

    /// A regular sender's link on a lossy channel: it sent every round.
    fn regular_counts(&self, l: usize) -> LinkCounts {
        let sent = self.rounds;
        let (on_time, late) = match self.cfg.link_reg.get(l) {
            Some(&r) if r != NONE => (self.reg_on_time[r as usize], self.reg_late[r as usize]),
            _ => (self.on_time[l], 0),
        };
        let on_time = u64::from(on_time);
        match self.cfg.kind {
            Kind::Perfect => LinkCounts {
                sent,
                on_time: sent,
                ..LinkCounts::default()
            },
            Kind::NowOrNever | Kind::Erasure | Kind::ErasureMasked | Kind::RandomSchedule => {
                LinkCounts {
                    sent,
                    on_time,
                    dropped: sent - on_time,
                    ..LinkCounts::default()
                }
            }
            Kind::ErasureDelay => LinkCounts {
                sent,
                on_time,
                delayed: u64::from(late),
                dropped: sent - on_time,
                in_flight: 0,
            },
            Kind::Delay => {
                // The messages of the last `T` rounds due after the last one.
                let mut chan = self.chans[l].clone();
                let last = self.rounds.saturating_sub(1);
                let first = self.rounds.saturating_sub(self.cfg.window - 1);
                let in_flight = (first..self.rounds)
                    .filter(|&s| match chan.decide(s).current {
                        Fate::Arrives(d) => s.saturating_add(d) > last,
                        Fate::Dropped => false,
                    })
                    .count() as u64;
                LinkCounts {
                    sent,
                    on_time,
                    delayed: sent - on_time - in_flight,
                    dropped: 0,
                    in_flight,
                }
            }
        }
    }

    /// Round `input.k` for every node of the engine, on `pool`'s threads when given (the same
    /// bits for any split: a node reads only the round's input and its own state). The
    /// round is split into parts (four per thread of the first round's pool, one without)
    /// once, at the first round: the delay channel's rows of messages due are laid out per
    /// part, so later rounds keep that split whatever pool they get.
    pub(crate) fn step(&mut self, input: &RoundInput<'_>, pool: Option<&rayon::ThreadPool>) {
        let nodes = self.cfg.nodes.len();
        let n = self.cfg.n;
        let parts = *self
            .parts
            .get_or_insert_with(|| pool.map_or(1, |p| 4 * p.current_num_threads()).min(nodes));
        let per = nodes.div_ceil(parts.max(1)).max(1);
        let cfg = &self.cfg;
        let zhat = &self.zhat;
        let mut chunks = Vec::with_capacity(parts);
        if self.scratch.len() < parts {
            self.scratch.resize_with(parts, || Scratch {
                lanes: Lanes::new(self.cfg.f, self.cfg.simd),
                decided: Vec::new(),
                ages: Vec::new(),
                seen: Vec::new(),
                plan: None,
            });
        }
        let mut scratch = self.scratch.iter_mut();
        {
            let (mut next, mut stats) = (&mut self.next[..], &mut self.stats[..]);
            let (mut stamp1, mut value) = (&mut self.stamp1[..], &mut self.value[..]);
            let mut shims = &mut self.shims[..];
            let mut silent = &mut self.silent[..];
            let mut chans = &mut self.chans[..];
            let mut on_time = &mut self.on_time[..];
            let (mut reg_on_time, mut reg_late) =
                (&mut self.reg_on_time[..], &mut self.reg_late[..]);
            let mut reg_due = &mut self.reg_due[..];
            let mut reg_slot = &mut self.reg_slot[..];
            // The random schedule's slots are a block's: taken again in its first round.
            let block = (cfg.kind == Kind::RandomSchedule)
                .then(|| input.k / crate::channel::words::block(cfg.t));
            let refresh = block.is_some() && block != self.slot_block;
            self.slot_block = block;
            let w = cfg.window as usize;
            let mut b0 = 0;
            while b0 < nodes {
                let b1 = (b0 + per).min(nodes);
                let count = b1 - b0;
                let slots = (cfg.slot_start[b1] - cfg.slot_start[b0]) as usize;
                let links = (cfg.link_start[b1] - cfg.link_start[b0]) as usize;
                // Arrays kept only for some channels are empty for the others: so are their
                // parts.
                let part = |len: usize, per: usize| if len == 0 { 0 } else { per };
                let reg0 = cfg.nodes[b0].r0 as usize;
                let regs = cfg.nodes[b1 - 1].r1 as usize - reg0;
                let lossy = part(chans.len(), links);
                let (sh_len, si_len) = (part(shims.len(), count), part(silent.len(), links));
                let rd_len = part(reg_due.len(), regs * w);
                let a = front(&mut next, count * n);
                let s = front(&mut stats, count);
                let st = front(&mut stamp1, slots);
                let v = front(&mut value, slots);
                let sh = front(&mut shims, sh_len);
                let si = front(&mut silent, si_len);
                let ch = front(&mut chans, lossy);
                let ot = front(&mut on_time, lossy);
                let ro = front(&mut reg_on_time, regs);
                let rl = front(&mut reg_late, regs);
                let rd = front(&mut reg_due, rd_len);
                let rs_len = part(reg_slot.len(), regs);
                let rs = front(&mut reg_slot, rs_len);
                chunks.push(Chunk {
                    b0,
                    next: a,
                    stats: s,
                    slot0: cfg.slot_start[b0] as usize,
                    stamp1: st,
                    value: v,
                    shims: sh,
                    link0: cfg.link_start[b0] as usize,
                    silent: si,
                    chans: ch,
                    on_time: ot,
                    reg0,
                    reg_on_time: ro,
                    reg_late: rl,
                    reg_due: rd,
                    reg_slot: rs,
                    refresh,
                    scratch: match scratch.next() {
                        Some(s) => s,
                        None => break,
                    },
                });
                b0 = b1;
            }
        }
        match pool {
            Some(pool) if chunks.len() > 1 => {
                use rayon::prelude::*;
                pool.install(|| {
                    chunks
                        .into_par_iter()
                        .for_each(|c| step_chunk(cfg, zhat, input, c));
                });
            }
            _ => {
                for c in chunks {
                    step_chunk(cfg, zhat, input, c);
                }
            }
        }
        std::mem::swap(&mut self.zhat, &mut self.next);
        self.rounds += 1;
    }
}

/// The first `len` elements of `rest`, which keeps the others (a part of a round's state
/// for one thread's task).
fn front<'a, T>(rest: &mut &'a mut [T], len: usize) -> &'a mut [T] {
    let (part, others) = std::mem::take(rest).split_at_mut(len);
    *rest = others;
    part
}

/// Whether the adversary behind in-link `li` sent node `to` a message this round.
#[inline(always)]
fn forged_for(cfg: &Config, input: &RoundInput<'_>, li: usize, to: usize) -> bool {
    input
        .forged(input.slot, cfg.links[li].adversary, to)
        .is_some()
}

/// The message of the adversary behind in-link `li` of `node` that the channel delivers this
/// round, sent in round `s`, into the node's memory ([`receive`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn receive_forged(
    cfg: &Config,
    input: &RoundInput<'_>,
    node: &Node,
    li: usize,
    s: u64,
    slot0: usize,
    counts: &mut NodeStats,
    stamp1: &mut [u32],
    value: &mut [f64],
) {
    let link = cfg.links[li];
    let inl = InLink {
        from: link.from,
        adversary: link.adversary,
        row: crate::node::SenderRow::NONE,
    };
    if let Some(msg) = payload(input, &inl, node.id as usize, s) {
        let modes = &cfg.modes[node.m0 as usize..node.m1 as usize];
        let mc = modes.len();
        let p = node.p0 as usize + (li - node.l0 as usize) * mc;
        let pos = &cfg.positions[p..p + mc];
        receive(
            cfg, modes, pos, slot0, input.k, msg, false, counts, stamp1, value,
        );
    }
}

/// One message delivered to a node: what `Intake::receive_row` does with it, into the
/// engine's memory. `pos` are the link's slots per consensus mode (network-wide numbers).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn receive(
    cfg: &Config,
    modes: &[Mode],
    pos: &[u32],
    slot0: usize,
    k: u64,
    payload: Payload<'_>,
    regular: bool,
    counts: &mut NodeStats,
    stamp1: &mut [u32],
    value: &mut [f64],
) {
    counts.messages += 1;
    let (stamp, values) = match payload {
        Payload::Undecodable => {
            counts.undecodable += 1;
            return;
        }
        Payload::Estimate { stamp, values } => (stamp, values),
    };
    if !regular {
        if values.len() != cfg.n {
            counts.malformed += 1;
            return;
        }
        if stamp > k {
            counts.future_stamps += 1;
            return;
        }
    }
    // `stamp <= k < u32::MAX - 1` (the engine runs only such runs).
    let s1 = (stamp as u32).wrapping_add(1);
    for (m, &at) in modes.iter().zip(pos) {
        let Some(&v) = values.get(m.mode as usize) else {
            continue;
        };
        if !v.is_finite() {
            if at != NONE {
                counts.non_finite_values += 1;
            }
            continue;
        }
        if at == NONE {
            continue;
        }
        let at = at as usize - slot0;
        if let (Some(s), Some(x)) = (stamp1.get_mut(at), value.get_mut(at)) {
            update(s, x, s1, v);
        }
    }
}

/// A lossy channel's round on `node`'s adversaries' links: through its shim, as `NodeState`
/// would get them, into the memory.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn adversaries(
    cfg: &Config,
    input: &RoundInput<'_>,
    node: &Node,
    shim: &mut ReceiverShim<u32>,
    slot0: usize,
    counts: &mut NodeStats,
    stamp1: &mut [u32],
    value: &mut [f64],
) {
    let adv = &cfg.adv_links[node.a0 as usize..node.a1 as usize];
    if adv.is_empty() {
        return;
    }
    let to = node.id as usize;
    let sent = |idx: usize| forged_for(cfg, input, adv[idx] as usize, to).then_some(idx as u32);
    shim.round_each(input.k, sent, |_, s, idx| {
        let li = adv[idx as usize] as usize;
        receive_forged(cfg, input, node, li, s, slot0, counts, stamp1, value);
    });
}

fn step_chunk(cfg: &Config, zhat: &[f64], input: &RoundInput<'_>, c: Chunk<'_>) {
    let Chunk {
        b0,
        next,
        stats,
        slot0,
        stamp1,
        value,
        shims,
        link0,
        silent,
        chans,
        on_time,
        reg0,
        reg_on_time,
        reg_late,
        reg_due,
        reg_slot,
        refresh,
        scratch: part,
    } = c;
    let n = cfg.n;
    let k = input.k;
    let est = &input.hist[input.slot * input.stride..(input.slot + 1) * input.stride];
    let mut y: Vec<f64> = Vec::new();
    let mut inn: Vec<f64> = Vec::new();
    let mut scratch: Vec<f64> = Vec::new();
    let count = stats.len();
    let mut stack = [0.0f64; STACK_VALUES];
    let round = Round::new(cfg, input);
    let Scratch {
        lanes,
        decided,
        ages,
        seen,
        plan,
    } = part;
    let pass = !reg_on_time.is_empty();
    if plan.as_ref().is_none_or(|p| p.b0 != b0 || p.count != count) {
        *plan = Some(Plan::new(cfg, b0, count, slot0, pass));
    }
    // The fast path's decisions of this round, for all the chunk's links at once (their
    // on-time and late counts too). (Every entry is written before it is read.)
    let links = reg_on_time.len();
    decided.resize(links, 0);
    if let Some(coins) = cfg.coins(k) {
        let range = reg0..reg0 + links;
        let (keys, blocks) = (&cfg.reg_keys[range.clone()], &cfg.block_keys[range]);
        let d = Decided {
            out: &mut decided[..],
            on_time: reg_on_time,
            late: reg_late,
            slots: reg_slot,
            refresh,
        };
        decide(cfg.simd, coins, k, keys, blocks, d);
    }
    // The fast-path nodes take in their round before any node steps: the delay channel
    // turns its latenesses into what arrives, the adversaries' messages go into the memory
    // through the nodes' shims, and then one pass over all the chunk's slots moves what the
    // regular links deliver into the memory and writes every slot's value as the rule sees
    // it (`crate::intake`). A regular link's slots are no other link's and no adversary's,
    // so the order per slot is the one a node at a time gives.
    if cfg.kind == Kind::Delay && links > 0 {
        let w = cfg.window as usize;
        let arrive = intake::Arrivals {
            here: round.here,
            k1: round.k1,
            window: w,
        };
        intake::delay_arrivals(cfg.simd, arrive, &mut decided[..links], reg_due);
    }
    if pass {
        for off in 0..count {
            let node = cfg.nodes[b0 + off];
            if node.fast {
                let counts = &mut stats[off];
                adversaries(
                    cfg,
                    input,
                    &node,
                    &mut shims[off],
                    slot0,
                    counts,
                    stamp1,
                    value,
                );
            }
        }
        let slots = stamp1.len();
        ages.clear();
        if matches!(cfg.kind, Kind::Delay | Kind::ErasureDelay) {
            ages.extend((0..cfg.window as usize).map(|age| slot_of_age(input, age) * input.stride));
        } else {
            ages.push(input.slot * input.stride);
        }
        seen.resize(slots, 0.0);
        let r = intake::Round {
            decided,
            first: reg0 as u32,
            k1: round.k1,
            ages,
            ring: (ages.len() > 1).then_some((input.slot, input.stride)),
            hist: input.hist,
            powers: &cfg.pow_flat,
            lambdas: &cfg.lambdas,
            seen: match cfg.rule {
                Rule::SwLfse | Rule::Median | Rule::Mean => Seen::Rescaled,
                Rule::Lfse => Seen::Fresh,
                Rule::ErasureLfse => Seen::FreshOrNone,
            },
        };
        let at = slot0..slot0 + slots;
        let slots = intake::Slots {
            link: &cfg.slot_link[at.clone()],
            row: &cfg.src[at.clone()],
            pow: &cfg.slot_pow[at],
            stamp1: &mut *stamp1,
            value: &mut *value,
            seen: &mut seen[..],
        };
        intake::pass(cfg.simd, &r, slots);
    }
    // The observer of a node without a sensor, `lambda_j zhat_ij` for every mode it
    // observes, for every node and mode at once (a sensor's observer and the consensus
    // overwrite their modes below).
    let rows = b0 * n..(b0 + count) * n;
    let open = cfg.open_lambdas[rows.clone()].iter().zip(&zhat[rows]);
    for (x, (&l, &z)) in next[..count * n].iter_mut().zip(open) {
        *x = l * z;
    }
    for off in 0..count {
        let b = b0 + off;
        let node = cfg.nodes[b];
        if node.quiet && (cfg.perfect || pass) {
            // (Its regular links' messages, on the perfect channel, counted as below.)
            if cfg.perfect {
                stats[off].messages += u64::from(node.regular_links);
            }
            continue;
        }
        let to = node.id as usize;
        let modes = &cfg.modes[node.m0 as usize..node.m1 as usize];
        let mc = modes.len();
        // Counted in place (a copy added at the end of the node's step stalls on its
        // loads: they would read what the scalar increments have just stored).
        let counts = &mut stats[off];
        // The channel and the intake.
        if cfg.perfect {
            counts.messages += u64::from(node.regular_links);
            for &li in &cfg.adv_links[node.a0 as usize..node.a1 as usize] {
                let li = li as usize;
                if !forged_for(cfg, input, li, to) {
                    silent[li - link0] += 1;
                    continue;
                }
                receive_forged(cfg, input, &node, li, k, slot0, counts, stamp1, value);
            }
        } else if !node.fast {
            // (A fast node's regular links are in the memory already: the memory pass.)
            let l0 = cfg.link_start[b] as usize;
            let l1 = cfg.link_start[b + 1] as usize;
            // Regular senders: only the periodic schedule's come here (`Batch::new` puts
            // every node of the other lossy channels on the fast path): this round's message,
            // now or never, read from the window of estimates. Their receptions are counted
            // per link (`Batch::stats`).
            for li in l0..l1 {
                let link = cfg.links[li];
                if link.adversary != REGULAR {
                    continue;
                }
                let l = li - link0;
                if !chans[l].on_time(k) {
                    continue;
                }
                on_time[l] += 1;
                let s = k;
                let row = input.slot_of(s) * input.stride + link.from as usize * n;
                let values = &input.hist[row..row + n];
                let s1 = (s as u32).wrapping_add(1);
                let p = node.p0 as usize + (li - node.l0 as usize) * mc;
                let pos = &cfg.positions[p..p + mc];
                let mut deliver = |m: &Mode, at: u32| {
                    if at == NONE {
                        return;
                    }
                    let at = at as usize - slot0;
                    if let (Some(st), Some(x), Some(&v)) = (
                        stamp1.get_mut(at),
                        value.get_mut(at),
                        values.get(m.mode as usize),
                    ) {
                        update(st, x, s1, v);
                    }
                };
                // Two consensus modes are the common case: unrolled (the same updates).
                match (modes, pos) {
                    ([m0, m1], &[a0, a1]) => {
                        deliver(m0, a0);
                        deliver(m1, a1);
                    }
                    _ => {
                        for (m, &at) in modes.iter().zip(pos) {
                            deliver(m, at);
                        }
                    }
                }
            }
        }
        // (With the memory pass, a fast node's adversaries are in its memory already.)
        if !(cfg.perfect || pass && node.fast) {
            adversaries(
                cfg,
                input,
                &node,
                &mut shims[off],
                slot0,
                counts,
                stamp1,
                value,
            );
        }

        // The local observer on O_i (`NodeState::finish`, the same operations in order).
        let z = &zhat[b * n..(b + 1) * n];
        let nx = &mut next[off * n..(off + 1) * n];
        let obs_modes = &cfg.obs_modes[node.o0 as usize..node.o1 as usize];
        let obs_lambdas = &cfg.obs_lambdas[node.o0 as usize..node.o1 as usize];
        if let Some(sensor) = cfg.sensors.get(node.sensor as usize) {
            input.plant.measure(to, &mut y);
            inn.clear();
            for r in 0..sensor.cbar.nrows() {
                let mut s = y.get(r).copied().unwrap_or(0.0);
                for (c, &j) in obs_modes.iter().enumerate() {
                    s -= sensor.cbar[(r, c)] * z[j as usize];
                }
                inn.push(s);
            }
            for (c, &j) in obs_modes.iter().enumerate() {
                let mut v = obs_lambdas[c] * z[j as usize];
                for (r, i) in inn.iter().enumerate() {
                    v += sensor.gain[(c, r)] * i;
                }
                nx[j as usize] = v;
            }
        }

        // Consensus on UO_i: a trimmed mean of 2f+1 to 32 values waits in `lanes` for
        // `LANES` nodes' with as many values, sorted together.
        let now = k.wrapping_add(1);
        for m in modes {
            let mode = m.mode as usize;
            let lambda = cfg.lambdas[mode];
            let (lo, hi) = (m.lo as usize, m.hi as usize);
            let len = hi - lo;
            // A fast node's slots as the memory pass has seen them (the rule's view).
            let seen_here = pass && node.fast;
            if planned(m, seen_here) {
                // After the nodes: `Plan::run`.
                continue;
            }
            if !cfg.perfect && matches!(cfg.rule, Rule::SwLfse | Rule::Lfse) && m.lanes {
                // (The periodic schedule's nodes.) Every slot is a value (none is left out):
                // rescaled straight into the lanes.
                let (st1, val) = (
                    &stamp1[lo - slot0..hi - slot0],
                    &value[lo - slot0..hi - slot0],
                );
                let (rows, lane) = lanes.column(len);
                gather_rows(
                    cfg.rule,
                    &cfg.powers[mode],
                    lambda,
                    st1,
                    val,
                    now,
                    rows,
                    lane,
                );
                lanes.commit(len, off * n + mode, lambda, next);
                continue;
            }
            let buf: &mut [f64] = if len <= STACK_VALUES {
                &mut stack[..len]
            } else {
                scratch.clear();
                scratch.resize(len, 0.0);
                &mut scratch
            };
            let st1 = &stamp1[lo - slot0..hi - slot0];
            let val = &value[lo - slot0..hi - slot0];
            let used = if m.direct {
                for (out, &s) in buf.iter_mut().zip(&cfg.src[lo..hi]) {
                    *out = est[s as usize];
                }
                len
            } else if cfg.perfect {
                gather_perfect(cfg, est, &cfg.src[lo..hi], st1, val, now, mode, buf)
            } else if seen_here && cfg.rule != Rule::ErasureLfse {
                // Every slot is a value, as the memory pass has seen it.
                buf.copy_from_slice(&seen[lo - slot0..hi - slot0]);
                len
            } else {
                gather(cfg.rule, &cfg.powers[mode], lambda, st1, val, now, buf)
            };
            let buf = &mut buf[..used];
            if cfg.trims && used > 2 * cfg.f && used <= STACK_VALUES {
                lanes.push(buf, off * n + mode, lambda, next);
                continue;
            }
            let agg = match cfg.rule {
                Rule::SwLfse | Rule::Lfse | Rule::ErasureLfse => trimmed_mean(buf, cfg.f),
                Rule::Median => median(buf, cfg.f),
                Rule::Mean => mean(buf),
            };
            next[off * n + mode] = match agg {
                Some(a) => lambda * a,
                None => {
                    stats[off].open_loop_updates += 1;
                    lambda * z[mode]
                }
            };
        }
    }
    lanes.flush_all(next);
    if let Some(plan) = plan {
        let values = if cfg.perfect { est } else { &seen[..] };
        // The memoryless erasure rule's lanes keep their finite values; too few of them: the
        // open loop.
        let open = (cfg.rule == Rule::ErasureLfse).then(|| Open {
            f: cfg.f,
            n,
            z: &zhat[b0 * n..(b0 + count) * n],
            stats: &mut stats[..],
        });
        plan.run(lanes, values, next, open);
    }
    for off in 0..count {
        let b = b0 + off;
        let z = &zhat[b * n..(b + 1) * n];
        let nx = &mut next[off * n..(off + 1) * n];
        for j in 0..n {
            if !nx[j].is_finite() {
                stats[off].held_updates += 1;
                let open = cfg.lambdas[j] * z[j];
                nx[j] = if open.is_finite() { open } else { z[j] };
            }
        }
    }
}

/// What the lossy channels' fast path computes once per round.
struct Round {
    /// `k + 1` as a stamp plus one.
    k1: u32,
    /// `k % window`: the delay channel's entry of this round.
    here: usize,
}

impl Round {
    fn new(cfg: &Config, input: &RoundInput<'_>) -> Self {
        let k = input.k;
        Self {
            k1: (k as u32).wrapping_add(1),
            here: (k % cfg.window) as usize,
        }
    }
}

/// `i % w` for `i < 2 w`, without a branch (`i` is a coin's outcome).
#[inline(always)]
fn wrap(i: usize, w: usize) -> usize {
    select_unpredictable(i >= w, i.wrapping_sub(w), i)
}

/// The window's slot of the estimates sent `age < window` rounds ago.
#[inline(always)]
fn slot_of_age(input: &RoundInput<'_>, age: usize) -> usize {
    let w = input.window as usize;
    wrap(input.slot + w - age, w)
}

/// Whether mode `m`'s trimmed mean is in its part's [`Plan`]: it goes to the lanes with the
/// same slots every round, the senders' estimates on the perfect channel (`direct`) or, on
/// the fast path of a lossy one (`seen_here`), the slots as the memory pass has seen them
/// (for the memoryless erasure rule, the slots not filled this round are `+inf`s, which
/// sort last and which the lane does not keep: [`Open`]).
#[inline(always)]
fn planned(m: &Mode, seen_here: bool) -> bool {
    m.lanes && (m.direct || seen_here)
}

/// The memoryless erasure rule's lanes in a [`Plan`]: each keeps the trimmed mean of its
/// finite values (`commit_kept`'s rows), or, with `2f` or fewer of them, takes the open loop
/// (`lambda` times the node's estimate in `z`, counted in `stats`), as `trimmed_mean` of
/// too few values does in `NodeState`.
struct Open<'a> {
    f: usize,
    n: usize,
    /// The part's estimates, and its nodes' counts.
    z: &'a [f64],
    stats: &'a mut [NodeStats],
}

/// A part's trimmed means whose values are the same slots every round ([`planned`]), laid
/// out once in the lanes' blocks: per block its number of values `c`, the lanes' results'
/// destinations, and per row and lane where the value is read (an estimate's index in the
/// window's row of this round, or a slot's in the memory pass's values as seen). A round
/// then fills each block's rows straight from those indices, sorts and sums it
/// ([`Lanes::flush`]), where the nodes would each copy their values into a lane and keep
/// count. Which nodes share a block does not matter: each lane is sorted and summed on its
/// own.
struct Plan {
    /// The part's first node and number of nodes (the plan is theirs).
    b0: usize,
    count: usize,
    blocks: Vec<PlanBlock>,
    /// Per block, `c` rows of `LANES` indices, and the largest of them.
    from: Vec<u32>,
    max: u32,
}

/// A trimmed mean waiting for its block in [`Plan::new`]: its destination in `next` and
/// `lambda`, and the indices of its values.
type Waiting = ((usize, f64), Vec<u32>);

struct PlanBlock {
    c: usize,
    /// Where its rows of indices start in `Plan::from`.
    at: usize,
    /// Its lanes in use (`1..=LANES`), and their destinations in `next` and `lambda`.
    used: usize,
    dest: [(usize, f64); LANES],
    /// When every lane reads a run of consecutive values (the fast path's slots as seen):
    /// each lane's first index.
    runs: Option<[u32; LANES]>,
}

impl Plan {
    /// The plan of nodes `b0..b0 + count`, whose memory starts at slot `slot0`; `pass`: the
    /// part's fast nodes take the memory pass's values.
    fn new(cfg: &Config, b0: usize, count: usize, slot0: usize, pass: bool) -> Self {
        let n = cfg.n;
        // Per number of values, the lanes waiting for a block: destination and indices.
        let mut waiting: Vec<Vec<Waiting>> = (0..=STACK_VALUES).map(|_| Vec::new()).collect();
        let mut plan = Plan {
            b0,
            count,
            blocks: Vec::new(),
            from: Vec::new(),
            max: 0,
        };
        for off in 0..count {
            let node = cfg.nodes[b0 + off];
            let seen_here = pass && node.fast;
            for m in &cfg.modes[node.m0 as usize..node.m1 as usize] {
                if !planned(m, seen_here) {
                    continue;
                }
                let (lo, hi) = (m.lo as usize, m.hi as usize);
                let from: Vec<u32> = if m.direct {
                    cfg.src[lo..hi].to_vec()
                } else {
                    (lo - slot0..hi - slot0).map(|j| j as u32).collect()
                };
                let c = from.len();
                let dest = (off * n + m.mode as usize, cfg.lambdas[m.mode as usize]);
                waiting[c].push((dest, from));
                if waiting[c].len() == LANES {
                    plan.block(c, std::mem::take(&mut waiting[c]));
                }
            }
        }
        for (c, lanes) in waiting.into_iter().enumerate() {
            if !lanes.is_empty() {
                plan.block(c, lanes);
            }
        }
        plan
    }

    /// A block of `lanes` (one to `LANES`: the unused lanes read the first one's values).
    fn block(&mut self, c: usize, lanes: Vec<Waiting>) {
        let at = self.from.len();
        let mut dest = [(0, 0.0); LANES];
        for r in 0..c {
            for l in 0..LANES {
                let (_, from) = lanes.get(l).unwrap_or(&lanes[0]);
                self.from.push(from[r]);
                self.max = self.max.max(from[r]);
            }
        }
        for (d, (to, _)) in dest.iter_mut().zip(&lanes) {
            *d = *to;
        }
        let mut starts = [0; LANES];
        let mut runs = c > 0;
        for (l, start) in starts.iter_mut().enumerate() {
            let (_, from) = lanes.get(l).unwrap_or(&lanes[0]);
            *start = from.first().copied().unwrap_or(0);
            runs &= (0..c)
                .all(|r| u32::try_from(r).ok().and_then(|r| start.checked_add(r)) == Some(from[r]));
        }
        self.blocks.push(PlanBlock {
            c,
            at,
            used: lanes.len(),
            dest,
            runs: runs.then_some(starts),
        });
    }

    /// `rows` from `values` at the indices `from` (a block's, of [`Plan::from`]), `LANES`
    /// per row; an index past `values` reads as 0.
    #[inline(always)]
    fn fill(&self, rows: &mut [[f64; LANES]], from: &[u32], values: &[f64]) {
        if values.len() > self.max as usize {
            for (row, at) in rows.iter_mut().zip(from.chunks_exact(LANES)) {
                for (x, &i) in row.iter_mut().zip(at) {
                    // SAFETY: `from` is a part of `Plan::from`, whose every index is at most
                    // `self.max` (`Plan::block`), so inside `values`.
                    *x = unsafe { *values.get_unchecked(i as usize) };
                }
            }
            return;
        }
        for (row, at) in rows.iter_mut().zip(from.chunks_exact(LANES)) {
            for (x, &i) in row.iter_mut().zip(at) {
                *x = values.get(i as usize).copied().unwrap_or(0.0);
            }
        }
    }

    /// The round's trimmed means of the plan, from `values` (this round's estimates, or the
    /// slots as seen), into `next`; `lanes` has none waiting ([`Lanes::flush_all`]). With
    /// `open`, of the finite values only.
    fn run(&self, lanes: &mut Lanes, values: &[f64], next: &mut [f64], mut open: Option<Open>) {
        // Whether the blocks whose lanes read runs of consecutive values take AVX2's loads and
        // transposes (`fill_runs_avx2`): every index is inside `values`.
        let runs = lanes.simd.runs_avx2() && values.len() > self.max as usize;
        #[cfg(not(target_arch = "x86_64"))]
        let _ = runs;
        for b in &self.blocks {
            let c = b.c;
            let (rows, _) = lanes.column(c);
            let from = self.from.get(b.at..b.at + c * LANES).unwrap_or_default();
            match &b.runs {
                #[cfg(target_arch = "x86_64")]
                Some(starts) if runs && rows.len() == c => {
                    // SAFETY: the processor has AVX2 (`runs_avx2`); lane `l` reads `starts[l]
                    // + r` for `r < c`, its indices in `Plan::from` (`Plan::block`), each at
                    // most `self.max`, so inside `values`.
                    unsafe { fill_runs_avx2(rows, starts, values) }
                }
                _ => self.fill(rows, from, values),
            }
            // The lanes with too few finite values (a bit each).
            let mut too_few = 0u32;
            if let Some(o) = &open {
                let mut none = [0u32; LANES];
                for row in rows.iter() {
                    for (no, &x) in none.iter_mut().zip(row) {
                        *no += u32::from(x == f64::INFINITY);
                    }
                }
                let f = o.f as u32;
                for (l, &no) in none.iter().enumerate().take(b.used) {
                    let finite = c as u32 - no;
                    if finite > 2 * f {
                        lanes.keep_rows(c, l, (f, finite - f));
                    } else {
                        too_few |= 1 << l;
                    }
                }
            }
            lanes.dest[c] = b.dest;
            lanes.fill[c] = b.used;
            lanes.flush(c, next);
            if let Some(o) = &mut open {
                // (What `flush` wrote for them is replaced.)
                for (l, &(at, lambda)) in b.dest.iter().enumerate().take(b.used) {
                    if too_few >> l & 1 == 1 {
                        if let (Some(x), Some(&z), Some(s)) =
                            (next.get_mut(at), o.z.get(at), o.stats.get_mut(at / o.n))
                        {
                            s.open_loop_updates += 1;
                            *x = lambda * z;
                        }
                    }
                }
            }
        }
    }
}

/// [`Plan::fill`] of a block whose lanes read runs of consecutive values, lane `l` the
/// values `starts[l]..starts[l] + rows.len()`: four rows of four lanes at a time, four loads
/// along the lanes' runs transposed into four rows (the same values, moved), the last rows
/// one value at a time.
///
/// # Safety
/// The processor has AVX2, and `starts[l] + rows.len() <= values.len()` for every lane.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fill_runs_avx2(rows: &mut [[f64; LANES]], starts: &[u32; LANES], values: &[f64]) {
    use std::arch::x86_64::*;
    const { assert!(LANES.is_multiple_of(4)) };
    let c = rows.len();
    let whole = c - c % 4;
    let p = values.as_ptr();
    for r0 in (0..whole).step_by(4) {
        for h in 0..LANES / 4 {
            // SAFETY: lane `4h + i` reads `starts[4h + i] + r0 .. + 4`, inside `values` (`r0 +
            // 4 <= c`, the caller's claim); the stores are four `f64`s of rows `r0..r0 + 4`
            // at column `4h`.
            unsafe {
                let v = |i: usize| _mm256_loadu_pd(p.add(starts[4 * h + i] as usize + r0));
                let (v0, v1, v2, v3) = (v(0), v(1), v(2), v(3));
                // (`unpacklo(a, b)` is `(a0, b0, a2, b2)`.)
                let (t0, t1) = (_mm256_unpacklo_pd(v0, v1), _mm256_unpackhi_pd(v0, v1));
                let (t2, t3) = (_mm256_unpacklo_pd(v2, v3), _mm256_unpackhi_pd(v2, v3));
                let out = [
                    _mm256_permute2f128_pd::<0x20>(t0, t2),
                    _mm256_permute2f128_pd::<0x20>(t1, t3),
                    _mm256_permute2f128_pd::<0x31>(t0, t2),
                    _mm256_permute2f128_pd::<0x31>(t1, t3),
                ];
                for (row, o) in rows[r0..r0 + 4].iter_mut().zip(out) {
                    _mm256_storeu_pd(row.as_mut_ptr().add(4 * h), o);
                }
            }
        }
    }
    for (r, row) in rows.iter_mut().enumerate().skip(whole) {
        for (x, &start) in row.iter_mut().zip(starts) {
            // SAFETY: `start + r < start + c <= values.len()` (the caller's claim).
            *x = unsafe { *values.get_unchecked(start as usize + r) };
        }
    }
}

/// Nodes sorted side by side: a trimmed mean's values wait, by their number, until `LANES`
/// nodes have as many; then one sorting network runs over all of them at once (a lane per
/// node), and each lane's kept values are summed in sorted order, as
/// [`trimmed_mean`] sums them.
///
/// The comparators are `x < y ? x : y` and its twin on the values themselves (which the
/// compiler turns into packed minimum and maximum instructions). For the finite values the
/// memory holds, that order is `f64::total_cmp`'s but for zeros of either sign, which it
/// leaves in any order: the lanes hold permutations of their values, and equal non-zero
/// values are the same bits, so the kept values are `trimmed_mean`'s, in its order, unless
/// they are all zeros of mixed signs. A lane whose sum is zero therefore goes through
/// [`trimmed_mean`] itself (its values are still all there), so that the sign of the zero is
/// the total order's. A lane may also hold infinities that stand for no value (the
/// memoryless erasure rule's unfilled slots, [`Lanes::keep_rows`]): they sort to its ends,
/// outside the rows it keeps, and that `trimmed_mean` takes only the finite values.
struct Lanes {
    /// The values each end drops.
    f: usize,
    /// Per count of values `c`, `c` rows of `LANES` values at `base[c]`.
    vals: Vec<[f64; LANES]>,
    base: [usize; STACK_VALUES + 1],
    /// Per count: the lanes filled, and each lane's destination in `next` and `lambda`.
    fill: [usize; STACK_VALUES + 1],
    dest: Vec<[(usize, f64); LANES]>,
    /// Per count: the lanes of the block that keep rows of their own (a bit each,
    /// `Lanes::commit_kept`), and those rows (the others keep `f..c - f`).
    masked: [u8; STACK_VALUES + 1],
    kept: Vec<[(u32, u32); LANES]>,
    /// The empty sum of `f64`s, which `trimmed_mean`'s sum starts from.
    neutral: f64,
    /// The sorting networks' instructions.
    simd: Simd,
}

/// Nodes sorted side by side.
const LANES: usize = 8;

impl Lanes {
    /// Lanes for trimmed means that drop the `f` largest and `f` smallest values.
    fn new(f: usize, simd: Simd) -> Self {
        let mut base = [0; STACK_VALUES + 1];
        let mut at = 0;
        for (c, b) in base.iter_mut().enumerate() {
            *b = at;
            at += c;
        }
        Self {
            f,
            vals: vec![[0.0; LANES]; at],
            base,
            fill: [0; STACK_VALUES + 1],
            dest: vec![[(0, 0.0); LANES]; STACK_VALUES + 1],
            masked: [0; STACK_VALUES + 1],
            kept: vec![[(0, 0); LANES]; STACK_VALUES + 1],
            neutral: std::iter::empty::<f64>().sum(),
            simd,
        }
    }

    /// One trimmed mean of `values` (`2f < len <= 32`), whose result `lambda a` goes to
    /// `next[at]`.
    #[inline(always)]
    fn push(&mut self, values: &[f64], at: usize, lambda: f64, next: &mut [f64]) {
        let c = values.len();
        let (rows, lane) = self.column(c);
        for (row, &v) in rows.iter_mut().zip(values) {
            row[lane] = v;
        }
        self.commit(c, at, lambda, next);
    }

    /// The rows for a trimmed mean of `c` values (`2f < c <= 32`) and the lane its values
    /// go to; [`Lanes::commit`] then takes them.
    #[inline(always)]
    fn column(&mut self, c: usize) -> (&mut [[f64; LANES]], usize) {
        let base = self.base[c];
        // (`fill[c] < LANES`: `commit` flushes a full block. Said to the compiler, which then
        // checks no row's `[lane]`.)
        (&mut self.vals[base..base + c], self.fill[c] % LANES)
    }

    /// The values written to [`Lanes::column`]'s lane are one trimmed mean, whose result
    /// `lambda a` goes to `next[at]`.
    #[inline(always)]
    fn commit(&mut self, c: usize, at: usize, lambda: f64, next: &mut [f64]) {
        let lane = self.fill[c] % LANES;
        self.dest[c][lane] = (at, lambda);
        self.fill[c] = lane + 1;
        if lane + 1 == LANES {
            self.flush(c, next);
        }
    }

    /// Lane `lane` of the block for `c` values keeps rows `kept` of its sorted values (its
    /// finite values' trimmed mean), not `f..c - f`.
    #[inline(always)]
    fn keep_rows(&mut self, c: usize, lane: usize, kept: (u32, u32)) {
        self.kept[c][lane] = kept;
        self.masked[c] |= 1 << lane;
    }

    /// [`Lanes::commit`] for a lane whose `c` rows hold, besides its values, `-inf`s and
    /// `+inf`s that stand for no value (the memoryless erasure rule's slots not filled this
    /// round): `kept` are the rows of its sorted values it keeps, those of the trimmed mean
    /// of its finite values.
    #[cfg(test)]
    #[inline(always)]
    fn commit_kept(
        &mut self,
        c: usize,
        kept: (u32, u32),
        at: usize,
        lambda: f64,
        next: &mut [f64],
    ) {
        let lane = self.fill[c] % LANES;
        self.dest[c][lane] = (at, lambda);
        self.keep_rows(c, lane, kept);
        self.fill[c] = lane + 1;
        if lane + 1 == LANES {
            self.flush(c, next);
        }
    }

    #[inline(always)]
    fn flush_all(&mut self, next: &mut [f64]) {
        for c in 0..=STACK_VALUES {
            if self.fill[c] > 0 {
                self.flush(c, next);
            }
        }
    }

    #[inline(always)]
    fn flush(&mut self, c: usize, next: &mut [f64]) {
        let filled = std::mem::take(&mut self.fill[c]);
        let block = &mut self.vals[self.base[c]..self.base[c] + c];
        // `c <= STACK_VALUES = 32` (`push`).
        crate::networks::sort_lanes_at(self.simd, block);
        let f = self.f;
        let mut sum = [self.neutral; LANES];
        let masked = std::mem::take(&mut self.masked[c]);
        // Each lane's rows kept: its own, or `f..c - f`.
        let uniform = (f as u32, (c - f) as u32);
        let kept: [(u32, u32); LANES] = std::array::from_fn(|l| {
            if masked >> l & 1 == 1 {
                self.kept[c][l]
            } else {
                uniform
            }
        });
        if masked != 0 {
            // Each lane its own rows, in order.
            for (l, (s, &(lo, hi))) in sum.iter_mut().zip(&kept).enumerate().take(filled) {
                for row in block.get(lo as usize..hi as usize).unwrap_or_default() {
                    *s += row[l];
                }
            }
        } else {
            for row in &block[f..c - f] {
                for l in 0..LANES {
                    sum[l] += row[l];
                }
            }
        }
        // Every lane's quotient at once (the divisions side by side; a lane past `filled`
        // or of zeros, whose quotient is not used, may give a NaN).
        let dest = &self.dest[c];
        let result: [f64; LANES] =
            std::array::from_fn(|l| dest[l].1 * (sum[l] / f64::from(kept[l].1 - kept[l].0)));
        for l in 0..filled {
            let (at, lambda) = dest[l];
            let x = if sum[l] == 0.0 {
                // Zeros, perhaps of both signs: the total order decides which are kept (of
                // the lane's values: the infinities stand for none).
                let mut column = [0.0; STACK_VALUES];
                let mut m = 0;
                for row in block.iter() {
                    if row[l].is_finite() {
                        column[m] = row[l];
                        m += 1;
                    }
                }
                lambda * trimmed_mean(&mut column[..m], f).unwrap_or(0.0)
            } else {
                result[l]
            };
            if let Some(y) = next.get_mut(at) {
                *y = x;
            }
        }
    }
}

/// The memory value of a slot as the rule sees it in round `now - 1`, and whether it is
/// this round's (`NodeState::finish`'s cases, in its order of tests).
#[inline(always)]
fn slot_value(
    rule: Rule,
    powers: &[f64; POW_TABLE],
    lambda: f64,
    s1: u32,
    v: f64,
    now: u64,
) -> f64 {
    match rule {
        Rule::SwLfse | Rule::Median | Rule::Mean => {
            crate::node::slot_rescaled(powers, lambda, u64::from(s1), v, now)
        }
        Rule::Lfse | Rule::ErasureLfse => {
            if u64::from(s1) == now {
                v
            } else {
                0.0
            }
        }
    }
}

/// The values a lossy channel's node aggregates for one mode, into `buf`; how many.
#[inline(always)]
fn gather(
    rule: Rule,
    powers: &[f64; POW_TABLE],
    lambda: f64,
    stamp1: &[u32],
    value: &[f64],
    now: u64,
    buf: &mut [f64],
) -> usize {
    if rule == Rule::ErasureLfse {
        return compact_fresh(stamp1, value, now, buf, 0);
    }
    slot_values(rule, powers, lambda, stamp1, value, now, |i, x| {
        if let Some(out) = buf.get_mut(i) {
            *out = x;
        }
    });
    buf.len()
}

/// Every slot's value as the rule sees it ([`slot_value`]), handed to `set(slot, value)`:
/// when every slot is filled less than `POW_TABLE` rounds ago and every product is finite
/// (the common case), `slot_rescaled`'s values without its branches per slot; otherwise
/// slot by slot again.
#[inline(always)]
fn slot_values(
    rule: Rule,
    powers: &[f64; POW_TABLE],
    lambda: f64,
    stamp1: &[u32],
    value: &[f64],
    now: u64,
    mut set: impl FnMut(usize, f64),
) {
    // The conditions, gathered over the slots and tested once: the least stamp (0: empty),
    // the largest age, and `r * 0`, which is a zero for a finite `r` and NaN for any other
    // (so their sum is zero exactly when every product is finite).
    let mut least = u32::MAX;
    let mut oldest = 0u64;
    let mut finite = 0.0f64;
    for (i, (&s1, &v)) in stamp1.iter().zip(value).enumerate() {
        let tau = now.wrapping_sub(u64::from(s1));
        least = least.min(s1);
        oldest = oldest.max(tau);
        let r = powers[tau as usize % POW_TABLE] * v;
        finite += r * 0.0;
        set(i, r);
    }
    let plain = matches!(rule, Rule::SwLfse | Rule::Median | Rule::Mean)
        && least != 0
        && oldest < POW_TABLE as u64
        && finite == 0.0;
    if !plain {
        for (i, (&s1, &v)) in stamp1.iter().zip(value).enumerate() {
            set(i, slot_value(rule, powers, lambda, s1, v, now));
        }
    }
}

/// The memoryless erasure rule's values: the slots stamped this round, after the `used`
/// values already in `buf`, compacted without a branch (every value is written at `used`,
/// which moves on only past a fresh one); how many in all.
#[inline(always)]
fn compact_fresh(stamp1: &[u32], value: &[f64], now: u64, buf: &mut [f64], used: usize) -> usize {
    let mut used = used;
    for (&s1, &v) in stamp1.iter().zip(value) {
        if let Some(out) = buf.get_mut(used) {
            *out = v;
        }
        used += usize::from(u64::from(s1) == now);
    }
    used
}

/// [`gather`] for the rules that keep every slot (not `ErasureLfse`), into column `lane` of
/// `rows` (the same values).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gather_rows(
    rule: Rule,
    powers: &[f64; POW_TABLE],
    lambda: f64,
    stamp1: &[u32],
    value: &[f64],
    now: u64,
    rows: &mut [[f64; LANES]],
    lane: usize,
) {
    // Every slot has its row (`Lanes::column`: as many rows as values): said to the
    // compiler, which then checks no row per slot.
    let len = stamp1.len().min(value.len()).min(rows.len());
    let (stamp1, value, rows) = (&stamp1[..len], &value[..len], &mut rows[..len]);
    slot_values(rule, powers, lambda, stamp1, value, now, |i, x| {
        if let Some(row) = rows.get_mut(i) {
            row[lane] = x;
        }
    });
}

/// [`gather`] on the perfect channel: a regular sender's slot holds its estimate of this
/// round, stamped this round (so `lambda^0 v = v`, fresh), read from the round's estimates;
/// an adversary's slot is in the memory.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gather_perfect(
    cfg: &Config,
    est: &[f64],
    src: &[u32],
    stamp1: &[u32],
    value: &[f64],
    now: u64,
    mode: usize,
    buf: &mut [f64],
) -> usize {
    let (rule, powers, lambda) = (cfg.rule, &cfg.powers[mode], cfg.lambdas[mode]);
    if rule == Rule::ErasureLfse {
        let mut used = 0;
        for ((&s, &s1), &v) in src.iter().zip(stamp1).zip(value) {
            let (x, fresh) = if s != MEMORY {
                (est[s as usize], true)
            } else {
                (v, u64::from(s1) == now)
            };
            if let Some(out) = buf.get_mut(used) {
                *out = x;
            }
            used += usize::from(fresh);
        }
        return used;
    }
    for (((out, &s), &s1), &v) in buf.iter_mut().zip(src).zip(stamp1).zip(value) {
        *out = if s != MEMORY {
            est[s as usize]
        } else {
            slot_value(rule, powers, lambda, s1, v, now)
        };
    }
    buf.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(lambdas: &[f64]) -> NodePlan {
        let observer =
            Observer::design(0, vec![1], vec![lambdas[1]], DMatrix::zeros(0, 1)).expect("observer");
        NodePlan {
            id: 0,
            lambdas: lambdas.to_vec(),
            observer,
            consensus: vec![
                ConsensusMode {
                    mode: 0,
                    neighbours: vec![1, 2, 3],
                    level: Some(1),
                },
                ConsensusMode {
                    mode: 2,
                    neighbours: vec![2, 3],
                    level: Some(2),
                },
            ],
            rule: Rule::SwLfse,
            f: 1,
            pairs: Vec::new(),
            weights: None,
        }
    }

    /// The engine takes a plan of the shape it computes and leaves every other one to
    /// `NodeState` (complex pairs: a non-diagonal `M_O`, modes covered by a block rather
    /// than once each; weights other than uniform).
    #[test]
    fn plans_of_other_shapes_are_left_to_node_state() {
        let lambdas = [1.5, 0.5, -1.2];
        let p = plan(&lambdas);
        assert!(eligible(&p, 0, &lambdas));
        let mut q = p.clone();
        q.observer.dynamics[(0, 0)] = 0.6;
        assert!(!eligible(&q, 0, &lambdas), "M_O is not diag(lambdas)");
        let mut q = p.clone();
        q.observer = Observer::design(0, vec![1, 2], vec![0.5, 0.25], DMatrix::zeros(0, 2))
            .expect("observer");
        q.observer.dynamics[(0, 1)] = 0.1;
        q.consensus.pop();
        assert!(!eligible(&q, 0, &[1.5, 0.5, 0.25]), "a 2x2 block of M_O");
        let mut q = p.clone();
        q.consensus.pop();
        assert!(!eligible(&q, 0, &lambdas), "a mode nobody estimates");
        let mut q = p.clone();
        q.consensus[1].mode = 1;
        assert!(!eligible(&q, 0, &lambdas), "a mode estimated twice");
        let mut q = p.clone();
        q.consensus[0].neighbours = vec![3, 1];
        assert!(!eligible(&q, 0, &lambdas), "unsorted neighbours");
        assert!(
            !eligible(&p, 1, &lambdas),
            "a measurement of another length"
        );
        assert!(!eligible(&p, 0, &[1.5, 0.5, -1.1]), "other eigenvalues");
        let mut q = p.clone();
        q.pairs.push(crate::node::PairBlock { at: 0, im: 0.3 });
        assert!(!eligible(&q, 0, &lambdas), "a complex pair");
        let mut q = p.clone();
        q.weights = Some(Vec::new());
        assert!(!eligible(&q, 0, &lambdas), "weights other than uniform");
    }

    /// Every trimmed mean the lanes take, uniform (`commit`) or with infinities standing
    /// for no value (`commit_kept`), against `trimmed_mean` of the finite values, lambda
    /// included: the same bits, zeros of mixed signs too.
    #[test]
    fn the_lanes_give_trimmed_means_bits_with_and_without_infinities() {
        use crate::rng::{KeyedHash, Purpose};
        let h = KeyedHash::new(3, Purpose::Channel, 4);
        let mut word = 0;
        let mut next_word = || {
            word += 1;
            h.at(word)
        };
        for (f, simd) in [0, 1, 3]
            .into_iter()
            .flat_map(|f| Simd::available().into_iter().map(move |s| (f, s)))
        {
            let mut lanes = Lanes::new(f, simd);
            let mut next = vec![f64::NAN; 600];
            let mut want = vec![f64::NAN; 600];
            for at in 0..600 {
                let len = 2 * f + 1 + (next_word() % 12) as usize;
                let lambda = [1.02, -1.01, 0.5][at % 3];
                let with_none = at % 2 == 1;
                let mut vals: Vec<f64> = (0..len)
                    .map(|_| match next_word() % 6 {
                        0 => 0.0,
                        1 => -0.0,
                        2 => (next_word() % 5) as f64 - 2.0,
                        _ => (next_word() % 1000) as f64 / 7.0 - 70.0,
                    })
                    .collect();
                // Half the lanes: every value zero, of both signs.
                if at % 4 == 0 {
                    for (i, v) in vals.iter_mut().enumerate() {
                        *v = if i % 3 == 0 { -0.0 } else { 0.0 };
                    }
                }
                let (below, above) = if with_none {
                    let e = (next_word() % (len as u64 - 2 * f as u64)) as usize;
                    let below = e / 2 + e % 2 * (at / 2 % 2);
                    for v in &mut vals[..below] {
                        *v = f64::NEG_INFINITY;
                    }
                    for v in &mut vals[below..e] {
                        *v = f64::INFINITY;
                    }
                    (below, e - below)
                } else {
                    (0, 0)
                };
                let mut finite: Vec<f64> = vals.iter().copied().filter(|v| v.is_finite()).collect();
                want[at] = lambda * trimmed_mean(&mut finite, f).expect("2f + 1 values");
                // The infinities in some order among the values (the lanes sort them).
                vals.rotate_left(at % len);
                let (rows, lane) = lanes.column(len);
                for (row, &v) in rows.iter_mut().zip(&vals) {
                    row[lane] = v;
                }
                if with_none {
                    let kept = ((below + f) as u32, (len - above - f) as u32);
                    lanes.commit_kept(len, kept, at, lambda, &mut next);
                } else {
                    lanes.commit(len, at, lambda, &mut next);
                }
            }
            lanes.flush_all(&mut next);
            for at in 0..600 {
                assert_eq!(next[at].to_bits(), want[at].to_bits(), "f {f}, mean {at}");
            }
        }
    }
}
