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

pub fn parse_vary(s: &str) -> std::result::Result<Vary, String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}`: expected KEY=V1,V2,..."))?;
    let key = k.trim().to_string();
    if key.is_empty() {
        return Err(format!("`{s}`: empty key"));
    }
    let values: Vec<String> = v
        .split(',')
        .map(|x| x.trim().to_string())
        .filter(|x| !x.is_empty())
        .collect();
    if values.is_empty() {
        return Err(format!("`{s}`: no values"));
    }
    Ok(Vary { key, values })
}

/// A TOML literal (number, bool, array, quoted string), or else a bare string.
fn literal(v: &str) -> toml::Value {
    match toml::from_str::<toml::Table>(&format!("v = {v}")) {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(v.into())),
        Err(_) => toml::Value::String(v.into()),
    }
}

fn set_in(v: &mut toml::Value, parts: &[&str], key: &str, value: toml::Value) -> Result<()> {
    let Some((part, rest)) = parts.split_first() else {
        *v = value;
        return Ok(());
    };
    let (name, index) = match part.split_once('[') {
        Some((n, r)) => {
            let idx: usize = r
                .trim_end_matches(']')
                .parse()
                .with_context(|| format!("`{key}`: `{part}` has a bad index"))?;
            (n, Some(idx))
        }
        None => (*part, None),
    };
    let table = v
        .as_table_mut()
        .with_context(|| format!("`{key}`: `{name}` is not inside a table"))?;
    if rest.is_empty() && index.is_none() {
        table.insert(name.to_string(), value);
        return Ok(());
    }
    let entry = table
        .entry(name.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let target = match index {
        Some(idx) => {
            let arr = entry
                .as_array_mut()
                .with_context(|| format!("`{key}`: `{name}` is not an array"))?;
            let len = arr.len();
            arr.get_mut(idx)
                .with_context(|| format!("`{key}`: `{name}` has {len} entries, no [{idx}]"))?
        }
        None => entry,
    };
    set_in(target, rest, key, value)
}

/// Sets `key` (`a.b`, `adversary[0].strategy`) in a scenario document.
fn set(doc: &mut toml::Table, key: &str, value: toml::Value) -> Result<()> {
    let parts: Vec<&str> = key.split('.').collect();
    let mut root = toml::Value::Table(std::mem::take(doc));
    let r = set_in(&mut root, &parts, key, value);
    if let toml::Value::Table(t) = root {
        *doc = t;
    }
    r
}

/// The scenario text of one grid point.
fn point_text(base: &str, assignments: &[(String, String)]) -> Result<String> {
    let mut doc: toml::Table = base.parse().context("the scenario is not valid TOML")?;
    for (k, v) in assignments {
        set(&mut doc, k, literal(v))?;
    }
    Ok(toml::to_string(&doc)?)
}

/// What one seed of one point measured.
struct SeedResult {
    converged: bool,
    /// Per group of `secest::mss::groups`: the squared modal error per round, averaged over
    /// the group's nodes (0 at the rounding floor).
    squared: Vec<Vec<f64>>,
    /// Per node: the fraction of its consensus-mode updates that ran open loop (NaN for
    /// nodes without consensus modes and compromised ones).
    open_loop: Vec<f64>,
}

fn run_seed(
    loaded: &scenario::Loaded,
    seed: u64,
    at: &[u64],
) -> Result<(SeedResult, Vec<mss::Group>)> {
    let mut sc = loaded.scenario.clone();
    sc.seed = seed;
    let design = Design::new(&sc)?;
    let mut trace = ErrorTrace::new(sc.system.modal().clone(), sc.graph.len());
    let outcome = simulate(&sc, &design, &mut trace)?;
    let converged = trace.verdict(&design.regular, sc.tolerance).converged;
    if let Some(k) = at.iter().find(|&&k| k >= sc.rounds) {
        bail!("--at {k}: this point has rounds 0..{}", sc.rounds);
    }
    let groups = mss::groups(&design);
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
            squared,
            open_loop,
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
    pub progress: bool,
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
    if b < a + 2 {
        return Err(format!(
            "`{s}`: the window needs at least 3 rounds (FIRST..LAST, inclusive)"
        ));
    }
    Ok((a, b))
}

/// The result of a sweep.
pub struct SweepDone {
    pub rows: usize,
    pub skipped: usize,
    pub interrupted: bool,
    pub files: Vec<PathBuf>,
}

fn header(vary: &[Vary], at: &[u64]) -> Vec<String> {
    let mut h = vec!["point".to_string()];
    h.extend(vary.iter().map(|v| v.key.clone()));
    h.extend(["seeds", "converged_fraction", "ms_group"].map(String::from));
    for k in at {
        h.push(format!("mse_at_{k}"));
        h.push(format!("mse_at_{k}_lo"));
        h.push(format!("mse_at_{k}_hi"));
        h.push(format!("mse_at_{k}_top_share"));
    }
    h.extend(
        [
            "ms_growth",
            "ms_growth_lo",
            "ms_growth_hi",
            "ms_rounds",
            "ms_trend",
            "ms_note",
            "open_loop_fraction",
            "empirical_rho2_open_loop",
            "rho",
            "pbar",
            "rho2_pbar",
            "mss_predicted",
            "guarantee_holds",
            "error",
        ]
        .map(String::from),
    );
    h
}

/// The header of `mss.csv`: every group's estimate, one row per (point, group).
const GROUPS_HEADER: &str =
    "point,group,mode,lambda,level,nodes,seeds,rounds,growth,growth_lo,growth_hi,trend,note";

fn csv_cell(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Runs the grid; rows already in `out/sweep.csv` are kept and not run again.
pub fn sweep(
    base: &scenario::Loaded,
    opts: &SweepOptions,
    interrupt: Arc<AtomicBool>,
) -> Result<SweepDone> {
    anyhow::ensure!(opts.seeds >= 1, "--seeds must be at least 1");
    anyhow::ensure!(
        !opts.vary.is_empty(),
        "give at least one --vary KEY=V1,V2,..."
    );
    let rounds = base.scenario.rounds;
    let at: Vec<u64> = if opts.at.is_empty() {
        let mut v = vec![rounds / 4, rounds / 2, rounds - 1];
        v.dedup();
        v
    } else {
        opts.at.clone()
    };
    if let Some(bad) = at.iter().find(|&&k| k >= rounds) {
        bail!("--at {bad}: the scenario has rounds 0..{rounds}");
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let csv = opts.out.join("sweep.csv");
    let head = header(&opts.vary, &at);
    let mut done: BTreeSet<String> = BTreeSet::new();
    if csv.exists() {
        let text =
            std::fs::read_to_string(&csv).with_context(|| format!("reading {}", csv.display()))?;
        let mut lines = text.lines();
        let first = lines.next().unwrap_or_default();
        if first != head.join(",") {
            bail!(
                "{} exists with other columns (another sweep?): use another --out, or remove it",
                csv.display()
            );
        }
        for l in lines {
            // The point key is the first cell, quoted when it holds commas.
            let key = if let Some(rest) = l.strip_prefix('"') {
                rest.split_once("\",").map(|(k, _)| k.replace("\"\"", "\""))
            } else {
                l.split_once(',').map(|(k, _)| k.to_string())
            };
            if let Some(k) = key {
                done.insert(k);
            }
        }
    } else {
        std::fs::write(&csv, head.join(",") + "\n")?;
    }

    // The grid, in order.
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
    let key_of = |p: &[(String, String)]| {
        p.iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(";")
    };
    let todo: Vec<Vec<(String, String)>> = grid
        .iter()
        .filter(|p| !done.contains(&key_of(p)))
        .cloned()
        .collect();
    let skipped = grid.len() - todo.len();
    let writer = Mutex::new(std::fs::OpenOptions::new().append(true).open(&csv)?);
    let groups_csv = opts.out.join("mss.csv");
    if !groups_csv.exists() || done.is_empty() {
        std::fs::write(&groups_csv, format!("{GROUPS_HEADER}\n"))
            .with_context(|| format!("writing {}", groups_csv.display()))?;
    }
    let groups_writer = Mutex::new(std::fs::OpenOptions::new().append(true).open(&groups_csv)?);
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
    let rows = Mutex::new(0usize);
    todo.par_iter().try_for_each(|point| -> Result<()> {
        if interrupt.load(Ordering::SeqCst) {
            return Ok(());
        }
        let key = key_of(point);
        let mut cells: Vec<String> = vec![csv_cell(&key)];
        cells.extend(point.iter().map(|(_, v)| csv_cell(v)));
        let outcome = (|| -> Result<(Vec<String>, Vec<String>)> {
            let text = point_text(&base.text, point)?;
            let loaded = scenario::parse(&text, &format!("{} [{key}]", base.source))?;
            let sc = &loaded.scenario;
            if let Some((_, b)) = opts.mss_rounds {
                anyhow::ensure!(
                    b < sc.rounds,
                    "--mss-rounds ..{b}: this point has rounds 0..{}",
                    sc.rounds
                );
            }
            let results: Vec<Result<(SeedResult, Vec<mss::Group>)>> = (0..opts.seeds)
                .into_par_iter()
                .map(|s| {
                    if interrupt.load(Ordering::SeqCst) {
                        bail!("interrupted");
                    }
                    let r = run_seed(&loaded, sc.seed.wrapping_add(s), &at);
                    if let Some(b) = &bar {
                        b.inc(1);
                    }
                    r
                })
                .collect();
            let results: Vec<(SeedResult, Vec<mss::Group>)> =
                results.into_iter().collect::<Result<_>>()?;
            let groups = results.first().map(|r| r.1.clone()).unwrap_or_default();
            let results: Vec<SeedResult> = results.into_iter().map(|r| r.0).collect();
            let n = results.len() as f64;
            let conv = results.iter().filter(|r| r.converged).count() as f64 / n;
            let window = match opts.mss_rounds {
                Some((from, to)) => mss::Window::Fixed { from, to },
                None => mss::Window::Supported {
                    from: 1,
                    to: sc.rounds - 1,
                },
            };
            // Every group's estimate; the sweep's row reports the non-source group of the
            // mode whose E|e|^2 grows fastest (decided estimates first).
            let lambdas = sc.system.lambdas();
            let estimates: Vec<(usize, mss::MsEstimate)> = (0..groups.len())
                .map(|g| {
                    let samples: Vec<Vec<f64>> =
                        results.iter().map(|r| r.squared[g].clone()).collect();
                    (g, mss::estimate(&samples, window))
                })
                .collect();
            let mut group_rows = Vec::new();
            for (g, e) in &estimates {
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
                let rounds = e.window.map_or(String::new(), |(a, b)| format!("{a}..{b}"));
                group_rows.push(
                    [
                        csv_cell(&key),
                        csv_cell(&gr.label()),
                        gr.mode.to_string(),
                        lambdas[gr.mode].to_string(),
                        level,
                        nodes,
                        e.seeds.to_string(),
                        rounds,
                        format!("{}", e.growth),
                        format!("{}", e.growth_ci.0),
                        format!("{}", e.growth_ci.1),
                        e.trend.as_str().to_string(),
                        csv_cell(&e.note),
                    ]
                    .join(","),
                );
            }
            let rank = |e: &mss::MsEstimate| {
                let decided = e.trend != mss::Trend::Undecided;
                let g = if e.growth.is_nan() {
                    f64::NEG_INFINITY
                } else {
                    e.growth
                };
                (decided, g)
            };
            let reported = estimates
                .iter()
                .filter(|(g, _)| groups[*g].level.is_none())
                .max_by(|a, b| {
                    let (ra, rb) = (rank(&a.1), rank(&b.1));
                    ra.0.cmp(&rb.0).then(ra.1.total_cmp(&rb.1))
                });
            let mut c = vec![opts.seeds.to_string(), format!("{conv}")];
            match reported {
                Some((g, _)) => c.push(csv_cell(&groups[*g].label())),
                None => c.push(String::new()),
            }
            let mse = reported.map(|(g, _)| {
                let samples: Vec<Vec<f64>> =
                    results.iter().map(|r| r.squared[*g].clone()).collect();
                mss::mean_with_ci(&samples, &at)
            });
            for (i, &k) in at.iter().enumerate() {
                match (&mse, reported) {
                    (Some(m), Some((_, e))) => {
                        let (v, lo, hi) = m[i];
                        // The share of the mean carried by the largest seed: near 1, the
                        // mean rests on one seed (the heavy tail) and says little.
                        let share = e.max_share.get(k as usize).copied().unwrap_or(f64::NAN);
                        c.extend([
                            format!("{v:e}"),
                            format!("{lo:e}"),
                            format!("{hi:e}"),
                            format!("{share}"),
                        ]);
                    }
                    _ => c.extend(["", "", "", ""].map(String::from)),
                }
            }
            match reported {
                Some((_, e)) => c.extend([
                    format!("{}", e.growth),
                    format!("{}", e.growth_ci.0),
                    format!("{}", e.growth_ci.1),
                    e.window.map_or(String::new(), |(a, b)| format!("{a}..{b}")),
                    e.trend.as_str().to_string(),
                    csv_cell(&e.note),
                ]),
                None => c.extend([
                    String::new(),
                    String::new(),
                    String::new(),
                    String::new(),
                    String::new(),
                    "no regular node estimates a mode by consensus".to_string(),
                ]),
            }
            let rho = sc.system.spectral_radius();
            // The node that runs open loop most often, on average over the seeds: the
            // empirical counterpart of pbar (which bounds that probability from above).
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
                    c.push(v.holds().to_string());
                }
                _ => c.extend(["", "", ""].map(String::from)),
            }
            let holds = crate::check::analyse(&loaded)
                .map(|r| r.guarantee.holds)
                .unwrap_or(false);
            c.push(holds.to_string());
            c.push(String::new());
            Ok((c, group_rows))
        })();
        let group_rows = match outcome {
            Ok((c, g)) => {
                cells.extend(c);
                g
            }
            Err(e) if interrupt.load(Ordering::SeqCst) => {
                let _ = e;
                return Ok(());
            }
            Err(e) => {
                // A point that cannot run is a row that says why, not a lost sweep.
                let width = head.len() - cells.len() - 1;
                cells.extend(std::iter::repeat_n(String::new(), width));
                cells.push(csv_cell(&format!("{e:#}").replace(['\n', '\r'], " ")));
                Vec::new()
            }
        };
        {
            let mut w = groups_writer
                .lock()
                .map_err(|_| anyhow::anyhow!("writer lock"))?;
            for r in &group_rows {
                writeln!(w, "{r}")?;
            }
            w.flush()?;
        }
        let mut w = writer.lock().map_err(|_| anyhow::anyhow!("writer lock"))?;
        writeln!(w, "{}", cells.join(","))?;
        w.flush()?;
        *rows.lock().map_err(|_| anyhow::anyhow!("rows lock"))? += 1;
        Ok(())
    })?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let interrupted = interrupt.load(Ordering::SeqCst);
    let rows = *rows.lock().map_err(|_| anyhow::anyhow!("rows lock"))?;
    drop(writer);
    // Rows were appended as points finished; put them in grid order.
    let order: Vec<String> = grid.iter().map(|p| key_of(p)).collect();
    let (h, mut all) = read_csv(&csv)?;
    all.sort_by_key(|r| {
        order
            .iter()
            .position(|k| Some(k) == r.first())
            .unwrap_or(usize::MAX)
    });
    let mut text = h.iter().map(|c| csv_cell(c)).collect::<Vec<_>>().join(",") + "\n";
    for r in &all {
        text.push_str(&(r.iter().map(|c| csv_cell(c)).collect::<Vec<_>>().join(",") + "\n"));
    }
    let tmp = opts.out.join("sweep.csv.tmp");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, &csv)?;
    let mut files = vec![csv.clone()];
    files.push(groups_csv);
    for (fig, stem) in sweep_figures(&csv, &opts.vary, &at)? {
        files.extend(crate::plot::write(&fig, &opts.out, stem)?);
    }
    files.push(crate::report::write_index(&opts.out)?);
    Ok(SweepDone {
        rows,
        skipped,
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
fn sweep_figures(csv: &Path, vary: &[Vary], at: &[u64]) -> Result<Vec<(Figure, &'static str)>> {
    let (head, rows) = read_csv(csv)?;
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
    let x_label = if numeric {
        xkey.clone()
    } else {
        let names: Vec<String> = rows
            .iter()
            .filter_map(|r| r.get(xi?).cloned())
            .collect::<Vec<_>>();
        format!("grid point: {}", names.join(", "))
    };
    let mut main = Vec::new();
    let mut vs = Vec::new();
    let mut mse = Vec::new();
    for (g, group) in groups.iter().enumerate() {
        let sfx = suffix(group);
        main.push(Series {
            label: format!("measured growth factor of E|e|^2 per round{sfx}"),
            points: pts(group, &x_of, "ms_growth", Some(true)),
            color: palette(3 * g),
            dashed: false,
            markers: true,
        });
        main.push(Series {
            label: format!("95 % interval{sfx}"),
            points: pts(group, &x_of, "ms_growth_lo", Some(true)),
            color: palette(3 * g),
            dashed: true,
            markers: false,
        });
        main.push(Series {
            label: String::new(),
            points: pts(group, &x_of, "ms_growth_hi", Some(true)),
            color: palette(3 * g),
            dashed: true,
            markers: false,
        });
        main.push(Series {
            label: format!("no verdict: too few seeds or interval contains 1 (see ms_note){sfx}"),
            points: pts(group, &x_of, "ms_growth", Some(false)),
            color: RGB_GREY,
            dashed: false,
            markers: true,
        });
        main.push(Series {
            label: format!("theory: rho^2 pbar{sfx}"),
            points: pts(group, &x_of, "rho2_pbar", None),
            color: palette(3 * g + 1),
            dashed: true,
            markers: false,
        });
        main.push(Series {
            label: format!("rho^2 x measured open-loop fraction{sfx}"),
            points: pts(group, &x_of, "empirical_rho2_open_loop", None),
            color: palette(3 * g + 2),
            dashed: false,
            markers: true,
        });
        let by_theory = |_: usize, r: &Vec<String>| cell(r, "rho2_pbar");
        vs.push(Series {
            label: format!("measured growth factor{sfx}"),
            points: pts(group, &by_theory, "ms_growth", Some(true)),
            color: palette(3 * g),
            dashed: false,
            markers: true,
        });
        vs.push(Series {
            label: format!("no verdict{sfx}"),
            points: pts(group, &by_theory, "ms_growth", Some(false)),
            color: RGB_GREY,
            dashed: false,
            markers: true,
        });
        for (a, k) in at.iter().enumerate() {
            mse.push(Series {
                label: format!("E|e|^2 at round {k}{sfx}"),
                points: pts(group, &x_of, &format!("mse_at_{k}"), None)
                    .into_iter()
                    .filter(|p| p.1 > 0.0)
                    .collect(),
                color: palette(3 * g + a),
                dashed: false,
                markers: true,
            });
        }
    }
    let mut figures = Vec::new();
    main.retain(|s| !s.points.is_empty());
    let group_label = col("ms_group")
        .and_then(|i| rows.iter().find_map(|r| r.get(i).filter(|c| !c.is_empty())))
        .cloned()
        .unwrap_or_else(|| "non-source regular nodes".into());
    figures.push((
        Figure {
            title: format!("mean-square error growth over {xkey}"),
            x_label: x_label.clone(),
            y_label: "per-round growth factor of the absolute E|zhat_ij - z_j|^2".into(),
            log_y: false,
            series: main,
            notes: vec![format!(
                "measured on: {group_label} (the fastest-growing mode)"
            )],
            hline: Some((1.0, "growth factor 1 (rho^2 pbar = 1)".into())),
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
        });
        figures.push((
            Figure {
                title: "measured growth of E|e|^2 against the Theorem 2 criterion".into(),
                x_label: "rho^2 pbar (theory)".into(),
                y_label: "measured per-round growth factor of E|e|^2".into(),
                log_y: false,
                series: vs,
                notes: vec![format!("measured on: {group_label}")],
                hline: Some((1.0, "growth factor 1".into())),
            },
            "sweep-growth",
        ));
    }
    mse.retain(|s| !s.points.is_empty());
    if !mse.is_empty() {
        figures.push((
            Figure {
                title: format!("mean-square modal error over {xkey}"),
                x_label,
                y_label: "absolute mean-square modal error E|zhat_ij - z_j|^2".into(),
                log_y: true,
                series: mse,
                notes: vec![format!("measured on: {group_label}")],
                hline: None,
            },
            "sweep-mse",
        ));
    }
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
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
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
        series.push(Series {
            label: format!("network (rho = {rho_net:.3}): rho^2 pbar"),
            points: th,
            color: RGB_BLACK,
            dashed: true,
            markers: false,
        });
        series.push(Series {
            label: "network: rho^2 x measured open-loop fraction".into(),
            points: emp,
            color: RGB_BLACK,
            dashed: false,
            markers: true,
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
    };
    let mut files = crate::plot::write(&fig, out, "pbar")?;
    let table = out.join("pbar-table.csv");
    let mut t = String::from("m,max_tolerable_p\n");
    for &m in ms {
        match max_tolerable_p(rho, f, m) {
            Some(p) => t.push_str(&format!("{m},{p:.4}\n")),
            None => t.push_str(&format!("{m},none\n")),
        }
    }
    std::fs::write(&table, t)?;
    files.push(table);
    files.push(crate::report::write_index(out)?);
    Ok(files)
}

const RGB_BLACK: plotters::style::RGBColor = plotters::style::RGBColor(0, 0, 0);
const RGB_GREY: plotters::style::RGBColor = plotters::style::RGBColor(150, 150, 150);

#[cfg(test)]
mod tests {
    use super::*;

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
    }
}
