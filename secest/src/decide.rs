//! The lossy channels' decisions of one round for many links at once: the first pass of the
//! engine's regular-link loop ([`crate::batch`]), which reads each link's stream key (and the
//! random schedule's key of guaranteed slots) from plain arrays and writes what the round
//! delivers on every link, before the second pass moves the values into the memory.
//!
//! Each decision is the [`words`](crate::channel::words) function `LinkChannel` takes it
//! with, in integer form: the keyed hash is SplitMix64's output function on
//! `key + (index + 1) * golden`, a coin `unit(word) < p` is `(word >> 11) < ceil(p 2^53)`
//! ([`coin_threshold`]), and `below(word, n)` for a small `n` is taken from 32-bit products
//! ([`below32`]). Integer operations give the same bits whatever the width they run at, so
//! the loop is compiled three times, for the machine's baseline (x86-64: SSE2), for AVX2 and
//! for AVX-512 (whose 64-bit multiplication, `vpmullq`, is what the hash needs side by
//! side), and [`Simd::detect`] picks the widest the processor has when a run starts. The
//! tests compare the three with the scalar definition of each decision.

use crate::rng::{below32, coin_threshold, index_offset, keyed_word};

/// How one round decides a regular sender's link.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Coins {
    /// The erasure channel: on time unless the coin of probability `p` falls; writes the
    /// stamp plus one of the delivery (`k + 1`, or 0 for none) and counts the on-time ones.
    Erasure { threshold: u64 },
    /// The random schedule: on time in the block's guaranteed slot, or when the up coin
    /// falls; the same outputs as `Erasure`.
    RandomSchedule {
        threshold: u64,
        /// The round's position in its block, the block's number and length.
        pos: u64,
        index: u64,
        block: u32,
    },
    /// The delay channel: writes the lateness `0..=t` (`lateness` = `t + 1`) and counts the
    /// on-time ones (lateness 0).
    Delay { lateness: u32 },
    /// The erasure-delay channel: on time unless erased, and then a replay of `1..=t`
    /// rounds ago when there is one (`age <= k`); writes the stamp plus one of what it
    /// delivers (0: nothing) and counts the on-time and the late ones.
    ErasureDelay { threshold: u64, t: u32 },
}

impl Coins {
    /// `Erasure` for erasure probability `p`.
    pub(crate) fn erasure(p: f64) -> Self {
        Self::Erasure {
            threshold: coin_threshold(p),
        }
    }

    /// The random schedule of up probability `up` and block length `block`, at round `k`;
    /// `None` for a block of `2^32` rounds or more (whose slot [`below32`] cannot take).
    pub(crate) fn random_schedule(up: f64, block: u64, k: u64) -> Option<Self> {
        let index = k / block;
        Some(Self::RandomSchedule {
            threshold: coin_threshold(up),
            pos: k - index * block,
            index,
            block: u32::try_from(block).ok()?,
        })
    }

    /// The delay channel of lateness `0..=t`; `None` for `t + 1 >= 2^32`.
    pub(crate) fn delay(t: u64) -> Option<Self> {
        Some(Self::Delay {
            lateness: u32::try_from(t.checked_add(1)?).ok()?,
        })
    }

    /// The erasure-delay channel of erasure probability `e` and replays `1..=t` rounds old;
    /// `None` for `t >= 2^32`.
    pub(crate) fn erasure_delay(e: f64, t: u64) -> Option<Self> {
        Some(Self::ErasureDelay {
            threshold: coin_threshold(e),
            t: u32::try_from(t).ok()?,
        })
    }
}

/// The vector instructions the decision loop runs with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(crate) enum Simd {
    /// The target's baseline.
    Baseline,
    /// x86-64 with AVX2.
    Avx2,
    /// x86-64 with AVX-512 F, DQ, VL and BW (and what the compiler takes `avx512f` to imply:
    /// AVX2, FMA, F16C).
    Avx512,
}

impl Simd {
    /// The widest this processor runs.
    pub(crate) fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            // Every feature the AVX-512 version is compiled with, those `avx512f` implies
            // included (a virtual machine may hide some and show others).
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512dq")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("avx512bw")
                && std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
                && std::arch::is_x86_feature_detected!("f16c")
            {
                return Self::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Self::Avx2;
            }
        }
        Self::Baseline
    }

    /// Whether code compiled for AVX-512 (F, DQ, VL, BW) may run at this level: it asks for
    /// AVX-512 and the processor has every feature [`Simd::detect`] checks for it.
    #[inline]
    pub(crate) fn runs_avx512(self) -> bool {
        self == Self::Avx512 && Self::detect() == Self::Avx512
    }

    /// Whether code compiled for AVX2 may run at this level: it asks for AVX2 or more, and
    /// the processor has AVX2 (one cached flag: the sorting networks ask once per block of
    /// trimmed means, where [`Simd::detect`]'s seven flags showed in profiles).
    #[inline]
    pub(crate) fn runs_avx2(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            self != Self::Baseline && std::arch::is_x86_feature_detected!("avx2")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = self;
            false
        }
    }

    /// Every level this processor runs, the baseline first.
    #[cfg(test)]
    pub(crate) fn available() -> Vec<Self> {
        let mut v = vec![Self::Baseline];
        match Self::detect() {
            Self::Baseline => {}
            Self::Avx2 => v.push(Self::Avx2),
            Self::Avx512 => v.extend([Self::Avx2, Self::Avx512]),
        }
        v
    }
}

/// The outputs of one round's decisions, one entry per link: `out` (a stamp plus one, or a
/// lateness: see [`Coins`]) and the on-time and late counters it adds to.
pub(crate) struct Decided<'a> {
    pub out: &'a mut [u32],
    pub on_time: &'a mut [u32],
    pub late: &'a mut [u32],
    /// The random schedule: each link's guaranteed slot in the round's block, kept from
    /// round to round (a pure function of the link and the block: computed again, from
    /// `blocks`, when `refresh` says the block is not the one they hold). Empty for the
    /// other channels.
    pub slots: &'a mut [u32],
    pub refresh: bool,
}

/// Round `k`'s decisions on the links whose stream keys are `keys` (the random schedule:
/// and whose keys of guaranteed slots are `blocks`), at `simd`, or at the widest level below
/// it that [`Simd::detect`] allows (the result is the same bits at every level). Every slice
/// is as long as `keys` (`late` is written for the erasure-delay channel only).
pub(crate) fn decide(simd: Simd, coins: Coins, k: u64, keys: &[u64], blocks: &[u64], d: Decided) {
    // The loops zip the slices: a shorter one would leave outputs unwritten (one check a
    // call, a chunk's round).
    assert!(
        [blocks.len(), d.out.len(), d.on_time.len(), d.late.len()] == [keys.len(); 4],
        "decide: slices of unequal lengths"
    );
    assert!(
        !matches!(coins, Coins::RandomSchedule { .. }) || d.slots.len() == keys.len(),
        "decide: the random schedule without a slot per link"
    );
    #[cfg(target_arch = "x86_64")]
    {
        if simd.runs_avx512() {
            // SAFETY: the processor has every feature the function is compiled for (checked
            // just above; the check reads a cached word).
            return unsafe { decide_avx512(coins, k, keys, blocks, d) };
        }
        if simd.runs_avx2() {
            // SAFETY: the processor has AVX2 (`runs_avx2` checked it).
            return unsafe { decide_avx2(coins, k, keys, blocks, d) };
        }
    }
    let _ = simd;
    decide_in(coins, k, keys, blocks, d);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx512bw")]
fn decide_avx512(coins: Coins, k: u64, keys: &[u64], blocks: &[u64], d: Decided) {
    decide_in(coins, k, keys, blocks, d);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn decide_avx2(coins: Coins, k: u64, keys: &[u64], blocks: &[u64], d: Decided) {
    decide_in(coins, k, keys, blocks, d);
}

/// The loops, inlined into each of [`decide`]'s versions (branch-free bodies over plain
/// arrays, which the compiler vectorises).
#[inline(always)]
fn decide_in(coins: Coins, k: u64, keys: &[u64], blocks: &[u64], d: Decided) {
    let Decided {
        out,
        on_time,
        late,
        slots,
        refresh,
    } = d;
    let k1 = (k as u32).wrapping_add(1);
    let sel = |c: bool, a: u32, b: u32| if c { a } else { b };
    match coins {
        Coins::Erasure { threshold } => {
            let add = index_offset(k);
            for ((o, on), &key) in out.iter_mut().zip(on_time.iter_mut()).zip(keys) {
                let arrives = (keyed_word(key, add) >> 11) >= threshold;
                *on += u32::from(arrives);
                *o = sel(arrives, k1, 0);
            }
        }
        Coins::RandomSchedule {
            threshold,
            pos,
            index,
            block,
        } => {
            let add = index_offset(k);
            if refresh {
                let badd = index_offset(index);
                for (s, &bkey) in slots.iter_mut().zip(blocks) {
                    *s = below32(keyed_word(bkey, badd), block) as u32;
                }
            }
            let links = out
                .iter_mut()
                .zip(on_time.iter_mut())
                .zip(keys.iter().zip(slots.iter()));
            for ((o, on), (&key, &slot)) in links {
                let up = (pos == u64::from(slot)) | ((keyed_word(key, add) >> 11) < threshold);
                *on += u32::from(up);
                *o = sel(up, k1, 0);
            }
        }
        Coins::Delay { lateness } => {
            let add = index_offset(k);
            for ((o, on), &key) in out.iter_mut().zip(on_time.iter_mut()).zip(keys) {
                let d = below32(keyed_word(key, add), lateness) as u32;
                *on += u32::from(d == 0);
                *o = d;
            }
        }
        Coins::ErasureDelay { threshold, t } => {
            let (add0, add1) = (index_offset(2 * k), index_offset(2 * k + 1));
            let links = out.iter_mut().zip(on_time.iter_mut()).zip(late.iter_mut());
            for (((o, on), lt), &key) in links.zip(keys) {
                let erased = (keyed_word(key, add0) >> 11) < threshold;
                let age = 1 + below32(keyed_word(key, add1), t);
                // Erased: the replay of `age` rounds ago, when there is one.
                let replay = erased & (age <= k);
                *on += u32::from(!erased);
                *lt += u32::from(replay);
                let age = sel(replay, age as u32, 0);
                *o = sel(replay | !erased, k1.wrapping_sub(age), 0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::channel::{words, ChannelModel, Decision, Fate, LinkChannel};
    use crate::rng::{link_stream, KeyedHash, Purpose};

    const SEED: u64 = 11;

    /// 203 links (vectors of 8 and 4, and a remainder) between made-up nodes.
    fn links() -> Vec<(usize, usize)> {
        (0..203).map(|i| (i % 17, 100 + i)).collect()
    }

    fn keys(purpose: Purpose) -> Vec<u64> {
        let s = |(from, to): (usize, usize)| link_stream(from, to);
        links()
            .into_iter()
            .map(|l| KeyedHash::new(SEED, purpose, s(l)).key())
            .collect()
    }

    /// Each level's outputs for `model` at rounds `0..rounds`, beside `LinkChannel`'s
    /// decisions of the same links.
    fn check(model: ChannelModel, coins: impl Fn(u64) -> Coins, rounds: u64) {
        let (rk, bk) = (keys(Purpose::Channel), keys(Purpose::Schedule));
        let n = rk.len();
        for simd in Simd::available() {
            let mut chans: Vec<LinkChannel> = links()
                .into_iter()
                .map(|(from, to)| LinkChannel::new(model, SEED, from, to))
                .collect();
            let (mut on, mut late) = (vec![0u32; n], vec![0u32; n]);
            let (mut want_on, mut want_late) = (vec![0u32; n], vec![0u32; n]);
            // The random schedule's slots, kept as the engine keeps them: taken again when
            // the block changes.
            let (mut slots, mut held) = (vec![u32::MAX; n], None);
            for k in 0..rounds {
                let mut out = vec![u32::MAX; n];
                let c = coins(k);
                let block = match c {
                    Coins::RandomSchedule { index, .. } => Some(index),
                    _ => None,
                };
                let d = Decided {
                    out: &mut out,
                    on_time: &mut on,
                    late: &mut late,
                    slots: &mut slots,
                    refresh: block != held,
                };
                held = block;
                decide(simd, c, k, &rk, &bk, d);
                let k1 = k as u32 + 1;
                for (l, chan) in chans.iter_mut().enumerate() {
                    let Decision { current, replay } = chan.decide(k);
                    let want = match (model, current, replay) {
                        (ChannelModel::Delay { .. }, Fate::Arrives(d), _) => d as u32,
                        (_, Fate::Arrives(0), _) => k1,
                        (ChannelModel::ErasureDelay { .. }, Fate::Dropped, Some(a)) if a <= k => {
                            k1 - a as u32
                        }
                        (_, Fate::Dropped, _) => 0,
                        other => panic!("{other:?}"),
                    };
                    want_on[l] += u32::from(current == Fate::Arrives(0));
                    if let (Fate::Dropped, Some(a)) = (current, replay) {
                        want_late[l] += u32::from(a <= k);
                    }
                    assert_eq!(out[l], want, "{simd:?}, {model:?}, link {l}, round {k}");
                }
            }
            assert_eq!(on, want_on, "{simd:?}, {model:?}: on time");
            if matches!(model, ChannelModel::ErasureDelay { .. }) {
                assert_eq!(late, want_late, "{simd:?}, {model:?}: late");
            }
        }
    }

    #[test]
    fn every_level_decides_as_the_link_channel() {
        for p in [0.0, 0.1, 0.5, 0.93, 1.0] {
            check(ChannelModel::Erasure { p }, |_| Coins::erasure(p), 40);
        }
        for (t, up) in [(3, 0.7), (1, 0.0), (6, 0.25), (9, 1.0)] {
            let model = ChannelModel::Schedule(crate::channel::Schedule::Random {
                t,
                up_probability: up,
            });
            let block = words::block(t);
            let coins = |k| Coins::random_schedule(up, block, k).expect("a small block");
            check(model, coins, 40);
        }
        for t in [0, 1, 3, 7] {
            let coins = |_| Coins::delay(t).expect("a small t");
            check(ChannelModel::Delay { t }, coins, 40);
        }
        for (e, t) in [(0.3, 3), (0.0, 2), (1.0, 1), (0.6, 5)] {
            let coins = |_| Coins::erasure_delay(e, t).expect("a small t");
            check(ChannelModel::ErasureDelay { e, t }, coins, 40);
        }
    }

    /// The inverse of SplitMix64's output function (each xor-shift and each multiplication by
    /// an odd constant is a bijection of `u64`).
    fn unmix64(z: u64) -> u64 {
        let unshift = |y: u64, s: u32| (0..64 / s + 1).fold(y, |x, _| y ^ (x >> s));
        let inverse = |c: u64| {
            (0..6).fold(c, |x: u64, _| {
                x.wrapping_mul(2u64.wrapping_sub(c.wrapping_mul(x)))
            })
        };
        let z = unshift(z, 31).wrapping_mul(inverse(0x94d0_49bb_1331_11eb));
        let z = unshift(z, 27).wrapping_mul(inverse(0xbf58_476d_1ce4_e5b9));
        unshift(z, 30)
    }

    /// The key whose word at index `i` is `word`.
    fn key_for(word: u64, i: u64) -> u64 {
        unmix64(word).wrapping_sub(index_offset(i))
    }

    /// Words right at the edges of a coin of threshold `t` (the top 53 bits `t - 1`, `t`, and
    /// either extreme of the low bits), and of `below(., n)`'s steps (`ceil(j 2^64 / n)` and
    /// the word before it).
    fn edges(t: u64, n: u32) -> Vec<u64> {
        let mut w = vec![0, u64::MAX];
        for x in [t.wrapping_sub(1), t, t + 1]
            .into_iter()
            .filter(|&x| x < 1 << 53)
        {
            w.extend([x << 11, (x << 11) | 0x7ff]);
        }
        for j in 1..u64::from(n).min(5) {
            let step = ((u128::from(j) << 64).div_ceil(u128::from(n))) as u64;
            w.extend([step, step - 1]);
        }
        w
    }

    #[test]
    fn keys_with_words_at_the_edges_decide_as_the_words_say() {
        assert_eq!(unmix64(crate::rng::keyed_word(0, 12_345)), 12_345);
        let k = 9;
        let k1 = k as u32 + 1;
        for simd in Simd::available() {
            let run = |coins: Coins, keys: &[u64], blocks: &[u64]| {
                let n = keys.len();
                let (mut out, mut on, mut late) = (vec![0; n], vec![0; n], vec![0; n]);
                let mut slots = vec![0; n];
                let d = Decided {
                    out: &mut out,
                    on_time: &mut on,
                    late: &mut late,
                    slots: &mut slots,
                    refresh: true,
                };
                decide(simd, coins, k, keys, blocks, d);
                (out, on, late)
            };
            for p in [0.1, 0.5, 0.7] {
                let words = edges(coin_threshold(p), 2);
                let keys: Vec<u64> = words.iter().map(|&w| key_for(w, k)).collect();
                let (out, on, _) = run(Coins::erasure(p), &keys, &keys);
                for (l, &w) in words.iter().enumerate() {
                    let arrives = !words::erased(w, p);
                    assert_eq!(
                        (out[l], on[l]),
                        if arrives { (k1, 1) } else { (0, 0) },
                        "{simd:?} {p} {w:#x}"
                    );
                }
                // The random schedule: the up coin on the words, the slot on the same
                // words (as the keys of guaranteed slots, at the block's index).
                for t in [1, 3, 6] {
                    let block = words::block(t);
                    let coins = Coins::random_schedule(p, block, k).expect("a small block");
                    let index = k / block;
                    let bwords = edges(0, block as u32);
                    for &bw in &bwords {
                        let blocks = vec![key_for(bw, index); words.len()];
                        let (out, on, _) = run(coins, &keys, &blocks);
                        let slot = crate::rng::below(bw, block);
                        for (l, &w) in words.iter().enumerate() {
                            let up = (k % block == slot) | words::erased(w, p);
                            assert_eq!(
                                (out[l], on[l]),
                                if up { (k1, 1) } else { (0, 0) },
                                "{simd:?} {p} {w:#x} {bw:#x}"
                            );
                        }
                    }
                }
                // The erasure-delay channel: the coin at index 2k, the age at 2k + 1 (one
                // key cannot set both words: the coin's edges first, then the age's).
                for t in [1, 3, 5] {
                    let coins = Coins::erasure_delay(p, t).expect("a small t");
                    let keys: Vec<u64> = words.iter().map(|&w| key_for(w, 2 * k)).collect();
                    let (out, on, late) = run(coins, &keys, &keys);
                    for (l, &w) in words.iter().enumerate() {
                        let erased = words::erased(w, p);
                        assert_eq!(on[l], u32::from(!erased), "{simd:?} {p} {w:#x}");
                        assert_eq!(out[l] == 0, erased && late[l] == 0, "{simd:?} {p} {w:#x}");
                    }
                    let ages = edges(0, t as u32);
                    let keys: Vec<u64> = ages.iter().map(|&w| key_for(w, 2 * k + 1)).collect();
                    let (out, on, late) = run(coins, &keys, &keys);
                    for (l, &aw) in ages.iter().enumerate() {
                        let coin = crate::rng::keyed_word(keys[l], index_offset(2 * k));
                        let age = words::replay_age(aw, t) as u32;
                        let want = if words::erased(coin, p) {
                            (k1 - age, 0, 1)
                        } else {
                            (k1, 1, 0)
                        };
                        assert_eq!((out[l], on[l], late[l]), want, "{simd:?} {p} {t} {aw:#x}");
                    }
                }
            }
            // The delay channel's lateness on the steps of `below`.
            for t in [1u64, 3, 7] {
                let words = edges(0, t as u32 + 1);
                let keys: Vec<u64> = words.iter().map(|&w| key_for(w, k)).collect();
                let (out, on, _) = run(Coins::delay(t).expect("a small t"), &keys, &keys);
                for (l, &w) in words.iter().enumerate() {
                    let d = words::delay(w, t) as u32;
                    assert_eq!(
                        (out[l], on[l]),
                        (d, u32::from(d == 0)),
                        "{simd:?} {t} {w:#x}"
                    );
                }
            }
        }
    }

    #[test]
    fn numbers_past_32_bits_are_refused() {
        assert_eq!(Coins::delay(u64::from(u32::MAX)), None);
        assert!(Coins::delay(u64::from(u32::MAX) - 1).is_some());
        assert_eq!(Coins::erasure_delay(0.5, 1 << 32), None);
        assert_eq!(Coins::random_schedule(0.5, 1 << 32, 0), None);
    }

    #[test]
    fn the_processor_check_is_consistent() {
        let all = Simd::available();
        assert_eq!(all.first(), Some(&Simd::Baseline));
        assert_eq!(all.last(), Some(&Simd::detect()));
    }
}
