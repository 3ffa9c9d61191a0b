//! The round protocol's machines driven by the in-process harness: the same bits as
//! `simulate` for every embedded config whatever the delivery order, a node's death at any
//! step ending the run cleanly, hostile frames counted and never panicking. The proptest
//! runner is deterministic (fixed seed), as in `secest/tests/properties.rs`.

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use secest::sim::{simulate, Design, Scenario};
use secest::trace::ErrorTrace;
use secest_ipc::protocol::harness::{self, Faults, HarnessRun};
use secest_ipc::protocol::RecorderEvent;

fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0x5EC_E57),
        failure_persistence: None,
        ..Config::default()
    }
}

fn scenario(name: &str) -> (Scenario, Design) {
    let text = scenario::embedded(name).unwrap_or_else(|| panic!("no config {name}"));
    let sc = scenario::parse(text, name)
        .unwrap_or_else(|e| panic!("{e}"))
        .scenario;
    let design = Design::new(&sc).unwrap_or_else(|e| panic!("{name}: {e}"));
    (sc, design)
}

/// `simulate`'s trace digest and total channel counts.
fn simulated(sc: &Scenario, design: &Design) -> (String, secest::channel::LinkCounts) {
    let mut trace = ErrorTrace::new(sc, design);
    let out = simulate(sc, design, &mut trace).unwrap_or_else(|e| panic!("{e}"));
    (trace.digest.hex(), out.channel_totals())
}

fn totals(run: &HarnessRun) -> secest::channel::LinkCounts {
    let mut t = secest::channel::LinkCounts::default();
    for (_, c) in &run.outcome.links {
        t.add(c);
    }
    t
}

fn assert_clean_and_equal(name: &str, sc: &Scenario, design: &Design, seed: u64, run: &HarnessRun) {
    let (want, counts) = simulated(sc, design);
    let o = &run.outcome;
    assert_eq!(o.aborted, None, "{name}, seed {seed}");
    assert_eq!(o.rounds_completed, sc.rounds, "{name}, seed {seed}");
    assert_eq!(
        o.trace.digest.hex(),
        want,
        "{name}, seed {seed}: digest differs from simulate"
    );
    assert_eq!(
        totals(run),
        counts,
        "{name}, seed {seed}: channel counts differ"
    );
    assert_eq!(
        (o.auth_failures, o.bad_frames, o.ipc_losses),
        (0, 0, 0),
        "{name}"
    );
    assert!(o.crashed.is_empty(), "{name}");
}

/// An embedded config cut to `rounds` rounds (the property tests explore many cases).
fn short(idx: usize, rounds: u64) -> (&'static str, Scenario, Design) {
    let (name, _) = scenario::EMBEDDED[idx % scenario::EMBEDDED.len()];
    let (mut sc, _) = scenario(name);
    sc.rounds = sc.rounds.min(rounds);
    let design = Design::new(&sc).unwrap_or_else(|e| panic!("{name}: {e}"));
    (name, sc, design)
}

#[test]
fn every_embedded_config_gives_simulates_digest() {
    for (name, _) in scenario::EMBEDDED {
        let (sc, design) = scenario(name);
        let run = harness::run(&sc, &design, 1, &Faults::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_clean_and_equal(name, &sc, &design, 1, &run);
    }
}

proptest! {
    #![proptest_config(config(64))]

    /// Whatever order the transport delivers frames in, the run computes simulate's bits.
    #[test]
    fn delivery_order_does_not_matter(idx in 0usize..64, seed in any::<u64>()) {
        let (name, sc, design) = short(idx, 30);
        let run = harness::run(&sc, &design, seed, &Faults::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_clean_and_equal(name, &sc, &design, seed, &run);
    }

    /// Duplicated and replayed frames (authentic, so they pass the MAC) change nothing.
    #[test]
    fn duplicates_and_replays_change_nothing(
        idx in 0usize..64,
        seed in any::<u64>(),
        dup in 0u32..300,
        replay in 0u32..300,
    ) {
        let (name, sc, design) = short(idx, 25);
        let faults = Faults { duplicate_per_mille: dup, replay_per_mille: replay, ..Faults::default() };
        let run = harness::run(&sc, &design, seed, &faults)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_clean_and_equal(name, &sc, &design, seed, &run);
        // Every replay that reached a live recipient was counted there as refused.
        prop_assert_eq!(run.replays_refused, run.replays_delivered, "{}: a replay was taken", name);
        prop_assert!(run.outcome.refused.replayed <= run.replays_delivered + run.delivered);
    }

    /// Garbage, forged and oversized frames are each counted as refused, never panic, and
    /// change no estimate.
    #[test]
    fn hostile_frames_are_counted_and_harmless(
        idx in 0usize..64,
        seed in any::<u64>(),
        garbage in 0u32..24,
        forged in 0u32..24,
        oversized in 0u32..4,
    ) {
        let (name, sc, design) = short(idx, 20);
        let faults = Faults { garbage, forged, oversized, ..Faults::default() };
        let run = harness::run(&sc, &design, seed, &faults)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let (want, _) = simulated(&sc, &design);
        let o = &run.outcome;
        prop_assert_eq!(&o.aborted, &None);
        prop_assert_eq!(o.trace.digest.hex(), want, "{}", name);
        prop_assert_eq!(run.hostile_refused, run.hostile_delivered, "{}: a hostile frame was taken", name);
        prop_assert!(o.auth_failures + o.bad_frames <= u64::from(garbage + forged + oversized));
        prop_assert_eq!(o.ipc_losses, 0);
    }

    /// A node's death at any step, start-up included, ends the run cleanly: the dead node is
    /// recorded as crashed, the others finish every round, and every round recorded before
    /// the death has simulate's bits.
    #[test]
    fn a_death_at_any_step_ends_the_run_cleanly(
        idx in 0usize..64,
        seed in any::<u64>(),
        victim in any::<proptest::sample::Index>(),
        when in 0u64..1000,
    ) {
        let (name, sc, design) = short(idx, 25);
        let full = harness::run(&sc, &design, seed, &Faults::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let v = victim.index(sc.graph.len());
        let step = full.delivered * when / 1000;
        let faults = Faults { death: Some((v, step)), ..Faults::default() };
        let run = harness::run(&sc, &design, seed, &faults)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let o = &run.outcome;
        prop_assert_eq!(&o.aborted, &None, "{}: node {} died at step {}", name, v, step);
        prop_assert_eq!(o.rounds_completed, sc.rounds);
        prop_assert_eq!(o.ipc_losses, 0);
        if let Some(at) = run.killed_at {
            prop_assert_eq!(o.crashed.len(), 1, "{}", name);
            prop_assert_eq!(o.crashed[0].0, v);
            prop_assert!(o.crashed[0].1 >= at);
            let dead_events = run.events.iter().filter(|e| matches!(e, RecorderEvent::NodeDead { node, .. } if *node == v)).count();
            prop_assert_eq!(dead_events, 1);
            for k in 0..at {
                let (a, r) = o.trace.round_errors(k);
                let (fa, fr) = full.outcome.trace.round_errors(k);
                prop_assert!(a.iter().zip(fa).chain(r.iter().zip(fr)).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{}: round {} recorded before the death differs", name, k);
            }
            // Every other node sent its counters: its in-links report what was sent.
            for to in (0..sc.graph.len()).filter(|&to| to != v && !sc.graph.in_neighbours(to).is_empty()) {
                let sent: u64 = o.links.iter().filter(|((_, t), _)| *t == to).map(|(_, c)| c.sent).sum();
                prop_assert!(sent > 0, "{}: node {} reported nothing", name, to);
            }
        } else {
            prop_assert!(o.crashed.is_empty());
        }
    }

    /// Dropped frames (the sender is told) never panic a machine: the run either completes,
    /// with the losses counted or simulate's bits, or ends with the stall watchdog's message.
    #[test]
    fn dropped_frames_end_in_a_stall_or_are_counted(
        idx in 0usize..64,
        seed in any::<u64>(),
        drop in 1u32..30,
    ) {
        let (name, sc, design) = short(idx, 20);
        let faults = Faults { drop_per_mille: drop, ..Faults::default() };
        let run = harness::run(&sc, &design, seed, &faults)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let o = &run.outcome;
        match &o.aborted {
            Some(msg) => prop_assert!(msg.starts_with("no progress for 60 s at round"), "{}", msg),
            None => {
                let (want, _) = simulated(&sc, &design);
                prop_assert!(o.ipc_losses > 0 || run.dropped == 0 || o.trace.digest.hex() == want);
                prop_assert_eq!(o.rounds_completed, sc.rounds);
            }
        }
    }
}

/// Replays are counted as `replayed`, by the process that got them, and reach the outcome
/// (neither `auth_failures` nor `bad_frames` counts them).
#[test]
fn replays_are_counted_as_replayed() {
    let (name, sc, design) = short(0, 30);
    let faults = Faults {
        replay_per_mille: 200,
        ..Faults::default()
    };
    let run = harness::run(&sc, &design, 7, &faults).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_clean_and_equal(name, &sc, &design, 7, &run);
    assert!(run.replays_delivered > 0, "{name}: no replay was delivered");
    assert_eq!(run.replays_refused, run.replays_delivered, "{name}");
    let o = &run.outcome;
    assert!(o.refused.replayed > 0, "{name}: {:?}", o.refused);
    let by: u64 = o.refused_by.iter().map(|(_, r)| r.replayed).sum();
    assert_eq!(by, o.refused.replayed);
    assert!(
        o.refused_by
            .iter()
            .any(|(e, _)| *e == secest_ipc::wire::Endpoint::Plant),
        "{name}: the plant's counts reach the outcome"
    );
}
