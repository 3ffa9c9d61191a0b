//! `orchestrator run`: the scenario as real processes over iceoryx2.
//!
//! Launches one `secest-plant` and one `secest-node` per node (compromised ones run their
//! strategy), hands each its launch spec (scenario, run prefix and root, its own keys) on
//! stdin, records every round (the plant's true state and every node's report), tells the
//! plant how far the run has got (it runs at most `window` rounds ahead) and gives the
//! compromised nodes their omniscient view. A node process that dies is reported and counts
//! as silent from then on; the death of the plant ends the run; Ctrl-C stops it and still
//! writes what it has. Afterwards nothing of the run is left in shared memory.
//!
//! With `--hosts HOSTS.toml` ([`secest_ipc::hosts`]) the plant and the nodes are placed on
//! several hosts: each host gets its own iceoryx2 prefix, run directory and doorbells,
//! processes on one host talk over iceoryx2 and across hosts over Zenoh. A host with an
//! `agent` has its run prepared and its processes started by the agent there
//! ([`secest_agent::Client`]: the launch specs, keys included, cross only its encrypted
//! link), which reports their exits and stderr; the agents are connected before anything is
//! created anywhere, and one that is lost mid-run ends the run. The orchestrator prepares the
//! other hosts' run directories itself ([`hosts::prepare_host`]) and starts their processes
//! directly or through their `exec` prefix (e.g. `ip netns exec NAME`), which is only valid
//! where such hosts share its file system.

use crate::summary::{summarize, Crash, ProcessInfo, ProcessRefusals, RunResult, RunTiming};
use anyhow::{bail, Context, Result};
use rand::RngCore;
use scenario::Loaded;
use secest::sim::Design;
use secest_agent::{AgentError, ChildId, Client, Event, Program, Secret};
use secest_ipc::bus::{run_config, Bus, Layout, Outbox};
use secest_ipc::cleanup;
use secest_ipc::hosts::{self, HostRun, HostsFile};
use secest_ipc::protocol::{self, Recorder, RecorderEvent};
use secest_ipc::wire::{encode, Endpoint, Key, Launch};
use std::cell::Cell;
use std::collections::BTreeMap;
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Options of a process run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Rounds the plant may run ahead of the slowest report.
    pub window: u64,
    /// Fault injection: `kill -9` this process once this round is recorded.
    pub kill_at: Option<(Victim, u64)>,
    /// Launch a forger process that sends frames in this node's name.
    pub forge_as: Option<usize>,
    /// Fail when nothing moves for this long (a watchdog, not a result).
    pub stall_timeout: Duration,
    pub progress_bar: bool,
    /// A file that gets the number of recorded rounds every 50 rounds (for monitors).
    pub status: Option<PathBuf>,
    /// Where the child binaries are (default: next to this executable).
    pub bin_dir: Option<PathBuf>,
    /// What the rows hold: `x[k]` and every estimate too (`state.csv`, `estimates.csv`), and
    /// which rounds have rows (`--rows-every`).
    pub rows: crate::stream::RowOptions,
    /// Where the rows are streamed during the run ([`crate::stream`]).
    pub out: PathBuf,
    /// A hosts file: place the plant and the nodes on several hosts.
    pub hosts: Option<PathBuf>,
    /// `--timing`: lockstep (default) or deadline rounds.
    pub timing: TimingOption,
    /// `--transport-adversary NODE:KIND`: compromised nodes that also misbehave at the
    /// transport level (deadline timing only).
    pub transport_faults: Vec<(usize, protocol::TransportFault)>,
}

/// `--timing lockstep` or `--timing deadline --period MS`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum TimingOption {
    #[default]
    Lockstep,
    Deadline {
        period: Duration,
    },
}

/// `--transport-adversary`: only compromised nodes of the scenario, once each, and only in
/// deadline timing (in lockstep a silent or late process would only stall the run).
fn check_transport_faults(
    sc: &secest::sim::Scenario,
    timing: protocol::Timing,
    window: u64,
    faults: &[(usize, protocol::TransportFault)],
) -> Result<()> {
    if faults.is_empty() {
        return Ok(());
    }
    if timing.period().is_none() {
        anyhow::bail!(
            "--transport-adversary needs --timing deadline: in lockstep a node that is silent \
             or late while alive only stalls its out-neighbours until --stall-timeout"
        );
    }
    let mut seen = std::collections::BTreeSet::new();
    for &(node, fault) in faults {
        if node >= sc.graph.len() {
            anyhow::bail!(
                "--transport-adversary {node}:...: the scenario has nodes 0 to {}",
                sc.graph.len().saturating_sub(1)
            );
        }
        if !sc.adversaries.iter().any(|(a, _)| *a == node) {
            anyhow::bail!(
                "--transport-adversary {node}:...: node {node} is regular in this scenario; \
                 only a compromised node (the scenario's [[adversary]] entries, or --set) can \
                 misbehave at the transport level"
            );
        }
        if !seen.insert(node) {
            anyhow::bail!("--transport-adversary names node {node} twice");
        }
        if let protocol::TransportFault::Late { rounds } = fault {
            anyhow::ensure!(
                rounds <= window,
                "--transport-adversary {node}:late:{rounds}: later than the late window of \
                 {window} rounds (--window), so every frame would expire and node {node} \
                 would only look silent; use late:1 to late:{window}, a larger --window, or \
                 {node}:silent (replay:A sends expired frames beside the fresh ones)"
            );
        }
    }
    Ok(())
}

/// Deadline timing: round 0 begins this long after the launch, so that every process is up
/// by then (a process that is not simply starts late and catches up).
pub const DEADLINE_START: Duration = Duration::from_millis(1500);

impl TimingOption {
    /// The protocol's timing for a run launched now.
    fn protocol(self) -> protocol::Timing {
        match self {
            TimingOption::Lockstep => protocol::Timing::Lockstep,
            TimingOption::Deadline { period } => {
                let epoch = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .unwrap_or_default()
                    + DEADLINE_START;
                protocol::Timing::Deadline {
                    period_ns: u64::try_from(period.as_nanos()).unwrap_or(u64::MAX),
                    epoch_unix_ns: u64::try_from(epoch.as_nanos()).unwrap_or(u64::MAX),
                }
            }
        }
    }
}

/// A process to kill for fault injection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Victim {
    Node(usize),
    Plant,
}

/// Kills and reaps its children when dropped, whatever happened.
struct Children {
    list: Vec<(Endpoint, Child)>,
}

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in &mut self.list {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn bin(dir: &Path, name: &str) -> Result<PathBuf> {
    let p = dir.join(name);
    if !p.exists() {
        bail!(
            "{} not found: build the workspace first (cargo build --release --workspace)",
            p.display()
        );
    }
    Ok(p)
}

/// Zenoh's runtime configuration for the children (its `ZENOH_RUNTIME` syntax).
const ZENOH_RUNTIME: &str = "(rx: (worker_threads: 1), net: (worker_threads: 1))";

/// The `ZENOH_RUNTIME` the children get: the user's, when set and not empty, else ours.
fn zenoh_runtime() -> String {
    std::env::var("ZENOH_RUNTIME")
        .ok()
        .filter(|v| !v.is_empty())
        .unwrap_or_else(|| ZENOH_RUNTIME.to_string())
}

/// How long connecting to an agent may take (each of TCP, handshake, hellos).
const AGENT_CONNECT_TIMEOUT: Duration = Duration::from_secs(10);
/// How long an agent may take to end a run on its host (it retries the removal for 20 s).
const AGENT_STOP_TIMEOUT: Duration = Duration::from_secs(40);

/// One host whose processes its agent starts: the session with the agent and the children
/// started through it.
struct Remote {
    /// The host's index in the plan.
    host: usize,
    name: String,
    client: Option<Client>,
    children: BTreeMap<ChildId, (Endpoint, bool)>,
    /// The link failed: the agent, its host or the network died.
    lost: bool,
}

/// The agents of a run, one session each. Dropping it ends every session (the agents then
/// kill the run's children and remove its resources on their hosts).
#[derive(Default)]
struct Agents {
    list: Vec<Remote>,
}

impl Agents {
    /// Loads the secrets and connects to every agent of the hosts file, in parallel, each
    /// within [`AGENT_CONNECT_TIMEOUT`]: an agent that is not reachable, refuses the secret
    /// or runs another version is an error naming the file, the host and the cause.
    fn connect(hf: &HostsFile) -> Result<Self> {
        let mut pending = Vec::new();
        for (h, host) in hf.hosts.iter().enumerate() {
            let Some(a) = &host.agent else { continue };
            let secret =
                Secret::load(&a.secret).map_err(|e| anyhow::anyhow!("{}: {e}", a.secret_field))?;
            let addr = a.addr.clone();
            let t =
                std::thread::spawn(move || Client::connect(&addr, &secret, AGENT_CONNECT_TIMEOUT));
            pending.push((h, host.name.clone(), t));
        }
        let mut me = Self::default();
        let mut first_err = None;
        for (host, name, t) in pending {
            match t.join() {
                Ok(Ok(c)) => me.list.push(Remote {
                    host,
                    name,
                    client: Some(c),
                    children: BTreeMap::new(),
                    lost: false,
                }),
                Ok(Err(e)) => {
                    first_err.get_or_insert_with(|| format!("{}: host {name:?}: {e}", hf.source()));
                }
                Err(_) => {
                    first_err.get_or_insert_with(|| {
                        format!(
                            "{}: host {name:?}: connecting to its agent failed",
                            hf.source()
                        )
                    });
                }
            }
        }
        match first_err {
            Some(e) => bail!("{e}"),
            None => Ok(me),
        }
    }

    fn at(&mut self, host: usize) -> Option<&mut Remote> {
        self.list.iter_mut().find(|r| r.host == host)
    }

    /// Tells the recorder about the exits the agents reported and forwards their children's
    /// stderr; returns why the run must end when an agent's link failed.
    fn poll(&mut self, rec: &mut Recorder, now: Duration, say: &dyn Fn(String)) -> Option<String> {
        let mut failure = None;
        for r in self.list.iter_mut().filter(|r| !r.lost) {
            let Some(c) = r.client.as_mut() else { continue };
            loop {
                match c.poll_event(Duration::ZERO) {
                    Ok(None) => break,
                    Ok(Some(Event::Exited { id, status })) => {
                        if let Some((who, exited)) = r.children.get_mut(&id) {
                            *exited = true;
                            rec.child_exited(*who, &format!("{status}, on host {:?}", r.name), now);
                        }
                    }
                    Ok(Some(Event::Stderr { id, line })) => {
                        let who = r
                            .children
                            .get(&id)
                            .map_or("?".to_string(), |(e, _)| e.to_string());
                        say(format!("[{} {who}] {line}", r.name));
                    }
                    Err(e) => {
                        r.lost = true;
                        failure.get_or_insert(format!("host {:?}: {e}", r.name));
                        break;
                    }
                }
            }
        }
        failure
    }

    /// Whether every child started through an agent has exited (or its agent is lost).
    fn all_exited(&self) -> bool {
        self.list
            .iter()
            .all(|r| r.lost || r.children.values().all(|(_, exited)| *exited))
    }

    /// `kill -9` of `who` if an agent started it; whether one did.
    fn kill(&mut self, who: Endpoint) -> bool {
        for r in &mut self.list {
            let id = r
                .children
                .iter()
                .find(|(_, (e, _))| *e == who)
                .map(|(id, _)| *id);
            if let (Some(id), Some(c)) = (id, r.client.as_mut()) {
                // A failure shows as a lost link at the next poll.
                let _ = c.kill(id);
                return true;
            }
        }
        false
    }

    /// Ends the run on every agent's host, in parallel: the agents kill what is left, wait
    /// for it and remove the run's resources. Returns what an agent could not remove (as
    /// `host NAME: PATH`); other failures are printed.
    fn stop_all(&mut self) -> Vec<String> {
        let stopping: Vec<_> = self
            .list
            .iter_mut()
            .filter_map(|r| {
                let c = r.client.take()?;
                // A lost link: the agent ends the run itself (or its keeper does).
                (!r.lost).then(|| {
                    let name = r.name.clone();
                    (name, std::thread::spawn(move || c.stop(AGENT_STOP_TIMEOUT)))
                })
            })
            .collect();
        let mut left = Vec::new();
        for (name, t) in stopping {
            match t.join() {
                Ok(Ok(events)) => {
                    for e in events {
                        if let Event::Stderr { line, .. } = e {
                            eprintln!("[{name}] {line}");
                        }
                    }
                }
                Ok(Err(AgentError::Leftovers { leftovers, .. })) => {
                    left.extend(leftovers.into_iter().map(|l| format!("host {name}: {l}")))
                }
                Ok(Err(e)) => eprintln!("warning: ending the run on host {name:?}: {e}"),
                Err(_) => eprintln!("warning: ending the run on host {name:?} failed"),
            }
        }
        left
    }
}

impl Drop for Agents {
    fn drop(&mut self) {
        self.stop_all();
    }
}

impl Remote {
    fn prepare(&mut self, run: u64, nodes: usize) -> Result<secest_agent::Prepared> {
        let name = &self.name;
        let c = self
            .client
            .as_mut()
            .with_context(|| format!("host {name:?}: no session with its agent"))?;
        c.prepare(run, nodes)
            .map_err(|e| anyhow::anyhow!("host {name:?}: preparing the run: {e}"))
    }

    /// Starts `who` through the agent; the launch spec (with the keys) crosses only the
    /// agent's encrypted link.
    fn spawn(
        &mut self,
        who: Endpoint,
        program: Program,
        env: &[(&str, &str)],
        launch: &Launch,
    ) -> Result<()> {
        let name = &self.name;
        let c = self
            .client
            .as_mut()
            .with_context(|| format!("host {name:?}: no session with its agent"))?;
        let mut bytes = encode(launch);
        let r = c.spawn(program, &[], env, &bytes);
        secest_ipc::wire::wipe(&mut bytes);
        let id = r.map_err(|e| anyhow::anyhow!("host {name:?}: starting {who}: {e}"))?;
        self.children.insert(id, (who, false));
        Ok(())
    }
}

/// The environment a child started by an agent gets (the agent clears the rest).
fn agent_env() -> Vec<(String, String)> {
    let mut env = vec![("ZENOH_RUNTIME".to_string(), zenoh_runtime())];
    for k in ["SECEST_FAULT_EXIT", "RUST_BACKTRACE", "RUST_LIB_BACKTRACE"] {
        if let Ok(v) = std::env::var(k) {
            env.push((k.to_string(), v));
        }
    }
    env
}

/// Starts `path args` (through the launcher prefix `exec` when it is not empty) with
/// `launch` on its stdin.
fn spawn(exec: &[String], path: &Path, args: &[&str], launch: &Launch) -> Result<Child> {
    let mut cmd = match exec.split_first() {
        Some((first, rest)) => {
            let mut c = Command::new(first);
            c.args(rest).arg(path);
            c
        }
        None => Command::new(path),
    };
    let shown = if exec.is_empty() {
        path.display().to_string()
    } else {
        format!("{} {}", exec.join(" "), path.display())
    };
    // Zenoh's receive and network runtimes with one worker each (its default is two and
    // one): on 2 cores this measured about 20 % less CPU per round in runs that span hosts
    // (BENCHMARKS.md). A value the user set is left alone; one-host runs open no session.
    // Set but empty counts as unset (Zenoh refuses to start with an empty one), as for
    // SECEST_RUN_DIR.
    cmd.env("ZENOH_RUNTIME", zenoh_runtime());
    let mut child = cmd
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        // Its own process group: a Ctrl-C at the terminal reaches the orchestrator only,
        // which then stops the run in order.
        .process_group(0)
        .spawn()
        .with_context(|| format!("starting {shown}"))?;
    let mut stdin = child.stdin.take().context("child stdin")?;
    let written = write_no_sigpipe(&mut stdin, &encode(launch));
    drop(stdin);
    match written {
        // A child (or its launcher: `exec = ["false"]`, a netns that does not exist) that
        // exited before it read its spec closed the pipe: it is a node dead at start-up,
        // which the run reports at round 0 as it does when the write wins the race
        // (docs/runtime.md), not an orchestrator killed by SIGPIPE.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {}
        r => r.with_context(|| format!("writing the launch spec to {shown}"))?,
    }
    Ok(child)
}

/// `w.write_all(bytes)` with SIGPIPE blocked in this thread, and one it raised taken before
/// the mask is restored: a reader that is gone is an `EPIPE` error here, where the default
/// action (`main` sets it, for `| head`) killed the orchestrator without a word.
fn write_no_sigpipe(w: &mut impl Write, bytes: &[u8]) -> std::io::Result<()> {
    // SAFETY: signal-set operations on local sets, and this thread's own mask; the mask is
    // restored on every path below.
    unsafe {
        let mut pipe: libc::sigset_t = std::mem::zeroed();
        let mut old: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut pipe);
        libc::sigaddset(&mut pipe, libc::SIGPIPE);
        let was_pending = {
            let mut pending: libc::sigset_t = std::mem::zeroed();
            libc::sigpending(&mut pending);
            libc::sigismember(&pending, libc::SIGPIPE) == 1
        };
        libc::pthread_sigmask(libc::SIG_BLOCK, &pipe, &mut old);
        let r = w.write_all(bytes);
        if r.as_ref()
            .is_err_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
            && !was_pending
        {
            // The SIGPIPE this write raised is pending on this thread: take it.
            let zero = libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            };
            while libc::sigtimedwait(&pipe, std::ptr::null_mut(), &zero) == -1
                && std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted
            {
            }
        }
        libc::pthread_sigmask(libc::SIG_SETMASK, &old, std::ptr::null_mut());
        r
    }
}

fn random_key(rng: &mut impl RngCore) -> Key {
    let mut k = [0u8; 32];
    rng.fill_bytes(&mut k);
    k
}

/// What [`check`] found and the run needs: the design, the binaries, the hosts.
pub struct Checked {
    design: Design,
    node_bin: PathBuf,
    plant_bin: PathBuf,
    hosts_file: Option<HostsFile>,
    host_of: Option<Vec<u16>>,
}

/// Everything about `loaded` and `opts` that can be refused before anything is created or
/// written (`--out` included): the design phase, the timing, the transport adversaries, the
/// victims, the binaries, the hosts file.
pub fn check(loaded: &Loaded, opts: &RunOptions) -> Result<Checked> {
    let sc = &loaded.scenario;
    let design = Design::new(sc).with_context(|| format!("{}: design phase", loaded.source))?;
    let nodes = sc.graph.len();
    let window = opts.window.max(1);
    let bin_dir = match &opts.bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()?
            .parent()
            .context("the orchestrator's directory")?
            .to_path_buf(),
    };
    let timing = opts.timing.protocol();
    protocol::check_timing(sc, timing).map_err(anyhow::Error::msg)?;
    check_transport_faults(sc, timing, window, &opts.transport_faults)?;
    if let Some((Victim::Node(v), _)) = opts.kill_at {
        anyhow::ensure!(
            v < sc.graph.len(),
            "--kill-at {v}: the graph has nodes 0..{}",
            sc.graph.len()
        );
    }
    if let Some(victim) = opts.forge_as {
        // (Before anything is started: a run stopped during its processes' start-up is
        // one whose cleanup has the most to do.)
        anyhow::ensure!(
            victim < sc.graph.len(),
            "--forge-as {victim}: the graph has nodes 0..{}",
            sc.graph.len()
        );
    }
    let node_bin = bin(&bin_dir, "secest-node")?;
    let plant_bin = bin(&bin_dir, "secest-plant")?;
    // Where everyone runs: one host, or the hosts file's placement (checked before anything
    // is created).
    let hosts_file = match &opts.hosts {
        Some(p) => {
            anyhow::ensure!(
                opts.forge_as.is_none(),
                "--forge-as cannot be combined with --hosts (the forger speaks iceoryx2 only)"
            );
            Some(HostsFile::load(p).map_err(anyhow::Error::msg)?)
        }
        None => None,
    };
    let host_of = match &hosts_file {
        Some(h) => Some(h.place(nodes).map_err(anyhow::Error::msg)?),
        None => None,
    };
    Ok(Checked {
        design,
        node_bin,
        plant_bin,
        hosts_file,
        host_of,
    })
}

/// Runs `loaded` as processes, as [`check`] passed it; `interrupt` is set by Ctrl-C.
pub fn run_checked(
    loaded: &Loaded,
    opts: &RunOptions,
    checked: Checked,
    interrupt: Arc<AtomicBool>,
) -> Result<RunResult> {
    let began = Instant::now();
    // Before any key is drawn: no same-uid process may read this one's memory.
    secest_ipc::child::not_dumpable();
    let sc = &loaded.scenario;
    let Checked {
        design,
        node_bin,
        plant_bin,
        hosts_file,
        host_of,
    } = checked;
    let nodes = sc.graph.len();
    let window = opts.window.max(1);
    let timing = opts.timing.protocol();

    // Isolation: a fresh prefix and root per run and host; first clean what crashed runs left.
    let base = cleanup::base_dir();
    let mut rng = rand::rng();
    let run_id = rng.next_u64();
    let pid = std::process::id();
    let plan = match (&hosts_file, host_of) {
        (Some(h), Some(of)) => Some(
            h.plan(
                of,
                format!("secest/{run_id:016x}"),
                timing.period().is_some(),
            )
            .map_err(anyhow::Error::msg)?,
        ),
        _ => None,
    };
    // Hosts of the plan: the file's, and the orchestrator's own when the first host runs an
    // agent (`HostsFile::orchestrator_apart`).
    let host_count = plan.as_ref().map_or(1, |p| p.hosts.len());
    // The agents first: one that is not there, refuses our secret or runs another version
    // ends the run before anything is created or started on any host.
    let mut agents = match &hosts_file {
        Some(h) => Agents::connect(h)?,
        None => Agents::default(),
    };
    // Every host's prefix and root: prepared here for the hosts whose processes this
    // orchestrator starts, by the agent (its choice) for the others.
    let mut setups: Vec<HostRun> = Vec::new();
    let mut local_of: Vec<Option<usize>> = vec![None; host_count];
    let mut homes: Vec<(String, String)> = Vec::with_capacity(host_count);
    let prepared = (|| -> Result<()> {
        for (h, local) in local_of.iter_mut().enumerate() {
            if let Some(r) = agents.at(h) {
                let p = r.prepare(run_id, nodes)?;
                homes.push((p.prefix, p.root));
            } else {
                let prefix = cleanup::prefix_of(run_id.wrapping_add(h as u64), pid);
                let s =
                    hosts::prepare_host(&base, &prefix, nodes, pid).map_err(anyhow::Error::msg)?;
                homes.push((s.prefix.clone(), s.root_str.clone()));
                *local = Some(setups.len());
                setups.push(s);
            }
        }
        Ok(())
    })();
    if let Err(e) = prepared {
        for s in &setups {
            cleanup::remove_run(&s.prefix, &s.root);
        }
        return Err(e);
    }
    let prefixes: Vec<String> = setups.iter().map(|s| s.prefix.clone()).collect();
    let cfgs = match setups
        .iter()
        .map(|s| run_config(&s.prefix, &s.root_str))
        .collect::<Result<Vec<_>, _>>()
    {
        Ok(c) => c,
        Err(e) => {
            for s in &setups {
                cleanup::remove_run(&s.prefix, &s.root);
            }
            return Err(e.into());
        }
    };
    // The launcher prefix of the hosts this orchestrator starts processes on.
    let execs: Vec<Vec<String>> = (0..host_count)
        .map(|h| {
            hosts_file
                .as_ref()
                .and_then(|f| f.hosts.get(h))
                .map_or(Vec::new(), |h| h.exec.clone())
        })
        .collect();
    let host = |e: Endpoint| plan.as_ref().map_or(0, |p| p.host(e));
    // Why the run ended early on an agent's account, if it did.
    let mut host_failure: Option<String> = None;

    let result = (|| -> Result<RunResult> {
        // Keys: one per link, and one per pair with the plant and the orchestrator.
        let mut keys = protocol::run_keys(&sc.graph, || random_key(&mut rng));
        let launch_for = |role: Endpoint| Launch {
            run: run_id,
            prefix: homes[host(role)].0.clone(),
            root: homes[host(role)].1.clone(),
            scenario_text: loaded_text(loaded),
            scenario_source: loaded.source.clone(),
            seed: sc.seed,
            rounds: sc.rounds,
            allow_non_f_local: sc.allow_non_f_local,
            role,
            window,
            // Only the pairs this process is part of: a compromised node gets its own keys.
            keys: protocol::keys_for(&keys, role)
                .into_iter()
                .map(|((a, b), k)| (a, b, k))
                .collect(),
            net: plan.clone(),
            timing,
            transport_fault: match role {
                Endpoint::Node(i) => opts
                    .transport_faults
                    .iter()
                    .find(|(n, _)| *n == i as usize)
                    .map(|&(_, f)| f),
                _ => None,
            },
            // A node the victim of `--kill-at` kills itself as it reaches its round: the
            // orchestrator learns of round R only after the node has run ahead of it. (The
            // plant is killed as below, and the recorder records no round from R on.)
            halt_at: match (opts.kill_at, role) {
                (Some((Victim::Node(v), r)), Endpoint::Node(i)) if v == i as usize => Some(r),
                _ => None,
            },
        };

        // The doorbells were created before anyone starts: every child maps them at once.
        // The orchestrator is on the first host; with peers on other hosts it listens before
        // any of them starts (they dial it).
        let me = Endpoint::Orchestrator;
        let mine = local_of[host(me)].context("the orchestrator's host has no run directory")?;
        let bus = Bus::new(&cfgs[mine], "orchestrator", setups[mine].bells.clone())?;
        let layout = Layout::new(sc, window);
        let bus = layout.attach_net(bus, plan.as_ref(), me)?;
        let sleeps = || {
            setups.iter().fold([0u64; 3], |t, s| {
                let v = s.bells.sleeps();
                [0, 1, 2].map(|i| t[i].wrapping_add(v[i]))
            })
        };
        let mailbox = layout.mailbox(&bus, me)?;
        let mut outs: BTreeMap<Endpoint, Outbox> = BTreeMap::new();
        for e in (0..nodes)
            .map(|i| Endpoint::Node(i as u32))
            .chain([Endpoint::Plant])
        {
            outs.insert(e, layout.outbox(&bus, me, e)?);
        }

        let mut children = Children { list: Vec::new() };
        let env = agent_env();
        let env: Vec<(&str, &str)> = env.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
        for e in
            std::iter::once(Endpoint::Plant).chain((0..nodes).map(|i| Endpoint::Node(i as u32)))
        {
            let (program, path) = match e {
                Endpoint::Plant => (Program::Plant, &plant_bin),
                _ => (Program::Node, &node_bin),
            };
            match agents.at(host(e)) {
                Some(r) => r.spawn(e, program, &env, &launch_for(e))?,
                None => {
                    let child =
                        spawn(&execs[host(e)], path, &[], &launch_for(e)).with_context(|| {
                            match hosts_file.as_ref().and_then(|f| f.hosts.get(host(e))) {
                                Some(h) if !h.exec.is_empty() => format!(
                                    "host {:?} of --hosts, through its exec = {:?}",
                                    h.name, h.exec
                                ),
                                _ => format!("starting {e}"),
                            }
                        })?;
                    children.list.push((e, child));
                }
            }
        }
        if let Some(victim) = opts.forge_as {
            let mut l = launch_for(Endpoint::Node(victim as u32));
            l.keys.clear(); // the forger knows no key at all
            children.list.push((
                Endpoint::Orchestrator,
                spawn(&[], &node_bin, &["forger"], &l)?,
            ));
        }
        // No waiting for the children to open their inboxes: a child may die before it does.
        // Each outbox holds what is sent until its recipient's inbox is open; child exits
        // are watched from the first moment, so a death during start-up is a death like any.
        let start = Instant::now();

        let rows = crate::stream::Rows::create(&opts.out, sc, &design, opts.rows)?;
        let trace = crate::stream::trace(sc, &design, &rows, opts.rows.keep_estimates);
        let mut rec = Recorder::new(
            Arc::new(sc.clone()),
            &design,
            run_id,
            &protocol::keys_for(&keys, me),
            trace,
            opts.stall_timeout,
            start.elapsed(),
        )
        .map_err(anyhow::Error::msg)?;
        let batch = protocol::report_batch(sc, window);
        rec.set_report_batch(batch);
        rec.set_timing(timing, window);
        if let Some((Victim::Plant, r)) = opts.kill_at {
            rec.set_plant_halt(r);
        }
        // Deadline timing: the recorder's clock is the run's (since the epoch), else the
        // time since the processes started.
        let now = || match timing {
            protocol::Timing::Deadline { epoch_unix_ns, .. } => {
                secest_ipc::bus::since_epoch(epoch_unix_ns)
            }
            protocol::Timing::Lockstep => start.elapsed(),
        };
        // Every process has its keys now: the orchestrator's are in the recorder.
        for k in keys.values_mut() {
            secest_ipc::wire::wipe(k);
        }
        let mut killed = false;
        let bar = progress_bar(opts.progress_bar, sc.rounds);
        let say = |msg: String| match &bar {
            Some(b) => b.println(msg),
            None => eprintln!("{msg}"),
        };
        // Timing: when the first and the last round were recorded, and the CPU time of every
        // process of the run then.
        let pids: Vec<u32> = children.list.iter().map(|(_, c)| c.id()).collect();
        let first_round: Cell<Option<(Instant, f64, [u64; 3])>> = Cell::new(None);
        let last_round: Cell<Option<(Instant, f64, [u64; 3])>> = Cell::new(None);
        let rounds = sc.rounds;
        // Events first (a death's resources are removed before everyone is told), then sends.
        let flush = |rec: &mut Recorder, outs: &mut BTreeMap<Endpoint, Outbox>| {
            while let Some(ev) = rec.poll_event() {
                match ev {
                    RecorderEvent::Recorded(k) => {
                        if k == 1 || k == rounds {
                            let mark = Some((Instant::now(), cpu_seconds(&pids), sleeps()));
                            if k == 1 {
                                first_round.set(mark);
                            }
                            if k == rounds {
                                last_round.set(mark);
                            }
                        }
                        if let Some(b) = &bar {
                            b.set_position(k);
                        }
                        if let Some(status) = opts.status.as_ref().filter(|_| k.is_multiple_of(50))
                        {
                            // Written aside and renamed: a reader never sees it empty.
                            let tmp = status.with_extension("tmp");
                            if std::fs::write(&tmp, format!("{k}\n")).is_ok() {
                                let _ = std::fs::rename(&tmp, status);
                            }
                        }
                    }
                    RecorderEvent::NodeDead {
                        node,
                        round,
                        status,
                    } => {
                        say(format!(
                            "node {node} died ({status}) at round {round}: silent from then on"
                        ));
                        for cfg in &cfgs {
                            cleanup::remove_dead_nodes(cfg);
                        }
                    }
                }
            }
            while let Some((to, bytes)) = rec.poll_transmit() {
                let lost = outs.get_mut(&to).map_or(1, |o| o.post(bytes));
                for _ in 0..lost {
                    rec.lost(to);
                }
            }
            for (to, o) in outs.iter_mut() {
                if rec.is_dead(*to) {
                    o.forget();
                }
                for _ in 0..o.flush() {
                    rec.lost(*to);
                }
            }
        };

        // What the transport lost on the way here (over Zenoh; counted with the IPC losses).
        let mut lost_in = 0;
        while !rec.is_over() {
            mailbox.drain(|bytes| rec.handle_frame(bytes, now()))?;
            for _ in lost_in..mailbox.lost() {
                rec.lost(me);
            }
            lost_in = lost_in.max(mailbox.lost());
            flush(&mut rec, &mut outs);
            // Fault injection.
            if let Some((victim, at)) = opts.kill_at {
                if !killed && rec.recorded() >= at {
                    let target = match victim {
                        Victim::Node(i) => Endpoint::Node(i as u32),
                        Victim::Plant => Endpoint::Plant,
                    };
                    if let Some((_, c)) = children.list.iter_mut().find(|(e, _)| *e == target) {
                        // SAFETY: kill on our own child's pid.
                        unsafe { libc::kill(c.id() as i32, libc::SIGKILL) };
                    } else {
                        agents.kill(target);
                    }
                    killed = true;
                }
            }
            // One system call asks whether any child has exited (without reaping it); only
            // then is each asked (a `wait4` per child on every turn was a fifth of a run's
            // system calls).
            if any_child_exited() {
                for (e, c) in children.list.iter_mut() {
                    if let Ok(Some(status)) = c.try_wait() {
                        rec.child_exited(*e, &status.to_string(), now());
                    }
                }
            }
            // The children on the agents' hosts; a lost agent ends the run.
            if let Some(why) = agents.poll(&mut rec, start.elapsed(), &say) {
                say(format!("error: {why}: ending the run"));
                host_failure = Some(why);
                break;
            }
            if interrupt.load(Ordering::SeqCst) {
                rec.interrupt();
            }
            rec.handle_timeout(now());
            flush(&mut rec, &mut outs);
            if !rec.is_over() {
                let wake = rec
                    .poll_timeout()
                    .map_or(Duration::MAX, |d| d.saturating_sub(now()));
                let most = if outs.values().any(|o| o.held() > 0) {
                    Duration::from_millis(2)
                } else {
                    Duration::from_millis(20)
                };
                mailbox.wait(
                    // Woken once per block of reports (when the rounds allow it).
                    rec.wanted(batch),
                    wake.clamp(Duration::from_millis(1), most),
                )?;
            }
        }
        let wall = start.elapsed().as_secs_f64();
        let end = last_round
            .get()
            .unwrap_or_else(|| (Instant::now(), cpu_seconds(&pids), sleeps()));
        let timing = match first_round.get() {
            Some((t0, c0, s0)) => RunTiming {
                launch_seconds: t0.duration_since(began).as_secs_f64(),
                rounds_seconds: end.0.duration_since(t0).as_secs_f64(),
                rounds_cpu_seconds: (end.1 - c0).max(0.0),
                rounds_sleeps: {
                    let [nodes, plant, orchestrator] =
                        [0, 1, 2].map(|i| end.2[i].wrapping_sub(s0[i]));
                    crate::summary::Sleeps {
                        nodes,
                        plant,
                        orchestrator,
                    }
                },
            },
            None => RunTiming::default(),
        };
        if let Some(b) = &bar {
            b.finish_and_clear();
        }

        // Stop everyone; collect the counters of those that had not finished (an early
        // stop), give them a moment to leave cleanly, then make sure.
        rec.begin_stop();
        flush(&mut rec, &mut outs);
        // The forger (`--forge-as`) forges until its parent is gone and answers no `Stop`:
        // ended now rather than after the wait below (5 s on every such run).
        for (e, c) in children.list.iter_mut() {
            if *e == Endpoint::Orchestrator {
                let _ = c.kill();
            }
        }
        // A child stopped by a signal (SIGSTOP) can neither answer `Stop` nor leave: let it
        // go on, so that it sends its counters and exits now rather than after the grace and
        // the wait below (SIGCONT does nothing to a child that is not stopped).
        for (_, c) in children.list.iter_mut() {
            if let Ok(None) = c.try_wait() {
                // SAFETY: a signal to our own child, which has not been reaped.
                unsafe { libc::kill(c.id() as i32, libc::SIGCONT) };
            }
        }
        let grace = Instant::now() + Duration::from_secs(2);
        let print = |m: String| eprintln!("{m}");
        while Instant::now() < grace && rec.awaiting_stats() {
            mailbox.wait(rec.wanted(1), Duration::from_millis(20))?;
            mailbox.drain(|bytes| rec.handle_frame(bytes, now()))?;
            flush(&mut rec, &mut outs);
            if let Some(why) = agents.poll(&mut rec, start.elapsed(), &print) {
                eprintln!("warning: {why}");
            }
        }
        let deadline = Instant::now() + Duration::from_secs(5);
        for (_, c) in children.list.iter_mut() {
            while Instant::now() < deadline {
                if let Ok(Some(_)) = c.try_wait() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        while Instant::now() < deadline && !agents.all_exited() {
            if let Some(why) = agents.poll(&mut rec, start.elapsed(), &print) {
                eprintln!("warning: {why}");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        drop(children);
        drop(outs);
        drop(mailbox);
        drop(bus);

        let out = rec.finish();
        let info = ProcessInfo {
            run_id: format!("{run_id:016x}"),
            transport_faults: opts.transport_faults.clone(),
            rounds_completed: out.rounds_completed,
            interrupted: out.interrupted,
            // An agent lost mid-run ended it (the recorder itself saw nothing wrong then).
            aborted: host_failure.clone().or(out.aborted),
            crashed: out
                .crashed
                .iter()
                .map(|&(node, round)| Crash { node, round })
                .collect(),
            auth_failures: out.auth_failures,
            bad_frames: out.bad_frames,
            refused: out.refused,
            refused_by: out
                .refused_by
                .iter()
                .filter(|(_, r)| r.total() > 0)
                .map(|(e, r)| ProcessRefusals {
                    process: match e {
                        Endpoint::Node(i) => format!("node {i}"),
                        Endpoint::Plant => "plant".into(),
                        Endpoint::Orchestrator => "orchestrator".into(),
                    },
                    refused: *r,
                })
                .collect(),
            ipc_losses: out.ipc_losses,
            leftover_shm: Vec::new(),
            timing,
            deadline: out.deadline.as_ref().map(|d| {
                crate::summary::deadline_summary(
                    sc,
                    &design,
                    d,
                    &out.node_stats,
                    out.rounds_completed,
                )
            }),
        };
        let (trace, links, node_stats) = (out.trace, out.links, out.node_stats);
        let streamed = rows.finish()?;
        let mut result = summarize(
            loaded,
            &design,
            trace,
            &links,
            &node_stats,
            "processes",
            wall,
            Some(info),
        );
        result.streamed = streamed;
        result.summary.rows_every = opts.rows.every.max(1);
        Ok(result)
    })();

    // The agents' hosts first (their children are killed and waited for there), then ours.
    let agents_left = agents.stop_all();
    let removed: Vec<_> = setups
        .iter()
        .map(|s| cleanup::remove_run(&s.prefix, &s.root))
        .collect();
    let mut result = result?;
    if let Some(p) = result.summary.processes.as_mut() {
        // What iceoryx2's cleanup did not release (then deleted by hand), and anything still
        // there after that, on every host.
        p.leftover_shm = removed
            .iter()
            .flat_map(|r| r.forced.iter().cloned())
            .chain(prefixes.iter().flat_map(|p| cleanup::leftovers(p)))
            .map(|f| f.display().to_string())
            .chain(agents_left)
            .collect();
    }
    Ok(result)
}

/// Whether a child of this process has exited and not been reaped yet (`waitid` with
/// `WNOWAIT`: the child stays waitable for its `Child::try_wait`). `true` when the call
/// fails, so that the caller then asks each child.
fn any_child_exited() -> bool {
    // SAFETY: an all-zero siginfo_t is valid; waitid only writes into it.
    let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
    // SAFETY: `info` is a valid, writable siginfo_t for the duration of the call.
    let r = unsafe {
        libc::waitid(
            libc::P_ALL,
            0,
            &mut info,
            libc::WEXITED | libc::WNOHANG | libc::WNOWAIT,
        )
    };
    // With WNOHANG and no exited child, si_pid stays 0.
    // SAFETY: si_pid is the field waitid fills for WEXITED.
    r != 0 || unsafe { info.si_pid() } != 0
}

/// CPU seconds used so far by this process and by `pids` (every thread: the first field of
/// `/proc/PID/task/TID/schedstat` is its time on a CPU in nanoseconds). A process that is gone
/// counts as nothing.
fn cpu_seconds(pids: &[u32]) -> f64 {
    let own = std::process::id();
    let mut ns: u64 = 0;
    for pid in std::iter::once(&own).chain(pids) {
        let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
            continue;
        };
        for t in tasks.flatten() {
            if let Ok(text) = std::fs::read_to_string(t.path().join("schedstat")) {
                ns += text
                    .split_whitespace()
                    .next()
                    .and_then(|v| v.parse::<u64>().ok())
                    .unwrap_or(0);
            }
        }
    }
    ns as f64 * 1e-9
}

fn loaded_text(loaded: &Loaded) -> String {
    loaded.text.clone()
}

fn progress_bar(show: bool, rounds: u64) -> Option<indicatif::ProgressBar> {
    if !show {
        return None;
    }
    let b = indicatif::ProgressBar::new(rounds);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} round {pos}/{len} [{bar:40}] {per_sec} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    Some(b)
}
