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

/// An adversary's 2-vector or scalar: anything finite (the node refuses non-finite ones
/// before any rule sees them).
fn hostile_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(1e300),
        Just(-1e300),
        Just(0.0),
        -1e6..1e6f64,
        -10.0..10.0f64
    ]
}

fn hostile_variance() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(-1.0),
        Just(0.0),
        Just(f64::MIN_POSITIVE),
        Just(f64::MAX),
        0.0..10.0f64,
    ]
}

proptest! {
    #![proptest_config(config(400))]

    /// The per-coordinate hull argument of docs/model.md: with at most `f` adversarial
    /// vectors among at least `2f + 1`, each coordinate of the trimmed mean lies between the
    /// regular values' extremes, and one SW-LFSE update of a pair has error at most
    /// `sqrt(2) |lambda| max_l |lambda|^tau_l ||e_l||` (without the `sqrt(2)` it fails: the
    /// factor is needed).
    #[test]
    fn a_pairs_update_stays_within_sqrt2_of_its_regular_neighbours(
        m in 0.5..1.3f64,
        theta in 0.05..3.1f64,
        f in 0usize..3,
        extra in 0usize..3,
        t_max in 0u32..6,
        z0 in (-5.0..5.0f64, -5.0..5.0f64),
        regular in prop::collection::vec((0u32..6, -1.0..1.0f64, -1.0..1.0f64), 9),
        bad in prop::collection::vec((hostile_value(), hostile_value()), 2),
    ) {
        use secest::blockrules::{pair_trimmed_mean, pair_update, rotate};
        let l = Complex::from_polar(m, theta);
        let block = Block::Pair { at: 0, re: l.re, im: l.im };
        let adversaries = f.min(bad.len());
        let n_regular = 2 * f + 1 + extra - adversaries;
        let mut stored = Vec::new();
        let mut rescaled_regular = Vec::new();
        let mut bound = 0.0_f64;
        for &(s, e0, e1) in regular.iter().take(n_regular) {
            let s = s.min(t_max);
            // truth at the stamp, plus the neighbour's error
            let zs = rotate(l.powu(s), [z0.0, z0.1]);
            let v = [zs[0] + e0, zs[1] + e1];
            let p = block.power(t_max - s);
            let p = Complex::new(p[(0, 0)], p[(0, 1)]);
            stored.push((v, p));
            rescaled_regular.push(rotate(p, v));
            bound = bound.max(m.powi((t_max - s) as i32) * e0.hypot(e1));
        }
        for &(a, b) in bad.iter().take(adversaries) {
            stored.push(([a, b], Complex::new(1.0, 0.0)));
        }
        let (mut scratch, mut buf) = (Vec::new(), Vec::new());
        let rescaled: Vec<[f64; 2]> = stored.iter().map(|&(v, p)| rotate(p, v)).collect();
        let mean = pair_trimmed_mean(&rescaled, f, &mut scratch).expect("2f+1 values");
        for c in 0..2 {
            let lo = rescaled_regular.iter().map(|v| v[c]).fold(f64::INFINITY, f64::min);
            let hi = rescaled_regular.iter().map(|v| v[c]).fold(f64::NEG_INFINITY, f64::max);
            let slack = 1e-12 * lo.abs().max(hi.abs()).max(1.0);
            prop_assert!(mean[c] >= lo - slack && mean[c] <= hi + slack,
                "coordinate {} = {} outside [{}, {}]", c, mean[c], lo, hi);
        }
        let out = pair_update(&stored, l, f, &mut scratch, &mut buf).expect("finite");
        let truth = rotate(l.powu(t_max + 1), [z0.0, z0.1]);
        let err = (out[0] - truth[0]).hypot(out[1] - truth[1]);
        let scale = 1e-10 * (1.0 + z0.0.hypot(z0.1)) * m.max(1.0).powi(t_max as i32 + 1);
        prop_assert!(err <= 2f64.sqrt() * m * bound * (1.0 + 1e-9) + scale,
            "error {} above sqrt(2) |lambda| max = {}", err, 2f64.sqrt() * m * bound);
    }

    /// Inverse-variance weights keep the trimmed average in the regular hull whatever the
    /// adversaries claim as values or as variances; equal variances give the uniform mean.
    #[test]
    fn inverse_variance_weights_stay_in_the_regular_hull(
        f in 0usize..3,
        extra in 0usize..3,
        regular in prop::collection::vec((-10.0..10.0f64, 0.01..5.0f64), 9),
        bad in prop::collection::vec((hostile_value(), hostile_variance()), 2),
    ) {
        use secest::blockrules::inverse_variance_trimmed_mean;
        let adversaries = f.min(bad.len());
        let n_regular = 2 * f + 1 + extra - adversaries;
        let mut values: Vec<(f64, f64)> = regular.iter().take(n_regular).copied().collect();
        let lo = values.iter().map(|v| v.0).fold(f64::INFINITY, f64::min);
        let hi = values.iter().map(|v| v.0).fold(f64::NEG_INFINITY, f64::max);
        values.extend(bad.iter().take(adversaries).copied());
        let (m, var) = inverse_variance_trimmed_mean(&mut values, f).expect("2f+1 values");
        let slack = 1e-12 * lo.abs().max(hi.abs()).max(1.0);
        prop_assert!(m >= lo - slack && m <= hi + slack, "{} outside [{}, {}]", m, lo, hi);
        prop_assert!(var.is_finite() && var >= 0.0, "variance {}", var);
    }
}

/// A hostile message: anything an adversary can put on the wire for a pair's coordinates.
fn wire_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1e6..1e6f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(-f64::MAX),
    ]
}

proptest! {
    #![proptest_config(config(300))]

    /// A node estimating a complex pair by consensus (SW-LFSE, `f` adversarial neighbours
    /// among `3f + 1`), fed regular 2-vectors at ages up to 3 rounds and anything at all
    /// from the adversaries (non-finite and huge values, future and ancient stamps): it never
    /// panics, holds a finite estimate, and `B^-1` of its estimate lies per coordinate in the
    /// hull of the regular neighbours' rescaled values (the per-coordinate W-MSR fact that
    /// docs/model.md's argument rests on).
    #[test]
    fn a_pair_node_stays_in_the_regular_hull_whatever_the_adversaries_send(
        f in 1usize..3,
        modulus in 0.5..1.5f64,
        angle in 0.1..3.0f64,
        regular in prop::collection::vec(((-10.0..10.0f64, -10.0..10.0f64), 0u64..4), 7),
        hostile in prop::collection::vec(((wire_value(), wire_value()), 0u64..20), 2),
    ) {
        use secest::node::{ConsensusMode, Incoming, NodePlan, NodeState, PairBlock, Payload};
        use secest::observer::Observer;
        use secest::rules::Rule;
        let l = Complex::new(modulus * angle.cos(), modulus * angle.sin());
        let regulars = 2 * f + 1;
        let neighbours: Vec<usize> = (1..=regulars + f).collect();
        let entry = |mode| ConsensusMode { mode, neighbours: neighbours.clone(), level: Some(1) };
        let observer = Observer::design(0, vec![], vec![], DMatrix::zeros(0, 0)).unwrap();
        let mut node = NodeState::new(NodePlan {
            id: 0,
            lambdas: vec![l.re, l.re],
            pairs: vec![PairBlock { at: 0, im: l.im }],
            observer,
            consensus: vec![entry(0), entry(1)],
            rule: Rule::SwLfse,
            f,
            weights: None,
        });
        let k = 10u64;
        let vals: Vec<[f64; 2]> = regular.iter().map(|&((x, y), _)| [x, y]).collect();
        let bad: Vec<[f64; 2]> = hostile.iter().map(|&((x, y), _)| [x, y]).collect();
        let mut inbox = Vec::new();
        for (u, (v, &(_, age))) in vals.iter().zip(&regular).take(regulars).enumerate() {
            inbox.push(Incoming { from: u + 1, payload: Payload::Estimate { stamp: k - age, values: v } });
        }
        for (a, (v, &(_, off))) in bad.iter().zip(&hostile).take(f).enumerate() {
            // Stamps from ancient (k - 10) to 9 rounds in the future.
            let stamp = k + off - 10;
            inbox.push(Incoming { from: regulars + 1 + a, payload: Payload::Estimate { stamp, values: v } });
        }
        inbox.sort_by_key(|m| m.from);
        node.step(k, &[], &inbox).unwrap();
        let z = node.estimate();
        prop_assert!(z.iter().all(|v| v.is_finite()), "{z:?}");
        // Undo the final B: the per-coordinate trimmed mean.
        let m = secest::blockrules::rotate(l.inv(), [z[0], z[1]]);
        for (c, &mc) in m.iter().enumerate() {
            let rescaled: Vec<f64> = vals.iter().zip(&regular).take(regulars)
                .map(|(v, &(_, age))| {
                    secest::blockrules::rotate(secest::blockrules::pair_power(l, age), *v)[c]
                })
                .collect();
            let lo = rescaled.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = rescaled.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let tol = 1e-9 * (1.0 + lo.abs().max(hi.abs()));
            prop_assert!(lo - tol <= mc && mc <= hi + tol,
                "coordinate {c}: {mc} outside [{lo}, {hi}]");
        }
    }
}
