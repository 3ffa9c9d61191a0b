//! Theorem 1 says "despite the actions of any set of f-local Byzantine adversaries": every
//! strategy of the catalogue, injected into the quickstart network (sources included),
//! must leave every regular node converging, with SW-LFSE and with the median rule.

use secest::adversary::{GarbageKind, Side, Strategy};
use secest::rules::Rule;
use secest::sim::{Design, DesignError};
use secest_tests::{config, run};

fn catalogue() -> Vec<Strategy> {
    vec![
        Strategy::Honest,
        Strategy::Silent,
        Strategy::Crash { at: 40 },
        Strategy::Constant { value: 1e6 },
        Strategy::Bias { offset: 3.0 },
        Strategy::Random { scale: 10.0 },
        Strategy::Ramp { slope: 0.5 },
        Strategy::TwoFaced { offset: 100.0 },
        Strategy::Stealthy { side: Side::High },
        Strategy::Stealthy { side: Side::Low },
        Strategy::FreshStale { age: 8 },
        Strategy::FutureStamp { ahead: 3 },
        Strategy::AncientStamp { offset: 5.0 },
        Strategy::Garbage {
            kind: GarbageKind::Nan,
        },
        Strategy::Garbage {
            kind: GarbageKind::Inf,
        },
        Strategy::Garbage {
            kind: GarbageKind::Bytes,
        },
        Strategy::Garbage {
            kind: GarbageKind::Mixed,
        },
        Strategy::ConflictingSource {
            x0: vec![-5.0, 4.0, 1.0],
        },
    ]
}

#[test]
fn every_strategy_fails_against_sw_lfse_and_median() {
    for rule in [Rule::SwLfse, Rule::Median] {
        // Node 1 is a source of both unstable modes, node 3 a source of one and a level-1
        // consensus node of the other that many nodes listen to.
        for node in [1usize, 3] {
            for strategy in catalogue() {
                let mut sc = config("quickstart");
                sc.rule = rule;
                sc.adversaries = vec![(node, strategy.clone())];
                let r = run(sc);
                let (worst, err) = r.worst();
                assert!(
                    r.converged(),
                    "{rule}: adversary {node} with {strategy} leaves node {worst} at relative error {err:e}"
                );
            }
        }
    }
}

#[test]
fn the_catalogue_really_attacks() {
    // Against the undefended mean, most strategies do damage: the attacks are not no-ops.
    let mut damaging = 0;
    for strategy in catalogue() {
        let mut sc = config("quickstart");
        sc.rule = Rule::Mean;
        sc.channel = secest::channel::ChannelModel::Perfect;
        sc.adversaries = vec![(3, strategy.clone())];
        if !run(sc).converged() {
            damaging += 1;
        }
    }
    assert!(
        damaging >= 10,
        "only {damaging} strategies hurt the plain mean"
    );
}

#[test]
fn a_set_that_is_not_f_local_is_refused_unless_asked_for() {
    let mut sc = config("quickstart");
    sc.adversaries = vec![(0, Strategy::Silent), (1, Strategy::Silent)];
    match Design::new(&sc) {
        Err(DesignError::NotFLocal { f: 1, violations }) => assert!(!violations.is_empty()),
        other => panic!("expected NotFLocal, got {other:?}"),
    }
    sc.allow_non_f_local = true;
    let d = Design::new(&sc).unwrap();
    assert!(!d.f_local_violations.is_empty());
    // Two colluding sources out of three push their common neighbours away.
    sc.adversaries = vec![
        (0, Strategy::Bias { offset: 5.0 }),
        (1, Strategy::Bias { offset: 5.0 }),
    ];
    assert!(
        !run(sc).converged(),
        "more than f adversaries should be able to win"
    );
}
