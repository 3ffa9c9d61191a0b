//! Mean-square stability, measured: the empirical counterpart of Theorem 2.
//!
//! Theorem 2 is about `sigma_i^(j)[k] = E[(e_i^(j)[k])^2]`, the **absolute** mean-square modal
//! error of a regular node over the erasure processes. (A relative error would not do: for a
//! level-1 node it tends to 0 for every `p < 1`, whatever `rho^2 pbar` is.) This module takes
//! one series of squared modal errors per seed and estimates:
//!
//! - the sample mean `E|e|^2` per round, with a bootstrap interval over seeds;
//! - the per-round **growth factor** of `E|e|^2`: `exp` of the least-squares slope of
//!   `ln E|e|^2` over a window of rounds, with a percentile bootstrap interval (seeds
//!   resampled with replacement, the whole fit redone per resample). Theorem 2 predicts a
//!   factor below 1 when `rho^2 pbar < 1`; on a node with exactly `m f + 1` MEDAG neighbours,
//!   `f` of them silent, the factor is `lambda^2 pbar` once the sources have converged.
//!
//! **The tail is heavy.** `E|e|^2` is carried by the rare seeds whose node ran open loop for
//! a long streak (an open-loop streak of `L` rounds multiplies the error by `lambda^L`; it
//! has probability about `pbar^L`). With too few seeds for the horizon, those seeds are not
//! in the sample and the sample mean falls although the true mean grows. The estimate says
//! so instead of guessing: at each round it measures the share of the mean carried by the
//! largest seed, and a window in which one seed carries more than [`MAX_SHARE`] of the mean
//! (fewer than about ten effective seeds) gives no verdict. By default the window is cut
//! where the seeds stop supporting it ([`Window::Supported`]), and when the mean's halves
//! of that window go opposite ways (a start-up transient: it rose and then fell, or fell
//! and then rose) only the later half is judged; a fixed window ([`Window::Fixed`]) is
//! judged as it is.
//!
//! Errors at or below the rounding floor of `z_j = V_j x` ([`ErrorTrace::error_floor`], see
//! [`crate::trace`]) count as 0: for an unstable plant that floor itself grows like
//! `lambda^(2k)`, and would otherwise read as instability once the estimate has converged.
//!
//! Pure: the bootstrap draws from the counter-based stream `(seed, Bootstrap, 0)`, so the
//! same samples give the same interval bit for bit.

use crate::rng::{CounterRng, Purpose};
use crate::sim::Design;
use crate::trace::ErrorTrace;

/// A window in which one seed carries more than this share of the mean gives no verdict.
pub const MAX_SHARE: f64 = 0.1;
/// Fewer seeds than this give no verdict at all.
pub const MIN_SEEDS: usize = 30;
/// Fewest rounds in a window to fit a growth factor.
pub const MIN_WINDOW: u64 = 3;
/// Bootstrap resamples.
pub const RESAMPLES: usize = 1000;
/// The key of the bootstrap's random stream (a fixed constant: the interval is a function of
/// the samples alone).
const BOOTSTRAP_SEED: u64 = 0x6d73_735f_626f_6f74;

/// A set of regular nodes whose errors are averaged per seed.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Group {
    /// The mode (index into the modal order).
    pub mode: usize,
    /// `None`: every regular node that estimates the mode by consensus (the non-sources);
    /// `Some(Some(q))`: those at MEDAG level `q`; `Some(None)`: those the design could not
    /// place.
    pub level: Option<Option<usize>>,
    /// The nodes, ascending.
    pub nodes: Vec<usize>,
}

impl Group {
    pub fn label(&self) -> String {
        match self.level {
            None => format!("mode {}, non-source regular nodes", self.mode),
            Some(Some(q)) => format!("mode {}, level {q}", self.mode),
            Some(None) => format!("mode {}, unplaced nodes", self.mode),
        }
    }
}

/// The groups of a design: per mode of `Omega_U`, the non-source regular nodes, and each
/// MEDAG level of them. Modes without a regular non-source node have no group. A complex
/// pair is one block: its groups carry its first coordinate, and [`squared_errors`] measures
/// the squared 2-norm of the pair's error (Theorem 2 is about the block: open loop multiplies
/// that norm by exactly `|lambda|`, while each coordinate alone rotates into the other).
pub fn groups(design: &Design) -> Vec<Group> {
    let mut out = Vec::new();
    for medag in &design.medags {
        let j = medag.mode;
        let second_of_pair = design
            .plans
            .first()
            .is_some_and(|p| p.pairs.iter().any(|b| b.at + 1 == j));
        if second_of_pair {
            continue;
        }
        let members: Vec<(usize, Option<usize>)> = design
            .plans
            .iter()
            .enumerate()
            .filter(|(i, _)| design.regular[*i])
            .filter_map(|(i, p)| {
                p.consensus
                    .iter()
                    .find(|c| c.mode == j)
                    .map(|c| (i, c.level))
            })
            .collect();
        if members.is_empty() {
            continue;
        }
        out.push(Group {
            mode: j,
            level: None,
            nodes: members.iter().map(|m| m.0).collect(),
        });
        let mut levels: Vec<Option<usize>> = members.iter().map(|m| m.1).collect();
        levels.sort();
        levels.dedup();
        if levels.len() > 1 {
            for l in levels {
                out.push(Group {
                    mode: j,
                    level: Some(l),
                    nodes: members.iter().filter(|m| m.1 == l).map(|m| m.0).collect(),
                });
            }
        }
    }
    out
}

/// One seed's squared modal error per round, averaged over the group's nodes, with errors
/// at the rounding floor counted as 0.
pub fn squared_errors(trace: &ErrorTrace, group: &Group) -> Vec<f64> {
    (0..trace.rounds)
        .map(|k| {
            let floor = trace.error_floor(k, group.mode);
            let sum: f64 = group
                .nodes
                .iter()
                .map(|&i| {
                    let e = match trace.modal().block_of(group.mode) {
                        Some(&crate::realform::Block::Pair { at, .. }) => trace
                            .modal_error(k, i, at)
                            .hypot(trace.modal_error(k, i, at + 1)),
                        _ => trace.modal_error(k, i, group.mode),
                    };
                    if e <= floor {
                        0.0
                    } else {
                        e * e
                    }
                })
                .sum();
            sum / group.nodes.len().max(1) as f64
        })
        .collect()
}

/// Which rounds to fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Window {
    /// Rounds `from..=to`, judged as they are.
    Fixed { from: u64, to: u64 },
    /// From `from` up to the last round the seeds support (no round in between with one seed
    /// carrying more than [`MAX_SHARE`] of the mean, or a mean of 0), at most `to`; its later
    /// half only when the mean rose over the first half and fell over the second, or the
    /// other way round (a start-up transient).
    Supported { from: u64, to: u64 },
}

/// What the data say.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trend {
    /// The growth factor's interval lies below 1 (or, with enough seeds, every seed reached
    /// the rounding floor before a window could be fitted).
    Decays,
    /// The growth factor's interval lies above 1.
    Grows,
    /// No verdict: see the note.
    Undecided,
}

impl Trend {
    pub fn as_str(&self) -> &'static str {
        match self {
            Trend::Decays => "decays",
            Trend::Grows => "grows",
            Trend::Undecided => "undecided",
        }
    }
}

/// The estimate for one group.
#[derive(Clone, Debug, PartialEq)]
pub struct MsEstimate {
    pub seeds: usize,
    /// The rounds fitted, `(from, to)` inclusive; `None` when no window could be fitted.
    pub window: Option<(u64, u64)>,
    /// `E|e|^2` (sample mean over seeds) at every round.
    pub mean: Vec<f64>,
    /// The largest share of one seed in the mean, at every round (NaN where the mean is 0).
    pub max_share: Vec<f64>,
    /// The per-round growth factor of `E|e|^2` over the window.
    pub growth: f64,
    /// Its 95 % percentile-bootstrap interval.
    pub growth_ci: (f64, f64),
    pub trend: Trend,
    /// Why there is no verdict, or what the verdict rests on.
    pub note: String,
}

/// `exp` of the least-squares slope of `ln y` against the round, over `from..=to`; `None`
/// when a mean in the window is 0 or not finite.
fn fit_growth(mean: &[f64], from: u64, to: u64) -> Option<f64> {
    fit_growth_window(mean.get(from as usize..=to as usize)?, from)
}

/// [`fit_growth`] of the rounds `from..from + window.len()`, whose means `window` holds.
fn fit_growth_window(window: &[f64], from: u64) -> Option<f64> {
    let (mut sx, mut sy, mut sxx, mut sxy, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (k, &y) in (from..).zip(window) {
        if y <= 0.0 || !y.is_finite() {
            return None;
        }
        let (x, ly) = (k as f64, y.ln());
        sx += x;
        sy += ly;
        sxx += x * x;
        sxy += x * ly;
        n += 1.0;
    }
    let den = n * sxx - sx * sx;
    if n < 2.0 || den == 0.0 {
        return None;
    }
    Some(((n * sxy - sx * sy) / den).exp())
}

/// Per round of a list, the seeds' values side by side, eight rounds at a time: the
/// bootstrap's resampled means ([`Columns::means`]) read one cache line per seed and eight
/// rounds, and sum the eight rounds in eight independent chains, where [`means`] jumps from
/// seed to seed for every round (3,000 seeds' series do not fit in a cache). The same sums,
/// in the same order, so the same bits.
struct Columns {
    /// How many rounds.
    len: usize,
    seeds: usize,
    /// Block `b`, seed `s`: `data[b * seeds + s]`, that seed's values of rounds
    /// `8 b .. 8 b + 8` of the list (NaN past its series; 0 past the list).
    data: Vec<[f64; 8]>,
}

impl Columns {
    fn new(samples: &[Vec<f64>], rounds: &[usize]) -> Self {
        let seeds = samples.len();
        let mut data = Vec::with_capacity(rounds.len().div_ceil(8) * seeds);
        for block in rounds.chunks(8) {
            data.extend(samples.iter().map(|series| {
                let mut row = [0.0; 8];
                for (x, &k) in row.iter_mut().zip(block) {
                    *x = series.get(k).copied().unwrap_or(f64::NAN);
                }
                row
            }));
        }
        Self {
            len: rounds.len(),
            seeds,
            data,
        }
    }

    /// [`means`]`(samples, |i| pick[i], ..)` at the list's rounds, into `out`.
    fn means(&self, pick: &[usize], out: &mut Vec<f64>) {
        out.clear();
        let s = self.seeds.max(1) as f64;
        for (b, block) in self.data.chunks(self.seeds.max(1)).enumerate() {
            // `f64`'s `Sum` starts from -0.0 (which leaves every first term as it is).
            let mut acc = [-0.0_f64; 8];
            for &p in pick {
                for (a, x) in acc.iter_mut().zip(&block[p]) {
                    *a += x;
                }
            }
            let lanes = (self.len - 8 * b).min(8);
            out.extend(acc[..lanes].iter().map(|a| a / s));
        }
    }
}

fn means(samples: &[Vec<f64>], pick: impl Fn(usize) -> usize, rounds: usize) -> Vec<f64> {
    let s = samples.len().max(1) as f64;
    (0..rounds)
        .map(|k| {
            (0..samples.len())
                .map(|i| samples[pick(i)].get(k).copied().unwrap_or(f64::NAN))
                .sum::<f64>()
                / s
        })
        .collect()
}

/// The `q`-quantile of sorted values (linear interpolation).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// Percentile bootstrap interval of the mean at each of `rounds` (for reporting `E|e|^2` at
/// chosen rounds): `(mean, lo, hi)` per round.
pub fn mean_with_ci(samples: &[Vec<f64>], rounds: &[u64]) -> Vec<(f64, f64, f64)> {
    let n = samples.len();
    let len = rounds.iter().map(|&k| k as usize + 1).max().unwrap_or(0);
    let point = means(samples, |i| i, len);
    if n == 0 {
        return rounds
            .iter()
            .map(|_| (f64::NAN, f64::NAN, f64::NAN))
            .collect();
    }
    let mut rng = CounterRng::new(BOOTSTRAP_SEED, Purpose::Bootstrap, 1);
    let mut draws: Vec<Vec<f64>> = vec![Vec::with_capacity(RESAMPLES); rounds.len()];
    let mut idx = 0u64;
    let mut pick = vec![0usize; n];
    let ks: Vec<usize> = rounds.iter().map(|&k| k as usize).collect();
    let columns = Columns::new(samples, &ks);
    let mut m = Vec::with_capacity(ks.len());
    for _ in 0..RESAMPLES {
        for p in pick.iter_mut() {
            *p = crate::rng::below(rng.at(idx), n as u64) as usize;
            idx += 1;
        }
        columns.means(&pick, &mut m);
        for (d, &m) in draws.iter_mut().zip(&m) {
            d.push(m);
        }
    }
    rounds
        .iter()
        .enumerate()
        .map(|(r, &k)| {
            let d = &mut draws[r];
            d.sort_by(|a, b| a.total_cmp(b));
            (point[k as usize], quantile(d, 0.025), quantile(d, 0.975))
        })
        .collect()
}

/// Estimates the growth of `E|e|^2` from one series per seed (`samples[s][k]`, all of the
/// same length) over `window`.
///
/// ```
/// use secest::mss::{estimate, Trend, Window};
/// // 100 seeds whose squared error decays like 0.7^k.
/// let samples: Vec<Vec<f64>> = (0..100)
///     .map(|s| (0..20).map(|k| (1.0 + s as f64 / 100.0) * 0.7f64.powi(k)).collect())
///     .collect();
/// let e = estimate(&samples, Window::Supported { from: 1, to: 19 });
/// assert_eq!(e.trend, Trend::Decays);
/// assert!((e.growth - 0.7).abs() < 1e-9);
/// // Five seeds are too few for a verdict, whatever they show.
/// let e = estimate(&samples[..5], Window::Supported { from: 1, to: 19 });
/// assert_eq!(e.trend, Trend::Undecided);
/// ```
pub fn estimate(samples: &[Vec<f64>], window: Window) -> MsEstimate {
    let seeds = samples.len();
    let rounds = samples.iter().map(Vec::len).min().unwrap_or(0);
    let mean = means(samples, |i| i, rounds);
    let max_share: Vec<f64> = (0..rounds)
        .map(|k| {
            let total: f64 = samples.iter().map(|s| s[k]).sum();
            let top = samples.iter().map(|s| s[k]).fold(0.0_f64, f64::max);
            if total > 0.0 {
                top / total
            } else {
                f64::NAN
            }
        })
        .collect();
    let mut out = MsEstimate {
        seeds,
        window: None,
        mean,
        max_share,
        growth: f64::NAN,
        growth_ci: (f64::NAN, f64::NAN),
        trend: Trend::Undecided,
        note: String::new(),
    };
    if rounds == 0 {
        out.note = "no rounds".into();
        return out;
    }
    let last = rounds as u64 - 1;
    let (from, to, fixed) = match window {
        Window::Fixed { from, to } => (from, to.min(last), true),
        Window::Supported { from, to } => (from, to.min(last), false),
    };
    if from > to || to - from + 1 < MIN_WINDOW {
        out.note = format!(
            "the window {from}..{to} is shorter than {MIN_WINDOW} rounds (the run has rounds 0..{last})"
        );
        return out;
    }
    // Every seed at the rounding floor from some round on: the mean-square error is 0 there,
    // it has decayed. The growth factor is fitted on the rounds before, where possible.
    let mut floor_from = None;
    if let Some(k0) = (from..=to).find(|&k| out.mean[k as usize] == 0.0) {
        if (k0..=to).all(|k| out.mean[k as usize] == 0.0) {
            floor_from = Some(k0);
        }
    }
    if let Some(k0) = floor_from {
        let floor_note = format!(
            "every seed's error is at the rounding floor from round {k0} on (E|e|^2 = 0 there)"
        );
        if k0 < from + MIN_WINDOW {
            // Nothing to fit; with enough seeds, a mean of 0 is a decay. (With few seeds it
            // is not: every seed may converge while the mean, carried by rare streaks,
            // grows.)
            out.window = Some((from, to));
            out.growth = 0.0;
            out.growth_ci = (0.0, 0.0);
            if seeds >= MIN_SEEDS {
                out.trend = Trend::Decays;
                out.note = floor_note;
            } else {
                out.note = format!("too few seeds ({seeds} < {MIN_SEEDS}): {floor_note}");
            }
            return out;
        }
        // Fitted on the rounds before the floor, and judged there.
        let mut before = estimate(
            samples,
            match window {
                Window::Fixed { .. } => Window::Fixed { from, to: k0 - 1 },
                Window::Supported { .. } => Window::Supported { from, to: k0 - 1 },
            },
        );
        before.note = format!("{floor_note}; before: {}", before.note);
        return before;
    }
    let supported = |k: u64| {
        let s = out.max_share[k as usize];
        out.mean[k as usize] > 0.0 && s <= MAX_SHARE
    };
    let to = if fixed {
        to
    } else {
        match (from..=to).find(|&k| !supported(k)) {
            Some(bad) if bad < from + MIN_WINDOW => {
                out.note = format!(
                    "too few seeds ({seeds}): from round {bad} on, one seed carries {:.0} % of the mean (heavy tail); use more seeds",
                    100.0 * out.max_share[bad as usize]
                );
                return out;
            }
            Some(bad) => bad - 1,
            None => to,
        }
    };
    // A start-up transient (the observers converging, errors flowing down the MEDAG): the
    // mean rises and then falls, or falls and then rises. A fit over both would average the
    // two and judge neither (a mean that rose over rounds 1..15 and fell 1e6-fold by round
    // 119 read "grows 1.012" over 1..34). The later half is then what is judged: the
    // theorem is about where the mean goes, not where it started.
    if !fixed && to - from + 1 >= 2 * MIN_WINDOW {
        let mid = from + (to - from).div_ceil(2);
        if let (Some(g1), Some(g2)) = (
            fit_growth(&out.mean, from, mid - 1),
            fit_growth(&out.mean, mid, to),
        ) {
            if (g1 < 1.0) != (g2 < 1.0) && g1 != 1.0 && g2 != 1.0 {
                let mut later = estimate(samples, Window::Fixed { from: mid, to });
                later.note = format!(
                    "a start-up transient: E|e|^2 {} over rounds {from}..{} (factor {g1:.4}) and {} over {mid}..{to} (factor {g2:.4}), so rounds {mid}..{to} are judged; {}",
                    if g1 > 1.0 { "rose" } else { "fell" },
                    mid - 1,
                    if g2 > 1.0 { "rose" } else { "fell" },
                    later.note
                );
                return later;
            }
        }
    }
    out.window = Some((from, to));
    let Some(growth) = fit_growth(&out.mean, from, to) else {
        out.note = format!("E|e|^2 is 0 at some rounds of {from}..{to} but not at all of them");
        return out;
    };
    out.growth = growth;
    // Bootstrap over seeds.
    let mut rng = CounterRng::new(BOOTSTRAP_SEED, Purpose::Bootstrap, 0);
    let mut fits = Vec::with_capacity(RESAMPLES);
    let mut pick = vec![0usize; seeds];
    let mut idx = 0u64;
    let window: Vec<usize> = (from as usize..=to as usize).collect();
    let columns = Columns::new(samples, &window);
    let mut m = Vec::with_capacity(window.len());
    for _ in 0..RESAMPLES {
        for p in pick.iter_mut() {
            *p = crate::rng::below(rng.at(idx), seeds as u64) as usize;
            idx += 1;
        }
        columns.means(&pick, &mut m);
        if let Some(g) = fit_growth_window(&m, from) {
            fits.push(g);
        }
    }
    fits.sort_by(|a, b| a.total_cmp(b));
    if fits.len() < RESAMPLES * 9 / 10 {
        out.note = format!(
            "the fit failed in {} of {RESAMPLES} bootstrap resamples (E|e|^2 = 0 at some rounds)",
            RESAMPLES - fits.len()
        );
        return out;
    }
    out.growth_ci = (quantile(&fits, 0.025), quantile(&fits, 0.975));
    let worst = (from..=to)
        .map(|k| out.max_share[k as usize])
        .fold(0.0_f64, |a, b| if b.is_nan() { a } else { a.max(b) });
    let worst_at = (from..=to)
        .find(|&k| out.max_share[k as usize] == worst)
        .unwrap_or(from);
    if seeds < MIN_SEEDS {
        out.note = format!(
            "too few seeds ({seeds} < {MIN_SEEDS}) for a mean-square verdict: the mean is carried by rare long erasure streaks"
        );
    } else if worst > MAX_SHARE {
        out.note = format!(
            "too few seeds ({seeds}) for rounds {from}..{to}: at round {worst_at} one seed carries {:.0} % of the mean (heavy tail); use more seeds or an earlier window",
            100.0 * worst
        );
    } else if out.growth_ci.1 < 1.0 {
        out.trend = Trend::Decays;
    } else if out.growth_ci.0 > 1.0 {
        out.trend = Trend::Grows;
    } else {
        out.note = format!(
            "the 95 % interval [{:.4}, {:.4}] of the growth factor contains 1",
            out.growth_ci.0, out.growth_ci.1
        );
    }
    if out.trend != Trend::Undecided {
        out.note = format!(
            "rounds {from}..{to}, {seeds} seeds; the largest seed's share of the mean is at most {:.1} %",
            100.0 * worst
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bootstrap's column means are `means` of the same resample, bit for bit: series
    /// of unequal lengths (NaN past the end), NaN, infinities, zeros of both signs, values
    /// of every magnitude, round lists of every length around the blocks of eight, in any
    /// order and with repeats.
    #[test]
    fn column_means_are_the_means_of_the_resample() {
        let rng = crate::rng::KeyedHash::new(7, Purpose::Bootstrap, 9);
        let mut idx = 0;
        let mut next = || {
            idx += 1;
            rng.at(idx)
        };
        for seeds in [1usize, 2, 7, 31] {
            let samples: Vec<Vec<f64>> = (0..seeds)
                .map(|s| {
                    let len = 20 + (s * 7) % 13;
                    (0..len)
                        .map(|k| match next() % 40 {
                            // Every seed's round 3 is -0.0: so is its every mean.
                            _ if k == 3 => -0.0,
                            0 => f64::NAN,
                            1 => f64::INFINITY,
                            2 => -0.0,
                            3 => 0.0,
                            w => (w as f64 + k as f64).sin() * 10f64.powi((w as i32 - 20) * 7),
                        })
                        .collect()
                })
                .collect();
            for len in [0usize, 1, 7, 8, 9, 16, 17, 33] {
                let rounds: Vec<usize> = (0..len)
                    .map(|i| {
                        if i == len / 2 {
                            3
                        } else {
                            (next() % 36) as usize
                        }
                    })
                    .collect();
                let columns = Columns::new(&samples, &rounds);
                let mut got = Vec::new();
                for _ in 0..5 {
                    let pick: Vec<usize> = (0..seeds)
                        .map(|_| crate::rng::below(next(), seeds as u64) as usize)
                        .collect();
                    columns.means(&pick, &mut got);
                    let want = means(&samples, |i| pick[i], 36);
                    assert_eq!(got.len(), len);
                    for (&k, g) in rounds.iter().zip(&got) {
                        assert_eq!(g.to_bits(), want[k].to_bits(), "{seeds} seeds, round {k}");
                    }
                }
            }
        }
    }

    /// Seeds whose squared error follows `g^k` times a per-seed factor.
    fn geometric(seeds: usize, rounds: usize, g: f64) -> Vec<Vec<f64>> {
        (0..seeds)
            .map(|s| {
                let c = 1.0 + (s % 7) as f64 * 0.1;
                (0..rounds).map(|k| c * g.powi(k as i32)).collect()
            })
            .collect()
    }

    #[test]
    fn recovers_a_geometric_growth_and_its_direction() {
        for (g, want) in [(0.7, Trend::Decays), (1.4, Trend::Grows)] {
            let e = estimate(
                &geometric(100, 20, g),
                Window::Supported { from: 0, to: 19 },
            );
            assert!((e.growth - g).abs() < 1e-9, "{e:?}");
            assert_eq!(e.trend, want, "{e:?}");
            assert_eq!(e.window, Some((0, 19)));
        }
    }

    /// A mean that rises for 10 rounds and then falls (or falls and then rises) is judged on
    /// the later half of its window, where it goes: over the whole window the fit averaged
    /// the two (a rise then a 1e6-fold fall read "grows 1.012"). A fixed window is judged as
    /// it is.
    #[test]
    fn a_start_up_transient_is_judged_on_the_later_rounds() {
        let bent = |up: f64, down: f64| -> Vec<Vec<f64>> {
            (0..100)
                .map(|s| {
                    let c = 1.0 + (s % 7) as f64 * 0.1;
                    (0..30)
                        .map(|k: i32| {
                            let (a, b) = (k.min(10), (k - 10).max(0));
                            c * up.powi(a) * down.powi(b)
                        })
                        .collect()
                })
                .collect()
        };
        let whole = Window::Supported { from: 0, to: 29 };
        for (up, down, want) in [(1.3, 0.9, Trend::Decays), (0.7, 1.2, Trend::Grows)] {
            let e = estimate(&bent(up, down), whole);
            assert_eq!(e.trend, want, "{up} then {down}: {e:?}");
            assert_eq!(e.window, Some((15, 29)));
            assert!((e.growth - down).abs() < 1e-9, "{e:?}");
            assert!(e.note.starts_with("a start-up transient"), "{}", e.note);
            // Judged as it is when fixed: the fit over both.
            let fixed = estimate(&bent(up, down), Window::Fixed { from: 0, to: 29 });
            assert!((fixed.growth - down).abs() > 0.05, "{fixed:?}");
            assert!(!fixed.note.contains("transient"), "{}", fixed.note);
        }
        // A mean that goes one way throughout is fitted over its whole window.
        let e = estimate(&bent(0.7, 0.9), whole);
        assert_eq!((e.window, e.trend), (Some((0, 29)), Trend::Decays), "{e:?}");
    }

    #[test]
    fn one_heavy_seed_gives_no_verdict() {
        let mut s = geometric(100, 20, 0.7);
        // One seed with a long open-loop streak: it carries the mean from round 8 on.
        for k in 8..20 {
            s[3][k] = 1.44f64.powi(k as i32);
        }
        let e = estimate(&s, Window::Fixed { from: 2, to: 19 });
        assert_eq!(e.trend, Trend::Undecided, "{e:?}");
        assert!(e.note.contains("too few seeds"), "{}", e.note);
        // The supported window stops before that seed takes over, and decides there.
        let e = estimate(&s, Window::Supported { from: 0, to: 19 });
        assert_eq!(e.trend, Trend::Decays, "{e:?}");
        assert!(e.window.unwrap().1 < 19);
    }

    #[test]
    fn few_seeds_and_floors() {
        let e = estimate(&geometric(5, 20, 0.5), Window::Fixed { from: 0, to: 19 });
        assert_eq!(e.trend, Trend::Undecided);
        let zero = vec![vec![0.0; 10]; 50];
        let e = estimate(&zero, Window::Fixed { from: 1, to: 9 });
        assert_eq!(e.trend, Trend::Decays);
        assert_eq!(e.growth, 0.0);
        // Three seeds that all converged say nothing of the mean.
        let e = estimate(&zero[..3], Window::Fixed { from: 1, to: 9 });
        assert_eq!(e.trend, Trend::Undecided);
        // A growth that then reaches the floor is judged on the rounds before it.
        let mut s = geometric(100, 20, 1.3);
        for v in &mut s {
            v[15..].iter_mut().for_each(|x| *x = 0.0);
        }
        let e = estimate(&s, Window::Supported { from: 0, to: 19 });
        assert_eq!(e.trend, Trend::Grows, "{e:?}");
        assert_eq!(e.window, Some((0, 14)));
        // Same samples, same interval, bit for bit.
        let s = geometric(60, 12, 1.1);
        let a = estimate(&s, Window::Fixed { from: 0, to: 11 });
        let b = estimate(&s, Window::Fixed { from: 0, to: 11 });
        assert_eq!(a, b);
        let ci = mean_with_ci(&s, &[0, 11]);
        assert!(ci[1].1 <= ci[1].0 && ci[1].0 <= ci[1].2);
    }
}
