//! The bounded trace the orchestrator records with (`secest::trace::Retain::Every`) against
//! the full one.

use secest::sim::{simulate, Design};
use secest::trace::ErrorTrace;
use secest_tests::config;

/// A trace that keeps every `stride`-th round (and the latest) agrees with one that keeps
/// them all on every kept round, on the verdict and on Theorem 1's constants (accumulated
/// round by round over every round, not only the kept ones); its hook sees every round; its
/// memory is bounded by the kept rounds.
#[test]
fn a_bounded_trace_agrees_with_the_full_one() {
    use secest::sim::RoundView;
    use secest::trace::{Retain, RoundHook};
    use std::sync::{Arc, Mutex};
    struct Seen(Arc<Mutex<Vec<(u64, f64)>>>);
    impl RoundHook for Seen {
        fn recorded(&mut self, trace: &ErrorTrace, view: &RoundView<'_>) {
            let e = trace.modal_error(view.round, 2, 0);
            self.0.lock().unwrap().push((view.round, e));
        }
    }
    let sc = config("quickstart");
    let design = Design::new(&sc).unwrap();
    let mut full = ErrorTrace::new(&sc, &design);
    simulate(&sc, &design, &mut full).unwrap();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let stride = 7;
    let mut part = ErrorTrace::new(&sc, &design)
        .retain(Retain::Every(stride))
        .with_theorem1(&design)
        .with_hook(Box::new(Seen(seen.clone())));
    simulate(&sc, &design, &mut part).unwrap();
    let rounds = sc.rounds;
    assert_eq!(part.rounds, rounds);
    let mut want: Vec<u64> = (0..rounds).step_by(stride as usize).collect();
    if !(rounds - 1).is_multiple_of(stride) {
        want.push(rounds - 1);
    }
    assert_eq!(part.kept_rounds(), want);
    assert_eq!(part.slots(), want.len());
    for &k in &want {
        for i in 0..sc.graph.len() {
            for j in 0..sc.system.dim() {
                assert_eq!(
                    part.signed_modal_error(k, i, j).to_bits(),
                    full.signed_modal_error(k, i, j).to_bits()
                );
            }
        }
        assert_eq!(part.round_errors(k), full.round_errors(k));
    }
    assert!(
        part.signed_modal_error(1, 0, 0).is_nan(),
        "round 1 is not kept"
    );
    assert_eq!(
        part.verdict(&design.regular, sc.tolerance),
        full.verdict(&design.regular, sc.tolerance)
    );
    assert_eq!(part.digest.hex(), full.digest.hex());
    let t = sc.channel.window_guarantee().unwrap_or(0);
    let from_history = full.theorem1(&design, sc.f as u64, t);
    assert!(!from_history.is_empty());
    assert_eq!(part.theorem1(&design, sc.f as u64, t), from_history);
    let seen = seen.lock().unwrap();
    assert_eq!(seen.len() as u64, rounds, "the hook sees every round");
    for &(k, e) in seen.iter() {
        assert_eq!(
            e.to_bits(),
            full.modal_error(k, 2, 0).to_bits(),
            "round {k}"
        );
    }
}

/// `Settling` is every round's verdict, followed round by round: against the verdict of
/// each round computed from the full trace (the last round outside the tolerance, the
/// largest relative modal error and where), and the same from a bounded trace, which keeps
/// few of those rounds.
#[test]
fn settling_is_every_rounds_verdict() {
    use secest::trace::Retain;
    for name in [
        "quickstart",
        "hidden-slow-mode",
        "theorem2-erasure",
        "example1-impossible",
    ] {
        let sc = config(name);
        let design = Design::new(&sc).unwrap();
        let tol = sc.tolerance;
        let mut full = ErrorTrace::new(&sc, &design).with_settling(tol);
        simulate(&sc, &design, &mut full).unwrap();
        let mut part = ErrorTrace::new(&sc, &design)
            .retain(Retain::Every(13))
            .with_settling(tol);
        simulate(&sc, &design, &mut part).unwrap();
        let got = full.settling().unwrap();
        assert_eq!(Some(got), part.settling(), "{name}: bounded = full");
        // Round by round (no node of these scenarios dies: the regular nodes are the
        // design's in every round), as `verdict` judges the last round.
        let (mut last_outside, mut peak) = (None, None::<(f64, u64, usize, usize)>);
        for k in 0..sc.rounds {
            for i in (0..sc.graph.len()).filter(|&i| design.regular[i]) {
                for j in 0..sc.system.dim() {
                    let e = full.mode_rel_error(k, i, j, tol);
                    if e >= tol || e.is_nan() {
                        last_outside = Some(k);
                    }
                    if peak.is_none_or(|p| e > p.0) {
                        peak = Some((e, k, i, j));
                    }
                }
            }
        }
        assert_eq!(got.last_outside, last_outside, "{name}");
        assert_eq!(got.peak, peak, "{name}");
        let v = full.verdict(&design.regular, tol);
        assert_eq!(got.settled_from(sc.rounds).is_some(), v.converged, "{name}");
        println!(
            "{name}: settled from {:?}, peak {:?}",
            got.settled_from(sc.rounds),
            got.peak
        );
    }
}
