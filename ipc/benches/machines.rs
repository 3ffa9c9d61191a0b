//! The round protocol's machines alone: every machine of a run (the plant, every node, the
//! recorder) in one process over the simulated transport of `protocol::harness`, no IPC, no
//! system call. What this measures is the machines' own CPU per round (gate, MACs, encoding,
//! buffering, the step, the recorder), which `cargo bench -p secest-tests --bench processes`
//! measures together with iceoryx2, the kernel and the waits.
//!
//! `cargo bench -p secest-ipc --bench machines` (`-- --rounds N`, `-- --nodes N`): the
//! scenario of the process bench (erasure-delay channel, one two-faced adversary), 10, 20
//! and 40 nodes, best of 3 in microseconds per round and per node and round.

use secest_ipc::protocol::harness::{self, Faults};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let value = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .and_then(|s| s.parse::<u64>().ok())
    };
    let rounds = value("--rounds").unwrap_or(5000).max(2);
    let only = value("--nodes");
    println!("the machines in one process: {rounds} rounds, best of 3");
    println!("  nodes   us/round   us/(node round)");
    for nodes in [10usize, 20, 40] {
        if only.is_some_and(|o| o != nodes as u64) {
            continue;
        }
        let text = scenario::bench(nodes, rounds);
        let sc = match scenario::parse(&text, "machines") {
            Ok(p) => p.scenario,
            Err(e) => {
                eprintln!("the bench's scenario: {e}");
                std::process::exit(1);
            }
        };
        let design = match secest::sim::Design::new(&sc) {
            Ok(d) => d,
            Err(e) => {
                eprintln!("the bench's design: {e}");
                std::process::exit(1);
            }
        };
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let t = Instant::now();
            if let Err(e) = harness::run(&sc, &design, 1, &Faults::default()) {
                eprintln!("the harness run: {e}");
                std::process::exit(1);
            }
            best = best.min(t.elapsed().as_secs_f64());
        }
        let per_round = best / rounds as f64 * 1e6;
        println!(
            "  {nodes:5}   {per_round:8.1}   {:8.2}",
            per_round / nodes as f64
        );
    }
}
