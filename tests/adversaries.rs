//! Theorem 1 says "despite the actions of any set of f-local Byzantine adversaries": every
//! strategy of the catalogue, injected into the quickstart network (sources included),
//! must leave every regular node converging, with SW-LFSE and with the median rule.

use secest::adversary::{Adversary, Forged, GarbageKind, Side, Strategy, View};
use secest::channel::{ChannelModel, Schedule};
use secest::rules::Rule;
use secest::sim::{Design, DesignError, Scenario};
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
        Strategy::Opportunist {
            offset: 100.0,
            quorum: 3,
        },
        Strategy::Opportunist {
            offset: 100.0,
            quorum: 1,
        },
        Strategy::Freshest { offset: 100.0 },
    ]
}

/// The strategies that use the channel's decisions.
fn channel_aware() -> Vec<Strategy> {
    vec![
        Strategy::Opportunist {
            offset: 100.0,
            quorum: 3,
        },
        Strategy::Freshest { offset: 100.0 },
    ]
}

/// The channels of Theorem 1 (schedule), Corollary 1 (delay) and Proposition 1
/// (erasure-delay), each with down rounds on every link.
fn windowed_channels() -> Vec<ChannelModel> {
    vec![
        ChannelModel::Schedule(Schedule::Random {
            t: 3,
            up_probability: 0.5,
        }),
        ChannelModel::Schedule(Schedule::Periodic { t: 2 }),
        ChannelModel::Delay { t: 3 },
        ChannelModel::ErasureDelay { e: 0.4, t: 3 },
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

/// The channel-aware strategies, on every channel with a window guarantee, at a source and
/// at a level-1 node: SW-LFSE and the median converge (Theorem 1, Corollary 1,
/// Proposition 1, Remark 3).
#[test]
fn channel_aware_strategies_fail_on_every_windowed_channel() {
    for channel in windowed_channels() {
        for rule in [Rule::SwLfse, Rule::Median] {
            for node in [1usize, 3] {
                for strategy in channel_aware() {
                    let mut sc = config("quickstart");
                    sc.rule = rule;
                    sc.channel = channel;
                    sc.adversaries = vec![(node, strategy.clone())];
                    let r = run(sc);
                    let (worst, err) = r.worst();
                    assert!(
                        r.converged(),
                        "{channel}, {rule}: adversary {node} with {strategy} leaves node {worst} at relative error {err:e}"
                    );
                    let refused: u64 = r.outcome.node_stats.iter().map(|s| s.future_stamps).sum();
                    assert_eq!(
                        refused, 0,
                        "{strategy}: no stamp is in the future on arrival"
                    );
                }
            }
        }
    }
}

/// Without trimming the same attacks win on every one of those channels: they are not
/// no-ops, and the test above depends on the filtering.
#[test]
fn channel_aware_strategies_beat_the_plain_mean() {
    for channel in windowed_channels() {
        for strategy in channel_aware() {
            let mut sc = config("quickstart");
            sc.rule = Rule::Mean;
            sc.channel = channel;
            sc.adversaries = vec![(3, strategy.clone())];
            let r = run(sc);
            assert!(
                !r.converged(),
                "{channel}: {strategy} does not hurt the plain mean ({:?})",
                r.worst()
            );
        }
    }
}

/// An adversary for node 3 of quickstart on `channel`, with its design.
fn adversary(channel: ChannelModel, strategy: Strategy) -> (Scenario, Design, Adversary) {
    let mut sc = config("quickstart");
    sc.channel = channel;
    sc.adversaries = vec![(3, strategy.clone())];
    let design = Design::new(&sc).unwrap();
    let adv = Adversary::new(
        design.plans[3].clone(),
        strategy,
        sc.graph.out_neighbours(3).to_vec(),
        &sc.system,
        sc.seed,
        sc.channel,
    )
    .unwrap();
    (sc, design, adv)
}

fn values(m: &Forged) -> (u64, &[f64]) {
    match m {
        Forged::Estimate { stamp, values } => (*stamp, values),
        Forged::Undecodable => panic!("unexpected undecodable message"),
    }
}

/// The opportunist deviates on a mode of a recipient exactly on the rounds when fewer than
/// `quorum` of that recipient's regular MEDAG neighbours (for the mode) get their round-k
/// estimate through at k, as the channel decides; it sends its honest estimate otherwise.
#[test]
fn opportunist_deviates_exactly_when_the_regular_links_are_down() {
    for channel in windowed_channels() {
        let offset = 7.0;
        let (mut attacked, mut honest) = (0, 0);
        for quorum in [1, 3] {
            let (sc, design, mut adv) =
                adversary(channel, Strategy::Opportunist { offset, quorum });
            let n = sc.system.dim();
            let z = vec![3.0, -0.25, 2.0];
            let estimates = vec![0.0; sc.graph.len() * n];
            let mut out = Vec::new();
            for k in 0..200 {
                let view = View {
                    round: k,
                    z: &z,
                    estimates: &estimates,
                    regular: &design.regular,
                    plans: &design.plans,
                };
                adv.act(&view, &mut out);
                assert_eq!(out.len(), adv.recipients().len());
                for (to, m) in &out {
                    let (stamp, v) = values(m);
                    assert_eq!(stamp, k);
                    for j in 0..n {
                        let cm = design.plans[*to].consensus.iter().find(|c| c.mode == j);
                        let down = cm.is_some_and(|cm| {
                            let up = cm
                                .neighbours
                                .iter()
                                .filter(|&&l| design.regular[l])
                                .filter(|&&l| sc.channel.decide(sc.seed, l, *to, k).on_time())
                                .count();
                            up < quorum
                        });
                        if down {
                            attacked += 1;
                            assert_eq!(
                                v[j],
                                z[j] + offset * z[j].abs().max(1.0),
                                "{channel} k {k}"
                            );
                        } else {
                            if cm.is_some() {
                                honest += 1;
                            }
                            assert_eq!(v[j], adv.shadow_estimate()[j], "{channel} k {k}");
                        }
                    }
                }
            }
        }
        assert!(
            attacked > 0 && honest > 0,
            "{channel}: {attacked} attacks, {honest} honest"
        );
    }
}

/// The freshest adversary stamps every message with the round the recipient first gets it,
/// and its value is the true state of that round pushed by the offset; on the delay and
/// erasure-delay channels that stamp is ahead of the send round.
#[test]
fn freshest_stamps_the_arrival_round() {
    for channel in windowed_channels() {
        let offset = 2.0;
        let (sc, design, mut adv) = adversary(channel, Strategy::Freshest { offset });
        let n = sc.system.dim();
        let lambdas = sc.system.lambdas().to_vec();
        let z = vec![3.0, -0.25, 2.0];
        let estimates = vec![0.0; sc.graph.len() * n];
        let mut ahead = 0;
        let mut out = Vec::new();
        for k in 0..200 {
            let view = View {
                round: k,
                z: &z,
                estimates: &estimates,
                regular: &design.regular,
                plans: &design.plans,
            };
            adv.act(&view, &mut out);
            for (to, m) in &out {
                let (stamp, v) = values(m);
                let a = sc.channel.first_arrival(sc.seed, 3, *to, k).unwrap_or(k);
                assert_eq!(stamp, a, "{channel} k {k} to {to}");
                ahead += u64::from(stamp > k);
                for j in 0..n {
                    let zj = lambdas[j].powi((a - k) as i32) * z[j];
                    assert_eq!(v[j], zj + offset * zj.abs().max(1.0));
                }
            }
        }
        let late = channel.max_delay() > 0;
        assert_eq!(
            ahead > 0,
            late,
            "{channel}: {ahead} stamps ahead of the send round"
        );
    }
}

/// Before round `age`, fresh-stale has no state that old: it sends the oldest it has, z[0].
#[test]
fn fresh_stale_sends_the_first_state_before_its_history_fills() {
    let age = 4;
    let (sc, design, mut adv) = adversary(ChannelModel::Perfect, Strategy::FreshStale { age });
    let n = sc.system.dim();
    let estimates = vec![0.0; sc.graph.len() * n];
    let state = |k: u64| vec![1.0 + k as f64, -2.0 * k as f64, 0.5];
    let mut out = Vec::new();
    for k in 0..12 {
        let z = state(k);
        let view = View {
            round: k,
            z: &z,
            estimates: &estimates,
            regular: &design.regular,
            plans: &design.plans,
        };
        adv.act(&view, &mut out);
        let want = state(k.saturating_sub(age));
        for (_, m) in &out {
            assert_eq!(values(m), (k, &want[..]), "round {k}");
        }
    }
}
