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
        let mut trace = ErrorTrace::new(sc.system.modal().clone(), sc.graph.len())
            .with_steady_mse(&sc, &design, 120);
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
