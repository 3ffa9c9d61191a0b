//! One test per scenario in `configs/`: each asserts the outcome the paper predicts.

use secest::channel::ChannelModel;
use secest::rules::Rule;
use secest::theory::MssVerdict;
use secest_tests::{config, run};

fn assert_converges(name: &str) -> secest_tests::Run {
    let r = run(config(name));
    let (node, err) = r.worst();
    assert!(
        r.converged(),
        "{name}: node {node} ends with relative error {err:e}"
    );
    assert!(r.design.is_robust(), "{name}: the design should be robust");
    assert!(r.design.f_local_violations.is_empty());
    secest_tests::assert_adversaries_reach_someone(&r);
    r
}

fn assert_fails(r: &secest_tests::Run) {
    let (node, err) = r.worst();
    assert!(
        !r.converged(),
        "{}: expected no convergence, yet the worst node {node} reaches {err:e}",
        r.scenario.name
    );
}

#[test]
fn quickstart_converges() {
    let r = assert_converges("quickstart");
    let c = r.outcome.channel_totals();
    assert!(c.dropped > 0, "the random schedule takes links down");
}

/// Theorem 1: convergence, and eq. (conv_rate) for every regular non-source node, at every
/// round where the bound is well above the floating-point floor.
#[test]
fn theorem1_schedule_converges_within_the_rate_bound() {
    let r = assert_converges("theorem1-schedule");
    let sc = &r.scenario;
    let ChannelModel::Schedule(secest::channel::Schedule::Periodic { t }) = sc.channel else {
        panic!("theorem1-schedule uses a periodic schedule");
    };
    let nodes = sc.graph.len() as u64;
    let f = sc.f as u64;
    let mut checked = 0usize;
    let mut tightest = f64::INFINITY;
    let constants = r.trace.theorem1(&r.design, f, t);
    assert_eq!(
        constants.len(),
        r.design.medags.len(),
        "constants for every mode"
    );
    for medag in &r.design.medags {
        let j = medag.mode;
        let th = constants
            .iter()
            .find(|(m, _)| *m == j)
            .map(|(_, th)| *th)
            .unwrap();
        assert!(th.gamma < 1.0 && th.beta > 0.0);
        let lambda = th.lambda;
        let scale = |k: u64| r.trace.modal_state(k, j).abs().max(1.0);
        let width = (nodes - (2 * f + 1)) as f64;
        for i in 0..sc.graph.len() {
            let Some(q) = medag.level[i] else {
                panic!("node {i} unplaced")
            };
            if q == 0 || !r.design.regular[i] {
                continue;
            }
            // Floor: rounding noise of the sources, amplified as the bound's own factor.
            let amp = (width * lambda.abs().powi((t + 1) as i32)).powi(q as i32);
            for k in 0..sc.rounds {
                let Some(bound) = th.bound(q as u64, k) else {
                    continue;
                };
                let slack = amp * 1e-14 * scale(k);
                if bound < 1e3 * slack {
                    continue;
                }
                let e = r.trace.modal_error(k, i, j);
                assert!(
                    e <= bound + slack,
                    "mode {j}, node {i} at level {q}, round {k}: error {e:e} above the Theorem 1 bound {bound:e}"
                );
                checked += 1;
                tightest = tightest.min(bound / e.max(1e-300));
            }
        }
    }
    eprintln!("Theorem 1 bound checked at {checked} (node, round) pairs; tightest bound/error ratio {tightest:.3e}");
    assert!(
        checked > 500,
        "the bound was checked at only {checked} (node, round) pairs"
    );
}

#[test]
fn corollary1_delay_converges() {
    let r = assert_converges("corollary1-delay");
    let c = r.outcome.channel_totals();
    assert!(c.delayed > 0 && c.dropped == 0, "{c:?}");
}

#[test]
fn proposition1_erasure_delay_converges() {
    let r = assert_converges("proposition1-erasure-delay");
    let c = r.outcome.channel_totals();
    assert!(c.delayed > 0 && c.dropped > 0, "{c:?}");
    // The garbage adversary's NaN, inf and bytes reached its neighbours and were refused.
    let refused: u64 = r
        .outcome
        .node_stats
        .iter()
        .map(|s| s.undecodable + s.non_finite_values)
        .sum();
    assert!(refused > 0);
}

/// Theorem 2: mean-square stability. Every seed converges, and the empirical mean-square
/// relative error over seeds falls as the rounds go on.
#[test]
fn theorem2_erasure_is_mean_square_stable() {
    let base = config("theorem2-erasure");
    let ChannelModel::Erasure { p } = base.channel else {
        panic!()
    };
    let v = MssVerdict::new(
        base.system.spectral_radius(),
        p,
        base.f as u64,
        base.m as u64,
    );
    assert!(v.holds(), "{v:?}");
    let checkpoints = [20u64, 60, 150, 299];
    let mut ms = vec![0.0; checkpoints.len()];
    let seeds = 12;
    for seed in 0..seeds {
        let mut sc = base.clone();
        sc.seed = 1000 + seed;
        let r = run(sc);
        let (node, err) = r.worst();
        assert!(r.converged(), "seed {seed}: node {node} ends with {err:e}");
        for (c, &k) in checkpoints.iter().enumerate() {
            let (_, rel) = r.trace.round_errors(k);
            let regular: Vec<f64> = (0..rel.len())
                .filter(|&i| r.design.regular[i])
                .map(|i| rel[i] * rel[i])
                .collect();
            ms[c] += regular.iter().sum::<f64>() / regular.len() as f64 / seeds as f64;
        }
        let t = r.outcome.channel_totals();
        let rate = t.dropped as f64 / t.sent as f64;
        assert!((rate - p).abs() < 0.03, "erasure rate {rate} vs p = {p}");
    }
    for w in ms.windows(2) {
        assert!(w[1] < w[0], "mean-square error should fall: {ms:?}");
    }
}

/// Example 1: the clique is not strongly 3-robust w.r.t. its two sources, and the
/// conflicting-source attack keeps the non-sources from converging.
#[test]
fn example1_is_impossible() {
    let sc = config("example1-impossible");
    let r = run(sc);
    assert!(!r.design.is_robust());
    assert_eq!(r.design.medags[0].witness, vec![2, 3, 4, 5, 6, 7]);
    assert_fails(&r);
    for (i, e) in r.final_regular_errors() {
        if i >= 2 {
            assert!(
                e > 0.5,
                "non-source node {i} should stay far off, got {e:e}"
            );
        } else {
            assert!(e < 1e-9, "the regular source {i} tracks the plant itself");
        }
    }
}

/// Remark 8: with m = 2, a silent adversary leaves node 4 running open loop forever.
#[test]
fn remark_silent_m2_leaves_a_node_open_loop() {
    let r = run(config("remark-silent-m2"));
    assert_fails(&r);
    let stats = r.outcome.node_stats[4];
    assert_eq!(
        stats.open_loop_updates, r.scenario.rounds,
        "node 4 never gets 2f+1 values"
    );
    let (_, rel) = r.trace.final_errors();
    assert!(
        rel[4] > 0.5,
        "node 4 keeps its initial estimate 0 (times lambda^k): {}",
        rel[4]
    );
    let v = MssVerdict::new(r.scenario.system.spectral_radius(), 0.05, 1, 2);
    assert_eq!(v.pbar, 1.0);
    assert!(!v.holds());
}

/// The mean is pulled away by one adversary; SW-LFSE on the same scenario is not.
#[test]
fn baseline_mean_is_pulled_away_where_sw_lfse_is_not() {
    let sc = config("baseline-mean");
    let r = run(sc.clone());
    secest_tests::assert_adversaries_reach_someone(&r);
    assert_fails(&r);
    let mut fixed = sc;
    fixed.rule = Rule::SwLfse;
    let r = run(fixed);
    assert!(
        r.converged(),
        "sw-lfse on the baseline-mean scenario: {:?}",
        r.worst()
    );
}

/// LFSE without memory fails on a schedule where SW-LFSE converges.
#[test]
fn baseline_lfse_fails_on_a_schedule_where_sw_lfse_converges() {
    let sc = config("baseline-lfse-schedule");
    assert_fails(&run(sc.clone()));
    let mut fixed = sc;
    fixed.rule = Rule::SwLfse;
    let r = run(fixed);
    assert!(
        r.converged(),
        "sw-lfse on the baseline-lfse-schedule scenario: {:?}",
        r.worst()
    );
}
