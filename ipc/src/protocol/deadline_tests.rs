//! Deadline timing: the machines one input at a time, and whole runs over the logical-time
//! harness ([`super::harness::run_deadline`]).

use super::harness::{harness_keys, run_deadline, DeadlineNet, DeadlineRun};
use super::*;
use crate::wire::{decode, encode, Body, Frame, NetLink};
use secest::node::{Incoming, NodeState, Payload};
use secest::sim::{Design, Scenario};
use std::sync::Arc;
use std::time::Duration;

const RUN: u64 = 91;
const P: Duration = Duration::from_millis(10);
const TIMING: Timing = Timing::Deadline {
    period_ns: 10_000_000,
    epoch_unix_ns: 0,
};

fn load(name: &str, edit: impl FnOnce(&mut Scenario)) -> (Scenario, Design) {
    let text = scenario::embedded(name).unwrap_or_default();
    let mut sc = scenario::parse(text, name)
        .map(|l| l.scenario)
        .unwrap_or_else(|e| panic!("{e}"));
    edit(&mut sc);
    let design = Design::new(&sc).unwrap_or_else(|e| panic!("{e}"));
    (sc, design)
}

/// The nodes the design calls regular, less `also`.
fn regular_but(design: &Design, also: &[usize]) -> Vec<bool> {
    (0..design.regular.len())
        .map(|i| design.regular[i] && !also.contains(&i))
        .collect()
}

fn run(sc: &Scenario, design: &Design, net: &DeadlineNet) -> DeadlineRun {
    run_deadline(sc, design, 7, net).unwrap_or_else(|e| panic!("{e}"))
}

fn link(r: &DeadlineRun, from: usize, to: usize) -> NetLink {
    let d = r.outcome.deadline.as_ref().expect("deadline outcome");
    d.links
        .iter()
        .find(|((a, b), _)| *a == from && *b == to)
        .map(|(_, l)| l.clone())
        .unwrap_or_else(|| panic!("no counts for link {from} -> {to}"))
}

#[test]
fn a_clean_network_delivers_every_frame_on_time_and_the_run_converges() {
    let (sc, design) = load("quickstart", |_| {});
    let r = run(&sc, &design, &DeadlineNet::clean(P, 4));
    let o = &r.outcome;
    assert_eq!(o.rounds_completed, sc.rounds, "{:?}", o.aborted);
    assert!(o.aborted.is_none() && o.crashed.is_empty());
    let d = o.deadline.as_ref().expect("deadline outcome");
    assert_eq!(
        d.links.len(),
        sc.graph.edges().count(),
        "every link reported"
    );
    for ((a, b), l) in &d.links {
        assert_eq!(
            (l.on_time, l.late_total(), l.lost, l.expired),
            (sc.rounds, 0, 0, 0),
            "link {a} -> {b}"
        );
        // The network added nothing: the ages are the modelled channel's (a random schedule
        // of window 3).
        assert!(l.age_bound <= 3, "link {a} -> {b}: {l:?}");
    }
    assert!(
        d.links.iter().any(|(_, l)| l.age_bound > 0),
        "the schedule's down rounds are measured"
    );
    assert!(d.missing_reports.iter().all(|&m| m == 0));
    let v = o.trace.verdict(&design.regular, sc.tolerance);
    assert!(v.converged, "max error {}", v.max_mode_error);
}

#[test]
fn frames_d_rounds_late_are_used_with_delay_d_and_the_run_still_converges() {
    let (sc, design) = load("quickstart", |_| {});
    // Every in-link of one regular node is two rounds late (window 4).
    let me = (0..sc.graph.len())
        .find(|&i| design.regular[i] && sc.graph.in_neighbours(i).len() >= 3)
        .unwrap_or(0);
    let mut net = DeadlineNet::clean(P, 4);
    net.late_links = sc
        .graph
        .in_neighbours(me)
        .iter()
        .map(|&j| ((j, me), 2))
        .collect();
    let r = run(&sc, &design, &net);
    assert_eq!(r.outcome.rounds_completed, sc.rounds);
    for &j in sc.graph.in_neighbours(me) {
        let l = link(&r, j, me);
        assert_eq!(l.on_time, 0, "{j} -> {me}: {l:?}");
        // Rounds 0..R-2 arrive two rounds late; the last two after the node's last round.
        assert_eq!(l.late[1], sc.rounds - 2, "{j} -> {me}: {l:?}");
        assert_eq!(l.late_total(), l.late[1]);
        assert_eq!(l.lost, 2);
        // Two rounds of the network in series with the schedule's window of 3.
        assert!((2..=5).contains(&l.age_bound), "{j} -> {me}: {l:?}");
    }
    let v = r.outcome.trace.verdict(&design.regular, sc.tolerance);
    assert!(v.converged, "max error {}", v.max_mode_error);
}

#[test]
fn frames_later_than_the_window_are_erasures() {
    let (sc, design) = load("quickstart", |_| {});
    let me = (0..sc.graph.len())
        .find(|&i| design.regular[i] && !sc.graph.in_neighbours(i).is_empty())
        .unwrap_or(0);
    let j = sc.graph.in_neighbours(me)[0];
    let mut net = DeadlineNet::clean(P, 3);
    net.late_links = vec![((j, me), 5)];
    let r = run(&sc, &design, &net);
    let l = link(&r, j, me);
    assert_eq!((l.on_time, l.late_total()), (0, 0), "{l:?}");
    assert_eq!(l.lost, sc.rounds, "{l:?}");
    assert_eq!(
        l.expired,
        sc.rounds - 5,
        "every frame that came, came too late: {l:?}"
    );
}

#[test]
fn a_stopped_node_stalls_no_one() {
    let (sc, design) = load("quickstart", |_| {});
    // The Byzantine node, stopped from round 20 to the end: with f = 1 a stopped process is
    // the one fault the theorems allow (a stopped regular node beside it would be a second:
    // its last value, rescaled by lambda^tau with tau growing, is a fault like any).
    let v = sc.adversaries.first().map_or(0, |(a, _)| *a);
    let mut net = DeadlineNet::clean(P, 4);
    net.stopped = vec![(v, 20, None)];
    let r = run(&sc, &design, &net);
    let o = &r.outcome;
    assert_eq!(o.rounds_completed, sc.rounds, "{:?}", o.aborted);
    assert!(o.aborted.is_none());
    assert!(o.crashed.is_empty(), "a stopped node is not a dead one");
    let d = o.deadline.as_ref().expect("deadline outcome");
    assert_eq!(d.missing_reports[v], sc.rounds - 20);
    assert!(d.missing_at_end[v]);
    assert_eq!(d.unreported_links, vec![v]);
    // Its out-neighbours lost its frames from round 20 on and went on.
    for &o2 in sc.graph.out_neighbours(v) {
        let l = link(&r, v, o2);
        assert_eq!((l.on_time, l.lost), (20, sc.rounds - 20), "{v} -> {o2}");
    }
    // The run ended by the clock: the last round's recording deadline and the wait for the
    // counters, not a stall timeout.
    let end = P * (sc.rounds as u32 + 1 + 4) + Duration::from_millis(500) + P;
    assert!(r.ended_at <= end, "ended at {:?}", r.ended_at);
    let verdict = o.trace.verdict(&regular_but(&design, &[v]), sc.tolerance);
    assert!(verdict.converged, "max error {}", verdict.max_mode_error);
}

#[test]
fn a_node_that_resumes_catches_up_and_everyone_converges() {
    let (sc, design) = load("quickstart", |sc| sc.adversaries.clear());
    let v = (0..sc.graph.len())
        .find(|&i| design.regular[i])
        .unwrap_or(0);
    let mut net = DeadlineNet::clean(P, 4);
    net.stopped = vec![(v, 30, Some(60))];
    let r = run(&sc, &design, &net);
    let o = &r.outcome;
    assert_eq!(o.rounds_completed, sc.rounds);
    let d = o.deadline.as_ref().expect("deadline outcome");
    assert!(d.missing_reports[v] > 0 && !d.missing_at_end[v], "{d:?}");
    // Its inbox overflowed while it was stopped: the measurements it lost were replaced by
    // its observer's prediction, and counted; nobody else lost one on a clean network.
    for (i, p) in d.predicted_measurements.iter().enumerate() {
        let p = p.unwrap_or_else(|| panic!("node {i} sent its counts"));
        if i == v {
            assert!(p > 0, "the stopped node lost measurements: {p}");
        } else {
            assert_eq!(p, 0, "node {i} lost no measurement");
        }
    }
    let verdict = o.trace.verdict(&design.regular, sc.tolerance);
    assert!(verdict.converged, "max error {}", verdict.max_mode_error);
}

#[test]
fn the_plant_state_frames_lost_on_the_way_to_the_recorder_stall_nothing() {
    let (sc, design) = load("quickstart", |_| {});
    let mut net = DeadlineNet::clean(P, 4);
    net.truth_loss_per_mille = 300;
    let r = run(&sc, &design, &net);
    let o = &r.outcome;
    assert_eq!(o.rounds_completed, sc.rounds, "{:?}", o.aborted);
    let d = o.deadline.as_ref().expect("deadline outcome");
    assert!(d.truth_missing > 50, "{}", d.truth_missing);
    // The recorder's own copy of the plant gives the same states: the verdict is the same.
    let clean = run(&sc, &design, &DeadlineNet::clean(P, 4));
    assert_eq!(o.trace.digest.hex(), clean.outcome.trace.digest.hex());
}

#[test]
fn random_network_loss_is_measured_per_link() {
    let (sc, design) = load("quickstart", |sc| sc.rounds = 400);
    let mut net = DeadlineNet::clean(P, 4);
    net.loss_per_mille = 100;
    let r = run(&sc, &design, &net);
    let d = r.outcome.deadline.as_ref().expect("deadline outcome");
    let (lost, all) = d.links.iter().fold((0, 0), |(l, a), (_, n)| {
        assert_eq!(n.rounds(), sc.rounds, "every round counted once: {n:?}");
        (l + n.lost, a + n.rounds())
    });
    assert_eq!(
        lost, r.net_dropped,
        "every frame the network dropped is lost"
    );
    let rate = lost as f64 / all as f64;
    assert!((rate - 0.1).abs() < 0.02, "measured {rate}");
    let v = r.outcome.trace.verdict(&design.regular, sc.tolerance);
    assert!(v.converged, "max error {}", v.max_mode_error);
}

#[test]
fn transport_adversaries_do_not_stop_the_regular_nodes() {
    use super::TransportFault as T;
    let (sc, design) = load("quickstart", |_| {});
    let a = sc.adversaries.first().map_or(0, |(a, _)| *a);
    let window = 4;
    for fault in [
        T::Silent,
        T::Flood { copies: 50 },
        T::Replay { age: 2 },
        T::Replay { age: 9 },
        T::Late { rounds: window },
    ] {
        let mut net = DeadlineNet::clean(P, window);
        net.transport = vec![(a, fault)];
        let r = run(&sc, &design, &net);
        let o = &r.outcome;
        assert_eq!(o.rounds_completed, sc.rounds, "{fault:?}: {:?}", o.aborted);
        let v = o.trace.verdict(&design.regular, sc.tolerance);
        assert!(v.converged, "{fault:?}: max error {}", v.max_mode_error);
        let outs = sc.graph.out_neighbours(a);
        let replayed: u64 = o
            .refused_by
            .iter()
            .filter(|(e, _)| matches!(e, Endpoint::Node(i) if outs.contains(&(*i as usize))))
            .map(|(_, r)| r.replayed)
            .sum();
        for &to in outs {
            let l = link(&r, a, to);
            match fault {
                T::Silent => assert_eq!((l.on_time, l.lost), (0, sc.rounds), "{l:?}"),
                T::Flood { .. } | T::Replay { age: 2 } => {
                    assert_eq!(l.on_time, sc.rounds, "{fault:?}: {l:?}")
                }
                T::Replay { .. } => {
                    assert_eq!(l.on_time, sc.rounds, "{fault:?}: {l:?}");
                    assert_eq!(l.expired, sc.rounds - 9, "{fault:?}: {l:?}");
                }
                T::Late { rounds } => {
                    assert_eq!(l.on_time, 0, "{l:?}");
                    assert_eq!(l.late[rounds as usize - 1], sc.rounds - rounds, "{l:?}");
                }
            }
        }
        match fault {
            // Every extra copy is refused where it arrives, once each.
            T::Flood { copies } => {
                assert_eq!(
                    replayed,
                    outs.len() as u64 * sc.rounds * u64::from(copies - 1)
                )
            }
            T::Replay { age: 2 } => {
                assert_eq!(replayed, outs.len() as u64 * (sc.rounds - 2))
            }
            _ => assert_eq!(replayed, 0, "{fault:?}"),
        }
    }
}

#[test]
fn transport_faults_are_for_compromised_nodes_in_deadline_timing() {
    let (sc, me, mut m, _, _) = one_node(2);
    assert!(m
        .set_transport_fault(super::TransportFault::Silent)
        .is_err());
    let _ = (sc, me);
    for bad in [
        "",
        "silent:3",
        "flood",
        "flood:0",
        "late:x",
        "replay:5000",
        "loud",
    ] {
        assert!(super::TransportFault::parse(bad).is_err(), "{bad}");
    }
    assert_eq!(
        super::TransportFault::parse("late:3"),
        Ok(super::TransportFault::Late { rounds: 3 })
    );
}

// ---- one node, one input at a time ----

fn seal(keys: &Keys, from: Endpoint, to: Endpoint, round: u64, body: &Body) -> Vec<u8> {
    let key = keys.get(&(from, to)).copied().unwrap_or([0; 32]);
    encode(&Frame::seal(&key, RUN, round, from, to, body))
}

/// A regular node of a perfect-channel quickstart in deadline timing, and its reference
/// `NodeState`.
fn one_node(window: u64) -> (Arc<Scenario>, usize, NodeMachine, NodeState, Keys) {
    let (sc, design) = load("quickstart", |sc| {
        sc.channel = secest::channel::ChannelModel::Perfect
    });
    let me = (0..sc.graph.len())
        .find(|&i| design.regular[i] && !design.plans[i].consensus.is_empty())
        .unwrap_or(0);
    let keys = harness_keys(&sc.graph, 3);
    let reference = NodeState::new(design.plans[me].clone());
    let sc = Arc::new(sc);
    let own = keys_for(&keys, Endpoint::Node(me as u32));
    let mut m = NodeMachine::new(sc.clone(), Arc::new(design), RUN, me, &own)
        .unwrap_or_else(|e| panic!("{e}"));
    m.set_timing(TIMING, window);
    (sc, me, m, reference, keys)
}

/// The node's estimate as its report of round `k` carries it.
fn reported(m: &mut NodeMachine, k: u64) -> Vec<f64> {
    let mut last = None;
    while let Some((to, b)) = m.poll_transmit() {
        let f: Frame = decode(&b).unwrap_or_else(|e| panic!("{e}"));
        if to == Endpoint::Orchestrator && f.round == k {
            if let Ok(Body::Report(z)) = f.open() {
                last = Some(z);
            }
        }
    }
    last.unwrap_or_else(|| panic!("no report of round {k}"))
}

/// Runs the node through rounds `0..rounds`, one in-neighbour `j` sending its round-`s`
/// frame (value `s + 1` in every mode) while the node is in round `s + delay`; returns
/// the node's estimates and the reference's, stepped with the messages it should have got.
fn delayed_run(delay: u64, window: u64, rounds: u64) -> (Vec<Vec<f64>>, Vec<Vec<f64>>, NetLink) {
    let (sc, me, mut m, mut reference, keys) = one_node(window);
    let me_ep = Endpoint::Node(me as u32);
    let senders = sc.graph.in_neighbours(me).to_vec();
    let j = senders[0];
    let (n, rows) = (sc.system.dim(), sc.system.c(me).nrows());
    let (mut got, mut want) = (Vec::new(), Vec::new());
    // The epoch: round 0 begins.
    m.handle_timeout(Duration::ZERO)
        .unwrap_or_else(|e| panic!("{e}"));
    for k in 0..rounds {
        got.push(reported(&mut m, k));
        want.push(reference.estimate().to_vec());
        let y = vec![0.25 * k as f64; rows];
        m.handle_frame(&seal(
            &keys,
            Endpoint::Plant,
            me_ep,
            k,
            &Body::Measurement(y.clone()),
        ));
        let mut inbox_values = Vec::new();
        if let Some(s) = k.checked_sub(delay) {
            // Every in-neighbour sends (enough values for the trimmed mean), each its own.
            for &from in &senders {
                let values = vec![s as f64 + 1.0 + from as f64; n];
                let body = Body::Estimate {
                    stamp: s,
                    values: values.clone(),
                };
                m.handle_frame(&seal(&keys, Endpoint::Node(from as u32), me_ep, s, &body));
                if delay <= window {
                    inbox_values.push((from, s, values));
                }
            }
        }
        m.handle_timeout(P * (k as u32 + 1))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.round_now(), k + 1, "round {k} closed at its deadline");
        let inbox: Vec<Incoming<'_>> = inbox_values
            .iter()
            .map(|(from, s, v)| Incoming {
                from: *from,
                payload: Payload::Estimate {
                    stamp: *s,
                    values: v,
                },
            })
            .collect();
        reference
            .step(k, &y, &inbox)
            .unwrap_or_else(|e| panic!("{e}"));
    }
    let l = m
        .net_links()
        .into_iter()
        .find(|l| l.from as usize == j)
        .unwrap_or_default();
    (got, want, l)
}

#[test]
fn a_frame_d_rounds_late_enters_the_memory_with_its_stamp() {
    for d in [1, 2, 3] {
        let (got, want, l) = delayed_run(d, 3, 12);
        assert_eq!(got, want, "delay {d}");
        assert_eq!(l.late[d as usize - 1], 12 - d, "delay {d}: {l:?}");
        // Nothing before round d, then a value d rounds old every round: Theorem 1's
        // window condition holds with T = d (the perfect channel adds nothing).
        assert_eq!(l.age_bound, d, "delay {d}: {l:?}");
    }
    let (_, _, on_time) = delayed_run(0, 3, 12);
    assert_eq!(on_time.age_bound, 0, "{on_time:?}");
    // The same with the stamp ignored (delivered as if on time) differs: the test sees it.
    let (got, _, _) = delayed_run(2, 3, 12);
    let (on_time, _, _) = delayed_run(0, 3, 12);
    assert_ne!(got, on_time);
}

/// The frames a memory refuses give a link no age: on time every round, but a stamp after
/// the round, a vector of the wrong length or a non-finite value never reaches the memory,
/// so the link's bound is the run's end (where the other links', on time, is 0).
#[test]
fn frames_the_memory_refuses_do_not_shorten_the_age_bound() {
    type Bad = fn(u64, usize) -> Body;
    let future: Bad = |s, n| Body::Estimate {
        stamp: s + 1,
        values: vec![1.0; n],
    };
    let short: Bad = |s, n| Body::Estimate {
        stamp: s,
        values: vec![1.0; n - 1],
    };
    let nan: Bad = |s, n| Body::Estimate {
        stamp: s,
        values: vec![f64::NAN; n],
    };
    for (what, bad) in [
        ("future stamp", future),
        ("wrong length", short),
        ("NaN", nan),
    ] {
        let rounds = 8;
        let (sc, me, mut m, _, keys) = one_node(3);
        let me_ep = Endpoint::Node(me as u32);
        let senders = sc.graph.in_neighbours(me).to_vec();
        let (j, other) = (senders[0], senders[1]);
        let (n, rows) = (sc.system.dim(), sc.system.c(me).nrows());
        m.handle_timeout(Duration::ZERO)
            .unwrap_or_else(|e| panic!("{e}"));
        for k in 0..rounds {
            let y = vec![0.25 * k as f64; rows];
            m.handle_frame(&seal(
                &keys,
                Endpoint::Plant,
                me_ep,
                k,
                &Body::Measurement(y),
            ));
            for &from in &senders {
                let body = if from == j {
                    bad(k, n)
                } else {
                    Body::Estimate {
                        stamp: k,
                        values: vec![1.0; n],
                    }
                };
                m.handle_frame(&seal(&keys, Endpoint::Node(from as u32), me_ep, k, &body));
            }
            m.handle_timeout(P * (k as u32 + 1))
                .unwrap_or_else(|e| panic!("{e}"));
            while m.poll_transmit().is_some() {}
        }
        let links = m.net_links();
        let of = |i: usize| links.iter().find(|l| l.from as usize == i).cloned();
        let (bad_link, good_link) = (of(j).unwrap_or_default(), of(other).unwrap_or_default());
        assert_eq!(bad_link.on_time, rounds, "{what}: {bad_link:?}");
        assert_eq!(bad_link.age_bound, rounds, "{what}: {bad_link:?}");
        assert_eq!(good_link.age_bound, 0, "{what}: {good_link:?}");
    }
}

#[test]
fn a_frame_later_than_the_window_is_an_erasure() {
    let (got, want, l) = delayed_run(4, 3, 12);
    assert_eq!(got, want);
    assert_eq!((l.late_total(), l.expired), (0, 8), "{l:?}");
    assert_eq!(l.lost, 12, "{l:?}");
    // Nothing ever reached the memory: no bound short of the run's end.
    assert_eq!(l.age_bound, 12, "{l:?}");
}

#[test]
fn a_node_closes_its_round_without_a_silent_in_neighbour() {
    // Nobody sends at all: every round closes at its deadline (open loop where it must).
    let (_, got, l) = delayed_run(u64::MAX, 3, 6);
    assert_eq!(got.len(), 6);
    assert_eq!((l.on_time, l.lost), (0, 6));
}

/// Round 0 begins at the epoch (the first `handle_timeout`), not when the process starts:
/// before, nothing goes out. (Round 0's frames used to go out at the launch, 1.5 s early,
/// and over UDP a peer whose socket was not bound yet lost them: one lost frame per
/// cross-host link in every run with `frames = "udp"`.)
#[test]
fn nothing_goes_out_before_the_epoch() {
    let (sc, me, mut m, _, _) = one_node(2);
    for _ in 0..3 {
        m.drive().unwrap_or_else(|e| panic!("{e}"));
    }
    assert!(m.poll_transmit().is_none(), "a frame before the epoch");
    m.handle_timeout(Duration::ZERO)
        .unwrap_or_else(|e| panic!("{e}"));
    let mut to_nodes = 0;
    let mut reports = 0;
    while let Some((to, b)) = m.poll_transmit() {
        let f: Frame = decode(&b).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(f.round, 0);
        match to {
            Endpoint::Node(_) => to_nodes += 1,
            Endpoint::Orchestrator => reports += 1,
            Endpoint::Plant => {}
        }
    }
    assert_eq!(
        to_nodes,
        sc.graph.out_neighbours(me).len(),
        "round 0's frames"
    );
    assert_eq!(reports, 1, "round 0's report");
}

#[test]
fn a_node_waits_for_its_measurement_but_for_no_one_else() {
    let (_, me, mut m, _, keys) = one_node(2);
    let me_ep = Endpoint::Node(me as u32);
    m.drive().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        m.poll_timeout(),
        None,
        "no measurement: the plant's frame wakes it"
    );
    m.handle_timeout(P * 5).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(m.round_now(), 0);
    for k in 0..3 {
        let y = Body::Measurement(vec![0.0; 1]);
        m.handle_frame(&seal(&keys, Endpoint::Plant, me_ep, k, &y));
    }
    assert_eq!(m.poll_timeout(), Some(P));
    m.handle_timeout(P * 5).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        m.round_now(),
        3,
        "every round past its deadline closes at once"
    );
}

#[test]
fn replays_and_floods_of_an_in_neighbour_are_bounded() {
    let (sc, me, mut m, _, keys) = one_node(3);
    let me_ep = Endpoint::Node(me as u32);
    let j = Endpoint::Node(sc.graph.in_neighbours(me)[0] as u32);
    let n = sc.system.dim();
    let body = |s| Body::Estimate {
        stamp: s,
        values: vec![1.0; n],
    };
    m.drive().unwrap_or_else(|e| panic!("{e}"));
    // The same frame 100 times, and frames of every round of the run.
    for _ in 0..100 {
        m.handle_frame(&seal(&keys, j, me_ep, 0, &body(0)));
    }
    assert_eq!(m.wire_stats().refused.replayed, 99);
    for s in 0..sc.rounds {
        m.handle_frame(&seal(&keys, j, me_ep, s, &body(s)));
    }
    let l = m
        .net_links()
        .into_iter()
        .find(|l| Endpoint::Node(l.from) == j)
        .unwrap_or_default();
    // Kept: rounds 0..=3 (the window ahead); the rest is not held.
    assert_eq!(l.expired, sc.rounds - 4, "{l:?}");
    assert!(m.buffered_frames() <= 4, "{}", m.buffered_frames());
}
