//! Theorem 2, measured so that it can fail: the absolute mean-square modal error over seeds
//! of the nodes of `theorem2-worst-case` (exactly `m f + 1` MEDAG neighbours, `f` of them
//! silent, so each runs open loop with probability exactly `pbar`) decays where
//! `rho^2 pbar < 1` and grows where `rho^2 pbar > 1`, at the rate the paper's recursion
//! predicts; and with too few seeds for the horizon the estimate says so. The same for
//! `oscillating-erasure`, whose plant is a complex pair (`rho = |lambda|`, the error the
//! pair's 2-norm).

use secest::channel::ChannelModel;
use secest::mss::{estimate, groups, mean_with_ci, squared_errors, MsEstimate, Trend, Window};
use secest::sim::{simulate, Design, Scenario};
use secest::theory::pbar;
use secest::trace::ErrorTrace;
use secest_tests::config;

/// The squared errors of the non-source group per seed, and the sources' error per round.
fn monte_carlo(p: f64, rounds: u64, seeds: u64) -> (Scenario, Vec<Vec<f64>>, Vec<f64>) {
    monte_carlo_of("theorem2-worst-case", p, rounds, seeds)
}

/// A mode's error at node `i`: for a complex pair, the 2-norm of its two coordinates'.
fn block_error(trace: &ErrorTrace, k: u64, i: usize) -> f64 {
    if trace.modal().has_pairs() {
        trace.modal_error(k, i, 0).hypot(trace.modal_error(k, i, 1))
    } else {
        trace.modal_error(k, i, 0)
    }
}

fn monte_carlo_of(
    name: &str,
    p: f64,
    rounds: u64,
    seeds: u64,
) -> (Scenario, Vec<Vec<f64>>, Vec<f64>) {
    let mut sc = config(name);
    sc.channel = ChannelModel::Erasure { p };
    sc.rounds = rounds;
    let design = Design::new(&sc).unwrap();
    let group = groups(&design)
        .into_iter()
        .find(|g| g.level.is_none())
        .unwrap();
    assert_eq!(group.nodes, vec![4, 5]);
    for &i in &group.nodes {
        let c = &design.plans[i].consensus[0];
        assert_eq!(c.neighbours, vec![0, 1, 2, 3], "exactly m f + 1 neighbours");
    }
    let mut samples = Vec::new();
    let mut source = Vec::new();
    for s in 0..seeds {
        sc.seed = 1 + s;
        let mut trace = ErrorTrace::new(&sc, &design);
        simulate(&sc, &design, &mut trace).unwrap();
        samples.push(squared_errors(&trace, &group));
        if s == 0 {
            source = (0..rounds).map(|k| block_error(&trace, k, 0)).collect();
            // Round 0's error is the initial state's (every estimate starts at 0).
            source.insert(0, block_error(&trace, 0, 4));
        }
    }
    (sc, samples, source)
}

/// The paper's recursion with equality (eq. stoch_err2, one listened-to neighbour):
/// `sigma[k+1] = lambda^2 pbar sigma[k] + lambda^2 (1 - pbar) e_src[k]^2`, `sigma[0] = z0^2`.
fn model(lambda: f64, q: f64, z0: f64, source: &[f64]) -> Vec<f64> {
    let mut s = vec![z0 * z0];
    for k in 0..source.len() - 1 {
        let next = lambda * lambda * (q * s[k] + (1.0 - q) * source[k] * source[k]);
        s.push(next);
    }
    s
}

fn check(p: f64, rounds: u64, seeds: u64, want: Trend) -> MsEstimate {
    check_of("theorem2-worst-case", p, rounds, seeds, want)
}

fn check_of(name: &str, p: f64, rounds: u64, seeds: u64, want: Trend) -> MsEstimate {
    let (sc, samples, mut source) = monte_carlo_of(name, p, rounds, seeds);
    let z0 = source.remove(0);
    // `rho`: the block's |lambda| (for a pair, not its real part).
    let lambda = sc.system.modal().modulus(0);
    let q = pbar(p, sc.f as u64, sc.m as u64);
    let est = estimate(
        &samples,
        Window::Supported {
            from: 1,
            to: rounds - 1,
        },
    );
    let (from, to) = est.window.expect("a window");
    let sigma = model(lambda, q, z0, &source);
    let ln = |v: &[f64]| -> f64 {
        // The same least-squares fit on the model.
        let n = (to - from + 1) as f64;
        let xs: Vec<f64> = (from..=to).map(|k| k as f64).collect();
        let ys: Vec<f64> = (from..=to).map(|k| v[k as usize].ln()).collect();
        let (sx, sy) = (xs.iter().sum::<f64>(), ys.iter().sum::<f64>());
        let sxx = xs.iter().map(|x| x * x).sum::<f64>();
        let sxy = xs.iter().zip(&ys).map(|(x, y)| x * y).sum::<f64>();
        ((n * sxy - sx * sy) / (n * sxx - sx * sx)).exp()
    };
    let predicted = ln(&sigma);
    eprintln!(
        "p = {p}: rho^2 pbar = {:.4}; measured growth of E|e|^2 {:.4} [{:.4}, {:.4}] over rounds {from}..{to} with {seeds} seeds, the recursion predicts {predicted:.4}; {} ({})",
        lambda * lambda * q,
        est.growth,
        est.growth_ci.0,
        est.growth_ci.1,
        est.trend.as_str(),
        est.note
    );
    assert_eq!(est.trend, want, "p = {p}: {}", est.note);
    assert!(
        est.growth_ci.0 <= predicted && predicted <= est.growth_ci.1,
        "p = {p}: the recursion's growth {predicted:.4} is outside the measured interval {:?}",
        est.growth_ci
    );
    // The sample mean follows the recursion round by round: the recursion's value lies in
    // the bootstrap interval of the mean, widened by half (about a 3-sigma band).
    let ks: Vec<u64> = (from..=to).collect();
    for (&k, (m, lo, hi)) in ks.iter().zip(mean_with_ci(&samples, &ks)) {
        // (Plus rounding: in round 1 every seed has the same error.)
        let (s, eps) = (sigma[k as usize], 1e-9 * sigma[k as usize]);
        assert!(
            m - 1.5 * (m - lo) - eps <= s && s <= m + 1.5 * (hi - m) + eps,
            "p = {p}, round {k}: E|e|^2 measured {m:e} [{lo:e}, {hi:e}], recursion {s:e}"
        );
    }
    est
}

#[test]
fn mean_square_error_decays_below_the_threshold() {
    // rho^2 pbar = 1.44 (1 - 0.8^3) = 0.703.
    let est = check(0.2, 12, 20_000, Trend::Decays);
    assert!(est.growth_ci.1 < 0.8);
}

#[test]
fn mean_square_error_grows_above_the_threshold() {
    // rho^2 pbar = 1.44 (1 - 0.3^3) = 1.401.
    let est = check(0.7, 31, 1_000, Trend::Grows);
    assert!(est.growth_ci.0 > 1.3);
}

/// At p = 0.5 (rho^2 pbar = 1.26) the true E|e|^2 grows, but over rounds 20..60 200 seeds
/// show a *falling* sample mean: the streaks that carry it have probability 0.875^k. The
/// estimate must not call that stable.
#[test]
fn too_few_seeds_for_a_heavy_tail_give_no_verdict() {
    let (_, samples, mut source) = monte_carlo(0.5, 61, 200);
    source.remove(0);
    let fixed = estimate(&samples, Window::Fixed { from: 20, to: 60 });
    eprintln!(
        "p = 0.5, 200 seeds, rounds 20..60: growth {:.4} [{:.4}, {:.4}]; {} ({})",
        fixed.growth,
        fixed.growth_ci.0,
        fixed.growth_ci.1,
        fixed.trend.as_str(),
        fixed.note
    );
    assert!(fixed.growth < 1.0, "the trap: the sample mean falls");
    assert_eq!(fixed.trend, Trend::Undecided);
    assert!(fixed.note.contains("too few seeds"), "{}", fixed.note);
    // Where the seeds support it (the early rounds), the same samples show the growth.
    let early = estimate(&samples, Window::Supported { from: 1, to: 60 });
    eprintln!(
        "p = 0.5, 200 seeds, supported window {:?}: growth {:.4} [{:.4}, {:.4}]; {}",
        early.window,
        early.growth,
        early.growth_ci.0,
        early.growth_ci.1,
        early.trend.as_str()
    );
    assert_eq!(early.trend, Trend::Grows, "{}", early.note);
}

/// The complex pair `|lambda| = 1.2` at 30 degrees on the same network: Theorem 2's
/// criterion with `rho = |lambda|`. Below it (p = 0.2, `rho^2 pbar = 0.703`) the pair's
/// mean-square error decays, above it (p = 0.7, 1.401) it grows, at the rate of the
/// recursion with `|lambda|^2`; with the real part (`1.039^2 = 1.08`) in its place the
/// recursion would predict other growth factors, outside the measured intervals.
#[test]
fn a_complex_pairs_mean_square_error_follows_rho_equal_to_its_modulus() {
    let sc = config("oscillating-erasure");
    let modal = sc.system.modal();
    assert!(modal.has_pairs());
    assert!((modal.modulus(0) - 1.2).abs() < 1e-12);
    assert!((sc.system.spectral_radius() - 1.2).abs() < 1e-12);
    let est = check_of("oscillating-erasure", 0.2, 12, 20_000, Trend::Decays);
    assert!(est.growth_ci.1 < 0.9);
    let est = check_of("oscillating-erasure", 0.7, 31, 1_000, Trend::Grows);
    assert!(est.growth_ci.0 > 1.3);
}
