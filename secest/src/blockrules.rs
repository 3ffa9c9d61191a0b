//! Pure aggregations beyond the paper's assumptions (issue 12), ready for the consensus step:
//! the trimmed update of a complex pair's 2x2 block, and trimmed averages with weights other
//! than uniform (the paper's Remark: "a degree of freedom in choosing the weights ... that can
//! be potentially leveraged to account for issues like noise").
//!
//! Both keep what the paper's proof needs: the result lies in the hull of the regular values
//! (per coordinate for a block), whatever the adversaries send, values and weights alike.
//! docs/model.md, "Complex eigenvalue pairs" and "Weights", has the arguments. The pair
//! rules are what [`crate::node`] runs for a complex pair in `UO_i`.

use crate::rules::trimmed_mean;
use nalgebra::Complex;

/// `B^tau v` for a pair's block `B = [[a, b], [-b, a]]`, given `p = (a + bi)^tau` (see
/// [`crate::realform::Block::power`]).
pub fn rotate(p: Complex<f64>, v: [f64; 2]) -> [f64; 2] {
    [p.re * v[0] + p.im * v[1], -p.im * v[0] + p.re * v[1]]
}

/// `lambda^tau` by complex multiplication: `tau` multiplications in order up to
/// [`PAIR_POWER_LOOP`] (the same bits as [`crate::realform::Block::power`]), by squaring
/// beyond (an ancient stamp); only `+` and `*`, so the same bits on every host. The result
/// may overflow to a non-finite value, which the caller treats as no value.
pub fn pair_power(lambda: Complex<f64>, tau: u64) -> Complex<f64> {
    if tau <= PAIR_POWER_LOOP {
        let mut p = Complex::new(1.0, 0.0);
        for _ in 0..tau {
            p *= lambda;
        }
        return p;
    }
    let (mut result, mut base, mut e) = (Complex::new(1.0, 0.0), lambda, tau);
    while e > 0 {
        if e & 1 == 1 {
            result *= base;
        }
        e >>= 1;
        if e > 0 {
            base *= base;
        }
        if !(result.re.is_finite() && result.im.is_finite() && base.re.is_finite()) {
            // Overflowed (or underflowed to NaN through inf * 0): no value either way.
            return Complex::new(f64::INFINITY, 0.0);
        }
    }
    result
}

/// Up to this age [`pair_power`] multiplies in order.
pub const PAIR_POWER_LOOP: u64 = 64;

/// The per-coordinate trimmed mean of 2-vectors: each coordinate sorted on its own, its `f`
/// largest and `f` smallest dropped and the rest averaged, exactly as
/// [`crate::rules::trimmed_mean`] does for a real mode (same bits per coordinate). `scratch`
/// is reused; `None` with fewer than `2f + 1` vectors.
pub fn pair_trimmed_mean(
    values: &[[f64; 2]],
    f: usize,
    scratch: &mut Vec<f64>,
) -> Option<[f64; 2]> {
    let mut out = [0.0; 2];
    for (c, o) in out.iter_mut().enumerate() {
        scratch.clear();
        scratch.extend(values.iter().map(|v| v[c]));
        *o = trimmed_mean(scratch, f)?;
    }
    Some(out)
}

/// One SW-LFSE update of a pair: every stored 2-vector rescaled by `B^(k - stamp)` (`powers`
/// gives `lambda^tau` for each value's age), per-coordinate trimmed mean, then `B` (given as
/// `lambda`). `None` with fewer than `2f + 1` values or a non-finite result (the node then
/// runs open loop, as for a real mode).
pub fn pair_update(
    stored: &[([f64; 2], Complex<f64>)],
    lambda: Complex<f64>,
    f: usize,
    scratch: &mut Vec<f64>,
    rescaled: &mut Vec<[f64; 2]>,
) -> Option<[f64; 2]> {
    rescaled.clear();
    rescaled.extend(stored.iter().map(|&(v, p)| rotate(p, v)));
    let m = pair_trimmed_mean(rescaled, f, scratch)?;
    let out = rotate(lambda, m);
    (out[0].is_finite() && out[1].is_finite()).then_some(out)
}

/// The error variance a neighbour's value carries once rescaled by `lambda^tau`: its reported
/// variance `var` grown by `|lambda|^(2 tau)`, plus the process noise the `tau` rounds added
/// (`q sum_{t < tau} |lambda|^(2t)`, `q` the mode's process-noise variance). A reported
/// variance that is not a finite non-negative number (an adversary's, or garbage) counts as
/// the largest one there is, so it gets the smallest weight, never a panic or a NaN.
pub fn rescaled_variance(var: f64, modulus: f64, tau: u64, q: f64) -> f64 {
    let var = if var.is_finite() && var >= 0.0 {
        var
    } else {
        f64::MAX
    };
    let g = modulus * modulus;
    let (mut grow, mut added) = (1.0_f64, 0.0_f64);
    if tau <= 64 {
        for _ in 0..tau {
            added += q * grow;
            grow *= g;
        }
    } else {
        // An ancient value: the geometric sums in closed form (only its size matters now).
        let t = i32::try_from(tau).unwrap_or(i32::MAX);
        grow = g.powi(t);
        added = if (g - 1.0).abs() < 1e-12 {
            q * tau as f64
        } else {
            q * (grow - 1.0) / (g - 1.0)
        };
    }
    let s = var * grow + added;
    if s.is_finite() {
        s
    } else {
        f64::MAX
    }
}

/// The trimmed average with inverse-variance weights: `values` are `(value, variance)` pairs
/// (variances as [`rescaled_variance`] gives them); sorted by value (`total_cmp`, as the
/// uniform rule), the `f` largest and `f` smallest dropped, and the rest averaged with
/// weights `s_min / s_l` (so every weight is in `(0, 1]`, the largest is 1 and the sum cannot
/// overflow; a variance of 0 counts as the smallest positive one). Returns the average and
/// `sum (w_l / sum w)^2 s_l`, the variance of the average were the kept
/// errors independent. With equal variances this is the uniform trimmed mean bit for bit.
/// `None` with fewer than `2f + 1` values.
pub fn inverse_variance_trimmed_mean(values: &mut [(f64, f64)], f: usize) -> Option<(f64, f64)> {
    let n = values.len();
    if n < 2 * f + 1 {
        return None;
    }
    values.sort_by(|a, b| a.0.total_cmp(&b.0));
    let kept = &values[f..n - f];
    let floor = |s: f64| {
        if s.is_finite() && s > 0.0 {
            s
        } else if s == 0.0 {
            f64::MIN_POSITIVE
        } else {
            f64::MAX
        }
    };
    let s_min = kept.iter().map(|&(_, s)| floor(s)).fold(f64::MAX, f64::min);
    let weight = |s: f64| if s == s_min { 1.0 } else { s_min / s };
    let (mut sw, mut swv) = (0.0_f64, 0.0_f64);
    for &(v, s) in kept {
        let w = weight(floor(s));
        sw += w;
        swv += w * v;
    }
    // sum (w / sw)^2 s: at most the largest s, so finite up to rounding (hence the min).
    let var = kept
        .iter()
        .map(|&(_, s)| {
            let s = floor(s);
            let u = weight(s) / sw;
            u * u * s
        })
        .sum::<f64>()
        .min(f64::MAX);
    Some((swv / sw, var))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_powers_are_the_complex_powers() {
        let l = Complex::new(1.05 * 0.5, 1.05 * 3f64.sqrt() / 2.0);
        for tau in [0u64, 1, 2, 7, 15, 64, 65, 100, 1000] {
            let want = l.powu(tau as u32);
            let got = pair_power(l, tau);
            assert!(
                (got - want).norm() <= 1e-12 * want.norm(),
                "{tau}: {got} {want}"
            );
        }
        assert!(!pair_power(l, u64::MAX).re.is_finite());
        assert_eq!(pair_power(Complex::new(0.5, 0.5), 1 << 40).norm(), 0.0);
    }

    #[test]
    fn equal_variances_give_the_uniform_trimmed_mean_bit_for_bit() {
        let vals = [3.0, -1.5, 0.1, 7.25, 2.0, 1e-3, -4.0];
        let mut plain = vals.to_vec();
        let want = trimmed_mean(&mut plain, 2).unwrap();
        let mut weighted: Vec<(f64, f64)> = vals.iter().map(|&v| (v, 0.3)).collect();
        let (got, var) = inverse_variance_trimmed_mean(&mut weighted, 2).unwrap();
        assert_eq!(got.to_bits(), want.to_bits());
        assert!((var - 0.3 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn hostile_variances_cannot_break_it() {
        for s in [
            f64::NAN,
            f64::INFINITY,
            -1.0,
            0.0,
            f64::MAX,
            f64::MIN_POSITIVE,
        ] {
            let mut v = vec![(1.0, 1.0), (2.0, s), (3.0, 1.0)];
            let (m, var) = inverse_variance_trimmed_mean(&mut v, 1).unwrap();
            assert!(m.is_finite() && var.is_finite(), "{s}: {m} {var}");
            assert_eq!(m, 2.0);
        }
        assert_eq!(rescaled_variance(f64::NAN, 1.1, 3, 0.1), f64::MAX);
        assert_eq!(rescaled_variance(1.0, 2.0, 2000, 0.1), f64::MAX);
    }

    #[test]
    fn rescaled_variance_adds_the_process_noise_of_the_delay() {
        // var |l|^4 + q (1 + |l|^2) for tau = 2.
        let got = rescaled_variance(0.5, 1.2, 2, 0.1);
        let want = 0.5 * 1.2f64.powi(4) + 0.1 * (1.0 + 1.44);
        assert!((got - want).abs() < 1e-12);
        assert_eq!(rescaled_variance(0.5, 1.2, 0, 0.1), 0.5);
    }
}
