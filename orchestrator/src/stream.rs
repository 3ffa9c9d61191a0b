//! Memory flat in the number of rounds: every round's rows go to disk as the round is
//! recorded (`trajectory.csv`, `modes.csv`, and with `--estimates` `state.csv` and
//! `estimates.csv`), through a [`RoundHook`] of the run's trace, which itself keeps only a
//! sample of rounds ([`Retain::Every`]: about [`PLOT_POINTS`] for the plot, fewer for a large
//! network ([`KEPT_BYTES`]), and the latest one for the verdict) and accumulates Theorem 1's
//! constants over every round.

use anyhow::{Context, Result};
use secest::sim::{Design, RoundView, Scenario};
use secest::trace::{ErrorTrace, Retain, RoundHook};
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// About how many rounds a run's trace keeps for the plot, whatever its length.
pub const PLOT_POINTS: u64 = 1000;
/// ... and at most about this many bytes of them, for large networks: 1,000 rounds of a
/// 10,000-node network of three modes would be 400 MB (64 MiB keeps every round of a
/// 1,000-round run up to about 1,600 nodes of three modes) ...
pub const KEPT_BYTES: u64 = 64 << 20;
/// ... but never fewer than this many rounds, whatever the network.
pub const MIN_PLOT_POINTS: u64 = 100;

/// The stride of the rounds a run of `rounds` rounds keeps when a kept round takes
/// `per_round` bytes ([`ErrorTrace::bytes_per_round`]): about [`PLOT_POINTS`] rounds, fewer
/// when they would take more than [`KEPT_BYTES`], but at least [`MIN_PLOT_POINTS`].
pub fn stride(rounds: u64, per_round: u64) -> u64 {
    let by_points = rounds / PLOT_POINTS;
    let by_bytes = rounds.saturating_mul(per_round).div_ceil(KEPT_BYTES);
    let at_most = (rounds / MIN_PLOT_POINTS).max(1);
    by_points.max(by_bytes.min(at_most)).max(1)
}

/// The stride of the rounds [`trace`] keeps for `sc` (what the memory preflight counts too).
pub fn kept_stride(sc: &Scenario, keep_estimates: bool) -> u64 {
    let per_round = ErrorTrace::bytes_per_round(sc.graph.len(), sc.system.dim(), keep_estimates);
    stride(sc.rounds, per_round)
}

/// A run's trace: bounded memory, Theorem 1 over every round, rows streamed by `rows`.
pub fn trace(sc: &Scenario, design: &Design, rows: &Rows, keep_estimates: bool) -> ErrorTrace {
    let mut t = ErrorTrace::new(sc, design)
        .retain(Retain::Every(kept_stride(sc, keep_estimates)))
        .with_theorem1(design)
        .with_settling(sc.tolerance)
        .with_hook(Box::new(rows.clone()));
    if keep_estimates {
        t = t.keep_estimates();
    }
    if sc.system.noise().is_some() {
        t = t.with_steady_mse(sc, design, sc.rounds / 2);
    }
    t
}

/// What a run's rows hold: `--estimates`, `--rows-every`.
#[derive(Clone, Copy, Debug, Default)]
pub struct RowOptions {
    /// Also `state.csv` and `estimates.csv`.
    pub keep_estimates: bool,
    /// The rows of rounds `0, K, 2K, ...` and of the last round only (0 counts as 1).
    pub every: u64,
}

impl RowOptions {
    /// Whether round `k` of a run of `rounds` rounds has rows.
    pub fn writes(self, k: u64, rounds: u64) -> bool {
        k.is_multiple_of(self.every.max(1)) || k.saturating_add(1) == rounds
    }

    /// How many of a run's `rounds` rounds have rows.
    pub fn rounds_written(self, rounds: u64) -> u64 {
        if rounds == 0 {
            return 0;
        }
        let e = self.every.max(1);
        // `0, e, ..., e floor((rounds - 1) / e)`, and the last round when it is not one.
        let multiples = (rounds - 1) / e + 1;
        multiples + u64::from(!(rounds - 1).is_multiple_of(e))
    }
}

struct Files {
    trajectory: BufWriter<File>,
    modes: BufWriter<File>,
    estimates: Option<(BufWriter<File>, BufWriter<File>)>,
    paths: Vec<PathBuf>,
    /// Each mode's `lambda` as `{}` writes it (the same in every row).
    lambda_text: Vec<String>,
    design_regular: Vec<bool>,
    tol: f64,
    v_inv: secest::nalgebra::DMatrix<f64>,
    /// The first write error: rows stop there, and [`Rows::finish`] reports it.
    error: Option<anyhow::Error>,
    options: RowOptions,
    rounds: u64,
    /// A round's worst relative modal error per node (reused).
    worsts: Vec<f64>,
    line: Vec<u8>,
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
    pub fn create(dir: &Path, sc: &Scenario, design: &Design, options: RowOptions) -> Result<Self> {
        let keep_estimates = options.keep_estimates;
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
                lambda_text: sc.system.lambdas().iter().map(|l| l.to_string()).collect(),
                design_regular: design.regular.clone(),
                tol: sc.tolerance,
                v_inv: sc.system.modal().v_inv.clone(),
                error: None,
                options,
                rounds: sc.rounds,
                worsts: Vec::new(),
                line: Vec::new(),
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
        if !self.options.writes(k, self.rounds) {
            return Ok(());
        }
        let tol = self.tol;
        let (abs, rel) = trace.round_errors(k);
        let mut worsts = std::mem::take(&mut self.worsts);
        trace.worst_mode_errors(k, tol, &mut worsts);
        let mut line = std::mem::take(&mut self.line);
        line.clear();
        for i in 0..trace.nodes {
            let role = self.role(i, view);
            let worst = worsts.get(i).copied().unwrap_or(f64::NAN);
            // `{k},{i},{role},{:e},{:e},{worst:e}\n`
            push_u64(&mut line, k);
            line.push(b',');
            push_u64(&mut line, i as u64);
            line.push(b',');
            line.extend_from_slice(role.as_bytes());
            for v in [abs[i], rel[i], worst] {
                line.push(b',');
                push_exp(&mut line, v);
            }
            line.push(b'\n');
        }
        self.trajectory.write_all(&line)?;
        line.clear();
        for i in 0..trace.nodes {
            let role = self.role(i, view);
            for (j, l) in self.lambda_text.iter().enumerate() {
                let e = trace.signed_modal_error(k, i, j);
                let r = trace.mode_rel_error(k, i, j, tol);
                // `{k},{i},{role},{j},{l},{e:e},{:e},{r:e}\n` with `e.abs()`
                push_u64(&mut line, k);
                line.push(b',');
                push_u64(&mut line, i as u64);
                line.push(b',');
                line.extend_from_slice(role.as_bytes());
                line.push(b',');
                push_u64(&mut line, j as u64);
                line.push(b',');
                line.extend_from_slice(l.as_bytes());
                for v in [e, e.abs(), r] {
                    line.push(b',');
                    push_exp(&mut line, v);
                }
                line.push(b'\n');
            }
        }
        self.modes.write_all(&line)?;
        if self.estimates.is_some() {
            let n = view.x.len();
            line.clear();
            push_u64(&mut line, k);
            for &v in view.x.iter().chain(view.z) {
                line.push(b',');
                push_exp(&mut line, v);
            }
            line.push(b'\n');
            let mut rows = Vec::new();
            for i in 0..trace.nodes {
                let z = &view.estimates[i * n..(i + 1) * n];
                let _ = write!(rows, "{k},{i},{}", self.role(i, view));
                for r in 0..n {
                    let xhat: f64 = (0..n).map(|c| self.v_inv[(r, c)] * z[c]).sum();
                    rows.push(b',');
                    push_exp(&mut rows, xhat);
                }
                for &v in z {
                    rows.push(b',');
                    push_exp(&mut rows, v);
                }
                rows.push(b'\n');
            }
            if let Some((s, e)) = &mut self.estimates {
                s.write_all(&line)?;
                e.write_all(&rows)?;
            }
        }
        self.line = line;
        self.worsts = worsts;
        Ok(())
    }
}

/// Appends `v` in decimal, as `{v}` does.
fn push_u64(out: &mut Vec<u8>, mut v: u64) {
    let mut buf = [0u8; 20];
    let mut at = buf.len();
    loop {
        at -= 1;
        buf[at] = b'0' + (v % 10) as u8;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    out.extend_from_slice(&buf[at..]);
}

/// Appends `v` exactly as `{v:e}` (`LowerExp`, shortest round-trip digits) does: `1.5e-7`,
/// `-2e3`, `0e0`, several times faster. The rows of a round hold 15 such numbers per node,
/// whose formatting was about a tenth of a process run's CPU. The digits come from Ryu: the
/// shortest digits that round-trip, the closest of them to the value, as `core`'s Grisu and
/// Dragon give; the two differ only when the value lies exactly halfway between two such
/// candidates (Ryu takes the even one, `core` the larger), which is checked exactly, and
/// then (as for zeros and non-finite values) `core` writes it. The tests compare the two on
/// millions of values and on such ties.
fn push_exp(out: &mut Vec<u8>, v: f64) {
    let mut buf = ryu::Buffer::new();
    let mut digits = [0u8; 17];
    match ryu_digits(&mut buf, v, &mut digits) {
        Some((neg, len, exp)) => {
            if neg {
                out.push(b'-');
            }
            out.push(digits[0]);
            if len > 1 {
                out.push(b'.');
                out.extend_from_slice(&digits[1..len]);
            }
            out.push(b'e');
            if exp < 0 {
                out.push(b'-');
            }
            push_u64(out, u64::from(exp.unsigned_abs()));
        }
        // Zeros are common (a mode's error once it has converged exactly): written here, as
        // `core` writes them, rather than through the formatting machinery.
        None if v == 0.0 => {
            out.extend_from_slice(if v.is_sign_negative() {
                b"-0e0"
            } else {
                b"0e0"
            });
        }
        None => {
            let _ = write!(out, "{v:e}");
        }
    }
}

/// Ryu's shortest digits of `v` (finite, not zero) into `digits`, without leading or
/// trailing zeros, as `(negative, how many, exponent of the first digit)`; `None` for zeros,
/// non-finite values and exact ties (see [`push_exp`]).
fn ryu_digits(buf: &mut ryu::Buffer, v: f64, digits: &mut [u8; 17]) -> Option<(bool, usize, i32)> {
    if !v.is_finite() || v == 0.0 {
        return None;
    }
    // Ryu writes `[-]ddd.ddd`, `[-]0.000ddd` or `[-]d.ddde[-]x`: one pass over its bytes.
    let text = buf.format_finite(v).as_bytes();
    let neg = text.first() == Some(&b'-');
    let mut len = 0;
    let mut kept = 0;
    // Digits before the point, zeros before the first non-zero digit.
    let (mut int_len, mut lead, mut in_int) = (0i32, 0i32, true);
    let mut exp = 0i32;
    let mut at = usize::from(neg);
    while let Some(&b) = text.get(at) {
        at += 1;
        match b {
            b'0'..=b'9' => {
                if in_int {
                    int_len += 1;
                }
                if len == 0 && b == b'0' {
                    lead += 1;
                    continue;
                }
                if len == digits.len() {
                    if b != b'0' {
                        return None;
                    }
                    continue;
                }
                digits[len] = b;
                len += 1;
                if b != b'0' {
                    kept = len;
                }
            }
            b'.' => in_int = false,
            b'e' => {
                let rest = text.get(at..)?;
                exp = std::str::from_utf8(rest).ok()?.parse().ok()?;
                break;
            }
            _ => return None,
        }
    }
    if kept == 0 {
        return None;
    }
    let d = digits[..kept]
        .iter()
        .fold(0u64, |d, &b| d * 10 + u64::from(b - b'0'));
    let exp = exp + int_len - 1 - lead;
    // The value of the digits is `d 10^s`.
    let s = exp - (kept as i32 - 1);
    if is_tie(v.abs(), d, s) {
        return None;
    }
    Some((neg, kept, exp))
}

/// Whether `v` (positive, finite) is exactly `(d +- 1/2) 10^s`: halfway between the digits
/// `d` and a neighbour one unit of the last digit away.
fn is_tie(v: f64, d: u64, s: i32) -> bool {
    // v = m 2^q with m odd.
    let bits = v.to_bits();
    let (e, f) = ((bits >> 52) as i32, bits & ((1 << 52) - 1));
    let (mut m, mut q) = if e == 0 {
        (f, -1074)
    } else {
        (f | (1 << 52), e - 1075)
    };
    let tz = m.trailing_zeros();
    m >>= tz;
    q += tz as i32;
    // 2 v = n 10^s with n = 2 d +- 1 (odd): m 2^(q+1) = n 5^s 2^s.
    let m = u128::from(m);
    [2 * u128::from(d) + 1, (2 * u128::from(d)).wrapping_sub(1)]
        .into_iter()
        .any(|n| {
            if s >= 0 {
                // Powers of two: q + 1 = s; odd parts: m = n 5^s.
                q + 1 == s && s <= 40 && n.checked_mul(5u128.pow(s as u32)) == Some(m)
            } else {
                // m 2^(q+1) 2^-s 5^-s = n: q + 1 - s = 0 and m 5^-s = n.
                q + 1 - s == 0 && -s <= 40 && m.checked_mul(5u128.pow((-s) as u32)) == Some(n)
            }
        })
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

#[cfg(test)]
mod tests {
    use super::{push_exp, push_u64, stride, RowOptions, KEPT_BYTES, MIN_PLOT_POINTS};
    use secest::trace::ErrorTrace;

    /// The trace keeps about 1,000 rounds, at most about `KEPT_BYTES` of them unless that
    /// leaves fewer than `MIN_PLOT_POINTS`; every round of a short run of a network that fits.
    #[test]
    fn the_kept_rounds_fit_the_budget() {
        let kept = |rounds: u64, nodes: usize| {
            let per_round = ErrorTrace::bytes_per_round(nodes, 3, false);
            let s = stride(rounds, per_round);
            (rounds.div_ceil(s), rounds.div_ceil(s) * per_round)
        };
        // Every round of the bench's 1,000 nodes, of quickstart's 8.
        assert_eq!(kept(1000, 1000).0, 1000);
        assert_eq!(kept(300, 8).0, 300);
        // A long run of a small network: about 1,000.
        assert_eq!(kept(1_000_000, 20).0, 1000);
        // 10,000 nodes: 400 kB a round, at most 64 MiB of them.
        let (rounds, bytes) = kept(1000, 10_000);
        assert!((MIN_PLOT_POINTS..=200).contains(&rounds), "{rounds}");
        assert!(bytes <= KEPT_BYTES, "{bytes}");
        // A million nodes: never fewer than 100 rounds.
        assert_eq!(kept(1000, 1_000_000).0, MIN_PLOT_POINTS);
        assert_eq!(kept(50, 1_000_000).0, 50);
        // Absurd sizes do not overflow.
        assert!(stride(u64::MAX, u64::MAX) >= 1);
        assert_eq!(stride(0, u64::MAX), 1);
    }

    /// The count the disk check uses is the count of rounds written.
    #[test]
    fn rounds_written_counts_the_rounds_with_rows() {
        for every in 0..12 {
            for keep_estimates in [false, true] {
                let o = RowOptions {
                    keep_estimates,
                    every,
                };
                for rounds in 0..60 {
                    let n = (0..rounds).filter(|&k| o.writes(k, rounds)).count() as u64;
                    assert_eq!(
                        o.rounds_written(rounds),
                        n,
                        "every {every}, {rounds} rounds"
                    );
                }
                // The first and the last round always.
                assert!(o.writes(0, 1000) && o.writes(999, 1000));
            }
        }
    }

    fn check(v: f64) {
        let mut s = Vec::new();
        push_exp(&mut s, v);
        assert_eq!(
            String::from_utf8_lossy(&s),
            format!("{v:e}"),
            "bits {:#018x}",
            v.to_bits()
        );
    }

    /// The fast `{:e}` writes exactly what `core` writes: every class of value, and millions
    /// of random ones (any bit pattern; the magnitudes of errors; short decimals).
    #[test]
    fn push_exp_is_lower_exp_byte_for_byte() {
        for v in [
            0.0,
            -0.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE,
            f64::MAX,
            f64::MIN,
            f64::EPSILON,
            5e-324,
            -5e-324,
            1.0,
            -1.0,
            0.1,
            0.3,
            100.0,
            1e16,
            1e21,
            1e22,
            1e-7,
            123.456,
            2.5e-5,
            1e23f64.next_down(),
            // Exact ties between two shortest candidates (Ryu and `core` break them apart).
            // (written as sums: the literals would be rounded in the source).
            -(1052730259603333.0 + 0.25),
            1052730259603333.0 + 0.75,
            1.0 + 2f64.powi(-17),
            4503599627370497.0 + 0.5,
        ] {
            check(v);
        }
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for _ in 0..500_000 {
            check(f64::from_bits(next()));
            // Errors: a mantissa times 10^-20 .. 10^10.
            let m = (next() >> 11) as f64 / (1u64 << 53) as f64;
            let e = (next() % 31) as i32 - 20;
            check(m * 10f64.powi(e));
            // Short decimals (ties in the shortest digits are most likely there).
            check((next() % 100_000) as f64 / 10f64.powi((next() % 12) as i32));
            // Few fraction bits: where ties are.
            let t = (next() % 50) as i32;
            check((next() >> 11) as f64 * 2f64.powi(-t));
        }
        let mut s = Vec::new();
        for v in [0u64, 7, 10, 1234567890, u64::MAX] {
            s.clear();
            push_u64(&mut s, v);
            assert_eq!(s, v.to_string().as_bytes());
        }
    }
}
