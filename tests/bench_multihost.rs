//! Throughput of lockstep runs that span hosts: 10 and 20 node processes on one host, and
//! spread over 2 and 3 network namespaces on a bridge (`secest_tests::netns::Hosts`),
//! iceoryx2 within a namespace and Zenoh across. Needs root and `ip` (it says so and does
//! nothing elsewhere).
//!
//! `cargo bench -p secest-tests --bench multihost` (`-- --rounds N`, `-- --reps N`, `-- --nodes
//! 10`). The scenario is `bench_processes.rs`'s (a random robust graph, erasure-delay channel,
//! one two-faced adversary). The orchestrator runs in the first namespace in every case (the
//! one-host case too, without `--hosts`); the nodes go round-robin over the hosts and the plant
//! is on the first. Figures come from the run's `summary.json` (`processes.timing`), as in
//! the processes benchmark: rounds/s from the first recorded round to the last, and the CPU
//! time of every process of the run over the same interval per round.
//!
//! `-- --periods 2,1,0.5` instead measures deadline timing (`--timing deadline --period MS`)
//! at those periods: what the network did (frames on time, late, lost, the loss rate with its
//! 95 % Wilson interval, from `processes.deadline.network`) and the reports the orchestrator
//! recorded without, for 1, 2 and 3 hosts; the smallest period with less than 1 % loss is the
//! figure BENCHMARKS.md asks for. With `-- --frames udp` the hosts file says `frames = "udp"`
//! (node-to-node frames between hosts as best-effort UDP datagrams instead of Zenoh over TCP).
//! `SECEST_BENCH_KEEP=1` keeps each deadline run's output directory (per-link counts) and prints it.

use secest_tests::netns::{unavailable, Hosts};
use secest_tests::procs;
use std::process::{Command, Stdio};

fn hosts_file(ns: &Hosts, hosts: usize, udp: bool) -> String {
    let mut s = String::from(if udp { "frames = \"udp\"\n" } else { "" });
    for i in 0..hosts {
        s.push_str(&format!(
            "[[host]]\nname = \"h{i}\"\nlisten = \"tcp/{}:17400\"\n",
            Hosts::addr_of(i)
        ));
        if i > 0 {
            let q: Vec<String> = ns.exec(i).iter().map(|a| format!("\"{a}\"")).collect();
            s.push_str(&format!("exec = [{}]\n", q.join(", ")));
        }
    }
    s
}

fn main() {
    if let Some(why) = unavailable() {
        println!("skipped: {why}");
        return;
    }
    let args: Vec<String> = std::env::args().collect();
    let value = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .and_then(|s| s.parse::<u64>().ok())
    };
    let rounds = value("--rounds").unwrap_or(1000).max(2);
    let reps = value("--reps").unwrap_or(1).max(1);
    let only = value("--nodes");
    let orch = procs::orchestrator();
    let ns = Hosts::new(3).expect("namespaces");
    let periods: Option<Vec<f64>> = args
        .iter()
        .position(|a| a == "--periods")
        .and_then(|i| args.get(i + 1))
        .map(|s| {
            s.split(',')
                .map(|p| p.parse::<f64>().expect("--periods MS,MS,..."))
                .collect()
        });
    let udp = args
        .iter()
        .position(|a| a == "--frames")
        .and_then(|i| args.get(i + 1))
        .is_some_and(|f| f == "udp");
    if let Some(periods) = periods {
        deadline(&ns, &orch, rounds, only, &periods, udp);
        return;
    }
    println!("lockstep over hosts: {rounds} rounds, erasure-delay channel, one adversary; best of {reps}");
    println!("  nodes  hosts   rounds/s   CPU/round    launch");
    for nodes in [10usize, 20] {
        if only.is_some_and(|o| o != nodes as u64) {
            continue;
        }
        for hosts in [1usize, 2, 3] {
            let dir = procs::scratch(&format!("bmh{nodes}-{hosts}"));
            let file = dir.join("bench.toml");
            std::fs::write(&file, scenario::bench(nodes, rounds)).expect("write scenario");
            let hf = dir.join("hosts.toml");
            std::fs::write(&hf, hosts_file(&ns, hosts, false)).expect("write hosts");
            let mut best: Option<(f64, f64, f64)> = None;
            for _ in 0..reps {
                let out = dir.join("out");
                let mut cmd = Command::new(&orch);
                ns.command(0, &mut cmd);
                cmd.arg("run")
                    .arg(&file)
                    .args(["--quiet", "--force", "--out"])
                    .arg(&out)
                    .env("SECEST_RUN_DIR", dir.join("runs"))
                    .stdout(Stdio::null());
                if hosts > 1 {
                    cmd.arg("--hosts").arg(&hf);
                }
                let st = cmd.status().expect("orchestrator run");
                assert!(
                    st.success(),
                    "orchestrator run failed ({nodes} nodes, {hosts} hosts)"
                );
                let s: serde_json::Value = serde_json::from_str(
                    &std::fs::read_to_string(out.join("summary.json")).expect("summary.json"),
                )
                .expect("summary.json parses");
                let t = &s["processes"]["timing"];
                let num = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
                let steps = (rounds - 1) as f64;
                let rep = (
                    steps / num(&t["rounds_seconds"]),
                    num(&t["rounds_cpu_seconds"]) / steps * 1e6,
                    num(&t["launch_seconds"]),
                );
                if best.is_none_or(|b| rep.0 > b.0) {
                    best = Some(rep);
                }
            }
            if let Some((r, cpu, launch)) = best {
                println!("  {nodes:5}  {hosts:5}  {r:9.0}  {cpu:7.0} us  {launch:.3} s");
            }
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
}

/// `--periods`: deadline timing over 1, 2 and 3 hosts at each period.
fn deadline(
    ns: &Hosts,
    orch: &std::path::Path,
    rounds: u64,
    only: Option<u64>,
    periods: &[f64],
    udp: bool,
) {
    let frames = if udp {
        "UDP datagrams"
    } else {
        "Zenoh over TCP"
    };
    println!("deadline timing over hosts ({frames} between them): {rounds} rounds, erasure-delay channel modelled on top, one adversary, --window 16");
    println!("  nodes  hosts  period     frames     late     lost  loss rate (95 %)        reports missing");
    for nodes in [10usize, 20] {
        if only.is_some_and(|o| o != nodes as u64) {
            continue;
        }
        for hosts in [1usize, 2, 3] {
            for &period in periods {
                let dir = procs::scratch(&format!("bmhd{nodes}-{hosts}"));
                let file = dir.join("bench.toml");
                std::fs::write(&file, scenario::bench(nodes, rounds)).expect("write scenario");
                let hf = dir.join("hosts.toml");
                std::fs::write(&hf, hosts_file(ns, hosts, udp)).expect("write hosts");
                let out = dir.join("out");
                let mut cmd = Command::new(orch);
                ns.command(0, &mut cmd);
                cmd.arg("run")
                    .arg(&file)
                    .args(["--quiet", "--force", "--timing", "deadline", "--period"])
                    .arg(period.to_string())
                    .arg("--out")
                    .arg(&out)
                    .env("SECEST_RUN_DIR", dir.join("runs"))
                    .stdout(Stdio::null());
                if hosts > 1 {
                    cmd.arg("--hosts").arg(&hf);
                }
                let st = cmd.status().expect("orchestrator run");
                let text = std::fs::read_to_string(out.join("summary.json"));
                let Ok(text) = text else {
                    println!("  {nodes:5}  {hosts:5}  {period:4} ms  no summary (exit {st})");
                    continue;
                };
                let s: serde_json::Value =
                    serde_json::from_str(&text).expect("summary.json parses");
                let d = &s["processes"]["deadline"];
                let n = &d["network"];
                let u = |v: &serde_json::Value| v.as_u64().unwrap_or(0);
                let missing: u64 = d["per_node"]
                    .as_array()
                    .map_or(0, |a| a.iter().map(|x| u(&x["missing_reports"])).sum());
                println!(
                    "  {nodes:5}  {hosts:5}  {period:4} ms  {:9}  {:7}  {:7}  {:.4} ({:.4} - {:.4})  {missing:9}{}",
                    u(&n["frames"]),
                    u(&n["late"]),
                    u(&n["lost"]),
                    n["loss_rate"].as_f64().unwrap_or(f64::NAN),
                    n["loss_ci95"][0].as_f64().unwrap_or(f64::NAN),
                    n["loss_ci95"][1].as_f64().unwrap_or(f64::NAN),
                    if st.success() { "" } else { "  (run ended early)" },
                );
                // SECEST_BENCH_KEEP=1 keeps each run's directory (summary, per-link counts).
                if std::env::var_os("SECEST_BENCH_KEEP").is_some() {
                    println!("    kept {}", out.display());
                } else {
                    let _ = std::fs::remove_dir_all(&dir);
                }
            }
        }
    }
}
