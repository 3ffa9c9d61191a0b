//! A fuzz target for [`NodeState::step`] with arbitrary payloads: what in-neighbours send is
//! the only input of the mathematics another process chooses, and a Byzantine neighbour
//! holds a valid key, so whatever it sends arrives authentic.
//!
//! A node of one to three modes, each with its own neighbour set (`N_i^(j)`), rule and
//! `lambda`, runs up to 10 rounds. Its regular neighbours send finite estimates, on time,
//! late (older stamps) or not at all; up to `f` adversarial neighbours send anything: several
//! messages a round, any stamp (future ones, `u64::MAX`, ancient ones), value vectors of any
//! length, NaN, infinities, `f64::MAX`, undecodable bytes; messages also come from nodes that
//! are no neighbour; the inbox is in any order. Properties, every round:
//!
//! - the estimate is finite;
//! - refusals are counted by cause (`undecodable`, `malformed`, `future_stamps`,
//!   `non_finite_values`, as `secest::node` documents them);
//! - a refused message counts as no value: the same node without the refused messages
//!   computes the same bits;
//! - with at least `2f+1` values for a mode (every rule but `mean`), the update is `lambda`
//!   times a point of the hull of the regular neighbours' values as the rule sees them
//!   (SW-LFSE and median: the latest value rescaled by `lambda^(k - stamp)`, 0 before any;
//!   LFSE: this round's value, 0 if none; erasure LFSE: this round's values only); with fewer,
//!   it runs open loop, `lambda zhat`.
//!
//! `SECEST_FUZZ_CASES=N` runs it for `N` cases, `SECEST_FUZZ_SEED=S` with another seed:
//! `SECEST_FUZZ_CASES=200000 cargo test --release -p secest --test fuzz_step`.

use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngSeed};
use secest::nalgebra::DMatrix;
use secest::node::{ConsensusMode, Incoming, NodePlan, NodeState, NodeStats, Payload};
use secest::observer::Observer;
use secest::rules::{rescale, Rule};
use std::cell::Cell;

fn config(cases: u32) -> Config {
    let env = |name: &str| std::env::var(name).ok().and_then(|v| v.parse::<u64>().ok());
    Config {
        cases: env("SECEST_FUZZ_CASES").map_or(cases, |n| n.min(u64::from(u32::MAX)) as u32),
        rng_seed: RngSeed::Fixed(env("SECEST_FUZZ_SEED").unwrap_or(0x0F02_25EC)),
        failure_persistence: None,
        ..Config::default()
    }
}

/// Neighbour ids `0..IDS`; `NOBODY` is no neighbour of any mode.
const IDS: usize = 7;
const NOBODY: usize = 100;

#[derive(Clone, Debug)]
struct Mode {
    neighbours: Vec<bool>,
    lambda: f64,
}

#[derive(Clone, Debug)]
enum Sent {
    Undecodable,
    Estimate { stamp: Stamp, values: Vec<f64> },
}

/// A stamp relative to the round it is sent in.
#[derive(Clone, Copy, Debug)]
enum Stamp {
    Back(u64),
    Ahead(u64),
    Absolute(u64),
}

impl Stamp {
    fn at(self, k: u64) -> u64 {
        match self {
            Stamp::Back(d) => k.saturating_sub(d),
            Stamp::Ahead(d) => k.saturating_add(d),
            Stamp::Absolute(s) => s,
        }
    }
}

#[derive(Clone, Debug)]
struct Round {
    /// Per neighbour id: what a regular one sends (0 to 2 messages: how late, the values).
    regular: Vec<Vec<(u64, Vec<f64>)>>,
    /// What the adversarial neighbours (and nodes that are no neighbour) send: whose (an
    /// index into the adversaries, or `None` for `NOBODY`) and what.
    hostile: Vec<(Option<Index>, Sent)>,
    /// The inbox order: a sort key per message.
    order: Vec<u64>,
}

#[derive(Clone, Debug)]
struct Case {
    rule: Rule,
    f: usize,
    modes: Vec<Mode>,
    adversaries: Vec<Index>,
    rounds: Vec<Round>,
}

fn hostile_float() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(-f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::MAX),
        Just(-f64::MAX),
        Just(f64::MIN_POSITIVE),
        Just(1e300),
        Just(-0.0),
        any::<f64>(),
        -1e4..1e4f64,
    ]
}

fn regular_float() -> impl Strategy<Value = f64> {
    prop_oneof![-1e3..1e3f64, (-3i32..4).prop_map(f64::from)]
}

fn case() -> impl Strategy<Value = Case> {
    let rule = prop::sample::select(Rule::ALL.to_vec());
    let lambda = prop_oneof![
        prop::sample::select(vec![-2.0, -1.05, -1.0, -0.5, 0.0, 0.5, 1.0, 1.1, 2.0]),
        -2.5..2.5f64,
    ];
    let mode = (prop::collection::vec(any::<bool>(), IDS), lambda)
        .prop_map(|(neighbours, lambda)| Mode { neighbours, lambda });
    (
        rule,
        0usize..3,
        prop::collection::vec(mode, 1..4),
        prop::collection::vec(any::<Index>(), 0..3),
    )
        .prop_flat_map(|(rule, f, modes, adversaries)| {
            let n = modes.len();
            let regular_msg = (0u64..4, prop::collection::vec(regular_float(), n));
            let stamp = prop_oneof![
                4 => (0u64..3).prop_map(Stamp::Back),
                1 => (1u64..3).prop_map(Stamp::Ahead),
                1 => prop_oneof![Just(0u64), Just(u64::MAX), Just(1 << 40), any::<u64>()]
                    .prop_map(Stamp::Absolute),
            ];
            let values = prop_oneof![
                4 => prop::collection::vec(hostile_float(), n),
                1 => prop::collection::vec(hostile_float(), 0..2 * n + 2),
            ];
            let sent = prop_oneof![
                1 => Just(Sent::Undecodable),
                6 => (stamp, values).prop_map(|(stamp, values)| Sent::Estimate { stamp, values }),
            ];
            let hostile = (
                prop_oneof![5 => any::<Index>().prop_map(Some), 1 => Just(None)],
                sent,
            );
            let round = (
                prop::collection::vec(prop::collection::vec(regular_msg, 0..3), IDS),
                prop::collection::vec(hostile, 0..6),
                prop::collection::vec(any::<u64>(), IDS * 2 + 6),
            )
                .prop_map(|(regular, hostile, order)| Round {
                    regular,
                    hostile,
                    order,
                });
            (
                Just(rule),
                Just(f),
                Just(modes),
                Just(adversaries),
                prop::collection::vec(round, 1..10),
            )
        })
        .prop_map(|(rule, f, modes, adversaries, rounds)| Case {
            rule,
            f,
            modes,
            adversaries,
            rounds,
        })
}

fn node(case: &Case) -> NodeState {
    let observer = Observer::design(1000, vec![], vec![], DMatrix::zeros(0, 0))
        .unwrap_or_else(|e| panic!("{e}"));
    NodeState::new(NodePlan {
        id: 1000,
        lambdas: case.modes.iter().map(|m| m.lambda).collect(),
        pairs: Vec::new(),
        observer,
        consensus: case
            .modes
            .iter()
            .enumerate()
            .map(|(j, m)| ConsensusMode {
                mode: j,
                neighbours: (0..IDS).filter(|&i| m.neighbours[i]).collect(),
                level: Some(1),
            })
            .collect(),
        rule: case.rule,
        f: case.f,
        weights: None,
    })
}

/// What the node remembers of one neighbour for one mode (replicated from the outside to
/// know the regular neighbours' values as the rule sees them).
#[derive(Clone, Copy, Default)]
struct Slot {
    latest: Option<(u64, f64)>,
    fresh: Option<f64>,
}

fn expected_counts(before: &NodeStats, inbox: &[Incoming<'_>], case: &Case, k: u64) -> NodeStats {
    let n = case.modes.len();
    let mut s = *before;
    for m in inbox {
        s.messages += 1;
        match m.payload {
            Payload::Undecodable => s.undecodable += 1,
            Payload::Estimate { values, .. } if values.len() != n => s.malformed += 1,
            Payload::Estimate { stamp, .. } if stamp > k => s.future_stamps += 1,
            Payload::Estimate { values, .. } => {
                for (j, mode) in case.modes.iter().enumerate() {
                    if m.from < IDS && mode.neighbours[m.from] && !values[j].is_finite() {
                        s.non_finite_values += 1;
                    }
                }
            }
        }
    }
    s
}

/// Whether a message is refused whole (not per mode).
fn refused(m: &Incoming<'_>, n: usize, k: u64) -> bool {
    match m.payload {
        Payload::Undecodable => true,
        Payload::Estimate { stamp, values } => values.len() != n || stamp > k,
    }
}

/// What the cases reached: hull checks, and those where an adversary's value lay outside the
/// regular hull (the case the trimming exists for).
#[derive(Default)]
struct Reach {
    cases: Cell<u64>,
    hull_checks: Cell<u64>,
    pulled: Cell<u64>,
    refused: Cell<u64>,
}

fn bump(c: &Cell<u64>) {
    c.set(c.get() + 1);
}

fn run(case: &Case, reach: &Reach) -> Result<(), TestCaseError> {
    bump(&reach.cases);
    let n = case.modes.len();
    let f = case.f;
    // At most f adversaries: ids of the neighbourhood they are in do not matter (at most f
    // of any N_i^(j) is all the rules need).
    let mut adversarial = [false; IDS];
    for a in case.adversaries.iter().take(f) {
        adversarial[a.index(IDS)] = true;
    }
    let adversaries: Vec<usize> = (0..IDS).filter(|&i| adversarial[i]).collect();
    let mut a = node(case);
    let mut b = node(case);
    let mut slots = vec![vec![Slot::default(); IDS]; n];
    for (k, round) in case.rounds.iter().enumerate() {
        let k = k as u64;
        // The messages of the round, then the inbox in the fuzzed order.
        let mut msgs: Vec<(usize, Option<u64>, Vec<f64>)> = Vec::new();
        for (id, sent) in round.regular.iter().enumerate() {
            if adversarial[id] {
                continue;
            }
            for (late, values) in sent {
                msgs.push((id, Some(k.saturating_sub(*late)), values.clone()));
            }
        }
        for (who, sent) in &round.hostile {
            let from = match who {
                Some(i) if !adversaries.is_empty() => adversaries[i.index(adversaries.len())],
                _ => NOBODY,
            };
            match sent {
                Sent::Undecodable => msgs.push((from, None, Vec::new())),
                Sent::Estimate { stamp, values } => {
                    msgs.push((from, Some(stamp.at(k)), values.clone()))
                }
            }
        }
        let mut order: Vec<usize> = (0..msgs.len()).collect();
        order.sort_by_key(|&i| round.order.get(i).copied().unwrap_or(i as u64));
        let inbox: Vec<Incoming<'_>> = order
            .iter()
            .map(|&i| {
                let (from, stamp, values) = &msgs[i];
                Incoming {
                    from: *from,
                    payload: match stamp {
                        Some(stamp) => Payload::Estimate {
                            stamp: *stamp,
                            values,
                        },
                        None => Payload::Undecodable,
                    },
                }
            })
            .collect();

        // What the node remembers, replicated.
        for row in slots.iter_mut() {
            row.iter_mut().for_each(|s| s.fresh = None);
        }
        for m in &inbox {
            let Payload::Estimate { stamp, values } = m.payload else {
                continue;
            };
            if values.len() != n || stamp > k || m.from >= IDS {
                continue;
            }
            for (j, mode) in case.modes.iter().enumerate() {
                let v = values[j];
                if !mode.neighbours[m.from] || !v.is_finite() {
                    continue;
                }
                let s = &mut slots[j][m.from];
                if s.latest.is_none_or(|(t, _)| stamp > t) {
                    s.latest = Some((stamp, v));
                }
                if stamp == k && s.fresh.is_none() {
                    s.fresh = Some(v);
                }
            }
        }

        let old = a.estimate().to_vec();
        let before = *a.stats();
        let want = expected_counts(&before, &inbox, case, k);
        a.step(k, &[], &inbox)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let accepted: Vec<Incoming<'_>> = inbox
            .iter()
            .filter(|m| !refused(m, n, k))
            .copied()
            .collect();
        if accepted.len() < inbox.len() {
            bump(&reach.refused);
        }
        b.step(k, &[], &accepted)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let z = a.estimate();
        let s = a.stats();

        prop_assert!(z.iter().all(|v| v.is_finite()), "round {}: {:?}", k, z);
        prop_assert_eq!(
            (
                s.messages,
                s.undecodable,
                s.malformed,
                s.future_stamps,
                s.non_finite_values
            ),
            (
                want.messages,
                want.undecodable,
                want.malformed,
                want.future_stamps,
                want.non_finite_values
            ),
            "round {}: refusals by cause",
            k
        );
        prop_assert!(
            z.iter()
                .zip(b.estimate())
                .all(|(x, y)| x.to_bits() == y.to_bits()),
            "round {}: refused messages changed the estimate: {:?} vs {:?}",
            k,
            z,
            b.estimate()
        );
        let held = s.held_updates > before.held_updates;

        for (j, mode) in case.modes.iter().enumerate() {
            let lambda = mode.lambda;
            let ids: Vec<usize> = (0..IDS).filter(|&i| mode.neighbours[i]).collect();
            // The values the rule aggregates, and which of them are the regular ones'.
            let seen = |i: usize| -> Option<f64> {
                let s = slots[j][i];
                match case.rule {
                    Rule::SwLfse | Rule::Median | Rule::Mean => {
                        Some(s.latest.map_or(0.0, |(t, v)| rescale(lambda, k - t, v)))
                    }
                    Rule::Lfse => Some(s.fresh.unwrap_or(0.0)),
                    Rule::ErasureLfse => s.fresh,
                }
            };
            let count = ids.iter().filter(|&&i| seen(i).is_some()).count();
            let regular: Vec<f64> = ids
                .iter()
                .filter(|&&i| !adversarial[i])
                .filter_map(|&i| seen(i))
                .collect();
            let open = lambda * old[j];
            let enough = match case.rule {
                Rule::Mean => count >= 1,
                _ => count > 2 * f,
            };
            if !enough {
                prop_assert!(
                    z[j].to_bits() == open.to_bits() || (held && z[j] == old[j]),
                    "round {}, mode {}: {} values (f = {}): want open loop {}, got {}",
                    k,
                    j,
                    count,
                    f,
                    open,
                    z[j]
                );
                continue;
            }
            if case.rule == Rule::Mean {
                continue; // no trimming, no bound: the baseline
            }
            let lo = regular.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = regular.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            bump(&reach.hull_checks);
            if ids
                .iter()
                .filter(|&&i| adversarial[i])
                .filter_map(|&i| seen(i))
                .any(|v| v < lo || v > hi)
            {
                bump(&reach.pulled);
            }
            let (b1, b2) = (lambda * lo, lambda * hi);
            let (lo, hi) = (b1.min(b2), b1.max(b2));
            let tol = 1e-9 * lo.abs().max(hi.abs());
            let inside = z[j] >= lo - tol && z[j] <= hi + tol;
            prop_assert!(
                inside || (held && (z[j] == open || z[j] == old[j])),
                "round {}, mode {} ({:?}, f = {}, lambda = {}): {} outside lambda * hull = [{}, {}]",
                k,
                j,
                case.rule,
                f,
                lambda,
                z[j],
                lo,
                hi
            );
        }
    }
    Ok(())
}

#[test]
fn fuzz_step_with_arbitrary_payloads() {
    let mut runner = proptest::test_runner::TestRunner::new(config(10000));
    let reach = Reach::default();
    if let Err(e) = runner.run(&case(), |c| run(&c, &reach)) {
        panic!("{e}");
    }
    let (cases, checks, pulled, refused) = (
        reach.cases.get(),
        reach.hull_checks.get(),
        reach.pulled.get(),
        reach.refused.get(),
    );
    eprintln!(
        "fuzz_step: {cases} cases; {checks} hull checks, {pulled} with an adversarial value \
         outside the regular hull; {refused} rounds with refused messages"
    );
    // The targets must reach what they test: most cases check the hull against an
    // adversary that pulls out of it.
    assert!(pulled * 4 >= cases, "only {pulled} of {cases} cases pulled");
    assert!(
        refused * 2 >= cases,
        "only {refused} of {cases} cases refused"
    );
}
