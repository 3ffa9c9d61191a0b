//! Running a scenario in-process and the files a run leaves: `summary.json` and
//! `trajectory.csv` (the same shapes for every driver).

use anyhow::{Context, Result};
use scenario::Loaded;
use secest::channel::LinkCounts;
use secest::node::NodeStats;
use secest::sim::{simulate_threads as run_sim, Design};
use secest::trace::ErrorTrace;
pub use secest_ipc::wire::Refusals;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Serialize)]
pub struct Summary {
    pub scenario: String,
    pub source: String,
    /// The tool that wrote this (version, and the commit when built from git).
    pub tool_version: String,
    /// BLAKE3 of the scenario text; the text itself is `scenario.toml` beside this file.
    pub scenario_blake3: String,
    pub description: Option<String>,
    /// `"in-process"` or `"processes"`.
    pub mode: &'static str,
    pub rounds: u64,
    pub seed: u64,
    pub f: usize,
    pub rule: String,
    pub m: usize,
    pub threshold: usize,
    /// Every regular node within `tolerance` on every mode at the last round (the relative
    /// modal error of `secest::trace`), and every round recorded.
    pub converged: bool,
    /// Whether every condition of the algorithm's guarantee holds for the scenario (the
    /// verdict of `orchestrator check`, in check.txt): a run that does not converge where it
    /// does not hold contradicts no theorem.
    pub guarantee_holds: bool,
    pub tolerance: f64,
    /// The largest relative modal error `|zhat_ij - z_j| / max(|z_j|, 1, floor)` over regular
    /// nodes and modes at the last round: what `converged` is judged on.
    pub final_max_mode_error: f64,
    /// Where it is.
    pub worst_mode: Option<WorstMode>,
    /// The largest absolute modal error `|zhat_ij - z_j|` over regular nodes and modes.
    pub final_max_mode_abs_error: f64,
    /// Of the regular (node, mode) pairs judged at the last round (`modes_judged`), those
    /// within tolerance only by their rounding floor: an absolute error of at least
    /// `tolerance max(|z_j|, 1)` (a faster mode's size in the terms that give `z_j`).
    pub modes_at_floor: usize,
    /// Of them, those outside `tolerance max(|z_j|, 1)` whose mode's rounding floor is at
    /// least `max(|z_j|, 1)`: a faster mode's rounding could account for their whole error,
    /// so they cannot be judged, and the run is not called converged
    /// (`secest::trace::swamped`).
    pub modes_swamped: usize,
    pub modes_judged: usize,
    /// The first round from which every regular node stayed within `tolerance` on every
    /// mode through the last round (0: from the start), judged in every round as
    /// `converged` is in the last; null when the run did not converge. How fast the
    /// network settles, to compare attacks and channels by.
    pub settled_from_round: Option<u64>,
    /// The largest relative modal error of any regular node and mode in any round, and
    /// where: how far the estimates strayed. An estimate of 0 has a relative error of at
    /// most 1 (round 0 starts there), so above 1 the estimates were pushed away.
    pub peak_mode_error: Option<PeakModeError>,
    /// Whole-state relative error `|xhat_i - x| / max(|x|, 1)`, largest over regular nodes
    /// (not a verdict: the fastest mode dominates it).
    pub final_max_rel_error: f64,
    /// Whole-state absolute error `|xhat_i - x|`, largest over regular nodes.
    pub final_max_abs_error: f64,
    pub per_node: Vec<NodeSummary>,
    pub adversaries: Vec<AdversarySummary>,
    pub channel: ChannelSummary,
    pub wall_seconds: f64,
    /// XXH3-128 of every regular node's estimate bits over all rounds.
    pub trace_digest: String,
    /// The rows of `trajectory.csv` and `modes.csv` (`state.csv`, `estimates.csv`) are those
    /// of every `rows_every`-th round from 0 and of the last round (`--rows-every`; 1: every
    /// round). Everything else in this summary is over every round.
    pub rows_every: u64,
    /// Only for `"processes"`: what the runtime saw.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub processes: Option<ProcessInfo>,
    /// Only for a noisy plant: the steady-state mean-square errors and the yardstick.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseSummary>,
    /// Only where Theorem 1 applies ([`theorem1_window`]): its bound against the errors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theorem1: Option<Theorem1Summary>,
    /// Only where it applies to the scenario but the run left its hypotheses
    /// ([`theorem1_checked`]): why it was not checked.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theorem1_not_checked: Option<String>,
}

/// A noisy run's measure: with process and measurement noise the errors do not go to 0
/// (`converged` is then expected to be false); what is reported instead is each node's
/// mean-square modal error over the second half of the rounds, beside that of the
/// centralized Kalman filter over every regular node's measurements (no network, no
/// adversary) and its Riccati prediction. The paper gives no bound for noisy plants.
#[derive(Serialize)]
pub struct NoiseSummary {
    /// The rounds the mean is over: `from_round..rounds`.
    pub from_round: u64,
    pub rounds_counted: u64,
    /// Per mode: the centralized filter's measured and predicted MSE (absent when the filter
    /// cannot be designed: an unstable mode no regular node detects).
    pub centralized: Option<Vec<CentralizedMode>>,
    /// The largest ratio of a regular node's MSE to the centralized prediction, over nodes
    /// and modes: the price of the network and of resilience.
    pub max_mse_ratio: Option<f64>,
    /// What the theory says about these MSEs (`secest::msetheory`) and how this run compares.
    pub theory: TheoryCheck,
    pub per_node: Vec<NodeMse>,
}

/// How a noisy run's measured MSEs compare with what the theory says (`secest::msetheory`):
/// the local observers' exact Lyapunov predictions, and the hull-argument bounds for
/// consensus. One run's time average over the second half of the rounds: a fluctuation of
/// some per cent around an exact value is expected; a bound should hold with room.
#[derive(Serialize, Default)]
pub struct TheoryCheck {
    /// (node, mode) pairs with an exact prediction, and the range of measured / predicted.
    pub exact: usize,
    pub exact_ratio_min: Option<f64>,
    pub exact_ratio_max: Option<f64>,
    /// (node, mode) pairs with a bound, how many hold (measured <= bound), and the largest
    /// measured / bound.
    pub bounds: usize,
    pub bounds_hold: usize,
    pub bound_ratio_max: Option<f64>,
    /// Regular (node, mode) pairs the theory says nothing about, and the reasons.
    pub no_statement: usize,
    pub reasons: Vec<String>,
}

#[derive(Serialize)]
pub struct CentralizedMode {
    pub mode: usize,
    pub measured_mse: f64,
    pub predicted_mse: f64,
}

#[derive(Serialize)]
pub struct NodeMse {
    pub node: usize,
    pub role: &'static str,
    /// Per mode.
    pub mse: Vec<f64>,
    /// Per mode, `mse / predicted_mse` of the centralized filter.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ratio: Option<Vec<f64>>,
    /// Per mode: `"exact"` (the local observer's prediction), `"bound"` (an upper bound) or
    /// `"none"`, with the value in `theory_mse` (null for none).
    pub theory: Vec<&'static str>,
    pub theory_mse: Vec<Option<f64>>,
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
    /// Frames that failed authentication (`refused.bad_mac`), summed over every process
    /// (the orchestrator, the plant and the nodes).
    pub auth_failures: u64,
    /// Frames refused for what they are, before authentication: undecodable, another run's
    /// or addressee's, oversized (`refused.undecodable + wrong_run + oversized`), summed over
    /// every process.
    pub bad_frames: u64,
    /// Every refused frame by cause, summed over every process (replays included, which
    /// neither of the two counters above holds).
    pub refused: Refusals,
    /// The same per process that refused anything (`"orchestrator"`, `"plant"`, `"node 3"`).
    pub refused_by: Vec<ProcessRefusals>,
    /// Sends that the IPC layer did not deliver to a live recipient (0 when all is well).
    pub ipc_losses: u64,
    /// Resources removed after the run, and what was left in /dev/shm (should be empty).
    pub leftover_shm: Vec<String>,
    /// Where the time went (measurements of this machine at that moment, not results).
    pub timing: RunTiming,
    /// `--transport-adversary`: the compromised nodes' transport misbehaviour (reported with
    /// their strategies, `AdversarySummary::transport`).
    #[serde(skip)]
    pub transport_faults: Vec<(usize, secest_ipc::protocol::TransportFault)>,
    /// `--timing deadline` only (absent in lockstep): what the network itself did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deadline: Option<DeadlineSummary>,
}

/// A deadline-timed run (`--timing deadline`): the paper's erasure-and-delay channel as the
/// real network made it, measured by every receiver before the scenario's modelled channel.
#[derive(Serialize, Clone, Debug, Default)]
pub struct DeadlineSummary {
    pub period_ms: f64,
    /// The late window in rounds (`--window`): a frame up to this many rounds late is a
    /// delayed message, a later one an erasure.
    pub window: u64,
    /// Over every link that reported.
    pub network: NetTotals,
    pub per_link: Vec<NetLinkSummary>,
    /// Nodes that sent no network counts (stopped, or dead), or counts of only some of their
    /// in-links: their in-links are missing.
    pub unreported_links: Vec<usize>,
    pub per_node: Vec<DeadlineNode>,
    /// Reports that came after their round had been recorded without them.
    pub late_reports: u64,
    /// Rounds whose plant state frame missed its recording deadline (recorded with the
    /// orchestrator's own copy of the plant: the same bits).
    pub truth_missing: u64,
}

/// What the network did on a set of links.
#[derive(Serialize, Clone, Debug, Default)]
pub struct NetTotals {
    /// Rounds counted (on time + late + lost).
    pub frames: u64,
    pub on_time: u64,
    pub late: u64,
    pub lost: u64,
    /// Arrived after the late window (counted in `lost`).
    pub expired: u64,
    /// `lost / frames`, and its 95 % Wilson score interval.
    pub loss_rate: f64,
    pub loss_ci95: [f64; 2],
}

#[derive(Serialize, Clone, Debug, Default)]
pub struct NetLinkSummary {
    pub from: usize,
    pub to: usize,
    pub on_time: u64,
    /// `late[d - 1]`: frames `d` rounds late (the last class: that many or more).
    pub late: Vec<u64>,
    /// Mean lateness of the late frames, in rounds (the last class counted at its lower end).
    pub late_mean_rounds: f64,
    pub lost: u64,
    pub expired: u64,
    pub loss_rate: f64,
    /// The delay bound the link had, as its receiver measured it after the network and the
    /// modelled channel: the smallest `T` such that from round `T` on, the freshest value
    /// the receiver held from this sender was never more than `T` rounds old (one past the
    /// last round when the link was silent at the end). Theorem 1's window is the largest
    /// over the links between regular nodes that are `in_medag`.
    pub age_bound: u64,
    /// The sender is in one of the receiver's consensus neighbour sets `N_i^(j)`: the
    /// receiver's update uses its values (another in-neighbour's go unused).
    pub in_medag: bool,
}

/// One node in a deadline-timed run.
#[derive(Serialize, Clone, Debug, Default)]
pub struct DeadlineNode {
    pub node: usize,
    /// Rounds recorded without its report.
    pub missing_reports: u64,
    /// Its report of the last recorded round was missing: the node is then left out of the
    /// verdict (role `"unreported"`), as a crashed one is.
    pub missing_at_end: bool,
    /// The loss rate over its in-links, as it measured it (null when it sent no counts).
    pub in_loss_rate: Option<f64>,
    /// Its consensus-mode updates that ran open loop (too few values), as a fraction of
    /// rounds x consensus modes (null for a node without consensus modes).
    pub open_loop_fraction: Option<f64>,
    /// What Theorem 2 predicts for that fraction from the measured loss rate: `pbar(p, f, m)`
    /// (the probability that fewer than `2f+1` of `(m-1)f+1` neighbours deliver in a round;
    /// the paper's number for erasure-LFSE, which uses this round's values only; SW-LFSE's
    /// memory runs open loop far less often). 1 for `m <= 2` with `f >= 1`, whatever the
    /// loss rate: `(m-1)f+1 < 2f+1` values never suffice for erasure-LFSE.
    pub pbar_predicted: Option<f64>,
    /// Rounds it closed with its observer's prediction for a measurement that never came
    /// (null when it sent no counts).
    pub measurements_predicted: Option<u64>,
}

/// The 95 % Wilson score interval of `k` successes in `n` trials.
pub fn wilson95(k: u64, n: u64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (z, n, p) = (1.959_963_984_540_054, n as f64, k as f64 / n as f64);
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

fn net_totals<'a>(links: impl IntoIterator<Item = &'a secest_ipc::wire::NetLink>) -> NetTotals {
    let mut t = secest_ipc::wire::NetLink::default();
    for l in links {
        t.add(l);
    }
    let frames = t.rounds();
    NetTotals {
        frames,
        on_time: t.on_time,
        late: t.late_total(),
        lost: t.lost,
        expired: t.expired,
        loss_rate: if frames > 0 {
            t.lost as f64 / frames as f64
        } else {
            0.0
        },
        loss_ci95: wilson95(t.lost, frames),
    }
}

/// The summary of a deadline-timed run's network counts.
pub fn deadline_summary(
    sc: &secest::sim::Scenario,
    design: &Design,
    d: &secest_ipc::protocol::DeadlineOutcome,
    node_stats: &[NodeStats],
    rounds_completed: u64,
) -> DeadlineSummary {
    let per_link = d
        .links
        .iter()
        .map(|&((from, to), ref l)| {
            let late = l.late_total();
            let weighted: f64 = l
                .late
                .iter()
                .enumerate()
                .map(|(c, n)| (c + 1) as f64 * *n as f64)
                .sum();
            let frames = l.rounds();
            NetLinkSummary {
                from,
                to,
                on_time: l.on_time,
                late: l.late.clone(),
                late_mean_rounds: if late > 0 {
                    weighted / late as f64
                } else {
                    0.0
                },
                lost: l.lost,
                expired: l.expired,
                loss_rate: if frames > 0 {
                    l.lost as f64 / frames as f64
                } else {
                    0.0
                },
                age_bound: l.age_bound,
                in_medag: design
                    .plans
                    .get(to)
                    .is_some_and(|p| p.consensus.iter().any(|c| c.neighbours.contains(&from))),
            }
        })
        .collect();
    let per_node = (0..sc.graph.len())
        .map(|i| {
            let reported = !d.unreported_links.contains(&i);
            let t = net_totals(
                d.links
                    .iter()
                    .filter(|((_, to), _)| *to == i)
                    .map(|(_, l)| l),
            );
            let modes = design.plans[i].consensus.len() as u64;
            let open = node_stats.get(i).map_or(0, |s| s.open_loop_updates);
            let steps = modes.saturating_mul(rounds_completed);
            let p = (reported && t.frames > 0).then_some(t.loss_rate);
            DeadlineNode {
                node: i,
                missing_reports: d.missing_reports.get(i).copied().unwrap_or(0),
                missing_at_end: d.missing_at_end.get(i).copied().unwrap_or(false),
                in_loss_rate: p,
                open_loop_fraction: (reported && steps > 0).then(|| open as f64 / steps as f64),
                pbar_predicted: p
                    .filter(|_| modes > 0)
                    .map(|p| secest::theory::pbar(p, sc.f as u64, sc.m as u64)),
                measurements_predicted: d.predicted_measurements.get(i).copied().flatten(),
            }
        })
        .collect();
    DeadlineSummary {
        period_ms: d.period.as_secs_f64() * 1e3,
        window: d.window,
        network: net_totals(d.links.iter().map(|(_, l)| l)),
        per_link,
        unreported_links: d.unreported_links.clone(),
        per_node,
        late_reports: d.late_reports,
        truth_missing: d.truth_missing,
    }
}

/// The timing of a process run, beside `wall_seconds` (which starts once the processes are
/// started and ends with the last round).
#[derive(Serialize, Clone, Debug, Default)]
pub struct RunTiming {
    /// From the start of `run` (design phase, processes started, inboxes opened, round 0)
    /// to the first recorded round.
    pub launch_seconds: f64,
    /// From the first recorded round to the last (`rounds_completed - 1` rounds).
    pub rounds_seconds: f64,
    /// CPU seconds (user and system) that every process of the run (the orchestrator, the
    /// plant, the nodes) used in that interval, from each thread's `/proc/.../schedstat`.
    pub rounds_cpu_seconds: f64,
    /// How many times the node processes (all together), the plant and the orchestrator
    /// went to sleep on their doorbells in that interval: each sleep is a wake-up later.
    pub rounds_sleeps: Sleeps,
}

/// [`RunTiming::rounds_sleeps`], by process.
#[derive(Serialize, Clone, Copy, Debug, Default)]
pub struct Sleeps {
    /// The node processes, all together.
    pub nodes: u64,
    pub plant: u64,
    pub orchestrator: u64,
}

/// Theorem 1 (Corollary 1, Proposition 1) measured against the run: eq. (conv_rate), each
/// regular node's error on each mode of `Omega_U` under the bound of its MEDAG level, at
/// every kept round (`secest::trace::ErrorTrace::theorem1_check`). Present only where the
/// theorem applies: SW-LFSE or the median, check's guarantee, a channel of window (or delay
/// bound) `T`, a noise-free plant.
#[derive(Serialize, Clone, Debug)]
pub struct Theorem1Summary {
    /// `T` of the bound.
    pub window: u64,
    /// Where `window` comes from: `"channel"`, the scenario's channel model's window or delay
    /// bound; `"measured"` (deadline timing, where the real network comes before the modelled
    /// channel), the largest delay bound the regular nodes measured on their links from
    /// regular senders ([`measured_window`]).
    pub window_from: String,
    /// The scenario's channel's own window or delay bound (`window` itself unless measured).
    pub channel_window: u64,
    /// `true`: every compared (node, mode, round) is under its bound; `false`: some are
    /// not (`violations`); null: none could be compared (every bound was within its rounding
    /// slack, or no mode had a regular source to estimate its constants from).
    pub holds: Option<bool>,
    /// The (node, mode, round) triples compared, above the bound, and left out because the
    /// bound is within 1,000 times its rounding slack (rounding decides there).
    pub checked: u64,
    pub violations: u64,
    pub at_floor: u64,
    /// Left out because the node's report of the round missed its recording deadline
    /// (deadline timing: the node computed it, the orchestrator never saw it).
    pub unobserved: u64,
    /// The rounds looked at (every round, or those the trace kept for a large network).
    pub rounds_compared: u64,
    pub modes: Vec<Theorem1Mode>,
}

impl Theorem1Summary {
    /// `T = 3`, or, measured, `T = 5, the delay bound measured on the run's links; ...`.
    pub fn window_text(&self) -> String {
        window_text(
            self.window,
            (self.window_from == "measured").then_some(self.channel_window),
        )
    }
}

/// [`Theorem1Summary::window_text`] (also for the page, from `summary.json`; `channel`: the
/// channel's own `T` when `t` was measured).
pub fn window_text(t: u64, channel: Option<u64>) -> String {
    match channel {
        Some(c) => format!(
            "T = {t}, the delay bound measured on the run's links; the scenario's channel alone: {c}"
        ),
        None => format!("T = {t}"),
    }
}

#[derive(Serialize, Clone, Debug)]
pub struct Theorem1Mode {
    pub mode: usize,
    /// `|lambda_j|`, and the constants estimated from the run: `gamma` the slowest observer
    /// rate of the mode's sources, `beta` the smallest constant with `|e_l[k]| <= beta
    /// gamma^k` for every source `l`.
    pub abs_lambda: f64,
    pub beta: f64,
    pub gamma: f64,
    /// The deepest level of the mode's MEDAG.
    pub depth: usize,
    pub checked: u64,
    pub violations: u64,
    pub at_floor: u64,
    pub unobserved: u64,
    /// The smallest bound / error over the compared triples whose error is well above the
    /// rounding floor: how close the errors come to the bound (null: none that large).
    pub tightest: Option<f64>,
    pub first_violation: Option<Theorem1Violation>,
}

#[derive(Serialize, Clone, Debug)]
pub struct Theorem1Violation {
    pub node: usize,
    pub round: u64,
    pub level: usize,
    pub error: f64,
    pub bound: f64,
}

/// Deadline timing: Theorem 1's window as the run had it, the largest
/// [`age_bound`](NetLinkSummary::age_bound) of a link from a regular sender to a regular
/// receiver whose update uses its values ([`in_medag`](NetLinkSummary::in_medag); the
/// network in series with the modelled channel, as the receivers measured it); `None` in
/// lockstep, where the scenario's channel is the whole channel.
pub fn measured_window(processes: Option<&ProcessInfo>, regular: &[bool]) -> Option<u64> {
    let links = &processes?.deadline.as_ref()?.per_link;
    let regular = |i: usize| regular.get(i).copied().unwrap_or(true);
    Some(
        links
            .iter()
            .filter(|l| l.in_medag && regular(l.from) && regular(l.to))
            .map(|l| l.age_bound)
            .max()
            .unwrap_or(0),
    )
}

/// The worst error of a MEDAG level's nodes at one round, as the Theorem 1 figure draws it.
#[derive(Clone, Copy, Debug, PartialEq)]
enum LevelWorst {
    /// The largest error, above 0.
    Finite(f64),
    /// Some node's error is NaN or infinite: a violation, whatever the others are.
    NotFinite,
    /// Every error is 0 (nothing to draw on a log scale).
    Zero,
}

fn level_worst(errors: impl IntoIterator<Item = f64>) -> LevelWorst {
    let mut worst = 0.0_f64;
    for e in errors {
        if !e.is_finite() {
            return LevelWorst::NotFinite;
        }
        worst = worst.max(e.abs());
    }
    if worst > 0.0 {
        LevelWorst::Finite(worst)
    } else {
        LevelWorst::Zero
    }
}

/// The most modes [`RunResult::theorem1_figures`] draws (a figure each).
pub const THEOREM1_FIGURES: usize = 8;

/// Whether Theorem 1's bound applies to the run, and its window `T`: SW-LFSE or the median,
/// check's guarantee, a windowed channel, a noise-free plant.
pub fn theorem1_window(sc: &secest::sim::Scenario, guarantee: bool) -> Option<u64> {
    let rule = matches!(
        sc.rule,
        secest::rules::Rule::SwLfse | secest::rules::Rule::Median
    );
    if !(rule && guarantee) || sc.system.noise().is_some() {
        return None;
    }
    sc.channel.window_guarantee()
}

/// Whether Theorem 1 is checked on a run: its window `T` ([`theorem1_window`]), or why not.
/// `Err(None)`: it does not apply to the scenario; `Err(Some(why))`: it does, but the run
/// left its hypotheses: a node died (a crashed regular node is an adversary the design did
/// not count, its last values still in its neighbours' memories) or a regular node of a
/// deadline run sent no network counts (its in-links' delay bound is unknown; a report that
/// missed its deadline only leaves that round of that node out). In deadline timing the
/// window is the one the run had ([`measured_window`]): the real network's delays and losses
/// come before the modelled channel, and Corollary 1 holds with the delay bound of the two.
pub fn theorem1_checked(
    sc: &secest::sim::Scenario,
    design: &Design,
    guarantee: bool,
    processes: Option<&ProcessInfo>,
) -> std::result::Result<u64, Option<String>> {
    let t = theorem1_window(sc, guarantee).ok_or(None)?;
    let Some(p) = processes else {
        return Ok(t);
    };
    if let Some(c) = p.crashed.first() {
        return Err(Some(format!(
            "{} process(es) died (node {} at round {}): a dead regular node is an adversary the design did not count",
            p.crashed.len(),
            c.node,
            c.round
        )));
    }
    if let Some(d) = &p.deadline {
        // (A report that missed its deadline leaves out that node's round, not the run:
        // `unobserved`.) A regular node's delay bound is its own count.
        let silent: Vec<usize> = d
            .unreported_links
            .iter()
            .copied()
            .filter(|&i| design.regular.get(i).copied().unwrap_or(true))
            .collect();
        if let Some(i) = silent.first() {
            return Err(Some(format!(
                "{} regular node(s) sent no network counts (node {i}): the delay bound of their in-links is not known",
                silent.len()
            )));
        }
    }
    // (A bound past the run's end compares nothing; capped there, a count from another
    // process cannot overflow the bound's `T + 1`.)
    Ok(measured_window(processes, &design.regular).map_or(t, |w| w.min(sc.rounds)))
}

/// [`Theorem1Summary`] of a run checked with window `t` ([`theorem1_checked`]; `judged`:
/// the nodes to check; `measured`: `t` is the run's measured window).
fn theorem1_summary(
    sc: &secest::sim::Scenario,
    design: &Design,
    trace: &ErrorTrace,
    judged: &[bool],
    t: u64,
    measured: bool,
) -> Theorem1Summary {
    let constants = trace.theorem1(design, sc.f as u64, t);
    let checks = trace.theorem1_check(design, &constants, judged);
    let holds = secest::trace::rate_holds(&checks);
    let modes: Vec<Theorem1Mode> = checks
        .iter()
        .map(|c| Theorem1Mode {
            mode: c.mode,
            abs_lambda: c.constants.lambda,
            beta: c.constants.beta,
            gamma: c.constants.gamma,
            depth: c.depth,
            checked: c.checked,
            violations: c.violations,
            at_floor: c.at_floor,
            unobserved: c.unobserved,
            tightest: c.tightest,
            first_violation: c.first_violation.map(|v| Theorem1Violation {
                node: v.node,
                round: v.round,
                level: v.level,
                error: v.error,
                bound: v.bound,
            }),
        })
        .collect();
    Theorem1Summary {
        window: t,
        window_from: if measured { "measured" } else { "channel" }.into(),
        channel_window: sc.channel.window_guarantee().unwrap_or(t),
        holds,
        checked: modes.iter().map(|m| m.checked).sum(),
        violations: modes.iter().map(|m| m.violations).sum(),
        at_floor: modes.iter().map(|m| m.at_floor).sum(),
        unobserved: modes.iter().map(|m| m.unobserved).sum(),
        rounds_compared: trace.kept_rounds().len() as u64,
        modes,
    }
}

#[derive(Serialize, Clone, Debug)]
pub struct PeakModeError {
    pub error: f64,
    pub round: u64,
    pub node: usize,
    pub mode: usize,
}

#[derive(Serialize, Clone, Debug)]
pub struct WorstMode {
    pub node: usize,
    pub mode: usize,
    pub lambda: f64,
}

/// One process's refusals.
#[derive(Serialize, Clone, Debug)]
pub struct ProcessRefusals {
    pub process: String,
    #[serde(flatten)]
    pub refused: Refusals,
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
    /// The largest relative modal error of this node at the last round.
    pub final_max_mode_error: f64,
    /// Whole-state absolute error `|xhat_i - x|` at the last round.
    pub final_abs_error: f64,
    /// Whole-state relative error `|xhat_i - x| / max(|x|, 1)` at the last round.
    pub final_rel_error: f64,
    /// One entry per mode, in the modal order of `check`.
    pub modes: Vec<NodeMode>,
    pub observer_spectral_radius: f64,
    /// The library's own counters: messages handed to the node, and what it refused or
    /// could not do (undecodable, malformed, future stamps, non-finite values, open-loop and
    /// held updates).
    pub counters: NodeStats,
}

#[derive(Serialize)]
pub struct NodeMode {
    pub mode: usize,
    /// `lambda_j` (for a coordinate of a complex pair, the pair's real part).
    pub lambda: f64,
    /// `|lambda_j|` (of the pair, for a complex pair's coordinate).
    pub abs: f64,
    /// `"unstable"`, `"marginal"` or `"stable"` (the one classification rule of
    /// `secest::model`).
    pub kind: &'static str,
    /// `"source"` (detects it locally, with its observer), `"consensus"` (estimates it from
    /// its MEDAG neighbours) or `"local"` (a stable mode, estimated by its observer).
    pub role: &'static str,
    /// MEDAG level (0 for a source), null when the design phase could not place the node
    /// or the mode is stable.
    pub level: Option<usize>,
    /// `|zhat_ij - z_j|` at the last round.
    pub final_abs_error: f64,
    /// `|zhat_ij - z_j| / max(|z_j|, 1, floor)` at the last round.
    pub final_rel_error: f64,
}

#[derive(Serialize)]
pub struct AdversarySummary {
    pub node: usize,
    pub strategy: String,
    pub detail: String,
    /// `run --timing deadline --transport-adversary`: how it misbehaves on the transport
    /// besides what its frames say (`flood:5: sends every frame 5 times`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub transport: Option<String>,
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
    /// The scenario text as run (before `--seed`/`--rounds` overrides, which summary.json
    /// records).
    scenario_text: String,
    /// The files the rows were streamed to during the run ([`crate::stream`]).
    pub streamed: Vec<PathBuf>,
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

/// A rate as a CSV cell: empty when it is not a number (a link that sent nothing).
fn rate_cell(x: f64) -> String {
    if x.is_finite() {
        x.to_string()
    } else {
        String::new()
    }
}

/// A node's role as a CSV cell (`"?"` for a node the summary does not know: never, since
/// every link's ends are nodes of the graph).
fn role_cell<'a>(roles: &[&'a str], i: usize) -> &'a str {
    roles.get(i).copied().unwrap_or("?")
}

/// `links.csv`: the modelled channel's counts per link, in graph edge order, as
/// `summary.json`'s `channel.per_link` has them, with the ends' roles and each link's
/// erasure frequency (`dropped / sent`) and its 95 % Wilson score interval, for comparing a
/// link against the channel's `p` without parsing JSON.
pub fn links_csv(channel: &ChannelSummary, roles: &[&str]) -> String {
    let mut s = String::from(
        "from,to,from_role,to_role,sent,delivered,on_time,delayed,dropped,drop_rate,drop_ci95_lo,drop_ci95_hi\n",
    );
    for l in &channel.per_link {
        let (rate, ci) = if l.sent == 0 {
            (f64::NAN, [f64::NAN; 2])
        } else {
            (
                l.dropped as f64 / l.sent as f64,
                wilson95(l.dropped.min(l.sent), l.sent),
            )
        };
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            l.from,
            l.to,
            role_cell(roles, l.from),
            role_cell(roles, l.to),
            l.sent,
            l.delivered,
            l.delivered.saturating_sub(l.delayed),
            l.delayed,
            l.dropped,
            rate_cell(rate),
            rate_cell(ci[0]),
            rate_cell(ci[1]),
        );
    }
    s
}

/// `network-links.csv` (`run --timing deadline`): what the real network did per link, as
/// `processes.deadline.per_link` has it: on time, late by 1 .. W rounds (`late_W`: W or
/// more), lost, of them after the late window, the loss rate, and the delay bound the link
/// had (`age_bound`, after the modelled channel too).
pub fn network_links_csv(d: &DeadlineSummary, roles: &[&str]) -> String {
    let classes = d.per_link.iter().map(|l| l.late.len()).max().unwrap_or(0);
    let mut s = String::from("from,to,from_role,to_role,on_time");
    for c in 1..=classes {
        let _ = write!(s, ",late_{c}");
    }
    s.push_str(",late_mean_rounds,lost,expired,loss_rate,age_bound,in_medag\n");
    for l in &d.per_link {
        let _ = write!(
            s,
            "{},{},{},{},{}",
            l.from,
            l.to,
            role_cell(roles, l.from),
            role_cell(roles, l.to),
            l.on_time
        );
        for c in 0..classes {
            let _ = write!(s, ",{}", l.late.get(c).copied().unwrap_or(0));
        }
        let _ = writeln!(
            s,
            ",{},{},{},{},{},{}",
            rate_cell(l.late_mean_rounds),
            l.lost,
            l.expired,
            rate_cell(l.loss_rate),
            l.age_bound,
            l.in_medag
        );
    }
    s
}

/// Why an erasure-delay channel's delivered and dropped messages add up to more than it
/// sent.
pub const REPLAYS_COUNTED: &str = "erasure-delay: an erased message counts as dropped, and each replay of an older message as a late delivery, so delivered + dropped exceeds sent";

/// Runs the design phase and the simulator, a round's node steps on `threads` threads (0:
/// all cores; the same bits for any number), streaming the rows into `out`.
#[cfg(test)]
pub fn simulate(
    loaded: &Loaded,
    row_options: crate::stream::RowOptions,
    threads: usize,
    out: &Path,
) -> Result<RunResult> {
    simulate_designed(loaded, &design(loaded)?, row_options, threads, out)
}

/// The design phase of `loaded`, its errors named as such.
pub fn design(loaded: &Loaded) -> Result<Design> {
    Design::new(&loaded.scenario).with_context(|| format!("{}: design phase", loaded.source))
}

/// [`simulate`] with the design phase done ([`design`]: before `out` is claimed, so that a
/// scenario it refuses leaves no directory behind).
pub fn simulate_designed(
    loaded: &Loaded,
    design: &Design,
    row_options: crate::stream::RowOptions,
    threads: usize,
    out: &Path,
) -> Result<RunResult> {
    let sc = &loaded.scenario;
    let rows = crate::stream::Rows::create(out, sc, design, row_options)?;
    let mut trace = crate::stream::trace(sc, design, &rows, row_options.keep_estimates);
    let start = Instant::now();
    let outcome = run_sim(sc, design, &mut trace, threads)
        .with_context(|| format!("{}: simulation", loaded.source))?;
    let wall_seconds = start.elapsed().as_secs_f64();
    let streamed = rows.finish()?;
    let mut result = summarize(
        loaded,
        design,
        trace,
        &outcome.links,
        &outcome.node_stats,
        "in-process",
        wall_seconds,
        None,
    );
    result.streamed = streamed;
    result.summary.rows_every = row_options.every.max(1);
    Ok(result)
}

/// A node's role in the outputs: `"crashed"` (a process that died), `"regular"` or
/// `"adversary"` (as the design says).
pub fn role(crashed: bool, design_regular: bool) -> &'static str {
    match (crashed, design_regular) {
        (true, _) => "crashed",
        (false, true) => "regular",
        (false, false) => "adversary",
    }
}

fn noise_summary(
    sc: &secest::sim::Scenario,
    design: &Design,
    trace: &ErrorTrace,
    roles: &[&'static str],
) -> Option<NoiseSummary> {
    let m = trace.steady_mse()?;
    let n = trace.modes();
    let theory = secest::msetheory::steady_mse_theory(sc, design);
    let theory_of = |i: usize, j: usize| theory.as_ref().map(|t| &t[i][j]);
    let mut check = TheoryCheck::default();
    for i in (0..trace.nodes).filter(|&i| roles[i] == "regular") {
        for j in 0..n {
            let measured = m.node(i, j, n);
            match theory_of(i, j) {
                Some(secest::msetheory::MseTheory::Exact(p)) => {
                    let r = measured / p;
                    check.exact += 1;
                    check.exact_ratio_min = Some(check.exact_ratio_min.map_or(r, |a| a.min(r)));
                    check.exact_ratio_max = Some(check.exact_ratio_max.map_or(r, |a| a.max(r)));
                }
                Some(secest::msetheory::MseTheory::Bound(b)) => {
                    let r = measured / b;
                    check.bounds += 1;
                    if measured <= *b {
                        check.bounds_hold += 1;
                    }
                    check.bound_ratio_max = Some(check.bound_ratio_max.map_or(r, |a| a.max(r)));
                }
                Some(secest::msetheory::MseTheory::None(why)) => {
                    check.no_statement += 1;
                    if !check.reasons.contains(why) {
                        check.reasons.push(why.clone());
                    }
                }
                None => check.no_statement += 1,
            }
        }
    }
    let centralized: Option<Vec<CentralizedMode>> = (0..n)
        .map(|j| {
            m.centralized(j)
                .map(|(measured, predicted)| CentralizedMode {
                    mode: j,
                    measured_mse: measured,
                    predicted_mse: predicted,
                })
        })
        .collect();
    let per_node: Vec<NodeMse> = (0..trace.nodes)
        .map(|i| {
            let mse: Vec<f64> = (0..n).map(|j| m.node(i, j, n)).collect();
            let ratio = centralized.as_ref().map(|c| {
                mse.iter()
                    .zip(c)
                    .map(|(e, c)| e / c.predicted_mse)
                    .collect()
            });
            NodeMse {
                node: i,
                role: roles[i],
                mse,
                ratio,
                theory: (0..n)
                    .map(|j| theory_of(i, j).map_or("none", |t| t.kind()))
                    .collect(),
                theory_mse: (0..n)
                    .map(|j| theory_of(i, j).and_then(|t| t.value()))
                    .collect(),
            }
        })
        .collect();
    let max_mse_ratio = centralized.as_ref().map(|_| {
        per_node
            .iter()
            .filter(|p| p.role == "regular")
            .flat_map(|p| p.ratio.iter().flatten().copied())
            .fold(0.0_f64, f64::max)
    });
    Some(NoiseSummary {
        from_round: m.from,
        rounds_counted: m.rounds,
        centralized,
        max_mse_ratio,
        theory: check,
        per_node,
    })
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
    // Deadline timing: a live node whose report of the last round was not in by its
    // recording deadline (stopped, or too slow) cannot be judged at that round.
    let unreported: Vec<usize> = processes
        .as_ref()
        .and_then(|p| p.deadline.as_ref())
        .map(|d| {
            d.per_node
                .iter()
                .filter(|n| n.missing_at_end)
                .map(|n| n.node)
                .collect()
        })
        .unwrap_or_default();
    let regular: Vec<bool> = (0..sc.graph.len())
        .map(|i| design.regular[i] && !crashed.contains(&i) && !unreported.contains(&i))
        .collect();
    let roles: Vec<&'static str> = (0..sc.graph.len())
        .map(|i| match role(crashed.contains(&i), design.regular[i]) {
            "regular" if unreported.contains(&i) => "unreported",
            r => r,
        })
        .collect();
    let (fabs, frel) = trace.final_errors();
    let (fabs, frel) = (fabs.to_vec(), frel.to_vec());
    let lambdas = sc.system.lambdas();
    let modal = sc.system.modal();
    let tol = sc.tolerance;
    let last = trace.rounds.checked_sub(1);
    let mut per_node = Vec::new();
    let (mut max_rel, mut max_abs) = (0.0_f64, 0.0_f64);
    #[allow(clippy::needless_range_loop)]
    for i in 0..sc.graph.len() {
        let fa = fabs.get(i).copied().unwrap_or(f64::NAN);
        let fr = frel.get(i).copied().unwrap_or(f64::NAN);
        if regular[i] {
            // A NaN error must show, not vanish in max().
            max_rel = if fr.is_nan() || max_rel.is_nan() {
                f64::NAN
            } else {
                max_rel.max(fr)
            };
            max_abs = max_abs.max(fa);
        }
        let plan = &design.plans[i];
        let modes = (0..lambdas.len())
            .map(|j| {
                let consensus = plan.consensus.iter().find(|c| c.mode == j);
                let unstable = modal.in_lambda_u(j);
                NodeMode {
                    mode: j,
                    lambda: lambdas[j],
                    abs: modal.modulus(j),
                    kind: if modal.is_marginal(j) {
                        "marginal"
                    } else if unstable {
                        "unstable"
                    } else {
                        "stable"
                    },
                    role: match (consensus.is_some(), unstable) {
                        (true, _) => "consensus",
                        (false, true) => "source",
                        (false, false) => "local",
                    },
                    level: match (consensus, unstable) {
                        (Some(c), _) => c.level,
                        (None, true) => Some(0),
                        (None, false) => None,
                    },
                    final_abs_error: last.map_or(f64::NAN, |k| trace.modal_error(k, i, j)),
                    final_rel_error: last.map_or(f64::NAN, |k| trace.mode_rel_error(k, i, j, tol)),
                }
            })
            .collect();
        let s = node_stats.get(i).copied().unwrap_or_default();
        per_node.push(NodeSummary {
            node: i,
            role: roles[i],
            final_max_mode_error: last.map_or(f64::NAN, |k| trace.worst_mode(k, i, tol).1),
            final_abs_error: fa,
            final_rel_error: fr,
            modes,
            observer_spectral_radius: plan.observer.spectral_radius,
            counters: s,
        });
    }
    let complete = processes
        .as_ref()
        .is_none_or(|p| p.rounds_completed == sc.rounds);
    let verdict = trace.verdict(&regular, tol);
    let converged = complete && verdict.converged;
    let (check_text, guarantee) = match crate::check::analyse(loaded) {
        Ok(r) => (r.human(), r.guarantee.holds),
        Err(e) => (format!("{e:#}"), false),
    };
    let theorem1 = theorem1_checked(sc, design, guarantee, processes.as_ref());
    let summary = Summary {
        scenario: sc.name.clone(),
        source: loaded.source.clone(),
        tool_version: crate::experiment::tool_version(),
        scenario_blake3: blake3::hash(loaded.text.as_bytes()).to_hex().to_string(),
        description: loaded.description.clone(),
        mode,
        rounds: sc.rounds,
        seed: sc.seed,
        f: sc.f,
        rule: sc.rule.to_string(),
        m: sc.m,
        threshold: sc.threshold(),
        converged,
        guarantee_holds: guarantee,
        tolerance: sc.tolerance,
        final_max_mode_error: verdict.max_mode_error,
        worst_mode: verdict.worst.map(|(node, mode)| WorstMode {
            node,
            mode,
            lambda: lambdas[mode],
        }),
        final_max_mode_abs_error: verdict.max_mode_abs_error,
        modes_at_floor: verdict.at_floor,
        modes_swamped: verdict.swamped,
        modes_judged: verdict.pairs,
        settled_from_round: trace
            .settling()
            .and_then(|st| st.settled_from(trace.rounds))
            .filter(|_| converged),
        peak_mode_error: trace.settling().and_then(|st| st.peak).map(
            |(error, round, node, mode)| PeakModeError {
                error,
                round,
                node,
                mode,
            },
        ),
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
                transport: processes.as_ref().and_then(|p| {
                    p.transport_faults
                        .iter()
                        .find(|(n, _)| n == i)
                        .map(|(_, f)| f.to_string())
                }),
            })
            .collect(),
        channel: channel_summary(sc.channel.to_string(), links),
        wall_seconds,
        trace_digest: trace.digest.hex(),
        rows_every: 1,
        theorem1_not_checked: theorem1.clone().err().flatten(),
        theorem1: theorem1.ok().map(|t| {
            let measured = processes.as_ref().is_some_and(|p| p.deadline.is_some());
            theorem1_summary(sc, design, &trace, &regular, t, measured)
        }),
        processes,
        noise: noise_summary(sc, design, &trace, &roles),
    };
    RunResult {
        summary,
        trace,
        design: design.clone(),
        scenario: sc.clone(),
        check_text,
        scenario_text: loaded.text.clone(),
        streamed: Vec::new(),
        roles,
    }
}

impl RunResult {
    /// Writes `summary.json` and `trajectory.csv` into `dir`; returns their paths.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        let summary_path = dir.join("summary.json");
        let json = crate::json::to_string(&self.summary)?;
        std::fs::write(&summary_path, json)
            .with_context(|| format!("writing {}", summary_path.display()))?;

        // trajectory.csv, modes.csv (and state.csv, estimates.csv) were streamed during the
        // run: crate::stream.
        let scenario_path = dir.join("scenario.toml");
        std::fs::write(&scenario_path, &self.scenario_text)
            .with_context(|| format!("writing {}", scenario_path.display()))?;
        let mut written = vec![summary_path, scenario_path];
        let links_path = dir.join("links.csv");
        std::fs::write(&links_path, links_csv(&self.summary.channel, &self.roles))
            .with_context(|| format!("writing {}", links_path.display()))?;
        written.push(links_path);
        if let Some(d) = self
            .summary
            .processes
            .as_ref()
            .and_then(|p| p.deadline.as_ref())
        {
            let path = dir.join("network-links.csv");
            std::fs::write(&path, network_links_csv(d, &self.roles))
                .with_context(|| format!("writing {}", path.display()))?;
            written.push(path);
        }
        written.extend(self.streamed.iter().cloned());
        written.extend(crate::plot::write(&self.error_figure(), dir, "errors")?);
        for (j, fig) in self.theorem1_figures() {
            written.extend(crate::plot::write(
                &fig,
                dir,
                &format!("theorem1-mode-{j}"),
            )?);
        }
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

    /// Every regular node's largest relative modal error against the round (log scale), coloured by its
    /// MEDAG level (the deepest over its consensus modes; sources are level 0), with the
    /// Theorem 1 bound per level where the theorem applies.
    pub fn error_figure(&self) -> crate::plot::Figure {
        use crate::plot::{palette, Figure, Series};
        let sc = &self.scenario;
        let tol = sc.tolerance;
        // The kept rounds (about crate::stream::PLOT_POINTS of them; every round of a trace
        // that keeps them all, thinned to as many).
        let kept = self.trace.kept_rounds();
        let stride = (kept.len() / crate::stream::PLOT_POINTS as usize).max(1);
        let ks: Vec<u64> = kept.into_iter().step_by(stride).collect();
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
        let mut regular: Vec<usize> = (0..self.trace.nodes)
            .filter(|&i| self.roles[i] == "regular")
            .collect();
        // The legend lists the levels in order (unplaced nodes last).
        regular.sort_by_key(|&i| (level_of(i).map_or(usize::MAX, |l| l), i));
        if regular.len() <= 60 {
            // Every node its own line (a round's worst errors computed once for all nodes).
            let worsts: Vec<Vec<f64>> = ks
                .iter()
                .map(|&k| {
                    let mut w = Vec::new();
                    self.trace.worst_mode_errors(k, tol, &mut w);
                    w
                })
                .collect();
            let mut labelled = std::collections::BTreeSet::new();
            for &i in &regular {
                let lvl = level_of(i);
                let label = if labelled.insert(lvl) {
                    level_label(lvl)
                } else {
                    String::new()
                };
                let points = ks
                    .iter()
                    .zip(&worsts)
                    .map(|(&k, w)| (k as f64, w.get(i).copied().unwrap_or(f64::NAN).max(1e-17)))
                    .collect();
                series.push(Series {
                    label,
                    points,
                    color: palette(lvl.unwrap_or(7)),
                    dashed: false,
                    markers: false,
                    line: true,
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
            let keys: Vec<Option<usize>> = keys.into_iter().collect();
            // Each round's worst errors once for all nodes, then each band's largest (a
            // maximum, whatever the order of its members).
            let band: Vec<(usize, usize)> = regular
                .iter()
                .filter_map(|&i| {
                    let b = keys.iter().position(|&key| key == band_of(level_of(i)))?;
                    Some((i, b))
                })
                .collect();
            let mut points: Vec<Vec<(f64, f64)>> = vec![Vec::with_capacity(ks.len()); keys.len()];
            let mut w = Vec::new();
            for &k in &ks {
                self.trace.worst_mode_errors(k, tol, &mut w);
                let mut top = vec![1e-17; keys.len()];
                for &(i, b) in &band {
                    top[b] = f64::max(top[b], w.get(i).copied().unwrap_or(f64::NAN));
                }
                for (p, t) in points.iter_mut().zip(top) {
                    p.push((k as f64, t));
                }
            }
            for (b, (key, points)) in keys.iter().copied().zip(points).enumerate() {
                let members = band.iter().filter(|&&(_, m)| m == b).count();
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
                series.push(Series {
                    label: format!("{label} (worst of {members} nodes)"),
                    points,
                    color: palette(key.unwrap_or(7)),
                    dashed: false,
                    markers: false,
                    line: true,
                });
            }
        }
        // Theorem 1 / Corollary 1 / Proposition 1 where they apply: the bound on the
        // consensus-mode part of the error, in the plotted (relative) units.
        // (The window summary.json's check used: `theorem1_checked`, once per run.)
        if let Some(t) = self.summary.theorem1.as_ref().map(|t| t.window) {
            let constants = self.trace.theorem1(&self.design, sc.f as u64, t);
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
                let points: Vec<(f64, f64)> = ks
                    .iter()
                    .filter_map(|&k| {
                        // In the plotted units: the bound on |e_ij| over the mode's normaliser,
                        // the largest over the modes of Omega_U.
                        // No lower than the mode's rounding floor: the theorem is about
                        // exact arithmetic, and errors under the floor are rounding (the
                        // verdict and the fit of beta leave them out too).
                        let mut v = 0.0_f64;
                        for (j, th) in &constants {
                            let b = th.bound(q, k)?.max(self.trace.error_floor(k, *j));
                            v = v.max(b / self.trace.mode_scale(k, *j, tol));
                        }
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
                    line: true,
                });
            }
        }
        let mut notes = Vec::new();
        if series
            .iter()
            .any(|s| s.label.starts_with("Theorem 1 bound"))
        {
            notes.push(
                "Theorem 1 bounds: never drawn under a mode's rounding floor (errors there are floating-point rounding)"
                    .to_string(),
            );
        }
        let floor = series.iter().any(|s| s.points.iter().any(|p| p.1 <= 1e-17));
        if floor {
            notes.push(
                "errors below 1e-17 (exact zeros: the estimate equals z_j to the last bit) are drawn at 1e-17"
                    .to_string(),
            );
        }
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
            y_label: "largest relative modal error max_j |zhat_ij - z_j| / max(|z_j|, 1, floor)"
                .into(),
            log_y: true,
            series,
            notes,
            hline: Some((sc.tolerance, format!("tolerance {:e}", sc.tolerance))),
            x_ticks: crate::plot::XTicks::Integer,
        }
    }

    /// Theorem 1 mode by mode, where it applies (the modes of `Omega_U` with constants, at
    /// most [`THEOREM1_FIGURES`] of them): per MEDAG level, the worst absolute error of its
    /// regular nodes on that mode (solid) under the level's bound (dashed, the same colour),
    /// drawn where `summary.json`'s `theorem1` compares them (above 1,000 times the bound's
    /// rounding slack). Level 0 is the sources, whose bound `beta gamma^k` is the fit itself.
    pub fn theorem1_figures(&self) -> Vec<(usize, crate::plot::Figure)> {
        use crate::plot::{palette, Figure, Series};
        let sc = &self.scenario;
        let Some(t) = self.summary.theorem1.as_ref().map(|t| t.window) else {
            return Vec::new();
        };
        let constants = self.trace.theorem1(&self.design, sc.f as u64, t);
        let kept = self.trace.kept_rounds();
        let stride = (kept.len() / crate::stream::PLOT_POINTS as usize).max(1);
        let ks: Vec<u64> = kept.into_iter().step_by(stride).collect();
        let judged = |i: usize| self.roles.get(i) == Some(&"regular");
        let mut figures = Vec::new();
        for (j, th) in &constants {
            if figures.len() == THEOREM1_FIGURES {
                break;
            }
            let Some(medag) = self.design.medags.iter().find(|m| m.mode == *j) else {
                continue;
            };
            let pair = match self.trace.modal().block_of(*j) {
                Some(&secest::realform::Block::Pair { at, .. }) if th.pair => Some(at),
                _ => None,
            };
            if pair.is_some_and(|at| at != *j) {
                // A pair's second coordinate: the first's figure is the pair's.
                continue;
            }
            let error = |k: u64, i: usize| self.trace.block_error(k, i, *j);
            let depth = medag.depth();
            // At most eight levels: every one, or the sources, the deepest and six between.
            let mut qs: Vec<usize> = if depth < 8 {
                (0..=depth).collect()
            } else {
                (0..8).map(|i| i * depth / 7).collect()
            };
            qs.dedup();
            let width = th.nodes.saturating_sub(2 * th.f + 1).max(1) as f64;
            let mut series = Vec::new();
            // The rounds where some level's node has a NaN or infinite error (once per level):
            // no point of the curve, a violation of the check; marked at the top of the figure.
            let mut not_finite: Vec<u64> = Vec::new();
            for &q in &qs {
                let nodes: Vec<usize> = (0..medag.level.len())
                    .filter(|&i| judged(i) && medag.level[i] == Some(q))
                    .collect();
                if nodes.is_empty() {
                    continue;
                }
                let mut worst: Vec<(f64, f64)> = Vec::new();
                for &k in &ks {
                    // (Without the rounds whose reports missed their deadline, as the check.)
                    let errors = nodes
                        .iter()
                        .filter(|&&i| self.trace.observed(k, i))
                        .map(|&i| error(k, i));
                    match level_worst(errors) {
                        LevelWorst::Finite(e) => worst.push((k as f64, e)),
                        LevelWorst::NotFinite => not_finite.push(k),
                        LevelWorst::Zero => {}
                    }
                }
                let bound: Vec<(f64, f64)> = ks
                    .iter()
                    .filter_map(|&k| {
                        let b = th.bound(q as u64, k)?;
                        let slack = secest::trace::rounding_slack(
                            th,
                            q as u64,
                            self.trace.error_floor(k, *j),
                        );
                        (b >= 1e3 * slack && b > 0.0 && b.is_finite()).then_some((k as f64, b))
                    })
                    .collect();
                let name = if q == 0 {
                    "sources".to_string()
                } else {
                    format!("level {q}")
                };
                series.push(Series {
                    label: format!("{name}: worst of {} nodes", nodes.len()),
                    points: worst,
                    color: palette(q),
                    dashed: false,
                    markers: false,
                    line: true,
                });
                if !bound.is_empty() {
                    series.push(Series {
                        label: if q == 0 {
                            "sources: beta gamma^k (the fit)".to_string()
                        } else {
                            format!("level {q}: Theorem 1 bound")
                        },
                        points: bound,
                        color: palette(q),
                        dashed: true,
                        markers: false,
                        line: true,
                    });
                }
            }
            if !not_finite.is_empty() {
                let top = series
                    .iter()
                    .flat_map(|s| s.points.iter().map(|p| p.1))
                    .filter(|y| y.is_finite())
                    .fold(f64::MIN_POSITIVE, f64::max);
                series.push(Series {
                    label: format!(
                        "NaN or infinite error (a violation), at {} (level, round)s: drawn at the top",
                        not_finite.len()
                    ),
                    points: not_finite.iter().map(|&k| (k as f64, top)).collect(),
                    color: plotters::style::BLACK,
                    dashed: false,
                    markers: true,
                    line: false,
                });
            }
            let mut notes = vec![
                format!("{} over {} (f = {})", sc.rule, sc.channel, sc.f),
                format!(
                    "beta = {:.3e}, gamma = {:.4}, |lambda| = {:.4}, N - (2f+1) = {}, T = {}",
                    th.beta, th.gamma, th.lambda, width, th.t
                ),
            ];
            notes.push(
                "bounds drawn where they are compared: above 1,000 times their rounding slack"
                    .to_string(),
            );
            if pair.is_some() {
                notes.push("a complex pair: the 2-norm of its two coordinates' errors".into());
            }
            if qs.len() < depth + 1 {
                notes.push(format!("{} of the {} levels drawn", qs.len(), depth + 1));
            }
            figures.push((
                *j,
                Figure {
                    title: match pair {
                        Some(at) => format!(
                            "{}: Theorem 1, modes {at} and {} (a complex pair, |lambda| = {:.4})",
                            sc.name,
                            at + 1,
                            th.lambda
                        ),
                        None => format!(
                            "{}: Theorem 1, mode {j} (lambda = {:.4})",
                            sc.name,
                            sc.system.lambdas()[*j]
                        ),
                    },
                    x_label: "round k".into(),
                    y_label: "absolute modal error |zhat_ij - z_j|".into(),
                    log_y: true,
                    series,
                    notes,
                    hline: None,
                    x_ticks: crate::plot::XTicks::Integer,
                },
            ));
        }
        figures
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
            if let Some(t) = &a.transport {
                let _ = writeln!(o, "    on the transport: {t}");
            }
        }
        let _ = writeln!(o, "  converged: {}", convergence_line(s));
        if let Some(nz) = &s.noise {
            let _ = writeln!(
                o,
                "  noisy plant: errors do not go to 0 (no convergence is expected); mean-square modal errors over rounds {} to {}:",
                nz.from_round,
                s.rounds.saturating_sub(1)
            );
            if let Some(c) = &nz.centralized {
                for m in c {
                    let _ = writeln!(
                        o,
                        "    mode {}: centralized Kalman filter {:.4e} (its Riccati prediction {:.4e})",
                        m.mode, m.measured_mse, m.predicted_mse
                    );
                }
            }
            if let Some(r) = nz.max_mse_ratio {
                let _ = writeln!(
                    o,
                    "    largest regular node MSE / centralized prediction: {r:.3} (the price of the network and of resilience)"
                );
            }
            let t = &nz.theory;
            if let (Some(a), Some(b)) = (t.exact_ratio_min, t.exact_ratio_max) {
                let _ = writeln!(
                    o,
                    "    theory, local observers: {} (node, mode) pairs predicted exactly (Lyapunov); measured / predicted {a:.3} to {b:.3} (one run's time average)",
                    t.exact
                );
            }
            if let Some(r) = t.bound_ratio_max {
                let _ = writeln!(
                    o,
                    "    theory, consensus: {} of {} (node, mode) bounds hold (hull argument); largest measured / bound {r:.3}",
                    t.bounds_hold, t.bounds
                );
            }
            if t.no_statement > 0 {
                let _ = writeln!(
                    o,
                    "    theory says nothing about {} (node, mode) pairs: {}",
                    t.no_statement,
                    t.reasons.join("; ")
                );
            }
        }
        if let Some(w) = &s.worst_mode {
            let _ = writeln!(
                o,
                "  final max modal error {:.3e} relative (node {}, mode {}, lambda = {:.6}); the largest absolute one, at any node and mode, {:.3e}",
                s.final_max_mode_error, w.node, w.mode, w.lambda, s.final_max_mode_abs_error
            );
        }
        if let Some(k) = s.settled_from_round {
            let _ = writeln!(
                o,
                "  within tolerance from round {k} on (every regular node, every mode)"
            );
        }
        if let Some(p) = &s.peak_mode_error {
            let _ = writeln!(
                o,
                "  largest relative modal error of the run {:.3e} (round {}, node {}, mode {}){}",
                p.error,
                p.round,
                p.node,
                p.mode,
                if p.error > 1.0 {
                    ": above 1, an estimate was further from the state than 0 is (an attack, or an observer's transient)"
                } else {
                    ""
                }
            );
        }
        if s.modes_at_floor > 0 {
            let _ = writeln!(
                o,
                "  {} of {} (node, mode) pairs are within tolerance only at their rounding floor: their absolute errors are at least tolerance x max(|z_j|, 1), set by a faster mode in the terms of z_j (docs/model.md, Convergence)",
                s.modes_at_floor, s.modes_judged
            );
        }
        if s.modes_swamped > 0 {
            let _ = writeln!(
                o,
                "  {} of {} (node, mode) pairs cannot be judged: their mode is swamped, the rounding floor set by a faster mode is at least the mode's own size, so rounding could account for an estimate of 0 or of the wrong sign; they are not counted as converged (fewer rounds resolve them; docs/model.md, Convergence)",
                s.modes_swamped, s.modes_judged
            );
        }
        if let Some(why) = &s.theorem1_not_checked {
            let _ = writeln!(o, "  Theorem 1 not checked: {why}");
        }
        if let Some(t) = &s.theorem1 {
            let mut rounding = if t.at_floor > 0 {
                format!(
                    "; {} more left out, their bound within rounding",
                    t.at_floor
                )
            } else {
                String::new()
            };
            if t.unobserved > 0 {
                let _ = write!(
                    rounding,
                    "; {} without the node's report, which missed its recording deadline",
                    t.unobserved
                );
            }
            match t.holds {
                Some(true) => {
                    let tight = t
                        .modes
                        .iter()
                        .filter_map(|m| m.tightest)
                        .fold(f64::INFINITY, f64::min);
                    let tight = if tight.is_finite() {
                        format!("; the closest error is {tight:.3e} times under its bound")
                    } else {
                        String::new()
                    };
                    let _ = writeln!(
                        o,
                        "  Theorem 1 ({}): every regular node's error under the bound of its MEDAG level, at all {} (node, mode, round) triples compared{rounding}{tight}",
                        t.window_text(),
                        t.checked
                    );
                }
                Some(false) => {
                    let _ = writeln!(
                        o,
                        "  Theorem 1 ({}): {} of {} (node, mode, round) triples compared are ABOVE the bound of their MEDAG level{rounding}",
                        t.window_text(),
                        t.violations,
                        t.checked
                    );
                    for m in &t.modes {
                        if let Some(v) = &m.first_violation {
                            let _ = writeln!(
                                o,
                                "    mode {}: first node {} (level {}) at round {}: error {:.3e} over the bound {:.3e} ({} triples above it)",
                                m.mode, v.node, v.level, v.round, v.error, v.bound, m.violations
                            );
                        }
                    }
                }
                None => {
                    let _ = writeln!(
                        o,
                        "  Theorem 1 ({}): undecided, no (node, mode, round) triple could be compared{rounding}",
                        t.window_text()
                    );
                }
            }
        }
        let _ = writeln!(
            o,
            "  whole state: max relative error {:.3e}, max absolute error {:.3e} (not a verdict: the fastest mode dominates it)",
            s.final_max_rel_error, s.final_max_abs_error
        );
        let c = &s.channel;
        let deadline = s.processes.as_ref().and_then(|p| p.deadline.as_ref());
        if let Some(d) = deadline {
            // What the real network did comes first: the channel's counts below are the
            // scenario's model applied to what the network delivered.
            let n = &d.network;
            let _ = writeln!(
                o,
                "  network (deadline timing, {} ms rounds, late window {}): {} frames, {} on time, {} late (past their round's deadline, inside the window), {} lost ({} after the window); loss rate {:.4} (95 % CI {:.4}..{:.4})",
                d.period_ms,
                d.window,
                n.frames,
                n.on_time,
                n.late,
                n.lost,
                n.expired,
                n.loss_rate,
                n.loss_ci95[0],
                n.loss_ci95[1]
            );
        }
        let _ = writeln!(
            o,
            "  messages{}: {} sent, {} delivered ({} of them delayed by the channel model), {} dropped, {} in flight at the end",
            if deadline.is_some() {
                " (the scenario's channel, on what the network delivered)"
            } else {
                ""
            },
            c.sent,
            c.delivered,
            c.delayed,
            c.dropped,
            c.in_flight
        );
        if c.model.starts_with("erasure-delay") {
            let _ = writeln!(o, "    ({REPLAYS_COUNTED})");
        }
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
                "  frames refused: {} failed authentication, {} undecodable, {} of another run, {} oversized, {} replayed; IPC losses {}; left in /dev/shm: {}",
                p.refused.bad_mac,
                p.refused.undecodable,
                p.refused.wrong_run,
                p.refused.oversized,
                p.refused.replayed,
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

/// Why a run that recorded `done` of its `rounds` rounds is not judged (`None`: it recorded
/// them all), and how its last recorded round stood (`within` the tolerance `tol`): the
/// verdict line's and the run page's words.
pub fn not_judged(done: u64, rounds: u64, within: bool, tol: &str) -> Option<String> {
    if done >= rounds {
        return None;
    }
    if done == 0 {
        return Some(
            "the run ended before its first round was recorded, so it is not judged".into(),
        );
    }
    let who = if within { "every" } else { "not every" };
    Some(format!(
        "the run ended after {done} of {rounds} rounds, so it is not judged; at its last recorded round {}, {who} regular node was within {tol} on every mode",
        done - 1
    ))
}

/// The verdict's line: "yes" or "NO" and why. A run that ended early (a crash, a deadline,
/// an interrupt) is "NO" because not every round was recorded, whatever its last recorded
/// round's errors, and the line says so rather than blame the errors.
pub fn convergence_line(s: &Summary) -> String {
    let done = s
        .processes
        .as_ref()
        .map_or(s.rounds, |p| p.rounds_completed);
    let last = done.saturating_sub(1);
    let tol = s.tolerance;
    let within = s.final_max_mode_error < tol;
    if let Some(why) = not_judged(done, s.rounds, within, &format!("{tol:e}")) {
        return format!("NO ({why})");
    }
    let (verdict, criterion) = if s.converged {
        ("yes", "every regular node is")
    } else {
        ("NO", "not every regular node is")
    };
    let noisy = if s.noise.is_some() && !s.converged {
        "; a noisy plant's errors do not go to 0: see its mean-square errors below"
    } else if !s.converged && !s.guarantee_holds {
        "; the guarantee does not hold for this scenario: check.txt says which condition fails"
    } else if s.converged && !s.guarantee_holds {
        // (Past Theorem 2's criterion a run may well converge: the theorem is about the
        // mean over runs, which the run did not measure.)
        "; the guarantee does not hold for this scenario (check.txt says which condition fails), so the theory promises nothing of this run or of the mean over runs"
    } else {
        ""
    };
    format!(
        "{verdict} ({criterion} within {tol:e} on every mode at round {last} of {}{noisy})",
        s.rounds
    )
}

#[cfg(test)]
mod tests {
    /// The errors figure's Theorem 1 bounds lie over every error of their level they bound:
    /// the bound of exact arithmetic fell under the errors at the rounding floor (after
    /// about round 200 of the quickstart), which read as a violation of the theorem.
    #[test]
    fn the_plotted_theorem1_bounds_are_never_under_their_levels_errors() {
        let dir = std::env::temp_dir().join(format!("secest-bound-fig-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let text = scenario::embedded("quickstart").unwrap();
        let loaded = scenario::parse(text, "quickstart").unwrap();
        let rows = crate::stream::RowOptions {
            keep_estimates: false,
            every: 1000,
        };
        let result = super::simulate(&loaded, rows, 1, &dir).unwrap();
        let fig = result.error_figure();
        let mut checked = 0;
        for bound in fig
            .series
            .iter()
            .filter(|s| s.label.starts_with("Theorem 1 bound"))
        {
            let level = bound.label.trim_start_matches("Theorem 1 bound, level ");
            // A level's nodes: the series after its labelled one, until the next label.
            let mut mine = false;
            for s in &fig.series {
                if !s.label.is_empty() {
                    mine = s.label == format!("level {level}");
                }
                if !mine || s.dashed {
                    continue;
                }
                for &(k, b) in &bound.points {
                    let Some(&(_, e)) = s.points.iter().find(|p| p.0 == k) else {
                        continue;
                    };
                    assert!(
                        e <= b,
                        "level {level}, round {k}: error {e:e} over the bound {b:e}"
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 1000, "{checked} points compared");
        assert!(fig.notes.iter().any(|n| n.contains("rounding floor")));
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The Theorem 1 figures: one per mode of `Omega_U` (one for a complex pair), every
    /// level's worst error under its bound wherever the bound is drawn, and `summary.json`'s
    /// check saying it holds; none for a noisy plant, where the theorem does not apply.
    #[test]
    fn the_theorem1_figures_show_each_level_under_its_bound() {
        for (name, figures) in [
            ("quickstart", 2),
            ("oscillating-schedule", 2),
            ("noisy-plant", 0),
        ] {
            let dir = std::env::temp_dir().join(format!("secest-t1-{}-{name}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let loaded = scenario::parse(scenario::embedded(name).unwrap(), name).unwrap();
            let rows = crate::stream::RowOptions {
                keep_estimates: false,
                every: 1000,
            };
            let result = super::simulate(&loaded, rows, 1, &dir).unwrap();
            let figs = result.theorem1_figures();
            assert_eq!(figs.len(), figures, "{name}");
            let t = &result.summary.theorem1;
            if figures == 0 {
                assert!(t.is_none(), "{name}: no Theorem 1 for a noisy plant");
                assert!(
                    result.summary.guarantee_holds,
                    "{name}: left out for the noise, not the guarantee"
                );
                assert!(!result
                    .error_figure()
                    .series
                    .iter()
                    .any(|s| s.label.starts_with("Theorem 1")));
            } else {
                let t = t.as_ref().unwrap();
                assert_eq!((t.holds, t.violations), (Some(true), 0), "{name}");
                assert!(t.checked > 1000, "{name}: {}", t.checked);
            }
            for (j, fig) in &figs {
                let mut compared = 0;
                for bound in fig.series.iter().filter(|s| s.dashed) {
                    let level = bound.label.split(':').next().unwrap();
                    let worst = fig
                        .series
                        .iter()
                        .find(|s| !s.dashed && s.label.starts_with(&format!("{level}:")))
                        .unwrap();
                    for &(k, b) in &bound.points {
                        if let Some(&(_, e)) = worst.points.iter().find(|p| p.0 == k) {
                            // (Within the rounding slack, at most a thousandth of the bound.)
                            assert!(
                                e <= b * 1.001,
                                "{name}, mode {j}, {level}, round {k}: {e:e} > {b:e}"
                            );
                            compared += 1;
                        }
                    }
                }
                assert!(
                    compared > 100,
                    "{name}, mode {j}: {compared} points compared"
                );
            }
            std::fs::remove_dir_all(&dir).ok();
        }
    }

    /// `links.csv` is `summary.json`'s channel, link by link: its columns add up to the
    /// channel's totals, its roles are the nodes', and its erasure frequencies are the
    /// links' own (about the scenario's `p = 0.3`, each inside its interval for all but a
    /// few links).
    #[test]
    fn a_level_with_a_nan_or_infinite_error_is_marked_not_dropped() {
        use super::{level_worst, LevelWorst};
        assert_eq!(level_worst([1.0, 3.0, 2.0]), LevelWorst::Finite(3.0));
        assert_eq!(level_worst([0.0, 0.0]), LevelWorst::Zero);
        assert_eq!(level_worst([]), LevelWorst::Zero);
        // Wherever the NaN is: f64::max would have dropped it for the other values.
        for at in 0..3 {
            let mut e = [1.0, 2.0, 3.0];
            e[at] = f64::NAN;
            assert_eq!(level_worst(e), LevelWorst::NotFinite, "NaN at {at}");
            e[at] = f64::INFINITY;
            assert_eq!(level_worst(e), LevelWorst::NotFinite, "inf at {at}");
        }
    }

    #[test]
    fn a_deadline_run_is_checked_with_the_window_its_links_had() {
        use super::*;
        let loaded =
            scenario::parse(scenario::embedded("quickstart").unwrap(), "quickstart").unwrap();
        let sc = &loaded.scenario;
        let design = Design::new(sc).expect("design");
        let t = theorem1_window(sc, true).expect("quickstart's window");
        let regular = &design.regular;
        let adversary = regular.iter().position(|r| !r).expect("an adversary");
        let friend = regular.iter().position(|r| *r).expect("a regular node");
        let link = |from, to, age_bound| NetLinkSummary {
            from,
            to,
            age_bound,
            in_medag: true,
            ..NetLinkSummary::default()
        };
        let mut p = ProcessInfo::default();
        // Lockstep: the scenario's window.
        assert_eq!(measured_window(Some(&p), regular), None);
        assert_eq!(theorem1_checked(sc, &design, true, Some(&p)), Ok(t));
        // Deadline timing: the largest age bound between regular nodes; an adversary's links,
        // either way, are not the theorem's.
        p.deadline = Some(DeadlineSummary {
            per_link: vec![
                link(friend, friend + 1, 5),
                link(friend + 1, friend, 2),
                link(adversary, friend, 40),
                link(friend, adversary, 50),
                // A sender whose values the receiver's update does not use.
                NetLinkSummary {
                    in_medag: false,
                    ..link(friend + 2, friend, 60)
                },
            ],
            ..DeadlineSummary::default()
        });
        assert_eq!(measured_window(Some(&p), regular), Some(5));
        assert_eq!(theorem1_checked(sc, &design, true, Some(&p)), Ok(5));
        // A count from another process is capped at the run's end (past it nothing is
        // compared; `T + 1` cannot overflow).
        if let Some(d) = p.deadline.as_mut() {
            d.per_link.push(link(friend, friend + 1, u64::MAX));
        }
        assert_eq!(theorem1_checked(sc, &design, true, Some(&p)), Ok(sc.rounds));
        // Below the scenario's own window, too: what the run had.
        if let Some(d) = p.deadline.as_mut() {
            d.per_link.truncate(0);
            d.per_link.push(link(friend, friend + 1, 1));
        }
        assert_eq!(theorem1_checked(sc, &design, true, Some(&p)), Ok(1));
        // A missed report leaves that node's round out (the trace's `observed`), not the
        // run; a regular node that sent no network counts leaves its in-links' bound
        // unknown, an adversary's does not matter.
        if let Some(d) = p.deadline.as_mut() {
            d.per_node.push(DeadlineNode {
                node: friend,
                missing_reports: 1,
                ..DeadlineNode::default()
            });
            d.unreported_links.push(adversary);
        }
        assert_eq!(theorem1_checked(sc, &design, true, Some(&p)), Ok(1));
        if let Some(d) = p.deadline.as_mut() {
            d.unreported_links.push(friend);
        }
        let why = theorem1_checked(sc, &design, true, Some(&p));
        assert!(
            matches!(&why, Err(Some(w)) if w.contains(&format!("no network counts (node {friend})"))),
            "{why:?}"
        );
    }

    #[test]
    fn links_csv_is_the_channel_link_by_link() {
        // An erasure channel (p = 0.3), and one that also delays (so `on_time` is not
        // `delivered`).
        for (name, p) in [
            ("theorem2-erasure", Some(0.3)),
            ("proposition1-erasure-delay", None),
        ] {
            let dir =
                std::env::temp_dir().join(format!("secest-links-{}-{name}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let loaded = scenario::parse(scenario::embedded(name).unwrap(), name).unwrap();
            let rows = crate::stream::RowOptions {
                keep_estimates: false,
                every: 1000,
            };
            let result = super::simulate(&loaded, rows, 1, &dir).unwrap();
            let written = result.write(&dir).unwrap();
            assert!(written.contains(&dir.join("links.csv")));
            assert!(!dir.join("network-links.csv").exists(), "no deadline run");
            let csv = std::fs::read_to_string(dir.join("links.csv")).unwrap();
            let mut lines = csv.lines();
            let head: Vec<&str> = lines.next().unwrap().split(',').collect();
            let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
            let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
            let c = &result.summary.channel;
            assert_eq!(rows.len(), loaded.scenario.graph.edges().count());
            let sum = |name: &str| -> u64 {
                rows.iter()
                    .map(|r| r[col(name)].parse::<u64>().unwrap())
                    .sum()
            };
            let columns = ["sent", "delivered", "on_time", "delayed", "dropped"].map(sum);
            assert_eq!(
                columns,
                [c.sent, c.delivered, c.on_time, c.delayed, c.dropped],
                "{name}"
            );
            assert!(c.dropped > 0 && c.sent > 0, "{name}");
            assert_eq!(p.is_none(), c.delayed > 0, "{name}");
            let (mut covered, mut rated) = (0, 0);
            for r in &rows {
                let (from, to) = (
                    r[0].parse::<usize>().unwrap(),
                    r[1].parse::<usize>().unwrap(),
                );
                assert_eq!(r[col("from_role")], result.roles[from]);
                assert_eq!(r[col("to_role")], result.roles[to]);
                let sent: u64 = r[col("sent")].parse().unwrap();
                if sent == 0 {
                    assert_eq!(r[col("drop_rate")], "");
                    continue;
                }
                let rate: f64 = r[col("drop_rate")].parse().unwrap();
                let dropped: u64 = r[col("dropped")].parse().unwrap();
                assert_eq!(rate, dropped as f64 / sent as f64);
                let lo: f64 = r[col("drop_ci95_lo")].parse().unwrap();
                let hi: f64 = r[col("drop_ci95_hi")].parse().unwrap();
                assert!(lo <= rate && rate <= hi);
                rated += 1;
                covered += usize::from(p.is_some_and(|p| lo <= p && p <= hi));
            }
            assert!(
                rows.iter().any(|r| r[col("from_role")] == "adversary"),
                "{name}"
            );
            assert!(rated > 50, "{name}: {rated} links rated");
            if p.is_some() {
                assert!(covered * 10 >= rated * 9, "{covered} of {rated}");
            }
            std::fs::remove_dir_all(&dir).ok();
        }
    }

    /// A run whose verdict rests on rounding floors says how many (node, mode) pairs: a
    /// researcher's 4-state plant (the 1.15 mode at 1e24 in the measured x0) "converged"
    /// with absolute modal errors of 4e6 on the modes the x0-sensors estimate, unannounced.
    #[test]
    fn a_verdict_resting_on_rounding_floors_says_so() {
        let dir = std::env::temp_dir().join(format!("secest-floor-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let text = r#"
name = "floors"
seed = 7
rounds = 400
f = 1
[system]
A = [[1.15,0.2,0,0],[0,1.0,0.1,0],[0,0,0.7,0.1],[0,0,0,0.3]]
x0 = [1.0,-2.0,0.5,3.0]
[[sensors]]
nodes = "0..5"
C = [[1,0,0,0]]
[[sensors]]
nodes = "5..9"
C = [[0,1,0,0]]
[[sensors]]
nodes = [12,13]
C = [[0,0,0,1]]
[graph]
kind = "random-robust"
nodes = 24
r = 4
roots = 5
extra_p = 0.05
seed = 3
[algorithm]
rule = "erasure-lfse"
m = 3
[channel]
model = "erasure"
p = 0.2
[[adversary]]
nodes = [2]
strategy = "bias"
offset = 5.0
"#;
        let rows = crate::stream::RowOptions {
            keep_estimates: false,
            every: 1000,
        };
        // At 250 rounds the 1.15 mode is at 1e15: rounding of a quarter on modes of size 1.
        let toml = text;
        let at_250 = toml.replace("rounds = 400", "rounds = 250");
        let loaded = scenario::parse(&at_250, "floors.toml").unwrap();
        let r = super::simulate(&loaded, rows, 1, &dir).unwrap();
        let s = &r.summary;
        assert!(s.converged);
        assert_eq!(s.modes_swamped, 0);
        assert!(
            s.final_max_mode_abs_error > 0.1,
            "{}",
            s.final_max_mode_abs_error
        );
        assert!(
            s.modes_at_floor > 0 && s.modes_at_floor < s.modes_judged,
            "{} of {}",
            s.modes_at_floor,
            s.modes_judged
        );
        assert_eq!(s.modes_judged, 23 * 4);
        let text = r.human();
        assert!(
            text.contains(&format!(
                "{} of 92 (node, mode) pairs are within tolerance only at their rounding floor",
                s.modes_at_floor
            )),
            "{text}"
        );
        // At 400 rounds (1e24) the rounding is larger than those modes: they cannot be
        // judged, and the run is not called converged (it was, with errors of 4e6).
        let loaded = scenario::parse(toml, "floors.toml").unwrap();
        let r = super::simulate(&loaded, rows, 1, &dir).unwrap();
        let s = &r.summary;
        assert!(!s.converged);
        assert!(s.modes_swamped > 0, "{}", s.modes_swamped);
        assert!(
            r.human().contains(&format!(
                "{} of 92 (node, mode) pairs cannot be judged: their mode is swamped",
                s.modes_swamped
            )),
            "{}",
            r.human()
        );
        // The quickstart's verdict rests on no floor, and says nothing of one.
        let loaded = scenario::parse(scenario::embedded("quickstart").unwrap(), "q").unwrap();
        let r = super::simulate(&loaded, rows, 1, &dir).unwrap();
        assert_eq!(r.summary.modes_at_floor, 0);
        assert_eq!(r.summary.modes_swamped, 0);
        assert!(!r.human().contains("rounding floor"));
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A run that ended early is "NO" because it is not judged, not because of its errors:
    /// the line said "not every regular node is within 1e-6" beside an error of 1e-9.
    #[test]
    fn the_verdict_line_of_a_run_that_ended_early_says_why() {
        let dir = std::env::temp_dir().join(format!("secest-verdict-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let loaded = scenario::parse(scenario::embedded("quickstart").unwrap(), "q").unwrap();
        let rows = crate::stream::RowOptions {
            keep_estimates: false,
            every: 1000,
        };
        let mut s = super::simulate(&loaded, rows, 1, &dir).unwrap().summary;
        assert!(s.converged && s.final_max_mode_error < s.tolerance);
        let whole = super::convergence_line(&s);
        assert!(
            whole.starts_with("yes (every regular node is within"),
            "{whole}"
        );
        assert!(s.guarantee_holds);
        // Not converged where the guarantee fails: said so.
        let mut failed = super::simulate(&loaded, rows, 1, &dir).unwrap().summary;
        (failed.converged, failed.guarantee_holds) = (false, false);
        let line = super::convergence_line(&failed);
        assert!(line.contains("the guarantee does not hold"), "{line}");
        s.converged = false;
        s.processes = Some(super::ProcessInfo {
            rounds_completed: 250,
            ..Default::default()
        });
        let ended = super::convergence_line(&s);
        assert!(
            ended.starts_with("NO (the run ended after 250 of 300 rounds, so it is not judged")
                && ended.contains("round 249, every regular node was within 1e-6"),
            "{ended}"
        );
        s.final_max_mode_error = 1.0;
        assert!(super::convergence_line(&s).contains("not every regular node was"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
