//! Running a scenario in-process and the files a run leaves: `summary.json` and
//! `trajectory.csv` (the same shapes for every driver).

use anyhow::{Context, Result};
use scenario::Loaded;
use secest::channel::LinkCounts;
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
}

#[derive(Serialize)]
pub struct NodeSummary {
    pub node: usize,
    /// `"regular"` or `"adversary"`.
    pub role: &'static str,
    pub final_abs_error: f64,
    pub final_rel_error: f64,
    /// One entry per unstable or marginal mode.
    pub modes: Vec<NodeMode>,
    pub observer_spectral_radius: f64,
    pub refused: Refused,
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
pub struct Refused {
    pub messages: u64,
    pub undecodable: u64,
    pub malformed: u64,
    pub future_stamps: u64,
    pub non_finite_values: u64,
    pub open_loop_updates: u64,
    pub held_updates: u64,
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
    regular: Vec<bool>,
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

    let (fabs, frel) = trace.final_errors();
    let lambdas = sc.system.lambdas();
    let mut per_node = Vec::new();
    let (mut max_rel, mut max_abs) = (0.0_f64, 0.0_f64);
    for i in 0..sc.graph.len() {
        let regular = design.regular[i];
        if regular {
            max_rel = max_rel.max(frel[i]);
            max_abs = max_abs.max(fabs[i]);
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
        let s = outcome.node_stats[i];
        per_node.push(NodeSummary {
            node: i,
            role: if regular { "regular" } else { "adversary" },
            final_abs_error: fabs[i],
            final_rel_error: frel[i],
            modes,
            observer_spectral_radius: plan.observer.spectral_radius,
            refused: Refused {
                messages: s.messages,
                undecodable: s.undecodable,
                malformed: s.malformed,
                future_stamps: s.future_stamps,
                non_finite_values: s.non_finite_values,
                open_loop_updates: s.open_loop_updates,
                held_updates: s.held_updates,
            },
        });
    }
    let converged = per_node
        .iter()
        .filter(|n| n.role == "regular")
        .all(|n| n.final_rel_error < sc.tolerance);
    let summary = Summary {
        scenario: sc.name.clone(),
        source: loaded.source.clone(),
        description: loaded.description.clone(),
        mode: "in-process",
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
        channel: channel_summary(sc.channel.to_string(), &outcome.links),
        wall_seconds,
        trace_digest: trace.digest.hex(),
    };
    Ok(RunResult {
        summary,
        trace,
        regular: design.regular.clone(),
    })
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
                let role = if self.regular[i] {
                    "regular"
                } else {
                    "adversary"
                };
                writeln!(w, "{k},{i},{role},{:e},{:e}", abs[i], rel[i])?;
            }
        }
        w.flush()
            .with_context(|| format!("writing {}", traj_path.display()))?;
        Ok(vec![summary_path, traj_path])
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
        let _ = writeln!(
            o,
            "  converged: {verdict} (every regular node's relative error below {:e} at round {})",
            s.tolerance,
            s.rounds - 1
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
        let _ = writeln!(
            o,
            "  trace digest {}  ({:.3} s)",
            s.trace_digest, s.wall_seconds
        );
        o
    }
}
