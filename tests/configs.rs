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

/// Theorem 1 (and Corollary 1 / Proposition 1 with `T` the delay bound): eq. (conv_rate)
/// for every regular non-source node, at every round where the bound is well above the
/// rounding floor of `z = V x`; and the bound is not vacuous: on every mode its tightest
/// ratio to the measured error is within a few orders of magnitude (the slack is printed).
fn assert_rate_bound(name: &str) {
    let r = assert_converges(name);
    let sc = &r.scenario;
    let t = sc
        .channel
        .window_guarantee()
        .unwrap_or_else(|| panic!("{name}: a windowed channel"));
    let nodes = sc.graph.len() as u64;
    let f = sc.f as u64;
    let constants = r.trace.theorem1(&r.design, f, t);
    // What the tool reports (summary.json's `theorem1`), compared below with this test's own
    // count.
    let reported = r
        .trace
        .theorem1_check(&r.design, &constants, &r.design.regular);
    // (A complex pair's two coordinates share a MEDAG: checked once.)
    let pairs = r
        .design
        .medags
        .iter()
        .filter(|m| match r.trace.modal().block_of(m.mode) {
            Some(&secest::realform::Block::Pair { at, .. }) => at != m.mode,
            _ => false,
        })
        .count();
    assert_eq!(
        reported.len(),
        r.design.medags.len() - pairs,
        "{name}: a check per mode, one per pair"
    );
    assert_eq!(
        constants.len(),
        r.design.medags.len(),
        "{name}: constants for every mode"
    );
    for medag in &r.design.medags {
        let j = medag.mode;
        let th = constants
            .iter()
            .find(|(m, _)| *m == j)
            .map(|(_, th)| *th)
            .unwrap();
        assert!(th.gamma < 1.0 && th.beta > 0.0);
        // beta is fitted on the sources' observer errors: it is a modest constant, not a
        // number inflated by rounding noise.
        assert!(
            th.beta < 1e3,
            "{name}, mode {j}: beta = {:e} (rounding in the fit?)",
            th.beta
        );
        let _ = nodes;
        let (mut checked, mut tightest) = (0usize, f64::INFINITY);
        for i in 0..sc.graph.len() {
            let Some(q) = medag.level[i] else {
                panic!("{name}: node {i} unplaced")
            };
            if q == 0 || !r.design.regular[i] {
                continue;
            }
            // Floor: the rounding of z = V x, amplified by at most |lambda|^(T+1) per level
            // (sqrt(2) more for a pair), and each level's own.
            let c = if th.pair { 2f64.sqrt() } else { 1.0 };
            let amp = (q + 1) as f64 * (c * th.lambda.abs().powi((t + 1) as i32)).powi(q as i32);
            for k in 0..sc.rounds {
                let Some(bound) = th.bound(q as u64, k) else {
                    continue;
                };
                let floor = r.trace.error_floor(k, j);
                let slack = amp * floor;
                if bound < 1e3 * slack {
                    continue;
                }
                // A complex pair's bound is on the 2-norm of its error (both coordinates).
                let e = match r.trace.modal().block_of(j) {
                    Some(&secest::realform::Block::Pair { at, .. }) if th.pair => r
                        .trace
                        .modal_error(k, i, at)
                        .hypot(r.trace.modal_error(k, i, at + 1)),
                    _ => r.trace.modal_error(k, i, j),
                };
                assert!(
                    e <= bound + slack,
                    "{name}, mode {j}, node {i} at level {q}, round {k}: error {e:e} above the Theorem 1 bound {bound:e}"
                );
                checked += 1;
                if e > 1e3 * floor {
                    tightest = tightest.min(bound / e);
                }
            }
        }
        let Some(mine) = reported.iter().find(|c| c.mode == j) else {
            continue;
        };
        assert_eq!(
            (mine.checked, mine.violations, mine.first_violation),
            (checked as u64, 0, None),
            "{name}, mode {j}: the reported check"
        );
        assert_eq!(
            mine.tightest.unwrap_or(f64::INFINITY),
            tightest,
            "{name}, mode {j}"
        );
        eprintln!(
            "{name}, mode {j} (lambda = {}): beta = {:.3}, gamma = {:.3}; bound checked at {checked} (node, round) pairs; tightest bound/error {tightest:.3e}",
            th.lambda, th.beta, th.gamma
        );
        assert!(
            checked > 100,
            "{name}, mode {j}: the bound was checked at only {checked} (node, round) pairs"
        );
        assert!(
            tightest < 1e4,
            "{name}, mode {j}: the bound is {tightest:e} times the largest error: vacuous"
        );
    }
}

#[test]
fn theorem1_schedule_converges_within_the_rate_bound() {
    assert_rate_bound("theorem1-schedule");
}

#[test]
fn quickstart_converges_within_the_rate_bound() {
    assert_rate_bound("quickstart");
}

/// The reported check can fail: with `beta` a millionth of its fit the bound falls under the
/// errors, and the check counts the pairs above it and names the earliest.
#[test]
fn theorem1_check_fails_on_a_bound_too_small() {
    let r = run(config("quickstart"));
    let t = r.scenario.channel.window_guarantee().unwrap();
    let mut constants = r.trace.theorem1(&r.design, r.scenario.f as u64, t);
    let honest = r
        .trace
        .theorem1_check(&r.design, &constants, &r.design.regular);
    assert!(honest.iter().all(|c| c.violations == 0 && c.checked > 100));
    for (_, th) in &mut constants {
        th.beta *= 1e-6;
    }
    let broken = r
        .trace
        .theorem1_check(&r.design, &constants, &r.design.regular);
    for c in &broken {
        assert!(
            c.violations > 0,
            "mode {}: no violation of a bound 1e-6 too small",
            c.mode
        );
        let v = c.first_violation.unwrap();
        assert!(v.error > v.bound && v.level >= 1, "{v:?}");
        // The earliest: no pair of an earlier round is above its bound.
        let medag = r.design.medags.iter().find(|m| m.mode == c.mode).unwrap();
        for k in 0..v.round {
            for i in 0..r.scenario.graph.len() {
                let Some(q) = medag.level[i].filter(|&q| q >= 1 && r.design.regular[i]) else {
                    continue;
                };
                if let Some(b) = c.constants.bound(q as u64, k) {
                    let th = c.constants;
                    let amp =
                        (q + 1) as f64 * th.lambda.abs().powi((th.t + 1) as i32).powi(q as i32);
                    let slack = amp * r.trace.error_floor(k, c.mode);
                    let e = r.trace.modal_error(k, i, c.mode);
                    assert!(
                        b < 1e3 * slack || e <= b + slack,
                        "node {i} round {k}: {e:e} > {b:e}, before the first violation"
                    );
                }
            }
        }
    }
}

/// A deadline run records a report that missed its deadline as zeros and the node as not
/// regular in that round: the check leaves those (node, round)s out (`unobserved`) and the
/// fit of `beta` does not see them, where judging the zeros would be a violation of the
/// theorem that never happened and a `beta` inflated by a source's missing rounds.
#[test]
fn rounds_without_a_nodes_report_are_left_out_of_theorem1_not_judged() {
    use secest::sim::{simulate, Design, RoundView, Sink};
    use secest::trace::ErrorTrace;
    struct Missing<'a> {
        trace: &'a mut ErrorTrace,
        nodes: Vec<usize>,
        rounds: std::ops::Range<u64>,
        marked: bool,
    }
    impl Sink for Missing<'_> {
        fn round(&mut self, view: &RoundView<'_>) {
            if !self.rounds.contains(&view.round) {
                return self.trace.round(view);
            }
            let n = view.z.len();
            let mut estimates = view.estimates.to_vec();
            let mut regular = view.regular.to_vec();
            for &i in &self.nodes {
                estimates[i * n..(i + 1) * n].fill(0.0);
                regular[i] &= !self.marked;
            }
            self.trace.round(&RoundView {
                estimates: &estimates,
                regular: &regular,
                ..*view
            });
        }
    }
    let sc = config("quickstart");
    let design = Design::new(&sc).unwrap();
    let t = sc.channel.window_guarantee().unwrap();
    let medag = &design.medags[0];
    let pick = |q: usize| {
        (0..sc.graph.len())
            .find(|&i| design.regular[i] && medag.level[i] == Some(q))
            .unwrap()
    };
    let (source, level1) = (pick(0), pick(1));
    let judge = |nodes: Vec<usize>, marked: bool| {
        let mut trace = ErrorTrace::new(&sc, &design);
        let mut sink = Missing {
            trace: &mut trace,
            nodes,
            rounds: 40..50,
            marked,
        };
        simulate(&sc, &design, &mut sink).unwrap();
        let constants = trace.theorem1(&design, sc.f as u64, t);
        let checks = trace.theorem1_check(&design, &constants, &design.regular);
        (trace, constants, checks)
    };
    let honest = secest_tests::run(sc.clone());
    let honest_constants = honest.trace.theorem1(&design, sc.f as u64, t);
    let (trace, constants, checks) = judge(vec![source, level1], true);
    assert!(!trace.observed(45, level1) && !trace.observed(40, source));
    assert!(trace.observed(39, level1) && trace.observed(50, level1));
    let adversary = design.regular.iter().position(|r| !r).unwrap();
    assert!(!trace.observed(0, adversary) && !trace.observed(299, adversary));
    assert_eq!(
        constants, honest_constants,
        "beta fitted without the missing rounds"
    );
    let mode0 = checks.iter().find(|c| c.mode == medag.mode).unwrap();
    assert_eq!(mode0.violations, 0, "{mode0:?}");
    assert!(mode0.unobserved > 0 && mode0.unobserved <= 10, "{mode0:?}");
    // The same zeros counted as the nodes' own estimates: the source's inflate beta (from
    // about 0.8 to about 1e4, which then hides everything), the level-1 node's alone are
    // violations.
    let beta = |cs: &[(usize, secest::theory::Theorem1)]| {
        cs.iter().find(|(j, _)| *j == medag.mode).unwrap().1.beta
    };
    let (_, constants, _) = judge(vec![source], false);
    assert!(
        beta(&constants) > 100.0 * beta(&honest_constants),
        "{constants:?}"
    );
    let (_, _, checks) = judge(vec![level1], false);
    let mode0 = checks.iter().find(|c| c.mode == medag.mode).unwrap();
    assert!(mode0.violations > 0, "{mode0:?}");
    assert_eq!(mode0.unobserved, 0);
}

/// Beyond Assumption 1: a complex pair (|lambda| = 1.05 at 30 degrees) beside a real mode,
/// with a two-faced source and forged fresh stamps, converges within Theorem 1's bound
/// (the pair's 2-norm, `sqrt(2)` more per level).
#[test]
fn oscillating_schedule_converges_within_the_rate_bound() {
    let r = run(config("oscillating-schedule"));
    assert!(r.scenario.system.modal().has_pairs());
    let plan = &r.design.plans[10];
    assert_eq!(plan.pairs.len(), 1, "one complex pair");
    assert!(
        plan.consensus.iter().any(|c| c.mode == 0) && plan.consensus.iter().any(|c| c.mode == 1),
        "node 10 estimates the pair by consensus"
    );
    assert_rate_bound("oscillating-schedule");
}

/// The oscillating plant against every adversary family, in place of the two-faced source
/// (node 1): SW-LFSE's block update keeps every regular node converging.
#[test]
fn oscillating_schedule_converges_against_every_adversary_family() {
    let base = scenario::embedded("oscillating-schedule").unwrap();
    let cut = base.find("[[adversary]]").unwrap();
    let families = [
        "strategy = \"silent\"",
        "strategy = \"constant\"\nvalue = 1e6",
        "strategy = \"bias\"\noffset = 3.0",
        "strategy = \"random\"\nscale = 10.0",
        "strategy = \"two-faced\"\noffset = 100.0",
        "strategy = \"stealthy\"\nside = \"low\"",
        "strategy = \"fresh-stale\"\nage = 8",
        "strategy = \"future-stamp\"\nahead = 3",
        "strategy = \"ancient-stamp\"\noffset = 5.0",
        "strategy = \"garbage\"\nkind = \"mixed\"",
        "strategy = \"conflicting-source\"\nx0 = [-5.0, 4.0, 1.0, 2.0]",
        "strategy = \"opportunist\"\noffset = 100.0",
        "strategy = \"freshest\"\noffset = 100.0",
    ];
    for family in families {
        let text = format!(
            "{}[[adversary]]\nnodes = [1]\n{family}\n\n[[adversary]]\nnodes = [12]\nstrategy = \"fresh-stale\"\nage = 5\n",
            &base[..cut]
        );
        let sc = scenario::parse(&text, family)
            .unwrap_or_else(|e| panic!("{e}"))
            .scenario;
        let r = run(sc);
        let (node, err) = r.worst();
        assert!(
            r.converged(),
            "{family}: node {node} ends with relative error {err:e}"
        );
    }
}

#[test]
fn corollary1_delay_converges_within_the_rate_bound() {
    assert_rate_bound("corollary1-delay");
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

/// Theorem 2: mean-square stability, measured as the theorem states it: the absolute
/// mean-square modal error over seeds of the non-source regular nodes (every MEDAG level)
/// decays, with a growth factor whose 95 % interval lies below 1, over as many rounds as the
/// seeds support. (The relative error, or the converged fraction, would show this at every
/// `p < 1`.) The erasure rate is the scenario's `p`.
#[test]
fn theorem2_erasure_is_mean_square_stable() {
    use secest::mss::{estimate, groups, squared_errors, Trend, Window};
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
    let design = secest::sim::Design::new(&base).unwrap();
    let groups = groups(&design);
    assert!(groups.len() > 1, "non-sources and their levels: {groups:?}");
    let seeds = 400;
    let mut samples = vec![Vec::new(); groups.len()];
    let mut sc = base.clone();
    sc.rounds = 80;
    for seed in 0..seeds {
        sc.seed = 1000 + seed;
        let r = run(sc.clone());
        for (g, group) in groups.iter().enumerate() {
            samples[g].push(squared_errors(&r.trace, group));
        }
        let t = r.outcome.channel_totals();
        let rate = t.dropped as f64 / t.sent as f64;
        assert!((rate - p).abs() < 0.03, "erasure rate {rate} vs p = {p}");
    }
    for (g, group) in groups.iter().enumerate() {
        let e = estimate(&samples[g], Window::Supported { from: 1, to: 79 });
        eprintln!(
            "{}: growth of E|e|^2 {:.4} [{:.4}, {:.4}] over {:?}; {} ({})",
            group.label(),
            e.growth,
            e.growth_ci.0,
            e.growth_ci.1,
            e.window,
            e.trend.as_str(),
            e.note
        );
        assert_eq!(e.trend, Trend::Decays, "{}: {}", group.label(), e.note);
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

/// Reproducer: Example 1 behind a faster mode. The whole-state relative error is dominated
/// by the 1.3 mode and falls below the tolerance, yet nodes 2..7 know nothing of the 1.2
/// mode: the per-mode verdict must say "not converged", on mode 1.
#[test]
fn a_slower_unestimated_mode_is_not_hidden_by_a_faster_one() {
    // However long the run: the faster mode's growth must not lift the slower one's rounding
    // floor over its whole value (at 400 rounds, a floor of `1e-13 ||V|| |x|` for every mode
    // passed `|z_1|` itself and the verdict read "converged").
    for rounds in [200, 400, 700] {
        let mut sc = config("hidden-slow-mode");
        sc.rounds = rounds;
        let r = run(sc);
        let k = r.trace.rounds - 1;
        assert!(!r.converged(), "{rounds} rounds: {:?}", r.verdict());
        for i in 2..8 {
            let e = r.trace.mode_rel_error(k, i, 1, r.scenario.tolerance);
            assert!(e > 0.5, "{rounds} rounds, node {i}, mode 1.2: {e:e}");
        }
    }
    let r = run(config("hidden-slow-mode"));
    assert!(!r.design.is_robust());
    let lambdas = r.scenario.system.lambdas();
    assert_eq!(lambdas, &[1.3, 1.2]);
    let k = r.trace.rounds - 1;
    let tol = r.scenario.tolerance;
    // The measure the verdict used to rest on says "converged" here.
    let (_, whole) = r.trace.final_errors();
    assert!(
        (2..8).all(|i| whole[i] < tol),
        "the whole-state relative error should be below {tol:e} (that is the trap): {whole:?}"
    );
    assert_fails(&r);
    let v = r.verdict();
    assert_eq!(v.worst.map(|w| w.1), Some(1), "{v:?}");
    for i in 2..8 {
        let e = r.trace.mode_rel_error(k, i, 1, tol);
        assert!(e > 0.5, "node {i}, mode 1.2: relative modal error {e:e}");
        let e0 = r.trace.mode_rel_error(k, i, 0, tol);
        assert!(e0 < tol, "node {i}, mode 1.3 (measured): {e0:e}");
    }
}

/// Reproducer (a review's): Example 1 behind a faster mode that shares a coordinate or a
/// sensor row with the hidden one, and a mode seen by nobody beside a fast one. The sources'
/// observers then couple the two modes, and the bound on their innovations' rounding (or on
/// that of `z = V x`) outgrew the hidden mode: consensus estimates of 0, or of the wrong
/// sign, read "converged" (at 400 rounds, from round 398 on; a mode nobody sees from round
/// 51). The floor a consensus node is judged with is now what the observers' own errors
/// show, and a floor as large as the mode excuses nothing (`secest::trace::swamped`).
#[test]
fn a_hidden_mode_coupled_to_a_faster_one_is_not_converged() {
    let hidden = scenario::embedded("hidden-slow-mode").unwrap();
    let variants = [
        // A non-diagonal A: the modes share the second coordinate.
        hidden
            .replace(
                "A = [[1.3, 0.0], [0.0, 1.2]]",
                "A = [[1.3, -0.1], [0.0, 1.2]]",
            )
            .replace("x0 = [1.0, 1.0]", "x0 = [2.0, 1.0]")
            .replace("C = [[1.0, 0.0]]\n", "C = [[1.0, -1.0]]\n")
            .replace("x0 = [1.0, -1.0]", "x0 = [0.0, -1.0]"),
        // The sources measure both modes in one row.
        hidden.replace("C = [[1.0, 0.0], [0.0, 1.0]]", "C = [[1.0, 1.0]]"),
    ];
    for (v, text) in variants.iter().enumerate() {
        assert_ne!(text, hidden, "variant {v} changes the scenario");
        for rounds in [400, 700] {
            let mut sc = scenario::parse(text, "hidden-coupled").unwrap().scenario;
            sc.rounds = rounds;
            let r = run(sc);
            let k = r.trace.rounds - 1;
            let lambdas = r.scenario.system.lambdas();
            let j = lambdas.iter().position(|&l| l == 1.2).unwrap();
            assert!(
                !r.converged(),
                "variant {v}, {rounds} rounds: {:?}",
                r.verdict()
            );
            // (The judged error, over the floor the observers show, is above the tolerance;
            // the estimate itself is no better than 0.)
            let z = r.trace.modal_state(k, j).abs();
            for i in 2..8 {
                let e = r.trace.modal_error(k, i, j);
                assert!(
                    e > 0.5 * z,
                    "variant {v}, {rounds} rounds, node {i}, mode 1.2: {e:e} of {z:e}"
                );
                let rel = r.trace.mode_rel_error(k, i, j, r.scenario.tolerance);
                assert!(
                    rel >= r.scenario.tolerance,
                    "variant {v}, {rounds} rounds, node {i}: {rel:e}"
                );
            }
            // The honest source still knows the hidden mode (unless the rounding of its
            // innovations swamps it too: the mixed row at 700 rounds): it is not what fails.
            if r.verdict().swamped > 0 {
                continue;
            }
            let e0 = r.trace.mode_rel_error(k, 0, j, r.scenario.tolerance);
            assert!(
                e0 < r.scenario.tolerance,
                "variant {v}, {rounds} rounds, node 0: {e0:e}"
            );
        }
    }
    // The 1.01 mode nobody measures, beside a mode 2 in its coordinates: the rounding of
    // `z = V x` passes it from round 52 on, when nothing can be judged of it (swamped).
    let nobody =
        "rounds = 80\nf = 1\n[system]\nA = [[2.0, 0.0], [1.0, 1.01]]\nx0 = [1.0, -200.0]\n\
        [[sensors]]\nnodes = \"all\"\nC = [[1.0, 0.0]]\n[graph]\nkind = \"complete\"\nnodes = 6\n";
    for rounds in [51, 80] {
        let mut sc = scenario::parse(nobody, "nobody").unwrap().scenario;
        sc.rounds = rounds;
        let r = run(sc);
        let v = r.verdict();
        assert!(!v.converged, "{rounds} rounds: {v:?}");
        assert_eq!(v.swamped > 0, rounds == 80, "{rounds} rounds: {v:?}");
    }
    // Rounding that the observers do show is still excused: the quickstart's slower modes
    // behind its 1.1 mode at 400 rounds.
    let mut sc = config("quickstart");
    sc.rounds = 400;
    let v = run(sc).verdict();
    assert!(v.converged && v.at_floor > 0 && v.swamped == 0, "{v:?}");
}

/// Reproducer: a marginal eigenvalue (1, computed as 0.9999999999999999 or so) is in
/// Lambda_U; the nodes that do not see it get it by consensus and converge.
#[test]
fn a_marginal_mode_is_estimated_by_consensus() {
    let r = run(config("marginal-mode"));
    let modal = r.scenario.system.modal();
    assert!(
        (modal.lambdas[0] - 1.0).abs() < 1e-12,
        "{:?}",
        modal.lambdas
    );
    assert!(modal.in_lambda_u(0) && modal.is_marginal(0));
    assert_eq!(r.design.analysis.omega_u, vec![0]);
    assert_eq!(r.design.analysis.sources[0], vec![0]);
    for i in [1, 2] {
        assert!(
            r.design.plans[i].consensus.iter().any(|c| c.mode == 0),
            "node {i} must estimate the marginal mode by consensus"
        );
    }
    let (node, err) = r.worst();
    assert!(r.converged(), "node {node} ends at {err:e}");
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

/// `[observer] q, r` sets the local observers' design weights: `q = r = 1` is the default
/// design (the same bits), other weights another gain (another observer radius, another
/// digest) that still converges; a weight that is not positive is refused with its field.
#[test]
fn observer_weights_are_configurable() {
    let text = scenario::embedded("quickstart").unwrap();
    let with = |extra: &str| scenario::parse(&format!("{text}\n{extra}"), "quickstart");
    let base = secest_tests::run(config("quickstart"));
    let same = secest_tests::run(with("[observer]\nq = 1.0\nr = 1.0\n").unwrap().scenario);
    assert_eq!(same.digest(), base.digest());
    let other = secest_tests::run(with("[observer]\nq = 10.0\nr = 0.1\n").unwrap().scenario);
    assert_ne!(other.digest(), base.digest());
    let radius = |r: &secest_tests::Run| {
        r.design
            .plans
            .iter()
            .map(|p| p.observer.spectral_radius)
            .fold(0.0, f64::max)
    };
    assert!(
        radius(&other) < radius(&base),
        "a heavier Q and lighter R give a faster observer"
    );
    assert!(other.converged());
    for bad in ["q = 0.0", "r = -1.0", "q = nan"] {
        let e = with(&format!("[observer]\n{bad}\n"))
            .unwrap_err()
            .to_string();
        let field = if bad.starts_with('q') {
            "observer.q"
        } else {
            "observer.r"
        };
        assert!(e.contains(field) && e.contains("> 0"), "{bad}: {e}");
    }
}

/// The design phase does not read the scenario's seed, nor does the centralized filter a
/// noisy run is measured against, so a sweep makes both once per point for all its seeds
/// (`orchestrator/src/experiment.rs`, `seed_runs`): for every embedded scenario, two seeds
/// give the same design (or the same refusal) and the same filter.
#[test]
fn the_design_does_not_depend_on_the_seed() {
    for (name, _) in scenario::EMBEDDED {
        let sc = config(name);
        let design = |seed: u64| {
            let mut sc = sc.clone();
            sc.seed = seed;
            let design = secest::sim::Design::new(&sc);
            let filter = design
                .as_ref()
                .ok()
                .map(|d| secest::trace::ErrorTrace::yardstick(&sc, d));
            format!("{design:?} {filter:?}")
        };
        let a = design(sc.seed);
        assert_eq!(a, design(sc.seed.wrapping_add(987_654_321)), "{name}");
        assert_eq!(a, design(u64::MAX), "{name}");
    }
    // Not vacuous for the filter: the noisy scenario has one.
    let noisy = config("noisy-plant");
    let d = secest::sim::Design::new(&noisy).expect("design");
    assert!(secest::trace::ErrorTrace::yardstick(&noisy, &d).is_some());
}
