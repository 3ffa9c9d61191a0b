//! The lossy channels' memory pass of one round, over every memory slot of a part of the
//! network at once (the second pass of the engine's regular links, after [`crate::decide`]):
//! each slot of a regular sender's link takes what its link delivers this round (the
//! memory's "later stamp wins", [`update`]), and every slot's value as the node's rule sees
//! it ([`Seen`]: for SW-LFSE `lambda^(k + 1 - stamp) v`, [`crate::node::slot_rescaled`]) is
//! written beside it for the nodes' rules to read.
//!
//! The loop runs over the slots in their order, with plain arrays per slot (its link, where
//! the window of estimates holds its value, its mode's table of powers) and no branch: what
//! a slot reads (its link's decision, the estimate, the power) is looked up, which the
//! compiler turns into gathers under AVX-512 (the only level with gathers it deems cheap).
//! Loads, compares, selects and one IEEE multiplication per slot give the same bits at any
//! width, so the loop is compiled for the baseline and for AVX-512 and the widest the
//! processor runs is picked ([`Simd`], as [`crate::decide`] does). A slot older than the
//! table of powers (`POW_TABLE` rounds, rare) is fixed up after the loop with
//! `slot_rescaled` itself.
//!
//! Before it, on the delay channel, [`delay_arrivals`] turns the links' latenesses into what
//! arrives (compiled the same two ways, and written out for AVX2).

use crate::decide::Simd;
use crate::node::{slot_rescaled, POW_TABLE};
use std::hint::select_unpredictable;

/// A memory slot takes `(s1, v)` when `s1` is a later stamp: the latest stamp wins; of equal
/// stamps, the first one. A mask rather than a branch (under a random channel the outcome is
/// a coin toss): a plain comparison would be compiled as a select that the code generator
/// may turn back into a branch, mispredicted half the time on a delaying channel.
#[inline(always)]
pub(crate) fn update(stamp1: &mut u32, value: &mut f64, s1: u32, v: f64) {
    let take = s1 > *stamp1;
    *stamp1 = select_unpredictable(take, s1, *stamp1);
    *value = f64::from_bits(select_unpredictable(take, v.to_bits(), value.to_bits()));
}

/// What the pass writes beside each slot: the slot's value as the rule sees it this round.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Seen {
    /// SW-LFSE, the median and the mean: `lambda^tau v` (`slot_rescaled`).
    Rescaled,
    /// LFSE: the value of a slot filled this round, 0 for any other.
    Fresh,
    /// The memoryless erasure rule: the value of a slot filled this round, and `+inf`, which
    /// stands for no value, for any other (a trimmed mean of the finite values drops it:
    /// it sorts last).
    FreshOrNone,
}

/// A part's slots, in order: per slot its link, its estimate, its powers, and its memory.
pub(crate) struct Slots<'a> {
    /// Its regular link's decision, `decided[link - first]` (a slot without one: any number
    /// past the decisions, which reads as 0, nothing, which no slot takes).
    pub link: &'a [u32],
    /// Where a row of the window of estimates holds its value (`from * n + mode`; anything
    /// for a slot without a link).
    pub row: &'a [u32],
    /// Where its mode's powers start in [`Round::powers`] (`mode * POW_TABLE`).
    pub pow: &'a [u32],
    /// Its memory: the latest stamp plus one (0: nothing yet) and value.
    pub stamp1: &'a mut [u32],
    pub value: &'a mut [f64],
    /// Written: the value as the rule sees it in this round ([`Round::seen`]).
    pub seen: &'a mut [f64],
}

/// What the pass reads of the round.
pub(crate) struct Round<'a> {
    /// The part's decisions: the stamp plus one of what each link delivers (0: nothing).
    pub decided: &'a [u32],
    /// The index of the part's first link (a slot's `link` counts from the network's
    /// first).
    pub first: u32,
    /// `k + 1` (the round's stamp plus one).
    pub k1: u32,
    /// Where the window holds the estimates of `age` rounds ago, for a delivery `age =
    /// k + 1 - s1` rounds old; a larger age (a non-delivery) reads row 0, which no slot
    /// takes. One entry: every delivery is of this round.
    pub ages: &'a [usize],
    /// When `ages` is a ring of rows, `(j, stride)` with `ages[a] = ((j + w - a) % w)
    /// stride` for its `w` entries: the AVX2 pass then computes a row rather than look it up
    /// (it checks the claim first; a wrong one only costs the look-ups).
    pub ring: Option<(usize, usize)>,
    /// The window of estimates.
    pub hist: &'a [f64],
    /// Every mode's `lambda^tau`, `tau < POW_TABLE`, one table after the other.
    pub powers: &'a [f64],
    /// Every mode's `lambda` (the fix-up of slots older than the tables).
    pub lambdas: &'a [f64],
    /// What is written beside each slot.
    pub seen: Seen,
}

/// The pass over `slots` at `simd` (or the widest level below it the processor has; the
/// same bits at every level).
pub(crate) fn pass(simd: Simd, round: &Round<'_>, slots: Slots<'_>) {
    let len = slots.link.len();
    assert!(
        [
            slots.row.len(),
            slots.pow.len(),
            slots.stamp1.len(),
            slots.value.len(),
            slots.seen.len()
        ] == [len; 5],
        "intake: slices of unequal lengths"
    );
    assert!(
        !round.ages.is_empty() && !round.hist.is_empty() && round.powers.len() >= POW_TABLE,
        "intake: a round without its ages, estimates or powers"
    );
    let mut slots = slots;
    if dispatch(simd, round, &mut slots) {
        fix_up(round, slots);
    }
}

/// The loop at the widest level allowed; whether some slot is older than its table of
/// powers.
fn dispatch(simd: Simd, round: &Round<'_>, slots: &mut Slots<'_>) -> bool {
    let Slots {
        link,
        row,
        pow,
        stamp1,
        value,
        seen,
    } = slots;
    #[cfg(target_arch = "x86_64")]
    {
        if simd.runs_avx512() {
            // SAFETY: the processor has every feature the function is compiled for (checked
            // just above; the check reads a cached word).
            return unsafe { pass_avx512(round, link, row, pow, stamp1, value, seen) };
        }
        if simd.runs_avx2() {
            // SAFETY: the processor has AVX2 (`runs_avx2` checked it).
            return unsafe { avx2::pass(round, link, row, pow, stamp1, value, seen) };
        }
    }
    let _ = simd;
    pass_in(round, link, row, pow, stamp1, value, seen)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx512bw")]
fn pass_avx512(
    round: &Round<'_>,
    link: &[u32],
    row: &[u32],
    pow: &[u32],
    stamp1: &mut [u32],
    value: &mut [f64],
    seen: &mut [f64],
) -> bool {
    pass_in(round, link, row, pow, stamp1, value, seen)
}

/// The pass with AVX2's gathers, written out: the compiler does not emit gathers for AVX2
/// (it deems them slow without the `fast-gather` tuning, which `#[target_feature]` cannot
/// set), and the scalar loop is bound by its chains of dependent loads (a slot's link, its
/// decision, the window's row, the estimate, the power). Eight slots at a time (the 32-bit
/// stamps, links and indices in one register, the values in two: on this kind of processor
/// the loop is bound by its instruction count, and four slots at a time took a quarter more
/// of them per slot), each look-up a masked gather that reads only the lanes whose index is
/// inside its table (the others read as 0, as [`pass_at`]'s `get(..).unwrap_or(0)` does),
/// then the same compares, selects and one IEEE multiplication per slot as [`pass_at`]: the
/// same bits. The last `len % 8` slots, and tables too long for 32-bit indices, go through
/// [`pass_at`].
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{pass_at, Round, Seen, POW_TABLE};
    use std::arch::x86_64::*;
    use std::hint::select_unpredictable;

    #[target_feature(enable = "avx2")]
    pub(super) fn pass(
        round: &Round<'_>,
        link: &[u32],
        row: &[u32],
        pow: &[u32],
        stamp1: &mut [u32],
        value: &mut [f64],
        seen: &mut [f64],
    ) -> bool {
        const NONE: f64 = f64::INFINITY;
        let narrow = |n: usize| i32::try_from(n).is_ok();
        // (The window's indices too: its length and every entry of `ages`, so that a row
        // plus an index is a 32-bit sum.)
        if !(narrow(round.decided.len())
            && narrow(round.ages.len())
            && narrow(round.powers.len())
            && narrow(round.hist.len())
            && round.ages.iter().all(|&a| narrow(a)))
        {
            return super::pass_in(round, link, row, pow, stamp1, value, seen);
        }
        let a = (link, row, pow, stamp1, value, seen);
        let ring = ring(round);
        let r = ring.unwrap_or((0, 0));
        match (round.ages.len() == 1, ring.is_some(), round.seen) {
            (true, _, Seen::Rescaled) => octs::<false, false, false>(round, 0.0, r, a),
            (false, false, Seen::Rescaled) => octs::<true, false, false>(round, 0.0, r, a),
            (false, true, Seen::Rescaled) => octs::<true, false, true>(round, 0.0, r, a),
            (true, _, Seen::Fresh) => octs::<false, true, false>(round, 0.0, r, a),
            (false, false, Seen::Fresh) => octs::<true, true, false>(round, 0.0, r, a),
            (false, true, Seen::Fresh) => octs::<true, true, true>(round, 0.0, r, a),
            (true, _, Seen::FreshOrNone) => octs::<false, true, false>(round, NONE, r, a),
            (false, false, Seen::FreshOrNone) => octs::<true, true, false>(round, NONE, r, a),
            (false, true, Seen::FreshOrNone) => octs::<true, true, true>(round, NONE, r, a),
        }
    }

    /// [`super::arrivals_in`] for a window of at most `ROWS` entries, eight links at a time
    /// with plain stores (the compiler's AVX2 form of that loop stores through masks, which
    /// is slower on AMD's processors than the baseline's four at a time).
    #[target_feature(enable = "avx2")]
    pub(super) fn arrivals(round: super::Arrivals, decided: &mut [u32], due: &mut [u32]) {
        let super::Arrivals { here, k1, window } = round;
        let links = decided.len();
        if links == 0 {
            return;
        }
        let whole = links - links % 8;
        let k1_v = _mm256_set1_epi32(k1 as i32);
        for (e, row) in due.chunks_exact_mut(links).enumerate() {
            let late = ((e + window - here) % window) as u32;
            if late == 0 {
                continue;
            }
            let late_v = _mm256_set1_epi32(late as i32);
            let mut i = 0;
            while i < whole {
                // SAFETY: `i + 8 <= whole <= links`, the length of `row` and `decided`.
                unsafe {
                    let d = _mm256_loadu_si256(decided.as_ptr().add(i).cast());
                    let at = row.as_mut_ptr().add(i);
                    let x = _mm256_loadu_si256(at.cast());
                    let y = _mm256_blendv_epi8(x, k1_v, _mm256_cmpeq_epi32(d, late_v));
                    _mm256_storeu_si256(at.cast(), y);
                }
                i += 8;
            }
            for (x, &d) in row[whole..].iter_mut().zip(&decided[whole..]) {
                *x = select_unpredictable(d == late, k1, *x);
            }
        }
        if let Some(now) = due.get_mut(here * links..(here + 1) * links) {
            let zero = _mm256_setzero_si256();
            let mut i = 0;
            while i < whole {
                // SAFETY: `i + 8 <= whole <= links`, the length of `now` and `decided`.
                unsafe {
                    let at = decided.as_mut_ptr().add(i);
                    let d = _mm256_loadu_si256(at.cast());
                    let x = now.as_mut_ptr().add(i);
                    let latest = _mm256_loadu_si256(x.cast());
                    _mm256_storeu_si256(x.cast(), zero);
                    let y = _mm256_blendv_epi8(latest, k1_v, _mm256_cmpeq_epi32(d, zero));
                    _mm256_storeu_si256(at.cast(), y);
                }
                i += 8;
            }
            for (d, x) in decided[whole..].iter_mut().zip(&mut now[whole..]) {
                let latest = std::mem::take(x);
                *d = select_unpredictable(*d == 0, k1, latest);
            }
        }
    }

    /// `Round::ring` when it holds for every entry of `ages` and its rows are 31-bit
    /// numbers (`j < w`, `(w - 1) stride < 2^31`), as `u32`s.
    fn ring(round: &Round<'_>) -> Option<(u32, u32)> {
        let (j, stride) = round.ring?;
        let w = round.ages.len();
        let holds = j < w
            && round
                .ages
                .iter()
                .enumerate()
                .all(|(a, &x)| ((j + w - a) % w).checked_mul(stride) == Some(x));
        let rows = (w - 1)
            .checked_mul(stride)
            .is_some_and(|r| i32::try_from(r).is_ok());
        (holds && rows && i32::try_from(w).is_ok())
            .then(|| Some((j as u32, u32::try_from(stride).ok()?)))
            .flatten()
    }

    type Args<'s> = (
        &'s [u32],
        &'s [u32],
        &'s [u32],
        &'s mut [u32],
        &'s mut [f64],
        &'s mut [f64],
    );

    /// A 32-bit lane mask widened to the 64-bit lanes of four `f64`s.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn wide(m: __m128i) -> __m256i {
        _mm256_cvtepi32_epi64(m)
    }

    /// `x < n` for unsigned 32-bit lanes, eight at a time.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn below32x8(x: __m256i, n: __m256i) -> __m256i {
        let sign = _mm256_set1_epi32(i32::MIN);
        _mm256_cmpgt_epi32(_mm256_xor_si256(n, sign), _mm256_xor_si256(x, sign))
    }

    /// Lanes `4h..4h + 4` of eight 32-bit lanes.
    #[target_feature(enable = "avx2")]
    #[inline]
    fn half<const H: i32>(x: __m256i) -> __m128i {
        if H == 0 {
            _mm256_castsi256_si128(x)
        } else {
            _mm256_extracti128_si256::<1>(x)
        }
    }

    /// [`pass_at`] eight slots at a time (the 32-bit work on eight lanes, the `f64`s as two
    /// halves of four); the tables' lengths fit in an `i32` ([`pass`]).
    #[target_feature(enable = "avx2")]
    #[inline]
    fn octs<const AGED: bool, const FRESH: bool, const RING: bool>(
        round: &Round<'_>,
        stale: f64,
        (j, stride): (u32, u32),
        (link, row, pow, stamp1, value, seen): Args<'_>,
    ) -> bool {
        let Round {
            decided,
            first,
            k1,
            ages,
            hist,
            powers,
            ..
        } = *round;
        let len = link
            .len()
            .min(row.len())
            .min(pow.len())
            .min(stamp1.len())
            .min(value.len())
            .min(seen.len());
        let whole = len - len % 8;
        let as_u32 = |n: usize| n as u32 as i32;
        let first_v = _mm256_set1_epi32(first as i32);
        let k1_v = _mm256_set1_epi32(k1 as i32);
        let n_decided = _mm256_set1_epi32(as_u32(decided.len()));
        let n_ages = _mm256_set1_epi32(as_u32(ages.len()));
        let n_powers = _mm256_set1_epi32(as_u32(powers.len()));
        let n_hist = _mm256_set1_epi32(as_u32(hist.len()));
        let here = _mm256_set1_epi32(as_u32(ages[0]));
        let (j_v, w_v) = (
            _mm256_set1_epi32(j as i32),
            _mm256_set1_epi32(as_u32(ages.len())),
        );
        let stride_v = _mm256_set1_epi32(stride as i32);
        let stale_v = _mm256_set1_pd(stale);
        let zero = _mm256_setzero_si256();
        // `tau % POW_TABLE` is `tau & (POW_TABLE - 1)` (a power of two).
        const { assert!(POW_TABLE.is_power_of_two()) };
        let in_table = _mm256_set1_epi32(POW_TABLE as i32 - 1);
        let abs = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
        let inf = _mm256_set1_pd(f64::INFINITY);
        // The largest `tau` of a slot with a value: one of `POW_TABLE` or more is older than
        // its table.
        let mut oldest = zero;
        let mut i = 0;
        while i < whole {
            // SAFETY: `i + 8 <= len`, every slice's length at least `len`, so the loads and
            // stores of eight lanes at `i` (and of four at `i + 4`) are inside their slices;
            // every gather reads only the lanes its mask keeps, whose indices are below their
            // table's length (`below32x8`; for the window of estimates, of a sum that did not
            // wrap) and so below 2^31 (the tables' lengths fit in an `i32`, `pass`).
            unsafe {
                let at = |s: &[u32]| _mm256_loadu_si256(s.as_ptr().add(i).cast());
                let l = _mm256_sub_epi32(at(link), first_v);
                let s1 = _mm256_mask_i32gather_epi32::<4>(
                    zero,
                    decided.as_ptr().cast(),
                    l,
                    below32x8(l, n_decided),
                );
                // Where the window holds the delivery's row (below 2^31: `pass`, `ring`).
                let base = if AGED && RING {
                    // `((j + w - age) % w) stride` for `age < w`, else 0.
                    let age = _mm256_sub_epi32(k1_v, s1);
                    let back = _mm256_sub_epi32(j_v, age);
                    let wrapped = _mm256_add_epi32(
                        back,
                        _mm256_and_si256(_mm256_srai_epi32::<31>(back), w_v),
                    );
                    let rows = _mm256_mullo_epi32(wrapped, stride_v);
                    _mm256_and_si256(rows, below32x8(age, n_ages))
                } else if AGED {
                    // (An entry's low 32 bits: every entry is below 2^31, `pass`.)
                    let age = _mm256_sub_epi32(k1_v, s1);
                    _mm256_mask_i32gather_epi32::<8>(
                        zero,
                        ages.as_ptr().cast(),
                        age,
                        below32x8(age, n_ages),
                    )
                } else {
                    here
                };
                // The estimate's index, a 32-bit sum: inside the window, and it did not wrap
                // (the sum is at least the row's index).
                let r = at(row);
                let idx = _mm256_add_epi32(base, r);
                let st0 = at(stamp1);
                let take = below32x8(st0, s1);
                let in_hist = _mm256_andnot_si256(below32x8(idx, r), below32x8(idx, n_hist));
                // Over several rows of the window (the delaying channels), the estimates
                // miss the cache: only a slot that takes its delivery reads its estimate
                // (2-3 % on those channels; on one row the gather's wait for `take` costs
                // more than it saves).
                let in_hist = if AGED {
                    _mm256_and_si256(in_hist, take)
                } else {
                    in_hist
                };
                let estimate = |idx: __m128i, m: __m128i| {
                    _mm256_mask_i32gather_pd::<8>(
                        _mm256_setzero_pd(),
                        hist.as_ptr(),
                        idx,
                        _mm256_castsi256_pd(wide(m)),
                    )
                };
                let v0 = estimate(half::<0>(idx), half::<0>(in_hist));
                let v1 = estimate(half::<1>(idx), half::<1>(in_hist));
                // `update`: the later stamp wins.
                let st = _mm256_blendv_epi8(st0, s1, take);
                _mm256_storeu_si256(stamp1.as_mut_ptr().add(i).cast(), st);
                let mut keep = |v: __m256d, h: usize, take: __m128i| {
                    let to = value.as_mut_ptr().add(i + 4 * h);
                    let x =
                        _mm256_blendv_pd(_mm256_loadu_pd(to), v, _mm256_castsi256_pd(wide(take)));
                    // A plain store (as `_mm256_storeu_pd`, the compiler would turn the load,
                    // blend and store into a masked store, which is slow on AMD's processors).
                    std::arch::asm!(
                        "vmovupd [{at}], {x}",
                        at = in(reg) to,
                        x = in(ymm_reg) x,
                        options(nostack, preserves_flags)
                    );
                    x
                };
                let x0 = keep(v0, 0, half::<0>(take));
                let x1 = keep(v1, 1, half::<1>(take));
                let (out0, out1) = if FRESH {
                    let fresh = _mm256_cmpeq_epi32(st, k1_v);
                    let pick = |x: __m256d, m: __m128i| {
                        _mm256_blendv_pd(stale_v, x, _mm256_castsi256_pd(wide(m)))
                    };
                    (pick(x0, half::<0>(fresh)), pick(x1, half::<1>(fresh)))
                } else {
                    let tau = _mm256_sub_epi32(k1_v, st);
                    let pw = at(pow);
                    let p_at = _mm256_add_epi32(pw, _mm256_and_si256(tau, in_table));
                    // Inside the table, and `pw + tau % POW_TABLE` did not wrap.
                    let in_pow =
                        _mm256_andnot_si256(below32x8(p_at, pw), below32x8(p_at, n_powers));
                    let empty = _mm256_cmpeq_epi32(st, zero);
                    oldest = _mm256_max_epu32(oldest, _mm256_andnot_si256(empty, tau));
                    let rescale = |x: __m256d, p_at: __m128i, in_pow: __m128i, empty: __m128i| {
                        let p = _mm256_mask_i32gather_pd::<8>(
                            _mm256_setzero_pd(),
                            powers.as_ptr(),
                            p_at,
                            _mm256_castsi256_pd(wide(in_pow)),
                        );
                        let r = _mm256_mul_pd(p, x);
                        let finite = _mm256_cmp_pd::<_CMP_LT_OQ>(_mm256_and_pd(r, abs), inf);
                        let kept = _mm256_andnot_pd(_mm256_castsi256_pd(wide(empty)), finite);
                        _mm256_and_pd(r, kept)
                    };
                    (
                        rescale(x0, half::<0>(p_at), half::<0>(in_pow), half::<0>(empty)),
                        rescale(x1, half::<1>(p_at), half::<1>(in_pow), half::<1>(empty)),
                    )
                };
                _mm256_storeu_pd(seen.as_mut_ptr().add(i), out0);
                _mm256_storeu_pd(seen.as_mut_ptr().add(i + 4), out1);
            }
            i += 8;
        }
        let tail = pass_at::<AGED, FRESH>(
            round,
            stale,
            &link[whole..],
            &row[whole..],
            &pow[whole..],
            &mut stamp1[whole..],
            &mut value[whole..],
            &mut seen[whole..],
        );
        // (`POW_TABLE - 1 < oldest`.)
        tail || _mm256_movemask_epi8(below32x8(in_table, oldest)) != 0
    }
}

/// The loop, inlined into each of [`dispatch`]'s versions: a branch-free body over plain
/// arrays, every look-up a `get` (out of its table: 0, which no slot takes), so
/// that no index is checked per slot. The slices are arguments of the versions (not fields
/// of a struct): the compiler then knows the memory it writes is no table it reads, and
/// vectorises the loop.
#[inline(always)]
fn pass_in(
    round: &Round<'_>,
    link: &[u32],
    row: &[u32],
    pow: &[u32],
    stamp1: &mut [u32],
    value: &mut [f64],
    seen: &mut [f64],
) -> bool {
    const NONE: f64 = f64::INFINITY;
    match (round.ages.len() == 1, round.seen) {
        (true, Seen::Rescaled) => {
            pass_at::<false, false>(round, 0.0, link, row, pow, stamp1, value, seen)
        }
        (false, Seen::Rescaled) => {
            pass_at::<true, false>(round, 0.0, link, row, pow, stamp1, value, seen)
        }
        (true, Seen::Fresh) => {
            pass_at::<false, true>(round, 0.0, link, row, pow, stamp1, value, seen)
        }
        (false, Seen::Fresh) => {
            pass_at::<true, true>(round, 0.0, link, row, pow, stamp1, value, seen)
        }
        (true, Seen::FreshOrNone) => {
            pass_at::<false, true>(round, NONE, link, row, pow, stamp1, value, seen)
        }
        (false, Seen::FreshOrNone) => {
            pass_at::<true, true>(round, NONE, link, row, pow, stamp1, value, seen)
        }
    }
}

/// [`pass_in`] for deliveries of this round only (`AGED = false`: one row of the window) or
/// of any age, rescaled or (`FRESH`) only this round's values, with `stale` for the others.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn pass_at<const AGED: bool, const FRESH: bool>(
    round: &Round<'_>,
    stale: f64,
    link: &[u32],
    row: &[u32],
    pow: &[u32],
    stamp1: &mut [u32],
    value: &mut [f64],
    seen: &mut [f64],
) -> bool {
    let Round {
        decided,
        first,
        k1,
        ages,
        hist,
        powers,
        ..
    } = *round;
    let here = ages[0];
    let mut old = false;
    let memory = stamp1.iter_mut().zip(value.iter_mut()).zip(seen.iter_mut());
    let per_slot = link.iter().zip(row.iter()).zip(pow.iter());
    for (((st1, val), out), ((&l, &r), &pw)) in memory.zip(per_slot) {
        let s1 = decided
            .get(l.wrapping_sub(first) as usize)
            .copied()
            .unwrap_or(0);
        let base = if AGED {
            ages.get(k1.wrapping_sub(s1) as usize).copied().unwrap_or(0)
        } else {
            here
        };
        let v = hist
            .get(base.wrapping_add(r as usize))
            .copied()
            .unwrap_or(0.0);
        update(st1, val, s1, v);
        let (st, x) = (*st1, *val);
        if FRESH {
            *out = select_unpredictable(st == k1, x, stale);
            continue;
        }
        // `slot_rescaled` for `tau < POW_TABLE`: nothing yet is 0, a product that is not
        // finite is 0 (an older slot is fixed up after the loop).
        let tau = k1.wrapping_sub(st);
        let p = powers
            .get(pw as usize + (tau as usize % POW_TABLE))
            .copied()
            .unwrap_or(0.0);
        let r = p * x;
        let keep = (st != 0) & r.is_finite();
        *out = select_unpredictable(keep, r, 0.0);
        old |= (st != 0) & (tau as usize >= POW_TABLE);
    }
    old
}

/// The round of the delay channel's [`delay_arrivals`]: this round's entry of the rows of
/// messages due (`k % window`), `k + 1` and the window (`T + 1`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Arrivals {
    pub here: usize,
    pub k1: u32,
    pub window: usize,
}

/// The window up to which [`delay_arrivals`] updates the rows one by one.
const ROWS: usize = 16;

/// The delay channel: each link's lateness `decided[l]` (the round's decision) into what
/// arrives, the stamp plus one of the latest message due now (0: none), through the links'
/// rows of messages due, `due`: `window` rows, one per entry, of an entry per link (row `r %
/// window` holds, per link, the stamp plus one of the latest message due at round `r`).
/// Entries side by side rather than a ring per link: for a window of at most 16 entries,
/// each row is a branch-free loop over the links, which the compiler vectorises (compiled
/// for the baseline and AVX-512, as [`pass`], and written out for AVX2), where a ring per
/// link would take a scattered store per link; a longer window stores each link's message
/// into its row, one link at a time.
pub(crate) fn delay_arrivals(simd: Simd, round: Arrivals, decided: &mut [u32], due: &mut [u32]) {
    // A row for every entry (a shorter `due` would leave latenesses read as stamps).
    assert!(
        due.len() == decided.len() * round.window && round.here < round.window,
        "the delay channel's rows of messages due"
    );
    #[cfg(target_arch = "x86_64")]
    {
        if simd.runs_avx512() {
            // SAFETY: as in `dispatch`.
            return unsafe { arrivals_avx512(round, decided, due) };
        }
        if simd.runs_avx2() && round.window <= ROWS {
            // SAFETY: as in `dispatch`.
            return unsafe { avx2::arrivals(round, decided, due) };
        }
    }
    let _ = simd;
    arrivals_in(round, decided, due);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx512bw")]
fn arrivals_avx512(round: Arrivals, decided: &mut [u32], due: &mut [u32]) {
    arrivals_in(round, decided, due);
}

#[inline(always)]
fn arrivals_in(round: Arrivals, decided: &mut [u32], due: &mut [u32]) {
    let Arrivals { here, k1, window } = round;
    let links = decided.len();
    if links == 0 {
        return;
    }
    if window <= ROWS {
        // A message `late` rounds late is due at `k + late`, whose entry is not this
        // round's (on time: this round's, which stays empty).
        for (e, row) in due.chunks_exact_mut(links).enumerate() {
            let late = ((e + window - here) % window) as u32;
            if late == 0 {
                continue;
            }
            for (x, &d) in row.iter_mut().zip(&*decided) {
                *x = select_unpredictable(d == late, k1, *x);
            }
        }
    } else {
        for (l, &d) in decided.iter().enumerate() {
            if d != 0 {
                let e = (here + d as usize) % window;
                if let Some(x) = due.get_mut(e * links + l) {
                    *x = k1;
                }
            }
        }
    }
    if let Some(now) = due.get_mut(here * links..(here + 1) * links) {
        for (d, x) in decided.iter_mut().zip(now) {
            let latest = std::mem::take(x);
            *d = select_unpredictable(*d == 0, k1, latest);
        }
    }
}

/// The slots older than their table of powers: `slot_rescaled` itself.
#[cold]
fn fix_up(round: &Round<'_>, slots: Slots<'_>) {
    let now = u64::from(round.k1);
    let rows = slots.stamp1.iter().zip(slots.value.iter());
    for ((&st, &x), (out, &pow)) in rows.zip(slots.seen.iter_mut().zip(slots.pow)) {
        if st == 0 || (round.k1.wrapping_sub(st) as usize) < POW_TABLE {
            continue;
        }
        let mode = pow as usize / POW_TABLE;
        let (Some(table), Some(&lambda)) = (
            round.powers.get(pow as usize..pow as usize + POW_TABLE),
            round.lambdas.get(mode),
        ) else {
            continue;
        };
        let Ok(table) = <&[f64; POW_TABLE]>::try_from(table) else {
            continue;
        };
        *out = slot_rescaled(table, lambda, u64::from(st), x, now);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{KeyedHash, Purpose};

    /// The pass's definition, slot by slot: "the later stamp wins", then the rule's view
    /// (`slot_rescaled`, or this round's value and 0 or `+inf`).
    fn reference(
        round: &Round<'_>,
        link: &[u32],
        row: &[u32],
        pow: &[u32],
        memory: &mut [(u32, f64)],
    ) -> Vec<f64> {
        let now = u64::from(round.k1);
        let mut seen = Vec::new();
        for (i, m) in memory.iter_mut().enumerate() {
            let l = link[i].wrapping_sub(round.first) as usize;
            let s1 = if l < round.decided.len() {
                round.decided[l]
            } else {
                0
            };
            let age = round.k1.wrapping_sub(s1) as usize;
            let base = if round.ages.len() == 1 {
                round.ages[0]
            } else if age < round.ages.len() {
                round.ages[age]
            } else {
                0
            };
            let at = base + row[i] as usize;
            let v = if at < round.hist.len() {
                round.hist[at]
            } else {
                0.0
            };
            if s1 > m.0 {
                *m = (s1, v);
            }
            let stale = match round.seen {
                Seen::Rescaled => None,
                Seen::Fresh => Some(0.0),
                Seen::FreshOrNone => Some(f64::INFINITY),
            };
            if let Some(stale) = stale {
                seen.push(if m.0 == round.k1 { m.1 } else { stale });
                continue;
            }
            let mode = pow[i] as usize / POW_TABLE;
            let table: &[f64; POW_TABLE] = round.powers[pow[i] as usize..][..POW_TABLE]
                .try_into()
                .expect("a table");
            seen.push(slot_rescaled(
                table,
                round.lambdas[mode],
                u64::from(m.0),
                m.1,
                now,
            ));
        }
        seen
    }

    #[test]
    fn every_level_takes_in_and_sees_as_update_and_slot_rescaled() {
        let h = KeyedHash::new(5, Purpose::Channel, 1);
        let mut word = 0u64;
        let mut next = || {
            word += 1;
            h.at(word)
        };
        let lambdas = [1.02, -1.01, 0.5, 1e300];
        let powers: Vec<f64> = lambdas
            .iter()
            .flat_map(|&l: &f64| (0..POW_TABLE).map(move |t| l.powi(t as i32)))
            .collect();
        // Values: ordinary ones, huge ones whose rescaling overflows, zeros of both signs.
        let special = [0.0, -0.0, 1e308, -1e308, 3.5, -2.25];
        let hist: Vec<f64> = (0..300)
            .map(|i| {
                if i % 7 == 0 {
                    special[i / 7 % special.len()]
                } else {
                    i as f64 * 0.37 - 40.0
                }
            })
            .collect();
        // 203 slots: vectors of 16, 8 and a remainder.
        let slots = 203;
        for round_no in 0..60u32 {
            let forms = [Seen::Rescaled, Seen::Fresh, Seen::FreshOrNone];
            for (aged, form) in forms.into_iter().flat_map(|s| [(false, s), (true, s)]) {
                let k1 = 60 + round_no;
                let first = 1000;
                // 150 links; a slot's link among them, past them, or none.
                let decided: Vec<u32> = (0..150)
                    .map(|_| match next() % 5 {
                        0 => 0,
                        1 => k1,
                        2 => k1 - 1 - (next() % 3) as u32,
                        3 => k1 - (next() % 40) as u32,
                        _ => (next() % u64::from(k1 + 1)) as u32,
                    })
                    .collect();
                let link: Vec<u32> = (0..slots)
                    .map(|_| match next() % 8 {
                        0 => u32::MAX,
                        1 => first + 150 + (next() % 10) as u32,
                        2 => first - 1,
                        _ => first + (next() % 150) as u32,
                    })
                    .collect();
                // Rows inside the window's rows, and past them near 2^32 (whose 32-bit sum
                // with a row's start wraps round to a small number).
                let row: Vec<u32> = (0..slots)
                    .map(|_| match next() % 10 {
                        0 => u32::MAX - (next() % 200) as u32,
                        _ => (next() % 200) as u32,
                    })
                    .collect();
                let pow: Vec<u32> = (0..slots)
                    .map(|_| (next() % lambdas.len() as u64) as u32 * POW_TABLE as u32)
                    .collect();
                // A ring of 4 rows of 40, this round's at row `j`.
                let j = round_no as usize / 3 % 4;
                let ages: Vec<usize> = if aged {
                    (0..4).map(|a| 40 * ((j + 4 - a) % 4)).collect()
                } else {
                    vec![80]
                };
                // The ring of rows the ages are, claimed, claimed wrongly, or not.
                let ring = match round_no % 3 {
                    0 => Some((j, 40)),
                    1 => Some(((j + 1) % 4, 40)),
                    _ => None,
                };
                let round = Round {
                    decided: &decided,
                    first,
                    k1,
                    ages: &ages,
                    ring,
                    hist: &hist,
                    powers: &powers,
                    lambdas: &lambdas,
                    seen: form,
                };
                let start: Vec<(u32, f64)> = (0..slots)
                    .map(|i| {
                        let s = match next() % 4 {
                            0 => 0,
                            1 => k1 - 1 - (next() % 30) as u32,
                            _ => (next() % u64::from(k1)) as u32,
                        };
                        (s, hist[i % hist.len()])
                    })
                    .collect();
                let mut want_memory = start.clone();
                let want = reference(&round, &link, &row, &pow, &mut want_memory);
                for simd in Simd::available() {
                    let mut stamp1: Vec<u32> = start.iter().map(|m| m.0).collect();
                    let mut value: Vec<f64> = start.iter().map(|m| m.1).collect();
                    let mut seen = vec![f64::NAN; slots];
                    let s = Slots {
                        link: &link,
                        row: &row,
                        pow: &pow,
                        stamp1: &mut stamp1,
                        value: &mut value,
                        seen: &mut seen,
                    };
                    pass(simd, &round, s);
                    for i in 0..slots {
                        let ctx =
                            format!("{simd:?}, round {round_no}, aged {aged}, {form:?}, slot {i}");
                        assert_eq!(stamp1[i], want_memory[i].0, "stamp: {ctx}");
                        assert_eq!(
                            value[i].to_bits(),
                            want_memory[i].1.to_bits(),
                            "value: {ctx}"
                        );
                        assert_eq!(seen[i].to_bits(), want[i].to_bits(), "seen: {ctx}");
                    }
                }
            }
        }
    }

    /// A call whose one slot older than the tables is exactly `POW_TABLE` rounds old (the
    /// others younger), at every position of the vector loops and the tail: the fix-up must
    /// still run for it (the random test's calls nearly always hold older slots too).
    #[test]
    fn a_slot_exactly_as_old_as_the_tables_is_fixed_up_at_every_level() {
        let lambdas = [1.02, -1.01];
        let powers: Vec<f64> = lambdas
            .iter()
            .flat_map(|&l: &f64| (0..POW_TABLE).map(move |t| l.powi(t as i32)))
            .collect();
        let hist = vec![0.5; 64];
        let k1 = 100u32;
        let slots = 21;
        for old in 0..slots {
            let decided = vec![0u32; 4];
            let link = vec![u32::MAX; slots];
            let row = vec![0u32; slots];
            let pow: Vec<u32> = (0..slots).map(|i| (i % 2 * POW_TABLE) as u32).collect();
            let ages = vec![0usize];
            let round = Round {
                decided: &decided,
                first: 0,
                k1,
                ages: &ages,
                ring: None,
                hist: &hist,
                powers: &powers,
                lambdas: &lambdas,
                seen: Seen::Rescaled,
            };
            let start: Vec<(u32, f64)> = (0..slots)
                .map(|i| {
                    let tau = if i == old { POW_TABLE } else { POW_TABLE - 1 };
                    (k1 - tau as u32, 3.5 + i as f64)
                })
                .collect();
            let mut want_memory = start.clone();
            let want = reference(&round, &link, &row, &pow, &mut want_memory);
            for simd in Simd::available() {
                let mut stamp1: Vec<u32> = start.iter().map(|m| m.0).collect();
                let mut value: Vec<f64> = start.iter().map(|m| m.1).collect();
                let mut seen = vec![f64::NAN; slots];
                let s = Slots {
                    link: &link,
                    row: &row,
                    pow: &pow,
                    stamp1: &mut stamp1,
                    value: &mut value,
                    seen: &mut seen,
                };
                pass(simd, &round, s);
                for i in 0..slots {
                    assert_eq!(
                        seen[i].to_bits(),
                        want[i].to_bits(),
                        "{simd:?}, the old slot at {old}, slot {i}"
                    );
                }
            }
        }
    }

    /// The delay channel's arrivals as a ring per link (the engine's layout before): the
    /// latest message due now taken, this round's message put at its round.
    fn ring_arrivals(here: usize, k1: u32, w: usize, late: &mut [u32], rings: &mut [u32]) {
        for (d, ring) in late.iter_mut().zip(rings.chunks_exact_mut(w)) {
            let latest = std::mem::take(&mut ring[here]);
            if *d == 0 {
                *d = k1;
            } else {
                ring[(here + *d as usize) % w] = k1;
                *d = latest;
            }
        }
    }

    #[test]
    fn every_level_delivers_the_delay_channels_messages_as_a_ring_per_link() {
        let h = KeyedHash::new(9, Purpose::Channel, 2);
        for (w, links) in [(1, 37), (2, 37), (4, 203), (16, 50), (17, 50), (40, 9)] {
            let mut rings = vec![0u32; links * w];
            let mut rows = vec![vec![0u32; links * w]; Simd::available().len()];
            for k in 0..200u32 {
                let (here, k1) = (k as usize % w, k + 1);
                let late: Vec<u32> = (0..links)
                    .map(|l| (h.at(u64::from(k) * 1000 + l as u64) % w as u64) as u32)
                    .collect();
                let mut want = late.clone();
                ring_arrivals(here, k1, w, &mut want, &mut rings);
                for (simd, due) in Simd::available().into_iter().zip(&mut rows) {
                    let mut got = late.clone();
                    let round = Arrivals {
                        here,
                        k1,
                        window: w,
                    };
                    delay_arrivals(simd, round, &mut got, due);
                    assert_eq!(got, want, "{simd:?}, window {w}, round {k}");
                }
            }
        }
    }
}
