//! Runs that span hosts (issue 11): `orchestrator run --hosts HOSTS.toml` places the plant
//! and the nodes on hosts; processes on one host talk over iceoryx2, across hosts over Zenoh.
//! The bits must be `simulate`'s whatever the placement.
//!
//! - virtual hosts on loopback (no namespaces, no root): three "hosts" on 127.0.0.1 with
//!   disjoint port ranges, each with its own iceoryx2 prefix, root and doorbells;
//! - three network namespaces on a bridge (needs root and `ip`; skipped, saying so,
//!   elsewhere): the orchestrator runs in the first, the other hosts' processes are started
//!   through `ip netns exec`.
//!
//! Every wait has a watchdog; no test asserts a duration.

use secest_tests::netns::{unavailable, Hosts};
use secest_tests::procs::{self, scratch, wait};
use secest_tests::run;
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or(u64::MAX)
}

/// The quickstart scenario with fewer rounds, and with its channel or adversary replaced.
fn quickstart(rounds: u64, channel: Option<&str>, adversary: Option<&str>) -> String {
    let base = scenario::embedded("quickstart").unwrap_or_default();
    let mut text = base.replace("rounds = 300", &format!("rounds = {rounds}"));
    assert_ne!(text, base, "quickstart's rounds moved");
    if let Some(c) = channel {
        let at = text.find("[channel]").expect("a [channel]");
        let end = text[at..].find("\n\n").map_or(text.len(), |e| at + e);
        text.replace_range(at..end, c);
    }
    if let Some(a) = adversary {
        let at = text.find("[[adversary]]").expect("an [[adversary]]");
        text.truncate(at);
        text.push_str(&format!("[[adversary]]\nnodes = [3]\n{a}\n"));
    }
    text
}

/// One `[[host]]`: name, address, base port, launcher prefix, nodes.
struct HostSpec {
    name: String,
    addr: String,
    base: u16,
    exec: Vec<String>,
}

fn hosts_file(hosts: &[HostSpec], plant: &str) -> String {
    let mut s = format!("plant = \"{plant}\"\n");
    for h in hosts {
        s.push_str(&format!(
            "\n[[host]]\nname = \"{}\"\nlisten = \"tcp/{}:{}\"\n",
            h.name, h.addr, h.base
        ));
        if !h.exec.is_empty() {
            let q: Vec<String> = h.exec.iter().map(|a| format!("\"{a}\"")).collect();
            s.push_str(&format!("exec = [{}]\n", q.join(", ")));
        }
    }
    s
}

/// The run's summary against the in-process run of the same text: digest, channel counts,
/// verdict; and nothing lost, nothing left.
fn assert_same_as_simulate(what: &str, text: &str, summary: &Value) {
    let sc = scenario::parse(text, what)
        .unwrap_or_else(|e| panic!("{e}"))
        .scenario;
    let sim = run(sc);
    assert_eq!(
        summary["trace_digest"].as_str().unwrap_or_default(),
        sim.digest(),
        "{what}: the trace digest differs from simulate's"
    );
    secest_tests::assert_counts_and_verdict(what, summary, &sim);
    let p = &summary["processes"];
    assert_eq!(u(&p["rounds_completed"]), sim.trace.rounds as u64, "{what}");
    assert_eq!(u(&p["ipc_losses"]), 0, "{what}: the transport lost frames");
    assert_eq!(
        p["leftover_shm"],
        Value::Array(vec![]),
        "{what}: shared memory left behind"
    );
}

/// Ports for this test process: a range of 1,000 from its pid, so that concurrent test
/// processes (other worktrees on one machine) rarely collide; all below 32,768, where the
/// kernel's ephemeral ports begin (`/proc/sys/net/ipv4/ip_local_port_range`): a listening
/// port inside that range can already be held by some outgoing connection (seen: "Address
/// already in use", a node dead at round 0).
fn base_port() -> u16 {
    20_000 + (std::process::id() % 12) as u16 * 1_000
}

/// Writes the scenario and the hosts file into `dir` and runs `orchestrator run` there
/// through `cmd` (the orchestrator binary, perhaps inside a namespace).
fn run_hosts(
    mut cmd: Command,
    dir: &Path,
    what: &str,
    text: &str,
    hosts: &str,
) -> (std::process::ExitStatus, Value, String) {
    let (sc, hf, out) = (dir.join("sc.toml"), dir.join("hosts.toml"), dir.join("out"));
    std::fs::write(&sc, text).expect("writing the scenario");
    std::fs::write(&hf, hosts).expect("writing the hosts file");
    let child = cmd
        .arg("run")
        .arg(&sc)
        .arg("--hosts")
        .arg(&hf)
        .arg("--out")
        .arg(&out)
        .args(["--quiet", "--stall-timeout", "30"])
        .env("SECEST_RUN_DIR", dir.join("runs"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting the orchestrator");
    let (st, _, err) = wait(child, what, Duration::from_secs(180));
    let summary = std::fs::read_to_string(out.join("summary.json"))
        .unwrap_or_else(|e| panic!("{what}: no summary.json ({e}); exit {st}; stderr:\n{err}"));
    (
        st,
        serde_json::from_str(&summary).expect("summary.json parses"),
        err,
    )
}

/// Three virtual hosts on loopback: the nodes round-robin, the plant on the second host, the
/// orchestrator on the first; every link between hosts goes over Zenoh.
#[test]
fn virtual_hosts_on_loopback_give_simulates_bits() {
    let _serial = procs::serial();
    let text = quickstart(120, None, None);
    let base = base_port();
    let hosts: Vec<HostSpec> = (0..3)
        .map(|i| HostSpec {
            name: format!("v{i}"),
            addr: "127.0.0.1".into(),
            base: base + 20 * i as u16,
            exec: Vec::new(),
        })
        .collect();
    let dir = scratch("loopback");
    let what = "quickstart on three loopback hosts";
    // Set but empty counts as unset (Zenoh itself panics on an empty one).
    let mut cmd = Command::new(procs::orchestrator());
    cmd.env("ZENOH_RUNTIME", "");
    let (st, summary, err) = run_hosts(cmd, &dir, what, &text, &hosts_file(&hosts, "v1"));
    assert!(st.success(), "{what}: exit {st}\n{err}");
    assert_same_as_simulate(what, &text, &summary);
}

/// Two runs that span hosts at the same time, on the same loopback "hosts" (other base
/// ports): each gets `simulate`'s bits, nothing lost. (That their keys are apart even when
/// their sessions are connected is `secest_ipc::net`'s unit test.)
#[test]
fn two_concurrent_multihost_runs_do_not_disturb_each_other() {
    let _serial = procs::serial();
    let texts = [
        quickstart(80, None, None),
        quickstart(80, None, Some("strategy = \"bias\"\noffset = 3.0")),
    ];
    let mut running = Vec::new();
    for (r, text) in texts.iter().enumerate() {
        let base = base_port() + 100 + 100 * r as u16;
        let hosts: Vec<HostSpec> = (0..2)
            .map(|i| HostSpec {
                name: format!("v{i}"),
                addr: "127.0.0.1".into(),
                base: base + 20 * i as u16,
                exec: Vec::new(),
            })
            .collect();
        let dir = scratch("concurrent");
        let hosts = hosts_file(&hosts, "v1");
        let text = text.clone();
        running.push(std::thread::spawn(move || {
            let what = format!("concurrent run {r}");
            let (st, summary, err) = run_hosts(
                Command::new(procs::orchestrator()),
                &dir,
                &what,
                &text,
                &hosts,
            );
            assert!(st.success(), "{what}: exit {st}\n{err}");
            assert_same_as_simulate(&what, &text, &summary);
        }));
    }
    for t in running {
        if let Err(e) = t.join() {
            std::panic::resume_unwind(e);
        }
    }
}

/// A host whose launcher exits at once (a mistyped netns in `exec`, here `false`): its nodes
/// are dead at start-up, reported at round 0 as any such death (docs/runtime.md), and the
/// run ends with its summary. When the launcher's exit won the race with the launch spec's
/// write, the pipe's SIGPIPE killed the orchestrator without a word (exit 141), three times
/// in three with `ip netns exec nosuchns`.
#[test]
fn a_launcher_that_exits_at_once_leaves_its_nodes_dead_not_the_orchestrator() {
    let _serial = procs::serial();
    let text = quickstart(20, None, None);
    let base = base_port() + 600;
    let hosts: Vec<HostSpec> = (0..2)
        .map(|i| HostSpec {
            name: format!("v{i}"),
            addr: "127.0.0.1".into(),
            base: base + 20 * i as u16,
            exec: if i == 1 {
                vec!["false".into()]
            } else {
                Vec::new()
            },
        })
        .collect();
    for attempt in 0..3 {
        let dir = scratch("launcher-exits");
        let what = format!("a host launched through `false`, attempt {attempt}");
        let (st, summary, err) = run_hosts(
            Command::new(procs::orchestrator()),
            &dir,
            &what,
            &text,
            &hosts_file(&hosts, "v0"),
        );
        assert!(
            st.code().is_some(),
            "{what}: killed by a signal: {st}\n{err}"
        );
        let crashed = &summary["processes"]["crashed"];
        let dead = crashed.as_array().map_or(0, |c| c.len());
        assert!(dead > 0, "{what}: no node reported dead: {crashed}\n{err}");
        assert!(err.contains("died"), "{what}: {err}");
    }
}

/// A bad hosts file is refused before anything starts, naming what is wrong.
#[test]
fn a_bad_hosts_file_is_refused_with_the_reason() {
    let dir = scratch("badhosts");
    let text = quickstart(10, None, None);
    let hosts = "[[host]]\nname = \"a\"\nlisten = \"tcp/127.0.0.1:20000\"\nnodes = [2, 12]\n";
    let (sc, hf) = (dir.join("sc.toml"), dir.join("hosts.toml"));
    std::fs::write(&sc, &text).expect("scenario");
    std::fs::write(&hf, hosts).expect("hosts");
    let out = Command::new(procs::orchestrator())
        .arg("run")
        .arg(&sc)
        .arg("--hosts")
        .arg(&hf)
        .arg("--out")
        .arg(dir.join("out"))
        .env("SECEST_RUN_DIR", dir.join("runs"))
        .output()
        .expect("running the orchestrator");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("node 12 does not exist"), "{err}");
    assert!(!dir.join("out/summary.json").exists());
}

/// Lockstep across three network namespaces on a bridge, for the quickstart, an
/// erasure-delay channel and an adversary family: `simulate`'s bits each time. Needs root
/// and `ip` (CI has both); elsewhere it says so and passes.
#[test]
fn lockstep_across_three_namespaces_gives_simulates_bits() {
    if let Some(why) = unavailable() {
        eprintln!("skipped: {why}");
        return;
    }
    let _serial = procs::serial();
    let ns = Hosts::new(3).expect("namespaces");
    let hosts: Vec<HostSpec> = (0..3)
        .map(|i| HostSpec {
            name: format!("h{i}"),
            addr: Hosts::addr_of(i),
            base: 17_400,
            // The first host runs the orchestrator itself (started in it below).
            exec: if i == 0 { Vec::new() } else { ns.exec(i) },
        })
        .collect();
    let cases = [
        ("quickstart", quickstart(100, None, None), "h2"),
        (
            "erasure-delay",
            quickstart(
                100,
                Some("[channel]\nmodel = \"erasure-delay\"\ne = 0.4\nT = 3"),
                None,
            ),
            "h1",
        ),
        (
            "fresh-stale adversary",
            quickstart(100, None, Some("strategy = \"fresh-stale\"\nage = 8")),
            "h0",
        ),
    ];
    for (what, text, plant) in &cases {
        let dir = scratch("netns");
        let mut cmd = Command::new(procs::orchestrator());
        ns.command(0, &mut cmd);
        let what = format!("{what} across three namespaces");
        let (st, summary, err) = run_hosts(cmd, &dir, &what, text, &hosts_file(&hosts, plant));
        assert!(st.success(), "{what}: exit {st}\n{err}");
        assert_same_as_simulate(&what, text, &summary);
    }
}
