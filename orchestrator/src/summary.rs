//! Running a scenario in-process and the files a run leaves: `summary.json` and
//! `trajectory.csv` (the same shapes for every driver).

use anyhow::{Context, Result};
use scenario::Loaded;
use secest::channel::LinkCounts;
use secest::node::NodeStats;
use secest::sim::{simulate as run_sim, Design};
use secest::trace::ErrorTrace;
use serde::Serialize;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Serialize)]
pub struct Summary {
    pub scenario: String,
    pub source: String,
    pub description: Option<String>,
    /// `"in-process"` or `"processes"`.
    pub mode: &'static str,
    pub rounds: u64,
    pub seed: u64,
    pub f: usize,
    pub rule: String,
    pub m: usize,
    pub threshold: usize,
    /// Every regular node's relative error below `tolerance` at the last round.
    pub converged: bool,
    pub tolerance: f64,
    pub final_max_rel_error: f64,
    pub final_max_abs_error: f64,
    pub per_node: Vec<NodeSummary>,
    pub adversaries: Vec<AdversarySummary>,
    pub channel: ChannelSummary,
    pub wall_seconds: f64,
    /// BLAKE3 of every regular node's estimate bits over all rounds.
    pub trace_digest: String,
    /// Only for `"processes"`: what the runtime saw.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub processes: Option<ProcessInfo>,
}

#[derive(Serialize, Clone, Debug, Default)]
pub struct ProcessInfo {
    pub run_id: String,
    /// Rounds fully recorded (less than `rounds` when the run was interrupted).
    pub rounds_completed: u64,
    pub interrupted: bool,
    /// Why the run ended early, if it did.
    pub aborted: Option<String>,
    /// Nodes whose process died, with the first round they did not report.
    pub crashed: Vec<Crash>,
    /// Frames that failed authentication, summed over all nodes.
    pub auth_failures: u64,
    /// Frames that did not decode at all.
    pub bad_frames: u64,
    /// Sends that the IPC layer did not deliver to a live recipient (0 when all is well).
    pub ipc_losses: u64,
    /// Resources removed after the run, and what was left in /dev/shm (should be empty).
    pub leftover_shm: Vec<String>,
}

#[derive(Serialize, Clone, Debug)]
pub struct Crash {
    pub node: usize,
    pub round: u64,
}

#[derive(Serialize)]
pub struct NodeSummary {
    pub node: usize,
    /// `"regular"`, `"adversary"` or `"crashed"`.
    pub role: &'static str,
    pub final_abs_error: f64,
    pub final_rel_error: f64,
    /// One entry per unstable or marginal mode.
    pub modes: Vec<NodeMode>,
    pub observer_spectral_radius: f64,
    /// What the node refused or could not do (the library's own counters).
    pub refused: NodeStats,
}

#[derive(Serialize)]
pub struct NodeMode {
    pub mode: usize,
    pub lambda: f64,
    /// `"source"` (detects it locally) or `"consensus"`.
    pub role: &'static str,
    /// MEDAG level, null when the design phase could not place the node.
    pub level: Option<usize>,
}

#[derive(Serialize)]
pub struct AdversarySummary {
    pub node: usize,
    pub strategy: String,
    pub detail: String,
}

#[derive(Serialize)]
pub struct ChannelSummary {
    pub model: String,
    pub sent: u64,
    pub delivered: u64,
    pub on_time: u64,
    pub delayed: u64,
    pub dropped: u64,
    pub in_flight: u64,
    pub per_link: Vec<LinkSummary>,
}

#[derive(Serialize)]
pub struct LinkSummary {
    pub from: usize,
    pub to: usize,
    pub sent: u64,
    pub delivered: u64,
    pub delayed: u64,
    pub dropped: u64,
}

/// A finished in-process run.
pub struct RunResult {
    pub summary: Summary,
    trace: ErrorTrace,
    roles: Vec<&'static str>,
    design: Design,
    scenario: secest::sim::Scenario,
    /// `orchestrator check`'s text for this scenario, kept beside the results.
    check_text: String,
    /// Whether every condition of the algorithm's guarantee holds.
    guarantee: bool,
}

fn channel_summary(model: String, links: &[((usize, usize), LinkCounts)]) -> ChannelSummary {
    let mut t = LinkCounts::default();
    for (_, c) in links {
        t.add(c);
    }
    ChannelSummary {
        model,
        sent: t.sent,
        delivered: t.delivered(),
        on_time: t.on_time,
        delayed: t.delayed,
        dropped: t.dropped,
        in_flight: t.in_flight,
        per_link: links
            .iter()
            .map(|&((from, to), c)| LinkSummary {
                from,
                to,
                sent: c.sent,
                delivered: c.delivered(),
                delayed: c.delayed,
                dropped: c.dropped,
            })
            .collect(),
    }
}

/// Runs the design phase and the simulator.
pub fn simulate(loaded: &Loaded) -> Result<RunResult> {
    let sc = &loaded.scenario;
    let design = Design::new(sc).with_context(|| format!("{}: design phase", loaded.source))?;
    let mut trace = ErrorTrace::new(sc.system.modal().clone(), sc.graph.len());
    let start = Instant::now();
    let outcome = run_sim(sc, &design, &mut trace)
        .with_context(|| format!("{}: simulation", loaded.source))?;
    let wall_seconds = start.elapsed().as_secs_f64();
    Ok(summarize(
        loaded,
        &design,
        trace,
        &outcome.links,
        &outcome.node_stats,
        "in-process",
        wall_seconds,
        None,
    ))
}

/// The summary of a finished run, whichever driver ran it.
#[allow(clippy::too_many_arguments)]
pub fn summarize(
    loaded: &Loaded,
    design: &Design,
    trace: ErrorTrace,
    links: &[((usize, usize), LinkCounts)],
    node_stats: &[NodeStats],
    mode: &'static str,
    wall_seconds: f64,
    processes: Option<ProcessInfo>,
) -> RunResult {
    let sc = &loaded.scenario;
    let crashed: Vec<usize> = processes
        .as_ref()
        .map(|p| p.crashed.iter().map(|c| c.node).collect())
        .unwrap_or_default();
    let regular: Vec<bool> = (0..sc.graph.len())
        .map(|i| design.regular[i] && !crashed.contains(&i))
        .collect();
    let (fabs, frel) = trace.final_errors();
    let (fabs, frel) = (fabs.to_vec(), frel.to_vec());
    let lambdas = sc.system.lambdas();
    let mut per_node = Vec::new();
    let (mut max_rel, mut max_abs) = (0.0_f64, 0.0_f64);
    #[allow(clippy::needless_range_loop)]
    for i in 0..sc.graph.len() {
        let fa = fabs.get(i).copied().unwrap_or(f64::NAN);
        let fr = frel.get(i).copied().unwrap_or(f64::NAN);
        if regular[i] {
            // A NaN error must show, not vanish in max().
            max_rel = if fr.is_nan() {
                f64::NAN
            } else {
                max_rel.max(fr)
            };
            max_abs = max_abs.max(fa);
        }
        let plan = &design.plans[i];
        let modes = (0..lambdas.len())
            .filter(|&j| lambdas[j].abs() >= 1.0)
            .map(|j| {
                let consensus = plan.consensus.iter().find(|c| c.mode == j);
                NodeMode {
                    mode: j,
                    lambda: lambdas[j],
                    role: if consensus.is_some() {
                        "consensus"
                    } else {
                        "source"
                    },
                    level: match consensus {
                        Some(c) => c.level,
                        None => Some(0),
                    },
                }
            })
            .collect();
        let s = node_stats.get(i).copied().unwrap_or_default();
        per_node.push(NodeSummary {
            node: i,
            role: if crashed.contains(&i) {
                "crashed"
            } else if design.regular[i] {
                "regular"
            } else {
                "adversary"
            },
            final_abs_error: fa,
            final_rel_error: fr,
            modes,
            observer_spectral_radius: plan.observer.spectral_radius,
            refused: s,
        });
    }
    let complete = processes
        .as_ref()
        .is_none_or(|p| p.rounds_completed == sc.rounds);
    let converged = complete
        && per_node
            .iter()
            .filter(|n| n.role == "regular")
            .all(|n| n.final_rel_error < sc.tolerance);
    let summary = Summary {
        scenario: sc.name.clone(),
        source: loaded.source.clone(),
        description: loaded.description.clone(),
        mode,
        rounds: sc.rounds,
        seed: sc.seed,
        f: sc.f,
        rule: sc.rule.to_string(),
        m: sc.m,
        threshold: sc.threshold(),
        converged,
        tolerance: sc.tolerance,
        final_max_rel_error: max_rel,
        final_max_abs_error: max_abs,
        per_node,
        adversaries: sc
            .adversaries
            .iter()
            .map(|(i, s)| AdversarySummary {
                node: *i,
                strategy: s.name().to_string(),
                detail: s.to_string(),
            })
            .collect(),
        channel: channel_summary(sc.channel.to_string(), links),
        wall_seconds,
        trace_digest: trace.digest.hex(),
        processes,
    };
    let (check_text, guarantee) = match crate::check::analyse(loaded) {
        Ok(r) => (r.human(), r.guarantee.holds),
        Err(e) => (format!("{e:#}"), false),
    };
    RunResult {
        summary,
        trace,
        design: design.clone(),
        scenario: sc.clone(),
        check_text,
        guarantee,
        roles: design
            .regular
            .iter()
            .enumerate()
            .map(|(i, r)| {
                if crashed.contains(&i) {
                    "crashed"
                } else if *r {
                    "regular"
                } else {
                    "adversary"
                }
            })
            .collect(),
    }
}

impl RunResult {
    /// Writes `summary.json` and `trajectory.csv` into `dir`; returns their paths.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        let summary_path = dir.join("summary.json");
        let json = serde_json::to_string_pretty(&self.summary)?;
        std::fs::write(&summary_path, json + "\n")
            .with_context(|| format!("writing {}", summary_path.display()))?;

        let traj_path = dir.join("trajectory.csv");
        let file = std::fs::File::create(&traj_path)
            .with_context(|| format!("creating {}", traj_path.display()))?;
        let mut w = std::io::BufWriter::new(file);
        writeln!(w, "round,node,role,abs_error,rel_error")?;
        for k in 0..self.trace.rounds {
            let (abs, rel) = self.trace.round_errors(k);
            for i in 0..self.trace.nodes {
                let role = self.roles[i];
                writeln!(w, "{k},{i},{role},{:e},{:e}", abs[i], rel[i])?;
            }
        }
        w.flush()
            .with_context(|| format!("writing {}", traj_path.display()))?;
        let mut written = vec![summary_path, traj_path];
        written.extend(crate::plot::write(&self.error_figure(), dir, "errors")?);
        let check_path = dir.join("check.txt");
        std::fs::write(&check_path, &self.check_text)
            .with_context(|| format!("writing {}", check_path.display()))?;
        written.push(check_path);
        // Pictures of the graphs only where Graphviz lays them out in a moment.
        written.extend(crate::check::write_graphs(
            &self.scenario,
            &self.summary.source,
            dir,
            300,
        )?);
        written.push(crate::report::write_index(dir)?);
        Ok(written)
    }

    /// Every regular node's relative error against the round (log scale), coloured by its
    /// MEDAG level (the deepest over its consensus modes; sources are level 0), with the
    /// Theorem 1 bound per level where the theorem applies.
    pub fn error_figure(&self) -> crate::plot::Figure {
        use crate::plot::{palette, Figure, Series};
        let sc = &self.scenario;
        let rounds = self.trace.rounds;
        let stride = (rounds / 1000).max(1);
        let level_of = |i: usize| -> Option<usize> {
            let plan = &self.design.plans[i];
            if plan.consensus.iter().any(|c| c.level.is_none()) {
                return None;
            }
            Some(
                plan.consensus
                    .iter()
                    .filter_map(|c| c.level)
                    .max()
                    .unwrap_or(0),
            )
        };
        let mut series = Vec::new();
        let level_label = |lvl: Option<usize>| match lvl {
            Some(0) => "level 0 (sources)".to_string(),
            Some(q) => format!("level {q}"),
            None => "not placed by the design".to_string(),
        };
        let regular: Vec<usize> = (0..self.trace.nodes)
            .filter(|&i| self.roles[i] == "regular")
            .collect();
        if regular.len() <= 60 {
            // Every node its own line.
            let mut labelled = std::collections::BTreeSet::new();
            for &i in &regular {
                let lvl = level_of(i);
                let label = if labelled.insert(lvl) {
                    level_label(lvl)
                } else {
                    String::new()
                };
                let points = (0..rounds)
                    .step_by(stride as usize)
                    .map(|k| (k as f64, self.trace.round_errors(k).1[i].max(1e-17)))
                    .collect();
                series.push(Series {
                    label,
                    points,
                    color: palette(lvl.unwrap_or(7)),
                    dashed: false,
                    markers: false,
                });
            }
        } else {
            // Too many nodes to tell apart: the worst node of each band of levels, per round
            // (at most 8 bands, so the legend stays readable).
            let depth = regular
                .iter()
                .filter_map(|&i| level_of(i))
                .max()
                .unwrap_or(0);
            let bands = (depth + 1).min(8);
            let band_of = |lvl: Option<usize>| lvl.map(|l| l * bands / (depth + 1));
            let keys: std::collections::BTreeSet<Option<usize>> =
                regular.iter().map(|&i| band_of(level_of(i))).collect();
            for key in keys {
                let members: Vec<usize> = regular
                    .iter()
                    .copied()
                    .filter(|&i| band_of(level_of(i)) == key)
                    .collect();
                let label = match key {
                    None => level_label(None),
                    Some(b) => {
                        let lo = (0..=depth)
                            .find(|&l| l * bands / (depth + 1) == b)
                            .unwrap_or(0);
                        let hi = (0..=depth)
                            .rev()
                            .find(|&l| l * bands / (depth + 1) == b)
                            .unwrap_or(lo);
                        if lo == hi {
                            level_label(Some(lo))
                        } else {
                            format!("levels {lo}-{hi}")
                        }
                    }
                };
                let points = (0..rounds)
                    .step_by(stride as usize)
                    .map(|k| {
                        let rel = self.trace.round_errors(k).1;
                        (
                            k as f64,
                            members.iter().map(|&i| rel[i]).fold(1e-17, f64::max),
                        )
                    })
                    .collect();
                series.push(Series {
                    label: format!("{label} (worst of {} nodes)", members.len()),
                    points,
                    color: palette(key.unwrap_or(7)),
                    dashed: false,
                    markers: false,
                });
            }
        }
        // Theorem 1 / Corollary 1 / Proposition 1 where they apply: the bound on the
        // consensus-mode part of the error, in the plotted (relative) units.
        let applies = matches!(
            sc.rule,
            secest::rules::Rule::SwLfse | secest::rules::Rule::Median
        ) && self.guarantee;
        if let (true, Some(t)) = (applies, sc.channel.window_guarantee()) {
            let constants = self.trace.theorem1(&self.design, sc.f as u64, t);
            let v_inv = &sc.system.modal().v_inv;
            let depth = self
                .design
                .medags
                .iter()
                .map(|m| m.depth())
                .max()
                .unwrap_or(0) as u64;
            // At most four levels' bounds: the first, the deepest and two between.
            let mut qs: Vec<u64> = (0..4)
                .map(|i| 1 + i * depth.saturating_sub(1) / 3)
                .filter(|&q| q >= 1 && q <= depth)
                .collect();
            qs.dedup();
            for q in qs {
                let points: Vec<(f64, f64)> = (0..rounds)
                    .step_by(stride as usize)
                    .filter_map(|k| {
                        let mut b = 0.0;
                        for (j, th) in &constants {
                            b += v_inv.column(*j).norm() * th.bound(q, k)?;
                        }
                        let x = self.trace.state_norm[k as usize].max(1.0);
                        let v = b / x;
                        // Above 1e6, or below the floating-point floor, the bound says nothing
                        // the plot can show.
                        (v.is_finite() && v < 1e6 && v > 1e-17).then_some((k as f64, v))
                    })
                    .collect();
                if points.is_empty() {
                    continue;
                }
                series.push(Series {
                    label: format!("Theorem 1 bound, level {q}"),
                    points,
                    color: palette(q as usize),
                    dashed: true,
                    markers: false,
                });
            }
        }
        let mut notes = Vec::new();
        for a in &self.summary.adversaries {
            notes.push(format!("adversary: node {} ({})", a.node, a.detail));
        }
        if let Some(p) = &self.summary.processes {
            for c in &p.crashed {
                notes.push(format!("crashed: node {} at round {}", c.node, c.round));
            }
        }
        Figure {
            title: format!(
                "{}: {} over {} (f = {})",
                sc.name, sc.rule, sc.channel, sc.f
            ),
            x_label: "round k".into(),
            y_label: "relative error |xhat_i - x| / max(|x|, 1)".into(),
            log_y: true,
            series,
            notes,
            hline: Some((sc.tolerance, format!("tolerance {:e}", sc.tolerance))),
        }
    }

    /// The short human summary.
    pub fn human(&self) -> String {
        let s = &self.summary;
        let mut o = String::new();
        let regular = s.per_node.iter().filter(|n| n.role == "regular").count();
        let _ = writeln!(
            o,
            "{}: {} with f = {}, {} nodes ({} regular), {} rounds, seed {} [{}]",
            s.scenario,
            s.rule,
            s.f,
            s.per_node.len(),
            regular,
            s.rounds,
            s.seed,
            s.mode
        );
        let _ = writeln!(o, "  channel: {}", s.channel.model);
        for a in &s.adversaries {
            let _ = writeln!(o, "  adversary: node {} ({})", a.node, a.detail);
        }
        let verdict = if s.converged { "yes" } else { "NO" };
        let last = s
            .processes
            .as_ref()
            .map_or(s.rounds, |p| p.rounds_completed)
            .saturating_sub(1);
        let _ = writeln!(
            o,
            "  converged: {verdict} (every regular node's relative error below {:e} at round {last} of {})",
            s.tolerance, s.rounds
        );
        let worst = s
            .per_node
            .iter()
            .filter(|n| n.role == "regular")
            .max_by(|a, b| a.final_rel_error.total_cmp(&b.final_rel_error));
        if let Some(w) = worst {
            let _ = writeln!(
                o,
                "  final max relative error {:.3e} (node {}), max absolute error {:.3e}",
                s.final_max_rel_error, w.node, s.final_max_abs_error
            );
        }
        let c = &s.channel;
        let _ = writeln!(
            o,
            "  messages: {} sent, {} delivered ({} late), {} dropped, {} in flight at the end",
            c.sent, c.delivered, c.delayed, c.dropped, c.in_flight
        );
        if let Some(p) = &s.processes {
            for c in &p.crashed {
                let _ = writeln!(o, "  node {} died: silent from round {}", c.node, c.round);
            }
            if let Some(why) = &p.aborted {
                let _ = writeln!(
                    o,
                    "  run ended early after {} of {} rounds: {why}",
                    p.rounds_completed, s.rounds
                );
            }
            let _ = writeln!(
                o,
                "  frames refused: {} failed authentication, {} undecodable; IPC losses {}; left in /dev/shm: {}",
                p.auth_failures,
                p.bad_frames,
                p.ipc_losses,
                p.leftover_shm.len()
            );
        }
        let _ = writeln!(
            o,
            "  trace digest {}  ({:.3} s)",
            s.trace_digest, s.wall_seconds
        );
        o
    }
}
