//! `simulate_threads` gives the same bits for any number of threads: the digest of every
//! round's estimates, every link's counts and every node's counters, on scenarios with
//! adversaries (randomised, two-faced, channel-aware, garbage) and random channels; and so
//! do the simulator's two implementations of a regular node's round (the network-wide
//! engine, `NodeState`) split over threads.

use secest::adversary::{GarbageKind, Strategy};
use secest::channel::{ChannelModel, Schedule};
use secest::graph::Graph;
use secest::model::System;
use secest::nalgebra::{DMatrix, DVector};
use secest::rules::Rule;
use secest::sim::{simulate, simulate_engine, simulate_threads, Design, Engine, Outcome, Scenario};
use secest::trace::TraceDigest;

fn scenario(channel: ChannelModel, rule: Rule) -> Scenario {
    let nodes = 300;
    let a = DMatrix::from_row_slice(3, 3, &[1.02, 0.1, 0.0, 0.0, -1.01, 0.1, 0.0, 0.0, 0.5]);
    let c = (0..nodes)
        .map(|i| {
            if i < 10 {
                DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 1.0])
            } else {
                DMatrix::zeros(0, 3)
            }
        })
        .collect();
    let system = System::new(a, c, DVector::from_vec(vec![1.0, -1.0, 0.5])).expect("system");
    Scenario {
        name: "threads".into(),
        system,
        graph: Graph::random_robust(nodes, 10, 10, 0.0, false, 3).expect("graph"),
        f: 3,
        rule,
        m: rule.default_m().max(2),
        channel,
        adversaries: vec![
            (40, Strategy::Random { scale: 1.0 }),
            (120, Strategy::TwoFaced { offset: 2.0 }),
            (
                200,
                Strategy::Opportunist {
                    offset: 5.0,
                    quorum: 3,
                },
            ),
            (
                260,
                Strategy::Garbage {
                    kind: GarbageKind::Mixed,
                },
            ),
        ],
        rounds: 150,
        seed: 11,
        allow_non_f_local: true,
        tolerance: 1e-6,
        observer: Default::default(),
        weights: Default::default(),
    }
}

fn run(sc: &Scenario, design: &Design, threads: Option<usize>) -> (String, Outcome) {
    let mut digest = TraceDigest::new();
    let outcome = match threads {
        None => simulate(sc, design, &mut digest),
        Some(t) => simulate_threads(sc, design, &mut digest, t),
    }
    .expect("simulate");
    (digest.hex(), outcome)
}

#[test]
fn any_number_of_threads_gives_the_same_bits() {
    for (channel, rule) in [
        (ChannelModel::ErasureDelay { e: 0.3, t: 3 }, Rule::SwLfse),
        (
            ChannelModel::Schedule(Schedule::Random {
                t: 3,
                up_probability: 0.5,
            }),
            Rule::Median,
        ),
        (ChannelModel::Erasure { p: 0.2 }, Rule::ErasureLfse),
        (ChannelModel::Delay { t: 2 }, Rule::Lfse),
    ] {
        let sc = scenario(channel, rule);
        let design = Design::new(&sc).expect("design");
        let (one, base) = run(&sc, &design, None);
        for threads in [1, 2, 3, 7] {
            let (d, o) = run(&sc, &design, Some(threads));
            assert_eq!(d, one, "{channel}, {rule}: digest with {threads} threads");
            assert_eq!(
                o.links, base.links,
                "{channel}: link counts, {threads} threads"
            );
            assert_eq!(o.node_stats, base.node_stats, "{channel}: node counters");
        }
        // Both implementations of a regular node's round, split over threads: the
        // network-wide engine (every regular node here) and `NodeState` alone.
        for (engine, threads) in [(Engine::Batch, 3), (Engine::NodeState, 2)] {
            let mut digest = TraceDigest::new();
            let (o, batched) =
                simulate_engine(&sc, &design, &mut digest, threads, engine).expect("simulate");
            let expected = match engine {
                Engine::Batch => sc.graph.len() - sc.adversaries.len(),
                Engine::NodeState => 0,
            };
            assert_eq!(batched, expected, "{channel}: nodes the engine took");
            assert_eq!(digest.hex(), one, "{channel}, {rule}, {engine:?}: digest");
            assert_eq!(o.links, base.links, "{channel}, {engine:?}: link counts");
            assert_eq!(
                o.node_stats, base.node_stats,
                "{channel}, {engine:?}: counters"
            );
        }
        // The scenario exercises what it should: refusals, drops and late messages.
        let totals = base.channel_totals();
        assert!(
            totals.dropped + totals.delayed > 0,
            "{channel}: a lossy channel"
        );
        assert!(
            base.node_stats
                .iter()
                .any(|s| s.non_finite_values + s.undecodable > 0),
            "{channel}: the garbage adversary's messages were refused"
        );
    }
}
