//! Per-round errors, the convergence verdict and the trace digest.
//!
//! **Per-mode errors are what a verdict rests on.** The modal error of node `i` on mode `j`
//! at round `k` is `e_ij[k] = zhat_ij[k] - z_j[k]`; its relative form is
//! `|e_ij[k]| / d_j[k]` with the normaliser
//! `d_j[k] = max(|z_j[k]|, 1, ROUNDING_FLOOR ||V||_F |x[k]| / tol)`: below `tol` exactly when
//! the error is within `tol` of `max(|z_j|, 1)` or at the rounding floor of `z = V x`
//! (`ROUNDING_FLOOR ||V||_F |x|`, a few hundred ulps of the state), which no estimator can go
//! below when another mode dominates `|x|`. A run has converged when every regular node is
//! within tolerance on every mode ([`ErrorTrace::verdict`]).
//!
//! The whole-state error `e_i[k] = xhat_i[k] - x[k]`, `xhat_i[k] = V^-1 zhat_i[k]`, and its
//! relative form `|e_i[k]| / max(|x[k]|, 1)` (2-norms) are kept beside it, but are not a
//! verdict: when one mode dominates `|x|`, a node that knows nothing of a slower unstable
//! mode `j` still gets a whole-state relative error of about `(|lambda_j| / rho)^k`.
//!
//! The trace digest is BLAKE3 over, for every round and every regular node in ascending
//! order, the little-endian bits of each component of `zhat_i[k]`: two runs with the same
//! digest computed the same estimates bit for bit.

use crate::model::Modal;
use crate::sim::{Design, RoundView, Sink};
use crate::theory::Theorem1;

/// The rounding floor of `z = V x`, in units of `||V||_F |x|`: an error of a mode at or below
/// `ROUNDING_FLOOR ||V||_F |x|` is indistinguishable from the rounding of the modal
/// coordinates themselves (about `1e-13`, some 500 ulps: the observers' and the consensus'
/// own roundings add to that of `z = V x`).
pub const ROUNDING_FLOOR: f64 = 1e-13;

/// The normaliser of a modal error: `max(|z_j|, 1, ROUNDING_FLOOR ||V||_F |x| / tol)`.
pub fn mode_scale(z_j: f64, x_norm: f64, v_norm: f64, tol: f64) -> f64 {
    let floor = if tol > 0.0 {
        ROUNDING_FLOOR * v_norm * x_norm / tol
    } else {
        0.0
    };
    let d = z_j.abs().max(1.0);
    if floor.is_finite() {
        d.max(floor)
    } else {
        d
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
}

/// `(|e|, |e| / max(|x|, 1))` for one node.
pub fn state_error(modal: &Modal, x: &[f64], zhat: &[f64]) -> (f64, f64) {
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
#[derive(Clone, Debug, Default)]
pub struct TraceDigest {
    hasher: blake3::Hasher,
    buf: Vec<u8>,
}

impl TraceDigest {
    pub fn new() -> Self {
        Self::default()
    }
    /// Feeds one round: `estimates` holds `n` values per node.
    pub fn feed(&mut self, estimates: &[f64], regular: &[bool]) {
        let n = estimates.len() / regular.len().max(1);
        self.buf.clear();
        for (i, &r) in regular.iter().enumerate() {
            if r {
                for v in &estimates[i * n..(i + 1) * n] {
                    self.buf.extend_from_slice(&v.to_bits().to_le_bytes());
                }
            }
        }
        self.hasher.update(&self.buf);
    }
    pub fn hex(&self) -> String {
        self.hasher.finalize().to_hex().to_string()
    }
}

impl Sink for TraceDigest {
    fn round(&mut self, view: &RoundView<'_>) {
        self.feed(view.estimates, view.regular);
    }
}

/// Records every node's errors in every round (flat, `nodes` per round), and the digest.
#[derive(Clone, Debug)]
pub struct ErrorTrace {
    modal: Modal,
    pub nodes: usize,
    pub abs: Vec<f64>,
    pub rel: Vec<f64>,
    /// Every node's modal error `zhat_i^(j)[k] - z^(j)[k]` (signed), per round, node and mode.
    pub modal_err: Vec<f64>,
    /// `|x[k]|` per round.
    pub state_norm: Vec<f64>,
    /// `z[k]` per round (`n` values each).
    pub modal_state: Vec<f64>,
    /// `x[k]` and every node's `zhat_i[k]` per round, only when asked for
    /// ([`ErrorTrace::keep_estimates`]).
    pub states: Option<(Vec<f64>, Vec<f64>)>,
    pub digest: TraceDigest,
    pub rounds: u64,
}

impl ErrorTrace {
    pub fn new(modal: Modal, nodes: usize) -> Self {
        Self {
            modal,
            nodes,
            abs: Vec::new(),
            rel: Vec::new(),
            modal_err: Vec::new(),
            state_norm: Vec::new(),
            modal_state: Vec::new(),
            states: None,
            digest: TraceDigest::new(),
            rounds: 0,
        }
    }
    /// The bytes a trace keeps per round: what the memory of a run (in `simulate` and in
    /// `run`'s orchestrator) grows by with every round, `nodes (n + 2) + n + 1` numbers, and
    /// `n (nodes + 1)` more with [`ErrorTrace::keep_estimates`].
    pub fn bytes_per_round(nodes: usize, modes: usize, keep_estimates: bool) -> u64 {
        let (nodes, n) = (nodes as u64, modes as u64);
        let numbers = nodes * (n + 2) + n + 1 + if keep_estimates { n * (nodes + 1) } else { 0 };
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
            + states;
        (numbers * std::mem::size_of::<f64>()) as u64
    }
    /// Errors of round `k`: `(abs, rel)` slices with one entry per node.
    pub fn round_errors(&self, k: u64) -> (&[f64], &[f64]) {
        let a = k as usize * self.nodes;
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
    /// `zhat_i^(j)[k] - z^(j)[k]`.
    pub fn signed_modal_error(&self, k: u64, node: usize, mode: usize) -> f64 {
        let n = self.modal.lambdas.len();
        self.modal_err[(k as usize * self.nodes + node) * n + mode]
    }
    /// The normaliser `d_j[k]` of the module doc.
    pub fn mode_scale(&self, k: u64, mode: usize, tol: f64) -> f64 {
        mode_scale(
            self.modal_state(k, mode),
            self.state_norm[k as usize],
            self.modal.v_norm,
            tol,
        )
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
    /// The verdict at the last recorded round over the nodes marked `regular`.
    pub fn verdict(&self, regular: &[bool], tol: f64) -> Verdict {
        if self.rounds == 0 {
            return Verdict {
                converged: false,
                max_mode_error: f64::NAN,
                worst: None,
                max_mode_abs_error: f64::NAN,
            };
        }
        let k = self.rounds - 1;
        let (mut max_rel, mut worst, mut max_abs) = (0.0_f64, None, 0.0_f64);
        let mut nan = false;
        for i in (0..self.nodes).filter(|&i| regular.get(i).copied().unwrap_or(false)) {
            for j in 0..self.modes() {
                let rel = self.mode_rel_error(k, i, j, tol);
                let abs = self.modal_error(k, i, j);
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
        }
    }
    /// `z^(j)[k]`.
    pub fn modal_state(&self, k: u64, mode: usize) -> f64 {
        let n = self.modal.lambdas.len();
        self.modal_state[k as usize * n + mode]
    }
    /// The last round's errors.
    pub fn final_errors(&self) -> (&[f64], &[f64]) {
        if self.rounds == 0 {
            return (&[], &[]);
        }
        self.round_errors(self.rounds - 1)
    }
}

impl ErrorTrace {
    /// The constants of eq. (conv_rate) of Theorem 1 for every mode of `Omega_U`, estimated
    /// from this run, for a window (or delay bound) `t`: `gamma` is the largest observer
    /// spectral radius among the mode's regular sources (at least `1e-3`); `beta` the smallest
    /// constant with `|e_l^(j)[k]| <= beta gamma^k` for every regular source `l`, over the
    /// rounds where that error is above the rounding floor of `z = V x`
    /// (`ROUNDING_FLOOR ||V||_F max(|x[k]|, 1)`: the rounding scales with the whole state, not
    /// with `z_j`, so a floor of `1e-13 |z_j|` let rounding noise inflate `beta` by up to 15
    /// orders of magnitude when another mode dominates).
    /// A mode without a regular source is left out.
    pub fn theorem1(&self, design: &Design, f: u64, t: u64) -> Vec<(usize, Theorem1)> {
        let mut out = Vec::new();
        for medag in &design.medags {
            let j = medag.mode;
            let sources: Vec<usize> = (0..self.nodes)
                .filter(|&i| medag.level[i] == Some(0) && design.regular[i])
                .collect();
            if sources.is_empty() {
                continue;
            }
            let gamma = sources
                .iter()
                .map(|&l| design.plans[l].observer.spectral_radius)
                .fold(1e-3_f64, f64::max);
            let mut beta = 0.0_f64;
            for &l in &sources {
                for k in 0..self.rounds {
                    let e = self.modal_error(k, l, j);
                    let floor =
                        ROUNDING_FLOOR * self.modal.v_norm * self.state_norm[k as usize].max(1.0);
                    if e > floor {
                        beta = beta.max(e / gamma.powi(k as i32));
                    }
                }
            }
            if beta > 0.0 && beta.is_finite() {
                out.push((
                    j,
                    Theorem1 {
                        beta,
                        gamma,
                        lambda: self.modal.lambdas[j],
                        nodes: self.nodes as u64,
                        f,
                        t,
                    },
                ));
            }
        }
        out
    }
}

impl Sink for ErrorTrace {
    fn round(&mut self, view: &RoundView<'_>) {
        let n = view.x.len();
        for i in 0..self.nodes {
            let zhat = &view.estimates[i * n..(i + 1) * n];
            let (a, r) = state_error(&self.modal, view.x, zhat);
            self.abs.push(a);
            self.rel.push(r);
            for j in 0..n {
                self.modal_err.push(zhat[j] - view.z[j]);
            }
        }
        if let Some((xs, zs)) = &mut self.states {
            xs.extend_from_slice(view.x);
            zs.extend_from_slice(&view.estimates[..self.nodes * n]);
        }
        self.state_norm.push(norm(view.x));
        self.modal_state.extend_from_slice(view.z);
        self.digest.round(view);
        self.rounds += 1;
    }
}
