//! The update rules and the pure aggregations they use.
//!
//! All of them see only finite values: the node turns anything else into "no value" first.

use std::fmt;
use std::str::FromStr;

/// How a node updates a mode it cannot detect.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Rule {
    /// SW-LFSE (Section IV): latest value per MEDAG neighbour, rescaled by
    /// `lambda^(k - stamp)`, 0 before anything arrived; drop the `f` largest and `f`
    /// smallest; `lambda` times the uniform average of the rest.
    SwLfse,
    /// Section VI-A: with at least `2f+1` values stamped this round, trim and average them;
    /// otherwise run open loop, `zhat[k+1] = lambda zhat[k]`.
    ErasureLfse,
    /// The Remark in Section IV: the median of the SW-LFSE values (needs `2f+1` of them).
    Median,
    /// The memoryless LFSE of the CDC paper: this round's values, 0 for missing ones,
    /// trimmed. A baseline.
    Lfse,
    /// Plain average of the SW-LFSE values, no trimming. A baseline.
    Mean,
}

impl Rule {
    pub const ALL: [Rule; 5] = [
        Rule::SwLfse,
        Rule::ErasureLfse,
        Rule::Median,
        Rule::Lfse,
        Rule::Mean,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Rule::SwLfse => "sw-lfse",
            Rule::ErasureLfse => "erasure-lfse",
            Rule::Median => "median",
            Rule::Lfse => "lfse",
            Rule::Mean => "mean",
        }
    }

    /// The robustness multiplier `m` of the MEDAG threshold `m f + 1` when none is given:
    /// 3 for the erasure algorithm (Theorem 2 needs `m >= 3`), 2 otherwise.
    pub fn default_m(self) -> usize {
        match self {
            Rule::ErasureLfse => 3,
            _ => 2,
        }
    }
}

impl fmt::Display for Rule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Rule {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Rule::ALL
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown rule `{s}`, expected one of: {}",
                    Rule::ALL.map(Rule::name).join(", ")
                )
            })
    }
}

/// `lambda^tau * value`, or 0 when that is not finite (an ancient stamp whose rescaling
/// overflows counts as no value).
pub fn rescale(lambda: f64, tau: u64, value: f64) -> f64 {
    if tau == 0 {
        return value;
    }
    let p = match i32::try_from(tau) {
        Ok(t) => lambda.powi(t),
        Err(_) => lambda.powf(tau as f64),
    };
    let r = p * value;
    if r.is_finite() {
        r
    } else {
        0.0
    }
}

/// Sorts `values` by `f64::total_cmp`. Equal under the total order means the same bits, so
/// every correct sort gives the same result, bit for bit, as `sort_unstable_by(f64::total_cmp)`;
/// small slices (up to 32 values: a node's neighbours for one mode) go through an unrolled,
/// branch-free sorting network on integer keys (the private `networks` module).
pub fn sort_total(values: &mut [f64]) {
    if !crate::networks::sort_small(values) {
        values.sort_unstable_by(f64::total_cmp);
    }
}

/// Sorts `values` and averages all but the `f` largest and `f` smallest; `None` with fewer
/// than `2f+1` values.
pub fn trimmed_mean(values: &mut [f64], f: usize) -> Option<f64> {
    let n = values.len();
    if n < 2 * f + 1 {
        return None;
    }
    sort_total(values);
    let kept = &values[f..n - f];
    Some(kept.iter().sum::<f64>() / kept.len() as f64)
}

/// The median of at least `2f+1` values (the mean of the two middle ones for an even count).
pub fn median(values: &mut [f64], f: usize) -> Option<f64> {
    let n = values.len();
    if n < 2 * f + 1 || n == 0 {
        return None;
    }
    sort_total(values);
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    })
}

/// The plain average; `None` for no values.
pub fn mean(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    Some(values.iter().sum::<f64>() / values.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trimming() {
        assert_eq!(
            trimmed_mean(&mut [5.0, -100.0, 1.0, 2.0, 100.0], 1),
            Some((5.0 + 1.0 + 2.0) / 3.0)
        );
        assert_eq!(trimmed_mean(&mut [1.0, 2.0], 1), None);
        assert_eq!(trimmed_mean(&mut [3.0], 0), Some(3.0));
        assert_eq!(median(&mut [9.0, 1.0, 5.0], 1), Some(5.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0], 1), Some(2.5));
        assert_eq!(median(&mut [4.0, 1.0], 1), None);
        assert_eq!(mean(&[1.0, 3.0]), Some(2.0));
        assert_eq!(mean(&[]), None);
    }

    /// The lane networks (`sort_lanes`, the simulator's engine sorts eight nodes' values
    /// side by side, two columns at a time) sort every column into the sorted input column:
    /// all 0-1 inputs in lane 0 beside their complements and a shifted copy in the other
    /// lanes, up to 14 rows (the 0-1 principle), and pseudo-random 0-1 columns up to 32
    /// rows; for eight lanes, and for three (an odd last column).
    #[test]
    fn lane_networks_sort_every_column() {
        for simd in crate::decide::Simd::available() {
            lane_networks_sort::<8>(simd);
            lane_networks_sort::<3>(simd);
            lane_networks_sort::<5>(simd);
        }
    }

    fn lane_networks_sort<const L: usize>(simd: crate::decide::Simd) {
        let sorted_columns = |rows: &[[f64; L]]| -> Vec<Vec<f64>> {
            (0..L)
                .map(|l| {
                    let mut c: Vec<f64> = rows.iter().map(|r| r[l]).collect();
                    c.sort_by(f64::total_cmp);
                    c
                })
                .collect()
        };
        let sort_and_check = |rows: &mut [[f64; L]], what: &str| {
            let want = sorted_columns(rows);
            assert!(crate::networks::sort_lanes_at(simd, rows));
            for (l, w) in want.iter().enumerate() {
                let got: Vec<f64> = rows.iter().map(|r| r[l]).collect();
                assert_eq!(
                    &got,
                    w,
                    "{simd:?}, {} rows, lane {l} of {L}: {what}",
                    rows.len()
                );
            }
        };
        for n in 0..=14usize {
            for bits in 0u32..(1 << n) {
                let mut rows: Vec<[f64; L]> = (0..n)
                    .map(|i| {
                        let mut r = [0.0; L];
                        for (l, x) in r.iter_mut().enumerate() {
                            let b = bits.rotate_left(l as u32) >> i & 1;
                            *x = f64::from(if l % 2 == 1 { 1 - b } else { b });
                        }
                        r
                    })
                    .collect();
                sort_and_check(&mut rows, &format!("{bits:b}"));
            }
        }
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for n in 15..=32usize {
            for _ in 0..5_000 {
                let mut rows = vec![[0.0; L]; n];
                for r in rows.iter_mut() {
                    for x in r.iter_mut() {
                        state = state
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        *x = (state >> 63) as f64;
                    }
                }
                sort_and_check(&mut rows, "random");
            }
        }
        assert!(!crate::networks::sort_lanes_at(simd, &mut [[0.0; L]; 33]));
    }

    /// Every network sorts every input of 0s and 1s (the 0-1 principle: then it sorts
    /// everything), and `sort_total` gives the bits of `sort_unstable_by(total_cmp)` on
    /// values with signed zeros, infinities, NaNs and ties.
    #[test]
    fn sorting_networks_sort() {
        for n in 0..=20usize {
            for bits in 0u32..(1 << n) {
                let mut k: Vec<f64> = (0..n).map(|i| f64::from((bits >> i) & 1)).collect();
                assert!(crate::networks::sort_small(&mut k));
                assert!(k.windows(2).all(|w| w[0] <= w[1]), "{n} inputs, {bits:b}");
            }
        }
        // Larger networks: 20,000 pseudo-random 0-1 inputs each.
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for n in 21..=32usize {
            for _ in 0..20_000 {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let bits = state >> 32;
                let mut k: Vec<f64> = (0..n).map(|i| ((bits >> i) & 1) as f64).collect();
                assert!(crate::networks::sort_small(&mut k));
                assert!(k.windows(2).all(|w| w[0] <= w[1]), "{n} inputs, {bits:b}");
            }
        }
        assert!(!crate::networks::sort_small(&mut [0.0; 33]));
        let pool = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            1.5,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
            f64::MIN_POSITIVE,
            -5e-324,
            1e300,
        ];
        let mut state = 0x1234_5678_9abc_def0u64;
        for n in 0..=40usize {
            for _ in 0..200 {
                let v: Vec<f64> = (0..n)
                    .map(|_| {
                        state = state
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        pool[(state >> 33) as usize % pool.len()]
                    })
                    .collect();
                let mut a = v.clone();
                let mut b = v.clone();
                sort_total(&mut a);
                b.sort_unstable_by(f64::total_cmp);
                let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<u64>>();
                assert_eq!(bits(&a), bits(&b), "{v:?}");
            }
        }
    }

    #[test]
    fn rescaling_never_overflows() {
        assert_eq!(rescale(2.0, 3, 1.5), 12.0);
        assert_eq!(rescale(-1.0, 3, 1.0), -1.0);
        assert_eq!(rescale(2.0, 5000, 1.0), 0.0);
        assert_eq!(rescale(2.0, u64::MAX, 1e-300), 0.0);
        assert_eq!(rescale(-1.0, u64::MAX - 1, 2.0), 2.0);
        assert_eq!(rescale(1.5, 0, 7.0), 7.0);
    }

    #[test]
    fn names_round_trip() {
        for r in Rule::ALL {
            assert_eq!(r.name().parse::<Rule>().unwrap(), r);
        }
        assert!("nope".parse::<Rule>().unwrap_err().contains("sw-lfse"));
    }
}
