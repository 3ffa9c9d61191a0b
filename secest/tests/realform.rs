//! Property tests of the real modal form (complex eigenvalue pairs as real 2x2 blocks).

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use secest::nalgebra::{Complex, DMatrix};
use secest::realform::{real_modal_form, Block};

fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0x5EC_E57),
        failure_persistence: None,
        ..Config::default()
    }
}

/// A spectrum of real eigenvalues and pairs, well apart from each other.
#[derive(Clone, Debug)]
struct Spectrum {
    reals: Vec<f64>,
    pairs: Vec<(f64, f64)>,
}

fn spectrum() -> impl Strategy<Value = Spectrum> {
    (
        prop::collection::vec(-1.5..1.5f64, 0..3),
        prop::collection::vec((0.1..1.4f64, 0.05..3.1f64), 1..3),
    )
        .prop_map(|(reals, polar)| Spectrum {
            reals,
            pairs: polar
                .into_iter()
                .map(|(m, t)| (m * t.cos(), m * t.sin()))
                .collect(),
        })
        .prop_filter("distinct eigenvalues", |s| {
            let mut all: Vec<Complex<f64>> =
                s.reals.iter().map(|&r| Complex::new(r, 0.0)).collect();
            all.extend(s.pairs.iter().map(|&(a, b)| Complex::new(a, b)));
            all.iter()
                .enumerate()
                .all(|(i, x)| all[i + 1..].iter().all(|y| (x - y).norm() > 0.05))
                && s.pairs.iter().all(|&(_, b)| b > 0.05)
        })
}

fn block_diagonal(s: &Spectrum) -> DMatrix<f64> {
    let n = s.reals.len() + 2 * s.pairs.len();
    let mut d = DMatrix::zeros(n, n);
    let mut at = 0;
    for &r in &s.reals {
        d[(at, at)] = r;
        at += 1;
    }
    for &(a, b) in &s.pairs {
        d.view_mut((at, at), (2, 2))
            .copy_from(&DMatrix::from_row_slice(2, 2, &[a, b, -b, a]));
        at += 2;
    }
    d
}

proptest! {
    #![proptest_config(config(200))]

    /// `V^-1 diag(B) V` reconstructs `A`, and the blocks are the spectrum that went in.
    #[test]
    fn the_real_modal_form_reconstructs_a(
        s in spectrum(),
        t in prop::collection::vec(-1.0..1.0f64, 49),
    ) {
        let d = block_diagonal(&s);
        let n = d.nrows();
        // A well-conditioned change of basis: identity plus a small perturbation.
        let t = DMatrix::identity(n, n) + DMatrix::from_iterator(n, n, t.into_iter().take(n * n)) * 0.3;
        prop_assume!(t.clone().svd(false, false).singular_values.min() > 0.2);
        let Some(t_inv) = t.clone().try_inverse() else { return Ok(()) };
        let a = &t * &d * &t_inv;
        let f = real_modal_form(&a).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let back = &f.v_inv * f.block_diagonal() * &f.v;
        prop_assert!((&back - &a).norm() <= 1e-9 * a.norm().max(1.0), "{back} vs {a}");
        let pairs = f.blocks.iter().filter(|b| matches!(b, Block::Pair { .. })).count();
        prop_assert_eq!(pairs, s.pairs.len());
        for w in f.blocks.windows(2) {
            prop_assert!(w[0].modulus() >= w[1].modulus() - 1e-9);
        }
        for &(re, im) in &s.pairs {
            let found = f.blocks.iter().any(|b| matches!(*b, Block::Pair { re: r, im: i, .. }
                if (r - re).abs() < 1e-8 && (i - im).abs() < 1e-8));
            prop_assert!(found, "pair {} +- {}i not found in {:?}", re, im, f.blocks);
        }
        // Each block is invariant: A V^-1[:, block] = V^-1[:, block] B.
        for b in &f.blocks {
            let cols = f.v_inv.columns(b.at(), b.size()).into_owned();
            let lhs = &a * &cols;
            let rhs = &cols * b.matrix();
            prop_assert!((lhs - rhs).norm() <= 1e-9 * a.norm().max(1.0));
        }
    }

    /// A block's `tau`-th power is `lambda^tau` in complex arithmetic, and the matrix power.
    #[test]
    fn a_blocks_power_is_lambda_to_the_tau(
        m in 0.2..1.3f64,
        theta in 0.01..3.1f64,
        tau in 0u32..60,
    ) {
        let l = Complex::from_polar(m, theta);
        let b = Block::Pair { at: 0, re: l.re, im: l.im };
        let p = b.power(tau);
        let want = l.powu(tau);
        let tol = 1e-12 * m.max(1.0).powi(tau as i32) * (tau as f64 + 1.0);
        prop_assert!((p[(0, 0)] - want.re).abs() <= tol && (p[(1, 1)] - want.re).abs() <= tol);
        prop_assert!((p[(0, 1)] - want.im).abs() <= tol && (p[(1, 0)] + want.im).abs() <= tol);
        let mut mp = DMatrix::identity(2, 2);
        for _ in 0..tau {
            mp *= b.matrix();
        }
        prop_assert!((mp - &p).norm() <= tol * 4.0);
        // and the modulus of the power is |lambda|^tau (scaled rotation)
        let det = p[(0, 0)] * p[(1, 1)] - p[(0, 1)] * p[(1, 0)];
        prop_assert!((det.sqrt() - m.powi(tau as i32)).abs() <= tol * 4.0);
    }
}
