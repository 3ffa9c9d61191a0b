//! Memory flat in the number of rounds: the peak resident memory of `orchestrator run` (and
//! of its node processes) and of `orchestrator simulate` for a 20-node marginally stable
//! scenario at 10^4 and 10^6 rounds (`-- --quick`: 10^4 and 10^5), with the ratio of the two.
//!
//! `cargo bench -p secest-tests --bench memory` (a 10^6-round process run takes minutes).
//! The orchestrator's and simulate's peaks are the kernel's `ru_maxrss` of the process
//! (`wait4`); a node's is the largest `VmHWM` read from `/proc` while the run goes on.

use secest_tests::procs;
use std::time::{Duration, Instant};

const SCENARIO: &str = r#"
name = "memory-20"
description = "20 nodes, a marginal mode (lambda = 1) seen by four, f = 1"
seed = 1
rounds = 10000
f = 1

[system]
A = [[1.0, 0.1], [0.0, 0.5]]
x0 = [1.0, -0.5]

[[sensors]]
nodes = [0, 1, 2, 3]
C = [[1.0, 0.0]]

[graph]
kind = "random-robust"
nodes = 20
r = 3
roots = 4
seed = 3

[[adversary]]
nodes = [7]
strategy = "two-faced"
offset = 5.0
"#;

fn vm_hwm_kb(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// Runs the orchestrator with `args`; its peak RSS (KiB), the largest node peak (KiB), the
/// wall time. (Reaped by `wait4`, which gives the peak; not by `Child::wait`.)
#[allow(clippy::zombie_processes)]
fn measure(args: &[String], dir: &std::path::Path) -> (u64, u64, f64) {
    let t = Instant::now();
    let child = std::process::Command::new(procs::orchestrator())
        .args(args)
        .env("SECEST_RUN_DIR", dir.join("runs"))
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("orchestrator");
    let pid = child.id();
    let mut node_peak = 0;
    loop {
        for c in procs::children_of(pid) {
            node_peak = node_peak.max(vm_hwm_kb(c).unwrap_or(0));
        }
        let mut status = 0;
        // SAFETY: an all-zero rusage is a valid value; wait4 fills it for our own child.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: waiting for our own child, without blocking.
        let r = unsafe { libc::wait4(pid as i32, &mut status, libc::WNOHANG, &mut usage) };
        if r == pid as i32 {
            assert!(
                libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0,
                "orchestrator {args:?} failed: {status}"
            );
            return (usage.ru_maxrss as u64, node_peak, t.elapsed().as_secs_f64());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let (short, long) = if quick {
        (10_000u64, 100_000u64)
    } else {
        (10_000, 1_000_000)
    };
    let dir = procs::scratch("memory");
    // Built before anything is timed.
    let _ = procs::orchestrator();
    let file = dir.join("memory-20.toml");
    std::fs::write(&file, SCENARIO).expect("write scenario");
    println!("peak resident memory, 20 nodes, marginal mode: {short} vs {long} rounds");
    for cmd in ["simulate", "run"] {
        let mut rows = Vec::new();
        for rounds in [short, long] {
            let args: Vec<String> = [
                cmd,
                file.to_str().expect("path"),
                "--rounds",
                &rounds.to_string(),
                "-q",
                "--force",
                "--out",
                dir.join(format!("{cmd}-{rounds}")).to_str().expect("path"),
            ]
            .iter()
            .map(|s| s.to_string())
            .collect();
            let (orch, node, wall) = measure(&args, &dir);
            rows.push((rounds, orch, node, wall));
            let nodes = if cmd == "run" {
                format!(", largest node {:.1} MiB", node as f64 / 1024.0)
            } else {
                String::new()
            };
            println!(
                "  {cmd:8} {rounds:>8} rounds: orchestrator {:.1} MiB{nodes} ({wall:.1} s)",
                orch as f64 / 1024.0
            );
        }
        let ratio = rows[1].1 as f64 / rows[0].1 as f64;
        println!(
            "  {cmd}: the orchestrator's peak at {long} rounds is {:.3} x that at {short} ({})",
            ratio,
            if ratio <= 1.10 {
                "within 10 %"
            } else {
                "NOT within 10 %"
            }
        );
        if cmd == "run" {
            let nr = rows[1].2 as f64 / rows[0].2.max(1) as f64;
            println!("  run: the largest node's peak ratio is {nr:.3}");
        }
    }
}
