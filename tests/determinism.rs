//! Same scenario and seed: the same bits. Another seed: another trace, where the seed
//! decides something.

use secest_tests::{config, run};

#[test]
fn same_seed_same_digest_for_every_config() {
    for (name, _) in scenario::EMBEDDED {
        let a = run(config(name));
        let b = run(config(name));
        assert_eq!(a.digest(), b.digest(), "{name}");
        assert_eq!(a.trace.abs, b.trace.abs, "{name}");
        assert_eq!(a.outcome.links, b.outcome.links, "{name}");
    }
}

#[test]
fn another_seed_another_digest_where_randomness_decides() {
    for name in [
        "quickstart",
        "corollary1-delay",
        "proposition1-erasure-delay",
        "theorem2-erasure",
        "theorem1-schedule",
    ] {
        let a = run(config(name));
        let mut sc = config(name);
        sc.seed += 1;
        let b = run(sc);
        assert_ne!(
            a.digest(),
            b.digest(),
            "{name}: the seed drives the channel"
        );
    }
    // A perfect channel and deterministic adversaries: the seed decides nothing.
    let a = run(config("example1-impossible"));
    let mut sc = config("example1-impossible");
    sc.seed += 1;
    assert_eq!(a.digest(), run(sc).digest());
}

#[test]
fn one_flipped_bit_changes_the_digest() {
    use secest::trace::TraceDigest;
    let est = vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
    let regular = vec![true, true, false];
    let digest = |e: &[f64]| {
        let mut d = TraceDigest::new();
        d.feed(&est, &regular);
        d.feed(e, &regular);
        d.hex()
    };
    let base = digest(&est);
    for i in 0..4 {
        let mut e = est.clone();
        e[i] = f64::from_bits(e[i].to_bits() ^ 1);
        assert_ne!(digest(&e), base, "a flipped low bit of entry {i}");
    }
    // A compromised node's estimate is not part of the digest.
    let mut e = est.clone();
    e[5] = -1.0;
    assert_eq!(digest(&e), base);
}

#[test]
fn the_digest_covers_every_estimate_bit() {
    let a = run(config("quickstart"));
    let mut sc = config("quickstart");
    sc.rounds -= 1;
    assert_ne!(
        a.digest(),
        run(sc).digest(),
        "one round less, another digest"
    );
}

/// The trace digest of every embedded config, pinned. The other tests compare drivers with
/// each other (`simulate`, the harness, the processes); this one notices when all of them
/// change together: an optimisation that reorders a sum, a new rounding, a generator change.
/// The issue on speed allows digests to change once, and that change was made (the keyed
/// hash); a deliberate change since must update this table and say why in its note. The
/// digest's function changed once since, from BLAKE3 to XXH3-128 (2026-12-22, for speed):
/// the estimates did not, which a one-off check showed (BLAKE3 of every config's bytes
/// under the new code gave the old table).
/// (Pinned on x86-64 Linux, where CI runs.)
#[test]
fn the_digests_of_the_configs_are_pinned() {
    const PINNED: &[(&str, &str)] = &[
        ("noisy-plant", "766803f8dad06a5c75938dc7df066234"),
        ("price-of-resilience", "81c890ae7721d7af3c9d1e08c96e95c9"),
        ("baseline-lfse-schedule", "67b5aaf417b77365286a7b6a8d7d094a"),
        ("baseline-mean", "9eacc703417706c216b879d9b1927a45"),
        ("corollary1-delay", "e656bbf68da817b76064ea98e5cbb5ba"),
        ("example1-impossible", "ee6e30129e98fb146f180834af1d7ce5"),
        ("hidden-slow-mode", "a70793971b2e6752be578dd0fead5e9a"),
        ("marginal-mode", "e75ee4c684b621688eb98ca473029db4"),
        (
            "proposition1-erasure-delay",
            "2be46e4a9d3d96fa96fea6213fc78c4b",
        ),
        ("oscillating-erasure", "a9d18948f7c4d2598a460c19ca153fa3"),
        ("oscillating-schedule", "c6fd3f05693f82355f6f8b704abf90e0"),
        ("quickstart", "774e9cf329ce5e6c2aa379695f911fba"),
        ("remark-silent-m2", "53c8298560558a3794b9dc0d70a620c1"),
        ("theorem1-schedule", "19962c1c0c2be61687bf9b4f2cc42aec"),
        ("theorem2-erasure", "4830c49862349b022688017eb145f04d"),
        ("weighted-trimming", "264ed6f4e24601002ed1ef5de461099a"),
        ("theorem2-worst-case", "343872af44b6bbb50f3a4b80ba172af9"),
    ];
    let mut names: Vec<&str> = scenario::EMBEDDED.iter().map(|(n, _)| *n).collect();
    names.sort_unstable();
    let mut pinned: Vec<&str> = PINNED.iter().map(|(n, _)| *n).collect();
    pinned.sort_unstable();
    assert_eq!(names, pinned, "every embedded config has a pinned digest");
    let changed: Vec<String> = PINNED
        .iter()
        .filter_map(|(name, want)| {
            let got = run(config(name)).digest();
            (got != *want).then(|| format!("{name}: {got} (pinned {want})"))
        })
        .collect();
    assert!(
        changed.is_empty(),
        "the simulator's bits changed:\n  {}",
        changed.join("\n  ")
    );
}
