//! Memory flat in the number of rounds: every round's rows go to disk as the round is
//! recorded (`trajectory.csv`, `modes.csv`, and with `--estimates` `state.csv` and
//! `estimates.csv`), through a [`RoundHook`] of the run's trace, which itself keeps only a
//! sample of rounds ([`Retain::Every`]: about [`PLOT_POINTS`] for the plot, and the latest
//! one for the verdict) and accumulates Theorem 1's constants over every round.

use anyhow::{Context, Result};
use secest::sim::{Design, RoundView, Scenario};
use secest::trace::{ErrorTrace, Retain, RoundHook};
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// About how many rounds a run's trace keeps for the plot, whatever its length.
pub const PLOT_POINTS: u64 = 1000;

/// The stride of the rounds a run of `rounds` rounds keeps.
pub fn stride(rounds: u64) -> u64 {
    (rounds / PLOT_POINTS).max(1)
}

/// A run's trace: bounded memory, Theorem 1 over every round, rows streamed by `rows`.
pub fn trace(sc: &Scenario, design: &Design, rows: &Rows, keep_estimates: bool) -> ErrorTrace {
    let mut t = ErrorTrace::new(sc.system.modal().clone(), sc.graph.len())
        .retain(Retain::Every(stride(sc.rounds)))
        .with_theorem1(design)
        .with_hook(Box::new(rows.clone()));
    if keep_estimates {
        t = t.keep_estimates();
    }
    if sc.system.noise().is_some() {
        t = t.with_steady_mse(sc, design, sc.rounds / 2);
    }
    t
}

struct Files {
    trajectory: BufWriter<File>,
    modes: BufWriter<File>,
    estimates: Option<(BufWriter<File>, BufWriter<File>)>,
    paths: Vec<PathBuf>,
    lambdas: Vec<f64>,
    design_regular: Vec<bool>,
    tol: f64,
    v_inv: secest::nalgebra::DMatrix<f64>,
    /// The first write error: rows stop there, and [`Rows::finish`] reports it.
    error: Option<anyhow::Error>,
    line: String,
}

/// The writer of a run's rows; clones share it (one is the trace's hook).
#[derive(Clone)]
pub struct Rows {
    files: Arc<Mutex<Files>>,
}

fn create(path: &Path) -> Result<BufWriter<File>> {
    let f = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    Ok(BufWriter::with_capacity(1 << 16, f))
}

impl Rows {
    /// Creates the files in `dir` and writes their headers.
    pub fn create(
        dir: &Path,
        sc: &Scenario,
        design: &Design,
        keep_estimates: bool,
    ) -> Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let n = sc.system.dim();
        let tp = dir.join("trajectory.csv");
        let mp = dir.join("modes.csv");
        let mut trajectory = create(&tp)?;
        writeln!(
            trajectory,
            "round,node,role,abs_error,rel_error,max_mode_rel_error"
        )?;
        let mut modes = create(&mp)?;
        writeln!(
            modes,
            "round,node,role,mode,lambda,error,abs_error,rel_error"
        )?;
        let mut paths = vec![tp, mp];
        let estimates = if keep_estimates {
            let cols = |p: &str| {
                (0..n)
                    .map(|c| format!("{p}{c}"))
                    .collect::<Vec<_>>()
                    .join(",")
            };
            let sp = dir.join("state.csv");
            let ep = dir.join("estimates.csv");
            let mut s = create(&sp)?;
            writeln!(s, "round,{},{}", cols("x"), cols("z"))?;
            let mut e = create(&ep)?;
            writeln!(e, "round,node,role,{},{}", cols("xhat"), cols("zhat"))?;
            paths.extend([sp, ep]);
            Some((s, e))
        } else {
            None
        };
        Ok(Self {
            files: Arc::new(Mutex::new(Files {
                trajectory,
                modes,
                estimates,
                paths,
                lambdas: sc.system.lambdas().to_vec(),
                design_regular: design.regular.clone(),
                tol: sc.tolerance,
                v_inv: sc.system.modal().v_inv.clone(),
                error: None,
                line: String::new(),
            })),
        })
    }

    /// Flushes the files; their paths, or the first write error.
    pub fn finish(&self) -> Result<Vec<PathBuf>> {
        let mut f = self
            .files
            .lock()
            .map_err(|_| anyhow::anyhow!("the row writer panicked"))?;
        if let Some(e) = f.error.take() {
            return Err(e);
        }
        f.trajectory.flush().context("writing trajectory.csv")?;
        f.modes.flush().context("writing modes.csv")?;
        if let Some((s, e)) = &mut f.estimates {
            s.flush().context("writing state.csv")?;
            e.flush().context("writing estimates.csv")?;
        }
        Ok(f.paths.clone())
    }
}

impl Files {
    /// The role of node `i` in a round: a regular node the round does not count is one that
    /// has died (the process runtime's crashed nodes).
    fn role(&self, i: usize, view: &RoundView<'_>) -> &'static str {
        let counted = view.regular.get(i).copied().unwrap_or(false);
        crate::summary::role(self.design_regular[i] && !counted, self.design_regular[i])
    }

    fn write(&mut self, trace: &ErrorTrace, view: &RoundView<'_>) -> std::io::Result<()> {
        let k = view.round;
        let tol = self.tol;
        let (abs, rel) = trace.round_errors(k);
        let mut line = std::mem::take(&mut self.line);
        for i in 0..trace.nodes {
            let role = self.role(i, view);
            let worst = trace.worst_mode(k, i, tol).1;
            line.clear();
            let _ = writeln!(line, "{k},{i},{role},{:e},{:e},{worst:e}", abs[i], rel[i]);
            self.trajectory.write_all(line.as_bytes())?;
        }
        for i in 0..trace.nodes {
            let role = self.role(i, view);
            line.clear();
            for (j, l) in self.lambdas.iter().enumerate() {
                let e = trace.signed_modal_error(k, i, j);
                let r = trace.mode_rel_error(k, i, j, tol);
                let _ = writeln!(line, "{k},{i},{role},{j},{l},{e:e},{:e},{r:e}", e.abs());
            }
            self.modes.write_all(line.as_bytes())?;
        }
        if self.estimates.is_some() {
            let n = view.x.len();
            line.clear();
            let _ = write!(line, "{k}");
            for v in view.x {
                let _ = write!(line, ",{v:e}");
            }
            for v in view.z {
                let _ = write!(line, ",{v:e}");
            }
            line.push('\n');
            let mut rows = String::new();
            for i in 0..trace.nodes {
                let z = &view.estimates[i * n..(i + 1) * n];
                let _ = write!(rows, "{k},{i},{}", self.role(i, view));
                for r in 0..n {
                    let xhat: f64 = (0..n).map(|c| self.v_inv[(r, c)] * z[c]).sum();
                    let _ = write!(rows, ",{xhat:e}");
                }
                for v in z {
                    let _ = write!(rows, ",{v:e}");
                }
                rows.push('\n');
            }
            if let Some((s, e)) = &mut self.estimates {
                s.write_all(line.as_bytes())?;
                e.write_all(rows.as_bytes())?;
            }
        }
        self.line = line;
        Ok(())
    }
}

impl RoundHook for Rows {
    fn recorded(&mut self, trace: &ErrorTrace, view: &RoundView<'_>) {
        let Ok(mut f) = self.files.lock() else {
            return;
        };
        if f.error.is_some() {
            return;
        }
        if let Err(e) = f.write(trace, view) {
            f.error = Some(anyhow::Error::new(e).context(format!(
                "writing the rows of round {} (the disk may be full)",
                view.round
            )));
        }
    }
}
