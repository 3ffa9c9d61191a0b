//! Sorting networks for `f64::total_cmp` on integer keys, unrolled: generated from Batcher's odd-even merge sort (the network
//! for the next power of two without the comparators that touch an input `>= n`; the
//! generator is in the comment at the end of this file; `rules`' tests check every network
//! by the 0-1 principle and against the standard sort). `cx!(k, a, b)`, `a < b`, puts the
//! smaller key at `a`.

macro_rules! cx {
    ($k:ident, $a:literal, $b:literal) => {
        let (x, y) = ($k[$a], $k[$b]);
        $k[$a] = x.min(y);
        $k[$b] = x.max(y);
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

/// Sorts `k` (at most 32 values) by `f64::total_cmp`; `false` (and `k` untouched) for a
/// longer slice.
#[inline]
pub(crate) fn sort_small(k: &mut [f64]) -> bool {
    match k.len() {
        0 | 1 => true,
        2 => {
            if let Ok(k) = <&mut [f64; 2]>::try_from(k) {
                n2(k);
            }
            true
        }
        3 => {
            if let Ok(k) = <&mut [f64; 3]>::try_from(k) {
                n3(k);
            }
            true
        }
        4 => {
            if let Ok(k) = <&mut [f64; 4]>::try_from(k) {
                n4(k);
            }
            true
        }
        5 => {
            if let Ok(k) = <&mut [f64; 5]>::try_from(k) {
                n5(k);
            }
            true
        }
        6 => {
            if let Ok(k) = <&mut [f64; 6]>::try_from(k) {
                n6(k);
            }
            true
        }
        7 => {
            if let Ok(k) = <&mut [f64; 7]>::try_from(k) {
                n7(k);
            }
            true
        }
        8 => {
            if let Ok(k) = <&mut [f64; 8]>::try_from(k) {
                n8(k);
            }
            true
        }
        9 => {
            if let Ok(k) = <&mut [f64; 9]>::try_from(k) {
                n9(k);
            }
            true
        }
        10 => {
            if let Ok(k) = <&mut [f64; 10]>::try_from(k) {
                n10(k);
            }
            true
        }
        11 => {
            if let Ok(k) = <&mut [f64; 11]>::try_from(k) {
                n11(k);
            }
            true
        }
        12 => {
            if let Ok(k) = <&mut [f64; 12]>::try_from(k) {
                n12(k);
            }
            true
        }
        13 => {
            if let Ok(k) = <&mut [f64; 13]>::try_from(k) {
                n13(k);
            }
            true
        }
        14 => {
            if let Ok(k) = <&mut [f64; 14]>::try_from(k) {
                n14(k);
            }
            true
        }
        15 => {
            if let Ok(k) = <&mut [f64; 15]>::try_from(k) {
                n15(k);
            }
            true
        }
        16 => {
            if let Ok(k) = <&mut [f64; 16]>::try_from(k) {
                n16(k);
            }
            true
        }
        17 => {
            if let Ok(k) = <&mut [f64; 17]>::try_from(k) {
                n17(k);
            }
            true
        }
        18 => {
            if let Ok(k) = <&mut [f64; 18]>::try_from(k) {
                n18(k);
            }
            true
        }
        19 => {
            if let Ok(k) = <&mut [f64; 19]>::try_from(k) {
                n19(k);
            }
            true
        }
        20 => {
            if let Ok(k) = <&mut [f64; 20]>::try_from(k) {
                n20(k);
            }
            true
        }
        21 => {
            if let Ok(k) = <&mut [f64; 21]>::try_from(k) {
                n21(k);
            }
            true
        }
        22 => {
            if let Ok(k) = <&mut [f64; 22]>::try_from(k) {
                n22(k);
            }
            true
        }
        23 => {
            if let Ok(k) = <&mut [f64; 23]>::try_from(k) {
                n23(k);
            }
            true
        }
        24 => {
            if let Ok(k) = <&mut [f64; 24]>::try_from(k) {
                n24(k);
            }
            true
        }
        25 => {
            if let Ok(k) = <&mut [f64; 25]>::try_from(k) {
                n25(k);
            }
            true
        }
        26 => {
            if let Ok(k) = <&mut [f64; 26]>::try_from(k) {
                n26(k);
            }
            true
        }
        27 => {
            if let Ok(k) = <&mut [f64; 27]>::try_from(k) {
                n27(k);
            }
            true
        }
        28 => {
            if let Ok(k) = <&mut [f64; 28]>::try_from(k) {
                n28(k);
            }
            true
        }
        29 => {
            if let Ok(k) = <&mut [f64; 29]>::try_from(k) {
                n29(k);
            }
            true
        }
        30 => {
            if let Ok(k) = <&mut [f64; 30]>::try_from(k) {
                n30(k);
            }
            true
        }
        31 => {
            if let Ok(k) = <&mut [f64; 31]>::try_from(k) {
                n31(k);
            }
            true
        }
        32 => {
            if let Ok(k) = <&mut [f64; 32]>::try_from(k) {
                n32(k);
            }
            true
        }
        _ => false,
    }
}

#[inline(never)]
fn n2(k: &mut [f64; 2]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    *k = values(c);
}

#[inline(never)]
fn n3(k: &mut [f64; 3]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 0, 2);
    cx!(c, 1, 2);
    *k = values(c);
}

#[inline(never)]
fn n4(k: &mut [f64; 4]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 1, 2);
    *k = values(c);
}

#[inline(never)]
fn n5(k: &mut [f64; 5]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 1, 2);
    cx!(c, 0, 4);
    cx!(c, 2, 4);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    *k = values(c);
}

#[inline(never)]
fn n6(k: &mut [f64; 6]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 1, 2);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    *k = values(c);
}

#[inline(never)]
fn n7(k: &mut [f64; 7]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    *k = values(c);
}

#[inline(never)]
fn n8(k: &mut [f64; 8]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    *k = values(c);
}

#[inline(never)]
fn n9(k: &mut [f64; 9]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 0, 8);
    cx!(c, 4, 8);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    *k = values(c);
}

#[inline(never)]
fn n10(k: &mut [f64; 10]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    *k = values(c);
}

#[inline(never)]
fn n11(k: &mut [f64; 11]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    *k = values(c);
}

#[inline(never)]
fn n12(k: &mut [f64; 12]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    *k = values(c);
}

#[inline(never)]
fn n13(k: &mut [f64; 13]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    *k = values(c);
}

#[inline(never)]
fn n14(k: &mut [f64; 14]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    *k = values(c);
}

#[inline(never)]
fn n15(k: &mut [f64; 15]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    *k = values(c);
}

#[inline(never)]
fn n16(k: &mut [f64; 16]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    *k = values(c);
}

#[inline(never)]
fn n17(k: &mut [f64; 17]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 0, 16);
    cx!(c, 8, 16);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    *k = values(c);
}

#[inline(never)]
fn n18(k: &mut [f64; 18]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    *k = values(c);
}

#[inline(never)]
fn n19(k: &mut [f64; 19]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    *k = values(c);
}

#[inline(never)]
fn n20(k: &mut [f64; 20]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    *k = values(c);
}

#[inline(never)]
fn n21(k: &mut [f64; 21]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 16, 20);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 4, 20);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 12, 20);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 18, 20);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    *k = values(c);
}

#[inline(never)]
fn n22(k: &mut [f64; 22]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 20, 21);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 16, 20);
    cx!(c, 17, 21);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 4, 20);
    cx!(c, 5, 21);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 12, 20);
    cx!(c, 13, 21);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    *k = values(c);
}

#[inline(never)]
fn n23(k: &mut [f64; 23]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 20, 21);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 20, 22);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 21, 22);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 16, 20);
    cx!(c, 17, 21);
    cx!(c, 18, 22);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 4, 20);
    cx!(c, 5, 21);
    cx!(c, 6, 22);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 12, 20);
    cx!(c, 13, 21);
    cx!(c, 14, 22);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    *k = values(c);
}

#[inline(never)]
fn n24(k: &mut [f64; 24]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 20, 21);
    cx!(c, 22, 23);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 20, 22);
    cx!(c, 21, 23);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 21, 22);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 16, 20);
    cx!(c, 17, 21);
    cx!(c, 18, 22);
    cx!(c, 19, 23);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 4, 20);
    cx!(c, 5, 21);
    cx!(c, 6, 22);
    cx!(c, 7, 23);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 12, 20);
    cx!(c, 13, 21);
    cx!(c, 14, 22);
    cx!(c, 15, 23);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    *k = values(c);
}

#[inline(never)]
fn n25(k: &mut [f64; 25]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 20, 21);
    cx!(c, 22, 23);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 20, 22);
    cx!(c, 21, 23);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 21, 22);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 16, 20);
    cx!(c, 17, 21);
    cx!(c, 18, 22);
    cx!(c, 19, 23);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 16, 24);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 20, 24);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 4, 20);
    cx!(c, 5, 21);
    cx!(c, 6, 22);
    cx!(c, 7, 23);
    cx!(c, 8, 24);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 12, 20);
    cx!(c, 13, 21);
    cx!(c, 14, 22);
    cx!(c, 15, 23);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 20, 24);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    *k = values(c);
}

#[inline(never)]
fn n26(k: &mut [f64; 26]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 20, 21);
    cx!(c, 22, 23);
    cx!(c, 24, 25);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 20, 22);
    cx!(c, 21, 23);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 21, 22);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 16, 20);
    cx!(c, 17, 21);
    cx!(c, 18, 22);
    cx!(c, 19, 23);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 16, 24);
    cx!(c, 17, 25);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 4, 20);
    cx!(c, 5, 21);
    cx!(c, 6, 22);
    cx!(c, 7, 23);
    cx!(c, 8, 24);
    cx!(c, 9, 25);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 12, 20);
    cx!(c, 13, 21);
    cx!(c, 14, 22);
    cx!(c, 15, 23);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    *k = values(c);
}

#[inline(never)]
fn n27(k: &mut [f64; 27]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 20, 21);
    cx!(c, 22, 23);
    cx!(c, 24, 25);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 20, 22);
    cx!(c, 21, 23);
    cx!(c, 24, 26);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 21, 22);
    cx!(c, 25, 26);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 16, 20);
    cx!(c, 17, 21);
    cx!(c, 18, 22);
    cx!(c, 19, 23);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 25, 26);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 16, 24);
    cx!(c, 17, 25);
    cx!(c, 18, 26);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 22, 26);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 25, 26);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 4, 20);
    cx!(c, 5, 21);
    cx!(c, 6, 22);
    cx!(c, 7, 23);
    cx!(c, 8, 24);
    cx!(c, 9, 25);
    cx!(c, 10, 26);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 12, 20);
    cx!(c, 13, 21);
    cx!(c, 14, 22);
    cx!(c, 15, 23);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 22, 26);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 25, 26);
    *k = values(c);
}

#[inline(never)]
fn n28(k: &mut [f64; 28]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 20, 21);
    cx!(c, 22, 23);
    cx!(c, 24, 25);
    cx!(c, 26, 27);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 20, 22);
    cx!(c, 21, 23);
    cx!(c, 24, 26);
    cx!(c, 25, 27);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 21, 22);
    cx!(c, 25, 26);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 16, 20);
    cx!(c, 17, 21);
    cx!(c, 18, 22);
    cx!(c, 19, 23);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 25, 26);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 16, 24);
    cx!(c, 17, 25);
    cx!(c, 18, 26);
    cx!(c, 19, 27);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 22, 26);
    cx!(c, 23, 27);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 25, 26);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 4, 20);
    cx!(c, 5, 21);
    cx!(c, 6, 22);
    cx!(c, 7, 23);
    cx!(c, 8, 24);
    cx!(c, 9, 25);
    cx!(c, 10, 26);
    cx!(c, 11, 27);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 12, 20);
    cx!(c, 13, 21);
    cx!(c, 14, 22);
    cx!(c, 15, 23);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 22, 26);
    cx!(c, 23, 27);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 25, 26);
    *k = values(c);
}

#[inline(never)]
fn n29(k: &mut [f64; 29]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 20, 21);
    cx!(c, 22, 23);
    cx!(c, 24, 25);
    cx!(c, 26, 27);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 20, 22);
    cx!(c, 21, 23);
    cx!(c, 24, 26);
    cx!(c, 25, 27);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 21, 22);
    cx!(c, 25, 26);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 16, 20);
    cx!(c, 17, 21);
    cx!(c, 18, 22);
    cx!(c, 19, 23);
    cx!(c, 24, 28);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 26, 28);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 25, 26);
    cx!(c, 27, 28);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 16, 24);
    cx!(c, 17, 25);
    cx!(c, 18, 26);
    cx!(c, 19, 27);
    cx!(c, 20, 28);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 22, 26);
    cx!(c, 23, 27);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 26, 28);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 25, 26);
    cx!(c, 27, 28);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 4, 20);
    cx!(c, 5, 21);
    cx!(c, 6, 22);
    cx!(c, 7, 23);
    cx!(c, 8, 24);
    cx!(c, 9, 25);
    cx!(c, 10, 26);
    cx!(c, 11, 27);
    cx!(c, 12, 28);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 12, 20);
    cx!(c, 13, 21);
    cx!(c, 14, 22);
    cx!(c, 15, 23);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 22, 26);
    cx!(c, 23, 27);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 26, 28);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 25, 26);
    cx!(c, 27, 28);
    *k = values(c);
}

#[inline(never)]
fn n30(k: &mut [f64; 30]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 20, 21);
    cx!(c, 22, 23);
    cx!(c, 24, 25);
    cx!(c, 26, 27);
    cx!(c, 28, 29);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 20, 22);
    cx!(c, 21, 23);
    cx!(c, 24, 26);
    cx!(c, 25, 27);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 21, 22);
    cx!(c, 25, 26);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 16, 20);
    cx!(c, 17, 21);
    cx!(c, 18, 22);
    cx!(c, 19, 23);
    cx!(c, 24, 28);
    cx!(c, 25, 29);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 26, 28);
    cx!(c, 27, 29);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 25, 26);
    cx!(c, 27, 28);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 16, 24);
    cx!(c, 17, 25);
    cx!(c, 18, 26);
    cx!(c, 19, 27);
    cx!(c, 20, 28);
    cx!(c, 21, 29);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 22, 26);
    cx!(c, 23, 27);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 26, 28);
    cx!(c, 27, 29);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 25, 26);
    cx!(c, 27, 28);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 4, 20);
    cx!(c, 5, 21);
    cx!(c, 6, 22);
    cx!(c, 7, 23);
    cx!(c, 8, 24);
    cx!(c, 9, 25);
    cx!(c, 10, 26);
    cx!(c, 11, 27);
    cx!(c, 12, 28);
    cx!(c, 13, 29);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 12, 20);
    cx!(c, 13, 21);
    cx!(c, 14, 22);
    cx!(c, 15, 23);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 22, 26);
    cx!(c, 23, 27);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 26, 28);
    cx!(c, 27, 29);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 25, 26);
    cx!(c, 27, 28);
    *k = values(c);
}

#[inline(never)]
fn n31(k: &mut [f64; 31]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 20, 21);
    cx!(c, 22, 23);
    cx!(c, 24, 25);
    cx!(c, 26, 27);
    cx!(c, 28, 29);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 20, 22);
    cx!(c, 21, 23);
    cx!(c, 24, 26);
    cx!(c, 25, 27);
    cx!(c, 28, 30);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 21, 22);
    cx!(c, 25, 26);
    cx!(c, 29, 30);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 16, 20);
    cx!(c, 17, 21);
    cx!(c, 18, 22);
    cx!(c, 19, 23);
    cx!(c, 24, 28);
    cx!(c, 25, 29);
    cx!(c, 26, 30);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 26, 28);
    cx!(c, 27, 29);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 25, 26);
    cx!(c, 27, 28);
    cx!(c, 29, 30);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 16, 24);
    cx!(c, 17, 25);
    cx!(c, 18, 26);
    cx!(c, 19, 27);
    cx!(c, 20, 28);
    cx!(c, 21, 29);
    cx!(c, 22, 30);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 22, 26);
    cx!(c, 23, 27);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 26, 28);
    cx!(c, 27, 29);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 25, 26);
    cx!(c, 27, 28);
    cx!(c, 29, 30);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 4, 20);
    cx!(c, 5, 21);
    cx!(c, 6, 22);
    cx!(c, 7, 23);
    cx!(c, 8, 24);
    cx!(c, 9, 25);
    cx!(c, 10, 26);
    cx!(c, 11, 27);
    cx!(c, 12, 28);
    cx!(c, 13, 29);
    cx!(c, 14, 30);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 12, 20);
    cx!(c, 13, 21);
    cx!(c, 14, 22);
    cx!(c, 15, 23);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 22, 26);
    cx!(c, 23, 27);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 26, 28);
    cx!(c, 27, 29);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 25, 26);
    cx!(c, 27, 28);
    cx!(c, 29, 30);
    *k = values(c);
}

#[inline(never)]
fn n32(k: &mut [f64; 32]) {
    let mut c = keys(k);
    cx!(c, 0, 1);
    cx!(c, 2, 3);
    cx!(c, 4, 5);
    cx!(c, 6, 7);
    cx!(c, 8, 9);
    cx!(c, 10, 11);
    cx!(c, 12, 13);
    cx!(c, 14, 15);
    cx!(c, 16, 17);
    cx!(c, 18, 19);
    cx!(c, 20, 21);
    cx!(c, 22, 23);
    cx!(c, 24, 25);
    cx!(c, 26, 27);
    cx!(c, 28, 29);
    cx!(c, 30, 31);
    cx!(c, 0, 2);
    cx!(c, 1, 3);
    cx!(c, 4, 6);
    cx!(c, 5, 7);
    cx!(c, 8, 10);
    cx!(c, 9, 11);
    cx!(c, 12, 14);
    cx!(c, 13, 15);
    cx!(c, 16, 18);
    cx!(c, 17, 19);
    cx!(c, 20, 22);
    cx!(c, 21, 23);
    cx!(c, 24, 26);
    cx!(c, 25, 27);
    cx!(c, 28, 30);
    cx!(c, 29, 31);
    cx!(c, 1, 2);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 21, 22);
    cx!(c, 25, 26);
    cx!(c, 29, 30);
    cx!(c, 0, 4);
    cx!(c, 1, 5);
    cx!(c, 2, 6);
    cx!(c, 3, 7);
    cx!(c, 8, 12);
    cx!(c, 9, 13);
    cx!(c, 10, 14);
    cx!(c, 11, 15);
    cx!(c, 16, 20);
    cx!(c, 17, 21);
    cx!(c, 18, 22);
    cx!(c, 19, 23);
    cx!(c, 24, 28);
    cx!(c, 25, 29);
    cx!(c, 26, 30);
    cx!(c, 27, 31);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 26, 28);
    cx!(c, 27, 29);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 25, 26);
    cx!(c, 27, 28);
    cx!(c, 29, 30);
    cx!(c, 0, 8);
    cx!(c, 1, 9);
    cx!(c, 2, 10);
    cx!(c, 3, 11);
    cx!(c, 4, 12);
    cx!(c, 5, 13);
    cx!(c, 6, 14);
    cx!(c, 7, 15);
    cx!(c, 16, 24);
    cx!(c, 17, 25);
    cx!(c, 18, 26);
    cx!(c, 19, 27);
    cx!(c, 20, 28);
    cx!(c, 21, 29);
    cx!(c, 22, 30);
    cx!(c, 23, 31);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 22, 26);
    cx!(c, 23, 27);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 26, 28);
    cx!(c, 27, 29);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 25, 26);
    cx!(c, 27, 28);
    cx!(c, 29, 30);
    cx!(c, 0, 16);
    cx!(c, 1, 17);
    cx!(c, 2, 18);
    cx!(c, 3, 19);
    cx!(c, 4, 20);
    cx!(c, 5, 21);
    cx!(c, 6, 22);
    cx!(c, 7, 23);
    cx!(c, 8, 24);
    cx!(c, 9, 25);
    cx!(c, 10, 26);
    cx!(c, 11, 27);
    cx!(c, 12, 28);
    cx!(c, 13, 29);
    cx!(c, 14, 30);
    cx!(c, 15, 31);
    cx!(c, 8, 16);
    cx!(c, 9, 17);
    cx!(c, 10, 18);
    cx!(c, 11, 19);
    cx!(c, 12, 20);
    cx!(c, 13, 21);
    cx!(c, 14, 22);
    cx!(c, 15, 23);
    cx!(c, 4, 8);
    cx!(c, 5, 9);
    cx!(c, 6, 10);
    cx!(c, 7, 11);
    cx!(c, 12, 16);
    cx!(c, 13, 17);
    cx!(c, 14, 18);
    cx!(c, 15, 19);
    cx!(c, 20, 24);
    cx!(c, 21, 25);
    cx!(c, 22, 26);
    cx!(c, 23, 27);
    cx!(c, 2, 4);
    cx!(c, 3, 5);
    cx!(c, 6, 8);
    cx!(c, 7, 9);
    cx!(c, 10, 12);
    cx!(c, 11, 13);
    cx!(c, 14, 16);
    cx!(c, 15, 17);
    cx!(c, 18, 20);
    cx!(c, 19, 21);
    cx!(c, 22, 24);
    cx!(c, 23, 25);
    cx!(c, 26, 28);
    cx!(c, 27, 29);
    cx!(c, 1, 2);
    cx!(c, 3, 4);
    cx!(c, 5, 6);
    cx!(c, 7, 8);
    cx!(c, 9, 10);
    cx!(c, 11, 12);
    cx!(c, 13, 14);
    cx!(c, 15, 16);
    cx!(c, 17, 18);
    cx!(c, 19, 20);
    cx!(c, 21, 22);
    cx!(c, 23, 24);
    cx!(c, 25, 26);
    cx!(c, 27, 28);
    cx!(c, 29, 30);
    *k = values(c);
}

/* The generator (Python 3), printing the `nN` functions:

def batcher(n):
    size = 1
    while size < n:
        size *= 2
    out, p = [], 1
    while p < size:
        k = p
        while k > 0:
            j = k % p
            while j + k < size:
                for i in range(k):
                    a, b = i + j, i + j + k
                    if a // (2 * p) == b // (2 * p) and b < n:
                        out.append((a, b))
                j += 2 * k
            k //= 2
        p *= 2
    return out

for n in range(2, 33):
    print(f"fn n{n}(k: &mut [f64; {n}]) {{\n    let mut c = keys(k);")
    for a, b in batcher(n):
        print(f"    cx!(c, {a}, {b});")
    print("    *k = values(c);\n}")
*/
