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

/// One family of unrolled networks for 2..=32 inputs: a dispatcher (its doc comment `doc`,
/// its signature `sig`, matching on the length of its argument `arg` and converting it with
/// `array`), and
/// per size `n` a function `{prefix}{n}` (its signature from `fn_sig`) whose body is `open`,
/// one `{cmp}!(c, a, b)` per comparator, then `close`.
struct Family<'a> {
    doc: &'a str,
    sig: &'a str,
    arg: &'a str,
    array: &'a dyn Fn(usize) -> String,
    prefix: &'a str,
    fn_sig: &'a dyn Fn(usize) -> String,
    open: &'a dyn Fn(usize) -> String,
    cmp: &'a str,
    close: &'a str,
    /// Attributes of every function (a `#[target_feature]`).
    attr: &'a str,
}

fn write_family(s: &mut String, f: &Family<'_>) {
    let _ = writeln!(
        s,
        "\n{}\n{}#[inline]\npub(crate) fn {} -> bool {{\n    match {}.len() {{\n        0 | 1 => true,",
        f.doc, f.attr, f.sig, f.arg
    );
    for n in 2..=32 {
        let _ = writeln!(
            s,
            "        {n} => {{\n            if let Ok(x) = <{}>::try_from({}) {{\n                {}{n}(x);\n            }}\n            true\n        }}",
            (f.array)(n),
            f.arg,
            f.prefix
        );
    }
    s.push_str("        _ => false,\n    }\n}\n");
    for n in 2..=32 {
        let _ = writeln!(
            s,
            "\n{}#[inline(never)]\nfn {} {{\n    {}",
            f.attr,
            (f.fn_sig)(n),
            (f.open)(n)
        );
        for (a, b) in batcher(n) {
            let _ = writeln!(s, "    {}!(c, {a}, {b});", f.cmp);
        }
        let _ = writeln!(s, "    {}\n}}", f.close);
    }
}

fn main() {
    let mut s = String::new();
    write_family(
        &mut s,
        &Family {
            doc: "/// Sorts `k` (at most 32 values) by `f64::total_cmp`; `false` (and `k` untouched) for a\n/// longer slice.",
            sig: "sort_small(k: &mut [f64])",
            arg: "k",
            array: &|n| format!("&mut [f64; {n}]"),
            prefix: "n",
            fn_sig: &|n| format!("n{n}(k: &mut [f64; {n}])"),
            open: &|_| "let mut c = keys(k);".into(),
            cmp: "cx",
            close: "*k = values(c);",
            attr: "",
        },
    );
    // The same networks over lanes: `L` independent sorts at once, a lane per column (the
    // network engine of `batch.rs` sorts eight nodes' values side by side). Unrolled, and
    // two columns at a time, so that the rows stay in registers (all eight columns at once
    // take four SSE2 registers a row: a network of 9 rows spilled about a third of its
    // instructions to the stack). An odd last column is sorted twice side by side.
    write_family(
        &mut s,
        &Family {
            doc: "/// Sorts each of the `L` columns of `rows` (at most 32 rows) by `lx!`'s order; `false`\n/// (and `rows` untouched) for more rows.",
            sig: "sort_lanes<const L: usize>(rows: &mut [[f64; L]])",
            arg: "rows",
            array: &|n| format!("&mut [[f64; L]; {n}]"),
            prefix: "l",
            fn_sig: &|n| format!("l{n}<const L: usize>(r: &mut [[f64; L]; {n}])"),
            open: &|n| format!(
                "let mut q = 0;\n    while q < L {{\n    let b = if q + 1 < L {{ q + 1 }} else {{ q }};\n    let mut c = [[0.0f64; 2]; {n}];\n    for (p, x) in c.iter_mut().zip(r.iter()) {{\n        *p = [x[q], x[b]];\n    }}"
            ),
            cmp: "lx",
            close: "for (p, x) in c.iter().zip(r.iter_mut()) {\n        x[q] = p[0];\n        x[b] = p[1];\n    }\n    q += 2;\n    }",
            attr: "",
        },
    );
    // And with AVX2 (`networks::sort_lanes_at`): four columns at a time, a row in one
    // 256-bit register (sixteen of them: a network of up to 16 rows stays in registers).
    write_family(
        &mut s,
        &Family {
            doc: "/// [`sort_lanes`] with AVX2, four columns at a time (the same comparators, so the same\n/// results).",
            sig: "sort_lanes_avx2<const L: usize>(rows: &mut [[f64; L]])",
            arg: "rows",
            array: &|n| format!("&mut [[f64; L]; {n}]"),
            prefix: "la",
            fn_sig: &|n| format!("la{n}<const L: usize>(r: &mut [[f64; L]; {n}])"),
            open: &|n| format!(
                "let mut q = 0;\n    while q < L {{\n    let at = [q, (q + 1).min(L - 1), (q + 2).min(L - 1), (q + 3).min(L - 1)];\n    let mut c = [[0.0f64; 4]; {n}];\n    for (p, x) in c.iter_mut().zip(r.iter()) {{\n        *p = at.map(|a| x[a]);\n    }}"
            ),
            cmp: "lx",
            close: "for (p, x) in c.iter().zip(r.iter_mut()) {\n        for (&a, &v) in at.iter().zip(p) {\n            x[a] = v;\n        }\n    }\n    q += 4;\n    }",
            attr: "#[cfg(target_arch = \"x86_64\")]\n#[target_feature(enable = \"avx2\")]\n",
        },
    );
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::write(out.join("networks.rs"), s).expect("writing the sorting networks");
    println!("cargo:rerun-if-changed=build.rs");
}
