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
