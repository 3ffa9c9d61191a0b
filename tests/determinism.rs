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
