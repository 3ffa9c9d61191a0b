//! The simulator's network-wide engine (`secest/src/batch.rs`), and with it switched off its
//! own intake (regular senders' estimates read from its window without the
//! checks they cannot fail, the perfect channel without the shim's closures, in-links with
//! their memory slots) gives the bits of a driver built only from the public pieces the
//! node processes use: `ReceiverShim::round` collecting an inbox of decoded messages, and
//! `NodeState::step` / `Adversary::step` on it. Digest, link counts and node counters, on
//! every channel model, every rule and adversaries of every family (silent, crashing,
//! future stamps, garbage, lying), on a system whose nodes have one, two and three
//! consensus modes (the periodic schedule: the engine's general loop per link; the other
//! lossy channels: its decisions and memory pass, `decide` and `intake`).

use secest::adversary::{Adversary, Forged, GarbageKind, Side, Strategy, View};
use secest::channel::{ChannelModel, LinkCounts, Schedule};
use secest::graph::Graph;
use secest::model::System;
use secest::nalgebra::{DMatrix, DVector};
use secest::node::{Incoming, NodeState, NodeStats, Payload};
use secest::rules::Rule;
use secest::shim::ReceiverShim;
use secest::sim::{simulate_engine, Design, Engine, Plant, Scenario};
use secest::trace::TraceDigest;

fn scenario(
    channel: ChannelModel,
    rule: Rule,
    adversaries: Vec<(usize, Strategy)>,
    two_modes: bool,
) -> Scenario {
    scenario_on(channel, rule, adversaries, two_modes, 0.05)
}

/// [`scenario`] with every other ordered pair an edge with probability `extra_p`.
fn scenario_on(
    channel: ChannelModel,
    rule: Rule,
    adversaries: Vec<(usize, Strategy)>,
    two_modes: bool,
    extra_p: f64,
) -> Scenario {
    let nodes = 80;
    let system = if two_modes {
        // Two unstable modes: most nodes run consensus on both, the sensors that see one
        // on the other (the engine's fast path for lossy links), and the adversaries are
        // among their in-neighbours.
        let a = DMatrix::from_diagonal(&DVector::from_vec(vec![1.02, -1.01]));
        let c = (0..nodes)
            .map(|i| match i {
                0..4 => DMatrix::from_row_slice(1, 2, &[1.0, 1.0]),
                4..8 => DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
                8..12 => DMatrix::from_row_slice(1, 2, &[0.0, 1.0]),
                _ => DMatrix::zeros(0, 2),
            })
            .collect();
        System::new(a, c, DVector::from_vec(vec![1.0, -1.0])).expect("system")
    } else {
        // Three unstable modes and a stable one (diagonal: the modes are the coordinates).
        // Sensors see all modes, or some: their neighbours and the others run consensus on
        // one, two or three modes.
        let a = DMatrix::from_diagonal(&DVector::from_vec(vec![1.02, -1.01, 1.005, 0.5]));
        let c = (0..nodes)
            .map(|i| match i {
                0..4 => DMatrix::from_row_slice(1, 4, &[1.0, 1.0, 1.0, 1.0]),
                4..7 => DMatrix::from_row_slice(1, 4, &[1.0, 0.0, 0.0, 0.0]),
                7..10 => DMatrix::from_row_slice(1, 4, &[1.0, 1.0, 0.0, 0.0]),
                10..13 => DMatrix::from_row_slice(1, 4, &[0.0, 1.0, 1.0, 0.0]),
                _ => DMatrix::zeros(0, 4),
            })
            .collect();
        System::new(a, c, DVector::from_vec(vec![1.0, -1.0, 0.5, 2.0])).expect("system")
    };
    Scenario {
        name: "reference".into(),
        system,
        graph: Graph::random_robust(nodes, 7, 13, extra_p, false, 5).expect("graph"),
        f: 1,
        rule,
        m: rule.default_m().max(2),
        channel,
        adversaries,
        rounds: 60,
        seed: 3,
        allow_non_f_local: true,
        tolerance: 1e-6,
        observer: Default::default(),
        weights: Default::default(),
    }
}

/// A message as a node process would decode it.
#[derive(Clone, Debug)]
enum Msg {
    Estimate { stamp: u64, values: Vec<f64> },
    Undecodable,
}

enum Member {
    Regular(Box<NodeState>),
    Compromised(Box<Adversary>),
}

/// The digest, the link counts and the node counters of a run.
type Run = (String, Vec<((usize, usize), LinkCounts)>, Vec<NodeStats>);

/// The run, driven through `ReceiverShim::round` and the `step` functions only.
fn reference(sc: &Scenario, design: &Design) -> Run {
    let nodes = sc.graph.len();
    let n = sc.system.dim();
    let mut members: Vec<Member> = (0..nodes)
        .map(|i| match sc.adversaries.iter().find(|(a, _)| *a == i) {
            Some((_, s)) => Member::Compromised(Box::new(
                Adversary::new(
                    design.plans[i].clone(),
                    s.clone(),
                    sc.graph.out_neighbours(i).to_vec(),
                    &sc.system,
                    sc.seed,
                    sc.channel,
                )
                .expect("adversary"),
            )),
            None => Member::Regular(Box::new(NodeState::new(design.plans[i].clone()))),
        })
        .collect();
    let mut shims: Vec<ReceiverShim<Msg>> = (0..nodes)
        .map(|i| ReceiverShim::new(sc.channel, sc.seed, i, sc.graph.in_neighbours(i)))
        .collect();
    let mut plant = Plant::seeded(&sc.system, sc.seed);
    let mut digest = TraceDigest::new();
    let (mut z, mut y, mut out, mut delivered) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for k in 0..sc.rounds {
        let estimates: Vec<f64> = members
            .iter()
            .flat_map(|m| match m {
                Member::Regular(s) => s.estimate().to_vec(),
                Member::Compromised(a) => a.shadow_estimate().to_vec(),
            })
            .collect();
        plant.modal_state(&mut z);
        digest.feed(&estimates, &design.regular);
        // What every adversary sends this round, by recipient.
        let view = View {
            round: k,
            z: &z,
            estimates: &estimates,
            regular: &design.regular,
            plans: &design.plans,
        };
        let mut forged: Vec<Option<Vec<(usize, Forged)>>> = vec![None; nodes];
        for m in members.iter_mut() {
            if let Member::Compromised(a) = m {
                a.act(&view, &mut out);
                forged[a.id()] = Some(std::mem::take(&mut out));
            }
        }
        for (to, m) in members.iter_mut().enumerate() {
            let senders: Vec<usize> = shims[to].senders().collect();
            delivered.clear();
            shims[to].round(
                k,
                |idx| {
                    let from = senders[idx];
                    match &forged[from] {
                        None => Some(Msg::Estimate {
                            stamp: k,
                            values: estimates[from * n..(from + 1) * n].to_vec(),
                        }),
                        Some(msgs) => msgs.iter().find(|(r, _)| *r == to).map(|(_, f)| match f {
                            Forged::Estimate { stamp, values } => Msg::Estimate {
                                stamp: *stamp,
                                values: values.clone(),
                            },
                            Forged::Undecodable => Msg::Undecodable,
                        }),
                    }
                },
                &mut delivered,
            );
            let inbox: Vec<Incoming<'_>> = delivered
                .iter()
                .map(|(from, _, msg)| Incoming {
                    from: *from,
                    payload: match msg {
                        Msg::Estimate { stamp, values } => Payload::Estimate {
                            stamp: *stamp,
                            values,
                        },
                        Msg::Undecodable => Payload::Undecodable,
                    },
                })
                .collect();
            plant.measure(to, &mut y);
            match m {
                Member::Regular(s) => s.step(k, &y, &inbox).expect("step"),
                Member::Compromised(a) => {
                    let fake = a.measurement(&y);
                    a.step(k, &fake, &inbox).expect("adversary step");
                }
            }
        }
        plant.advance();
    }
    let links = shims
        .iter()
        .enumerate()
        .flat_map(|(to, s)| s.counts().into_iter().map(move |(from, c)| ((from, to), c)))
        .collect();
    let stats = members
        .iter()
        .map(|m| match m {
            Member::Regular(s) => *s.stats(),
            Member::Compromised(_) => NodeStats::default(),
        })
        .collect();
    (digest.hex(), links, stats)
}

/// The engine's run of `sc` against the reference driver's: digest, link counts, counters.
fn assert_engine_matches(sc: &Scenario, label: &str) {
    let design = Design::new(sc).expect("design");
    let (want, links, stats) = reference(sc, &design);
    let mut digest = TraceDigest::new();
    let (outcome, batched) =
        simulate_engine(sc, &design, &mut digest, 1, Engine::Batch).expect("simulate");
    let expected = sc.graph.len() - sc.adversaries.len();
    assert_eq!(batched, expected, "{label}: nodes the engine took");
    assert_eq!(digest.hex(), want, "{label}: digest");
    assert_eq!(outcome.links, links, "{label}: link counts");
    assert_eq!(outcome.node_stats, stats, "{label}: node counters");
}

/// The engine's cases the main test's scenarios do not reach: delaying channels whose window
/// (`T + 1`) is longer than 16 (the delay channel's arrivals then stored one link at a time,
/// not a row at a time), and neighbourhoods of more than the 32 values a trimmed mean takes
/// in its lanes (those nodes' values then gathered from the memory one node at a time).
#[test]
fn the_engine_gives_the_reference_bits_on_long_windows_and_wide_neighbourhoods() {
    let adversaries = || {
        vec![
            (20, Strategy::FreshStale { age: 5 }),
            (45, Strategy::TwoFaced { offset: 1.0 }),
        ]
    };
    for channel in [
        ChannelModel::Delay { t: 17 },
        ChannelModel::ErasureDelay { e: 0.4, t: 20 },
    ] {
        for two_modes in [false, true] {
            let sc = scenario(channel, Rule::SwLfse, adversaries(), two_modes);
            assert_engine_matches(&sc, &format!("{channel}, two modes: {two_modes}"));
        }
    }
    for channel in [
        ChannelModel::Erasure { p: 0.2 },
        ChannelModel::Delay { t: 3 },
    ] {
        for rule in [Rule::ErasureLfse, Rule::SwLfse] {
            let sc = scenario_on(channel, rule, adversaries(), true, 0.6);
            let design = Design::new(&sc).expect("design");
            let widest = design.plans.iter().flat_map(|p| &p.consensus);
            let widest = widest.map(|c| c.neighbours.len()).max().unwrap_or(0);
            assert!(widest > 32, "the widest neighbourhood has {widest} nodes");
            assert_engine_matches(&sc, &format!("{channel}, {rule}, wide"));
        }
    }
}

#[test]
fn the_simulator_gives_the_bits_of_the_shim_and_step_driver() {
    let channels = [
        ChannelModel::Perfect,
        ChannelModel::Erasure { p: 0.2 },
        ChannelModel::Delay { t: 3 },
        ChannelModel::ErasureDelay { e: 0.3, t: 2 },
        ChannelModel::Schedule(Schedule::Random {
            t: 3,
            up_probability: 0.5,
        }),
        ChannelModel::Schedule(Schedule::Periodic { t: 2 }),
    ];
    let families = [
        vec![(20, Strategy::Silent), (45, Strategy::Crash { at: 25 })],
        vec![
            (20, Strategy::FutureStamp { ahead: 2 }),
            (
                45,
                Strategy::Garbage {
                    kind: GarbageKind::Mixed,
                },
            ),
        ],
        vec![
            (20, Strategy::TwoFaced { offset: 1.0 }),
            (45, Strategy::Stealthy { side: Side::High }),
        ],
        vec![
            (20, Strategy::Random { scale: 1.0 }),
            (45, Strategy::FreshStale { age: 2 }),
        ],
        // Values whose rescaling overflows (a kept `f64::MAX` rescaled by `|lambda| > 1`
        // counts as 0): the engine's branch-free gather must fall back slot by slot.
        vec![
            (20, Strategy::Constant { value: f64::MAX }),
            (45, Strategy::AncientStamp { offset: 1.0 }),
        ],
    ];
    let mut modes_seen = [false; 4];
    for (c, (channel, two_modes)) in channels
        .into_iter()
        .flat_map(|ch| [(ch, false), (ch, true)])
        .enumerate()
    {
        for (r, rule) in Rule::ALL.into_iter().enumerate() {
            // Every pair of channel and rule, each with one adversary family in turn (and
            // every family with every channel), on both systems.
            let adversaries = families[(c + r) % families.len()].clone();
            let sc = scenario(channel, rule, adversaries, two_modes);
            let design = Design::new(&sc).expect("design");
            for p in &design.plans {
                modes_seen[p.consensus.len().min(3)] = true;
            }
            let (want, links, stats) = reference(&sc, &design);
            // Both implementations of a regular node's round: the network-wide engine
            // (`simulate`'s default, for every regular node of this scenario) and
            // `NodeState` for every node.
            for engine in [Engine::Batch, Engine::NodeState] {
                let mut digest = TraceDigest::new();
                let (outcome, batched) =
                    simulate_engine(&sc, &design, &mut digest, 1, engine).expect("simulate");
                let label = format!(
                    "{channel}, {rule}, {engine:?}, {:?}, two modes: {two_modes}",
                    sc.adversaries
                );
                let expected = match engine {
                    Engine::Batch => sc.graph.len() - sc.adversaries.len(),
                    Engine::NodeState => 0,
                };
                assert_eq!(batched, expected, "{label}: nodes the engine took");
                assert_eq!(digest.hex(), want, "{label}: digest");
                assert_eq!(outcome.links.len(), links.len(), "{label}: links");
                if let Some((a, b)) = outcome.links.iter().zip(&links).find(|(a, b)| a != b) {
                    panic!("{label}: link counts {a:?}, the reference {b:?}");
                }
                assert_eq!(outcome.node_stats, stats, "{label}: node counters");
            }
        }
    }
    assert!(
        modes_seen[1] && modes_seen[2] && modes_seen[3],
        "nodes with one, two and three consensus modes: {modes_seen:?}"
    );
}
