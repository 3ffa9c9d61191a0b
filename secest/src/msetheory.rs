//! What the theory says about a noisy plant's steady-state mean-square errors (beyond the
//! paper, which assumes no noise; docs/model.md, "What the theory gives with noise").
//!
//! In modal coordinates `z[k+1] = Lambda z[k] + u[k]` (`Lambda` block-diagonal with complex
//! pairs: a pair's consensus bound is on the sum of its two coordinates' MSEs, with
//! `|lambda|` for `lambda` and the trace of its block of `Q_z` for `q_j`), `u = V w`, `Q_z = V Q V^T`:
//! - a mode a node estimates with its **local observer** (the modes it detects, and every
//!   stable mode): the observer's error obeys `e[k+1] = F e[k] + L v[k] - u_O[k]` with
//!   `F = M_O - L Cbar_O`, so its steady-state covariance solves the Lyapunov equation
//!   `P = F P F^T + L R_i L^T + Q_z[O, O]`: an **exact** prediction, whatever gain the
//!   design chose (Kalman or not);
//! - a **consensus** mode `j` at a regular node `i` on MEDAG level `q >= 1`, with SW-LFSE or
//!   the median, on a channel that keeps every link up once in every `T + 1` rounds
//!   (Assumption 2), with an f-local adversary: the stored value of a regular parent `l` is
//!   at most `T` rounds old, and rescaled to the current round its error is
//!   `lambda^tau e_l[k - tau]` minus the noise of the `tau` rounds since, of second moment at
//!   most `R_l = max_{tau <= T} (lambda^(2 tau) B_l + q_j sum_{r < tau} lambda^(2r))`. After
//!   dropping the `f` largest and `f` smallest values every remaining one lies between two
//!   regular parents' (the hull argument of the paper's Lemma 3), so the trimmed mean's
//!   error `c` has `c^2 <= max_l (rescaled error of l)^2 <= sum_l (rescaled error of l)^2`
//!   pathwise, whatever the adversary sends. `e_i[k+1] = lambda c - u_j[k]`, and `u[k]` is
//!   independent of everything the round's values depend on (no process, not even an
//!   omniscient adversary, knows `w[k]` before round `k + 1`), so
//!   `B_i = lambda^2 sum_{l regular parent} R_l + q_j`: an **upper bound**, level by level
//!   from the sources' exact values. It charges the worst case for every parent (the sum
//!   stands for the max an adversary may select), so it is loose by about the number of
//!   parents; it does not need the noise to be Gaussian.
//! - Anything else (the erasure algorithm, whose open-loop runs are unbounded on a schedule;
//!   Bernoulli erasures, whose staleness is unbounded; the mean, which an adversary pulls
//!   anywhere; a node the design could not place; an adversary set that is not f-local): no
//!   bound, and the reason says why.

use crate::channel::ChannelModel;
use crate::rules::Rule;
use crate::sim::{Design, Scenario};
use nalgebra::DMatrix;

/// What the theory says about one node's steady-state MSE of one mode.
#[derive(Clone, Debug, PartialEq)]
pub enum MseTheory {
    /// The local observer's Lyapunov prediction: the measured MSE should match it.
    Exact(f64),
    /// An upper bound (the hull argument): the measured MSE should not exceed it.
    Bound(f64),
    /// No statement, and why.
    None(String),
}

impl MseTheory {
    /// The value, for `Exact` and `Bound`.
    pub fn value(&self) -> Option<f64> {
        match self {
            MseTheory::Exact(v) | MseTheory::Bound(v) => Some(*v),
            MseTheory::None(_) => None,
        }
    }
    /// `"exact"`, `"bound"` or `"none"`.
    pub fn kind(&self) -> &'static str {
        match self {
            MseTheory::Exact(_) => "exact",
            MseTheory::Bound(_) => "bound",
            MseTheory::None(_) => "none",
        }
    }
}

/// `P = sum_k F^k W (F^k)^T`, the solution of `P = F P F^T + W` for a Schur-stable `F`, by
/// doubling (`S <- S + G S G^T`, `G <- G^2`); `None` if it does not settle in 64 doublings
/// (2^64 terms) or leaves the finite numbers.
pub fn lyapunov(f: &DMatrix<f64>, w: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let mut s = w.clone();
    let mut g = f.clone();
    for _ in 0..64 {
        let add = &g * &s * g.transpose();
        s += &add;
        if !s.iter().all(|v| v.is_finite()) {
            return None;
        }
        // amax, not norm: the Frobenius norm of a large finite matrix overflows.
        if add.amax() <= 1e-15 * s.amax().max(f64::MIN_POSITIVE) {
            return Some((&s + s.transpose()) * 0.5);
        }
        g = &g * &g;
    }
    None
}

/// Per node, per mode (`nodes x n`): what the theory says about the steady-state MSE of a
/// noisy run of `sc` (see the module's documentation); `None` for a noise-free plant.
/// Compromised nodes get `MseTheory::None`.
pub fn steady_mse_theory(sc: &Scenario, design: &Design) -> Option<Vec<Vec<MseTheory>>> {
    let noise = sc.system.noise()?;
    let modal = sc.system.modal();
    let n = modal.lambdas.len();
    let nodes = sc.graph.len();
    let qz = noise.modal_process(&modal.v);
    let none = |why: &str| MseTheory::None(why.to_string());
    let mut out: Vec<Vec<MseTheory>> = (0..nodes)
        .map(|i| {
            if design.regular[i] {
                vec![none("not estimated"); n]
            } else {
                vec![none("a compromised node"); n]
            }
        })
        .collect();
    // Local observers: exact.
    for i in (0..nodes).filter(|&i| design.regular[i]) {
        let obs = &design.plans[i].observer;
        if obs.modes.is_empty() {
            continue;
        }
        let mut w = qz
            .select_rows(obs.modes.iter())
            .select_columns(obs.modes.iter());
        if obs.gain.ncols() > 0 {
            w += &obs.gain * &noise.measurement[i].sigma * obs.gain.transpose();
        }
        match lyapunov(&obs.closed_loop(), &w) {
            Some(p) => {
                for (a, &j) in obs.modes.iter().enumerate() {
                    out[i][j] = MseTheory::Exact(p[(a, a)]);
                }
            }
            None => {
                for &j in &obs.modes {
                    out[i][j] = none("the observer's Lyapunov equation did not settle");
                }
            }
        }
    }
    // Consensus modes: bounds, level by level.
    let window = sc.channel.window_guarantee();
    let why_not: Option<String> = match (sc.rule, window) {
        (Rule::SwLfse | Rule::Median, Some(_)) | (Rule::Lfse, Some(0)) => {
            (!design.f_local_violations.is_empty()).then(|| {
                "the adversary set is not f-local: an adversary majority among the parents can place the estimate anywhere".to_string()
            })
        }
        (Rule::SwLfse | Rule::Median, None) => Some(match sc.channel {
            ChannelModel::Erasure { .. } => "Bernoulli erasures: a stored value can be arbitrarily old, and its rescaled noise unbounded (no window T)".into(),
            _ => "the channel gives no window T".into(),
        }),
        (Rule::Lfse, _) => Some(
            "LFSE without memory on a lossy channel: a link that is down leaves a zero in the trimmed set, outside the regular hull".into(),
        ),
        (Rule::ErasureLfse, _) => Some(
            "the erasure algorithm runs open loop whenever fewer than 2f+1 values are fresh: no bound from the hull argument".into(),
        ),
        (Rule::Mean, _) => Some(
            "the mean: one adversary moves it anywhere (no hull argument)".into(),
        ),
    };
    let t = window.unwrap_or(0);
    for medag in &design.medags {
        let j = medag.mode;
        // A complex pair is bounded as one 2-vector (its first coordinate's MEDAG; the
        // second's is the same): `|B^tau e| = |lambda|^tau |e|` and the per-coordinate hull
        // give the same recursion for the pair's total MSE (the sum of its two coordinates'),
        // with `q` the trace of its process noise. That total bounds each coordinate.
        let coords: Vec<usize> = match modal.block_of(j) {
            Some(&crate::realform::Block::Pair { at, .. }) if at == j => vec![j, j + 1],
            Some(crate::realform::Block::Pair { .. }) => continue,
            _ => vec![j],
        };
        let lambda = modal.modulus(j);
        let qj: f64 = coords.iter().map(|&c| qz[(c, c)]).sum();
        // A parent's value: its exact MSEs summed over the block, or its bound (the pair's
        // total, stored at both coordinates).
        let parent = |out: &[Vec<MseTheory>], l: usize| -> Option<f64> {
            match &out[l][j] {
                MseTheory::Exact(_) => coords.iter().map(|&c| out[l][c].value()).sum(),
                MseTheory::Bound(b) => Some(*b),
                MseTheory::None(_) => None,
            }
        };
        // `max_tau (l2^tau b + qj sum_{r < tau} l2^r)` over `tau <= T`, the sum carried from
        // one `tau` to the next in the same order (the same bits as summing it anew for every
        // `tau`, which was O(T^2): minutes for a noisy plant on a channel of T = 10^4).
        let rescaled = |b: f64| -> f64 {
            let l2 = lambda * lambda;
            // (`tau = 0` adds `qj` times the empty sum, whatever sign of 0 `Sum` starts at.)
            let empty: f64 = std::iter::empty::<f64>().sum();
            let mut best = 0.0_f64.max(b + qj * empty);
            let mut sum = 0.0;
            for tau in 1..=t {
                sum += l2.powi((tau - 1) as i32);
                best = best.max(l2.powi(tau as i32) * b + qj * sum);
            }
            best
        };
        for q in 1..=medag.depth() {
            for i in (0..nodes).filter(|&i| design.regular[i] && medag.level[i] == Some(q)) {
                if let Some(why) = &why_not {
                    for &c in &coords {
                        out[i][c] = MseTheory::None(why.clone());
                    }
                    continue;
                }
                let mut sum = 0.0;
                let mut ok = true;
                for &l in medag.neighbours[i].iter().filter(|&&l| design.regular[l]) {
                    match parent(&out, l) {
                        Some(b) => sum += rescaled(b),
                        None => ok = false,
                    }
                }
                let theory = if ok && sum.is_finite() {
                    MseTheory::Bound(lambda * lambda * sum + qj)
                } else {
                    none("a regular parent has no bound")
                };
                for &c in &coords {
                    out[i][c] = theory.clone();
                }
            }
        }
        for i in (0..nodes).filter(|&i| design.regular[i] && medag.level[i].is_none()) {
            for &c in &coords {
                out[i][c] = none("the design could not place this node in the mode's MEDAG");
            }
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lyapunov_solves_its_equation() {
        let f = DMatrix::from_row_slice(2, 2, &[0.9, 0.3, 0.0, -0.5]);
        let w = DMatrix::from_row_slice(2, 2, &[1.0, 0.2, 0.2, 0.5]);
        let p = lyapunov(&f, &w).unwrap();
        let r = &f * &p * f.transpose() + &w - &p;
        assert!(r.norm() < 1e-12 * p.norm(), "{r}");
        // A scalar: q / (1 - a^2).
        let p = lyapunov(
            &DMatrix::from_element(1, 1, 0.5),
            &DMatrix::from_element(1, 1, 3.0),
        )
        .unwrap();
        assert!((p[(0, 0)] - 4.0).abs() < 1e-12);
        assert!(lyapunov(
            &DMatrix::from_element(1, 1, 1.5),
            &DMatrix::from_element(1, 1, 1.0)
        )
        .is_none());
    }
}
