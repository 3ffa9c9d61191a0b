//! Unit tests of the machines, one input at a time.

use super::harness::harness_keys;
use super::*;
use crate::wire::{decode, encode, Body, Frame, FrameView, NetLink};
use secest::sim::{Design, Scenario};
use secest::trace::ErrorTrace;
use std::sync::Arc;
use std::time::Duration;

const RUN: u64 = 77;

fn quickstart() -> (Arc<Scenario>, Arc<Design>, Keys) {
    let text = scenario::embedded("quickstart").unwrap_or_default();
    let sc = scenario::parse(text, "quickstart").map(|l| l.scenario);
    let sc = sc.unwrap_or_else(|e| panic!("{e}"));
    let design = Design::new(&sc).unwrap_or_else(|e| panic!("{e}"));
    let keys = harness_keys(&sc.graph, 5);
    (Arc::new(sc), Arc::new(design), keys)
}

fn seal(keys: &Keys, from: Endpoint, to: Endpoint, round: u64, body: &Body) -> Vec<u8> {
    let key = keys.get(&(from, to)).copied().unwrap_or([0; 32]);
    encode(&Frame::seal(&key, RUN, round, from, to, body))
}

fn drain_node(m: &mut NodeMachine) -> Vec<(Endpoint, Frame)> {
    std::iter::from_fn(|| m.poll_transmit())
        .map(|(to, b)| (to, decode::<Frame>(&b).unwrap_or_else(|e| panic!("{e}"))))
        .collect()
}

/// A regular node with at least one in-neighbour, its machine and the keys.
fn regular_node() -> (Arc<Scenario>, usize, NodeMachine, Keys) {
    let (sc, design, keys) = quickstart();
    let me = (0..sc.graph.len())
        .find(|&i| !sc.is_adversary(i) && !sc.graph.in_neighbours(i).is_empty())
        .unwrap_or(0);
    let own = keys_for(&keys, Endpoint::Node(me as u32));
    let m = NodeMachine::new(sc.clone(), design, RUN, me, &own).unwrap_or_else(|e| panic!("{e}"));
    (sc, me, m, keys)
}

#[test]
fn a_node_refuses_and_counts_what_it_cannot_trust() {
    let (sc, me, mut m, keys) = regular_node();
    let me_ep = Endpoint::Node(me as u32);
    let j = Endpoint::Node(sc.graph.in_neighbours(me)[0] as u32);
    let est = Body::Estimate {
        stamp: 0,
        values: vec![1.0; sc.system.dim()],
    };
    m.handle_frame(&[0xff; 9]); // does not decode
    m.handle_frame(&[]); // empty
    m.handle_frame(&vec![0; max_inbound_len(&sc, me_ep) + 1]); // oversized
    let mut other_run = Frame::seal(&[0; 32], RUN + 1, 0, j, me_ep, &est);
    other_run.run = RUN + 1;
    m.handle_frame(&encode(&other_run)); // another run
    m.handle_frame(&seal(&keys, j, Endpoint::Node(99), 0, &est)); // another addressee
    assert_eq!(m.wire_stats().refused.bad_frames(), 5);
    m.handle_frame(&encode(&Frame::seal(&[0x42; 32], RUN, 0, j, me_ep, &est))); // wrong key
    m.handle_frame(&encode(&Frame::seal(
        &[0x42; 32],
        RUN,
        0,
        Endpoint::Node(99),
        me_ep,
        &est,
    ))); // no such pair
    assert_eq!(m.wire_stats().refused.auth_failures(), 2);
    assert!(m.drive().is_ok());
    assert!(
        drain_node(&mut m).is_empty(),
        "nothing to do without a measurement"
    );
    assert_eq!(m.round_now(), 0);
}

#[test]
fn a_node_steps_when_it_has_the_measurement_and_every_live_in_neighbour() {
    let (sc, me, mut m, keys) = regular_node();
    let me_ep = Endpoint::Node(me as u32);
    let rows = sc.system.c(me).nrows();
    m.handle_frame(&seal(
        &keys,
        Endpoint::Plant,
        me_ep,
        0,
        &Body::Measurement(vec![0.5; rows]),
    ));
    assert!(m.drive().is_ok());
    let sent = drain_node(&mut m);
    // The report, then the estimate to every out-neighbour, all stamped round 0.
    assert_eq!(sent[0].0, Endpoint::Orchestrator);
    assert_eq!(sent.len(), 1 + sc.graph.out_neighbours(me).len());
    assert!(sent
        .iter()
        .all(|(to, f)| f.round == 0 && f.to == *to && f.from == me_ep));
    assert_eq!(m.round_now(), 0, "waits for its in-neighbours");
    let nbrs = sc.graph.in_neighbours(me).to_vec();
    let (last, rest) = nbrs.split_last().unwrap_or((&0, &[]));
    for &j in rest {
        let body = Body::Estimate {
            stamp: 0,
            values: vec![0.0; sc.system.dim()],
        };
        m.handle_frame(&seal(&keys, Endpoint::Node(j as u32), me_ep, 0, &body));
        assert!(m.drive().is_ok());
        assert_eq!(m.round_now(), 0);
    }
    // The last one dies instead of sending: the Dead notice closes the round.
    let dead = Body::Dead { node: *last as u32 };
    m.handle_frame(&seal(&keys, Endpoint::Orchestrator, me_ep, 0, &dead));
    assert!(m.drive().is_ok());
    assert_eq!(m.round_now(), 1);
    // Stop: the counters go to the orchestrator and the machine is done.
    m.handle_frame(&seal(&keys, Endpoint::Orchestrator, me_ep, 0, &Body::Stop));
    assert!(m.drive().is_ok());
    assert!(m.is_done());
    let sent = drain_node(&mut m);
    assert_eq!(sent.len(), 1);
    assert!(matches!(sent[0].1.open(), Ok(Body::Stats { .. })));
}

#[test]
fn a_node_counts_lost_sends_except_to_the_dead() {
    let (sc, me, mut m, keys) = regular_node();
    let me_ep = Endpoint::Node(me as u32);
    let out = sc.graph.out_neighbours(me).to_vec();
    m.lost(Endpoint::Orchestrator);
    m.lost(Endpoint::Node(out[0] as u32));
    m.lost(Endpoint::Node(out[0] as u32));
    let dead = Body::Dead {
        node: out[0] as u32,
    };
    m.handle_frame(&seal(&keys, Endpoint::Orchestrator, me_ep, 0, &dead));
    m.handle_frame(&seal(&keys, Endpoint::Orchestrator, me_ep, 0, &Body::Stop));
    assert!(m.drive().is_ok());
    let sent = drain_node(&mut m);
    match sent.last().map(|(_, f)| f.open()) {
        Some(Ok(Body::Stats { stats, .. })) => assert_eq!(stats.ipc_losses, 1),
        other => panic!("{other:?}"),
    }
}

#[test]
fn the_plant_keeps_within_its_window() {
    let (sc, _, keys) = quickstart();
    let own = keys_for(&keys, Endpoint::Plant);
    let mut p = PlantMachine::new(&sc, RUN, 3, &own).unwrap_or_else(|e| panic!("{e}"));
    p.drive();
    assert_eq!(p.produced(), 3);
    let frames: Vec<_> = std::iter::from_fn(|| p.poll_transmit()).collect();
    // `x[k]` of each round, and each node its three measurements in one frame.
    assert_eq!(frames.len(), 3 + sc.graph.len());
    for (to, bytes) in &frames {
        let f = FrameView::decode(bytes).unwrap_or_else(|e| panic!("{e}"));
        match (to, f.open()) {
            (Endpoint::Orchestrator, Ok(Body::Truth(_))) => {}
            (Endpoint::Node(i), Ok(Body::Measurements { rounds: 3, values })) => {
                assert_eq!(f.round, 0);
                assert_eq!(values.len(), 3 * sc.system.c(*i as usize).nrows());
            }
            other => panic!("{other:?}"),
        }
    }
    // A forged Progress does nothing; an authentic one lets it run one round further.
    p.handle_frame(&encode(&Frame::seal(
        &[0x42; 32],
        RUN,
        5,
        Endpoint::Orchestrator,
        Endpoint::Plant,
        &Body::Progress,
    )));
    p.handle_frame(&[1, 2, 3]);
    p.drive();
    assert_eq!(p.produced(), 3);
    p.handle_frame(&seal(
        &keys,
        Endpoint::Orchestrator,
        Endpoint::Plant,
        0,
        &Body::Progress,
    ));
    p.handle_frame(&seal(
        &keys,
        Endpoint::Orchestrator,
        Endpoint::Plant,
        0,
        &Body::Dead { node: 0 },
    ));
    p.drive();
    assert_eq!(p.produced(), 4);
    let frames: Vec<_> = std::iter::from_fn(|| p.poll_transmit()).collect();
    assert_eq!(
        frames.len(),
        sc.graph.len(),
        "no measurement for the dead node 0"
    );
    assert!(frames.iter().all(|(to, _)| *to != Endpoint::Node(0)));
    p.handle_frame(&seal(
        &keys,
        Endpoint::Orchestrator,
        Endpoint::Plant,
        0,
        &Body::Stop,
    ));
    assert!(p.is_stopped());
}

fn recorder(stall: Duration) -> (Arc<Scenario>, Recorder, Keys) {
    let (sc, design, keys) = quickstart();
    let trace = ErrorTrace::new(&sc, &design);
    let own = keys_for(&keys, Endpoint::Orchestrator);
    let r = Recorder::new(sc.clone(), &design, RUN, &own, trace, stall, Duration::ZERO)
        .unwrap_or_else(|e| panic!("{e}"));
    (sc, r, keys)
}

#[test]
fn the_recorder_records_a_round_when_truth_and_every_report_are_in() {
    let (sc, mut r, keys) = recorder(Duration::from_secs(60));
    let n = sc.system.dim();
    let now = Duration::from_secs(1);
    r.handle_frame(
        &seal(
            &keys,
            Endpoint::Plant,
            Endpoint::Orchestrator,
            0,
            &Body::Truth(vec![1.0; n]),
        ),
        now,
    );
    for i in 0..sc.graph.len() - 1 {
        let e = Endpoint::Node(i as u32);
        r.handle_frame(
            &seal(
                &keys,
                e,
                Endpoint::Orchestrator,
                0,
                &Body::Report(vec![0.0; n]),
            ),
            now,
        );
    }
    assert_eq!(r.recorded(), 0);
    // A report of the wrong length (taken for a late one, as before) or a forged one (counted)
    // does not count as the report.
    let last = Endpoint::Node(sc.graph.len() as u32 - 1);
    r.handle_frame(
        &seal(
            &keys,
            last,
            Endpoint::Orchestrator,
            0,
            &Body::Report(vec![0.0; n + 1]),
        ),
        now,
    );
    r.handle_frame(
        &encode(&Frame::seal(
            &[0x42; 32],
            RUN,
            0,
            last,
            Endpoint::Orchestrator,
            &Body::Report(vec![0.0; n]),
        )),
        now,
    );
    let refused = r.refusals();
    assert_eq!((refused.auth_failures(), refused.bad_frames()), (1, 1));
    assert_eq!(r.recorded(), 0);
    // It waits for that one report (in round 0), or for everything of rounds 0 and 1.
    assert_eq!(r.wanted(1).frames, 1);
    assert_eq!(r.wanted(2).frames, 1 + 1 + sc.graph.len());
    r.handle_frame(
        &seal(
            &keys,
            last,
            Endpoint::Orchestrator,
            0,
            &Body::Report(vec![0.0; n]),
        ),
        now,
    );
    assert_eq!(r.recorded(), 1);
    assert_eq!(r.poll_event(), Some(RecorderEvent::Recorded(1)));
    let sent: Vec<Endpoint> = std::iter::from_fn(|| r.poll_transmit())
        .map(|(to, _)| to)
        .collect();
    // Only a strategy that reads the other nodes' estimates gets the omniscient view; the
    // others take the true state from their own copy of the plant.
    let mut want: Vec<Endpoint> = sc
        .adversaries
        .iter()
        .filter(|(_, s)| super::reads_estimates(s))
        .map(|(a, _)| Endpoint::Node(*a as u32))
        .collect();
    want.push(Endpoint::Plant);
    assert_eq!(sent, want, "the omniscient views, then Progress");
    assert_eq!(r.poll_timeout(), Some(Duration::from_secs(61)));
}

#[test]
fn the_recorder_handles_deaths_stalls_and_interrupts() {
    let (sc, mut r, keys) = recorder(Duration::from_secs(10));
    // The plant's state of round 0 is in: a stall is then the nodes' (below).
    r.handle_frame(
        &seal(
            &keys,
            Endpoint::Plant,
            Endpoint::Orchestrator,
            0,
            &Body::Truth(vec![1.0; sc.system.dim()]),
        ),
        Duration::ZERO,
    );
    r.child_exited(Endpoint::Node(2), "signal: 9", Duration::from_secs(1));
    assert_eq!(
        r.poll_event(),
        Some(RecorderEvent::NodeDead {
            node: 2,
            round: 0,
            status: "signal: 9".into()
        })
    );
    let told: Vec<Endpoint> = std::iter::from_fn(|| r.poll_transmit())
        .map(|(to, _)| to)
        .collect();
    assert_eq!(told.len(), sc.graph.len(), "every other node and the plant");
    assert!(!told.contains(&Endpoint::Node(2)));
    r.child_exited(Endpoint::Node(2), "signal: 9", Duration::from_secs(1));
    assert_eq!(r.poll_event(), None, "a death is reported once");
    r.handle_timeout(Duration::from_secs(10));
    assert!(
        !r.is_over(),
        "the watchdog fires after the timeout, not at it"
    );
    r.handle_timeout(Duration::from_millis(10_001));
    assert!(r.is_over());
    r.interrupt();
    let out = r.finish();
    assert!(!out.interrupted, "the first reason to end wins");
    assert_eq!(out.crashed, vec![(2, 0)]);
    let msg = out.aborted.unwrap_or_default();
    assert!(
        msg.starts_with(
            "no progress for 10 s at round 0; waiting for the reports of nodes [0, 1, 3"
        ),
        "{msg}"
    );

    // Without the plant's state nobody can go on: the stall message says so, and does not
    // blame the nodes.
    let (_, mut r, _) = recorder(Duration::from_secs(10));
    r.handle_timeout(Duration::from_secs(11));
    let msg = r.finish().aborted.unwrap_or_default();
    assert!(
        msg.contains("waiting for the plant's state of round 0") && !msg.contains("nodes ["),
        "{msg}"
    );

    let (_, mut r, _) = recorder(Duration::from_secs(10));
    r.child_exited(Endpoint::Plant, "exit status: 1", Duration::ZERO);
    assert_eq!(
        r.finish().aborted.as_deref(),
        Some("the plant process died (exit status: 1) at round 0")
    );
    let (_, mut r, _) = recorder(Duration::from_secs(10));
    r.interrupt();
    let out = r.finish();
    assert!(out.interrupted);
    assert_eq!(out.aborted.as_deref(), Some("interrupted at round 0"));
}

#[test]
fn a_node_waits_for_its_measurement_then_for_the_missing_in_neighbours() {
    let (sc, design, keys) = quickstart();
    // A regular node with in-neighbours.
    let me = (0..sc.graph.len())
        .find(|&i| {
            !sc.adversaries.iter().any(|(a, _)| *a == i) && !sc.graph.in_neighbours(i).is_empty()
        })
        .unwrap_or_else(|| panic!("no regular node"));
    let me_ep = Endpoint::Node(me as u32);
    let mut m = NodeMachine::new(sc.clone(), design, RUN, me, &keys_for(&keys, me_ep))
        .unwrap_or_else(|e| panic!("{e}"));
    m.drive().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        m.wanted(),
        Wanted {
            frames: usize::MAX,
            plant: true
        },
        "only the plant's measurement helps"
    );
    let rows = sc.system.c(me).nrows();
    m.handle_frame(&seal(
        &keys,
        Endpoint::Plant,
        me_ep,
        0,
        &Body::Measurement(vec![0.0; rows]),
    ));
    m.drive().unwrap_or_else(|e| panic!("{e}"));
    let ins = sc.graph.in_neighbours(me).to_vec();
    assert_eq!(
        m.wanted(),
        Wanted {
            frames: ins.len(),
            plant: false
        }
    );
    // One in-neighbour's frame in, one dead: two fewer to wait for (at least one).
    let n = sc.system.dim();
    m.handle_frame(&seal(
        &keys,
        Endpoint::Node(ins[0] as u32),
        me_ep,
        0,
        &Body::Estimate {
            stamp: 0,
            values: vec![0.0; n],
        },
    ));
    if let Some(&d) = ins.get(1) {
        m.handle_frame(&seal(
            &keys,
            Endpoint::Orchestrator,
            me_ep,
            0,
            &Body::Dead { node: d as u32 },
        ));
    }
    m.drive().unwrap_or_else(|e| panic!("{e}"));
    if ins.len() > 2 {
        assert_eq!(m.wanted().frames, ins.len() - 2);
    }
}

#[test]
fn reports_go_out_in_aligned_blocks_and_the_recorder_takes_them() {
    let (sc, design, keys) = quickstart();
    let window = 16;
    let batch = report_batch(&sc, window);
    let stealthy = sc.adversaries.iter().any(|(_, s)| reads_estimates(s));
    assert_eq!(batch, if stealthy { 1 } else { REPORT_BATCH });
    // A node reports rounds 0..=4 (measurements only: its in-neighbours are dead).
    let me = 0usize;
    let me_ep = Endpoint::Node(me as u32);
    let mut m = NodeMachine::new(sc.clone(), design.clone(), RUN, me, &keys_for(&keys, me_ep))
        .unwrap_or_else(|e| panic!("{e}"));
    m.set_report_batch(4);
    for &j in sc.graph.in_neighbours(me) {
        m.handle_frame(&seal(
            &keys,
            Endpoint::Orchestrator,
            me_ep,
            0,
            &Body::Dead { node: j as u32 },
        ));
    }
    let rows = sc.system.c(me).nrows();
    for k in 0..5 {
        m.handle_frame(&seal(
            &keys,
            Endpoint::Plant,
            me_ep,
            k,
            &Body::Measurement(vec![0.0; rows]),
        ));
    }
    m.drive().unwrap_or_else(|e| panic!("{e}"));
    let reports: Vec<(u64, usize)> = std::iter::from_fn(|| m.poll_transmit())
        .filter(|(to, _)| *to == Endpoint::Orchestrator)
        .map(|(_, bytes)| {
            let f: Frame = decode(&bytes).unwrap_or_else(|e| panic!("{e}"));
            match f.open() {
                Ok(Body::Report(z)) => (f.round, z.len() / sc.system.dim()),
                other => panic!("{other:?}"),
            }
        })
        .collect();
    // Rounds 0-3 in one frame; round 4 waits for its block to end (round 7).
    assert_eq!(reports, vec![(0, 4)]);

    // The recorder takes a block, refuses it again as a replay, and waits for one frame per
    // node and block.
    let trace = ErrorTrace::new(&sc, &design);
    let own = keys_for(&keys, Endpoint::Orchestrator);
    let mut r = Recorder::new(
        sc.clone(),
        &design,
        RUN,
        &own,
        trace,
        STALL_T,
        Duration::ZERO,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    r.set_report_batch(4);
    let nodes = sc.graph.len();
    assert_eq!(
        r.wanted(4).frames,
        nodes + 4,
        "a frame per node, four states"
    );
    assert_eq!(r.wanted(8).frames, 2 * (nodes + 4));
    let n = sc.system.dim();
    let block = seal(
        &keys,
        me_ep,
        Endpoint::Orchestrator,
        0,
        &Body::Report(vec![0.5; 4 * n]),
    );
    r.handle_frame(&block, Duration::ZERO);
    assert_eq!(r.wanted(4).frames, nodes - 1 + 4);
    r.handle_frame(&block, Duration::ZERO);
    assert_eq!(r.refusals().replayed, 1);
    // Five rounds in one frame is more than a block can hold.
    r.handle_frame(
        &seal(
            &keys,
            Endpoint::Node(1),
            Endpoint::Orchestrator,
            0,
            &Body::Report(vec![0.5; 5 * n]),
        ),
        Duration::ZERO,
    );
    assert_eq!(r.refusals().undecodable, 1);
}

const STALL_T: Duration = Duration::from_secs(60);

/// The plant's batches of measurements: a node takes every round of one, refuses one of the
/// wrong shape (a count out of 2..=4, values that are not that many rounds of its rows, rounds
/// beyond the run) as undecodable, and a second copy as a replay.
#[test]
fn a_node_takes_a_batch_of_measurements_and_refuses_bad_ones() {
    let (sc, me, mut m, keys) = regular_node();
    let me_ep = Endpoint::Node(me as u32);
    let rows = sc.system.c(me).nrows();
    let batch = |rounds: u64, len: usize| Body::Measurements {
        rounds,
        values: vec![0.25; len],
    };
    let feed = |m: &mut NodeMachine, round: u64, b: &Body| {
        m.handle_frame(&seal(&keys, Endpoint::Plant, me_ep, round, b));
    };
    for (round, b) in [
        (0, batch(1, rows)),
        (0, batch(5, 5 * rows)),
        (0, batch(3, 3 * rows + 1)),
        (sc.rounds - 2, batch(3, 3 * rows)),
    ] {
        feed(&mut m, round, &b);
    }
    assert_eq!(m.wire_stats().refused.undecodable, 4);
    feed(&mut m, 0, &batch(3, 3 * rows));
    assert!(!m.wanted().plant, "round 0's measurement is in");
    feed(&mut m, 0, &batch(3, 3 * rows));
    assert_eq!(m.wire_stats().refused.replayed, 1);
    assert_eq!(m.wire_stats().refused.undecodable, 4);
}

/// What the plant's outboxes lose reaches the run's IPC losses: the plant says it on `Stop`
/// (before its refusals, and only when there is something to say), the recorder adds it,
/// and a node cannot say it in the plant's name.
#[test]
fn the_plants_outbox_losses_are_counted() {
    let (sc, _, keys) = quickstart();
    let own = keys_for(&keys, Endpoint::Plant);
    let stop = |p: &mut PlantMachine| {
        p.handle_frame(&seal(
            &keys,
            Endpoint::Orchestrator,
            Endpoint::Plant,
            0,
            &Body::Stop,
        ));
        std::iter::from_fn(|| p.poll_transmit())
            .filter(|(to, _)| *to == Endpoint::Orchestrator)
            .map(|(_, b)| FrameView::decode(&b).and_then(|f| f.open()))
            .collect::<Vec<_>>()
    };
    let mut p = PlantMachine::new(&sc, RUN, 3, &own).unwrap_or_else(|e| panic!("{e}"));
    p.note_losses(2);
    p.note_losses(5);
    let said = stop(&mut p);
    assert!(
        matches!(
            said.as_slice(),
            [Ok(Body::PlantLosses(7)), Ok(Body::Refused(_))]
        ),
        "{said:?}"
    );
    let mut quiet = PlantMachine::new(&sc, RUN, 3, &own).unwrap_or_else(|e| panic!("{e}"));
    quiet.note_losses(0);
    let said = stop(&mut quiet);
    assert!(
        matches!(said.as_slice(), [Ok(Body::Refused(_))]),
        "{said:?}"
    );

    let (_, mut r, keys) = recorder(Duration::from_secs(60));
    r.begin_stop();
    let now = Duration::from_secs(1);
    let from_plant = seal(
        &keys,
        Endpoint::Plant,
        Endpoint::Orchestrator,
        0,
        &Body::PlantLosses(7),
    );
    let forged = seal(
        &keys,
        Endpoint::Node(0),
        Endpoint::Orchestrator,
        0,
        &Body::PlantLosses(1000),
    );
    r.handle_frame(&forged, now);
    r.handle_frame(&from_plant, now);
    r.handle_frame(&from_plant, now);
    assert_eq!(r.finish().ipc_losses, 7);
}

/// A compromised node holds its keys: frames of every future round (its reports to the
/// recorder, its frames to an out-neighbour) would be buffered for the whole run, a slot of
/// every node per round at the recorder (450 MB in 1.5 s over a 10^6-round run). Frames
/// further ahead than an honest sender can be (twice the plant's window) are refused and
/// counted; one within it is taken.
#[test]
fn frames_further_ahead_than_an_honest_sender_can_be_are_not_buffered() {
    let window = 16;
    let ahead = 2 * window + 2;
    let (sc, mut r, keys) = recorder(Duration::from_secs(60));
    r.set_timing(Timing::Lockstep, window);
    let n = sc.system.dim();
    let from = Endpoint::Node(0);
    let report = |round: u64| {
        seal(
            &keys,
            from,
            Endpoint::Orchestrator,
            round,
            &Body::Report(vec![0.0; n]),
        )
    };
    let now = Duration::from_secs(1);
    r.handle_frame(&report(ahead - 1), now);
    assert_eq!(r.refusals().total(), 0, "within the bound");
    for round in [ahead, ahead + 1, 1000, sc.rounds - 1] {
        r.handle_frame(&report(round), now);
    }
    assert_eq!(r.refusals().wrong_run, 4);

    let (sc, me, mut m, keys) = regular_node();
    m.set_timing(Timing::Lockstep, window);
    let j = Endpoint::Node(sc.graph.in_neighbours(me)[0] as u32);
    let me_ep = Endpoint::Node(me as u32);
    let est = |round: u64| {
        seal(
            &keys,
            j,
            me_ep,
            round,
            &Body::Estimate {
                stamp: round,
                values: vec![1.0; n],
            },
        )
    };
    m.handle_frame(&est(ahead - 1));
    assert_eq!(m.wire_stats().refused.total(), 0, "within the bound");
    for round in [ahead, 500, sc.rounds - 1] {
        m.handle_frame(&est(round));
    }
    assert_eq!(m.wire_stats().refused.wrong_run, 3);
}

/// A node's `Stats` mean it is done only once its reports are all in: a compromised node
/// that sent them at start-up and then died is declared dead (everyone waited for it until
/// the stall timeout, and the run was aborted).
#[test]
fn a_node_that_sent_its_stats_early_and_died_is_dead() {
    let (sc, mut r, keys) = recorder(Duration::from_secs(60));
    r.set_timing(Timing::Lockstep, 16);
    let now = Duration::from_secs(1);
    let stats = Body::Stats {
        stats: crate::wire::WireStats::default(),
        links: Vec::new(),
    };
    r.handle_frame(
        &seal(&keys, Endpoint::Node(3), Endpoint::Orchestrator, 0, &stats),
        now,
    );
    r.child_exited(Endpoint::Node(3), "signal 9", now);
    assert!(
        std::iter::from_fn(|| r.poll_event()).any(|e| matches!(
            e,
            RecorderEvent::NodeDead {
                node: 3,
                round: 0,
                ..
            }
        )),
        "node 3 is dead from round 0"
    );
    assert!(
        std::iter::from_fn(|| r.poll_transmit()).count() >= sc.graph.len(),
        "and everyone is told"
    );
}

#[test]
fn a_node_that_counts_only_some_of_its_in_links_is_unreported() {
    let (sc, mut r, keys) = recorder(Duration::from_secs(60));
    r.set_timing(
        Timing::Deadline {
            period_ns: 10_000_000,
            epoch_unix_ns: 0,
        },
        4,
    );
    let counts = |to: usize, skip: Option<usize>| -> Vec<NetLink> {
        sc.graph
            .in_neighbours(to)
            .iter()
            .filter(|&&j| Some(j) != skip)
            .map(|&j| NetLink {
                from: j as u32,
                on_time: sc.rounds,
                late: vec![0; 4],
                ..NetLink::default()
            })
            .collect()
    };
    // Node `a` counts all its in-links, node `b` all but one; the others send nothing.
    let with_in = |i: usize| sc.graph.in_neighbours(i).len() >= 2;
    let a = (0..sc.graph.len()).find(|&i| with_in(i)).unwrap_or(0);
    let b = (a + 1..sc.graph.len()).find(|&i| with_in(i)).unwrap_or(1);
    let dropped = sc.graph.in_neighbours(b)[0];
    for (i, skip) in [(a, None), (b, Some(dropped))] {
        let body = Body::NetStats {
            links: counts(i, skip),
            predicted_measurements: 0,
        };
        let from = Endpoint::Node(i as u32);
        r.handle_frame(
            &seal(&keys, from, Endpoint::Orchestrator, sc.rounds, &body),
            Duration::from_secs(1),
        );
    }
    let d = r.finish().deadline.expect("deadline outcome");
    assert!(!d.unreported_links.contains(&a), "{:?}", d.unreported_links);
    assert!(d.unreported_links.contains(&b), "{:?}", d.unreported_links);
    let has = |from: usize, to: usize| d.links.iter().any(|((f, t), _)| (*f, *t) == (from, to));
    // What node b did count is still there; the link it left out is not made up.
    assert!(sc.graph.in_neighbours(b)[1..].iter().all(|&j| has(j, b)));
    assert!(!has(dropped, b));
    assert!(sc.graph.in_neighbours(a).iter().all(|&j| has(j, a)));
}
