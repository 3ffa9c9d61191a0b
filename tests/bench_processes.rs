//! Throughput of `orchestrator run` (real processes over iceoryx2) against `simulate` on
//! the same scenario: 10, 20 and 40 node processes, 1,000 rounds.
//!
//! `cargo bench -p secest-tests --bench processes` (add `-- --quick` for one repetition,
//! `-- --nodes 20` for one size, `-- --rounds N` for longer runs). For each size it prints,
//! from the run's `summary.json` (`processes.timing`), the best of three repetitions and the
//! median:
//!
//! - rounds/s: rounds recorded per second from the first recorded round to the last;
//! - CPU per round: the CPU time (user and system) of every process of the run (orchestrator,
//!   plant, nodes) over the same interval, divided by its rounds: on 2 cores, a run can go at
//!   most `2 / cpu` rounds per second;
//! - launch: from the start of `run` (design phase, processes started, inboxes opened) to
//!   the first recorded round;
//! - `wall_seconds` (the figure the summary has always had: from the processes' start to the
//!   last round) and the whole command's time with its outputs (plots, CSV).
//!
//! Runs live under `/dev/shm` when it exists (the default of `orchestrator run` too): iceoryx2
//! creates a few hundred files per run, and on ext4 that alone takes about a second.

use secest_tests::procs;
use std::time::Instant;

/// One repetition's figures.
#[derive(Clone, Copy)]
struct Rep {
    rounds_per_s: f64,
    cpu_us_per_round: f64,
    launch: f64,
    wall: f64,
    command: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "--quick");
    let value = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .and_then(|s| s.parse::<u64>().ok())
    };
    let only = value("--nodes");
    let rounds = value("--rounds").unwrap_or(1000).max(2);
    let reps = if quick { 1 } else { 3 };
    let orch = procs::orchestrator();
    let shm = std::path::Path::new("/dev/shm");
    println!(
        "orchestrator run vs simulate: {rounds} rounds, erasure-delay channel, one adversary; best of {reps} (median)"
    );
    println!(
        "  nodes   rounds/s        CPU/round          launch     wall_seconds  with outputs   simulate"
    );
    for nodes in [10usize, 20, 40] {
        if only.is_some_and(|o| o != nodes as u64) {
            continue;
        }
        let dir = procs::scratch(&format!("bench{nodes}"));
        let file = dir.join("bench.toml");
        let text = scenario::bench(nodes, rounds);
        std::fs::write(&file, &text).expect("write scenario");
        let runs = if shm.is_dir() {
            // Short: the run directory is limited to 26 bytes.
            shm.join(format!("sb{}", std::process::id()))
        } else {
            dir.join("runs")
        };
        let sc = scenario::parse(&text, "bench").expect("scenario").scenario;
        let mut sim_best = f64::INFINITY;
        for _ in 0..reps {
            let t = Instant::now();
            let _ = secest_tests::run(sc.clone());
            sim_best = sim_best.min(t.elapsed().as_secs_f64());
        }
        let mut all = Vec::new();
        for _ in 0..reps {
            let t = Instant::now();
            let out = dir.join("out");
            let st = std::process::Command::new(&orch)
                .args([
                    "run",
                    file.to_str().expect("path"),
                    "--quiet",
                    "--force",
                    "--out",
                    out.to_str().expect("path"),
                ])
                .env("SECEST_RUN_DIR", &runs)
                .stdout(std::process::Stdio::null())
                .status()
                .expect("orchestrator run");
            let command = t.elapsed().as_secs_f64();
            assert!(st.success(), "orchestrator run failed");
            let s: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(out.join("summary.json")).expect("summary.json"),
            )
            .expect("summary.json parses");
            let t = &s["processes"]["timing"];
            let num = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
            let steps = (rounds - 1) as f64;
            all.push(Rep {
                rounds_per_s: steps / num(&t["rounds_seconds"]),
                cpu_us_per_round: num(&t["rounds_cpu_seconds"]) / steps * 1e6,
                launch: num(&t["launch_seconds"]),
                wall: num(&s["wall_seconds"]),
                command,
            });
        }
        let _ = std::fs::remove_dir_all(&runs);
        let best = all
            .iter()
            .copied()
            .max_by(|a, b| a.rounds_per_s.total_cmp(&b.rounds_per_s))
            .expect("one repetition");
        let med = |f: fn(&Rep) -> f64| median(all.iter().map(f).collect());
        println!(
            "  {nodes:5} {:7.0} ({:6.0})  {:5.0} us ({:5.0} us)  {:.3} s ({:.3})  {:.3} s  {:.3} s   {:8.0} rounds/s",
            best.rounds_per_s,
            med(|r| r.rounds_per_s),
            best.cpu_us_per_round,
            med(|r| r.cpu_us_per_round),
            best.launch,
            med(|r| r.launch),
            best.wall,
            best.command,
            rounds as f64 / sim_best
        );
    }
}
