//! The channel's randomness has the statistics the models promise: every decision is
//! `ChannelModel::decide(seed, from, to, round)`, a keyed SplitMix64 hash of
//! `(seed, purpose, link, round)` (`secest::rng::KeyedHash`), and over many links and rounds
//! the erasure, delay, replay and up frequencies stay within their confidence intervals:
//!
//! - the total frequency within its two-sided 99.99 % interval (`z = 3.9`);
//! - every link's frequency within its interval with a Bonferroni correction for the number
//!   of links (`z = 4.9`: about 1e-6 per link);
//! - the spread of the per-link counts consistent with independent links (a dispersion test:
//!   `sum (x - np)^2 / (np(1-p))` is chi-square with one degree of freedom per link);
//! - the delays and replay ages uniform (chi-square).
//!
//! The seed is fixed, so the test is deterministic; a biased or correlated generator fails
//! it (checked by scaling `rng::unit` by 0.99, and by reducing the mixer to one xor-shift,
//! which leaves a Weyl sequence: far too regular, the dispersion test catches it).

use secest::channel::{ChannelModel, Fate, Schedule};

const LINKS: usize = 400;
const ROUNDS: u64 = 4_000;
const SEED: u64 = 2026;

/// Counts, per link, the rounds for which `event` holds, and checks the per-link and total
/// frequencies against `p` and the dispersion of the per-link counts (Bernoulli rounds).
fn check_frequency(what: &str, p: f64, event: impl Fn(usize, usize, u64) -> bool) {
    let n = ROUNDS as f64;
    check_counts(what, n * p, n * p * (1.0 - p), event);
}

/// [`check_frequency`] for a per-link count with the given mean and variance.
fn check_counts(what: &str, mean: f64, var: f64, event: impl Fn(usize, usize, u64) -> bool) {
    let sd = var.sqrt();
    let mut total = 0.0;
    let mut dispersion = 0.0;
    for l in 0..LINKS {
        // Links of a random-looking graph: neighbouring ids in both directions.
        let (from, to) = (l, (l * 7 + 1) % (LINKS + 3));
        let hits = (0..ROUNDS).filter(|&k| event(from, to, k)).count() as f64;
        let z = (hits - mean) / sd;
        assert!(
            z.abs() < 4.9,
            "{what}: link {from}->{to} has {hits} events in {ROUNDS} rounds (expected {mean:.0}), z = {z:.2}"
        );
        dispersion += z * z;
        total += hits;
    }
    let l = LINKS as f64;
    let z = (total - l * mean) / (l * var).sqrt();
    assert!(
        z.abs() < 3.9,
        "{what}: {total} events in total (expected {:.0}), z = {z:.2}",
        l * mean
    );
    // Chi-square with LINKS degrees of freedom: mean LINKS, variance 2 LINKS.
    let zd = (dispersion - l) / (2.0 * l).sqrt();
    assert!(
        zd.abs() < 3.9,
        "{what}: per-link counts are over- or under-dispersed: chi-square {dispersion:.0} for {LINKS} links (z = {zd:.2})"
    );
}

/// Chi-square of `counts` against the uniform distribution, below its 99.99 % quantile for
/// `counts.len() - 1` degrees of freedom (given for up to 7 degrees of freedom).
fn check_uniform(what: &str, counts: &[u64]) {
    const Q9999: [f64; 8] = [0.0, 15.14, 18.42, 21.11, 23.51, 25.74, 27.86, 29.88];
    let total: u64 = counts.iter().sum();
    let e = total as f64 / counts.len() as f64;
    let chi2: f64 = counts.iter().map(|&c| (c as f64 - e).powi(2) / e).sum();
    let limit = Q9999[counts.len() - 1];
    assert!(
        chi2 < limit,
        "{what}: {counts:?} is not uniform (chi-square {chi2:.1}, 99.99 % limit {limit})"
    );
}

#[test]
fn erasure_frequencies_stay_within_their_confidence_intervals() {
    for p in [0.1, 0.3, 0.5] {
        let model = ChannelModel::Erasure { p };
        check_frequency(&format!("{model}"), p, |from, to, k| {
            model.decide(SEED, from, to, k).current == Fate::Dropped
        });
    }
}

#[test]
fn erasure_delay_erasures_and_replay_ages_have_the_right_distribution() {
    let (e, t) = (0.3, 3u64);
    let model = ChannelModel::ErasureDelay { e, t };
    check_frequency(&format!("{model}"), e, |from, to, k| {
        model.decide(SEED, from, to, k).current == Fate::Dropped
    });
    let mut ages = vec![0u64; t as usize];
    for l in 0..LINKS {
        for k in 0..ROUNDS {
            let d = model.decide(SEED, l, l + 1, k);
            match (d.current, d.replay) {
                (Fate::Dropped, Some(age)) => ages[(age - 1) as usize] += 1,
                (Fate::Arrives(0), None) => {}
                other => panic!("{model}: unexpected decision {other:?}"),
            }
        }
    }
    check_uniform(&format!("{model}: replay ages"), &ages);
}

#[test]
fn delays_are_uniform_and_independent_of_the_link() {
    let t = 3u64;
    let model = ChannelModel::Delay { t };
    let mut delays = vec![0u64; t as usize + 1];
    for l in 0..LINKS {
        for k in 0..ROUNDS {
            match model.decide(SEED, l, (l * 3 + 2) % LINKS, k).current {
                Fate::Arrives(d) => delays[d as usize] += 1,
                Fate::Dropped => panic!("{model} dropped a message"),
            }
        }
    }
    check_uniform(&format!("{model}"), &delays);
    // On time with probability 1 / (T + 1), per link and in total.
    check_frequency(
        &format!("{model}: on time"),
        1.0 / (t + 1) as f64,
        |from, to, k| model.decide(SEED, from, to, k).on_time(),
    );
}

#[test]
fn random_schedule_ups_have_the_right_frequency() {
    // Blocks of `(T + 2) / 2` rounds: one guaranteed up (a drawn slot), and each other round
    // up with probability q. Over whole blocks a link's ups are 1 + Binomial(block - 1, q)
    // per block.
    let (t, q) = (4u64, 0.4);
    let model = ChannelModel::Schedule(Schedule::Random {
        t,
        up_probability: q,
    });
    let block = (t + 2) / 2;
    assert_eq!(
        ROUNDS % block,
        1,
        "the check below drops the last, partial block"
    );
    let blocks = (ROUNDS / block) as f64;
    let others = (block - 1) as f64;
    check_counts(
        &format!("{model}"),
        blocks * (1.0 + others * q),
        blocks * others * q * (1.0 - q),
        |from, to, k| k < ROUNDS - 1 && model.decide(SEED, from, to, k).on_time(),
    );
}
