//! Experiment workflow: Monte Carlo sweeps over a grid of scenario values, and the paper's
//! `rho^2 pbar` figure.

use crate::plot::{palette, Figure, Series};
use anyhow::{bail, Context, Result};
use rayon::prelude::*;
use secest::channel::ChannelModel;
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
    /// Mean over regular nodes of the squared relative error, at each checkpoint.
    ms: Vec<f64>,
    /// Per node: the fraction of its consensus-mode updates that ran open loop (NaN for
    /// nodes without consensus modes and compromised ones).
    open_loop: Vec<f64>,
}

fn run_seed(loaded: &scenario::Loaded, seed: u64, at: &[u64]) -> Result<SeedResult> {
    let mut sc = loaded.scenario.clone();
    sc.seed = seed;
    let design = Design::new(&sc)?;
    let mut trace = ErrorTrace::new(sc.system.modal().clone(), sc.graph.len());
    let outcome = simulate(&sc, &design, &mut trace)?;
    let regular: Vec<usize> = (0..sc.graph.len()).filter(|&i| design.regular[i]).collect();
    let (_, rel) = trace.final_errors();
    let converged = regular.iter().all(|&i| rel[i] < sc.tolerance);
    if let Some(k) = at.iter().find(|&&k| k >= sc.rounds) {
        bail!("--at {k}: this point has rounds 0..{}", sc.rounds);
    }
    let ms = at
        .iter()
        .map(|&k| {
            let (_, r) = trace.round_errors(k);
            regular.iter().map(|&i| r[i] * r[i]).sum::<f64>() / regular.len().max(1) as f64
        })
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
    Ok(SeedResult {
        converged,
        ms,
        open_loop,
    })
}

fn mean_ci(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, f64::NAN);
    }
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, 1.96 * (var / n).sqrt())
}

/// Options of a sweep.
pub struct SweepOptions {
    pub vary: Vec<Vary>,
    pub seeds: u64,
    pub at: Vec<u64>,
    pub out: PathBuf,
    pub progress: bool,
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
    h.extend(["seeds", "converged_fraction"].map(String::from));
    for k in at {
        h.push(format!("mse_at_{k}"));
        h.push(format!("mse_at_{k}_ci95"));
    }
    h.extend(
        [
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
        let outcome = (|| -> Result<Vec<String>> {
            let text = point_text(&base.text, point)?;
            let loaded = scenario::parse(&text, &format!("{} [{key}]", base.source))?;
            let sc = &loaded.scenario;
            let results: Vec<Result<SeedResult>> = (0..opts.seeds)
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
            let results: Vec<SeedResult> = results.into_iter().collect::<Result<_>>()?;
            let n = results.len() as f64;
            let conv = results.iter().filter(|r| r.converged).count() as f64 / n;
            let mut c = vec![opts.seeds.to_string(), format!("{conv}")];
            for i in 0..at.len() {
                let (m, ci) = mean_ci(&results.iter().map(|r| r.ms[i]).collect::<Vec<_>>());
                c.push(format!("{m:e}"));
                c.push(format!("{ci:e}"));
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
            Ok(c)
        })();
        match outcome {
            Ok(c) => cells.extend(c),
            Err(e) if interrupt.load(Ordering::SeqCst) => {
                let _ = e;
                return Ok(());
            }
            Err(e) => {
                // A point that cannot run is a row that says why, not a lost sweep.
                let width = head.len() - cells.len() - 1;
                cells.extend(std::iter::repeat_n(String::new(), width));
                cells.push(csv_cell(&format!("{e:#}").replace(['\n', '\r'], " ")));
            }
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
    files.extend(crate::plot::write(
        &sweep_figure(&csv, &opts.vary)?,
        &opts.out,
        "sweep",
    )?);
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
    let parse = |line: &str| -> Vec<String> {
        let mut out = Vec::new();
        let mut cur = String::new();
        let mut quoted = false;
        let mut chars = line.chars().peekable();
        while let Some(ch) = chars.next() {
            match (ch, quoted) {
                ('"', true) if chars.peek() == Some(&'"') => {
                    cur.push('"');
                    chars.next();
                }
                ('"', _) => quoted = !quoted,
                (',', false) => out.push(std::mem::take(&mut cur)),
                (c, _) => cur.push(c),
            }
        }
        out.push(cur);
        out
    };
    let mut lines = text.lines();
    let head = lines.next().map(parse).unwrap_or_default();
    Ok((head, lines.map(parse).collect()))
}

fn sweep_figure(csv: &Path, vary: &[Vary]) -> Result<Figure> {
    let (head, rows) = read_csv(csv)?;
    let col = |name: &str| head.iter().position(|h| h == name);
    let xkey = vary.first().map(|v| v.key.clone()).unwrap_or_default();
    let xi = col(&xkey);
    let numeric = xi.is_some_and(|i| {
        rows.iter()
            .all(|r| r.get(i).is_some_and(|c| c.parse::<f64>().is_ok()))
    });
    let mut series = Vec::new();
    // One group of lines per combination of the other varied keys.
    let others: Vec<usize> = vary.iter().skip(1).filter_map(|v| col(&v.key)).collect();
    let mut groups: Vec<String> = rows
        .iter()
        .map(|r| {
            others
                .iter()
                .map(|&i| format!("{}={}", head[i], r.get(i).map_or("", String::as_str)))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    groups.sort();
    groups.dedup();
    for (g, group) in groups.iter().enumerate() {
        let pts = |name: &str| -> Vec<(f64, f64)> {
            let Some(ci) = col(name) else { return vec![] };
            let mut v: Vec<(f64, f64)> = rows
                .iter()
                .enumerate()
                .filter(|(_, r)| {
                    others
                        .iter()
                        .map(|&i| format!("{}={}", head[i], r.get(i).map_or("", String::as_str)))
                        .collect::<Vec<_>>()
                        .join(" ")
                        == *group
                })
                .filter_map(|(n, r)| {
                    let x = if numeric {
                        r.get(xi?)?.parse().ok()?
                    } else {
                        n as f64
                    };
                    Some((x, r.get(ci)?.parse().ok()?))
                })
                .collect();
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            v
        };
        let suffix = if group.is_empty() {
            String::new()
        } else {
            format!(" ({group})")
        };
        series.push(Series {
            label: format!("theory: rho^2 pbar{suffix}"),
            points: pts("rho2_pbar"),
            color: palette(2 * g),
            dashed: true,
            markers: false,
        });
        series.push(Series {
            label: format!("empirical: rho^2 x open-loop fraction{suffix}"),
            points: pts("empirical_rho2_open_loop"),
            color: palette(2 * g),
            dashed: false,
            markers: true,
        });
        series.push(Series {
            label: format!("fraction of seeds converged{suffix}"),
            points: pts("converged_fraction"),
            color: palette(2 * g + 1),
            dashed: false,
            markers: true,
        });
    }
    series.retain(|s| !s.points.is_empty());
    Ok(Figure {
        title: format!("sweep over {xkey}"),
        x_label: if numeric { xkey } else { "grid point".into() },
        y_label: "rho^2 pbar, empirical counterpart, converged fraction".into(),
        log_y: false,
        series,
        notes: vec![],
        hline: Some((1.0, "rho^2 pbar = 1".into())),
    })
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
