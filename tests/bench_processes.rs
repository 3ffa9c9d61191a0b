//! Throughput of `orchestrator run` (real processes over iceoryx2) against `simulate` on
//! the same scenario: 10, 20 and 40 node processes, 1,000 rounds.
//!
//! `cargo bench -p secest-tests --bench processes` (add `-- --quick` for one repetition,
//! `-- --nodes 20` for one size). Prints the best of three wall-clock runs; the process
//! figure is the orchestrator's `wall_seconds` (launch excluded, first round to last).

use secest_tests::procs;
use std::time::Instant;

fn scenario(nodes: usize) -> String {
    format!(
        r#"
name = "bench-{nodes}"
description = "process benchmark"
seed = 1
rounds = 1000
f = 1

[system]
A = [[1.02, 0.2, 0.0], [0.0, -1.01, 0.1], [0.0, 0.0, 0.5]]
x0 = [1.0, -2.0, 0.5]

[[sensors]]
nodes = [0, 1, 2, 3]
C = [[1.0, 1.0, 1.0]]

[graph]
kind = "random-robust"
nodes = {nodes}
r = 3
roots = 4
seed = 3

[channel]
model = "erasure-delay"
e = 0.2
T = 2

[[adversary]]
nodes = [5]
strategy = "two-faced"
offset = 5.0
"#
    )
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "--quick");
    let only: Option<usize> = args
        .iter()
        .position(|a| a == "--nodes")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok());
    let reps = if quick { 1 } else { 3 };
    let orch = procs::orchestrator();
    println!("orchestrator run vs simulate: 1000 rounds, erasure-delay channel, one adversary, best of {reps}");
    for nodes in [10usize, 20, 40] {
        if only.is_some_and(|o| o != nodes) {
            continue;
        }
        let dir = procs::scratch(&format!("bench{nodes}"));
        let file = dir.join("bench.toml");
        std::fs::write(&file, scenario(nodes)).expect("write scenario");
        let text = scenario(nodes);
        let sc = scenario::parse(&text, "bench").expect("scenario").scenario;
        let mut sim_best = f64::INFINITY;
        for _ in 0..reps {
            let t = Instant::now();
            let _ = secest_tests::run(sc.clone());
            sim_best = sim_best.min(t.elapsed().as_secs_f64());
        }
        let mut proc_best = f64::INFINITY;
        let mut total_best = f64::INFINITY;
        for _ in 0..reps {
            let t = Instant::now();
            let out = dir.join("out");
            let st = std::process::Command::new(&orch)
                .args([
                    "run",
                    file.to_str().unwrap(),
                    "--quiet",
                    "--out",
                    out.to_str().unwrap(),
                ])
                .env("SECEST_RUN_DIR", dir.join("runs"))
                .stdout(std::process::Stdio::null())
                .status()
                .expect("orchestrator run");
            total_best = total_best.min(t.elapsed().as_secs_f64());
            assert!(st.success(), "orchestrator run failed");
            let s: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                    .unwrap();
            proc_best = proc_best.min(s["wall_seconds"].as_f64().unwrap_or(f64::NAN));
        }
        println!(
            "  {nodes:3} node processes: run {:7.0} rounds/s ({proc_best:.3} s; {total_best:.3} s with launch)   simulate {:8.0} rounds/s ({sim_best:.4} s)",
            1000.0 / proc_best,
            1000.0 / sim_best
        );
    }
}
