//! What the paper predicts: the erasure criterion of Theorem 2 and the rate of Theorem 1.

/// `P(X <= limit)` for `X ~ Binomial(trials, q)`.
fn binomial_cdf(trials: u64, q: f64, limit: i64) -> f64 {
    if limit < 0 {
        return 0.0;
    }
    if limit as u64 >= trials {
        return 1.0;
    }
    if q <= 0.0 {
        return 1.0;
    }
    if q >= 1.0 {
        return 0.0;
    }
    // Term by term in log space, O(limit): no overflow of C(n, l), no underflow of q^l.
    let n = trials as f64;
    let (lq, lp) = (q.ln(), (1.0 - q).ln());
    let mut ln_c = 0.0;
    let mut sum = 0.0;
    for l in 0..=limit as u64 {
        if l > 0 {
            ln_c += (n - (l - 1) as f64).ln() - (l as f64).ln();
        }
        sum += (ln_c + l as f64 * lq + (n - l as f64) * lp).exp();
    }
    sum.min(1.0)
}

/// `C(n, k)` in floating point.
pub fn binomial(n: u64, k: u64) -> f64 {
    if k > n {
        return 0.0;
    }
    let k = k.min(n - k);
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

/// The effective erasure probability, eq. (prob):
/// `pbar = 1 - sum_{l=2f+1}^{(m-1)f+1} C((m-1)f+1, l) (1-p)^l p^((m-1)f+1-l)`,
/// the probability that fewer than `2f+1` of `(m-1)f+1` regular neighbours deliver.
/// With `m <= 2` and `f >= 1` the sum is empty and `pbar = 1`.
pub fn pbar(p: f64, f: u64, m: u64) -> f64 {
    let trials = m.saturating_sub(1).saturating_mul(f).saturating_add(1);
    let need = f.saturating_mul(2).saturating_add(1);
    if need > trials {
        return 1.0;
    }
    // pbar = P(successes <= 2f) with success probability 1 - p.
    binomial_cdf(trials, 1.0 - p, need as i64 - 1)
}

/// `rho^2 pbar`, the quantity Theorem 2 needs below 1.
pub fn effective_erasure(rho: f64, p: f64, f: u64, m: u64) -> f64 {
    rho * rho * pbar(p, f, m)
}

/// The largest erasure probability `p` with `rho^2 pbar(p) < 1` (a supremum, found by
/// bisection to 1e-12), or `None` when no `p` works (`m <= 2` with `f >= 1` and `rho >= 1`).
/// `pbar` increases with `p`.
pub fn max_tolerable_p(rho: f64, f: u64, m: u64) -> Option<f64> {
    let g = |p: f64| effective_erasure(rho, p, f, m);
    if g(0.0) >= 1.0 {
        return None;
    }
    if g(1.0) < 1.0 {
        return Some(1.0);
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    while hi - lo > 1e-12 {
        let mid = 0.5 * (lo + hi);
        if g(mid) < 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(lo)
}

/// The Theorem 2 verdict.
#[derive(Clone, Debug, PartialEq)]
pub struct MssVerdict {
    pub rho: f64,
    pub p: f64,
    pub f: u64,
    pub m: u64,
    pub pbar: f64,
    /// `rho^2 pbar`.
    pub effective: f64,
    pub max_tolerable_p: Option<f64>,
    /// `m >= 3`, or `f = 0`: Remark 8 needs `m >= 3` only against (silent) adversaries;
    /// with `f = 0`, `pbar = p` and the criterion alone is `rho^2 p < 1` (Remark 7).
    pub m_ok: bool,
    /// `rho^2 pbar < 1`.
    pub criterion_ok: bool,
}

impl MssVerdict {
    pub fn new(rho: f64, p: f64, f: u64, m: u64) -> Self {
        let pb = pbar(p, f, m);
        let effective = rho * rho * pb;
        Self {
            rho,
            p,
            f,
            m,
            pbar: pb,
            effective,
            max_tolerable_p: max_tolerable_p(rho, f, m),
            m_ok: m >= 3 || f == 0,
            criterion_ok: effective < 1.0,
        }
    }
    /// Both conditions on the numbers (the robustness is checked on the graph).
    pub fn holds(&self) -> bool {
        self.m_ok && self.criterion_ok
    }
}

/// The constants of eq. (conv_rate) of Theorem 1 for one mode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Theorem1 {
    /// `beta`: `|e_l[k]| <= beta gamma^k` for every regular source `l`.
    pub beta: f64,
    /// `gamma` in `(0, 1)`.
    pub gamma: f64,
    /// `|lambda|` of the mode's block.
    pub lambda: f64,
    /// A complex pair's block: `beta` and the bound are on the 2-norm of the pair's error,
    /// and each level costs a factor `sqrt(2)` more (docs/model.md, "Complex eigenvalue
    /// pairs": the per-coordinate hull).
    pub pair: bool,
    /// `N`, the number of nodes.
    pub nodes: u64,
    pub f: u64,
    /// The window (or delay bound) `T`.
    pub t: u64,
}

impl Theorem1 {
    /// The bound for a node at level `q`, at round `k >= (T+1) q`:
    /// `beta [ (N - (2f+1)) (|lambda| / gamma)^(T+1) ]^q gamma^k` (with a factor `sqrt(2)`
    /// more per level for a complex pair). `None` before round `(T+1) q`, where the theorem
    /// says nothing.
    pub fn bound(&self, q: u64, k: u64) -> Option<f64> {
        if k < (self.t + 1) * q {
            return None;
        }
        let width = self.nodes.saturating_sub(2 * self.f + 1).max(1) as f64;
        let mut factor = width * (self.lambda.abs() / self.gamma).powi((self.t + 1) as i32);
        if self.pair {
            factor *= std::f64::consts::SQRT_2;
        }
        Some(self.beta * factor.powi(q as i32) * self.gamma.powi(k as i32))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_values_for_rho_2_f_3() {
        for (m, want) in [
            (3, 0.0403),
            (4, 0.2609),
            (5, 0.4090),
            (6, 0.5091),
            (8, 0.6340),
        ] {
            let got = max_tolerable_p(2.0, 3, m).unwrap();
            assert!((got - want).abs() < 5e-5, "m = {m}: {got} vs {want}");
        }
    }

    #[test]
    fn closed_forms() {
        // m = 3: (m-1)f+1 = 2f+1 regular neighbours must all deliver.
        for p in [0.0, 0.1, 0.5, 0.9] {
            assert!((pbar(p, 3, 3) - (1.0 - (1.0 - p).powi(7))).abs() < 1e-12);
            // f = 0: pbar = p (the remote-stabilisation criterion rho^2 p < 1).
            assert!((pbar(p, 0, 5) - p).abs() < 1e-12);
        }
        assert_eq!(pbar(0.1, 2, 2), 1.0);
        assert_eq!(max_tolerable_p(2.0, 1, 2), None);
        assert_eq!(max_tolerable_p(0.5, 1, 2), Some(1.0));
        assert!((binomial(10, 3) - 120.0).abs() < 1e-9);
    }

    #[test]
    fn m_at_least_3_is_needed_only_with_adversaries() {
        // f = 0: no adversary to stay silent, pbar = p, the criterion is rho^2 p < 1.
        for m in [1, 2] {
            let v = MssVerdict::new(1.2, 0.5, 0, m);
            assert!(v.m_ok, "f = 0, m = {m}");
            assert!((v.pbar - 0.5).abs() < 1e-12);
            assert!(v.holds(), "1.44 * 0.5 < 1 with f = 0, m = {m}");
            assert!(!MssVerdict::new(1.2, 0.8, 0, m).holds(), "1.44 * 0.8 > 1");
        }
        // f >= 1: m >= 3 is required (Remark 8).
        for m in [1, 2] {
            assert!(!MssVerdict::new(0.5, 0.0, 1, m).m_ok, "f = 1, m = {m}");
            assert!(!MssVerdict::new(0.5, 0.0, 1, m).holds());
        }
        assert!(MssVerdict::new(0.5, 0.0, 1, 3).m_ok);
    }

    #[test]
    fn theorem1_bound_shape() {
        let th = Theorem1 {
            beta: 1.0,
            gamma: 0.5,
            lambda: 2.0,
            pair: false,
            nodes: 10,
            f: 1,
            t: 2,
        };
        assert_eq!(th.bound(1, 2), None);
        let b = th.bound(1, 3).unwrap();
        assert!((b - 7.0 * 4f64.powi(3) * 0.125).abs() < 1e-9);
    }
}
