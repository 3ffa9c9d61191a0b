//! Per-round errors, the convergence verdict and the trace digest.
//!
//! **Per-mode errors are what a verdict rests on.** The modal error of node `i` on mode `j`
//! at round `k` is `e_ij[k] = zhat_ij[k] - z_j[k]`; its relative form is
//! `|e_ij[k]| / d_j[k]` with the normaliser
//! `d_j[k] = max(|z_j[k]|, 1, r_j[k] / tol)`: below `tol` exactly when the error is within
//! `tol` of `max(|z_j|, 1)` or at the mode's rounding floor
//! `r_j[k] = ROUNDING_FLOOR (sum_l |V_jl| |x_l[k]| + sum_c W_jc |z_c[k]|)` (a few hundred ulps
//! of the terms that make up `z_j = V_j x` and the innovations of the observers that see mode
//! `j`, [`RoundingFloors`]), which no estimator can go below when another mode dominates those
//! terms. The floor is per mode: a mode that shares no state coordinate and no observer with
//! a faster one has no floor above its own rounding, so a node that knows nothing of it is
//! never "at the floor" however fast another mode grows (a floor of
//! `ROUNDING_FLOOR ||V||_F |x|` for every mode called `hidden-slow-mode` converged at 400
//! rounds: the faster mode's `|x|` outgrew the hidden one). The observers' part of the floor
//! is at most twice the largest error of the mode's regular observers in the round
//! ([`RoundingFloors::observed`]), and a floor at least `max(|z_j|, 1)` excuses nothing
//! ([`swamped`]): the bound alone called consensus estimates of 0 converged. A run has
//! converged when every regular node is within tolerance on every mode
//! ([`ErrorTrace::verdict`]).
//!
//! The whole-state error `e_i[k] = xhat_i[k] - x[k]`, `xhat_i[k] = V^-1 zhat_i[k]`, and its
//! relative form `|e_i[k]| / max(|x[k]|, 1)` (2-norms) are kept beside it, but are not a
//! verdict: when one mode dominates `|x|`, a node that knows nothing of a slower unstable
//! mode `j` still gets a whole-state relative error of about `(|lambda_j| / rho)^k`.
//!
//! The trace digest is XXH3-128 over, for every round and every regular node in ascending
//! order, the little-endian bits of each component of `zhat_i[k]`: two runs with the same
//! digest computed the same estimates bit for bit. It is a fingerprint that runs compare, not
//! an authenticator (no input to it is an adversary's choice: it hashes what the regular
//! nodes computed), so a non-cryptographic hash of 128 bits does the job; BLAKE3, which it
//! replaced, took 11 % of the simulator's perfect-channel case, XXH3 2 % (BENCHMARKS.md).

use crate::model::Modal;
use crate::sim::{Design, RoundView, Sink};
use crate::theory::Theorem1;

/// The rounding floor of `z_j = V_j x`, in units of `sum_l |V_jl| |x_l|`: an error of mode
/// `j` at or below `ROUNDING_FLOOR sum_l |V_jl| |x_l|` is indistinguishable from the rounding
/// of the modal coordinate itself (about `1e-13`, some 500 ulps: the observers' and the
/// consensus' own roundings add to that of `z = V x`).
pub const ROUNDING_FLOOR: f64 = 1e-13;

/// The normaliser of a modal error: `max(|z_j|, 1, floor / tol)`, `floor` the mode's
/// rounding floor ([`RoundingFloors::at`]), while the floor is below `max(|z_j|, 1)`.
/// A floor at or above it is a mode *swamped* by a faster one's rounding ([`swamped`]): the
/// floor would excuse an estimate of 0 or of the wrong sign, so it excuses nothing, and the
/// normaliser is `max(|z_j|, 1)`.
pub fn mode_scale(z_j: f64, floor: f64, tol: f64) -> f64 {
    let d = z_j.abs().max(1.0);
    if tol > 0.0 && !swamped(z_j, floor) {
        d.max(floor / tol)
    } else {
        d
    }
}

/// Whether a mode of value `z_j` is swamped by its rounding floor `floor`: the floor is at
/// least `max(|z_j|, 1)` (or not a number), so that rounding alone could account for an
/// error as large as the mode, and no estimate of it can be told right or wrong from the
/// terms it is computed from. A pair of such a mode is within tolerance only at
/// `tol max(|z_j|, 1)`: a verdict does not call an estimate converged that it cannot judge.
pub fn swamped(z_j: f64, floor: f64) -> bool {
    floor.is_nan() || floor >= z_j.abs().max(1.0)
}

/// Every mode's rounding floor (the module doc): `ROUNDING_FLOOR (sum_l |V_jl| |x_l| +
/// sum_c W_jc |z_c|)`, `W` the observers' coupling of modes
/// ([`RoundingFloors::with_observers`]; none without it). What [`ErrorTrace`] normalises
/// modal errors with, for a sink of one's own to do the same.
#[derive(Clone, Debug)]
pub struct RoundingFloors {
    n: usize,
    /// `|V|` row by row.
    v_abs_rows: Vec<f64>,
    /// `W`, row by row.
    coupling: Vec<f64>,
    /// Per mode, the regular nodes whose observers see it ([`RoundingFloors::observed`]).
    observers: Vec<Vec<usize>>,
}

impl RoundingFloors {
    /// The floors of `z = V x` alone.
    pub fn new(modal: &Modal) -> Self {
        let n = modal.lambdas.len();
        Self {
            n,
            v_abs_rows: (0..n * n).map(|i| modal.v[(i / n, i % n)].abs()).collect(),
            coupling: vec![0.0; n * n],
            observers: vec![Vec::new(); n],
        }
    }
    /// Adds the observers' rounding: a node that measures `y = C x` estimates mode `j` from
    /// innovations `y_r - sum_c Cbar_rc zhat_c`, whose rounding (a few ulps of
    /// `|Cbar_rc| |z_c|` for every mode `c` it observes) its gain carries into mode `j`; so
    /// `W_jc = 2 max_i sum_r |L_i[j, r]| |Cbar_i[r, c]|` over the regular nodes `i` that
    /// observe both. Without it a mode measured only through sensors that also see a faster
    /// one (the quickstart's `-1.05` mode behind the `1.1` one) has its observers' rounding
    /// read as error. A mode no observer couples to another (`L_i` and `Cbar_i` diagonal in
    /// it) keeps a floor at its own scale.
    pub fn with_observers(mut self, design: &Design) -> Self {
        let n = self.n;
        self.coupling = vec![0.0; n * n];
        self.observers = vec![Vec::new(); n];
        for (i, (plan, _)) in design
            .plans
            .iter()
            .zip(&design.regular)
            .enumerate()
            .filter(|(_, (_, &r))| r)
        {
            let o = &plan.observer;
            for &j in o.modes.iter().filter(|&&j| j < n) {
                self.observers[j].push(i);
            }
            for (cj, &j) in o.modes.iter().enumerate() {
                for (cc, &c) in o.modes.iter().enumerate() {
                    if j >= n || c >= n {
                        continue;
                    }
                    let w: f64 = (0..o.cbar.nrows())
                        .map(|r| o.gain[(cj, r)].abs() * o.cbar[(r, cc)].abs())
                        .sum();
                    let e = &mut self.coupling[j * n + c];
                    *e = e.max(2.0 * w);
                }
            }
        }
        self
    }
    /// Every mode's floor for the state `x` and its modal coordinates `z`.
    pub fn at(&self, x: &[f64], z: &[f64]) -> Vec<f64> {
        (0..self.n)
            .map(|j| {
                let (v, w) = self.terms(j, x, z);
                ROUNDING_FLOOR * (v + w)
            })
            .collect()
    }
    /// Mode `j`'s two sums, `sum_l |V_jl| |x_l|` and `sum_c W_jc |z_c|`.
    fn terms(&self, j: usize, x: &[f64], z: &[f64]) -> (f64, f64) {
        let dot = |w: &[f64], u: &[f64]| w.iter().zip(u).map(|(a, b)| a * b.abs()).sum::<f64>();
        let row = j * self.n..(j + 1) * self.n;
        (
            dot(&self.v_abs_rows[row.clone()], x),
            dot(&self.coupling[row], z),
        )
    }
    /// Every mode's floor as [`at`](Self::at) gives it, with the observers' part
    /// (`ROUNDING_FLOOR sum_c W_jc |z_c|`) no larger than twice the largest error of a
    /// regular node whose observer sees the mode (`errors`: the round's signed modal errors,
    /// node by node). What [`ErrorTrace`] judges with: a node that estimates the mode by
    /// consensus takes its values from those observers' estimates, so rounding in their
    /// innovations leaves it no further off than they are (a factor 2 for the rescaled
    /// values of earlier rounds and the mean's own rounding). `at`'s bound alone is far
    /// above what the observers' rounding does (1e5 times, on a review's plant of modes 1.3
    /// and 1.2 measured in one sensor row): it called converged consensus estimates of 0 of
    /// a mode the observers knew to 5e-7. An observer keeps the floor it had (its own error
    /// is at most the largest); a NaN error leaves `at`'s bound.
    pub fn observed(&self, x: &[f64], z: &[f64], errors: &[f64]) -> Vec<f64> {
        let n = self.n;
        (0..n)
            .map(|j| {
                let (v, w) = self.terms(j, x, z);
                let seen = self.observers[j]
                    .iter()
                    .map(|&i| errors.get(i * n + j).map_or(f64::NAN, |e| e.abs()))
                    .fold(0.0_f64, |m, e| {
                        if m.is_nan() || e.is_nan() {
                            f64::NAN
                        } else {
                            m.max(e)
                        }
                    });
                // (`at`'s bits when the observers' errors do not lower it.)
                if 2.0 * seen < ROUNDING_FLOOR * w {
                    ROUNDING_FLOOR * v + 2.0 * seen
                } else {
                    ROUNDING_FLOOR * (v + w)
                }
            })
            .collect()
    }
    /// `ROUNDING_FLOOR sum_l |V_jl|`: mode `j`'s floor for a state of size 1.
    fn unit(&self, j: usize) -> f64 {
        ROUNDING_FLOOR
            * self.v_abs_rows[j * self.n..(j + 1) * self.n]
                .iter()
                .sum::<f64>()
    }
}

/// The verdict of a run on its last recorded round.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    /// Every regular node within tolerance on every mode.
    pub converged: bool,
    /// The largest relative modal error over regular nodes and modes (NaN if one is NaN).
    pub max_mode_error: f64,
    /// Where it is: `(node, mode)`.
    pub worst: Option<(usize, usize)>,
    /// The largest absolute modal error over regular nodes and modes.
    pub max_mode_abs_error: f64,
    /// The regular (node, mode) pairs within tolerance only by their rounding floor: their
    /// error is at least `tol max(|z_j|, 1)`, but under the floor term of the normaliser (a
    /// faster mode's size in the terms of `z_j` or of the observers' innovations, which no
    /// f64 estimator from those terms gets below). A verdict resting on many of them says
    /// so: their absolute errors may be large.
    pub at_floor: usize,
    /// The regular (node, mode) pairs outside `tol max(|z_j|, 1)` whose mode is swamped
    /// ([`swamped`]): rounding of a faster mode could account for their whole error, so
    /// they cannot be judged, and they are not within tolerance (the verdict does not say
    /// converged). Fewer rounds, before the faster mode outgrows the slower one, resolve it.
    pub swamped: usize,
    /// The regular (node, mode) pairs judged.
    pub pairs: usize,
}

/// `(|e|, |e| / max(|x|, 1))` for one node.
pub fn state_error(modal: &Modal, x: &[f64], zhat: &[f64]) -> (f64, f64) {
    let n = x.len();
    let v_inv: Vec<f64> = (0..n * zhat.len())
        .map(|i| modal.v_inv[(i / zhat.len(), i % zhat.len())])
        .collect();
    let mut err = vec![0.0f64; n];
    let abs = state_error_abs(&v_inv, x, zhat, &mut err);
    (abs, abs / norm(x).max(1.0))
}

/// `|V^-1 zhat - x|`, with `V^-1` row by row in `v_inv` (`x.len()` rows of `zhat.len()`)
/// and `err` (`x.len()` long) for the error vector: [`state_error`]'s absolute error, the
/// same bits, without its per-call set-up (the trace calls it for every node and round).
fn state_error_abs(v_inv: &[f64], x: &[f64], zhat: &[f64], err: &mut [f64]) -> f64 {
    let m = zhat.len();
    for (r, (e, &xr)) in err.iter_mut().zip(x).enumerate() {
        let mut xhat = 0.0;
        for (v, z) in v_inv[r * m..(r + 1) * m].iter().zip(zhat) {
            xhat += v * z;
        }
        *e = xhat - xr;
    }
    norm(err)
}

/// How many nodes' whole-state errors [`state_error_abs_lanes`] computes side by side.
const LANES: usize = 4;

/// [`state_error_abs`] of `LANES` nodes at once (their estimates one after the other in
/// `zs`), each lane with the same operations in the same order, so the same bits; written
/// as loops over the lanes, which the compiler turns into packed multiplications, divisions
/// and square roots.
fn state_error_abs_lanes(
    v_inv: &[f64],
    x: &[f64],
    zs: &[f64],
    err: &mut [[f64; LANES]],
) -> [f64; LANES] {
    let m = zs.len() / LANES;
    for (r, (e, &xr)) in err.iter_mut().zip(x).enumerate() {
        let mut xhat = [0.0; LANES];
        for (c, v) in v_inv[r * m..(r + 1) * m].iter().enumerate() {
            for (l, xh) in xhat.iter_mut().enumerate() {
                *xh += v * zs[l * m + c];
            }
        }
        for (e, xh) in e.iter_mut().zip(xhat) {
            *e = xh - xr;
        }
    }
    norm_lanes(err)
}

/// [`norm`] of each lane of `v`, the same bits: every lane's NaN test, largest magnitude and
/// scaled sum of squares as `norm` computes them, its early returns as selections.
fn norm_lanes(v: &[[f64; LANES]]) -> [f64; LANES] {
    let (mut nan, mut scale) = ([false; LANES], [0.0_f64; LANES]);
    for row in v {
        for l in 0..LANES {
            nan[l] |= row[l].is_nan();
            scale[l] = scale[l].max(row[l].abs());
        }
    }
    // `f64`'s `Sum` starts from -0.0.
    let mut sum = [-0.0_f64; LANES];
    for row in v {
        for l in 0..LANES {
            let q = row[l] / scale[l];
            sum[l] += q * q;
        }
    }
    let mut out = [0.0; LANES];
    for l in 0..LANES {
        out[l] = if nan[l] {
            f64::NAN
        } else if scale[l] == 0.0 || !scale[l].is_finite() {
            scale[l]
        } else {
            scale[l] * sum[l].sqrt()
        };
    }
    out
}

/// The 2-norm, scaled so that it neither overflows nor underflows for finite entries (NaN
/// for a NaN entry).
pub fn norm(v: &[f64]) -> f64 {
    if v.iter().any(|x| x.is_nan()) {
        return f64::NAN;
    }
    let scale = v.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    if scale == 0.0 || !scale.is_finite() {
        return scale;
    }
    scale
        * v.iter()
            .map(|x| (x / scale) * (x / scale))
            .sum::<f64>()
            .sqrt()
}

/// Hashes every regular node's estimate bits over all rounds.
///
/// A round's runs of regular rows go to XXH3's streaming state as they are (the digest is
/// the same however the stream is cut); `buf` is only used on a big-endian machine, for the
/// bytes' order.
#[derive(Clone, Default)]
pub struct TraceDigest {
    hasher: xxhash_rust::xxh3::Xxh3,
    buf: Vec<u8>,
}

impl std::fmt::Debug for TraceDigest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TraceDigest")
            .field("digest", &self.hex())
            .finish()
    }
}

impl TraceDigest {
    pub fn new() -> Self {
        Self::default()
    }
    /// Feeds one round: `estimates` holds `n` values per node.
    pub fn feed(&mut self, estimates: &[f64], regular: &[bool]) {
        let n = estimates.len() / regular.len().max(1);
        // The bytes of the regular nodes' rows, in order: a run of regular nodes is hashed as
        // one slice.
        let mut i = 0;
        while i < regular.len() {
            if !regular[i] {
                i += 1;
                continue;
            }
            let j = regular[i..]
                .iter()
                .position(|&r| !r)
                .map_or(regular.len(), |p| i + p);
            let run = estimates.get(i * n..j * n).unwrap_or(&[]);
            self.update(run);
            i = j;
        }
    }

    /// The little-endian bytes of `values` into the hasher: on a little-endian machine the
    /// values' own memory, as it is; elsewhere through a buffer.
    fn update(&mut self, values: &[f64]) {
        if cfg!(target_endian = "little") {
            self.hasher.update(bytemuck::cast_slice(values));
        } else {
            self.update_copied(values);
        }
    }

    /// [`Self::update`] through the buffer, on any machine.
    fn update_copied(&mut self, values: &[f64]) {
        for chunk in values.chunks(1024) {
            self.buf.clear();
            self.buf
                .extend(chunk.iter().flat_map(|v| v.to_bits().to_le_bytes()));
            self.hasher.update(&self.buf);
        }
    }

    /// The digest so far, 32 hexadecimal digits (the 128 bits, most significant first).
    pub fn hex(&self) -> String {
        format!("{:032x}", self.hasher.digest128())
    }
}

impl Sink for TraceDigest {
    fn round(&mut self, view: &RoundView<'_>) {
        self.feed(view.estimates, view.regular);
    }
}

/// Which rounds a trace keeps in memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Retain {
    /// Every round (the default: a library user's or a test's trace).
    All,
    /// Every `stride`-th round and the latest one, so that memory is bounded by
    /// `rounds / stride` whatever the run's length: what the verdict (the last round) and the
    /// plots (a sample of rounds) need, while a [`RoundHook`] streams every round to disk.
    Every(u64),
}

/// Called after every recorded round with the trace, whose latest round is that round: a
/// driver streams each round's rows to disk from here, so that a trace that keeps only some
/// rounds ([`Retain::Every`]) loses nothing. (The hook does the IO; the trace stays pure.)
pub trait RoundHook: Send {
    fn recorded(&mut self, trace: &ErrorTrace, view: &RoundView<'_>);
}

/// When the estimates settled and how far they strayed ([`ErrorTrace::with_settling`]),
/// over the nodes regular in each round (a dead node's rounds after its death do not count).
#[derive(Clone, Debug, PartialEq)]
pub struct Settling {
    tol: f64,
    /// The last round in which some regular node was outside the tolerance on some mode
    /// (relative modal error at least `tol`, or NaN), as the verdict judges the last one.
    pub last_outside: Option<u64>,
    /// The largest relative modal error (the verdict's measure) of any regular node, mode
    /// and round, with where: `(error, round, node, mode)`; a NaN error is kept (the first
    /// one). Relative, so that it compares across plants and rounds: an unstable mode's
    /// absolute error grows with the state however well it is tracked, and an estimate of
    /// 0 has a relative error of at most 1, so above 1 an attack pushed the estimates away.
    pub peak: Option<(f64, u64, usize, usize)>,
}

impl Settling {
    /// The first round from which every regular node stayed within the tolerance on every
    /// mode through the last round recorded: 0 if always, `None` if not even in the last
    /// round (`rounds` recorded).
    pub fn settled_from(&self, rounds: u64) -> Option<u64> {
        match self.last_outside {
            None => Some(0),
            Some(k) if k + 1 < rounds => Some(k + 1),
            Some(_) => None,
        }
    }
}

/// Theorem 1's `beta` of one mode, accumulated round by round ([`ErrorTrace::with_theorem1`]).
#[derive(Clone, Debug)]
struct BetaAcc {
    mode: usize,
    sources: Vec<usize>,
    gamma: f64,
    beta: f64,
}

impl BetaAcc {
    /// One per mode of `design` with a regular source: `gamma` is the largest observer
    /// spectral radius among those sources (at least `1e-3`), `beta` starts at 0.
    fn of(design: &Design, nodes: usize) -> Vec<Self> {
        design
            .medags
            .iter()
            .filter_map(|medag| {
                let sources: Vec<usize> = (0..nodes)
                    .filter(|&i| medag.level[i] == Some(0) && design.regular[i])
                    .collect();
                (!sources.is_empty()).then(|| BetaAcc {
                    mode: medag.mode,
                    gamma: sources
                        .iter()
                        .map(|&l| design.plans[l].observer.spectral_radius)
                        .fold(1e-3_f64, f64::max),
                    sources,
                    beta: 0.0,
                })
            })
            .collect()
    }
}

impl ErrorTrace {
    /// One round of [`Settling`]: the round just recorded is the latest slot.
    fn settle(&self, st: &mut Settling, view: &RoundView<'_>) {
        let k = view.round;
        let modes = self.modes();
        let Some(slot) = self.slot(k) else {
            return;
        };
        let scales: Vec<f64> = (0..modes).map(|j| self.mode_scale(k, j, st.tol)).collect();
        // The round's signed modal errors, node by node (what `modal_error` reads one by one).
        let errs = &self.modal_err[slot * self.nodes * modes..(slot + 1) * self.nodes * modes];
        let mut outside = false;
        for i in (0..self.nodes).filter(|&i| view.regular.get(i).copied().unwrap_or(false)) {
            for (j, scale) in scales.iter().enumerate() {
                let rel = errs[i * modes + j].abs() / scale;
                // NaN is outside.
                outside |= rel >= st.tol || rel.is_nan();
                let higher = match st.peak {
                    None => true,
                    Some((p, ..)) => !p.is_nan() && (rel.is_nan() || rel > p),
                };
                if higher {
                    st.peak = Some((rel, k, i, j));
                }
            }
        }
        if outside {
            st.last_outside = Some(k);
        }
    }
}

/// Records every node's errors in the rounds it keeps ([`Retain`]; flat, `nodes` per kept
/// round, indexed by *slot*: with [`Retain::All`] the slot of round `k` is `k`), and the
/// digest of every round.
pub struct ErrorTrace {
    modal: Modal,
    /// `V^-1` row by row, and room for one node's error vector ([`state_error_abs`]).
    v_inv_rows: Vec<f64>,
    /// Every mode's rounding floor, as a function of the round's state.
    floors: RoundingFloors,
    /// Every mode's floor per slot as the verdict judges with ([`RoundingFloors::observed`]).
    floor_seen: Vec<f64>,
    err: Vec<f64>,
    err_lanes: Vec<[f64; LANES]>,
    /// Whether the whole-state errors are recorded ([`ErrorTrace::without_state_errors`]).
    state_errors: bool,
    pub nodes: usize,
    pub abs: Vec<f64>,
    pub rel: Vec<f64>,
    /// Every node's modal error `zhat_i^(j)[k] - z^(j)[k]` (signed), per slot, node and mode.
    pub modal_err: Vec<f64>,
    /// `|x[k]|` per slot.
    pub state_norm: Vec<f64>,
    /// `z[k]` per slot (`n` values each).
    pub modal_state: Vec<f64>,
    /// `x[k]` and every node's `zhat_i[k]` per slot, only when asked for
    /// ([`ErrorTrace::keep_estimates`]).
    pub states: Option<(Vec<f64>, Vec<f64>)>,
    pub digest: TraceDigest,
    /// Rounds recorded (kept or not).
    pub rounds: u64,
    retain: Retain,
    /// The round of every slot, with [`Retain::Every`].
    kept: Vec<u64>,
    betas: Option<Vec<BetaAcc>>,
    settling: Option<Settling>,
    mse: Option<SteadyMse>,
    hook: Option<Box<dyn RoundHook>>,
    /// Per node, the rounds in which the round's view did not count it regular, as
    /// inclusive intervals in order (an adversary's one interval, a dead node's from its
    /// death, a deadline run's missing reports): [`ErrorTrace::observed`].
    unobserved: Vec<Vec<(u64, u64)>>,
}

/// The mean-square modal error per node and mode over the rounds from `from` on, and the
/// centralized Kalman filter's beside it, accumulated round by round
/// ([`ErrorTrace::with_steady_mse`]): the measure of a noisy run, where errors do not go to 0.
#[derive(Clone, Debug)]
pub struct SteadyMse {
    /// The first round counted.
    pub from: u64,
    /// Rounds counted.
    pub rounds: u64,
    /// `sum e_ij^2` per node and mode (`nodes x n`, flat).
    sums: Vec<f64>,
    /// The centralized filter over the regular nodes' measurements, and its `sum e_j^2`.
    yardstick: Option<Yardstick>,
}

#[derive(Clone, Debug)]
struct Yardstick {
    filter: crate::kalman::Centralized,
    system: crate::model::System,
    seed: u64,
    sums: Vec<f64>,
    y: Vec<Vec<f64>>,
}

impl SteadyMse {
    /// Node `i`'s mean-square error of mode `j` (NaN before `from`).
    pub fn node(&self, i: usize, j: usize, n: usize) -> f64 {
        self.sums[i * n + j] / self.rounds as f64
    }
    /// The centralized filter's mean-square error of mode `j`, measured, and its Riccati
    /// prediction (`None` without a filter).
    pub fn centralized(&self, j: usize) -> Option<(f64, f64)> {
        let y = self.yardstick.as_ref()?;
        Some((y.sums[j] / self.rounds as f64, y.filter.predicted_mse()[j]))
    }
}

impl std::fmt::Debug for ErrorTrace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ErrorTrace")
            .field("nodes", &self.nodes)
            .field("rounds", &self.rounds)
            .field("retain", &self.retain)
            .field("kept_rounds", &self.slots())
            .field("hook", &self.hook.is_some())
            .finish_non_exhaustive()
    }
}

impl ErrorTrace {
    /// The trace of a run of `sc` with `design`: its modes, its nodes, and the rounding
    /// floors of its observers ([`RoundingFloors::with_observers`]), what `simulate`, `run`
    /// and `sweep` judge with.
    pub fn new(sc: &crate::sim::Scenario, design: &Design) -> Self {
        Self::of_modal(sc.system.modal().clone(), sc.graph.len()).with_observers(design)
    }
    /// A trace of a system's modes alone, with no design: its rounding floors are `V`'s
    /// rows only, lower than a run's ([`ErrorTrace::new`]), so the observers' rounding of a
    /// mode measured through a faster one reads as error. For traces of hand-made systems;
    /// [`ErrorTrace::with_observers`] adds a design's floors.
    pub fn of_modal(modal: Modal, nodes: usize) -> Self {
        let n = modal.lambdas.len();
        let v_inv_rows = (0..n * n).map(|i| modal.v_inv[(i / n, i % n)]).collect();
        let floors = RoundingFloors::new(&modal);
        Self {
            modal,
            v_inv_rows,
            floors,
            floor_seen: Vec::new(),
            err: vec![0.0; n],
            err_lanes: vec![[0.0; LANES]; n],
            state_errors: true,
            nodes,
            abs: Vec::new(),
            rel: Vec::new(),
            modal_err: Vec::new(),
            state_norm: Vec::new(),
            modal_state: Vec::new(),
            states: None,
            digest: TraceDigest::new(),
            rounds: 0,
            retain: Retain::All,
            kept: Vec::new(),
            betas: None,
            settling: None,
            mse: None,
            hook: None,
            unobserved: vec![Vec::new(); nodes],
        }
    }
    /// Keeps only the rounds `retain` says (the digest still covers every round).
    pub fn retain(mut self, retain: Retain) -> Self {
        self.retain = match retain {
            Retain::Every(0) => Retain::Every(1),
            r => r,
        };
        self
    }
    /// Leaves the whole-state errors out (`abs`, `rel`; [`ErrorTrace::round_errors`] is then
    /// empty): no verdict rests on them, and a sweep, which asks for none, spent a tenth of
    /// its time computing them.
    pub fn without_state_errors(mut self) -> Self {
        self.state_errors = false;
        self
    }
    /// Adds the observers' rounding to every mode's rounding floor
    /// ([`RoundingFloors::with_observers`]): what `simulate`, `run` and `sweep` judge with.
    pub fn with_observers(mut self, design: &Design) -> Self {
        self.floors = self.floors.with_observers(design);
        self
    }
    /// Calls `hook` after every recorded round.
    pub fn with_hook(mut self, hook: Box<dyn RoundHook>) -> Self {
        self.hook = Some(hook);
        self
    }
    /// Follows, round by round, when the regular nodes' estimates settled within `tol` and
    /// the largest relative modal error of the run ([`ErrorTrace::settling`]): every round's
    /// verdict, which the kept rounds alone cannot give.
    pub fn with_settling(mut self, tol: f64) -> Self {
        self.settling = Some(Settling {
            tol,
            last_outside: None,
            peak: None,
        });
        self
    }
    /// What [`with_settling`](Self::with_settling) followed, if asked for.
    pub fn settling(&self) -> Option<&Settling> {
        self.settling.as_ref()
    }
    /// Accumulates Theorem 1's `beta` of every mode of `design` round by round, so that
    /// [`ErrorTrace::theorem1`] covers every round even when only some are kept.
    pub fn with_theorem1(mut self, design: &Design) -> Self {
        self.betas = Some(BetaAcc::of(design, self.nodes));
        self
    }
    /// Accumulates the mean-square modal error of every node and mode from round `from` on
    /// and, for a noisy plant, runs the centralized Kalman filter over the measurements of
    /// the nodes `design` marks regular beside it, with the same noise draws (`seed`) as the
    /// plant ([`SteadyMse`]). The filter is left out when it cannot be designed (an unstable
    /// mode no regular node detects).
    pub fn with_steady_mse(self, sc: &crate::sim::Scenario, design: &Design, from: u64) -> Self {
        let filter = Self::yardstick(sc, design);
        self.with_steady_mse_filter(sc, from, filter)
    }
    /// The centralized Kalman filter [`ErrorTrace::with_steady_mse`] runs beside a noisy
    /// run, freshly designed (`None` without noise, or when it cannot be designed). It does
    /// not depend on the seed: a sweep designs it once per point.
    pub fn yardstick(
        sc: &crate::sim::Scenario,
        design: &Design,
    ) -> Option<crate::kalman::Centralized> {
        let noise = sc.system.noise()?;
        let nodes = sc.graph.len();
        let c: Vec<nalgebra::DMatrix<f64>> = (0..nodes).map(|i| sc.system.c(i).clone()).collect();
        let regular: Vec<usize> = (0..nodes).filter(|&i| design.regular[i]).collect();
        crate::kalman::Centralized::new(sc.system.modal(), &c, noise, regular).ok()
    }
    /// [`ErrorTrace::with_steady_mse`] with its filter given ([`ErrorTrace::yardstick`] of
    /// the same scenario and design, as designed, before any step).
    pub fn with_steady_mse_filter(
        mut self,
        sc: &crate::sim::Scenario,
        from: u64,
        filter: Option<crate::kalman::Centralized>,
    ) -> Self {
        let n = self.modal.lambdas.len();
        let yardstick = sc.system.noise().and(filter).map(|filter| Yardstick {
            filter,
            y: (0..self.nodes)
                .map(|i| Vec::with_capacity(sc.system.c(i).nrows()))
                .collect(),
            system: sc.system.clone(),
            seed: sc.seed,
            sums: vec![0.0; n],
        });
        self.mse = Some(SteadyMse {
            from,
            rounds: 0,
            sums: vec![0.0; self.nodes * n],
            yardstick,
        });
        self
    }
    /// The steady-state mean-square errors, if asked for.
    pub fn steady_mse(&self) -> Option<&SteadyMse> {
        self.mse.as_ref()
    }
    /// The number of kept rounds.
    pub fn slots(&self) -> usize {
        self.state_norm.len()
    }
    /// The slot of round `k`, if it is kept.
    pub fn slot(&self, k: u64) -> Option<usize> {
        match self.retain {
            Retain::All => (k < self.rounds).then_some(k as usize),
            // The last round kept first: the recorder's rows ask for it, several times per
            // node and round.
            Retain::Every(_) => match self.kept.last() {
                Some(&last) if last == k => Some(self.kept.len() - 1),
                _ => self.kept.binary_search(&k).ok(),
            },
        }
    }
    /// Whether node `i`'s estimate of round `k` is the node's own as a regular node: the
    /// round's view counted it regular (a deadline run records a report that missed its
    /// deadline as missing, zeros in its place, and the node as not regular in that round;
    /// an adversary is never observed, a dead node not after its death).
    pub fn observed(&self, k: u64, i: usize) -> bool {
        let Some(gaps) = self.unobserved.get(i) else {
            return false;
        };
        // The last interval starting at or before k.
        let at = gaps.partition_point(|&(a, _)| a <= k);
        at == 0 || gaps[at - 1].1 < k
    }
    /// The rounds kept, in order.
    pub fn kept_rounds(&self) -> Vec<u64> {
        match self.retain {
            Retain::All => (0..self.rounds).collect(),
            Retain::Every(_) => self.kept.clone(),
        }
    }
    /// The bytes a trace keeps per round: what the memory of a run (in `simulate` and in
    /// `run`'s orchestrator) grows by with every round, `nodes (n + 2) + 2 n + 1` numbers
    /// (the errors, the modal state and the floors judged with), and `n (nodes + 1)` more
    /// with [`ErrorTrace::keep_estimates`].
    pub fn bytes_per_round(nodes: usize, modes: usize, keep_estimates: bool) -> u64 {
        let (nodes, n) = (nodes as u64, modes as u64);
        let numbers =
            nodes * (n + 2) + 2 * n + 1 + if keep_estimates { n * (nodes + 1) } else { 0 };
        numbers * std::mem::size_of::<f64>() as u64
    }
    /// The bytes of the per-round records kept so far (their lengths, not capacities).
    pub fn recorded_bytes(&self) -> u64 {
        let states = self
            .states
            .as_ref()
            .map_or(0, |(xs, zs)| xs.len() + zs.len());
        let numbers = self.abs.len()
            + self.rel.len()
            + self.modal_err.len()
            + self.state_norm.len()
            + self.modal_state.len()
            + self.floor_seen.len()
            + states;
        (numbers * std::mem::size_of::<f64>()) as u64
    }
    /// Errors of round `k`: `(abs, rel)` slices with one entry per node.
    /// Empty when round `k` is not kept, or the trace is
    /// [`without_state_errors`](ErrorTrace::without_state_errors).
    pub fn round_errors(&self, k: u64) -> (&[f64], &[f64]) {
        let Some(s) = self.slot(k).filter(|_| self.state_errors) else {
            return (&[], &[]);
        };
        let a = s * self.nodes;
        (&self.abs[a..a + self.nodes], &self.rel[a..a + self.nodes])
    }
    /// Also records `x[k]` and every `zhat_i[k]` (for `estimates.csv`).
    pub fn keep_estimates(mut self) -> Self {
        self.states = Some((Vec::new(), Vec::new()));
        self
    }
    /// The modal decomposition the errors are measured in.
    pub fn modal(&self) -> &Modal {
        &self.modal
    }
    /// The number of modes (the state dimension).
    pub fn modes(&self) -> usize {
        self.modal.lambdas.len()
    }
    /// `|zhat_i^(j)[k] - z^(j)[k]|`.
    pub fn modal_error(&self, k: u64, node: usize, mode: usize) -> f64 {
        self.signed_modal_error(k, node, mode).abs()
    }
    /// `zhat_i^(j)[k] - z^(j)[k]` (NaN when round `k` is not kept).
    pub fn signed_modal_error(&self, k: u64, node: usize, mode: usize) -> f64 {
        let n = self.modal.lambdas.len();
        self.slot(k).map_or(f64::NAN, |s| {
            self.modal_err[(s * self.nodes + node) * n + mode]
        })
    }
    /// The normaliser `d_j[k]` of the module doc.
    pub fn mode_scale(&self, k: u64, mode: usize, tol: f64) -> f64 {
        let Some(s) = self.slot(k) else {
            return f64::NAN;
        };
        let floor = self.seen_floors(s).get(mode).copied().unwrap_or(f64::NAN);
        mode_scale(self.modal_state(k, mode), floor, tol)
    }
    /// The floor the fits of Theorem 1's `beta` and the mean-square errors leave out errors
    /// at: mode `j`'s rounding floor, at least `ROUNDING_FLOOR sum_l |V_jl|` (a state below 1
    /// in size is rounded as one of size 1), and for a complex pair at `at` the 2-norm of its
    /// two coordinates' floors. NaN when round `k` is not kept.
    pub fn error_floor(&self, k: u64, mode: usize) -> f64 {
        match self.slot(k) {
            Some(s) => self.error_floor_of(&self.floors_of_slot(s), mode),
            None => f64::NAN,
        }
    }
    /// [`error_floor`](Self::error_floor) from a round's `floors_of_slot`.
    fn error_floor_of(&self, floors: &[f64], mode: usize) -> f64 {
        let n = self.modes();
        let one = |j: usize| floors[j].max(self.floors.unit(j));
        match self.pair_at(mode) {
            Some(at) if at + 1 < n => one(at).hypot(one(at + 1)),
            _ if mode < n => one(mode),
            _ => f64::NAN,
        }
    }
    /// The floors a slot is judged with ([`RoundingFloors::observed`]).
    fn seen_floors(&self, s: usize) -> &[f64] {
        let n = self.modes();
        &self.floor_seen[s * n..(s + 1) * n]
    }
    /// [`RoundingFloors::at`] of a slot: the bound that the fits of Theorem 1's `beta` and
    /// the mean-square errors leave out errors under.
    fn floors_of_slot(&self, s: usize) -> Vec<f64> {
        let n = self.modes();
        let z = &self.modal_state[s * n..(s + 1) * n];
        let x: Vec<f64> = self
            .v_inv_rows
            .chunks_exact(n.max(1))
            .map(|row| row.iter().zip(z).map(|(a, b)| a * b).sum::<f64>())
            .collect();
        self.floors.at(&x, z)
    }
    /// `|e_ij[k]| / d_j[k]`: below `tol` when mode `j` of node `i` has converged.
    pub fn mode_rel_error(&self, k: u64, node: usize, mode: usize, tol: f64) -> f64 {
        self.modal_error(k, node, mode) / self.mode_scale(k, mode, tol)
    }
    /// The largest relative modal error of a node at round `k`, and its mode.
    pub fn worst_mode(&self, k: u64, node: usize, tol: f64) -> (usize, f64) {
        let mut worst = (0, 0.0_f64);
        for j in 0..self.modes() {
            let e = self.mode_rel_error(k, node, j, tol);
            if e.is_nan() {
                return (j, f64::NAN);
            }
            if e > worst.1 {
                worst = (j, e);
            }
        }
        worst
    }
    /// [`worst_mode`](Self::worst_mode)`(k, i, tol).1` of every node `i`, into `out`: the
    /// round looked up and each mode's normaliser computed once, not per node and mode (the
    /// same bits; the plot and the rows ask for every node of a round).
    pub fn worst_mode_errors(&self, k: u64, tol: f64, out: &mut Vec<f64>) {
        out.clear();
        let n = self.modes();
        if n == 0 {
            out.resize(self.nodes, 0.0);
            return;
        }
        let Some(s) = self.slot(k) else {
            out.resize(self.nodes, f64::NAN);
            return;
        };
        let scales: Vec<f64> = self.modal_state[s * n..(s + 1) * n]
            .iter()
            .zip(self.seen_floors(s))
            .map(|(&z, &floor)| mode_scale(z, floor, tol))
            .collect();
        let errors = &self.modal_err[s * self.nodes * n..(s + 1) * self.nodes * n];
        out.extend(errors.chunks_exact(n).map(|e| {
            let mut worst = 0.0_f64;
            for (e, d) in e.iter().zip(scales.iter()) {
                let r = e.abs() / d;
                if r.is_nan() {
                    return f64::NAN;
                }
                if r > worst {
                    worst = r;
                }
            }
            worst
        }));
    }
    /// The verdict at the last recorded round over the nodes marked `regular`.
    pub fn verdict(&self, regular: &[bool], tol: f64) -> Verdict {
        if self.rounds == 0 {
            return Verdict {
                converged: false,
                max_mode_error: f64::NAN,
                worst: None,
                max_mode_abs_error: f64::NAN,
                at_floor: 0,
                swamped: 0,
                pairs: 0,
            };
        }
        let k = self.rounds - 1;
        let (mut max_rel, mut worst, mut max_abs) = (0.0_f64, None, 0.0_f64);
        let mut nan = false;
        let (mut at_floor, mut swamped_pairs, mut pairs) = (0, 0, 0);
        let floors = self.slot(k).map(|s| self.seen_floors(s));
        for i in (0..self.nodes).filter(|&i| regular.get(i).copied().unwrap_or(false)) {
            for j in 0..self.modes() {
                let rel = self.mode_rel_error(k, i, j, tol);
                let abs = self.modal_error(k, i, j);
                pairs += 1;
                let z = self.modal_state(k, j);
                let outside = abs >= tol * mode_scale(z, 0.0, tol);
                if rel < tol && outside {
                    at_floor += 1;
                }
                let floor = floors.as_ref().map_or(f64::NAN, |f| f[j]);
                if outside && swamped(z, floor) && floor.is_finite() {
                    swamped_pairs += 1;
                }
                // A NaN error must show, not vanish in max().
                if rel.is_nan() {
                    if !nan {
                        worst = Some((i, j));
                    }
                    nan = true;
                } else if !nan && (worst.is_none() || rel > max_rel) {
                    max_rel = rel;
                    worst = Some((i, j));
                }
                max_abs = if abs.is_nan() || max_abs.is_nan() {
                    f64::NAN
                } else {
                    max_abs.max(abs)
                };
            }
        }
        if nan {
            max_rel = f64::NAN;
        }
        Verdict {
            converged: max_rel < tol,
            max_mode_error: max_rel,
            worst,
            max_mode_abs_error: max_abs,
            at_floor,
            swamped: swamped_pairs,
            pairs,
        }
    }
    /// `z^(j)[k]`.
    pub fn modal_state(&self, k: u64, mode: usize) -> f64 {
        let n = self.modal.lambdas.len();
        self.slot(k)
            .map_or(f64::NAN, |s| self.modal_state[s * n + mode])
    }
    /// `|x[k]|` (NaN when round `k` is not kept).
    pub fn state_norm_at(&self, k: u64) -> f64 {
        self.slot(k).map_or(f64::NAN, |s| self.state_norm[s])
    }
    /// `x[k]` and every node's `zhat_i[k]` (`n` values each), when kept.
    pub fn estimates_at(&self, k: u64) -> Option<(&[f64], &[f64])> {
        let (xs, zs) = self.states.as_ref()?;
        let s = self.slot(k)?;
        let n = self.modal.lambdas.len();
        Some((
            &xs[s * n..(s + 1) * n],
            &zs[s * self.nodes * n..(s + 1) * self.nodes * n],
        ))
    }
    /// The last round's errors.
    pub fn final_errors(&self) -> (&[f64], &[f64]) {
        if self.rounds == 0 {
            return (&[], &[]);
        }
        self.round_errors(self.rounds - 1)
    }
}

/// The rounding slack of [`ErrorTrace::theorem1_check`] for a node at level `q` of a mode
/// whose rounding floor is `floor`: `(q + 1) (c |lambda|^(T+1))^q floor`, `c = sqrt(2)` for
/// a complex pair, else 1.
pub fn rounding_slack(th: &Theorem1, q: u64, floor: f64) -> f64 {
    let c = if th.pair {
        std::f64::consts::SQRT_2
    } else {
        1.0
    };
    let per_level = c * th.lambda.abs().powi((th.t + 1) as i32);
    (q + 1) as f64 * per_level.powi(q as i32) * floor
}

/// Theorem 1's rate bound measured against a run, for one mode of `Omega_U`
/// ([`ErrorTrace::theorem1_check`]).
#[derive(Clone, Copy, Debug)]
pub struct RateCheck {
    pub mode: usize,
    /// The bound's constants, estimated from the run ([`ErrorTrace::theorem1`]).
    pub constants: Theorem1,
    /// The deepest level of the mode's MEDAG.
    pub depth: usize,
    /// The (node, round) pairs compared: a regular node at level `q >= 1`, a kept round `k
    /// >= (T+1) q`, and a bound at least 1,000 times its rounding slack.
    pub checked: u64,
    /// Of them, those whose error is above the bound plus the slack (or NaN).
    pub violations: u64,
    /// The first of them: the earliest round, then the lowest node.
    pub first_violation: Option<RateViolation>,
    /// The pairs left out because the bound is within 1,000 times its rounding slack.
    pub at_floor: u64,
    /// The pairs left out because the round's view did not have the node's estimate
    /// ([`ErrorTrace::observed`]: a deadline run's report that missed its deadline).
    pub unobserved: u64,
    /// The smallest `bound / error` over the compared pairs whose error is above 1,000 times
    /// the rounding floor: how tight the bound is (`None`: no error that large).
    pub tightest: Option<f64>,
}

/// The verdict of a run's [`RateCheck`]s: every compared triple under its bound (`true`),
/// some above it (`false`), or none compared (`None`).
pub fn rate_holds(checks: &[RateCheck]) -> Option<bool> {
    let checked: u64 = checks.iter().map(|c| c.checked).sum();
    (checked > 0).then(|| checks.iter().all(|c| c.violations == 0))
}

/// A (node, round) pair whose error is above Theorem 1's bound.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateViolation {
    pub node: usize,
    pub round: u64,
    /// The node's level in the mode's MEDAG.
    pub level: usize,
    pub error: f64,
    pub bound: f64,
}

impl ErrorTrace {
    /// The constants of eq. (conv_rate) of Theorem 1 for every mode of `Omega_U`, estimated
    /// from this run, for a window (or delay bound) `t`: `gamma` is the largest observer
    /// spectral radius among the mode's regular sources (at least `1e-3`); `beta` the smallest
    /// constant with `|e_l^(j)[k]| <= beta gamma^k` for every regular source `l`, over the
    /// rounds where that error is above the rounding floor of `z_j = V_j x`
    /// ([`ErrorTrace::error_floor`]: the rounding scales with the terms of `V_j x`, not with
    /// `z_j`, so a floor of `1e-13 |z_j|` let rounding noise inflate `beta` by up to 15
    /// orders of magnitude when another mode dominates).
    /// A mode without a regular source is left out.
    /// With [`ErrorTrace::with_theorem1`], `beta` was accumulated over every round as it was
    /// recorded; otherwise it is computed from the kept rounds (every round with
    /// [`Retain::All`]). The two agree (a test).
    pub fn theorem1(&self, design: &Design, f: u64, t: u64) -> Vec<(usize, Theorem1)> {
        let accs = match &self.betas {
            Some(a) => a.clone(),
            None => {
                let mut accs = BetaAcc::of(design, self.nodes);
                for k in self.kept_rounds() {
                    self.accumulate(&mut accs, k);
                }
                accs
            }
        };
        accs.into_iter()
            .filter(|a| a.beta > 0.0 && a.beta.is_finite())
            .map(|a| {
                (
                    a.mode,
                    Theorem1 {
                        beta: a.beta,
                        gamma: a.gamma,
                        lambda: self.modal.modulus(a.mode),
                        pair: self.pair_at(a.mode).is_some(),
                        nodes: self.nodes as u64,
                        f,
                        t,
                    },
                )
            })
            .collect()
    }

    /// Theorem 1 against this run: for every mode of `constants` (from
    /// [`ErrorTrace::theorem1`]) and every kept round `k`, each regular node `i` at level `q
    /// >= 1` of the mode's MEDAG has `|e_i^(j)[k]| <= bound(q, k)` (a complex pair: the 2-norm
    /// of its two coordinates' errors, checked once per pair, on its first coordinate), up to
    /// a rounding slack `(q + 1) (c |lambda|^(T+1))^q r` with `r` the mode's rounding floor
    /// ([`ErrorTrace::error_floor`]) and `c` 1, or `sqrt(2)` for a pair: each level's value
    /// is a convex combination of lower levels' values rescaled by at most
    /// `|lambda|^(T+1)`, so a source's rounding reaches level `q` that much larger, and
    /// each level adds its own (the weights sum to 1: the bound's `N - (2f+1)` is a
    /// triangle inequality over them, which rounding does not need, and which made deep
    /// levels of large networks unable to fail). Pairs whose bound is under 1,000 times that
    /// slack, or not finite, are left out and counted in [`RateCheck::at_floor`]: there
    /// rounding, not the theorem, decides. A NaN error is a violation whatever the bound. The
    /// theorem is about a noise-free plant, SW-LFSE (or the median) and a channel of window
    /// `T`; the caller decides whether it applies. `judged`: the nodes to check (the
    /// regular ones, `design.regular`, less any a runtime lost).
    pub fn theorem1_check(
        &self,
        design: &Design,
        constants: &[(usize, Theorem1)],
        judged: &[bool],
    ) -> Vec<RateCheck> {
        let mut checks: Vec<RateCheck> = design
            .medags
            .iter()
            .filter_map(|m| {
                let &(_, th) = constants.iter().find(|(j, _)| *j == m.mode)?;
                // A pair once, on its first coordinate (the second's MEDAG is the same).
                if th.pair && self.pair_at(m.mode).is_some_and(|at| at != m.mode) {
                    return None;
                }
                Some(RateCheck {
                    mode: m.mode,
                    constants: th,
                    depth: m.depth(),
                    checked: 0,
                    violations: 0,
                    first_violation: None,
                    at_floor: 0,
                    unobserved: 0,
                    tightest: None,
                })
            })
            .collect();
        let levels: Vec<Vec<(usize, u64)>> = checks
            .iter()
            .map(|c| {
                let Some(m) = design.medags.iter().find(|m| m.mode == c.mode) else {
                    return Vec::new();
                };
                (0..self.nodes.min(m.level.len()))
                    .filter(|&i| judged.get(i).copied().unwrap_or(false))
                    .filter_map(|i| Some((i, m.level[i]? as u64)))
                    .filter(|&(_, q)| q >= 1)
                    .collect()
            })
            .collect();
        for k in self.kept_rounds() {
            let Some(s) = self.slot(k) else {
                continue;
            };
            let floors = self.floors_of_slot(s);
            for (c, nodes) in checks.iter_mut().zip(&levels) {
                let th = c.constants;
                let floor = self.error_floor_of(&floors, c.mode);
                for &(i, q) in nodes {
                    let Some(bound) = th.bound(q, k) else {
                        continue;
                    };
                    if !self.observed(k, i) {
                        c.unobserved += 1;
                        continue;
                    }
                    let slack = rounding_slack(&th, q, floor);
                    let e = self.block_error(k, i, c.mode);
                    // (A NaN slack, or a bound past f64: not compared; a NaN error always.)
                    let decidable = bound.is_finite() && bound >= 1e3 * slack;
                    if !decidable && !e.is_nan() {
                        c.at_floor += 1;
                        continue;
                    }
                    c.checked += 1;
                    // (A NaN error is no error under the bound.)
                    let under = e <= bound + slack;
                    if !under {
                        c.violations += 1;
                        if c.first_violation.is_none() {
                            c.first_violation = Some(RateViolation {
                                node: i,
                                round: k,
                                level: q as usize,
                                error: e,
                                bound,
                            });
                        }
                    }
                    if e > 1e3 * floor {
                        let r = bound / e;
                        c.tightest = Some(c.tightest.map_or(r, |t| t.min(r)));
                    }
                }
            }
        }
        checks
    }

    /// `|e_node^(mode)[k]|`, or for a mode of a complex pair the 2-norm of its two
    /// coordinates' errors: what Theorem 1's `beta` is fitted on and its bound holds for.
    pub fn block_error(&self, k: u64, node: usize, mode: usize) -> f64 {
        match self.pair_at(mode) {
            Some(at) => self
                .modal_error(k, node, at)
                .hypot(self.modal_error(k, node, at + 1)),
            None => self.modal_error(k, node, mode),
        }
    }

    /// The first coordinate of `mode`'s block when it is a complex pair.
    fn pair_at(&self, mode: usize) -> Option<usize> {
        match self.modal.block_of(mode) {
            Some(&crate::realform::Block::Pair { at, .. }) => Some(at),
            _ => None,
        }
    }

    /// Folds kept round `k` into the `beta` accumulators.
    fn accumulate(&self, accs: &mut [BetaAcc], k: u64) {
        let Some(s) = self.slot(k) else {
            return;
        };
        // The round's floors once, for every mode's fit.
        let floors = self.floors_of_slot(s);
        for a in accs.iter_mut() {
            let floor = self.error_floor_of(&floors, a.mode);
            for &l in &a.sources {
                // A source without its report this round: nothing of it to fit.
                if !self.observed(k, l) {
                    continue;
                }
                let e = self.block_error(k, l, a.mode);
                if e > floor {
                    a.beta = a.beta.max(e / a.gamma.powi(k as i32));
                }
            }
        }
    }
}

impl Sink for ErrorTrace {
    fn round(&mut self, view: &RoundView<'_>) {
        let n = view.x.len();
        // With Retain::Every, a latest round kept only for being the latest gives way.
        if let (Retain::Every(stride), Some(&last)) = (self.retain, self.kept.last()) {
            if !last.is_multiple_of(stride) {
                self.kept.pop();
                let slots = self.kept.len();
                self.abs.truncate(slots * self.nodes);
                self.rel.truncate(slots * self.nodes);
                self.modal_err.truncate(slots * self.nodes * n);
                self.state_norm.truncate(slots);
                self.modal_state.truncate(slots * n);
                self.floor_seen.truncate(slots * n);
                if let Some((xs, zs)) = &mut self.states {
                    xs.truncate(slots * n);
                    zs.truncate(slots * self.nodes * n);
                }
            }
        }
        if self.state_errors {
            // `state_error` of every node, its set-up and `max(|x|, 1)` once per round.
            let x_scale = norm(view.x).max(1.0);
            let whole = self.nodes / LANES * LANES;
            let (lanes, rest) = view.estimates[..self.nodes * n].split_at(whole * n);
            for zs in lanes.chunks_exact((LANES * n).max(1)) {
                let a = state_error_abs_lanes(&self.v_inv_rows, view.x, zs, &mut self.err_lanes);
                self.abs.extend_from_slice(&a);
                self.rel.extend(a.iter().map(|a| a / x_scale));
            }
            for zhat in rest.chunks_exact(n.max(1)) {
                let a = state_error_abs(&self.v_inv_rows, view.x, zhat, &mut self.err);
                self.abs.push(a);
                self.rel.push(a / x_scale);
            }
        }
        for (zhat, _) in view.estimates.chunks_exact(n.max(1)).zip(0..self.nodes) {
            for (z, zj) in zhat.iter().zip(view.z) {
                self.modal_err.push(z - zj);
            }
        }
        if let Some((xs, zs)) = &mut self.states {
            xs.extend_from_slice(view.x);
            zs.extend_from_slice(&view.estimates[..self.nodes * n]);
        }
        self.state_norm.push(norm(view.x));
        self.modal_state.extend_from_slice(view.z);
        let errors = &self.modal_err[self.modal_err.len() - self.nodes * n..];
        let seen = self.floors.observed(view.x, view.z, errors);
        self.floor_seen.extend_from_slice(&seen);
        self.digest.round(view);
        let k = view.round;
        for (i, gaps) in self.unobserved.iter_mut().enumerate() {
            if view.regular.get(i).copied().unwrap_or(false) {
                continue;
            }
            match gaps.last_mut() {
                Some((_, b)) if b.checked_add(1) == Some(k) => *b = k,
                _ => gaps.push((k, k)),
            }
        }
        if matches!(self.retain, Retain::Every(_)) {
            self.kept.push(view.round);
        }
        self.rounds += 1;
        if let Some(m) = &mut self.mse {
            let k = view.round;
            if let Some(y) = &mut m.yardstick {
                // The filter's estimate of round k, from the measurements up to k - 1.
                if k >= m.from {
                    for j in 0..n {
                        y.sums[j] += (y.filter.zhat[j] - view.z[j]).powi(2);
                    }
                }
                for &i in &y.filter.nodes {
                    crate::sim::measure(&y.system, y.seed, k, i, view.x, &mut y.y[i]);
                }
                let views: Vec<&[f64]> = y.y.iter().map(|v| v.as_slice()).collect();
                y.filter.step(&views);
            }
            if k >= m.from {
                for i in 0..self.nodes {
                    for j in 0..n {
                        let e = view.estimates[i * n + j] - view.z[j];
                        m.sums[i * n + j] += e * e;
                    }
                }
                m.rounds += 1;
            }
        }
        if let Some(mut accs) = self.betas.take() {
            self.accumulate(&mut accs, view.round);
            self.betas = Some(accs);
        }
        if let Some(mut st) = self.settling.take() {
            self.settle(&mut st, view);
            self.settling = Some(st);
        }
        if let Some(mut hook) = self.hook.take() {
            hook.recorded(self, view);
            self.hook = Some(hook);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every coordinate of the state counts: past the 64th, an error of 5 read as 0.
    #[test]
    fn state_error_sees_every_coordinate() {
        let n = 65;
        let a = nalgebra::DMatrix::from_fn(
            n,
            n,
            |r, c| if r == c { 0.5 + r as f64 / 100.0 } else { 0.0 },
        );
        let modal = crate::model::modal_decomposition(&a).unwrap();
        let x = vec![1.0; n];
        // zhat = V x but for the last coordinate, off by 5 in x's coordinates.
        let mut xhat = x.clone();
        xhat[n - 1] += 5.0;
        let zhat: Vec<f64> = (0..n)
            .map(|r| (0..n).map(|c| modal.v[(r, c)] * xhat[c]).sum())
            .collect();
        let (abs, rel) = state_error(&modal, &x, &zhat);
        assert!((abs - 5.0).abs() < 1e-9, "{abs}");
        assert!((rel - 5.0 / (n as f64).sqrt()).abs() < 1e-9, "{rel}");
    }

    /// `worst_mode_errors` is `worst_mode` of every node, bit for bit: kept and dropped
    /// rounds, NaN errors, zero and huge modal states (the rounding floor), tolerance 0.
    /// `state_error` as it was before the trace computed it row by row and four nodes at a
    /// time (a611403): the oracle of the test below.
    fn state_error_as_it_was(modal: &Modal, x: &[f64], zhat: &[f64]) -> (f64, f64) {
        let n = x.len().min(64);
        let mut err = [0.0f64; 64];
        for r in 0..n {
            let mut xhat = 0.0;
            for (c, z) in zhat.iter().enumerate() {
                xhat += modal.v_inv[(r, c)] * z;
            }
            err[r] = xhat - x[r];
        }
        let abs = norm(&err[..n]);
        (abs, abs / norm(x).max(1.0))
    }

    /// The trace's whole-state errors are `state_error`'s of every node, bit for bit (the
    /// trace sets up `V^-1` and `max(|x|, 1)` once per round instead of per node): huge,
    /// tiny, NaN and infinite estimates and states, over a non-diagonal `V`.
    #[test]
    fn the_traces_state_errors_are_state_error_of_every_node() {
        use crate::model::System;
        use nalgebra::{DMatrix, DVector};
        let a = DMatrix::from_row_slice(3, 3, &[1.1, 0.7, 0.0, 0.3, -1.05, 0.1, 0.2, 0.0, 0.5]);
        let c = vec![DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0]); 6];
        let system = System::new(a, c, DVector::from_vec(vec![1.0, -2.0, 0.5])).expect("system");
        // Four nodes side by side, two one at a time.
        let (n, nodes) = (3, 6);
        let mut t = ErrorTrace::of_modal(system.modal().clone(), nodes);
        let mut modal_only =
            ErrorTrace::of_modal(system.modal().clone(), nodes).without_state_errors();
        let mut views = Vec::new();
        // Values of every magnitude, from 1e-300 to 1e150.
        let wild = |k: u64, j: u64| {
            let u = ((k * 31 + j * 17) as f64).sin();
            u * 10f64.powi(((k * 7 + j * 3) % 46) as i32 * 10 - 300)
        };
        for k in 0..200u64 {
            let kf = k as f64;
            let x = [wild(k, 0), -1.0 / (kf + 1.0), wild(k, 1) * 1e-3];
            let x = match k {
                5 => [f64::NAN, 0.0, 1.0],
                20 => [0.0; 3],
                _ => x,
            };
            // NaN and infinite estimates of nodes side by side (1, 0) and alone (5, 4);
            // every error exactly 0 in round 20.
            let estimates: Vec<f64> = (0..nodes * n)
                .map(|i| match (k, i) {
                    (7, 4) | (11, 16) => f64::NAN,
                    (9, 2) | (13, 13) => f64::INFINITY,
                    (20, _) => 0.0,
                    _ => wild(k, i as u64 + 2) + x[i % n] * 0.9,
                })
                .collect();
            let z = [kf, -kf, 0.5];
            let view = RoundView {
                round: k,
                x: &x,
                z: &z,
                estimates: &estimates,
                regular: &[true; 6],
            };
            t.round(&view);
            modal_only.round(&view);
            views.push((x, estimates));
        }
        // Without the whole-state errors: the same modal errors, digest and verdict.
        assert_eq!(modal_only.round_errors(3), (&[][..], &[][..]));
        assert!(modal_only.abs.is_empty() && modal_only.rel.is_empty());
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&modal_only.modal_err), bits(&t.modal_err));
        assert_eq!(modal_only.digest.hex(), t.digest.hex());
        assert_eq!(
            format!("{:?}", modal_only.verdict(&[true; 6], 1e-6)),
            format!("{:?}", t.verdict(&[true; 6], 1e-6))
        );
        let mut nan = 0;
        for (k, (x, estimates)) in views.iter().enumerate() {
            let (abs, rel) = t.round_errors(k as u64);
            for i in 0..nodes {
                let zhat = &estimates[i * n..(i + 1) * n];
                let (a, r) = state_error_as_it_was(t.modal(), x, zhat);
                let now = state_error(t.modal(), x, zhat);
                assert_eq!(
                    (now.0.to_bits(), now.1.to_bits()),
                    (a.to_bits(), r.to_bits())
                );
                assert_eq!(abs[i].to_bits(), a.to_bits(), "round {k}, node {i}");
                assert_eq!(rel[i].to_bits(), r.to_bits(), "round {k}, node {i}");
                nan += usize::from(a.is_nan());
            }
        }
        assert!(nan > 0, "a NaN error among the cases");
    }

    #[test]
    fn worst_mode_errors_are_worst_mode_of_every_node() {
        use crate::model::System;
        use nalgebra::{DMatrix, DVector};
        let a = DMatrix::from_row_slice(3, 3, &[1.1, 0.2, 0.0, 0.0, -1.05, 0.1, 0.0, 0.0, 0.5]);
        let c = vec![DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0]); 5];
        let system = System::new(a, c, DVector::from_vec(vec![1.0, -2.0, 0.5])).expect("system");
        let n = 3;
        let nodes = 5;
        for retain in [Retain::All, Retain::Every(3)] {
            let mut t = ErrorTrace::of_modal(system.modal().clone(), nodes).retain(retain);
            for k in 0..20u64 {
                let kf = k as f64;
                let x = [kf.powi(9) * 1e3, -1.0, 0.0];
                let z = [kf * 0.5, if k % 4 == 0 { 0.0 } else { -kf }, 1e-3 * kf];
                let estimates: Vec<f64> = (0..nodes * n)
                    .map(|i| match (k, i) {
                        (7, 4) => f64::NAN,
                        (9, _) if i % n == 2 => f64::INFINITY,
                        _ => z[i % n] + (i as f64 - 6.0) * 1e-3 * kf,
                    })
                    .collect();
                t.round(&RoundView {
                    round: k,
                    x: &x,
                    z: &z,
                    estimates: &estimates,
                    regular: &[true; 5],
                });
            }
            let mut w = Vec::new();
            for k in 0..22u64 {
                for tol in [1e-6, 0.0, 1e300] {
                    t.worst_mode_errors(k, tol, &mut w);
                    assert_eq!(w.len(), nodes);
                    for (i, got) in w.iter().enumerate() {
                        let want = t.worst_mode(k, i, tol).1;
                        assert_eq!(
                            got.to_bits(),
                            want.to_bits(),
                            "{retain:?}, round {k}, node {i}, tol {tol}"
                        );
                    }
                }
            }
        }
    }

    /// The digest is XXH3-128 of the regular nodes' estimate bytes, round after round, however
    /// the runs cut them: rows of 24 bytes in runs of one and two rows (which do not divide
    /// the hasher's blocks, so blocks end inside rounds), across many blocks, and a digest
    /// taken in the middle (which must leave the rest of the run's digest unchanged).
    #[test]
    fn the_digest_is_xxh3_of_the_regular_rows_in_order() {
        let regular = [true, false, true, true, false, true, true];
        let n = 3;
        let mut d = TraceDigest::new();
        let mut bytes = Vec::new();
        let mut middle = None;
        for round in 0..9000u32 {
            let est: Vec<f64> = (0..regular.len() * n)
                .map(|i| f64::from(round) * 0.5 - i as f64)
                .collect();
            d.feed(&est, &regular);
            for (i, row) in est.chunks(n).enumerate() {
                if regular[i] {
                    row.iter().for_each(|v| bytes.extend(v.to_le_bytes()));
                }
            }
            if round == 4321 {
                middle = Some((
                    d.hex(),
                    format!("{:032x}", xxhash_rust::xxh3::xxh3_128(&bytes)),
                ));
            }
        }
        assert!(bytes.len() > 64 * 1024, "many of the hasher's 1 KiB blocks");
        let (got, want) = middle.expect("round 4321 was fed");
        assert_eq!(got, want, "in the middle of a block");
        assert_eq!(
            d.hex(),
            format!("{:032x}", xxhash_rust::xxh3::xxh3_128(&bytes))
        );
    }

    /// The buffered form (a big-endian machine's) gives the same digest as the values'
    /// memory hashed as it is, here on every machine: values of 1 to 3,000 (more than the
    /// buffer's chunk) at a time.
    #[test]
    fn the_copied_bytes_give_the_same_digest() {
        let values: Vec<f64> = (0..20_000).map(|i| (i as f64).sin() * 1e3).collect();
        let (mut copied, mut direct) = (TraceDigest::new(), TraceDigest::new());
        let (mut at, mut len) = (0, 1);
        while at < values.len() {
            let part = &values[at..(at + len).min(values.len())];
            copied.update_copied(part);
            direct.update(part);
            at += part.len();
            len = len * 7 % 3001 + 1;
        }
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let want = format!("{:032x}", xxhash_rust::xxh3::xxh3_128(&bytes));
        assert_eq!(copied.hex(), want);
        assert_eq!(direct.hex(), want);
    }
}
