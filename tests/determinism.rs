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
/// hash); a deliberate change since must update this table and say why in its note.
/// (Pinned on x86-64 Linux, where CI runs.)
#[test]
fn the_digests_of_the_configs_are_pinned() {
    const PINNED: &[(&str, &str)] = &[
        (
            "noisy-plant",
            "2e2211d04391ef0ffb7277969f3dfbb17b22d408a98e8467e89ee1981bfaacf4",
        ),
        (
            "price-of-resilience",
            "cf8f6a930ed70529de2078dd2fa519bc47e484b2a27fa6497aaaf80095317e9a",
        ),
        (
            "baseline-lfse-schedule",
            "365ae4fdb62ea957aeae338ad87ba42c7ee9d13336fecb18f2a7a81863664e94",
        ),
        (
            "baseline-mean",
            "4e2c3f3fb27a46a6dbd4ab5349b13b1da7519f45b800cb84f0694170c7e58d6b",
        ),
        (
            "corollary1-delay",
            "352ae4f444d30fd0022f3718bd149941a446dcb250e64ee80241a731cb995834",
        ),
        (
            "example1-impossible",
            "df4cf2a3b1f1d7db9d39f5972b9a6016e091ca862edc90ce9e3ce9354ce5cd89",
        ),
        (
            "hidden-slow-mode",
            "265a5ce3f214d15bed56d08c480a8d6add074187eec4d726418ce074702e08a1",
        ),
        (
            "marginal-mode",
            "585fba30e99417b1881415c338210f71d29961fc99d773071af81cecaa1a7361",
        ),
        (
            "proposition1-erasure-delay",
            "e689adf72489d794a834cf327e718800fb7f4a732dfd6390cca78b58f6825a74",
        ),
        (
            "oscillating-erasure",
            "bbacedd2a1908743697111919f53cb090a9271173cc1fe849632b7cc8cf43e2f",
        ),
        (
            "oscillating-schedule",
            "46114448b97d822bccee7eb2e8aff3169dbaf16ac4c905f0f6c0fb4deb7db0cc",
        ),
        (
            "quickstart",
            "81fafd5a01cd485961f285c415280c30fe68334dfe6612dc768cbce0dcf8ede7",
        ),
        (
            "remark-silent-m2",
            "a8801938b96c57a5fb3d052c6c34f49e5254d747c1d463bb7335b5576a699187",
        ),
        (
            "theorem1-schedule",
            "71bd0ad6b1339afccb72345be4aa0a71ac5427f86dab256705fec25d03e92bb3",
        ),
        (
            "theorem2-erasure",
            "f9a20b0c39b473abee4e37690e4d99356facfb478281400884426ad71c3b992f",
        ),
        (
            "weighted-trimming",
            "d32cccac11a5f098a64d2972fbbe0892baf1f652d6f68ad930c4f5eb29aee8db",
        ),
        (
            "theorem2-worst-case",
            "1a8f6c5f8b4f2e2cb78e087aaa264f1c8fe7745a20e533746f362d3660424bb9",
        ),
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
