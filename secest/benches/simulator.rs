//! Simulator throughput: 1,000 nodes, in-degree about 10, two consensus modes, 1,000 rounds.
//!
//! `cargo bench -p secest --bench simulator` (add `-- --quick` for one repetition). Prints
//! the best of five wall-clock runs per channel model; one core is used.

use secest::adversary::Strategy;
use secest::channel::{ChannelModel, Schedule};
use secest::graph::Graph;
use secest::model::System;
use secest::nalgebra::{DMatrix, DVector};
use secest::rules::Rule;
use secest::sim::{simulate, Design, Scenario};
use secest::trace::TraceDigest;
use std::time::Instant;

fn scenario(channel: ChannelModel, rule: Rule) -> Scenario {
    let nodes = 1000;
    let a = DMatrix::from_row_slice(3, 3, &[1.02, 0.1, 0.0, 0.0, -1.01, 0.1, 0.0, 0.0, 0.5]);
    let c = (0..nodes)
        .map(|i| {
            if i < 12 {
                DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 1.0])
            } else {
                DMatrix::zeros(0, 3)
            }
        })
        .collect();
    let system = System::new(a, c, DVector::from_vec(vec![1.0, -1.0, 0.5])).expect("valid system");
    let graph = Graph::random_robust(nodes, 10, 12, 0.0, false, 1).expect("valid graph");
    Scenario {
        name: "bench".into(),
        system,
        graph,
        f: 3,
        rule,
        m: rule.default_m().max(2),
        channel,
        adversaries: vec![
            (500, Strategy::Random { scale: 1.0 }),
            (900, Strategy::TwoFaced { offset: 1.0 }),
        ],
        rounds: 1000,
        seed: 7,
        allow_non_f_local: false,
        tolerance: 1e-6,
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
    println!("simulator: 1000 nodes, in-degree 10, 2 consensus modes, 1000 rounds, best of {reps}");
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
            "  {label:34} {best:7.3} s  {:9.0} rounds/s  {:6.1} M node-rounds/s  digest {}",
            sc.rounds as f64 / best,
            sc.rounds as f64 * 1000.0 / best / 1e6,
            &digest[..12]
        );
    }
}
