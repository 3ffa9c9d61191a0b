//! Sorting networks for `f64::total_cmp` on integer keys, unrolled: generated at build time
//! (`build.rs`) from Batcher's odd-even merge sort (the network for the next power of two
//! without the comparators that touch an input `>= n`; `rules`' tests check every network
//! by the 0-1 principle and against the standard sort). `cx!(k, a, b)`, `a < b`, puts the
//! smaller key at `a`.

macro_rules! cx {
    ($k:ident, $a:literal, $b:literal) => {
        let (x, y) = ($k[$a], $k[$b]);
        $k[$a] = x.min(y);
        $k[$b] = x.max(y);
    };
}

/// A comparator over lanes: per lane, the smaller of the two values (`x < y ? x : y`,
/// which the compiler turns into packed minimum instructions) to row `a`, the other to row
/// `b`. For the finite values the simulator's memory holds this is `f64::total_cmp`'s
/// order except for zeros of either sign, which it leaves in any order (its caller,
/// `batch::Lanes::flush`, deals with those).
macro_rules! lx {
    ($c:ident, $a:literal, $b:literal) => {
        let (x, y) = ($c[$a], $c[$b]);
        let (mut lo, mut hi) = (x, y);
        for l in 0..x.len() {
            lo[l] = if x[l] < y[l] { x[l] } else { y[l] };
            hi[l] = if x[l] < y[l] { y[l] } else { x[l] };
        }
        $c[$a] = lo;
        $c[$b] = hi;
    };
}

/// `f64::total_cmp`'s key: an `i64` whose order is the total order of the `f64`s (a
/// bijection, its own inverse).
#[inline(always)]
fn total_key(bits: i64) -> i64 {
    bits ^ ((((bits >> 63) as u64) >> 1) as i64)
}

#[inline(always)]
fn keys<const N: usize>(v: &[f64; N]) -> [i64; N] {
    v.map(|x| total_key(x.to_bits() as i64))
}

#[inline(always)]
fn values<const N: usize>(k: [i64; N]) -> [f64; N] {
    k.map(|x| f64::from_bits(total_key(x) as u64))
}

include!(concat!(env!("OUT_DIR"), "/networks.rs"));

/// [`sort_lanes`] at `simd`, or the widest level below it the processor has (the same
/// comparators at every level, so the same results).
#[inline]
pub(crate) fn sort_lanes_at<const L: usize>(
    simd: crate::decide::Simd,
    rows: &mut [[f64; L]],
) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        if simd.runs_avx2() {
            // SAFETY: the processor has AVX2 (`runs_avx2` checked it).
            return unsafe { sort_lanes_avx2(rows) };
        }
    }
    let _ = simd;
    sort_lanes(rows)
}
