//! Which result of the paper a scenario falls under, and whether each of its conditions
//! holds: the guarantee verdict, the same for a library user as for `orchestrator check`.
//!
//! The conditions per update rule: SW-LFSE and the median (Theorem 1, Corollary 1,
//! Proposition 1 by channel) need `m f + 1 >= 2f + 1`, strong `(m f + 1)`-robustness w.r.t.
//! every source set of `Omega_U`, an f-local adversary set and a channel that keeps every link
//! up in every window of `T + 1` rounds; the erasure algorithm (Theorem 2) needs `m >= 3`
//! (unless `f = 0`), robustness, f-locality, a Bernoulli erasure channel and
//! `rho^2 pbar < 1`; LFSE (CDC 2016) a perfect channel; the plain mean no adversary at all.

use crate::channel::ChannelModel;
use crate::rules::Rule;
use crate::sim::{Design, DesignError, Scenario};
use crate::theory::MssVerdict;

/// The verdict on one scenario.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Guarantee {
    /// The result the verdict is about.
    pub claim: String,
    pub holds: bool,
    /// Every condition, with whether it holds.
    pub conditions: Vec<(String, bool)>,
}

/// The erasure probability Theorem 2 is judged with: the channel's, or 0 for the erasure
/// algorithm over a perfect channel; `None` when the channel is no erasure channel.
pub fn erasure_p(sc: &Scenario) -> Option<f64> {
    match sc.channel {
        ChannelModel::Erasure { p } => Some(p),
        ChannelModel::Perfect if sc.rule == Rule::ErasureLfse => Some(0.0),
        _ => None,
    }
}

/// Theorem 2's numbers for a scenario judged on an erasure channel.
pub fn mss(sc: &Scenario) -> Option<MssVerdict> {
    erasure_p(sc).map(|p| MssVerdict::new(sc.system.spectral_radius(), p, sc.f as u64, sc.m as u64))
}

/// The verdict, designing the scenario first (an adversary set that is not f-local is then
/// a failed condition, not a refusal).
pub fn of_scenario(sc: &Scenario) -> Result<Guarantee, DesignError> {
    let mut sc = sc.clone();
    sc.allow_non_f_local = true;
    let design = Design::new(&sc)?;
    Ok(guarantee(&sc, &design))
}

/// The verdict on `sc` with its `design`.
pub fn guarantee(sc: &Scenario, design: &Design) -> Guarantee {
    let robust = design.is_robust();
    let f_local = design.f_local_violations.is_empty();
    let thr = design.threshold;
    let robust_cond = (
        format!("strongly {thr}-robust w.r.t. every S_j, j in Omega_U"),
        robust,
    );
    let flocal_cond = (format!("the adversary set is {}-local", sc.f), f_local);
    let window = sc.channel.window_guarantee();
    let (claim, conditions) = match sc.rule {
        Rule::SwLfse | Rule::Median => {
            let claim = match sc.channel {
                ChannelModel::Delay { .. } => "Corollary 1 (SW-LFSE, bounded delays)",
                ChannelModel::ErasureDelay { .. } => "Proposition 1 (SW-LFSE, erasure and delay)",
                _ => "Theorem 1 (SW-LFSE, time-varying networks)",
            };
            let claim = if sc.rule == Rule::Median {
                format!("{claim}, with the median (Remark 3)")
            } else {
                claim.to_string()
            };
            (
                claim,
                vec![
                    (
                        format!("threshold m f + 1 = {thr}, needs at least 2f + 1 = {}", 2 * sc.f + 1),
                        thr > 2 * sc.f,
                    ),
                    robust_cond,
                    flocal_cond,
                    (
                        match window {
                            Some(0) => format!("the channel ({}) delivers every message on time", sc.channel),
                            Some(t) => format!("the channel keeps every link up in every window of T+1 = {} rounds", t + 1),
                            None => format!("the channel ({}) keeps every link up in every window of T+1 rounds", sc.channel),
                        },
                        window.is_some(),
                    ),
                ],
            )
        }
        Rule::ErasureLfse => {
            let mut c = vec![
                m_condition(sc.m, sc.f),
                robust_cond,
                flocal_cond,
                (
                    format!(
                        "the channel ({}) is a Bernoulli erasure channel",
                        sc.channel
                    ),
                    erasure_p(sc).is_some(),
                ),
            ];
            if let Some(v) = mss(sc) {
                c.push((
                    format!("rho^2 pbar = {}, needs < 1", near_one(v.effective)),
                    v.criterion_ok,
                ));
            }
            (
                "Theorem 2 (erasure algorithm, mean-square stability)".to_string(),
                c,
            )
        }
        Rule::Lfse => (
            "LFSE (CDC 2016): static network, no losses".to_string(),
            vec![
                (
                    format!(
                        "threshold m f + 1 = {thr}, needs at least 2f + 1 = {}",
                        2 * sc.f + 1
                    ),
                    thr > 2 * sc.f,
                ),
                robust_cond,
                flocal_cond,
                (
                    format!("the channel ({}) is perfect", sc.channel),
                    window == Some(0),
                ),
            ],
        ),
        Rule::Mean => (
            "plain average: no resilience guarantee, correct only without adversaries".to_string(),
            vec![
                (
                    "no node is compromised".to_string(),
                    sc.adversaries.is_empty(),
                ),
                robust_cond,
                (
                    format!(
                        "the channel ({}) keeps every link up in every window of T+1 rounds",
                        sc.channel
                    ),
                    window.is_some(),
                ),
            ],
        ),
    };
    let holds = conditions.iter().all(|(_, ok)| *ok);
    Guarantee {
        claim,
        holds,
        conditions,
    }
}

/// Theorem 2's `m >= 3`: Remark 8 needs it against silent adversaries, so with `f = 0`
/// (where `pbar = p`, Remark 7) it is not a condition.
fn m_condition(m: usize, f: usize) -> (String, bool) {
    if f == 0 {
        (
            format!("f = 0: m >= 3 is not needed (Remarks 7, 8); m = {m}"),
            true,
        )
    } else {
        (format!("m = {m}, needs at least 3 (Remark 8)"), m >= 3)
    }
}

/// `rho^2 pbar` with four decimals, or eight when four would print 1.0000: the digits then
/// show which side of 1 it is on (p = 0.326459 on theorem2-worst-case is 0.99999812).
fn near_one(x: f64) -> String {
    let short = format!("{x:.4}");
    if short == "1.0000" {
        format!("{x:.8}")
    } else {
        short
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn m_at_least_3_is_a_condition_only_with_adversaries() {
        assert!(m_condition(1, 0).1);
        assert!(m_condition(2, 0).1);
        assert!(!m_condition(2, 1).1);
        assert!(m_condition(3, 1).1);
        assert!(m_condition(2, 1).0.contains("Remark 8"));
        // The verdict of the theory module agrees.
        for (m, f) in [(1, 0), (2, 0), (2, 1), (3, 1), (3, 2)] {
            assert_eq!(
                m_condition(m, f).1,
                MssVerdict::new(1.1, 0.1, f as u64, m as u64).m_ok,
                "m = {m}, f = {f}"
            );
        }
    }
}
