//! Per-round errors and the trace digest.
//!
//! The error of node `i` at round `k` is `e_i[k] = xhat_i[k] - x[k]` with
//! `xhat_i[k] = V^-1 zhat_i[k]`; the relative error is `|e_i[k]| / max(|x[k]|, 1)` (2-norms):
//! for an unstable plant the absolute error cannot fall below about `1e-16 |x[k]|`.
//!
//! The trace digest is BLAKE3 over, for every round and every regular node in ascending
//! order, the little-endian bits of each component of `zhat_i[k]`: two runs with the same
//! digest computed the same estimates bit for bit.

use crate::model::Modal;
use crate::sim::{Design, RoundView, Sink};
use crate::theory::Theorem1;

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
    /// Every node's modal error `|zhat_i^(j)[k] - z^(j)[k]|`, per round, node and mode.
    pub modal_abs: Vec<f64>,
    /// `|x[k]|` per round.
    pub state_norm: Vec<f64>,
    /// `z[k]` per round (`n` values each).
    pub modal_state: Vec<f64>,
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
            modal_abs: Vec::new(),
            state_norm: Vec::new(),
            modal_state: Vec::new(),
            digest: TraceDigest::new(),
            rounds: 0,
        }
    }
    /// Errors of round `k`: `(abs, rel)` slices with one entry per node.
    pub fn round_errors(&self, k: u64) -> (&[f64], &[f64]) {
        let a = k as usize * self.nodes;
        (&self.abs[a..a + self.nodes], &self.rel[a..a + self.nodes])
    }
    /// `|zhat_i^(j)[k] - z^(j)[k]|`.
    pub fn modal_error(&self, k: u64, node: usize, mode: usize) -> f64 {
        let n = self.modal.lambdas.len();
        self.modal_abs[(k as usize * self.nodes + node) * n + mode]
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
    /// rounds where that error is above the floating-point floor (`1e-13 max(|z_j[k]|, 1)`).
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
                    if e > 1e-13 * self.modal_state(k, j).abs().max(1.0) {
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
                self.modal_abs.push((zhat[j] - view.z[j]).abs());
            }
        }
        self.state_norm.push(norm(view.x));
        self.modal_state.extend_from_slice(view.z);
        self.digest.round(view);
        self.rounds += 1;
    }
}
