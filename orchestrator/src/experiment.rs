//! Experiment workflow: Monte Carlo sweeps over a grid of scenario values, and the paper's
//! `rho^2 pbar` figure.

use crate::plot::{palette, Figure, Series};
use anyhow::{bail, Context, Result};
use rayon::prelude::*;
use secest::channel::ChannelModel;
use secest::mss;
use secest::rules::Rule;
use secest::sim::{simulate, Design};
use secest::theory::{max_tolerable_p, pbar, MssVerdict};
use secest::trace::ErrorTrace;
use std::collections::BTreeSet;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// One `--vary KEY=V1,V2,...`.
#[derive(Clone, Debug)]
pub struct Vary {
    pub key: String,
    pub values: Vec<String>,
}

/// `KEY=V1,V2,...`. Values are split at the commas outside brackets, braces and quotes, so
/// TOML arrays and inline tables are single values: `system.x0=[1,2],[3,4]`,
/// `adversary[0]={strategy="bias", offset=2},{strategy="silent"}`.
pub fn parse_vary(s: &str) -> std::result::Result<Vary, String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}`: expected KEY=V1,V2,..."))?;
    let key = k.trim().to_string();
    if key.is_empty() {
        return Err(format!("`{s}`: empty key"));
    }
    let mut values = Vec::new();
    let (mut depth, mut quote, mut cur) = (0i32, None::<char>, String::new());
    // Inside a basic ("...") string a backslash escapes the next character (`\"`), as in TOML.
    let mut escaped = false;
    for c in v.chars() {
        if escaped {
            escaped = false;
            cur.push(c);
            continue;
        }
        match (c, quote) {
            ('\\', Some('"')) => {
                escaped = true;
                cur.push(c);
            }
            ('"' | '\'', None) => {
                quote = Some(c);
                cur.push(c);
            }
            (q, Some(open)) if q == open => {
                quote = None;
                cur.push(c);
            }
            (_, Some(_)) => cur.push(c),
            ('[' | '{', None) => {
                depth += 1;
                cur.push(c);
            }
            (']' | '}', None) => {
                depth -= 1;
                if depth < 0 {
                    return Err(format!("`{s}`: unbalanced `{c}`"));
                }
                cur.push(c);
            }
            (',', None) if depth == 0 => values.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    if depth != 0 || quote.is_some() {
        return Err(format!("`{s}`: an unclosed bracket, brace or quote"));
    }
    values.push(cur);
    let values: Vec<String> = values.into_iter().map(|x| x.trim().to_string()).collect();
    if values.iter().all(|x| x.is_empty()) {
        return Err(format!("`{s}`: no values"));
    }
    if let Some(i) = values.iter().position(|x| x.is_empty()) {
        return Err(format!(
            "`{s}`: value {} of {} is empty (two commas in a row, or one at an end)",
            i + 1,
            values.len()
        ));
    }
    // The same value twice (`0.1,0.10` too) would run the same point twice, with one id and
    // two rows.
    let parsed: Vec<Option<toml::Value>> = values.iter().map(|x| literal(x).ok()).collect();
    for (b, vb) in parsed.iter().enumerate() {
        if let Some(a) = (0..b).find(|&a| vb.is_some() && parsed[a] == *vb) {
            return Err(format!(
                "`{s}`: value {} (`{}`) is value {} (`{}`) again: each point runs once",
                b + 1,
                values[b],
                a + 1,
                values[a]
            ));
        }
    }
    Ok(Vary { key, values })
}

/// A TOML literal (number, bool, array, inline table, quoted string), or else a bare word
/// as a string (`silent`, `0..5`). A value with brackets, braces or quotes that is not TOML
/// (`[1, 2` with its `]` missing) is refused with the TOML error: taken as a string, it would
/// be reported as a string where an array belongs.
fn literal(v: &str) -> Result<toml::Value> {
    match toml::from_str::<toml::Table>(&format!("v = {v}")) {
        Ok(mut t) => Ok(t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(v.into()))),
        // (A number TOML cannot read, `99999999999999999999` past i64, is no bare word:
        // as a string it was reported as "invalid type: string".)
        Err(e)
            if v.contains(['[', ']', '{', '}', '"', '\''])
                || v.trim_start_matches(['+', '-'])
                    .starts_with(|c: char| c.is_ascii_digit())
                    && v.chars()
                        .all(|c| c.is_ascii_digit() || "+-._eE".contains(c)) =>
        {
            let why = e.message().trim().replace('\n', ": ");
            bail!("`{v}` is not a TOML value: {why}")
        }
        Err(_) => Ok(toml::Value::String(v.into())),
    }
}

fn set_in(v: &mut toml::Value, parts: &[&str], key: &str, value: toml::Value) -> Result<()> {
    let Some((part, rest)) = parts.split_first() else {
        *v = value;
        return Ok(());
    };
    // `name`, `name[i]`, `name[i][j]...` (an array of arrays: `system.A[0][1]`).
    let (name, indices) = match part.split_once('[') {
        Some((n, r)) => {
            let inner = r.strip_suffix(']').with_context(|| {
                format!("`{key}`: `{part}` has a bad index (expected NAME[I] or NAME[I][J])")
            })?;
            let indices = inner
                .split("][")
                .map(|i| {
                    i.trim().parse::<usize>().with_context(|| {
                        format!(
                            "`{key}`: `{part}` has a bad index `{i}` (expected a number from 0)"
                        )
                    })
                })
                .collect::<Result<Vec<usize>>>()?;
            (n, indices)
        }
        None => (*part, Vec::new()),
    };
    let table = v
        .as_table_mut()
        .with_context(|| format!("`{key}`: `{name}` is not inside a table"))?;
    if rest.is_empty() && indices.is_empty() {
        table.insert(name.to_string(), value);
        return Ok(());
    }
    // An entry of something the scenario does not have (`system.A[0][0]` of a scenario
    // given by `eigenvalues`): say that, not "`A` is not an array".
    if !indices.is_empty() && !table.contains_key(name) {
        bail!(
            "`{key}`: the scenario has no `{name}` to index into (give it whole: `{name}=[...]`)"
        );
    }
    let mut target = table
        .entry(name.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let mut path = name.to_string();
    for idx in indices {
        let arr = target
            .as_array_mut()
            .with_context(|| format!("`{key}`: `{path}` is not an array"))?;
        let len = arr.len();
        target = arr
            .get_mut(idx)
            .with_context(|| format!("`{key}`: `{path}` has {len} entries, no [{idx}]"))?;
        path = format!("{path}[{idx}]");
    }
    set_in(target, rest, key, value)
}

/// The `[[adversary]]` entry a key names (`adversary[i]...`), if any.
fn adversary_entry<'a>(doc: &'a mut toml::Table, part: &str) -> Option<&'a mut toml::Table> {
    let idx: usize = part
        .strip_prefix("adversary[")?
        .strip_suffix(']')?
        .parse()
        .ok()?;
    doc.get_mut("adversary")?
        .as_array_mut()?
        .get_mut(idx)?
        .as_table_mut()
}

/// Sets `key` (`a.b`, `adversary[0].strategy`) in a scenario document. A strategy replaces
/// the whole adversary entry but its `nodes`: `adversary[i].strategy = X` drops the old
/// strategy's parameters (so X gets its defaults; vary X's parameters with later keys), and
/// `adversary[i] = {...}` keeps the entry's `nodes` unless it gives its own.
fn set(doc: &mut toml::Table, key: &str, value: toml::Value) -> Result<()> {
    let parts: Vec<&str> = key.split('.').collect();
    match (parts.as_slice(), &value) {
        ([entry, "strategy"], _) => {
            if let Some(t) = adversary_entry(doc, entry) {
                t.retain(|k, _| k == "nodes");
            }
        }
        ([entry], toml::Value::Table(new)) if !new.contains_key("nodes") => {
            let nodes = adversary_entry(doc, entry).and_then(|t| t.get("nodes").cloned());
            if let Some(nodes) = nodes {
                let mut new = new.clone();
                new.insert("nodes".into(), nodes);
                return set(doc, key, toml::Value::Table(new));
            }
        }
        _ => {}
    }
    let mut root = toml::Value::Table(std::mem::take(doc));
    let r = set_in(&mut root, &parts, key, value);
    if let toml::Value::Table(t) = root {
        *doc = t;
    }
    r
}

/// The scenario text of one grid point.
pub fn point_text(base: &str, assignments: &[(String, String)]) -> Result<String> {
    let mut doc: toml::Table = base.parse().context("the scenario is not valid TOML")?;
    for (k, v) in assignments {
        set(&mut doc, k, literal(v).with_context(|| k.to_string())?)?;
    }
    Ok(toml::to_string(&doc)?)
}

/// What one seed of one point measured.
#[derive(Clone, Debug, PartialEq)]
struct SeedResult {
    converged: bool,
    /// The first round from which the regular nodes stayed within tolerance
    /// (`secest::trace::Settling`); `None` when not even in the last round.
    settled: Option<u64>,
    /// The seed's largest relative modal error of any regular node, mode and round.
    peak: f64,
    /// Per group of `secest::mss::groups`: the squared modal error per round, averaged over
    /// the group's nodes (0 at the rounding floor).
    squared: Vec<Vec<f64>>,
    /// Per node: the fraction of its consensus-mode updates that ran open loop (NaN for
    /// nodes without consensus modes and compromised ones).
    open_loop: Vec<f64>,
    /// Only for a noisy plant: the steady-state mean-square errors of this seed.
    noise: Option<SeedNoise>,
    /// Where Theorem 1 applies: whether its bound held at every (node, mode, round) it
    /// compared (`None`: it does not apply, or no triple could be compared).
    theorem1: Option<bool>,
}

/// A noisy seed's steady-state mean-square errors: `sum_j` of the per-mode MSE over the
/// second half of the rounds (the modal error vector's MSE), for the regular nodes and for
/// the centralized Kalman filter over their measurements.
#[derive(Clone, Copy, Debug, PartialEq)]
struct SeedNoise {
    /// The mean over regular nodes.
    mean: f64,
    /// The largest over regular nodes.
    worst: f64,
    /// The centralized filter's, measured on this seed (NaN without a filter).
    kf_measured: f64,
    /// The centralized filter's Riccati prediction (the same for every seed; NaN without).
    kf_predicted: f64,
}

impl SeedNoise {
    fn of(trace: &ErrorTrace, regular: &[bool]) -> Option<Self> {
        let m = trace.steady_mse()?;
        let n = trace.modes();
        let per_node: Vec<f64> = (0..trace.nodes)
            .filter(|&i| regular[i])
            .map(|i| (0..n).map(|j| m.node(i, j, n)).sum::<f64>())
            .collect();
        let (kf_measured, kf_predicted) = (0..n)
            .map(|j| m.centralized(j).unwrap_or((f64::NAN, f64::NAN)))
            .fold((0.0, 0.0), |(a, b), (c, d)| (a + c, b + d));
        // A non-finite node MSE (a diverged rule) makes the mean and the worst infinite,
        // never NaN, so that the figure and the row say "diverged" rather than nothing.
        let clean = |v: f64| if v.is_nan() { f64::INFINITY } else { v };
        Some(Self {
            mean: clean(per_node.iter().sum::<f64>() / per_node.len().max(1) as f64),
            worst: clean(per_node.iter().copied().fold(0.0, f64::max)),
            kf_measured,
            kf_predicted,
        })
    }
    fn bits(&self) -> [u64; 4] {
        [self.mean, self.worst, self.kf_measured, self.kf_predicted].map(f64::to_bits)
    }
    fn from_bits(b: [u64; 4]) -> Self {
        let [mean, worst, kf_measured, kf_predicted] = b.map(f64::from_bits);
        Self {
            mean,
            worst,
            kf_measured,
            kf_predicted,
        }
    }
}

/// One seed of a point, with the point's design and centralized filter (neither reads the
/// seed: `secest::sim::Design::new`, `ErrorTrace::yardstick`, and a test).
#[allow(clippy::too_many_arguments)]
fn run_seed(
    loaded: &scenario::Loaded,
    design: &Design,
    yardstick: &Option<secest::kalman::Centralized>,
    theorem1: Option<u64>,
    seed: u64,
    at: &[u64],
) -> Result<(SeedResult, Vec<mss::Group>)> {
    let mut sc = loaded.scenario.clone();
    sc.seed = seed;
    // A seed's row asks for modal errors only.
    let mut trace = ErrorTrace::new(&sc, design)
        .without_state_errors()
        .with_settling(sc.tolerance);
    if sc.system.noise().is_some() {
        // The same window as a run's summary: the second half of the rounds.
        trace = trace.with_steady_mse_filter(&sc, sc.rounds / 2, yardstick.clone());
    }
    let outcome = simulate(&sc, design, &mut trace)?;
    let noise = SeedNoise::of(&trace, &design.regular);
    let converged = trace.verdict(&design.regular, sc.tolerance).converged;
    // As a run's summary.json judges it (`crate::summary::Theorem1Summary::holds`).
    let theorem1 = theorem1.and_then(|t| {
        let constants = trace.theorem1(design, sc.f as u64, t);
        secest::trace::rate_holds(&trace.theorem1_check(design, &constants, &design.regular))
    });
    if let Some(k) = at.iter().find(|&&k| k >= sc.rounds) {
        bail!("--at {k}: this point has rounds 0..{}", sc.rounds);
    }
    let groups = mss::groups(design);
    let squared = groups
        .iter()
        .map(|g| mss::squared_errors(&trace, g))
        .collect();
    let open_loop = (0..sc.graph.len())
        .map(|i| {
            if design.regular[i] && !design.plans[i].consensus.is_empty() {
                outcome.node_stats[i].open_loop_updates as f64
                    / (sc.rounds as f64 * design.plans[i].consensus.len() as f64)
            } else {
                f64::NAN
            }
        })
        .collect();
    Ok((
        SeedResult {
            converged,
            settled: trace
                .settling()
                .and_then(|st| st.settled_from(trace.rounds)),
            peak: trace
                .settling()
                .and_then(|st| st.peak)
                .map_or(f64::NAN, |p| p.0),
            squared,
            open_loop,
            noise,
            theorem1,
        },
        groups,
    ))
}

/// Options of a sweep.
pub struct SweepOptions {
    pub vary: Vec<Vary>,
    pub seeds: u64,
    pub at: Vec<u64>,
    /// The rounds over which the growth of `E|e|^2` is fitted; default: from round 1 as far
    /// as the seeds support (`secest::mss::Window::Supported`).
    pub mss_rounds: Option<(u64, u64)>,
    pub out: PathBuf,
    /// Take `out` even if it holds another scenario's results (`crate::outdir`).
    pub force: bool,
    pub progress: bool,
    /// `(I, N)`: run only the I-th of N slices of the (point, seed) units.
    pub shard: Option<(u64, u64)>,
}

/// `A..B` (inclusive) for `--mss-rounds`.
pub fn parse_rounds(s: &str) -> std::result::Result<(u64, u64), String> {
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| format!("`{s}`: expected FIRST..LAST, e.g. 2..10"))?;
    let a: u64 = a
        .trim()
        .parse()
        .map_err(|_| format!("`{a}` is not a round"))?;
    let b: u64 = b
        .trim()
        .parse()
        .map_err(|_| format!("`{b}` is not a round"))?;
    if b < a.saturating_add(2) {
        return Err(format!(
            "`{s}`: the window needs at least 3 rounds (FIRST..LAST, inclusive)"
        ));
    }
    Ok((a, b))
}

/// The result of a sweep.
pub struct SweepDone {
    /// Points run now.
    pub rows: usize,
    /// Points whose row was reused (same scenario text, seeds, options and tool version).
    pub reused: usize,
    /// Points run again because their identity changed since the row was written.
    pub redone: usize,
    /// What changed for them, as far as sweep.csv tells (its rows keep the seeds).
    pub redone_why: String,
    /// Error rows of an earlier sweep run again.
    pub retried: usize,
    /// Rows of `sweep.csv` that belong to no point of this grid (kept out of it).
    pub dropped: usize,
    /// `(point, error)` of every point that failed.
    pub failed: Vec<(String, String)>,
    pub interrupted: bool,
    pub files: Vec<PathBuf>,
}

/// The columns of `sweep.csv`: the same for every sweep over the same keys, whatever its
/// rounds (the mean-square error per round is in `mse.csv`, long format).
fn header(vary: &[Vary]) -> Vec<String> {
    let mut h = vec!["point".to_string(), "id".to_string()];
    h.extend(vary.iter().map(|v| v.key.clone()));
    h.extend(COLUMNS.iter().map(|(name, _)| name.to_string()));
    h
}

/// What a column of `sweep.csv` holds, as [`point_row`] writes it ([`row_fault`] checks a
/// reused row against it).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Cell {
    /// An `f64` (`NaN` and `inf` included) or empty.
    Number,
    /// A `u64` or empty.
    Count,
    /// `A..B`, or empty.
    Rounds,
    /// `decays`, `grows` or `undecided`, or empty.
    Trend,
    /// `true` or `false`, or empty.
    Bool,
    /// Anything (labels, notes, the error).
    Text,
}

/// The columns of `sweep.csv` after `point, id` and the varied keys, in order.
const COLUMNS: &[(&str, Cell)] = &[
    ("seeds", Cell::Count),
    ("converged_fraction", Cell::Number),
    ("settled_round_median", Cell::Count),
    ("peak_error_median", Cell::Number),
    ("peak_error_max", Cell::Number),
    ("ms_group", Cell::Text),
    ("mse_round", Cell::Count),
    ("mse", Cell::Number),
    ("mse_lo", Cell::Number),
    ("mse_hi", Cell::Number),
    ("mse_top_share", Cell::Number),
    ("ms_growth", Cell::Number),
    ("ms_growth_lo", Cell::Number),
    ("ms_growth_hi", Cell::Number),
    ("ms_rounds", Cell::Rounds),
    ("ms_trend", Cell::Trend),
    ("ms_note", Cell::Text),
    ("open_loop_fraction", Cell::Number),
    ("empirical_rho2_open_loop", Cell::Number),
    ("rho", Cell::Number),
    ("pbar", Cell::Number),
    ("rho2_pbar", Cell::Number),
    ("mss_predicted", Cell::Bool),
    ("guarantee_holds", Cell::Bool),
    ("theorem1_holds_fraction", Cell::Number),
    ("theorem1_seeds", Cell::Count),
    ("steady_mse", Cell::Number),
    ("steady_mse_lo", Cell::Number),
    ("steady_mse_hi", Cell::Number),
    ("steady_mse_worst", Cell::Number),
    ("kf_mse", Cell::Number),
    ("kf_mse_predicted", Cell::Number),
    ("mse_ratio", Cell::Number),
    ("mse_ratio_lo", Cell::Number),
    ("mse_ratio_hi", Cell::Number),
    ("mse_steady", Cell::Bool),
    ("noise_note", Cell::Text),
    ("error", Cell::Text),
];

/// The header of `mss.csv`: every group's estimate, one row per (point, group).
const GROUPS_HEADER: &str =
    "point,id,group,mode,lambda,level,nodes,seeds,rounds,growth,growth_lo,growth_hi,trend,note";
/// The header of `mse.csv`: the absolute mean-square modal error of the reported group at
/// every chosen round, one row per (point, round).
const MSE_HEADER: &str = "point,id,round,mse,mse_lo,mse_hi,top_share";

fn csv_cell(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn csv_line(cells: &[String]) -> String {
    cells
        .iter()
        .map(|c| csv_cell(c))
        .collect::<Vec<_>>()
        .join(",")
}

/// The tool's version as recorded in outputs: the package version and, when built from a
/// git checkout, the commit (and whether the checkout had uncommitted changes).
pub fn tool_version() -> String {
    env!("SECEST_VERSION").to_string()
}

/// A point's identity: BLAKE3 of everything its row depends on (the scenario text after the
/// edits, the seeds, the rounds measured and the tool version), 16 hex digits.
fn point_id(text: &str, opts: &SweepOptions, at: &[u64]) -> String {
    let mut h = blake3::Hasher::new();
    h.update(tool_version().as_bytes());
    h.update(
        format!(
            "\nseeds {}\nat {at:?}\nmss {:?}\n",
            opts.seeds, opts.mss_rounds
        )
        .as_bytes(),
    );
    h.update(text.as_bytes());
    h.finalize().to_hex()[..16].to_string()
}

/// Whether `id` is one [`point_id`] writes: 16 lowercase hex digits.
fn is_point_id(id: &str) -> bool {
    id.len() == 16 && id.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
}

/// What one point produced.
struct PointOut {
    /// The cells after `point, id, <keys>`.
    cells: Vec<String>,
    group_rows: Vec<Vec<String>>,
    mse_rows: Vec<Vec<String>>,
}

/// The point's bounds on `--at` and `--mss-rounds`.
fn check_point_rounds(loaded: &scenario::Loaded, opts: &SweepOptions, at: &[u64]) -> Result<()> {
    let sc = &loaded.scenario;
    if let Some(k) = at.iter().find(|&&k| k >= sc.rounds) {
        bail!("--at {k}: this point has rounds 0..{}", sc.rounds);
    }
    if let Some((a, b)) = opts.mss_rounds {
        anyhow::ensure!(
            b < sc.rounds,
            "--mss-rounds {a}..{b}: this point has rounds 0..{}",
            sc.rounds
        );
    }
    Ok(())
}

/// A point's seeds are held in memory together (their squared errors per round, at least
/// one series of `rounds` numbers each, and a number per node): refused up front, before
/// anything is written, when that passes the memory `available` (`--seeds
/// 100000000000` aborted on an allocation of 800 GB; `u64::MAX` panicked).
fn check_seed_memory(points: &[Point], opts: &SweepOptions, available: Option<u64>) -> Result<()> {
    // (A sweep of more seeds than this would run for years.)
    const MAX_SEEDS: u64 = 1_000_000_000;
    if opts.seeds > MAX_SEEDS {
        bail!("--seeds {}: at most {MAX_SEEDS}", opts.seeds);
    }
    let held = opts
        .shard
        .map_or(opts.seeds, |(_, n)| opts.seeds.div_ceil(n.max(1)));
    for p in points {
        let Ok((loaded, _)) = &p.parsed else { continue };
        let sc = &loaded.scenario;
        let per_seed = (sc.rounds as u128 + sc.graph.len() as u128) * 8 + 64;
        let need = held as u128 * per_seed;
        if let Some(avail) = available {
            if need > avail as u128 {
                bail!(
                    "--seeds {}: a point's seeds are held in memory together, at least {} ({} rounds and {} nodes a seed{}), and {} is available: use fewer seeds",
                    opts.seeds,
                    crate::memory::human(u64::try_from(need).unwrap_or(u64::MAX)),
                    sc.rounds,
                    sc.graph.len(),
                    if opts.shard.is_some() { ", this shard's share" } else { "" },
                    crate::memory::human(avail)
                );
            }
        }
    }
    Ok(())
}

/// Runs the seeds `offsets` (the scenario's seed plus each) of one point, in parallel; the
/// results come back in the order of `offsets`.
fn seed_runs(
    loaded: &scenario::Loaded,
    holds: bool,
    offsets: &[u64],
    at: &[u64],
    interrupt: &AtomicBool,
    bar: Option<&indicatif::ProgressBar>,
) -> Result<Vec<SeedResult>> {
    let sc = &loaded.scenario;
    // Once per point, not per seed: a third of a small scenario's seed went to its
    // observers' Riccati iterations.
    let design = Design::new(sc)?;
    // So is the centralized filter a noisy point's seeds are measured against.
    let yardstick = ErrorTrace::yardstick(sc, &design);
    // And whether Theorem 1 applies, with its window.
    let theorem1 = crate::summary::theorem1_window(sc, holds);
    let results: Vec<Result<SeedResult>> = offsets
        .par_iter()
        .map(|&s| {
            if interrupt.load(Ordering::SeqCst) {
                bail!("interrupted");
            }
            let seed = sc.seed.wrapping_add(s);
            let r = run_seed(loaded, &design, &yardstick, theorem1, seed, at).map(|r| r.0);
            if let Some(b) = bar {
                b.inc(1);
            }
            r
        })
        .collect();
    results.into_iter().collect()
}

fn run_point(
    loaded: &scenario::Loaded,
    opts: &SweepOptions,
    at: &[u64],
    key: &str,
    id: &str,
    interrupt: &AtomicBool,
    bar: Option<&indicatif::ProgressBar>,
) -> Result<PointOut> {
    check_point_rounds(loaded, opts, at)?;
    let offsets: Vec<u64> = (0..opts.seeds).collect();
    // check's analysis once per point, for the seeds and the row.
    let holds = guarantee(loaded);
    let results = seed_runs(loaded, holds, &offsets, at, interrupt, bar)?;
    point_row(loaded, holds, opts, at, key, id, &results)
}

/// Which mode's estimate a point's row reports, the greater first: a mode that grows, then
/// one without a verdict, then one that decays; within each, the larger growth factor (none
/// counts as the smallest).
fn report_order(a: &mss::MsEstimate, b: &mss::MsEstimate) -> std::cmp::Ordering {
    let rank = |e: &mss::MsEstimate| {
        let class = match e.trend {
            mss::Trend::Grows => 2,
            mss::Trend::Undecided => 1,
            mss::Trend::Decays => 0,
        };
        let g = if e.growth.is_nan() {
            f64::NEG_INFINITY
        } else {
            e.growth
        };
        (class, g)
    };
    let (ra, rb) = (rank(a), rank(b));
    ra.0.cmp(&rb.0).then(ra.1.total_cmp(&rb.1))
}

/// `check`'s guarantee for the point's scenario (false when `check` cannot analyse it).
fn guarantee(loaded: &scenario::Loaded) -> bool {
    crate::check::analyse(loaded)
        .map(|r| r.guarantee.holds)
        .unwrap_or(false)
}

/// A point's row from its seeds' results (in seed order; `holds`: check's guarantee for the
/// point, [`guarantee`]): the same computation whether the seeds ran here or in shards.
fn point_row(
    loaded: &scenario::Loaded,
    holds: bool,
    opts: &SweepOptions,
    at: &[u64],
    key: &str,
    id: &str,
    results: &[SeedResult],
) -> Result<PointOut> {
    let sc = &loaded.scenario;
    anyhow::ensure!(!results.is_empty(), "no seed results");
    let groups = mss::groups(&Design::new(sc)?);
    // (A merge's results come from files: a damaged or hand-edited one must be an error,
    // not an index out of bounds.)
    for (s, r) in results.iter().enumerate() {
        anyhow::ensure!(
            r.squared.len() == groups.len()
                && r.squared.iter().all(|g| g.len() as u64 == sc.rounds)
                && r.open_loop.len() == sc.graph.len(),
            "seed {s} of the point: {} series of squared errors ({} expected) of {:?} rounds ({} expected) and {} open-loop fractions ({} expected): damaged results (samples.jsonl?)",
            r.squared.len(),
            groups.len(),
            r.squared.iter().map(Vec::len).collect::<std::collections::BTreeSet<_>>(),
            sc.rounds,
            r.open_loop.len(),
            sc.graph.len()
        );
    }
    let n = results.len() as f64;
    let conv = results.iter().filter(|r| r.converged).count() as f64 / n;
    let window = match opts.mss_rounds {
        Some((from, to)) => mss::Window::Fixed { from, to },
        None => mss::Window::Supported {
            from: 1,
            to: sc.rounds - 1,
        },
    };
    // Every group's estimate; the row reports the non-source group of the mode whose
    // E|e|^2 grows fastest: the network decays only if every mode does, so a mode that
    // grows comes first, then one without a verdict, then the slowest decay (a decided
    // slower mode must not stand for an undecided faster one).
    let samples_of =
        |g: usize| -> Vec<Vec<f64>> { results.iter().map(|r| r.squared[g].clone()).collect() };
    let estimates: Vec<(usize, mss::MsEstimate)> = (0..groups.len())
        .map(|g| (g, mss::estimate(&samples_of(g), window)))
        .collect();
    let rounds_of =
        |e: &mss::MsEstimate| e.window.map_or(String::new(), |(a, b)| format!("{a}..{b}"));
    let group_rows = estimates
        .iter()
        .map(|(g, e)| {
            let gr = &groups[*g];
            let level = match gr.level {
                None => "non-source".to_string(),
                Some(Some(q)) => q.to_string(),
                Some(None) => "unplaced".to_string(),
            };
            let nodes = gr
                .nodes
                .iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(" ");
            vec![
                key.to_string(),
                id.to_string(),
                gr.label(),
                gr.mode.to_string(),
                sc.system.modal().describe(gr.mode),
                level,
                nodes,
                e.seeds.to_string(),
                rounds_of(e),
                format!("{}", e.growth),
                format!("{}", e.growth_ci.0),
                format!("{}", e.growth_ci.1),
                e.trend.as_str().to_string(),
                e.note.clone(),
            ]
        })
        .collect();
    let reported = estimates
        .iter()
        .filter(|(g, _)| groups[*g].level.is_none())
        .max_by(|a, b| report_order(&a.1, &b.1));
    let mut c = vec![opts.seeds.to_string(), format!("{conv}")];
    c.extend(settling_cells(results, sc.rounds));
    let mut mse_rows = Vec::new();
    match reported {
        Some((g, e)) => {
            c.push(groups[*g].label());
            let m = mss::mean_with_ci(&samples_of(*g), at);
            for (&k, &(v, lo, hi)) in at.iter().zip(&m) {
                // The share of the mean carried by the largest seed: near 1, the mean rests
                // on one seed (the heavy tail) and says little.
                let share = e.max_share.get(k as usize).copied().unwrap_or(f64::NAN);
                mse_rows.push(vec![
                    key.to_string(),
                    id.to_string(),
                    k.to_string(),
                    format!("{v:e}"),
                    format!("{lo:e}"),
                    format!("{hi:e}"),
                    format!("{share}"),
                ]);
            }
            let last = mse_rows.last().cloned().unwrap_or_default();
            c.extend(last.into_iter().skip(2));
            c.extend([
                format!("{}", e.growth),
                format!("{}", e.growth_ci.0),
                format!("{}", e.growth_ci.1),
                rounds_of(e),
                e.trend.as_str().to_string(),
                e.note.clone(),
            ]);
        }
        None => {
            c.extend(std::iter::repeat_n(String::new(), 11));
            c.push("no regular node estimates a mode by consensus".to_string());
        }
    }
    let rho = sc.system.spectral_radius();
    // The node that runs open loop most often, on average over the seeds: the empirical
    // counterpart of pbar (which bounds that probability from above).
    let nodes = results.first().map_or(0, |r| r.open_loop.len());
    let worst = (0..nodes)
        .map(|i| results.iter().map(|r| r.open_loop[i]).sum::<f64>() / n)
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    c.push(format!("{worst}"));
    c.push(format!("{}", rho * rho * worst));
    c.push(format!("{rho}"));
    match (sc.rule, sc.channel) {
        (Rule::ErasureLfse, ChannelModel::Erasure { p }) => {
            let v = MssVerdict::new(rho, p, sc.f as u64, sc.m as u64);
            c.push(format!("{}", v.pbar));
            c.push(format!("{}", v.effective));
            // Theorem 2 predicts mean-square stability only where its hypotheses hold too
            // (strong (mf + 1)-robustness, f-locality: `check`'s guarantee); on a graph that
            // is not robust the row said `true` beside a measured growth of 1.44.
            c.push((v.holds() && holds).to_string());
        }
        _ => c.extend(["", "", ""].map(String::from)),
    }
    c.push(holds.to_string());
    // Theorem 1: the share of the seeds it decided on whose every compared triple was under
    // the bound, and how many it decided on; empty where it does not apply.
    if crate::summary::theorem1_window(sc, holds).is_some() {
        let decided: Vec<bool> = results.iter().filter_map(|r| r.theorem1).collect();
        let held = decided.iter().filter(|&&h| h).count();
        c.push(if decided.is_empty() {
            String::new()
        } else {
            format!("{}", held as f64 / decided.len() as f64)
        });
        c.push(decided.len().to_string());
    } else {
        c.extend(["", ""].map(String::from));
    }
    c.extend(noise_cells(results, &groups, sc.rounds));
    c.push(String::new());
    Ok(PointOut {
        cells: c,
        group_rows,
        mse_rows,
    })
}

/// The noise columns of a point's row: the regular nodes' steady-state MSE (mean over
/// seeds, its 95 % bootstrap interval, the worst node's mean), the centralized filter's
/// (measured mean, Riccati prediction) and their ratio, the price of the network and of
/// resilience; empty for a noise-free plant. Says so where the seeds cannot decide.
fn noise_cells(results: &[SeedResult], groups: &[mss::Group], rounds: u64) -> Vec<String> {
    let noisy: Vec<SeedNoise> = results.iter().filter_map(|r| r.noise).collect();
    if noisy.is_empty() || noisy.len() != results.len() {
        return vec![String::new(); NOISE_COLUMNS];
    }
    let n = noisy.len() as f64;
    let samples: Vec<Vec<f64>> = noisy.iter().map(|s| vec![s.mean]).collect();
    let (mean, lo, hi) = mss::mean_with_ci(&samples, &[0])
        .first()
        .copied()
        .unwrap_or((f64::NAN, f64::NAN, f64::NAN));
    let worst = noisy.iter().map(|s| s.worst).sum::<f64>() / n;
    let kf = noisy.iter().map(|s| s.kf_measured).sum::<f64>() / n;
    let predicted = noisy[0].kf_predicted;
    let ratio = |v: f64| {
        if predicted.is_finite() && predicted > 0.0 {
            format!("{}", v / predicted)
        } else {
            String::new()
        }
    };
    let mut note = Vec::new();
    // Steady means steady: a rule whose error still grows within the window (the mean
    // baseline under attack on an unstable mode) has no steady-state MSE, and its ratio is
    // only how far it had diverged by the end. Compared per group, summed over seeds: the
    // second half of the window against the first.
    let (from, mid) = ((rounds / 2) as usize, (rounds / 2 + rounds / 4) as usize);
    let growth = groups
        .iter()
        .enumerate()
        .filter_map(|(g, gr)| {
            let part = |a: usize, b: usize| -> f64 {
                results
                    .iter()
                    .map(|r| {
                        r.squared[g]
                            .get(a..b)
                            .map_or(0.0, |v| v.iter().sum::<f64>())
                    })
                    .sum()
            };
            let (first, second) = (part(from, mid), part(mid, rounds as usize));
            let ratio = second / first;
            // NaN (an infinite error) counts as growing.
            (first > 0.0 && (ratio > STEADY_GROWTH || ratio.is_nan())).then(|| (gr.label(), ratio))
        })
        .max_by(|a, b| a.1.total_cmp(&b.1));
    let steady = growth.is_none() && mean.is_finite();
    if let Some((label, ratio)) = &growth {
        note.push(format!(
            "not steady: E|e|^2 of {label} grows {ratio:.3e}x from the first half of the window to the second (the rule diverges; the ratio only says how far by the last round)"
        ));
    }
    if noisy.len() < MIN_NOISE_SEEDS {
        note.push(format!(
            "{} seeds: too few for the interval to mean much (use --seeds {MIN_NOISE_SEEDS} or more)",
            noisy.len()
        ));
    }
    if !mean.is_finite() {
        note.push("a regular node's error diverged on some seed".to_string());
    }
    if !predicted.is_finite() {
        note.push("no centralized filter: an unstable mode no regular node detects".to_string());
    }
    vec![
        format!("{mean:e}"),
        format!("{lo:e}"),
        format!("{hi:e}"),
        format!("{worst:e}"),
        format!("{kf:e}"),
        format!("{predicted:e}"),
        ratio(mean),
        ratio(lo),
        ratio(hi),
        steady.to_string(),
        note.join("; "),
    ]
}

/// What is wrong with a cell of an earlier `sweep.csv` row, if any: a reused row must hold
/// what [`point_row`] writes (an edited number would reach the figures and the page as if
/// measured). Free-text columns (the point's values, labels, notes) are not checked.
fn row_fault(head: &[String], row: &[String]) -> Option<String> {
    for (h, c) in head.iter().zip(row) {
        let h = h.as_str();
        let kind = COLUMNS
            .iter()
            .find(|(name, _)| *name == h)
            .map_or(Cell::Text, |(_, k)| *k);
        let ok = if c.is_empty() {
            // Only these are never empty in a row without an error.
            !matches!(h, "seeds" | "converged_fraction" | "guarantee_holds")
        } else {
            match kind {
                Cell::Number => c.parse::<f64>().is_ok(),
                Cell::Count => c.parse::<u64>().is_ok(),
                Cell::Rounds => c
                    .split_once("..")
                    .is_some_and(|(a, b)| a.parse::<u64>().is_ok() && b.parse::<u64>().is_ok()),
                Cell::Trend => ["decays", "grows", "undecided"].contains(&c.as_str()),
                Cell::Bool => c == "true" || c == "false",
                Cell::Text => true,
            }
        };
        if !ok {
            return Some(format!("{h} = {c:?}"));
        }
    }
    None
}

/// `settled_round_median`, `peak_error_median`, `peak_error_max`: how fast the seeds settled
/// within tolerance and how far their estimates strayed, to rank attacks and channels by. A
/// seed that never settled counts as settling after the last round, so the median is empty
/// when half of the seeds or more never did; a NaN peak counts as the largest.
fn settling_cells(results: &[SeedResult], rounds: u64) -> [String; 3] {
    let mut settled: Vec<u64> = results
        .iter()
        .map(|r| r.settled.unwrap_or(u64::MAX))
        .collect();
    settled.sort_unstable();
    let mut peaks: Vec<f64> = results.iter().map(|r| r.peak).collect();
    peaks.sort_by(|a, b| match (a.is_nan(), b.is_nan()) {
        (false, false) => a.total_cmp(b),
        (a, b) => a.cmp(&b),
    });
    // The lower median: a round some seed did settle from (or did not).
    let mid = results.len().saturating_sub(1) / 2;
    let median = match settled.get(mid) {
        Some(&k) if k < rounds => k.to_string(),
        _ => String::new(),
    };
    let peak = |v: Option<&f64>| v.map_or(String::new(), |p| format!("{p:e}"));
    [median, peak(peaks.get(mid)), peak(peaks.last())]
}

/// The number of noise columns in a row ([`noise_cells`]).
const NOISE_COLUMNS: usize = 11;
/// A window's second half with more than this times the first half's squared error is not a
/// steady state (noise alone moves the ratio by a few per cent over 20 seeds).
const STEADY_GROWTH: f64 = 2.0;
/// Fewer seeds than this and a noise row says its interval means little.
const MIN_NOISE_SEEDS: usize = 10;

/// Keeps the rows of `path` (a CSV with `point,id,...`) whose `(point, id)` is in `keep`,
/// then appends `new`; writes atomically.
fn rewrite_long(
    path: &Path,
    head: &str,
    keep: &BTreeSet<(String, String)>,
    new: &[Vec<String>],
) -> Result<()> {
    let mut text = format!("{head}\n");
    if path.exists() {
        let (h, rows) = read_csv(path)?;
        if h.join(",") == head {
            for r in rows {
                if r.len() >= 2 && keep.contains(&(r[0].clone(), r[1].clone())) {
                    text.push_str(&(csv_line(&r) + "\n"));
                }
            }
        }
    }
    for r in new {
        text.push_str(&(csv_line(r) + "\n"));
    }
    let tmp = path.with_extension("csv.tmp");
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// One point of the grid: its assignments, its key, and its scenario parsed with its
/// identity (or why it does not parse).
struct Point {
    assignments: Vec<(String, String)>,
    key: String,
    /// Its rounds of `mse.csv` ([`point_rounds_at`]; empty when it does not parse).
    at: Vec<u64>,
    parsed: std::result::Result<(scenario::Loaded, String), String>,
}

/// The rounds at which `mse.csv` reports `E|e|^2` for a scenario of `rounds` rounds: `--at`,
/// or by default a quarter, half and the last of them (each point's own: a sweep that
/// varies `rounds` reports every point at its own end, not at the base scenario's).
fn point_rounds_at(opts: &SweepOptions, rounds: u64) -> Vec<u64> {
    let mut v = if opts.at.is_empty() {
        vec![rounds / 4, rounds / 2, rounds.saturating_sub(1)]
    } else {
        opts.at.clone()
    };
    v.sort_unstable();
    v.dedup();
    v
}

/// [`point_rounds_at`] of the base scenario (the sweep's identity; each point measures at
/// its own, checked by [`check_grid_rounds`]).
fn rounds_at(base: &scenario::Loaded, opts: &SweepOptions) -> Vec<u64> {
    point_rounds_at(opts, base.scenario.rounds)
}

/// `--at` and `--mss-rounds` against every point's own rounds, before anything runs: a
/// sweep that varies `rounds` may ask for a round the base scenario does not have, and a
/// round past one point's end would otherwise be that point's error row after the others ran.
fn check_grid_rounds(points: &[Point], opts: &SweepOptions) -> Result<()> {
    let bad: Vec<(&Point, String)> = points
        .iter()
        .filter_map(|p| {
            let (loaded, _) = p.parsed.as_ref().ok()?;
            check_point_rounds(loaded, opts, &p.at)
                .err()
                .map(|e| (p, format!("{e:#}")))
        })
        .collect();
    if let Some((p, e)) = bad.first() {
        let more = match bad.len() {
            1 => String::new(),
            2 => " (and 1 more point)".to_string(),
            n => format!(" (and {} more points)", n - 1),
        };
        bail!(
            "point {}: {e}{more}; give rounds that every point of the grid has",
            p.key
        );
    }
    Ok(())
}

/// The grid, in order, each point's text parsed before anything runs: a key that fits the
/// scenario nowhere fails here, not as a sweep of error rows.
fn build_points(base: &scenario::Loaded, opts: &SweepOptions) -> Result<Vec<Point>> {
    anyhow::ensure!(opts.seeds >= 1, "--seeds must be at least 1");
    anyhow::ensure!(
        !opts.vary.is_empty(),
        "give at least one --vary KEY=V1,V2,..."
    );
    // Two `--vary` of one key (or of a key and a key inside it) would label each point with
    // a value the other one overwrote.
    for (i, a) in opts.vary.iter().enumerate() {
        for b in &opts.vary[i + 1..] {
            let inside = |outer: &str, inner: &str| {
                inner
                    .strip_prefix(outer)
                    .is_some_and(|rest| rest.starts_with('.') || rest.starts_with('['))
            };
            anyhow::ensure!(
                a.key != b.key,
                "--vary {}: the key is varied twice (give its values in one --vary)",
                a.key
            );
            if let Some((outer, inner)) = [(&a.key, &b.key), (&b.key, &a.key)]
                .into_iter()
                .find(|(o, i)| inside(o, i))
            {
                anyhow::bail!(
                    "--vary {inner} is inside --vary {outer}: one would overwrite the other (vary one of them)"
                );
            }
        }
    }
    let mut grid: Vec<Vec<(String, String)>> = vec![vec![]];
    for v in &opts.vary {
        grid = grid
            .into_iter()
            .flat_map(|p| {
                v.values.iter().map(move |val| {
                    let mut q = p.clone();
                    q.push((v.key.clone(), val.clone()));
                    q
                })
            })
            .collect();
    }
    let points: Vec<Point> = grid
        .iter()
        .map(|p| {
            let key = p
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect::<Vec<_>>()
                .join(";");
            let parsed = point_text(&base.text, p)
                .and_then(|text| {
                    let loaded =
                        scenario::parse_rewritten(&text, &format!("{} [{key}]", base.source))?;
                    let at = point_rounds_at(opts, loaded.scenario.rounds);
                    let id = point_id(&text, opts, &at);
                    Ok((loaded, id))
                })
                .map_err(|e| format!("{e:#}"));
            let at = parsed.as_ref().map_or(Vec::new(), |(l, _)| {
                point_rounds_at(opts, l.scenario.rounds)
            });
            Point {
                assignments: p.clone(),
                key,
                at,
                parsed,
            }
        })
        .collect();
    if let Some(first) = points.first() {
        if points.iter().all(|p| p.parsed.is_err()) {
            let e = first.parsed.as_ref().err().cloned().unwrap_or_default();
            bail!(
                "no point of the grid is a valid scenario (a misspelt --vary key, or values out of range?); the first: {e}"
            );
        }
    }
    Ok(points)
}

/// A finished point as the cells of its row (after `point, id, <values>`), or its error.
fn row_of(
    point: &Point,
    outcome: std::result::Result<PointOut, String>,
    width: usize,
) -> (Vec<String>, Option<PointOut>, Option<String>) {
    let id = point
        .parsed
        .as_ref()
        .map(|(_, id)| id.clone())
        .unwrap_or_default();
    let mut cells: Vec<String> = vec![point.key.clone(), id];
    cells.extend(point.assignments.iter().map(|(_, v)| v.clone()));
    match outcome {
        Ok(mut out) => {
            cells.append(&mut out.cells);
            (cells, Some(out), None)
        }
        Err(e) => {
            // A point that cannot run is a row that says why, not a lost sweep.
            let e = e.replace(['\n', '\r'], " ");
            let pad = width.saturating_sub(cells.len() + 1);
            cells.extend(std::iter::repeat_n(String::new(), pad));
            cells.push(e.clone());
            (cells, None, Some(e))
        }
    }
}

/// The end of every sweep: rows in grid order, the figures, the page.
fn finish(opts: &SweepOptions, points: &[Point]) -> Result<Vec<PathBuf>> {
    let csv = opts.out.join("sweep.csv");
    let groups_csv = opts.out.join("mss.csv");
    let mse_csv = opts.out.join("mse.csv");
    let order: Vec<&str> = points.iter().map(|p| p.key.as_str()).collect();
    let pos = |k: &str| order.iter().position(|o| *o == k).unwrap_or(usize::MAX);
    let (h, mut all) = read_csv(&csv)?;
    all.sort_by_key(|r| r.first().map_or(usize::MAX, |k| pos(k)));
    let mut text = csv_line(&h) + "\n";
    for r in &all {
        text.push_str(&(csv_line(r) + "\n"));
    }
    let tmp = opts.out.join("sweep.csv.tmp");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, &csv)?;
    // The long files too (a stable sort: within a point, rows keep their order).
    for long in [&groups_csv, &mse_csv] {
        let (h, mut all) = read_csv(long)?;
        all.sort_by_key(|r| r.first().map_or(usize::MAX, |k| pos(k)));
        let mut text = csv_line(&h) + "\n";
        for r in &all {
            text.push_str(&(csv_line(r) + "\n"));
        }
        let tmp = long.with_extension("csv.tmp");
        std::fs::write(&tmp, text)?;
        std::fs::rename(&tmp, long)?;
    }
    let mut files = vec![csv.clone(), groups_csv, mse_csv.clone()];
    for (fig, stem) in sweep_figures(&csv, &mse_csv, &opts.vary)? {
        files.extend(crate::plot::write(&fig, &opts.out, stem)?);
    }
    files.push(crate::report::write_index(&opts.out)?);
    Ok(files)
}

/// Runs the grid. A row of an earlier `out/sweep.csv` is reused only when its point has the
/// same identity (scenario text after the edits, seeds, rounds measured, tool version) and
/// no error; every other point runs. With `opts.shard`, runs one slice of the grid's
/// (point, seed) units instead ([`merge`] makes the sweep of the shards).
pub fn sweep(
    base: &scenario::Loaded,
    opts: &SweepOptions,
    interrupt: Arc<AtomicBool>,
) -> Result<SweepDone> {
    let at = rounds_at(base, opts);
    let points = build_points(base, opts)?;
    check_grid_rounds(&points, opts)?;
    check_seed_memory(&points, opts, crate::memory::available())?;
    if let Some(shard) = opts.shard {
        return sweep_shard(base, opts, &at, &points, shard, &interrupt);
    }
    crate::outdir::claim(
        &opts.out,
        Some(&base.text),
        crate::outdir::Kind::Sweep,
        opts.force,
    )?;
    let csv = opts.out.join("sweep.csv");
    let head = header(&opts.vary);
    // Earlier rows: point -> (id, error, cells, line of sweep.csv).
    let mut earlier: std::collections::BTreeMap<String, (String, String, Vec<String>, usize)> =
        Default::default();
    // Rows with another number of cells (a write cut short): point -> (line, cells).
    let mut damaged: std::collections::BTreeMap<String, (usize, usize)> = Default::default();
    if csv.exists() {
        let (h, rows) = read_csv(&csv)?;
        if h != head {
            bail!(
                "{} exists with other columns (another sweep, or an older version of the tool): use another --out, or remove it",
                csv.display()
            );
        }
        for (i, r) in rows.into_iter().enumerate() {
            if r.len() == head.len() {
                let err = r.last().cloned().unwrap_or_default();
                // Line 1 is the header.
                earlier.insert(r[0].clone(), (r[1].clone(), err, r, i + 2));
            } else if let Some(key) = r.first() {
                damaged.insert(key.clone(), (i + 2, r.len()));
            }
        }
    }
    let (mut reused, mut redone, mut retried) = (0, 0, 0);
    let mut why = std::collections::BTreeSet::new();
    let mut keep_rows: Vec<Vec<String>> = Vec::new();
    let mut todo: Vec<&Point> = Vec::new();
    // A row is reused only with its long rows: mss.csv's, and mse.csv's when it reports an
    // E|e|^2 (deleted files, or a kill between the appends, lost them for good).
    let long_keys = |name: &str, head: &str| -> BTreeSet<(String, String)> {
        let path = opts.out.join(name);
        match read_csv(&path) {
            Ok((h, rows)) if h.join(",") == head => rows
                .into_iter()
                .filter(|r| r.len() >= 2)
                .map(|r| (r[0].clone(), r[1].clone()))
                .collect(),
            _ => BTreeSet::new(),
        }
    };
    let (in_mss, in_mse) = if earlier.is_empty() {
        Default::default()
    } else {
        (
            long_keys("mss.csv", GROUPS_HEADER),
            long_keys("mse.csv", MSE_HEADER),
        )
    };
    let mse_round = head.iter().position(|h| h == "mse_round");
    let whole = |row: &Vec<String>| {
        let k = (row[0].clone(), row[1].clone());
        let reports_mse = mse_round
            .and_then(|i| row.get(i))
            .is_some_and(|c| !c.is_empty());
        in_mss.contains(&k) && (!reports_mse || in_mse.contains(&k))
    };
    for p in &points {
        let id = p.parsed.as_ref().map(|(_, id)| id.as_str()).unwrap_or("");
        match earlier.get(&p.key) {
            // The same point, without an error: reused unless its long rows are gone or a
            // cell is not one the tool writes.
            Some((old_id, err, row, _)) if old_id == id && err.is_empty() && !id.is_empty() => {
                let fault = if whole(row) {
                    row_fault(&head, row).map(|f| {
                        format!("a cell of its row is not one the tool writes ({f}: edited?)")
                    })
                } else {
                    Some("its rows of mss.csv or mse.csv were missing".to_string())
                };
                match fault {
                    Some(fault) => {
                        redone += 1;
                        why.insert(fault);
                        todo.push(p);
                    }
                    None => {
                        reused += 1;
                        keep_rows.push(row.clone());
                    }
                }
            }
            Some((old_id, err, row, line)) => {
                if !err.is_empty() {
                    retried += 1;
                } else if old_id != id && !is_point_id(old_id) {
                    // Not an identity of any rounds or version: the row itself is damaged.
                    redone += 1;
                    why.insert(format!(
                        "line {line} of {} is corrupted: its id {old_id:?} is not one the tool writes (16 hex digits)",
                        csv.display()
                    ));
                } else if old_id != id {
                    redone += 1;
                    let old_seeds = head
                        .iter()
                        .position(|h| h == "seeds")
                        .and_then(|i| row.get(i)?.parse::<u64>().ok());
                    match old_seeds {
                        Some(s) if s != opts.seeds => {
                            why.insert(format!("--seeds {s} then, {} now", opts.seeds));
                        }
                        _ => {
                            // The directory's scenario.toml is this one (outdir::claim),
                            // and the seeds are the same: what else goes into the id.
                            why.insert(format!(
                                "the rounds measured (--at, --mss-rounds) or the tool version \
                                 ({}) changed",
                                tool_version()
                            ));
                        }
                    }
                }
                todo.push(p);
            }
            None => {
                if let Some((line, cells)) = damaged.get(&p.key) {
                    redone += 1;
                    why.insert(format!(
                        "line {line} of {} is damaged: {cells} cells of {}",
                        csv.display(),
                        head.len()
                    ));
                }
                todo.push(p)
            }
        }
    }
    let gone: Vec<&String> = earlier
        .keys()
        .filter(|k| !points.iter().any(|p| &p.key == *k))
        .collect();
    // Another grid into the same directory would drop the earlier points' rows: asked for
    // with --force only.
    if !gone.is_empty() && !opts.force {
        bail!(
            "{} holds {} points not in this grid (the first: {}), whose rows this sweep would drop: put them in the grid, use another --out, or --force to drop them",
            csv.display(),
            gone.len(),
            gone[0]
        );
    }
    let dropped = gone.len();

    let bar = opts.progress.then(|| {
        let b = indicatif::ProgressBar::new(todo.len() as u64 * opts.seeds);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} {pos}/{len} runs [{bar:40}] {elapsed} elapsed, about {eta} left",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    // Rows are written as points finish, so an interrupted sweep keeps them.
    let keep_ids: BTreeSet<(String, String)> = keep_rows
        .iter()
        .map(|r| (r[0].clone(), r[1].clone()))
        .collect();
    {
        let mut text = csv_line(&head) + "\n";
        for r in &keep_rows {
            text.push_str(&(csv_line(r) + "\n"));
        }
        let tmp = opts.out.join("sweep.csv.tmp");
        std::fs::write(&tmp, text)?;
        std::fs::rename(&tmp, &csv)?;
    }
    let groups_csv = opts.out.join("mss.csv");
    let mse_csv = opts.out.join("mse.csv");
    rewrite_long(&groups_csv, GROUPS_HEADER, &keep_ids, &[])?;
    rewrite_long(&mse_csv, MSE_HEADER, &keep_ids, &[])?;
    struct Writers {
        rows: std::fs::File,
        groups: std::fs::File,
        mse: std::fs::File,
        count: usize,
        failed: Vec<(String, String)>,
    }
    let open = |p: &Path| std::fs::OpenOptions::new().append(true).open(p);
    let writers = Mutex::new(Writers {
        rows: open(&csv)?,
        groups: open(&groups_csv)?,
        mse: open(&mse_csv)?,
        count: 0,
        failed: Vec::new(),
    });
    todo.par_iter().try_for_each(|point| -> Result<()> {
        if interrupt.load(Ordering::SeqCst) {
            return Ok(());
        }
        let outcome = match &point.parsed {
            Ok((loaded, id)) => run_point(
                loaded,
                opts,
                &point.at,
                &point.key,
                id,
                &interrupt,
                bar.as_ref(),
            )
            .map_err(|e| format!("{e:#}")),
            Err(e) => Err(e.clone()),
        };
        if outcome.is_err() && interrupt.load(Ordering::SeqCst) {
            return Ok(());
        }
        let (cells, out, err) = row_of(point, outcome, head.len());
        let mut w = writers.lock().map_err(|_| anyhow::anyhow!("writer lock"))?;
        if let Some(out) = out {
            for r in &out.group_rows {
                writeln!(w.groups, "{}", csv_line(r))?;
            }
            for r in &out.mse_rows {
                writeln!(w.mse, "{}", csv_line(r))?;
            }
        }
        if let Some(e) = err {
            w.failed.push((point.key.clone(), e));
        }
        writeln!(w.rows, "{}", csv_line(&cells))?;
        w.rows.flush()?;
        w.groups.flush()?;
        w.mse.flush()?;
        w.count += 1;
        Ok(())
    })?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let interrupted = interrupt.load(Ordering::SeqCst);
    let w = writers
        .into_inner()
        .map_err(|_| anyhow::anyhow!("writer lock"))?;
    let (rows, mut failed) = (w.count, w.failed);
    drop((w.rows, w.groups, w.mse));
    let order: Vec<&str> = points.iter().map(|p| p.key.as_str()).collect();
    failed.sort_by_key(|(k, _)| order.iter().position(|o| o == k).unwrap_or(usize::MAX));
    let files = finish(opts, &points)?;
    Ok(SweepDone {
        rows,
        reused,
        redone,
        redone_why: why.into_iter().collect::<Vec<_>>().join("; "),
        retried,
        dropped,
        failed,
        interrupted,
        files,
    })
}

/// Reads a CSV written by `sweep` into a header and rows (cells unquoted).
pub fn read_csv(path: &Path) -> Result<(Vec<String>, Vec<Vec<String>>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let parse = crate::report::csv_cells;
    let mut lines = text.lines();
    let head = lines.next().map(parse).unwrap_or_default();
    Ok((head, lines.map(parse).collect()))
}

/// The sweep's figures: `sweep` (the measured growth factor of `E|e|^2` per round against
/// the first varied key, with its interval, beside `rho^2 pbar` and `rho^2` times the
/// measured open-loop fraction, and the line at 1), `sweep-growth` (the measured growth
/// factor against `rho^2 pbar`, erasure algorithm only) and `sweep-mse` (the absolute
/// mean-square modal error at the chosen rounds, log scale).
fn sweep_figures(csv: &Path, mse_csv: &Path, vary: &[Vary]) -> Result<Vec<(Figure, &'static str)>> {
    let (head, rows) = read_csv(csv)?;
    let (mse_head, mse_rows) = read_csv(mse_csv)?;
    let mcol = |name: &str| mse_head.iter().position(|h| h == name);
    let mut at: Vec<u64> = mse_rows
        .iter()
        .filter_map(|r| r.get(mcol("round")?)?.parse().ok())
        .collect();
    at.sort_unstable();
    at.dedup();
    // mse.csv's rows by (point, id, round), the first of each (a search per point and round
    // made a 60 x 60 grid's figures take 25 s).
    let mut mse_index: std::collections::HashMap<(&str, &str, u64), &Vec<String>> =
        Default::default();
    for m in &mse_rows {
        if let (Some(p), Some(id), Some(k)) = (
            m.first(),
            m.get(1),
            m.get(2).and_then(|c| c.parse::<u64>().ok()),
        ) {
            mse_index.entry((p.as_str(), id.as_str(), k)).or_insert(m);
        }
    }
    let col = |name: &str| head.iter().position(|h| h == name);
    let xkey = vary.first().map(|v| v.key.clone()).unwrap_or_default();
    let xi = col(&xkey);
    let numeric = xi.is_some_and(|i| {
        rows.iter()
            .all(|r| r.get(i).is_some_and(|c| c.parse::<f64>().is_ok()))
    });
    let others: Vec<usize> = vary.iter().skip(1).filter_map(|v| col(&v.key)).collect();
    let group_of = |r: &Vec<String>| {
        others
            .iter()
            .map(|&i| format!("{}={}", head[i], r.get(i).map_or("", String::as_str)))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut groups: Vec<String> = rows.iter().map(group_of).collect();
    groups.sort();
    groups.dedup();
    let cell = |r: &Vec<String>, name: &str| -> Option<f64> { r.get(col(name)?)?.parse().ok() };
    let decided = |r: &Vec<String>| {
        col("ms_trend")
            .and_then(|i| r.get(i))
            .is_some_and(|t| t == "decays" || t == "grows")
    };
    let x_of = |n: usize, r: &Vec<String>| -> Option<f64> {
        if numeric {
            r.get(xi?)?.parse().ok()
        } else {
            Some(n as f64)
        }
    };
    let pts = |group: &str,
               x: &dyn Fn(usize, &Vec<String>) -> Option<f64>,
               y: &str,
               only: Option<bool>| {
        let mut v: Vec<(f64, f64)> = rows
            .iter()
            .enumerate()
            .filter(|(_, r)| group_of(r) == group)
            .filter(|(_, r)| only.is_none_or(|d| decided(r) == d))
            .filter_map(|(n, r)| Some((x(n, r)?, cell(r, y)?)))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        v
    };
    let suffix = |g: &str| {
        if g.is_empty() {
            String::new()
        } else {
            format!(" ({g})")
        }
    };
    let x_label = xkey.clone();
    let x_ticks = if !numeric {
        crate::plot::XTicks::Categories(rows.iter().filter_map(|r| r.get(xi?).cloned()).collect())
    } else if rows.iter().all(|r| {
        xi.and_then(|i| r.get(i))
            .and_then(|c| c.parse::<f64>().ok())
            .is_some_and(|v| v.fract() == 0.0)
    }) {
        crate::plot::XTicks::Integer
    } else {
        crate::plot::XTicks::Auto
    };
    let has_theory = rows.iter().any(|r| cell(r, "rho2_pbar").is_some());
    let hline_label = if has_theory {
        "growth factor 1 (rho^2 pbar = 1)".to_string()
    } else {
        "growth factor 1".to_string()
    };
    let mut main = Vec::new();
    let mut vs = Vec::new();
    let mut mse = Vec::new();
    // The mean-square error figure's points that one seed carries (more than
    // `mss::MAX_SHARE` of the mean: the heavy tail, too few seeds to trust the value), and
    // the points whose error is exactly 0 (every seed at its rounding floor: nothing to draw
    // on a log axis).
    let (mut heavy, mut mse_zero, mut mse_rounds_seen) = (Vec::new(), Vec::new(), false);
    for (g, group) in groups.iter().enumerate() {
        let sfx = suffix(group);
        main.push(Series {
            label: format!("measured growth factor of E|e|^2 per round{sfx}"),
            points: pts(group, &x_of, "ms_growth", Some(true)),
            color: palette(3 * g),
            dashed: false,
            markers: true,
            line: true,
        });
        main.push(Series {
            label: format!("95 % interval{sfx}"),
            points: pts(group, &x_of, "ms_growth_lo", Some(true)),
            color: palette(3 * g),
            dashed: true,
            markers: false,
            line: true,
        });
        main.push(Series {
            label: String::new(),
            points: pts(group, &x_of, "ms_growth_hi", Some(true)),
            color: palette(3 * g),
            dashed: true,
            markers: false,
            line: true,
        });
        main.push(Series {
            label: format!("no verdict: too few seeds or interval contains 1 (see ms_note){sfx}"),
            points: pts(group, &x_of, "ms_growth", Some(false)),
            color: RGB_GREY,
            dashed: false,
            markers: true,
            line: true,
        });
        main.push(Series {
            label: format!("rho^2 x measured open-loop fraction{sfx}"),
            points: pts(group, &x_of, "empirical_rho2_open_loop", None),
            color: palette(3 * g + 2),
            dashed: false,
            markers: true,
            line: true,
        });
        // The theory's dashed line over the measured one: on a worst-case network the two
        // coincide, and the dashes stay visible on the solid line.
        main.push(Series {
            label: format!("theory: rho^2 pbar, a worst-case level-1 node's rate{sfx}"),
            points: pts(group, &x_of, "rho2_pbar", None),
            color: palette(3 * g + 1),
            dashed: true,
            markers: false,
            line: true,
        });
        let by_theory = |_: usize, r: &Vec<String>| cell(r, "rho2_pbar");
        vs.push(Series {
            label: format!("measured growth factor{sfx}"),
            points: pts(group, &by_theory, "ms_growth", Some(true)),
            color: palette(3 * g),
            dashed: false,
            markers: true,
            line: true,
        });
        vs.push(Series {
            label: format!("no verdict{sfx}"),
            points: pts(group, &by_theory, "ms_growth", Some(false)),
            color: RGB_GREY,
            dashed: false,
            markers: true,
            line: true,
        });
        for (a, k) in at.iter().enumerate() {
            // x from the point's row of sweep.csv, y and the largest seed's share of the
            // mean from its row of mse.csv at round k.
            let mut found: Vec<(f64, f64, f64, String)> = rows
                .iter()
                .enumerate()
                .filter(|(_, r)| group_of(r) == *group)
                .filter_map(|(n, r)| {
                    let x = x_of(n, r)?;
                    let (p, id) = (r.first()?, r.get(1)?);
                    let row = *mse_index.get(&(p.as_str(), id.as_str(), *k))?;
                    let y: f64 = row.get(mcol("mse")?)?.parse().ok()?;
                    let share: f64 = mcol("top_share")
                        .and_then(|i| row.get(i)?.parse().ok())
                        .unwrap_or(f64::NAN);
                    let name = xi.and_then(|i| r.get(i)).cloned().unwrap_or_default();
                    y.is_finite().then_some((x, y, share, name))
                })
                .collect();
            found.sort_by(|a, b| a.0.total_cmp(&b.0));
            mse_rounds_seen = true;
            let zero: Vec<String> = found
                .iter()
                .filter(|p| p.1 <= 0.0)
                .map(|p| p.3.clone())
                .collect();
            if !zero.is_empty() {
                mse_zero.push(format!("round {k}{sfx}: {xkey} = {}", zero.join(", ")));
            }
            heavy.extend(
                found
                    .iter()
                    .filter(|p| p.1 > 0.0 && p.2 > secest::mss::MAX_SHARE)
                    .map(|p| (p.0, p.1)),
            );
            mse.push(Series {
                label: format!("E|e|^2 at round {k}{sfx}"),
                points: found
                    .iter()
                    .filter(|p| p.1 > 0.0)
                    .map(|p| (p.0, p.1))
                    .collect(),
                color: palette(3 * g + a),
                dashed: false,
                markers: true,
                line: true,
            });
        }
    }
    // A noisy plant: the regular nodes' steady-state MSE as a ratio to the centralized
    // Kalman filter's prediction, the price of the network and of resilience, per group
    // (say one line per rule when the second --vary is the rule). A diverged point is drawn
    // at the top of the figure's range, marked, rather than left out.
    let unsteady = |r: &Vec<String>| {
        col("mse_steady")
            .and_then(|i| r.get(i))
            .is_some_and(|c| c == "false")
    };
    let steady_pts = |group: &str, y: &str| -> Vec<(f64, f64)> {
        let mut v: Vec<(f64, f64)> = rows
            .iter()
            .enumerate()
            .filter(|(_, r)| group_of(r) == group && !unsteady(r))
            .filter_map(|(n, r)| Some((x_of(n, r)?, cell(r, y)?)))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        v
    };
    let mut ratio = Vec::new();
    let mut diverged = Vec::new();
    for (g, group) in groups.iter().enumerate() {
        let sfx = suffix(group);
        for (label, y, dashed) in [
            (
                format!("regular nodes' MSE / centralized Kalman filter's{sfx}"),
                "mse_ratio",
                false,
            ),
            (
                format!("95 % interval over seeds{sfx}"),
                "mse_ratio_lo",
                true,
            ),
            (String::new(), "mse_ratio_hi", true),
        ] {
            ratio.push(Series {
                label,
                points: steady_pts(group, y),
                color: palette(g),
                dashed,
                markers: !dashed,
                line: true,
            });
        }
        let mine: Vec<&Vec<String>> = rows.iter().filter(|r| group_of(r) == *group).collect();
        let bad: Vec<String> = mine
            .iter()
            .filter(|r| unsteady(r))
            .map(|r| xi.and_then(|i| r.get(i)).cloned().unwrap_or_default())
            .collect();
        if !bad.is_empty() {
            let at = if bad.len() == mine.len() {
                format!("at every {xkey}")
            } else {
                format!("at {xkey} = {}", bad.join(", "))
            };
            let who = if group.is_empty() {
                String::new()
            } else {
                format!("{group} ")
            };
            diverged.push(format!("{who}{at}"));
        }
    }
    let mut ratio_figure = None;
    ratio.retain(|s| !s.points.is_empty());
    if !ratio.is_empty() || !diverged.is_empty() {
        let mut notes = vec![
            "1 = as good as one filter that sees every regular node's measurements (no network, no adversary)".to_string(),
        ];
        if !diverged.is_empty() {
            notes.push(format!(
                "not drawn, no steady state (the error still grows: see noise_note): {}",
                diverged.join("; ")
            ));
        }
        ratio_figure = Some((
            Figure {
                title: format!("price of resilience: steady-state MSE ratio over {xkey}"),
                x_label: x_label.clone(),
                y_label: "regular nodes' mean MSE / centralized Kalman filter's predicted MSE"
                    .into(),
                log_y: true,
                series: ratio,
                notes,
                hline: Some((1.0, "centralized Kalman filter".into())),
                x_ticks: x_ticks.clone(),
            },
            "sweep-mse-ratio",
        ));
    }
    let mut figures = Vec::new();
    main.retain(|s| !s.points.is_empty());
    let group_label = col("ms_group")
        .and_then(|i| rows.iter().find_map(|r| r.get(i).filter(|c| !c.is_empty())))
        .cloned()
        .unwrap_or_else(|| "non-source regular nodes".into());
    let mut main_notes = vec![format!(
        "measured on: {group_label} (the fastest-growing mode)"
    )];
    // No point measured (too few seeds, every seed at its floor): the lines left are theory
    // and the open-loop fraction, which must not pass for a measurement.
    let measured = rows
        .iter()
        .any(|r| cell(r, "ms_growth").is_some_and(f64::is_finite));
    if !measured {
        main_notes.push(format!(
            "no point has a measured growth factor (ms_note in sweep.csv says why){}",
            if has_theory {
                "; sweep-growth is not drawn"
            } else {
                ""
            }
        ));
    }
    // Measured clearly above the theory's rate (a strategy sweep's silent adversary: 0.589
    // [0.573, 0.607] over 0.50): no contradiction, but the figure must say why.
    let above: Vec<String> = rows
        .iter()
        .filter(|r| decided(r))
        .filter(|r| {
            matches!((cell(r, "ms_growth_lo"), cell(r, "rho2_pbar")), (Some(lo), Some(t)) if lo > t && t < 1.0)
        })
        .map(|r| {
            let x = xi.and_then(|i| r.get(i)).cloned().unwrap_or_default();
            let g = group_of(r);
            if g.is_empty() {
                x
            } else {
                format!("{x} ({g})")
            }
        })
        .collect();
    let above_notes = if above.is_empty() {
        Vec::new()
    } else {
        let listed = if above.join(", ").chars().count() <= 60 {
            above.join(", ")
        } else {
            format!("{} points", above.len())
        };
        vec![
            format!(
                "measured above rho^2 pbar at {xkey} = {listed}: rho^2 pbar is a level-1 node's own rate;"
            ),
            "a group's E|e|^2 also carries what its in-neighbours' errors feed in (deeper MEDAG levels, observers):".into(),
            "Theorem 2 says E|e|^2 decays when rho^2 pbar < 1, not at that rate".into(),
        ]
    };
    main_notes.extend(above_notes.iter().cloned());
    figures.push((
        Figure {
            title: format!("mean-square error growth over {xkey}"),
            x_label: x_label.clone(),
            y_label: "per-round growth factor of the absolute E|zhat_ij - z_j|^2".into(),
            log_y: false,
            series: main,
            notes: main_notes,
            hline: Some((1.0, hline_label.clone())),
            x_ticks: x_ticks.clone(),
        },
        "sweep",
    ));
    vs.retain(|s| !s.points.is_empty());
    if !vs.is_empty() {
        let (lo, hi) = vs
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x), b.max(x))
            });
        vs.push(Series {
            label: "growth factor = rho^2 pbar (a worst-case node)".into(),
            points: vec![(lo, lo), (hi, hi)],
            color: RGB_BLACK,
            dashed: true,
            markers: false,
            line: true,
        });
        figures.push((
            Figure {
                title: "measured growth of E|e|^2 against the Theorem 2 criterion".into(),
                x_label: "rho^2 pbar (theory)".into(),
                y_label: "measured per-round growth factor of E|e|^2".into(),
                log_y: false,
                series: vs,
                notes: std::iter::once(if hi > lo {
                    format!("measured on: {group_label}")
                } else {
                    // (A strategy sweep: the theory's worst case is the same for each.)
                    format!(
                        "measured on: {group_label}; every point has rho^2 pbar = {lo:.4}: only their spread is shown"
                    )
                })
                .chain(above_notes)
                .collect(),
                hline: Some((1.0, "growth factor 1".into())),
                x_ticks: crate::plot::XTicks::Auto,
            },
            "sweep-growth",
        ));
    }
    mse.retain(|s| !s.points.is_empty());
    if !heavy.is_empty() {
        heavy.sort_by(|a, b| a.0.total_cmp(&b.0));
        mse.push(Series {
            label: format!(
                "one seed carries more than {:.0} % of this mean: too few seeds, not a verdict",
                100.0 * secest::mss::MAX_SHARE
            ),
            points: heavy,
            color: RGB_GREY,
            dashed: false,
            markers: true,
            line: false,
        });
    }
    if mse_rounds_seen && (!mse.is_empty() || !mse_zero.is_empty()) {
        let mut notes = vec![format!("measured on: {group_label}")];
        if !mse_zero.is_empty() {
            let listed = format!(
                "E|e|^2 = 0 (every seed at its rounding floor), not drawn on the log axis, at {}",
                mse_zero.join("; ")
            );
            // A note wider than the figure would be cut off: then the count, and where.
            notes.push(if listed.chars().count() <= 150 {
                listed
            } else {
                format!(
                    "E|e|^2 = 0 (every seed at its rounding floor), not drawn on the log axis, at {} of the rounds shown (mse.csv)",
                    mse_zero.len()
                )
            });
        }
        figures.push((
            Figure {
                title: format!("mean-square modal error over {xkey}"),
                x_label,
                y_label: "absolute mean-square modal error E|zhat_ij - z_j|^2".into(),
                log_y: true,
                series: mse,
                notes,
                hline: None,
                x_ticks: x_ticks.clone(),
            },
            "sweep-mse",
        ));
    }
    figures.extend(ratio_figure);
    Ok(figures)
}

/// `figure pbar`: `rho^2 pbar` against `p` for each `m`, the line at 1, the table of the
/// largest tolerable `p`, and optionally a sweep's empirical curve.
pub fn pbar_figure(
    rho: f64,
    f: u64,
    ms: &[u64],
    sweep_csv: Option<&Path>,
    out: &Path,
    force: bool,
) -> Result<Vec<PathBuf>> {
    anyhow::ensure!(
        rho.is_finite() && rho > 0.0,
        "--rho must be a positive number"
    );
    anyhow::ensure!(!ms.is_empty(), "--m needs at least one value");
    anyhow::ensure!(f <= 1000, "--f {f}: at most 1000");
    if let Some(m) = ms.iter().find(|&&m| m == 0 || m > 1000) {
        bail!("--m {m}: each m must be between 1 and 1000");
    }
    if let Some((i, m)) = ms.iter().enumerate().find(|(i, m)| ms[..*i].contains(m)) {
        bail!(
            "--m {m} is given twice (at positions {} and {}): give each m once",
            ms.iter().position(|x| x == m).unwrap_or(0) + 1,
            i + 1
        );
    }
    let mut series = Vec::new();
    for (i, &m) in ms.iter().enumerate() {
        let points = (0..=400).map(|s| {
            let p = s as f64 / 400.0;
            (p, rho * rho * pbar(p, f, m))
        });
        series.push(Series {
            label: format!("m = {m}"),
            points: points.collect(),
            color: palette(i),
            dashed: false,
            markers: false,
            line: true,
        });
    }
    if let Some(csv) = sweep_csv {
        let (head, rows) = read_csv(csv)?;
        let col = |n: &str| head.iter().position(|h| h == n);
        let (Some(pi), Some(ei), Some(ti)) = (
            col("channel.p"),
            col("empirical_rho2_open_loop"),
            col("rho2_pbar"),
        ) else {
            bail!("{}: a sweep over channel.p with the erasure algorithm is needed (columns channel.p, empirical_rho2_open_loop, rho2_pbar)", csv.display());
        };
        let mut emp: Vec<(f64, f64)> = rows
            .iter()
            .filter_map(|r| Some((r.get(pi)?.parse().ok()?, r.get(ei)?.parse().ok()?)))
            .collect();
        let mut th: Vec<(f64, f64)> = rows
            .iter()
            .filter_map(|r| Some((r.get(pi)?.parse().ok()?, r.get(ti)?.parse().ok()?)))
            .collect();
        emp.sort_by(|a, b| a.0.total_cmp(&b.0));
        th.sort_by(|a, b| a.0.total_cmp(&b.0));
        let rho_net = col("rho")
            .and_then(|i| rows.first()?.get(i)?.parse::<f64>().ok())
            .unwrap_or(f64::NAN);
        // The network's points over curves of another rho or f would compare nothing.
        if rho_net.is_finite() && (rho_net - rho).abs() > 1e-6 * rho.abs().max(1.0) {
            bail!(
                "{}: the sweep's network has rho = {rho_net}, the figure's curves --rho {rho}: use --rho {rho_net} (and the sweep's f)",
                csv.display()
            );
        }
        let beside = csv.with_file_name("scenario.toml");
        if let Some(sweep_f) = std::fs::read_to_string(&beside)
            .ok()
            .and_then(|t| scenario::parse(&t, &beside.display().to_string()).ok())
            .map(|l| l.scenario.f as u64)
        {
            let varied = head.iter().any(|h| h == "f");
            anyhow::ensure!(
                varied || sweep_f == f,
                "{}: the sweep's scenario has f = {sweep_f} ({}), the figure's curves --f {f}: use --f {sweep_f}",
                csv.display(),
                beside.display()
            );
        }
        series.push(Series {
            label: format!("network (rho = {rho_net:.3}): rho^2 pbar"),
            points: th,
            color: RGB_BLACK,
            dashed: true,
            markers: false,
            line: true,
        });
        series.push(Series {
            label: "network: rho^2 x measured open-loop fraction".into(),
            points: emp,
            color: RGB_BLACK,
            dashed: false,
            markers: true,
            line: true,
        });
    }
    let fig = Figure {
        title: format!("effective erasure probability, rho = {rho}, f = {f}"),
        x_label: "erasure probability p".into(),
        y_label: "rho^2 pbar".into(),
        log_y: false,
        series,
        notes: vec![],
        hline: Some((1.0, "rho^2 pbar = 1".into())),
        x_ticks: crate::plot::XTicks::Auto,
    };
    // (Only now: a refused figure leaves `out` as it was.)
    crate::outdir::claim(out, None, crate::outdir::Kind::Figure, force)?;
    let mut files = crate::plot::write(&fig, out, "pbar")?;
    let table = out.join("pbar-table.csv");
    let mut t = String::from("m,max_tolerable_p\n");
    for &m in ms {
        match max_tolerable_p(rho, f, m) {
            Some(p) => t.push_str(&format!("{m},{}\n", tolerable_p_text(p))),
            None => t.push_str(&format!("{m},none\n")),
        }
    }
    std::fs::write(&table, t)?;
    files.push(table);
    files.push(crate::report::write_index(out)?);
    Ok(files)
}

/// A largest tolerable erasure probability as printed: six significant digits (a p close to
/// 0, of a rho near the limit, is not 0.0000), rounded down, so that the printed p itself
/// meets the criterion (rounded to the nearest, theorem2-worst-case's 0.326460 read 0.3265,
/// whose `rho^2 pbar` is 1.0001).
pub fn tolerable_p_text(p: f64) -> String {
    let digits = if p > 0.0 {
        (5 - p.log10().floor() as i64).clamp(4, 16) as usize
    } else {
        4
    };
    let near = format!("{p:.digits$}");
    match near.parse::<f64>() {
        Ok(v) if v > p => {
            let down = v - 10f64.powi(-(digits as i32));
            format!("{:.digits$}", down.max(0.0))
        }
        _ => near,
    }
}

const RGB_BLACK: plotters::style::RGBColor = plotters::style::RGBColor(0, 0, 0);
const RGB_GREY: plotters::style::RGBColor = plotters::style::RGBColor(150, 150, 150);

#[cfg(test)]
mod tests {
    #[test]
    fn a_shards_seeds_are_its_units() {
        for (points, seeds, n) in [
            (3u64, 7u64, 1u64),
            (3, 7, 2),
            (4, 5, 3),
            (2, 3, 10),
            (5, 1, 4),
        ] {
            let mut all = Vec::new();
            for i in 1..=n {
                for p in 0..points {
                    let walk: Vec<u64> = (0..seeds)
                        .filter(|s| (p * seeds + s) % n == i - 1)
                        .collect();
                    let mine: Vec<u64> = super::shard_seeds(p, seeds, (i, n)).collect();
                    assert_eq!(mine, walk, "point {p} of shard {i}/{n}, {seeds} seeds");
                    all.extend(mine.iter().map(|s| p * seeds + s));
                }
            }
            all.sort_unstable();
            assert_eq!(all, (0..points * seeds).collect::<Vec<_>>());
        }
        // A billion seeds in a billion shards: one step, not a walk.
        let last: Vec<u64> =
            super::shard_seeds(2, 1_000_000_000, (1_000_000_000, 1_000_000_000)).collect();
        assert_eq!(last, vec![999_999_999]);
    }

    use super::*;

    /// The settling columns: the lower median over seeds, a seed that never settled
    /// counting as after the last round (so a median of those is empty), and a NaN peak
    /// counting as the largest.
    #[test]
    fn settling_cells_take_the_median_and_count_what_never_settled() {
        let seed = |settled: Option<u64>, peak: f64| SeedResult {
            converged: settled.is_some(),
            settled,
            peak,
            squared: vec![],
            open_loop: vec![],
            noise: None,
            theorem1: None,
        };
        let cells = |r: &[SeedResult]| settling_cells(r, 100).map(|c| c.to_string());
        assert_eq!(
            cells(&[seed(Some(30), 1.0), seed(None, 4.0), seed(Some(5), 2.0)]),
            ["30", "2e0", "4e0"]
        );
        assert_eq!(
            cells(&[seed(None, 1.0), seed(Some(7), f64::NAN), seed(None, 3.0)]),
            ["", "3e0", "NaN"]
        );
        assert_eq!(
            cells(&[seed(Some(0), 1.0), seed(Some(9), 1.0)]),
            ["0", "1e0", "1e0"]
        );
    }

    /// The printed largest tolerable p meets the criterion itself (rounded to the nearest,
    /// theorem2-worst-case's read 0.3265, whose `rho^2 pbar` is 1.0001), and is within one
    /// unit of its last digit of the exact one.
    #[test]
    fn the_printed_tolerable_p_is_tolerable() {
        let mut seen = 0;
        for rho in [1.0001, 1.05, 1.2, 1.5, 2.0, 3.0, 10.0] {
            for f in 0..4 {
                for m in [1, 2, 3, 5] {
                    let Some(p) = max_tolerable_p(rho, f, m) else {
                        continue;
                    };
                    let text = tolerable_p_text(p);
                    let t: f64 = text.parse().unwrap_or_else(|e| panic!("{text}: {e}"));
                    let digits = text.split('.').nth(1).map_or(0, str::len) as i32;
                    assert!(
                        t <= p && p - t <= 1.000001 * 10f64.powi(-digits),
                        "rho {rho}, f {f}, m {m}: {p} printed {text}"
                    );
                    assert!(
                        secest::theory::effective_erasure(rho, t, f, m) < 1.0,
                        "rho {rho}, f {f}, m {m}: {text} fails the criterion"
                    );
                    seen += 1;
                }
            }
        }
        assert!(seen > 50, "{seen}");
        assert_eq!(tolerable_p_text(0.3264599), "0.326459");
        assert_eq!(tolerable_p_text(0.5), "0.500000");
    }

    /// The mean-square error figure marks the points one seed carries and names the points
    /// whose error is 0, instead of drawing the first as verdicts and leaving the second
    /// out in silence (or the whole figure, when every point is 0).
    #[test]
    fn the_mse_figure_marks_heavy_tails_and_names_zero_points() {
        let dir = std::env::temp_dir().join(format!("secest-mse-fig-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (csv, mse) = (dir.join("sweep.csv"), dir.join("mse.csv"));
        std::fs::write(
            &csv,
            "point,id,channel.p,ms_trend\na,1,0.1,decays\nb,2,0.2,decays\nc,3,0.3,undecided\n",
        )
        .unwrap();
        let vary = vec![Vary {
            key: "channel.p".into(),
            values: vec!["0.1".into(), "0.2".into(), "0.3".into()],
        }];
        let figure = |rows: &str| {
            std::fs::write(&mse, format!("{MSE_HEADER}\n{rows}")).unwrap();
            sweep_figures(&csv, &mse, &vary)
                .unwrap()
                .into_iter()
                .find(|(_, stem)| *stem == "sweep-mse")
                .map(|(f, _)| f)
        };
        let f = figure("a,1,9,1e-3,0,1,0.05\nb,2,9,1e-2,0,1,0.6\nc,3,9,0e0,0e0,0e0,NaN\n")
            .expect("drawn");
        let at9 = f
            .series
            .iter()
            .find(|s| s.label.starts_with("E|e|^2 at round 9"))
            .unwrap();
        assert_eq!(at9.points, vec![(0.1, 1e-3), (0.2, 1e-2)]);
        let heavy = f
            .series
            .iter()
            .find(|s| s.label.contains("one seed carries"))
            .unwrap();
        assert_eq!(heavy.points, vec![(0.2, 1e-2)]);
        assert!(!heavy.line && heavy.markers);
        assert!(
            f.notes
                .iter()
                .any(|n| n.contains("E|e|^2 = 0") && n.contains("channel.p = 0.3")),
            "{:?}",
            f.notes
        );
        // Every point 0: still a figure, which says so.
        let f = figure("a,1,9,0e0,0,0,NaN\nb,2,9,0e0,0,0,NaN\nc,3,9,0e0,0,0,NaN\n").expect("drawn");
        assert!(f.series.iter().all(|s| s.points.is_empty()));
        assert!(f
            .notes
            .iter()
            .any(|n| n.contains("channel.p = 0.1, 0.2, 0.3")));
        // No seed over the share: no grey marks.
        let f = figure("a,1,9,1e-3,0,1,0.05\nb,2,9,1e-2,0,1,0.1\n").expect("drawn");
        assert!(!f
            .series
            .iter()
            .any(|s| s.label.contains("one seed carries")));
        // The growth figure of a sweep with no measured growth factor says so; with one, it
        // does not.
        let main = |sweep: &str| {
            std::fs::write(&csv, sweep).unwrap();
            let figs = sweep_figures(&csv, &mse, &vary).unwrap();
            let names: Vec<&str> = figs.iter().map(|(_, stem)| *stem).collect();
            let (f, _) = figs.into_iter().find(|(_, stem)| *stem == "sweep").unwrap();
            (f.notes, names)
        };
        let none = "point,id,channel.p,ms_growth,rho2_pbar\na,1,0.1,NaN,0.4\nb,2,0.2,,0.6\n";
        let (notes, names) = main(none);
        assert!(
            notes
                .iter()
                .any(|n| n.contains("no point has a measured growth factor")
                    && n.contains("sweep-growth is not drawn")),
            "{notes:?}"
        );
        assert!(!names.contains(&"sweep-growth"), "{names:?}");
        let one = "point,id,channel.p,ms_growth,rho2_pbar\na,1,0.1,0.5,0.4\nb,2,0.2,,0.6\n";
        let (notes, names) = main(one);
        assert!(!notes.iter().any(|n| n.contains("no point")), "{notes:?}");
        assert!(names.contains(&"sweep-growth"), "{names:?}");
        // A decided growth factor clearly above rho^2 pbar (< 1) is explained on both growth
        // figures; one whose interval reaches it, an undecided one or one where rho^2 pbar
        // >= 1 is not.
        let head = "point,id,channel.p,ms_trend,ms_growth,ms_growth_lo,ms_growth_hi,rho2_pbar";
        let notes_of = |rows: &str| {
            std::fs::write(&csv, format!("{head}\n{rows}")).unwrap();
            sweep_figures(&csv, &mse, &vary)
                .unwrap()
                .into_iter()
                .filter(|(_, stem)| stem.starts_with("sweep") && *stem != "sweep-mse")
                .map(|(f, stem)| (stem, f.notes.join(" ")))
                .collect::<Vec<_>>()
        };
        let above =
            notes_of("a,1,0.1,decays,0.59,0.57,0.61,0.5\nb,2,0.2,decays,0.4,0.3,0.5,0.45\n");
        assert_eq!(above.len(), 2, "{above:?}");
        for (stem, n) in &above {
            assert!(
                n.contains("measured above rho^2 pbar at channel.p = 0.1:")
                    && n.contains("not at that rate"),
                "{stem}: {n}"
            );
        }
        for rows in [
            "a,1,0.1,decays,0.52,0.49,0.55,0.5\n",
            "a,1,0.1,undecided,0.59,0.57,0.61,0.5\n",
            "a,1,0.1,grows,1.2,1.1,1.3,1.05\n",
        ] {
            for (stem, n) in notes_of(rows) {
                assert!(!n.contains("measured above"), "{rows}: {stem}: {n}");
            }
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The row reports the mode that decides the network's verdict: a decided slower mode
    /// (mode 1, `decays 0.834`) stood for an undecided faster one (mode 0, one seed
    /// carrying 95 % of its mean), so the row read `decays`.
    #[test]
    fn a_row_reports_the_mode_that_decides_the_networks_verdict() {
        let est = |trend, growth| mss::MsEstimate {
            seeds: 100,
            window: None,
            mean: vec![],
            max_share: vec![],
            growth,
            growth_ci: (growth, growth),
            trend,
            note: String::new(),
        };
        let pick = |es: &[mss::MsEstimate]| {
            es.iter()
                .enumerate()
                .max_by(|a, b| report_order(a.1, b.1))
                .map(|(i, _)| i)
        };
        use mss::Trend::{Decays, Grows, Undecided};
        assert_eq!(pick(&[est(Undecided, 1.3), est(Decays, 0.834)]), Some(0));
        assert_eq!(
            pick(&[est(Decays, 0.834), est(Undecided, f64::NAN)]),
            Some(1)
        );
        assert_eq!(pick(&[est(Undecided, 1.5), est(Grows, 1.01)]), Some(1));
        assert_eq!(pick(&[est(Decays, 0.5), est(Decays, 0.9)]), Some(1));
        assert_eq!(pick(&[est(Grows, 1.2), est(Grows, 1.1)]), Some(0));
    }

    /// Too many seeds for the memory are refused before anything runs (an allocation of
    /// 800 GB aborted, `u64::MAX` panicked on a capacity overflow); a shard holds its share.
    #[test]
    fn too_many_seeds_for_the_memory_are_refused() {
        let base =
            scenario::parse(scenario::embedded("theorem2-worst-case").unwrap(), "t").unwrap();
        let mut opts = SweepOptions {
            vary: vec![Vary {
                key: "channel.p".into(),
                values: vec!["0.1".into()],
            }],
            seeds: 100,
            at: vec![],
            mss_rounds: None,
            out: std::env::temp_dir().join("never-written"),
            force: false,
            progress: false,
            shard: None,
        };
        let points = build_points(&base, &opts).unwrap();
        let per_seed = (base.scenario.rounds + base.scenario.graph.len() as u64) * 8 + 64;
        let gib = 1u64 << 30;
        assert!(check_seed_memory(&points, &opts, Some(gib)).is_ok());
        opts.seeds = gib / per_seed + 1;
        let e = check_seed_memory(&points, &opts, Some(gib))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("held in memory") && e.contains("1.0 GiB is available"),
            "{e}"
        );
        opts.shard = Some((1, 2));
        assert!(check_seed_memory(&points, &opts, Some(gib)).is_ok());
        opts.seeds = u64::MAX;
        assert!(check_seed_memory(&points, &opts, None)
            .unwrap_err()
            .to_string()
            .contains("at most"));
    }

    #[test]
    fn setting_keys_in_a_scenario() {
        let base = scenario::embedded("theorem2-erasure").unwrap();
        let t = point_text(
            base,
            &[
                ("channel.p".into(), "0.25".into()),
                ("algorithm.m".into(), "3".into()),
            ],
        )
        .unwrap();
        let l = scenario::parse(&t, "x").unwrap();
        assert_eq!(l.scenario.channel, ChannelModel::Erasure { p: 0.25 });
        assert_eq!(l.scenario.m, 3);
        let t = point_text(
            base,
            &[("adversary[0].strategy".into(), "\"random\"".into())],
        )
        .unwrap();
        assert_eq!(
            scenario::parse(&t, "x").unwrap().scenario.adversaries[0]
                .1
                .name(),
            "random"
        );
        assert!(point_text(base, &[("adversary[5].strategy".into(), "x".into())]).is_err());
        assert!(parse_vary("channel.p").is_err());
        assert_eq!(parse_vary("f=1,2").unwrap().values, vec!["1", "2"]);
        // Commas inside arrays, inline tables and strings do not split values.
        assert_eq!(
            parse_vary("system.x0=[1,2],[3,4]").unwrap().values,
            vec!["[1,2]", "[3,4]"]
        );
        assert_eq!(
            parse_vary(r#"adversary[0]={strategy="bias", offset=2},{strategy="silent"}"#)
                .unwrap()
                .values,
            vec![r#"{strategy="bias", offset=2}"#, r#"{strategy="silent"}"#]
        );
        assert_eq!(
            parse_vary(r#"name="a,b",c"#).unwrap().values,
            vec![r#""a,b""#, "c"]
        );
        assert!(parse_vary("x=[1,2").is_err());
        assert!(parse_vary("x=1]").is_err());
        // Arrays of arrays take one index per level.
        let t = point_text(
            scenario::embedded("quickstart").unwrap(),
            &[("system.A[1][1]".into(), "0.25".into())],
        )
        .unwrap();
        let a = scenario::parse(&t, "x")
            .unwrap()
            .scenario
            .system
            .a()
            .clone();
        assert_eq!(a[(1, 1)], 0.25);
        for (bad, want) in [
            ("system.A[1][9]", "`A[1]` has 3 entries, no [9]"),
            ("system.A[1][x]", "bad index `x`"),
            ("system.A[0][0][0]", "`A[0][0]` is not an array"),
            ("system.B[0][0]", "the scenario has no `B` to index into"),
            ("system.A[0", "bad index"),
        ] {
            let e = point_text(
                scenario::embedded("quickstart").unwrap(),
                &[(bad.into(), "1".into())],
            )
            .unwrap_err();
            assert!(format!("{e:#}").contains(want), "{bad}: {e:#}");
        }
        // An empty value is a typo, never a value to drop in silence.
        for bad in [
            "channel.p=0.1,,0.2",
            "channel.p=0.1,",
            "channel.p=,0.1",
            "f= , ",
        ] {
            assert!(parse_vary(bad).is_err(), "{bad}");
        }
        assert!(parse_vary("channel.p=0.1,,0.2")
            .unwrap_err()
            .contains("value 2 of 3 is empty"));
        // The same value twice, as written or as TOML reads it.
        for dup in [
            "channel.p=0.1,0.2,0.1",
            "channel.p=0.1,0.10",
            "x=[1, 2],[1,2]",
            "a=silent,silent",
        ] {
            let e = parse_vary(dup).unwrap_err();
            assert!(e.contains("again: each point runs once"), "{dup}: {e}");
        }
        assert!(parse_vary("channel.p=0.1,0.01").is_ok());
        // An escaped quote inside a basic string does not end it.
        assert_eq!(
            parse_vary(r#"name="a\"b",c"#).unwrap().values,
            vec![r#""a\"b""#, "c"]
        );
        // A strategy replaces the old strategy's parameters but keeps the nodes.
        let qs = scenario::embedded("quickstart").unwrap();
        for v in ["\"stealthy\"", "stealthy"] {
            let t = point_text(qs, &[("adversary[0].strategy".into(), v.into())]).unwrap();
            let l = scenario::parse(&t, "x").unwrap();
            assert_eq!(l.scenario.adversaries[0].0, 3);
            assert_eq!(l.scenario.adversaries[0].1.name(), "stealthy");
        }
        let t = point_text(
            qs,
            &[(
                "adversary[0]".into(),
                r#"{strategy="bias", offset=2.5}"#.into(),
            )],
        )
        .unwrap();
        let l = scenario::parse(&t, "x").unwrap();
        assert_eq!(l.scenario.adversaries[0].0, 3);
        assert_eq!(l.scenario.adversaries[0].1.to_string(), "bias 2.5");
    }
}

/// `I/N` for `--shard`: the I-th (1-based) of N disjoint slices.
pub fn parse_shard(s: &str) -> std::result::Result<(u64, u64), String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("`{s}`: expected I/N, e.g. 2/8 (the 2nd of 8 slices)"))?;
    let i: u64 = i
        .trim()
        .parse()
        .map_err(|_| format!("`{i}` is not a number"))?;
    let n: u64 = n
        .trim()
        .parse()
        .map_err(|_| format!("`{n}` is not a number"))?;
    if n == 0 || i == 0 || i > n {
        return Err(format!("`{s}`: I must be between 1 and N"));
    }
    Ok((i, n))
}

/// What a shard directory records about its sweep (`shard.json`): enough to rebuild every
/// point, and the identity that merging checks.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug, PartialEq)]
struct ShardInfo {
    /// BLAKE3 of everything the sweep's rows depend on.
    sweep: String,
    shard: u64,
    of: u64,
    tool_version: String,
    source: String,
    vary: Vec<(String, Vec<String>)>,
    seeds: u64,
    at: Vec<u64>,
    mss_rounds: Option<(u64, u64)>,
}

/// One (point, seed) unit of a shard, floats as their bits (exact, NaN included).
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
struct StoredSeed {
    point: String,
    /// The seed's offset from the point's seed.
    seed: u64,
    /// Why the unit could not run (then the point's merged row is an error row).
    error: Option<String>,
    converged: bool,
    #[serde(default)]
    settled: Option<u64>,
    /// [`SeedResult::peak`] as bits.
    #[serde(default)]
    peak: u64,
    squared: Vec<Vec<u64>>,
    open_loop: Vec<u64>,
    /// [`SeedNoise`] as bits, for a noisy plant.
    #[serde(default)]
    noise: Option<[u64; 4]>,
    /// [`SeedResult::theorem1`].
    #[serde(default)]
    theorem1: Option<bool>,
}

fn sweep_identity(base: &scenario::Loaded, opts: &SweepOptions, at: &[u64]) -> String {
    let mut h = blake3::Hasher::new();
    h.update(tool_version().as_bytes());
    h.update(base.text.as_bytes());
    for v in &opts.vary {
        h.update(format!("\nvary {} = {:?}", v.key, v.values).as_bytes());
    }
    h.update(
        format!(
            "\nseeds {}\nat {at:?}\nmss {:?}\n",
            opts.seeds, opts.mss_rounds
        )
        .as_bytes(),
    );
    h.finalize().to_hex()[..16].to_string()
}

/// The seeds of point `p` (of `seeds` each) in shard `I/N`: those whose unit `p seeds + s`
/// is `I - 1` modulo `N`, stepped through (not a walk of every seed: `--shard 1/10^9` of
/// 10^9 seeds took seconds a point).
fn shard_seeds(p: u64, seeds: u64, (i, n): (u64, u64)) -> impl Iterator<Item = u64> {
    let n = n.max(1);
    let n128 = u128::from(n);
    let base = u128::from(p) * u128::from(seeds) % n128;
    let first = (u128::from(i.saturating_sub(1)) % n128 + n128 - base) % n128;
    // (`first < n`, a u64.)
    (first as u64..seeds).step_by(usize::try_from(n).unwrap_or(usize::MAX))
}

/// `sweep --shard I/N`: runs the units `u` (point `u / seeds`, seed `u % seeds`) with
/// `u % N == I - 1` and appends each one's raw results to `samples.jsonl`; `sweep merge`
/// turns the shards into the sweep. A shard that is run again does only its missing units.
fn sweep_shard(
    base: &scenario::Loaded,
    opts: &SweepOptions,
    at: &[u64],
    points: &[Point],
    (i, n): (u64, u64),
    interrupt: &AtomicBool,
) -> Result<SweepDone> {
    crate::outdir::claim(
        &opts.out,
        Some(&base.text),
        crate::outdir::Kind::Shard,
        opts.force,
    )?;
    let info = ShardInfo {
        sweep: sweep_identity(base, opts, at),
        shard: i,
        of: n,
        tool_version: tool_version(),
        source: base.source.clone(),
        vary: opts
            .vary
            .iter()
            .map(|v| (v.key.clone(), v.values.clone()))
            .collect(),
        seeds: opts.seeds,
        at: opts.at.clone(),
        mss_rounds: opts.mss_rounds,
    };
    let info_path = opts.out.join("shard.json");
    let samples_path = opts.out.join("samples.jsonl");
    let mut done: BTreeSet<(String, u64)> = BTreeSet::new();
    let same = std::fs::read_to_string(&info_path)
        .ok()
        .and_then(|t| serde_json::from_str::<ShardInfo>(&t).ok())
        .is_some_and(|old| old == info);
    if same {
        if let Ok(text) = std::fs::read_to_string(&samples_path) {
            for line in text.lines() {
                if let Ok(s) = serde_json::from_str::<StoredSeed>(line) {
                    done.insert((s.point, s.seed));
                }
            }
        }
    } else {
        // Another shard's units (another grid, seeds or slice, or a damaged shard.json) are
        // not thrown away unasked.
        let held = std::fs::read_to_string(&samples_path)
            .map(|t| t.lines().filter(|l| !l.trim().is_empty()).count())
            .unwrap_or(0);
        if held > 0 && !opts.force {
            bail!(
                "{} holds {held} units of another shard ({} is not this shard's, or is damaged): use another --out, or --force to replace them",
                samples_path.display(),
                info_path.display()
            );
        }
        std::fs::write(&samples_path, "")
            .with_context(|| format!("writing {}", samples_path.display()))?;
    }
    // (Written whole and renamed: a crash mid-write must not leave a damaged shard.json.)
    let tmp = opts.out.join("shard.json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(&info)? + "\n")
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &info_path)
        .with_context(|| format!("writing {}", info_path.display()))?;
    let writer = Mutex::new(
        std::fs::OpenOptions::new()
            .append(true)
            .open(&samples_path)?,
    );
    let (mut units, mut reused) = (0usize, 0usize);
    for (p, point) in points.iter().enumerate() {
        let (key, parsed) = (&point.key, &point.parsed);
        let mine: Vec<u64> = shard_seeds(p as u64, opts.seeds, (i, n))
            .filter(|s| {
                let d = done.contains(&(key.clone(), *s));
                reused += usize::from(d);
                !d
            })
            .collect();
        if mine.is_empty() || interrupt.load(Ordering::SeqCst) {
            continue;
        }
        let outcome = match parsed {
            Ok((loaded, _)) => check_point_rounds(loaded, opts, &point.at)
                .and_then(|()| {
                    seed_runs(loaded, guarantee(loaded), &mine, &point.at, interrupt, None)
                })
                .map_err(|e| format!("{e:#}").replace(['\n', '\r'], " ")),
            Err(e) => Err(e.replace(['\n', '\r'], " ")),
        };
        if interrupt.load(Ordering::SeqCst) {
            break;
        }
        let stored: Vec<StoredSeed> = match outcome {
            Ok(results) => mine
                .iter()
                .zip(results)
                .map(|(&seed, r)| StoredSeed {
                    point: key.clone(),
                    seed,
                    error: None,
                    converged: r.converged,
                    settled: r.settled,
                    peak: r.peak.to_bits(),
                    squared: r
                        .squared
                        .iter()
                        .map(|g| g.iter().map(|v| v.to_bits()).collect())
                        .collect(),
                    open_loop: r.open_loop.iter().map(|v| v.to_bits()).collect(),
                    noise: r.noise.map(|n| n.bits()),
                    theorem1: r.theorem1,
                })
                .collect(),
            Err(e) => mine
                .iter()
                .map(|&seed| StoredSeed {
                    point: key.clone(),
                    seed,
                    error: Some(e.clone()),
                    converged: false,
                    settled: None,
                    peak: f64::NAN.to_bits(),
                    squared: vec![],
                    open_loop: vec![],
                    noise: None,
                    theorem1: None,
                })
                .collect(),
        };
        let mut w = writer.lock().map_err(|_| anyhow::anyhow!("writer lock"))?;
        for st in &stored {
            writeln!(w, "{}", serde_json::to_string(st)?)?;
        }
        w.flush()?;
        units += stored.len();
    }
    Ok(SweepDone {
        rows: units,
        reused,
        redone: 0,
        redone_why: String::new(),
        retried: 0,
        dropped: 0,
        failed: vec![],
        interrupted: interrupt.load(Ordering::SeqCst),
        files: vec![info_path, samples_path],
    })
}

/// `sweep merge DIR... --out OUT`: the sweep of shards `1/N .. N/N` of one sweep, row for row
/// what the unsharded sweep writes. Shards of different sweeps (another scenario, grid,
/// seed count, rounds or tool version) are refused, and so is a missing or repeated shard.
pub fn merge(dirs: &[PathBuf], out: &Path, force: bool) -> Result<SweepDone> {
    anyhow::ensure!(!dirs.is_empty(), "give the shard directories to merge");
    // The merged sweep replaces what `out` holds: a shard there would be lost (its raw
    // results, and with them any later merge), `--force` or not.
    if let Ok(o) = out.canonicalize() {
        for d in dirs {
            anyhow::ensure!(
                d.canonicalize().ok().as_deref() != Some(o.as_path()),
                "--out {}: it is one of the shards merged ({}); merging into it would remove that shard's results: give another --out",
                out.display(),
                d.display()
            );
        }
    }
    let mut infos: Vec<ShardInfo> = Vec::new();
    let mut text: Option<String> = None;
    for d in dirs {
        let p = d.join("shard.json");
        let i: ShardInfo = serde_json::from_str(
            &std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?,
        )
        .with_context(|| format!("{}: not a shard of a sweep", p.display()))?;
        let t = std::fs::read_to_string(d.join("scenario.toml"))
            .with_context(|| format!("reading {}", d.join("scenario.toml").display()))?;
        if let Some(first) = infos.first() {
            if first.sweep != i.sweep {
                bail!(
                    "{} is a shard of another sweep (identity {} vs {}: the scenario, grid, seeds, rounds or tool version differ)",
                    d.display(),
                    i.sweep,
                    first.sweep
                );
            }
            if first.of != i.of {
                bail!(
                    "{} is shard {}/{}, but {} is shard {}/{}: shards of one split into N slices merge, of splits into different N they do not (each slice would be counted wrongly)",
                    d.display(),
                    i.shard,
                    i.of,
                    dirs[0].display(),
                    first.shard,
                    first.of
                );
            }
        }
        text.get_or_insert(t);
        infos.push(i);
    }
    let first = infos[0].clone();
    let mut have: Vec<u64> = infos.iter().map(|i| i.shard).collect();
    have.sort_unstable();
    let want: Vec<u64> = (1..=first.of).collect();
    if have != want {
        bail!(
            "the shards given are {have:?} of {}; merging needs each of 1..={} exactly once",
            first.of,
            first.of
        );
    }
    let text = text.unwrap_or_default();
    let base = scenario::parse(&text, &first.source)?;
    let opts = SweepOptions {
        vary: first
            .vary
            .iter()
            .map(|(k, v)| Vary {
                key: k.clone(),
                values: v.clone(),
            })
            .collect(),
        seeds: first.seeds,
        at: first.at.clone(),
        mss_rounds: first.mss_rounds,
        out: out.to_path_buf(),
        force,
        progress: false,
        shard: None,
    };
    anyhow::ensure!(
        sweep_identity(&base, &opts, &rounds_at(&base, &opts)) == first.sweep,
        "the shards were written by another version of the tool ({}); merge with that version",
        first.tool_version
    );
    // Every unit, by point, in seed order.
    let mut by_point: std::collections::BTreeMap<String, Vec<StoredSeed>> = Default::default();
    for d in dirs {
        let p = d.join("samples.jsonl");
        let t = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        for (n, line) in t.lines().enumerate() {
            let s: StoredSeed = serde_json::from_str(line)
                .with_context(|| format!("{}: line {}", p.display(), n + 1))?;
            by_point.entry(s.point.clone()).or_default().push(s);
        }
    }
    for v in by_point.values_mut() {
        v.sort_by_key(|s| s.seed);
        v.dedup_by_key(|s| s.seed);
    }
    let mut seeds_of = |key: &str| -> std::result::Result<Vec<SeedResult>, String> {
        let v = by_point.remove(key).unwrap_or_default();
        if let Some(e) = v.iter().find_map(|s| s.error.clone()) {
            return Err(e);
        }
        if v.len() as u64 != first.seeds {
            return Err(format!(
                "the shards hold {} of the {} seeds of this point (an interrupted shard? run it again)",
                v.len(),
                first.seeds
            ));
        }
        Ok(v.into_iter()
            .map(|s| SeedResult {
                converged: s.converged,
                settled: s.settled,
                peak: f64::from_bits(s.peak),
                squared: s
                    .squared
                    .iter()
                    .map(|g| g.iter().map(|b| f64::from_bits(*b)).collect())
                    .collect(),
                open_loop: s.open_loop.iter().map(|b| f64::from_bits(*b)).collect(),
                noise: s.noise.map(SeedNoise::from_bits),
                theorem1: s.theorem1,
            })
            .collect())
    };
    let points = build_points(&base, &opts)?;
    crate::outdir::claim(out, Some(&base.text), crate::outdir::Kind::Sweep, force)?;
    let head = header(&opts.vary);
    let (mut rows, mut groups, mut mses) = (vec![head.clone()], Vec::new(), Vec::new());
    let mut failed = Vec::new();
    for point in &points {
        let outcome = match &point.parsed {
            Ok((loaded, id)) => seeds_of(&point.key).and_then(|results| {
                check_point_rounds(loaded, &opts, &point.at)
                    .and_then(|()| {
                        let holds = guarantee(loaded);
                        point_row(loaded, holds, &opts, &point.at, &point.key, id, &results)
                    })
                    .map_err(|e| format!("{e:#}"))
            }),
            Err(e) => Err(e.clone()),
        };
        let (cells, o, err) = row_of(point, outcome, head.len());
        if let Some(o) = o {
            groups.extend(o.group_rows);
            mses.extend(o.mse_rows);
        }
        if let Some(e) = err {
            failed.push((point.key.clone(), e));
        }
        rows.push(cells);
    }
    let write = |name: &str, header: Option<&str>, rows: &[Vec<String>]| -> Result<()> {
        let mut t = header.map(|h| format!("{h}\n")).unwrap_or_default();
        for r in rows {
            t.push_str(&(csv_line(r) + "\n"));
        }
        let p = out.join(name);
        std::fs::write(&p, t).with_context(|| format!("writing {}", p.display()))
    };
    write("sweep.csv", None, &rows)?;
    write("mss.csv", Some(GROUPS_HEADER), &groups)?;
    write("mse.csv", Some(MSE_HEADER), &mses)?;
    let files = finish(&opts, &points)?;
    Ok(SweepDone {
        rows: points.len(),
        reused: 0,
        redone: 0,
        redone_why: String::new(),
        retried: 0,
        dropped: 0,
        failed,
        interrupted: false,
        files,
    })
}
