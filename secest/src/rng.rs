//! Seeded, portable, counter-based randomness.
//!
//! Every random decision in the project (a channel drop, a delay, a schedule phase, an
//! adversary's noise, a random graph) is a pure function of `(seed, purpose, stream, index)`:
//! the ChaCha8 stream cipher keyed by `(seed, purpose)`, with the stream number `stream` (a
//! link, an adversary/recipient pair, ...) and the block position `index` (usually the
//! round). Each index owns exactly two 32-bit words (one `u64`), so a decision never depends
//! on how many other decisions were drawn before it, on arrival order, or on the clock.
//! ChaCha8 output is specified bit for bit, so runs are reproducible across machines and
//! `rand` releases (`StdRng` is not).

use rand::RngCore;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a random stream decides; part of the key, so streams for different purposes are
/// independent even when they share a seed and a stream number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Purpose {
    /// Per-link, per-round channel decisions (drop, delay, extra schedule ups).
    Channel = 1,
    /// Per-link schedule structure (periodic phase, guaranteed slot per block).
    Schedule = 2,
    /// Per-(adversary, recipient) noise of randomised strategies.
    Adversary = 3,
    /// Random graph generators.
    Graph = 4,
    /// Bootstrap resampling of Monte Carlo results (`mss`).
    Bootstrap = 5,
    /// Process and measurement noise (`noise`).
    Noise = 6,
}

/// A stream id for the directed link `from -> to`.
pub fn link_stream(from: usize, to: usize) -> u64 {
    ((from as u64) << 32) | (to as u64 & 0xffff_ffff)
}

/// Random access into one keyed ChaCha8 stream, with a fast path for sequential indices.
///
/// `CounterRng::new(s, p, st).at(i)` returns the same two words whatever was asked before.
#[derive(Clone, Debug)]
pub struct CounterRng {
    rng: ChaCha8Rng,
    next: u64,
}

impl CounterRng {
    /// Words of the stream owned by one index.
    const WORDS_PER_INDEX: u128 = 2;

    pub fn new(seed: u64, purpose: Purpose, stream: u64) -> Self {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        key[8..16].copy_from_slice(&(purpose as u64).to_le_bytes());
        key[16..24].copy_from_slice(b"secest\x00\x01");
        let mut rng = ChaCha8Rng::from_seed(key);
        rng.set_stream(stream);
        Self { rng, next: 0 }
    }

    /// The 64-bit word owned by `index`.
    pub fn at(&mut self, index: u64) -> u64 {
        if index != self.next {
            self.rng
                .set_word_pos(u128::from(index) * Self::WORDS_PER_INDEX);
        }
        self.next = index.wrapping_add(1);
        self.rng.next_u64()
    }
}

/// The SplitMix64 output function (Stafford's "Mix13" finalizer): a bijection of `u64`
/// with full avalanche.
#[inline(always)]
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The golden-ratio increment of SplitMix64's Weyl sequence.
const GOLDEN: u64 = 0x9e37_79b9_7f4a_7c15;

/// A keyed hash for per-decision randomness: `at(index)` is SplitMix64's output at position
/// `index` of a sequence whose start is the key `(seed, purpose, stream)` hashed, so a
/// decision costs a multiplication-and-xor chain (a few nanoseconds) and reads no state, in
/// any order. SplitMix64 passes BigCrush as a sequential generator; different streams start
/// at hashed, effectively independent points of the 2^64-periodic sequence (two streams
/// overlap within `N` indices with probability about `N^2 / 2^64`). `secest` uses it for
/// every decision taken per link, round or recipient (channels, schedules, adversaries);
/// ChaCha8 ([`CounterRng`]) stays for what is drawn once (random graphs, bootstrap resampling).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct KeyedHash {
    start: u64,
}

impl KeyedHash {
    pub fn new(seed: u64, purpose: Purpose, stream: u64) -> Self {
        let k = mix64(seed ^ 0x7365_6365_7374_0002); // "secest", key layout 2
        let k = mix64(k ^ (purpose as u64).wrapping_mul(GOLDEN));
        Self {
            start: mix64(k ^ stream),
        }
    }

    /// The 64-bit word owned by `index`.
    #[inline]
    pub fn at(&self, index: u64) -> u64 {
        keyed_word(self.start, index_offset(index))
    }

    /// The stream's key: `at(i) == keyed_word(key(), index_offset(i))`, so that a loop over
    /// many streams at one index reads only their keys.
    pub(crate) fn key(&self) -> u64 {
        self.start
    }
}

/// What index `i` adds to a stream's key ([`keyed_word`]).
#[inline(always)]
pub(crate) fn index_offset(index: u64) -> u64 {
    index.wrapping_add(1).wrapping_mul(GOLDEN)
}

/// [`KeyedHash::at`] from the stream's key and the index's offset: integer operations only,
/// the same bits whether a loop computes it one stream at a time or many side by side.
#[inline(always)]
pub(crate) fn keyed_word(key: u64, offset: u64) -> u64 {
    mix64(key.wrapping_add(offset))
}

/// A uniform number in `[0, 1)` from the top 53 bits of `word`.
pub fn unit(word: u64) -> f64 {
    (word >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A number in `0..n` (`n > 0`) by the multiply-shift map; its bias is below `n / 2^64`.
pub fn below(word: u64, n: u64) -> u64 {
    ((u128::from(word) * u128::from(n)) >> 64) as u64
}

/// [`below`] for `n < 2^32`, from 32-bit products (which vector units have; they have no
/// 64 x 64 -> 128 multiplication). With `word = h 2^32 + l`, `word n / 2^64 = (h n + l n / 2^32)
/// / 2^32`, and the fractional part of `l n / 2^32` cannot carry the sum over a multiple of
/// `2^32`, so `((h n + floor(l n / 2^32)) >> 32)` is the same number (which fits: it is
/// below `2^32 n`).
#[inline(always)]
pub(crate) fn below32(word: u64, n: u32) -> u64 {
    let n = u64::from(n);
    ((word >> 32) * n + (((word & 0xffff_ffff) * n) >> 32)) >> 32
}

/// The integer form of a coin `unit(word) < p`: `(word >> 11) < coin_threshold(p)`. The
/// conversion of `word >> 11 < 2^53` is exact and so is its scaling by `2^-53`, so the
/// comparison is `x < p 2^53` between reals, which for an integer `x` is `x < ceil(p 2^53)`
/// (`p 2^53` is exact too, but for `|p|` past about `2^970`, where it is infinite and the
/// answer still right; for `p` not in `[0, 1]` the saturating cast gives 0 or a bound no `x`
/// reaches, and NaN, which no coin is below, gives 0).
pub(crate) fn coin_threshold(p: f64) -> u64 {
    (p * (1u64 << 53) as f64).ceil() as u64
}

/// A uniform number in `[-1, 1)`.
pub fn symmetric(word: u64) -> f64 {
    2.0 * unit(word) - 1.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Words that reach the edges of the maps: zero, all ones, halves and the carries of the
    /// 32-bit split, then hashed ones.
    fn edge_words() -> Vec<u64> {
        let mut w = vec![
            0,
            1,
            u64::MAX,
            u64::MAX - 1,
            1 << 63,
            (1 << 32) - 1,
            1 << 32,
        ];
        w.extend([
            0xffff_ffff_0000_0000,
            0x0000_0000_ffff_ffff,
            0x8000_0000_8000_0000,
        ]);
        w.extend((0..20_000).map(mix64));
        w
    }

    #[test]
    fn below32_is_below_for_every_32_bit_n() {
        let mut ns = vec![0u32, 1, 2, 3, 4, 5, 7, 1000, 65_537, u32::MAX - 1, u32::MAX];
        ns.extend((0..200).map(|i| mix64(1_000 + i) as u32));
        for &n in &ns {
            for &w in &edge_words() {
                assert_eq!(below32(w, n), below(w, u64::from(n)), "word {w:#x}, n {n}");
            }
        }
    }

    #[test]
    fn the_integer_coin_is_the_float_coin() {
        let ps = [
            0.0,
            -0.0,
            1e-300,
            f64::MIN_POSITIVE,
            1e-16,
            0.1,
            0.3,
            0.5,
            0.7,
            0.9,
            1.0 - f64::EPSILON,
            1.0,
            1.5,
            f64::INFINITY,
            -0.5,
            f64::NAN,
        ];
        // Also the words right at each threshold, where a rounding would show.
        for &p in &ps {
            let t = coin_threshold(p);
            let mut words = edge_words();
            for x in [t.wrapping_sub(1), t, t.wrapping_add(1)] {
                if x < 1 << 53 {
                    words.push(x << 11);
                    words.push((x << 11) | 0x7ff);
                }
            }
            for &w in &words {
                assert_eq!((w >> 11) < t, unit(w) < p, "word {w:#x}, p {p}");
            }
        }
    }

    #[test]
    fn a_keyed_word_is_the_streams_word() {
        let h = KeyedHash::new(7, Purpose::Channel, link_stream(3, 9));
        for i in [0, 1, 2, 999, u64::MAX] {
            assert_eq!(keyed_word(h.key(), index_offset(i)), h.at(i));
        }
    }

    #[test]
    fn random_access_equals_sequential() {
        let mut seq = CounterRng::new(42, Purpose::Channel, link_stream(3, 7));
        let drawn: Vec<u64> = (0..100).map(|k| seq.at(k)).collect();
        for k in [0u64, 1, 17, 63, 64, 65, 99] {
            let mut fresh = CounterRng::new(42, Purpose::Channel, link_stream(3, 7));
            assert_eq!(fresh.at(k), drawn[k as usize], "index {k}");
        }
        let mut back = CounterRng::new(42, Purpose::Channel, link_stream(3, 7));
        assert_eq!(back.at(50), drawn[50]);
        assert_eq!(back.at(10), drawn[10]);
        assert_eq!(back.at(11), drawn[11]);
    }

    #[test]
    fn keys_separate_streams() {
        let a = CounterRng::new(1, Purpose::Channel, 5).at(0);
        let b = CounterRng::new(2, Purpose::Channel, 5).at(0);
        let c = CounterRng::new(1, Purpose::Adversary, 5).at(0);
        let d = CounterRng::new(1, Purpose::Channel, 6).at(0);
        assert_ne!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }

    #[test]
    fn known_answer_is_stable() {
        // Pins the stream: a change of generator, key layout or word budget shows up here.
        let w = CounterRng::new(7, Purpose::Channel, link_stream(1, 2)).at(3);
        assert_eq!(w, 0xc0dc8e5bdb2463a5);
    }

    #[test]
    fn keyed_hash_is_pure_keyed_and_pinned() {
        let h = KeyedHash::new(7, Purpose::Channel, link_stream(1, 2));
        assert_eq!(
            h.at(3),
            KeyedHash::new(7, Purpose::Channel, link_stream(1, 2)).at(3)
        );
        assert_ne!(h.at(3), h.at(4));
        assert_ne!(
            h.at(3),
            KeyedHash::new(8, Purpose::Channel, link_stream(1, 2)).at(3)
        );
        assert_ne!(
            h.at(3),
            KeyedHash::new(7, Purpose::Schedule, link_stream(1, 2)).at(3)
        );
        assert_ne!(
            h.at(3),
            KeyedHash::new(7, Purpose::Channel, link_stream(2, 1)).at(3)
        );
        // Pins the generator: a change of mixer or key layout shows up here (and changes
        // every trace digest of a random channel).
        assert_eq!(h.at(3), 0x94a9_0f1c_f6f8_a2cc);
    }

    /// The statistics decisions rest on: the frequency of `unit(w) < p` per link and over
    /// all links within its 99.99 % interval, no correlation between consecutive rounds or
    /// neighbouring links, and `below` uniform (chi-square).
    #[test]
    fn keyed_hash_decisions_have_the_right_statistics() {
        let (links, rounds, p) = (200u64, 5_000u64, 0.3);
        let z = 3.9; // 99.99 % two-sided
        let mut total = 0u64;
        let (mut same_round, mut same_link, mut pairs) = (0u64, 0u64, 0u64);
        for l in 0..links {
            let h = KeyedHash::new(11, Purpose::Channel, link_stream(l as usize, 0));
            let next = KeyedHash::new(11, Purpose::Channel, link_stream(l as usize + 1, 0));
            let mut hits = 0u64;
            let mut prev = false;
            for k in 0..rounds {
                let d = unit(h.at(k)) < p;
                hits += u64::from(d);
                if k > 0 && d && prev {
                    same_round += 1;
                }
                if d && unit(next.at(k)) < p {
                    same_link += 1;
                }
                pairs += 1;
                prev = d;
            }
            let sd = (rounds as f64 * p * (1.0 - p)).sqrt();
            let dev = (hits as f64 - rounds as f64 * p).abs();
            assert!(dev < z * sd, "link {l}: {hits} drops of {rounds} (p = {p})");
            total += hits;
        }
        let n = (links * rounds) as f64;
        assert!((total as f64 - n * p).abs() < z * (n * p * (1.0 - p)).sqrt());
        // Both joint frequencies should be p^2.
        for (what, c) in [
            ("consecutive rounds", same_round),
            ("neighbouring links", same_link),
        ] {
            let want = pairs as f64 * p * p;
            let sd = (pairs as f64 * p * p * (1.0 - p * p)).sqrt();
            assert!(
                (c as f64 - want).abs() < z * sd,
                "{what}: {c} joint drops, want {want:.0}"
            );
        }
        // below(w, 7) is uniform.
        let h = KeyedHash::new(3, Purpose::Adversary, 9);
        let mut bins = [0u64; 7];
        let draws = 70_000u64;
        for i in 0..draws {
            bins[below(h.at(i), 7) as usize] += 1;
        }
        let e = draws as f64 / 7.0;
        let chi2: f64 = bins.iter().map(|&b| (b as f64 - e).powi(2) / e).sum();
        assert!(
            chi2 < 27.9,
            "chi-square {chi2} with 6 degrees of freedom (99.99 %: 27.9)"
        );
    }

    #[test]
    fn helpers_stay_in_range() {
        assert_eq!(unit(0), 0.0);
        assert!(unit(u64::MAX) < 1.0);
        assert_eq!(below(u64::MAX, 5), 4);
        assert_eq!(below(0, 5), 0);
        assert!(symmetric(u64::MAX) < 1.0 && symmetric(0) == -1.0);
    }
}
