//! `orchestrator run`: the scenario as real processes over iceoryx2.
//!
//! Launches one `secest-plant` and one `secest-node` per node (compromised ones run their
//! strategy), hands each its launch spec (scenario, run prefix and root, its own keys) on
//! stdin, records every round (the plant's true state and every node's report), tells the
//! plant how far the run has got (it runs at most `window` rounds ahead) and gives the
//! compromised nodes their omniscient view. A node process that dies is reported and counts
//! as silent from then on; the death of the plant ends the run; Ctrl-C stops it and still
//! writes what it has. Afterwards nothing of the run is left in shared memory.

use crate::summary::{summarize, Crash, ProcessInfo, RunResult};
use anyhow::{bail, Context, Result};
use rand::RngCore;
use scenario::Loaded;
use secest::channel::LinkCounts;
use secest::node::NodeStats;
use secest::sim::{Design, RoundView, Sink};
use secest::trace::ErrorTrace;
use secest_ipc::bus::{run_config, Bus, Layout, Outbox};
use secest_ipc::cleanup;
use secest_ipc::wire::{decode, encode, Body, Endpoint, Frame, Key, Launch, WireLink, WireStats};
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
    /// Also record `x[k]` and every estimate (`state.csv`, `estimates.csv`).
    pub keep_estimates: bool,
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

fn spawn(path: &Path, args: &[&str], launch: &Launch) -> Result<Child> {
    let mut child = Command::new(path)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        // Its own process group: a Ctrl-C at the terminal reaches the orchestrator only,
        // which then stops the run in order.
        .process_group(0)
        .spawn()
        .with_context(|| format!("starting {}", path.display()))?;
    let mut stdin = child.stdin.take().context("child stdin")?;
    stdin
        .write_all(&encode(launch))
        .context("writing the launch spec")?;
    drop(stdin);
    Ok(child)
}

fn random_key(rng: &mut impl RngCore) -> Key {
    let mut k = [0u8; 32];
    rng.fill_bytes(&mut k);
    k
}

/// Runs `loaded` as processes; `interrupt` is set by Ctrl-C.
pub fn run(loaded: &Loaded, opts: &RunOptions, interrupt: Arc<AtomicBool>) -> Result<RunResult> {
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
    let node_bin = bin(&bin_dir, "secest-node")?;
    let plant_bin = bin(&bin_dir, "secest-plant")?;

    // Isolation: a fresh prefix and root per run; first clean what crashed runs left.
    let base = cleanup::base_dir();
    std::fs::create_dir_all(&base).with_context(|| format!("creating {}", base.display()))?;
    cleanup::sweep_stale(&base);
    let mut rng = rand::rng();
    let run_id = rng.next_u64();
    let prefix = cleanup::prefix_of(run_id, std::process::id());
    let root = base.join(&prefix);
    let root_str = format!("{}/", root.display());
    anyhow::ensure!(
        root_str.len() <= 48,
        "the run directory {root_str} is too long ({} bytes): iceoryx2 keeps Unix sockets there, whose paths are limited to 108 bytes; set SECEST_RUN_DIR to a directory of at most 27 bytes",
        root_str.len()
    );
    if let Some((Victim::Node(v), _)) = opts.kill_at {
        anyhow::ensure!(
            v < sc.graph.len(),
            "--kill-at {v}: the graph has nodes 0..{}",
            sc.graph.len()
        );
    }
    // owner.pid is written under a temporary name and renamed, so a concurrent sweep never
    // sees a run directory without its owner.
    std::fs::create_dir_all(&root).with_context(|| format!("creating {}", root.display()))?;
    let tmp_pid = root.join(".owner.pid.tmp");
    std::fs::write(&tmp_pid, std::process::id().to_string())?;
    std::fs::rename(&tmp_pid, root.join("owner.pid"))?;
    let cfg = run_config(&prefix, &root_str)?;

    let result = (|| -> Result<RunResult> {
        // Keys: one per link, and one per pair with the plant and the orchestrator.
        let mut keys: BTreeMap<(Endpoint, Endpoint), Key> = BTreeMap::new();
        for (from, to) in sc.graph.edges() {
            keys.insert(
                (Endpoint::Node(from as u32), Endpoint::Node(to as u32)),
                random_key(&mut rng),
            );
        }
        for i in 0..nodes {
            let e = Endpoint::Node(i as u32);
            keys.insert((Endpoint::Plant, e), random_key(&mut rng));
            keys.insert((e, Endpoint::Orchestrator), random_key(&mut rng));
            keys.insert((Endpoint::Orchestrator, e), random_key(&mut rng));
        }
        keys.insert(
            (Endpoint::Plant, Endpoint::Orchestrator),
            random_key(&mut rng),
        );
        keys.insert(
            (Endpoint::Orchestrator, Endpoint::Plant),
            random_key(&mut rng),
        );
        let launch_for = |role: Endpoint| Launch {
            run: run_id,
            prefix: prefix.clone(),
            root: root_str.clone(),
            scenario_text: loaded_text(loaded),
            scenario_source: loaded.source.clone(),
            seed: sc.seed,
            rounds: sc.rounds,
            allow_non_f_local: sc.allow_non_f_local,
            role,
            window,
            // Only the pairs this process is part of: a compromised node gets its own keys.
            keys: keys
                .iter()
                .filter(|((a, b), _)| *a == role || *b == role)
                .map(|((a, b), k)| (*a, *b, *k))
                .collect(),
        };

        let bus = Bus::new(&cfg, "orchestrator")?;
        let layout = Layout::new(sc, window);
        let me = Endpoint::Orchestrator;
        let mailbox = layout.mailbox(&bus, me)?;
        let mut outs: BTreeMap<Endpoint, Outbox> = BTreeMap::new();
        for e in (0..nodes)
            .map(|i| Endpoint::Node(i as u32))
            .chain([Endpoint::Plant])
        {
            outs.insert(e, layout.outbox(&bus, me, e)?);
        }

        let mut children = Children { list: Vec::new() };
        children.list.push((
            Endpoint::Plant,
            spawn(&plant_bin, &[], &launch_for(Endpoint::Plant))?,
        ));
        for i in 0..nodes {
            let e = Endpoint::Node(i as u32);
            children
                .list
                .push((e, spawn(&node_bin, &[], &launch_for(e))?));
        }
        if let Some(victim) = opts.forge_as {
            anyhow::ensure!(
                victim < nodes,
                "--forge-as {victim}: the graph has nodes 0..{nodes}"
            );
            let mut l = launch_for(Endpoint::Node(victim as u32));
            l.keys.clear(); // the forger knows no key at all
            children
                .list
                .push((Endpoint::Orchestrator, spawn(&node_bin, &["forger"], &l)?));
        }
        let start = Instant::now();
        for o in outs.values() {
            o.wait_connected(Duration::from_secs(60))?;
        }

        let mut trace = ErrorTrace::new(sc.system.modal().clone(), nodes);
        if opts.keep_estimates {
            trace = trace.keep_estimates();
        }
        let n = sc.system.dim();
        let mut reports: BTreeMap<u64, Vec<Option<Vec<f64>>>> = BTreeMap::new();
        let mut truth: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
        let mut stats: BTreeMap<usize, (WireStats, Vec<WireLink>)> = BTreeMap::new();
        let mut dead_at: BTreeMap<usize, u64> = BTreeMap::new();
        let mut reported_rounds = vec![0u64; nodes];
        let mut info = ProcessInfo {
            run_id: format!("{run_id:016x}"),
            ..Default::default()
        };
        let mut next = 0u64; // the next round to record
        let mut last_move = Instant::now();
        let mut killed = false;
        // Sends of the orchestrator's own that reached no live subscriber.
        let mut own_losses = 0u64;
        let bar = progress_bar(opts.progress_bar, sc.rounds);

        let seal = |to: Endpoint, round: u64, body: &Body| -> Result<Vec<u8>> {
            let key = keys
                .get(&(Endpoint::Orchestrator, to))
                .context("orchestrator key")?;
            Ok(encode(&Frame::seal(
                key,
                run_id,
                round,
                Endpoint::Orchestrator,
                to,
                body,
            )))
        };
        let notify_all = |outs: &BTreeMap<Endpoint, Outbox>,
                          dead_at: &BTreeMap<usize, u64>,
                          body: &Body,
                          round: u64|
         -> Result<u64> {
            let mut lost = 0;
            for (e, o) in outs {
                if let Endpoint::Node(i) = e {
                    if dead_at.contains_key(&(*i as usize)) {
                        continue;
                    }
                }
                lost += u64::from(!o.send(&seal(*e, round, body)?)?);
            }
            Ok(lost)
        };

        loop {
            // Intake.
            mailbox.drain(|bytes| {
                let Ok(f) = decode::<Frame>(bytes) else {
                    info.bad_frames += 1;
                    return;
                };
                let Some(key) = keys.get(&(f.from, Endpoint::Orchestrator)) else {
                    info.auth_failures += 1;
                    return;
                };
                if f.run != run_id || f.to != Endpoint::Orchestrator || !f.verify(key) {
                    info.auth_failures += 1;
                    return;
                }
                match (f.from, f.open()) {
                    (Endpoint::Plant, Ok(Body::Truth(x))) if x.len() == n => {
                        truth.insert(f.round, x);
                    }
                    (Endpoint::Node(i), Ok(Body::Report(z))) if z.len() == n && f.round >= next => {
                        let i = i as usize;
                        reports.entry(f.round).or_insert_with(|| vec![None; nodes])[i] = Some(z);
                        reported_rounds[i] = reported_rounds[i].max(f.round + 1);
                    }
                    (Endpoint::Node(i), Ok(Body::Stats { stats: s, links })) => {
                        stats.insert(i as usize, (s, links));
                    }
                    // A report of a round already recorded (a node declared dead, then its
                    // last frames): authentic, just late.
                    (Endpoint::Node(_), Ok(Body::Report(_))) => {}
                    _ => info.bad_frames += 1,
                }
            })?;

            // Record every complete round.
            while next < sc.rounds {
                let Some(x) = truth.get(&next) else { break };
                let row = reports.get(&next);
                let complete = (0..nodes).all(|i| {
                    dead_at.get(&i).is_some_and(|&d| d <= next)
                        || row.is_some_and(|r| r[i].is_some())
                });
                if !complete {
                    break;
                }
                let mut estimates = vec![0.0; nodes * n];
                let mut regular = design.regular.clone();
                for i in 0..nodes {
                    match row.and_then(|r| r[i].as_ref()) {
                        Some(z) => estimates[i * n..(i + 1) * n].copy_from_slice(z),
                        None => regular[i] = false,
                    }
                    if dead_at.contains_key(&i) && dead_at[&i] <= next {
                        regular[i] = false;
                    }
                }
                let mut z = Vec::new();
                secest::sim::to_modal(&sc.system, x, &mut z);
                trace.round(&RoundView {
                    round: next,
                    x,
                    z: &z,
                    estimates: &estimates,
                    regular: &regular,
                });
                for (a, _) in &sc.adversaries {
                    if dead_at.contains_key(a) {
                        continue;
                    }
                    let e = Endpoint::Node(*a as u32);
                    let body = Body::Omniscient {
                        x: x.clone(),
                        estimates: estimates.clone(),
                    };
                    own_losses += u64::from(!outs[&e].send(&seal(e, next, &body)?)?);
                }
                own_losses += u64::from(!outs[&Endpoint::Plant].send(&seal(
                    Endpoint::Plant,
                    next,
                    &Body::Progress,
                )?)?);
                truth.remove(&next);
                reports.remove(&next);
                next += 1;
                last_move = Instant::now();
                if let Some(b) = &bar {
                    b.set_position(next);
                }
                if let Some(status) = opts.status.as_ref().filter(|_| next.is_multiple_of(50)) {
                    let _ = std::fs::write(status, format!("{next}\n"));
                }
            }

            // Fault injection.
            if let Some((victim, at)) = opts.kill_at {
                if !killed && next >= at {
                    let target = match victim {
                        Victim::Node(i) => Endpoint::Node(i as u32),
                        Victim::Plant => Endpoint::Plant,
                    };
                    if let Some((_, c)) = children.list.iter_mut().find(|(e, _)| *e == target) {
                        // SAFETY: kill on our own child's pid.
                        unsafe { libc::kill(c.id() as i32, libc::SIGKILL) };
                    }
                    killed = true;
                }
            }

            // Children.
            let mut plant_died = None;
            for (e, c) in children.list.iter_mut() {
                let Ok(Some(status)) = c.try_wait() else {
                    continue;
                };
                match *e {
                    Endpoint::Plant if next < sc.rounds => plant_died = Some(status),
                    Endpoint::Node(i) => {
                        let i = i as usize;
                        if stats.contains_key(&i) || dead_at.contains_key(&i) {
                            continue;
                        }
                        let round = reported_rounds[i].max(next);
                        dead_at.insert(i, round);
                        info.crashed.push(Crash { node: i, round });
                        if let Some(b) = &bar {
                            b.println(format!(
                                "node {i} died ({status}) at round {round}: silent from then on"
                            ));
                        } else {
                            eprintln!(
                                "node {i} died ({status}) at round {round}: silent from then on"
                            );
                        }
                        cleanup::remove_dead_nodes(&cfg);
                        own_losses +=
                            notify_all(&outs, &dead_at, &Body::Dead { node: i as u32 }, next)?;
                    }
                    _ => {}
                }
            }
            if let Some(status) = plant_died {
                info.aborted = Some(format!("the plant process died ({status}) at round {next}"));
                break;
            }
            if interrupt.load(Ordering::SeqCst) {
                info.interrupted = true;
                info.aborted = Some(format!("interrupted at round {next}"));
                break;
            }
            let alive_without_stats = (0..nodes)
                .filter(|i| !dead_at.contains_key(i) && !stats.contains_key(i))
                .count();
            if next == sc.rounds && alive_without_stats == 0 {
                break;
            }
            if last_move.elapsed() > opts.stall_timeout {
                let waiting: Vec<usize> = (0..nodes)
                    .filter(|&i| !dead_at.contains_key(&i) && reported_rounds[i] <= next)
                    .collect();
                info.aborted = Some(format!(
                    "no progress for {} s at round {next}; waiting for the reports of nodes {waiting:?}",
                    opts.stall_timeout.as_secs()
                ));
                break;
            }
            mailbox.wait(Duration::from_millis(20))?;
        }
        let wall = start.elapsed().as_secs_f64();
        if let Some(b) = &bar {
            b.finish_and_clear();
        }

        // Stop everyone; collect the counters of those that had not finished (an early
        // stop), give them a moment to leave cleanly, then make sure.
        let _ = notify_all(&outs, &dead_at, &Body::Stop, next);
        let grace = Instant::now() + Duration::from_secs(2);
        while Instant::now() < grace
            && (0..nodes).any(|i| !dead_at.contains_key(&i) && !stats.contains_key(&i))
        {
            mailbox.wait(Duration::from_millis(20))?;
            mailbox.drain(|bytes| {
                let Ok(f) = decode::<Frame>(bytes) else {
                    return;
                };
                let Some(key) = keys.get(&(f.from, Endpoint::Orchestrator)) else {
                    return;
                };
                if f.run != run_id || !f.verify(key) {
                    return;
                }
                if let (Endpoint::Node(i), Ok(Body::Stats { stats: s, links })) = (f.from, f.open())
                {
                    stats.insert(i as usize, (s, links));
                }
            })?;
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
        drop(children);
        drop(outs);
        drop(mailbox);
        drop(bus);

        info.rounds_completed = next;
        info.ipc_losses += own_losses;
        let mut links: Vec<((usize, usize), LinkCounts)> = Vec::new();
        let mut node_stats = vec![NodeStats::default(); nodes];
        #[allow(clippy::needless_range_loop)]
        for to in 0..nodes {
            let in_links = stats.get(&to).map(|(_, l)| l.clone()).unwrap_or_default();
            for &from in sc.graph.in_neighbours(to) {
                let c = in_links
                    .iter()
                    .find(|l| l.from as usize == from)
                    .map(|l| l.counts)
                    .unwrap_or_default();
                links.push(((from, to), c));
            }
            if let Some((s, _)) = stats.get(&to) {
                node_stats[to] = s.node;
                info.auth_failures += s.auth_failures;
                info.bad_frames += s.bad_frames;
                info.ipc_losses += s.ipc_losses;
            }
        }
        Ok(summarize(
            loaded,
            &design,
            trace,
            &links,
            &node_stats,
            "processes",
            wall,
            Some(info),
        ))
    })();

    let removed = cleanup::remove_run(&prefix, &root);
    let mut result = result?;
    if let Some(p) = result.summary.processes.as_mut() {
        // What iceoryx2's cleanup did not release (then deleted by hand), and anything still
        // there after that.
        p.leftover_shm = removed
            .forced
            .iter()
            .chain(cleanup::leftovers(&prefix).iter())
            .map(|f| f.display().to_string())
            .collect();
    }
    Ok(result)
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
