//! Generates the sorting networks of `src/networks.rs` (Batcher's odd-even merge sort for
//! 2..=32 values, unrolled), so that the 3,000 lines of comparators are not in the tree.
//! Build-time code only: the library itself still does no IO.

use std::fmt::Write as _;

/// The comparators of Batcher's odd-even merge sort for the next power of two, without those
/// that touch an input `>= n`.
fn batcher(n: usize) -> Vec<(usize, usize)> {
    let mut size = 1;
    while size < n {
        size *= 2;
    }
    let mut out = Vec::new();
    let mut p = 1;
    while p < size {
        let mut k = p;
        while k > 0 {
            let mut j = k % p;
            while j + k < size {
                for i in 0..k {
                    let (a, b) = (i + j, i + j + k);
                    if a / (2 * p) == b / (2 * p) && b < n {
                        out.push((a, b));
                    }
                }
                j += 2 * k;
            }
            k /= 2;
        }
        p *= 2;
    }
    out
}

fn main() {
    let mut s = String::new();
    s.push_str(
        "/// Sorts `k` (at most 32 values) by `f64::total_cmp`; `false` (and `k` untouched) for a\n/// longer slice.\n#[inline]\npub(crate) fn sort_small(k: &mut [f64]) -> bool {\n    match k.len() {\n        0 | 1 => true,\n",
    );
    for n in 2..=32 {
        let _ = writeln!(
            s,
            "        {n} => {{\n            if let Ok(k) = <&mut [f64; {n}]>::try_from(k) {{\n                n{n}(k);\n            }}\n            true\n        }}"
        );
    }
    s.push_str("        _ => false,\n    }\n}\n");
    for n in 2..=32 {
        let _ = writeln!(
            s,
            "\n#[inline(never)]\nfn n{n}(k: &mut [f64; {n}]) {{\n    let mut c = keys(k);"
        );
        for (a, b) in batcher(n) {
            let _ = writeln!(s, "    cx!(c, {a}, {b});");
        }
        s.push_str("    *k = values(c);\n}\n");
    }
    // The same networks over lanes: `L` independent sorts at once, a lane per column (the
    // network engine of `batch.rs` sorts eight nodes' values side by side). Unrolled, so
    // that the rows stay in registers.
    s.push_str(
        "\n/// Sorts each of the `L` columns of `rows` (at most 32 rows) by `lx!`'s order; `false`\n/// (and `rows` untouched) for more rows.\n#[inline]\npub(crate) fn sort_lanes<const L: usize>(rows: &mut [[f64; L]]) -> bool {\n    match rows.len() {\n        0 | 1 => true,\n",
    );
    for n in 2..=32 {
        let _ = writeln!(
            s,
            "        {n} => {{\n            if let Ok(r) = <&mut [[f64; L]; {n}]>::try_from(rows) {{\n                l{n}(r);\n            }}\n            true\n        }}"
        );
    }
    s.push_str("        _ => false,\n    }\n}\n");
    for n in 2..=32 {
        let _ = writeln!(
            s,
            "\n#[inline(never)]\nfn l{n}<const L: usize>(r: &mut [[f64; L]; {n}]) {{\n    let mut c = *r;"
        );
        for (a, b) in batcher(n) {
            let _ = writeln!(s, "    lx!(c, {a}, {b});");
        }
        s.push_str("    *r = c;\n}\n");
    }
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::write(out.join("networks.rs"), s).expect("writing the sorting networks");
    println!("cargo:rerun-if-changed=build.rs");
}
