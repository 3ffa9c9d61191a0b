//! Simulator throughput: 1,000 nodes, in-degree about 10, two consensus modes, 1,000 rounds,
//! one thread; then the scaling curve (100 to 10,000 nodes, in-degree 20, 1 and 2 threads).
//!
//! `cargo bench -p secest --bench simulator` (add `-- --quick` for one repetition,
//! `-- --only TEXT` for the cases whose label contains TEXT, `scaling` for the curve alone,
//! `--nodes N` for one point of the curve, `--rounds R` for shorter runs under a profiler).
//! Prints the best of five wall-clock runs per channel model (three per point of the curve).
//! Every run feeds the trace digest (XXH3-128 over every round's estimates), as `simulate` and
//! `run` do, and prints its first 12 hex digits; the curve checks that 1 and 2 threads give
//! the same digest.

use secest::adversary::Strategy;
use secest::channel::{ChannelModel, Schedule};
use secest::graph::Graph;
use secest::model::System;
use secest::nalgebra::{DMatrix, DVector};
use secest::rules::Rule;
use secest::sim::{simulate, simulate_threads, Design, Scenario};
use secest::trace::TraceDigest;
use std::time::Instant;

fn scenario(channel: ChannelModel, rule: Rule) -> Scenario {
    sized(1000, 10, 12, channel, rule)
}

/// `--rounds R` (default 1,000).
fn rounds() -> u64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == "--rounds")
        .and_then(|i| args.get(i + 1))
        .map_or(1000, |v| v.parse().expect("--rounds R"))
}

/// `nodes` nodes, in-degree `degree` (a random strongly `degree`-robust graph), the first
/// `roots` nodes measure, two adversaries.
fn sized(nodes: usize, degree: usize, roots: usize, channel: ChannelModel, rule: Rule) -> Scenario {
    let a = DMatrix::from_row_slice(3, 3, &[1.02, 0.1, 0.0, 0.0, -1.01, 0.1, 0.0, 0.0, 0.5]);
    let c = (0..nodes)
        .map(|i| {
            if i < roots {
                DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 1.0])
            } else {
                DMatrix::zeros(0, 3)
            }
        })
        .collect();
    let system = System::new(a, c, DVector::from_vec(vec![1.0, -1.0, 0.5])).expect("valid system");
    let graph = Graph::random_robust(nodes, degree, roots, 0.0, false, 1).expect("valid graph");
    Scenario {
        name: "bench".into(),
        system,
        graph,
        f: 3,
        rule,
        m: rule.default_m().max(2),
        channel,
        adversaries: vec![
            (nodes / 2, Strategy::Random { scale: 1.0 }),
            (nodes * 9 / 10, Strategy::TwoFaced { offset: 1.0 }),
        ],
        rounds: rounds(),
        seed: 7,
        allow_non_f_local: false,
        tolerance: 1e-6,
        observer: Default::default(),
        weights: Default::default(),
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let reps = if quick { 1 } else { 5 };
    let args: Vec<String> = std::env::args().collect();
    let only = args
        .iter()
        .position(|a| a == "--only")
        .and_then(|i| args.get(i + 1))
        .cloned();
    let cases = [
        ("perfect, sw-lfse", ChannelModel::Perfect, Rule::SwLfse),
        (
            "erasure p=0.1, erasure-lfse",
            ChannelModel::Erasure { p: 0.1 },
            Rule::ErasureLfse,
        ),
        (
            "schedule random T=3, sw-lfse",
            ChannelModel::Schedule(Schedule::Random {
                t: 3,
                up_probability: 0.5,
            }),
            Rule::SwLfse,
        ),
        (
            "delay T=3, sw-lfse",
            ChannelModel::Delay { t: 3 },
            Rule::SwLfse,
        ),
        (
            "erasure-delay e=0.3 T=3, sw-lfse",
            ChannelModel::ErasureDelay { e: 0.3, t: 3 },
            Rule::SwLfse,
        ),
    ];
    println!(
        "simulator: 1000 nodes, in-degree 10, 2 consensus modes, {} rounds, one thread, best of {reps}",
        rounds()
    );
    for (label, channel, rule) in cases {
        if only.as_ref().is_some_and(|o| !label.contains(o.as_str())) {
            continue;
        }
        let sc = scenario(channel, rule);
        let design = Design::new(&sc).expect("design");
        assert_eq!(design.medags.len(), 2, "two consensus modes");
        let mut best = f64::INFINITY;
        let mut digest = String::new();
        for _ in 0..reps {
            let mut d = TraceDigest::new();
            let t = Instant::now();
            simulate(&sc, &design, &mut d).expect("simulate");
            best = best.min(t.elapsed().as_secs_f64());
            digest = d.hex();
        }
        println!(
            "  {label:34} {best:7.4} s  {:9.0} rounds/s  {:6.1} M node-rounds/s  digest {}",
            sc.rounds as f64 / best,
            sc.rounds as f64 * sc.graph.len() as f64 / best / 1e6,
            &digest[..12]
        );
    }
    if only
        .as_ref()
        .is_some_and(|o| !"scaling".contains(o.as_str()))
    {
        return;
    }
    let reps = if quick { 1 } else { 3 };
    println!(
        "scaling: in-degree 20, 2 consensus modes, perfect channel, sw-lfse, {} rounds, best of {reps}",
        rounds()
    );
    println!(
        "  {:>6}  {:>9} {:>11}  {:>9} {:>11}  {:>7}",
        "nodes", "1 thread", "M n-r/s", "2 threads", "M n-r/s", "speedup"
    );
    // `--nodes N`: that point of the curve alone.
    let sizes: Vec<usize> = match args
        .iter()
        .position(|a| a == "--nodes")
        .and_then(|i| args.get(i + 1))
    {
        Some(v) => vec![v.parse().expect("--nodes N")],
        None => vec![100, 300, 1000, 3000, 10_000],
    };
    // `--threads T`: that thread count alone (for a profiler).
    let thread_only: Option<usize> = args
        .iter()
        .position(|a| a == "--threads")
        .and_then(|i| args.get(i + 1))
        .map(|v| v.parse().expect("--threads 1|2"));
    for nodes in sizes {
        let sc = sized(nodes, 20, 24, ChannelModel::Perfect, Rule::SwLfse);
        let design = Design::new(&sc).expect("design");
        let mut row = Vec::new();
        let mut digests = Vec::new();
        for threads in [1, 2] {
            if thread_only.is_some_and(|t| t != threads) {
                row.push(f64::NAN);
                continue;
            }
            let mut best = f64::INFINITY;
            for _ in 0..reps {
                let mut d = TraceDigest::new();
                let t = Instant::now();
                simulate_threads(&sc, &design, &mut d, threads).expect("simulate");
                best = best.min(t.elapsed().as_secs_f64());
                digests.push(d.hex());
            }
            row.push(best);
        }
        assert!(
            digests.windows(2).all(|w| w[0] == w[1]),
            "1 and 2 threads give the same digest"
        );
        let node_rounds = (nodes as u64 * sc.rounds) as f64;
        println!(
            "  {nodes:>6}  {:>7.3} s {:>11.2}  {:>7.3} s {:>11.2}  {:>6.2}x  digest {}",
            row[0],
            node_rounds / row[0] / 1e6,
            row[1],
            node_rounds / row[1] / 1e6,
            row[0] / row[1],
            &digests[0][..12]
        );
    }
}
