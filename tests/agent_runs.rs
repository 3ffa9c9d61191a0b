//! Runs whose hosts' processes are started by agents (issue 11): `orchestrator run --hosts`
//! with `agent = "tcp/IP:PORT"` hosts. Three network namespaces on a bridge
//! (`secest_tests::netns::Hosts`), a `secest-agent` in each with a secret file of its own,
//! the orchestrator in the first. Needs root and `ip` (CI has both); elsewhere every test
//! says "skipped" and passes.
//!
//! - the quickstart through the agents gives `simulate`'s digest, counts and verdict;
//! - `kill -9` of a remote agent mid-run ends the run, naming that host, and so does a host
//!   that drops off the network;
//! - `kill -9` of a node on a remote host is recorded as a crash, and the others finish; a
//!   node that fails there has its stderr and exit reported like a local child's;
//! - `kill -9` of the orchestrator makes every agent kill the run's children and clean up;
//! - an agent that is not there, and a wrong secret, are refused before anything starts.
//!
//! After each: none of the run's processes is left on any host, nothing of the agents' runs
//! in `/dev/shm` or their run directories. Every wait is bounded; nothing asserts a speed.

use secest_tests::netns::{unavailable, Hosts};
use secest_tests::procs::{self, children_of, is_dead, scratch, wait};
use serde_json::Value;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const AGENT_PORT: u16 = 7450;
const BASE_PORT: u16 = 17_400;
/// Generous: the machine is small and shared.
const BOUND: Duration = Duration::from_secs(90);

fn skip() -> bool {
    if let Some(why) = unavailable() {
        eprintln!("skipped: {why}");
        return true;
    }
    false
}

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or(u64::MAX)
}

fn until(what: &str, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + BOUND;
    while !f() {
        assert!(Instant::now() < deadline, "not within {BOUND:?}: {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The quickstart with `rounds` rounds.
fn quickstart(rounds: u64) -> String {
    let base = scenario::embedded("quickstart").unwrap_or_default();
    let text = base.replace("rounds = 300", &format!("rounds = {rounds}"));
    assert_ne!(text, base, "quickstart's rounds moved");
    text
}

/// The quickstart with a plant that stays bounded, so that a run can be as long as a test
/// needs for a kill to land in its middle.
fn long_quickstart(rounds: u64) -> String {
    let text = quickstart(rounds);
    let a = "A = [[1.1, 0.2, 0.0], [0.0, -1.05, 0.1], [0.0, 0.0, 0.5]]";
    assert!(text.contains(a), "quickstart's A moved");
    text.replace(
        a,
        "A = [[0.99, 0.2, 0.0], [0.0, -0.97, 0.1], [0.0, 0.0, 0.5]]",
    )
}

/// A `secest-agent` in one simulated host, with its own secret and run directory; killed
/// when dropped.
struct Agent {
    child: Child,
    secret: PathBuf,
    run_dir: PathBuf,
    log: PathBuf,
}

impl Agent {
    fn start(ns: &Hosts, host: usize, dir: &Path) -> Self {
        Self::start_with(ns, host, dir, AGENT_PORT, &[])
    }

    /// An agent on `port` of host `host`, with `env` (e.g. a fake version).
    fn start_with(ns: &Hosts, host: usize, dir: &Path, port: u16, env: &[(&str, &str)]) -> Self {
        let bin = procs::bin_dir().join("secest-agent");
        let tag = if port == AGENT_PORT {
            format!("{host}")
        } else {
            format!("{host}p{port}")
        };
        let secret = dir.join(format!("s{tag}"));
        let st = Command::new(&bin)
            .arg("keygen")
            .arg(&secret)
            .stdout(Stdio::null())
            .status()
            .expect("secest-agent keygen");
        assert!(st.success(), "keygen");
        // Short: iceoryx2 keeps Unix sockets under the run directory.
        let run_dir = dir.join(format!("a{tag}"));
        let log = dir.join(format!("agent{tag}.log"));
        let addr = format!("tcp/{}:{port}", Hosts::addr_of(host));
        let mut cmd = Command::new(&bin);
        cmd.args(["--listen", &addr, "--secret"])
            .arg(&secret)
            .env("SECEST_RUN_DIR", &run_dir)
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).expect("agent log"));
        let mut child = ns
            .command(host, &mut cmd)
            .spawn()
            .expect("starting the agent");
        let out = child.stdout.take().expect("agent stdout");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = std::io::BufReader::new(out).read_line(&mut line);
            let _ = tx.send(line);
        });
        let line = rx.recv_timeout(BOUND).expect("the agent says it listens");
        assert_eq!(line.trim(), format!("listening on {addr}"));
        Self {
            child,
            secret,
            run_dir,
            log,
        }
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The runs in its run directory.
    fn runs(&self) -> Vec<String> {
        std::fs::read_dir(&self.run_dir)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("sse"))
            .collect()
    }
}

impl Drop for Agent {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The `/dev/shm` entries of runs whose prefix names one of `owners` (a prefix is `sse`, the
/// owner's pid in 8 hex digits, ...: an agent's runs carry the agent's pid, the orchestrator's
/// its own).
fn shm_of(owners: &[u32]) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| {
            n.strip_prefix("sse")
                .and_then(|r| r.get(..8))
                .and_then(|h| u32::from_str_radix(h, 16).ok())
                .is_some_and(|p| owners.contains(&p))
        })
        .collect()
}

/// The three simulated hosts, an agent in each.
struct Setup {
    // Dropped first: the agents are killed before their namespaces go.
    agents: Vec<Agent>,
    ns: Hosts,
    dir: PathBuf,
}

impl Setup {
    fn new() -> Self {
        // The binaries next to the agent: build them (a no-op when fresh).
        let _ = procs::orchestrator();
        let dir = scratch("agents");
        let ns = Hosts::new(3).expect("namespaces");
        let agents = (0..3).map(|i| Agent::start(&ns, i, &dir)).collect();
        Self { agents, ns, dir }
    }

    /// A hosts file: host `i` at its namespace's address, started by its agent when
    /// `agent[i]`, with its own secret (relative to the hosts file); round-robin placement.
    fn hosts_file(&self, plant: &str, agent: [bool; 3]) -> String {
        let mut s = format!("plant = \"{plant}\"\n");
        for (i, a) in self.agents.iter().enumerate() {
            s.push_str(&format!(
                "\n[[host]]\nname = \"h{i}\"\nlisten = \"tcp/{}:{BASE_PORT}\"\n",
                Hosts::addr_of(i)
            ));
            if agent[i] {
                let secret = a.secret.file_name().unwrap().to_string_lossy();
                s.push_str(&format!(
                    "agent = \"tcp/{}:{AGENT_PORT}\"\nsecret = \"{secret}\"\n",
                    Hosts::addr_of(i)
                ));
            }
        }
        s
    }

    /// Starts `orchestrator run` in the first namespace.
    fn start(&self, text: &str, hosts: &str, extra: &[&str]) -> Child {
        let (sc, hf) = (self.dir.join("sc.toml"), self.dir.join("hosts.toml"));
        std::fs::write(&sc, text).expect("writing the scenario");
        std::fs::write(&hf, hosts).expect("writing the hosts file");
        let _ = std::fs::remove_dir_all(self.dir.join("out"));
        let mut cmd = Command::new(procs::orchestrator());
        self.ns.command(0, &mut cmd);
        cmd.arg("run")
            .arg(&sc)
            .arg("--hosts")
            .arg(&hf)
            .arg("--out")
            .arg(self.dir.join("out"))
            .args(["--quiet", "--stall-timeout", "30"])
            .args(extra)
            .env("SECEST_RUN_DIR", self.dir.join("runs"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("starting the orchestrator")
    }

    fn summary(&self) -> Option<Value> {
        let text = std::fs::read_to_string(self.dir.join("out/summary.json")).ok()?;
        Some(serde_json::from_str(&text).expect("summary.json parses"))
    }

    /// Waits until the run has recorded at least 50 rounds (`--status`), with a watchdog.
    fn wait_rounds(&self, child: &mut Child) {
        let status = self.dir.join("status");
        until("the run records 50 rounds", || {
            if let Ok(Some(st)) = child.try_wait() {
                panic!("the run ended before it was under way: {st}");
            }
            std::fs::read_to_string(&status)
                .ok()
                .and_then(|s| s.trim().parse::<u64>().ok())
                .is_some_and(|k| k >= 50)
        });
    }

    /// The run's processes on the agents' hosts (and their keepers), and the orchestrator's
    /// own children; once `expected` of the agents' children are up.
    fn run_processes(&self, orchestrator: u32, expected: usize) -> Vec<u32> {
        let mut all = Vec::new();
        until(&format!("{expected} children of the agents"), || {
            all = self
                .agents
                .iter()
                .flat_map(|a| children_of(a.pid()))
                .filter(|&p| !is_dead(p))
                .collect();
            all.len() >= expected
        });
        all.extend(children_of(orchestrator));
        all
    }

    /// Nothing of the run is left on any host: `pids` are gone, no `/dev/shm` entry of an
    /// agent's run, no run directory in any agent's run directory, no child of any agent.
    fn assert_nothing_left(&self, pids: &[u32]) {
        until("the run's processes are gone", || {
            pids.iter().all(|&p| is_dead(p))
        });
        let agents: Vec<u32> = self.agents.iter().map(Agent::pid).collect();
        until("the agents' runs are out of /dev/shm", || {
            shm_of(&agents).is_empty()
        });
        until("the agents' run directories are empty", || {
            self.agents.iter().all(|a| a.runs().is_empty())
        });
        until("the agents have no children left", || {
            self.agents
                .iter()
                .all(|a| children_of(a.pid()).into_iter().all(is_dead))
        });
    }
}

/// The quickstart with every host's processes started by its agent (the orchestrator is then
/// a host of its own on the first namespace's address): `simulate`'s bits, nothing lost,
/// nothing left on any host.
#[test]
fn the_quickstart_through_agents_gives_simulates_bits() {
    if skip() {
        return;
    }
    let _serial = procs::serial();
    let s = Setup::new();
    let text = quickstart(100);
    let child = s.start(&text, &s.hosts_file("h1", [true; 3]), &[]);
    let orch = child.id();
    let (st, _, err) = wait(child, "quickstart through agents", BOUND);
    assert!(st.success(), "exit {st}\n{err}");
    let summary = s.summary().expect("summary.json");
    let sc = scenario::parse(&text, "quickstart")
        .unwrap_or_else(|e| panic!("{e}"))
        .scenario;
    let sim = secest_tests::run(sc);
    assert_eq!(
        summary["trace_digest"].as_str().unwrap_or_default(),
        sim.digest(),
        "the trace digest differs from simulate's"
    );
    secest_tests::assert_counts_and_verdict("quickstart through agents", &summary, &sim);
    let p = &summary["processes"];
    assert_eq!(u(&p["rounds_completed"]), 100);
    assert_eq!(u(&p["ipc_losses"]), 0, "the transport lost frames");
    assert_eq!(p["leftover_shm"], Value::Array(vec![]), "left behind");
    assert_eq!(p["crashed"], Value::Array(vec![]));
    s.assert_nothing_left(&[]);
    assert!(
        shm_of(&[orch]).is_empty(),
        "the orchestrator's own run is out of /dev/shm"
    );
    for a in &s.agents {
        assert!(a.log().contains("run stopped"), "{}", a.log());
    }
}

/// `kill -9` of the agent of a host mid-run: the run ends, naming that host, with a non-zero
/// exit; the other agents end the run on their hosts, the dead agent's keeper on its host.
#[test]
fn killing_a_remote_agent_ends_the_run_naming_its_host() {
    if skip() {
        return;
    }
    let _serial = procs::serial();
    let mut s = Setup::new();
    let status = s.dir.join("status");
    let status = status.to_str().unwrap().to_string();
    let mut child = s.start(
        &long_quickstart(1_000_000),
        &s.hosts_file("h1", [false, true, true]),
        &["--status", &status],
    );
    s.wait_rounds(&mut child);
    // h1: the plant and nodes 1, 4, 7, 10; h2: nodes 2, 5, 8, 11; a keeper each.
    let pids = s.run_processes(child.id(), 11);
    s.agents[2].child.kill().expect("kill -9 of agent h2");
    let _ = s.agents[2].child.wait();
    let (st, _, err) = wait(child, "the run whose agent was killed", BOUND);
    assert!(
        !st.success(),
        "a run that lost a host exits non-zero\n{err}"
    );
    assert!(
        err.contains("error: host \"h2\"")
            && err.contains("the link is lost")
            && err.contains("ending the run"),
        "the message names the host and the cause:\n{err}"
    );
    let summary = s.summary().expect("summary.json");
    let why = summary["processes"]["aborted"].as_str().unwrap_or_default();
    assert!(why.contains("h2") && why.contains("lost"), "{why}");
    s.assert_nothing_left(&pids);
    // Ended by the orchestrator, not only by its going away.
    assert!(
        s.agents[1].log().contains("run stopped"),
        "the orchestrator stopped the run on h1: {}",
        s.agents[1].log()
    );
}

/// A host that drops off the network mid-run (its interface set down: no FIN, no RST, only
/// silence): after the link's 10 s of silence the orchestrator ends the run naming that host,
/// and the agent there, cut off, ends the run on its host by itself.
#[test]
fn a_host_that_drops_off_the_network_ends_the_run_naming_it() {
    if skip() {
        return;
    }
    let _serial = procs::serial();
    let s = Setup::new();
    let status = s.dir.join("status");
    let status = status.to_str().unwrap().to_string();
    let mut child = s.start(
        &long_quickstart(1_000_000),
        &s.hosts_file("h1", [true; 3]),
        &["--status", &status],
    );
    s.wait_rounds(&mut child);
    let pids = s.run_processes(child.id(), 16);
    let st = Command::new("ip")
        .args(["-n", &s.ns.names[2], "link", "set", "eth0", "down"])
        .status()
        .expect("ip link set down");
    assert!(st.success());
    let (st, _, err) = wait(child, "the run whose host h2 went away", BOUND);
    assert!(!st.success(), "exit {st}\n{err}");
    assert!(
        err.contains("error: host \"h2\"")
            && err.contains("no word from the peer")
            && err.contains("ending the run"),
        "the message names the host and the cause:\n{err}"
    );
    let summary = s.summary().expect("summary.json");
    let why = summary["processes"]["aborted"].as_str().unwrap_or_default();
    assert!(why.contains("h2") && why.contains("no word"), "{why}");
    s.assert_nothing_left(&pids);
    assert!(
        s.agents[2].log().contains("link lost"),
        "{}",
        s.agents[2].log()
    );
}

/// `kill -9` of a node on an agent's host: its death is reported like a local child's, the
/// recorder counts it as crashed, the others finish the run.
#[test]
fn a_node_killed_on_a_remote_host_is_recorded_as_crashed() {
    if skip() {
        return;
    }
    let _serial = procs::serial();
    let s = Setup::new();
    let status = s.dir.join("status");
    let status = status.to_str().unwrap().to_string();
    let rounds = 4_000;
    let mut child = s.start(
        &long_quickstart(rounds),
        &s.hosts_file("h0", [true; 3]),
        &["--status", &status],
    );
    s.wait_rounds(&mut child);
    // h0: the plant and nodes 0, 3, 6, 9; h1: 1, 4, 7, 10; h2: 2, 5, 8, 11; a keeper each.
    let pids = s.run_processes(child.id(), 16);
    let h1 = s.agents[1].pid();
    let victim = children_of(h1)
        .into_iter()
        .find(|&p| {
            std::fs::read_link(format!("/proc/{p}/exe"))
                .is_ok_and(|e| e.to_string_lossy().ends_with("/secest-node"))
        })
        .expect("a node on h1");
    // SAFETY: kill on a pid of this test's run.
    unsafe { libc::kill(victim as i32, libc::SIGKILL) };
    let (st, _, err) = wait(child, "the run with a node killed on h1", BOUND);
    assert!(st.success(), "exit {st}\n{err}");
    let summary = s.summary().expect("summary.json");
    let p = &summary["processes"];
    let crashed = p["crashed"].as_array().cloned().unwrap_or_default();
    assert_eq!(crashed.len(), 1, "{crashed:?}\n{err}");
    let node = u(&crashed[0]["node"]);
    assert!([1, 4, 7, 10].contains(&node), "node {node} is not on h1");
    assert_eq!(summary["per_node"][node as usize]["role"], "crashed");
    assert_eq!(u(&p["rounds_completed"]), rounds, "the others finish");
    assert_eq!(p["aborted"], Value::Null);
    assert_eq!(p["leftover_shm"], Value::Array(vec![]));
    assert!(
        err.contains(&format!("node {node} died")) && err.contains("on host \"h1\""),
        "{err}"
    );
    s.assert_nothing_left(&pids);
}

/// A node that fails on an agent's host (its Zenoh port there is taken): its stderr reaches
/// the orchestrator's, prefixed with the host and the process, and its exit the recorder.
#[test]
fn a_remote_nodes_stderr_and_exit_reach_the_orchestrator() {
    if skip() {
        return;
    }
    let _serial = procs::serial();
    let s = Setup::new();
    // Node 1 is on h1 (round-robin) and listens on BASE_PORT + 1 there.
    let addr = format!("{}:{}", Hosts::addr_of(1), BASE_PORT + 1);
    let (held_tx, held_rx) = std::sync::mpsc::channel();
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let holder = s.ns.run_in(1, move || {
        let l = std::net::TcpListener::bind(&addr).expect("taking node 1's port on h1");
        held_tx.send(()).expect("holder");
        let _ = done_rx.recv_timeout(BOUND);
        drop(l);
    });
    held_rx.recv_timeout(BOUND).expect("the port is taken");
    let child = s.start(&quickstart(60), &s.hosts_file("h0", [true; 3]), &[]);
    let (st, _, err) = wait(child, "a run whose node 1 fails on h1", BOUND);
    let _ = done_tx.send(());
    let _ = holder.join();
    assert!(st.success(), "exit {st}\n{err}");
    assert!(
        err.contains("[h1 node 1] secest-node: zenoh") && err.contains("17401"),
        "node 1's stderr, prefixed:\n{err}"
    );
    assert!(
        err.contains("node 1 died (exit status: 1, on host \"h1\")"),
        "{err}"
    );
    let summary = s.summary().expect("summary.json");
    let crashed = summary["processes"]["crashed"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    assert_eq!(crashed.len(), 1, "{crashed:?}");
    assert_eq!(u(&crashed[0]["node"]), 1);
    assert_eq!(u(&summary["processes"]["rounds_completed"]), 60);
    s.assert_nothing_left(&[]);
}

/// `kill -9` of the orchestrator: each agent sees its session end, kills the run's children
/// and removes the run from its host; the agents live on.
#[test]
fn killing_the_orchestrator_makes_every_agent_clean_up() {
    if skip() {
        return;
    }
    let _serial = procs::serial();
    let s = Setup::new();
    let status = s.dir.join("status");
    let status = status.to_str().unwrap().to_string();
    let mut child = s.start(
        &long_quickstart(1_000_000),
        &s.hosts_file("h2", [true; 3]),
        &["--status", &status],
    );
    s.wait_rounds(&mut child);
    let orch = child.id();
    let pids = s.run_processes(orch, 16);
    child.kill().expect("kill -9 of the orchestrator");
    let _ = child.wait();
    s.assert_nothing_left(&pids);
    for (i, a) in s.agents.iter().enumerate() {
        assert!(
            !is_dead(a.pid()),
            "agent h{i} lives on after the orchestrator's death"
        );
        until(&format!("agent h{i} logs the lost link"), || {
            a.log().contains("link lost")
        });
    }
    // The orchestrator's own part of the run (its host's iceoryx2 segments) is left, as in a
    // one-host run, until the next run on its host sweeps it; that run goes through the same
    // agents.
    assert!(
        !shm_of(&[orch]).is_empty(),
        "a killed orchestrator leaves its own segments"
    );
    let child = s.start(&quickstart(20), &s.hosts_file("h2", [true; 3]), &[]);
    let (st, _, err) = wait(child, "the run after the orchestrator's death", BOUND);
    assert!(st.success(), "exit {st}\n{err}");
    assert!(
        shm_of(&[orch]).is_empty(),
        "the next run swept the killed orchestrator's /dev/shm"
    );
    s.assert_nothing_left(&[]);
}

/// An agent address where nothing listens, an agent that does not share our secret, a
/// secret file that is not there, an agent of another version: each a clear error naming
/// the host, exit 2, nothing started or left on any host.
#[test]
fn an_unreachable_agent_and_a_wrong_secret_are_refused_before_anything_starts() {
    if skip() {
        return;
    }
    let _serial = procs::serial();
    let s = Setup::new();
    let text = quickstart(50);
    // Host h2's agent at a port where nothing listens.
    let hosts = s.hosts_file("h1", [true; 3]).replace(
        &format!("agent = \"tcp/{}:{AGENT_PORT}\"", Hosts::addr_of(2)),
        &format!("agent = \"tcp/{}:{}\"", Hosts::addr_of(2), AGENT_PORT + 1),
    );
    let child = s.start(&text, &hosts, &[]);
    let (st, _, err) = wait(child, "a run with an unreachable agent", BOUND);
    assert_eq!(st.code(), Some(2), "{err}");
    assert!(
        err.contains("host \"h2\"") && err.contains("not reachable"),
        "{err}"
    );
    assert!(s.summary().is_none(), "nothing ran");
    s.assert_nothing_left(&[]);
    // Host h1 given h0's secret.
    let hosts = s
        .hosts_file("h1", [true; 3])
        .replace("secret = \"s1\"", "secret = \"s0\"");
    let child = s.start(&text, &hosts, &[]);
    let (st, _, err) = wait(child, "a run with a wrong secret", BOUND);
    assert_eq!(st.code(), Some(2), "{err}");
    assert!(
        err.contains("host \"h1\"") && err.contains("secret"),
        "{err}"
    );
    assert!(s.summary().is_none(), "nothing ran");
    s.assert_nothing_left(&[]);
    until("agent h1 logs the failed handshake", || {
        s.agents[1].log().contains("handshake failed")
    });
    // A missing secret file: named with the field it came from.
    let hosts = s
        .hosts_file("h1", [true; 3])
        .replace("secret = \"s2\"", "secret = \"nowhere\"");
    let child = s.start(&text, &hosts, &[]);
    let (st, _, err) = wait(child, "a run with a missing secret", BOUND);
    assert_eq!(st.code(), Some(2), "{err}");
    assert!(
        err.contains("host \"h2\": secret") && err.contains("nowhere"),
        "{err}"
    );
    s.assert_nothing_left(&[]);
    // Host h2's agent runs another version of secest: refused, naming both versions.
    let other = Agent::start_with(
        &s.ns,
        2,
        &s.dir,
        AGENT_PORT + 2,
        &[("SECEST_AGENT_FAKE_VERSION", "9.9.9")],
    );
    let hosts = s
        .hosts_file("h1", [true; 3])
        .replace(
            &format!("agent = \"tcp/{}:{AGENT_PORT}\"", Hosts::addr_of(2)),
            &format!("agent = \"tcp/{}:{}\"", Hosts::addr_of(2), AGENT_PORT + 2),
        )
        .replace(
            "secret = \"s2\"",
            &format!("secret = \"s2p{}\"", AGENT_PORT + 2),
        );
    let child = s.start(&text, &hosts, &[]);
    let (st, _, err) = wait(child, "a run with another version on h2", BOUND);
    assert_eq!(st.code(), Some(2), "{err}");
    assert!(
        err.contains("host \"h2\"")
            && err.contains("version mismatch")
            && err.contains("9.9.9")
            && err.contains(env!("CARGO_PKG_VERSION")),
        "{err}"
    );
    s.assert_nothing_left(&[]);
    assert!(other.runs().is_empty());
}
