//! Noise (beyond the paper): the centralized Kalman filter, run beside every noisy
//! simulation with the plant's own noise draws, reaches its Riccati prediction across
//! seeds; the nodes' steady-state mean-square errors are stable across two sets of seeds; and
//! no node beats the centralized filter (it sees every regular measurement), while a filter
//! that saw less would.

use secest::sim::{simulate, Design};
use secest::trace::ErrorTrace;

const TEXT: &str = r#"
name = "noisy"
rounds = 240
f = 1
[system]
A = [[1.1, 0.0, 0.0], [0.0, -1.05, 0.0], [0.0, 0.0, 0.5]]
x0 = [1.0, 1.0, 1.0]
[[sensors]]
nodes = [0, 1, 2]
C = [[1.0, 0.0, 1.0]]
[[sensors]]
nodes = [4, 5, 6]
C = [[0.0, 1.0, 1.0]]
noise = 0.02
[graph]
kind = "complete"
nodes = 8
[[adversary]]
nodes = [2]
strategy = "bias"
offset = 0.02
[noise]
process = 0.001
measurement = 0.01
"#;

struct Stats {
    /// Per seed: the centralized filter's measured MSE per mode, and the largest regular
    /// node's MSE per mode.
    central: Vec<Vec<f64>>,
    worst_node: Vec<Vec<f64>>,
    predicted: Vec<f64>,
}

fn runs(seeds: std::ops::Range<u64>) -> Stats {
    let mut st = Stats {
        central: Vec::new(),
        worst_node: Vec::new(),
        predicted: Vec::new(),
    };
    for seed in seeds {
        let mut sc = scenario::parse(TEXT, "noisy").unwrap().scenario;
        sc.seed = seed;
        let design = Design::new(&sc).unwrap();
        let mut trace = ErrorTrace::new(&sc, &design).with_steady_mse(&sc, &design, 120);
        simulate(&sc, &design, &mut trace).unwrap();
        let m = trace.steady_mse().unwrap();
        let n = sc.system.dim();
        st.central
            .push((0..n).map(|j| m.centralized(j).unwrap().0).collect());
        st.predicted = (0..n).map(|j| m.centralized(j).unwrap().1).collect();
        st.worst_node.push(
            (0..n)
                .map(|j| {
                    (0..sc.graph.len())
                        .filter(|&i| design.regular[i])
                        .map(|i| m.node(i, j, n))
                        .fold(0.0, f64::max)
                })
                .collect(),
        );
    }
    st
}

/// Mean and standard error over seeds of column `j`.
fn mean_se(rows: &[Vec<f64>], j: usize) -> (f64, f64) {
    let v: Vec<f64> = rows.iter().map(|r| r[j]).collect();
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
    (m, (var / v.len() as f64).sqrt())
}

#[test]
fn the_yardstick_meets_its_prediction_and_the_nodes_are_stable_across_seed_sets() {
    let a = runs(0..60);
    let b = runs(1000..1060);
    for j in 0..3 {
        let (m, se) = mean_se(&a.central, j);
        let p = a.predicted[j];
        assert!(
            (m - p).abs() < 4.0 * se,
            "mode {j}: the centralized filter measured {m:.4e} +- {se:.1e}, predicted {p:.4e}"
        );
        let (ma, sa) = mean_se(&a.worst_node, j);
        let (mb, sb) = mean_se(&b.worst_node, j);
        assert!(
            (ma - mb).abs() < 4.0 * (sa * sa + sb * sb).sqrt(),
            "mode {j}: the worst node's MSE {ma:.4e} +- {sa:.1e} on one seed set, {mb:.4e} +- {sb:.1e} on another"
        );
        // No estimator of the same measurements beats the optimal one in expectation.
        assert!(
            ma >= p - 4.0 * sa,
            "mode {j}: a node's MSE {ma:.4e} +- {sa:.1e} below the centralized prediction {p:.4e}"
        );
    }
}

/// Per seed, every (node, mode) steady-state MSE of `text` (with `rule` and `offset` for the
/// adversary's bias), and what `secest::msetheory` says for the SW-LFSE design of `text`.
fn per_pair(
    text: &str,
    seeds: std::ops::Range<u64>,
    edit: impl Fn(&mut secest::sim::Scenario),
) -> (Vec<Vec<f64>>, Vec<secest::msetheory::MseTheory>, Vec<bool>) {
    let base = scenario::parse(text, "noisy").unwrap().scenario;
    let theory = secest::msetheory::steady_mse_theory(&base, &Design::new(&base).unwrap())
        .expect("a noisy plant");
    let n = base.system.dim();
    let regular: Vec<bool> = Design::new(&base).unwrap().regular;
    let mut rows = Vec::new();
    for seed in seeds {
        let mut sc = base.clone();
        sc.seed = seed;
        edit(&mut sc);
        let design = Design::new(&sc).unwrap();
        let mut trace = ErrorTrace::new(&sc, &design).with_steady_mse(&sc, &design, sc.rounds / 2);
        simulate(&sc, &design, &mut trace).unwrap();
        let m = trace.steady_mse().unwrap();
        rows.push(
            (0..sc.graph.len() * n)
                .map(|p| m.node(p / n, p % n, n))
                .collect(),
        );
    }
    let flat = theory.into_iter().flatten().collect();
    let regular = regular
        .iter()
        .flat_map(|&r| std::iter::repeat_n(r, n))
        .collect();
    (rows, flat, regular)
}

/// What the theory says with noise (docs/model.md, "What the theory gives with noise"): the
/// local observers' steady-state MSE is their Lyapunov prediction (within 4 standard errors
/// over 40 seeds), and a consensus node's stays below the hull-argument bound, on a perfect
/// channel and on one that delays by up to 2 rounds (the bound's `lambda^(2 tau)` terms).
/// The bound is not vacuous: the mean rule under a large bias breaks it.
#[test]
fn local_observers_meet_their_lyapunov_prediction_and_consensus_its_bound() {
    let delayed = TEXT.replace("[noise]", "[channel]\nmodel = \"delay\"\nT = 2\n[noise]");
    for text in [TEXT, delayed.as_str()] {
        let (rows, theory, regular) = per_pair(text, 0..40, |_| {});
        let (mut exact, mut bounds) = (0, 0);
        for (p, t) in theory.iter().enumerate() {
            let (m, se) = mean_se(&rows, p);
            match t {
                secest::msetheory::MseTheory::Exact(v) => {
                    exact += 1;
                    assert!(
                        (m - v).abs() < 4.0 * se,
                        "pair {p}: measured {m:.4e} +- {se:.1e}, Lyapunov {v:.4e}"
                    );
                }
                secest::msetheory::MseTheory::Bound(b) => {
                    bounds += 1;
                    assert!(
                        m <= b + 4.0 * se,
                        "pair {p}: measured {m:.4e} +- {se:.1e}, bound {b:.4e}"
                    );
                }
                secest::msetheory::MseTheory::None(why) => {
                    assert!(!regular[p], "pair {p} is regular, yet no statement: {why}")
                }
            }
        }
        // Node 2 is the adversary. 0, 1 see mode 0 and 4-6 mode 1, each with the stable mode
        // 2, which 3 and 7 estimate open loop: 2 + 2 + 3 x 2 + 2 exact predictions; the
        // consensus pairs are mode 0 at 3-7 and mode 1 at 0, 1, 3, 7: 9 bounds. Every
        // regular pair has a statement.
        assert_eq!((exact, bounds), (12, 9));
    }
    // The mean rule with a bias far outside the honest spread: some node beyond its bound.
    let (rows, theory, _) = per_pair(TEXT, 0..10, |sc| {
        sc.rule = secest::rules::Rule::Mean;
        for (_, s) in sc.adversaries.iter_mut() {
            *s = secest::adversary::Strategy::Bias { offset: 1.0 };
        }
    });
    let broken = theory.iter().enumerate().any(|(p, t)| match t {
        secest::msetheory::MseTheory::Bound(b) => mean_se(&rows, p).0 > 10.0 * b,
        _ => false,
    });
    assert!(
        broken,
        "the mean under attack stays within the SW-LFSE bounds: the bound says nothing"
    );
}

/// The same with an oscillating plant (beyond Assumption 1): the pair `|lambda| = 1.05` at
/// 30 degrees, seen by nodes 0-2 (2 is the adversary), estimated by consensus at 3-7, and a
/// stable mode. The sources' per-coordinate MSE is their Lyapunov prediction (the observer's
/// `M_O` holds the block), and a consensus node's per-coordinate MSE stays below the block's
/// bound (on the sum of the two coordinates' MSEs, with `|lambda|`), on a perfect channel
/// and with delays up to 2 rounds (`B^tau` rescaling).
#[test]
fn a_complex_pair_meets_its_lyapunov_prediction_and_its_block_bound() {
    let pair = TEXT
        .replace(
            "A = [[1.1, 0.0, 0.0], [0.0, -1.05, 0.0], [0.0, 0.0, 0.5]]",
            "A = [[0.9093266739736606, -0.525, 0.0], [0.525, 0.9093266739736606, 0.0], [0.0, 0.0, 0.5]]",
        )
        .replace("C = [[0.0, 1.0, 1.0]]", "C = [[0.0, 0.0, 1.0]]");
    assert_ne!(pair, TEXT);
    let delayed = pair.replace("[noise]", "[channel]\nmodel = \"delay\"\nT = 2\n[noise]");
    for text in [pair.as_str(), delayed.as_str()] {
        let (rows, theory, regular) = per_pair(text, 0..40, |_| {});
        let (mut exact, mut bounds) = (0, 0);
        for (p, t) in theory.iter().enumerate() {
            let (m, se) = mean_se(&rows, p);
            match t {
                secest::msetheory::MseTheory::Exact(v) => {
                    exact += 1;
                    assert!(
                        (m - v).abs() < 4.0 * se,
                        "pair {p}: measured {m:.4e} +- {se:.1e}, Lyapunov {v:.4e}"
                    );
                }
                secest::msetheory::MseTheory::Bound(b) => {
                    bounds += 1;
                    assert!(
                        m <= b + 4.0 * se,
                        "pair {p}: measured {m:.4e} +- {se:.1e}, bound {b:.4e}"
                    );
                }
                secest::msetheory::MseTheory::None(why) => {
                    assert!(!regular[p], "pair {p} is regular, yet no statement: {why}")
                }
            }
        }
        // 0, 1 see the pair (2 coordinates) and the stable mode; 3-7 the stable mode alone:
        // 2 x 3 + 5 exact predictions; the pair at 3-7 by consensus: 5 x 2 bounds.
        assert_eq!((exact, bounds), (11, 10));
    }
}

/// The paper's Remark on weights: inverse-variance weights after trimming
/// (`configs/weighted-trimming.toml`: precise and poor sources, a biased precise source,
/// delays up to 2 rounds) lower the consensus nodes' steady-state MSE well below the uniform
/// average's (the two 4-standard-error intervals over 20 seeds are apart), and keep it below
/// the hull-argument bound, also against a stealthy adversary that sits at the edge of the
/// regular values and a large bias (trimmed). Nothing an adversary sends changes a weight.
#[test]
fn inverse_variance_weights_lower_the_steady_state_error_without_losing_resilience() {
    let text = scenario::embedded("weighted-trimming").unwrap();
    let consensus: Vec<usize> = (6..12).collect();
    let mse_of = |rows: &[Vec<f64>]| -> Vec<f64> {
        // Per seed: the consensus nodes' average MSE (one mode: pair index = node).
        rows.iter()
            .map(|r| consensus.iter().map(|&i| r[i]).sum::<f64>() / consensus.len() as f64)
            .collect()
    };
    let stats = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
        (m, (var / v.len() as f64).sqrt())
    };
    let uniform = |sc: &mut secest::sim::Scenario| sc.weights = secest::sim::TrimWeights::Uniform;
    let (rows_w, theory, _) = per_pair(text, 0..20, |_| {});
    let (rows_u, _, _) = per_pair(text, 0..20, uniform);
    let (mw, sw) = stats(&mse_of(&rows_w));
    let (mu, su) = stats(&mse_of(&rows_u));
    eprintln!(
        "consensus nodes' steady-state MSE: inverse-variance {mw:.3e} +- {sw:.1e}, uniform {mu:.3e} +- {su:.1e} ({:.1}x lower)",
        mu / mw
    );
    assert!(
        mw + 4.0 * sw < mu - 4.0 * su,
        "inverse-variance {mw:e} +- {sw:e} is not below uniform {mu:e} +- {su:e}"
    );
    // Resilience: the bound holds with the weights, whatever the attack.
    let attacks = [
        secest::adversary::Strategy::Stealthy {
            side: secest::adversary::Side::High,
        },
        secest::adversary::Strategy::Bias { offset: 1e3 },
    ];
    for attack in attacks {
        let (rows, _, _) = per_pair(text, 0..20, |sc| {
            for (_, s) in sc.adversaries.iter_mut() {
                *s = attack.clone();
            }
        });
        for &i in &consensus {
            let Some(b) = theory[i].value() else {
                panic!("node {i}: no bound")
            };
            let (m, se) = mean_se(&rows, i);
            assert!(
                m <= b + 4.0 * se,
                "{attack:?}, node {i}: measured {m:.4e} +- {se:.1e}, bound {b:.4e}"
            );
        }
    }
    // Without noise there is no variance to weigh by: refused, naming the field.
    let quiet = text
        .replace("[noise]", "[options]")
        .replace("process = 0.001\nmeasurement = 0.01", "");
    let quiet = quiet
        .lines()
        .filter(|l| !l.starts_with("noise = "))
        .collect::<Vec<_>>()
        .join("\n");
    let err = scenario::parse(&quiet, "quiet").map(|_| ()).unwrap_err();
    assert_eq!(err.field.as_deref(), Some("algorithm.weights"), "{err}");
}
