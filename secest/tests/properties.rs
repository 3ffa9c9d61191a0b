//! Property tests of what the theory promises. The runner is deterministic (fixed seed) so
//! CI sees the same cases every time; failures are not persisted to files.

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use secest::channel::ChannelModel;
use secest::design::{is_r_reachable, Medag};
use secest::graph::Graph;
use secest::model::{modal_decomposition, System};
use secest::nalgebra::{DMatrix, DVector};
use secest::node::{ConsensusMode, Incoming, NodePlan, NodeState, Payload};
use secest::observer::{spectral_radius, Observer};
use secest::rules::Rule;
use secest::sim::{simulate, Design, Scenario};
use secest::theory::{binomial, pbar};
use secest::trace::ErrorTrace;

fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0x5EC_E57),
        failure_persistence: None,
        ..Config::default()
    }
}

/// Anything an adversary can put in a value slot.
fn hostile_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::MAX),
        Just(-f64::MAX),
        Just(1e300),
        Just(0.0),
        -1e6..1e6f64,
    ]
}

#[derive(Clone, Debug)]
enum Hostile {
    Value {
        stamp_back: u64,
        future: bool,
        value: f64,
    },
    Garbage,
    Silent,
}

fn hostile() -> impl Strategy<Value = Hostile> {
    prop_oneof![
        (0..50u64, any::<bool>(), hostile_value()).prop_map(|(stamp_back, future, value)| {
            Hostile::Value {
                stamp_back,
                future,
                value,
            }
        }),
        Just(Hostile::Garbage),
        Just(Hostile::Silent),
    ]
}

fn consensus_node(neighbours: usize, rule: Rule, f: usize, lambda: f64) -> NodeState {
    let observer = Observer::design(1000, vec![], vec![], DMatrix::zeros(0, 0)).unwrap();
    NodeState::new(NodePlan {
        id: 1000,
        lambdas: vec![lambda],
        pairs: Vec::new(),
        observer,
        consensus: vec![ConsensusMode {
            mode: 0,
            neighbours: (0..neighbours).collect(),
            level: Some(1),
        }],
        rule,
        f,
        weights: None,
    })
}

proptest! {
    #![proptest_config(config(512))]

    /// The trimmed (and median) update stays in lambda times the convex hull of the regular
    /// neighbours' values, whatever up to f adversarial neighbours send.
    #[test]
    fn trimmed_update_stays_in_the_regular_hull(
        f in 0usize..4,
        extra in 1usize..5,
        lambda in prop_oneof![1.0..2.5f64, -2.5..-1.0f64],
        regular_vals in proptest::collection::vec(-1e3..1e3f64, 16),
        attacks in proptest::collection::vec(hostile(), 4),
        bad_positions in proptest::collection::vec(any::<proptest::sample::Index>(), 4),
        median in any::<bool>(),
        k in 50u64..100,
    ) {
        let total = 2 * f + extra;
        let rule = if median { Rule::Median } else { Rule::SwLfse };
        let mut node = consensus_node(total, rule, f, lambda);
        let mut bad = vec![false; total];
        for idx in bad_positions.iter().take(f) {
            bad[idx.index(total)] = true;
        }
        let mut storage: Vec<[f64; 1]> = Vec::new();
        let mut meta = Vec::new();
        let mut regular = Vec::new();
        for i in 0..total {
            if bad[i] {
                match &attacks[i % attacks.len()] {
                    Hostile::Value { stamp_back, future, value } => {
                        let stamp = if *future { k + 1 + stamp_back } else { k - stamp_back };
                        storage.push([*value]);
                        meta.push((i, Some(stamp)));
                    }
                    Hostile::Garbage => meta.push((i, None)),
                    Hostile::Silent => {}
                }
            } else {
                storage.push([regular_vals[i % regular_vals.len()]]);
                meta.push((i, Some(k)));
                regular.push(regular_vals[i % regular_vals.len()]);
            }
        }
        let mut inbox = Vec::new();
        let mut s = 0;
        for (from, stamp) in &meta {
            match stamp {
                Some(stamp) => {
                    inbox.push(Incoming { from: *from, payload: Payload::Estimate { stamp: *stamp, values: &storage[s] } });
                    s += 1;
                }
                None => inbox.push(Incoming { from: *from, payload: Payload::Undecodable }),
            }
        }
        node.step(k, &[], &inbox).unwrap();
        let out = node.estimate()[0] / lambda;
        let lo = regular.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = regular.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let tol = 1e-9 * hi.abs().max(lo.abs()).max(1.0);
        prop_assert!(out.is_finite());
        prop_assert!(out >= lo - tol && out <= hi + tol, "out {out} outside [{lo}, {hi}] (f = {f}, n = {total})");
    }

    /// The MEDAG verdict agrees with the definition of strong r-robustness, checked by
    /// brute force over every subset, and a reported witness really is not r-reachable.
    #[test]
    fn robustness_verdict_matches_brute_force(
        n in 2usize..8,
        adj in proptest::collection::vec(any::<bool>(), 64),
        src in proptest::collection::vec(any::<bool>(), 8),
        r in 1usize..5,
    ) {
        let edges: Vec<(usize, usize)> = (0..n)
            .flat_map(|a| (0..n).map(move |b| (a, b)))
            .filter(|&(a, b)| a != b && adj[a * 8 + b])
            .collect();
        let g = Graph::from_edges(n, &edges).unwrap();
        let sources: Vec<usize> = (0..n).filter(|&i| src[i]).collect();
        let m = Medag::build(&g, 0, &sources, r);
        let others: Vec<usize> = (0..n).filter(|i| !src[*i]).collect();
        let mut brute = true;
        for mask in 1u32..(1 << others.len()) {
            let mut set = vec![false; n];
            for (b, &i) in others.iter().enumerate() {
                if mask & (1 << b) != 0 {
                    set[i] = true;
                }
            }
            if !is_r_reachable(&g, &set, r) {
                brute = false;
                break;
            }
        }
        prop_assert_eq!(m.is_robust(), brute);
        if !m.witness.is_empty() {
            let mut set = vec![false; n];
            for &w in &m.witness { set[w] = true; }
            prop_assert!(!is_r_reachable(&g, &set, r));
            prop_assert!(m.witness.iter().all(|w| !src[*w]));
        }
        // MEDAG properties: enough neighbours, all at strictly lower levels.
        for i in 0..n {
            if let Some(q) = m.level[i] {
                if q > 0 {
                    prop_assert!(m.neighbours[i].len() >= r);
                    for &l in &m.neighbours[i] {
                        prop_assert!(m.level[l].is_some_and(|ql| ql < q));
                        prop_assert!(g.has_edge(l, i));
                    }
                }
            }
        }
    }

    /// Observer gains are Schur stable for any detectable pair.
    #[test]
    fn observer_gains_are_schur_stable(
        eigs in proptest::collection::btree_set(-30i32..30, 1..5),
        c in proptest::collection::vec(prop_oneof![-2.0..-0.1f64, 0.1..2.0f64], 10),
        rows in 1usize..3,
    ) {
        let lambdas: Vec<f64> = eigs.iter().map(|&e| e as f64 / 10.0).collect();
        let d = lambdas.len();
        let cbar = DMatrix::from_fn(rows, d, |r, col| c[(r * d + col) % c.len()]);
        let o = Observer::design(0, (0..d).collect(), lambdas, cbar).unwrap();
        prop_assert!(o.spectral_radius < 1.0);
        prop_assert!((spectral_radius(&o.closed_loop()) - o.spectral_radius).abs() < 1e-9);
    }

    /// pbar is eq. (prob) of the paper, term by term, and monotone as the remark says.
    #[test]
    fn pbar_is_the_papers_formula(p in 0.0..1.0f64, f in 0u64..5, m in 1u64..9) {
        let top = (m.max(1) - 1) * f + 1;
        let mut sum = 0.0;
        let mut l = 2 * f + 1;
        while l <= top {
            sum += binomial(top, l) * (1.0 - p).powi(l as i32) * p.powi(((m.max(1) - 1) * f + 1 - l) as i32);
            l += 1;
        }
        let paper = 1.0 - sum;
        prop_assert!((pbar(p, f, m) - paper).abs() < 1e-12, "{} vs {}", pbar(p, f, m), paper);
        prop_assert!(pbar((p + 0.05).min(1.0), f, m) >= pbar(p, f, m) - 1e-12);
        prop_assert!(pbar(p, f, m + 1) <= pbar(p, f, m) + 1e-12);
    }

    /// The modal decomposition recovers the eigenvalues and diagonalises A.
    #[test]
    fn modal_decomposition_diagonalises(
        eigs in proptest::collection::btree_set(-20i32..20, 1..5),
        u in proptest::collection::vec(-1.0..1.0f64, 16),
    ) {
        let lambdas: Vec<f64> = eigs.iter().map(|&e| e as f64 / 8.0).collect();
        let n = lambdas.len();
        let mut um = DMatrix::from_fn(n, n, |r, c| u[r * 4 + c]);
        um += DMatrix::identity(n, n) * 2.5; // keep it well conditioned
        let a = &um * DMatrix::from_diagonal(&DVector::from_vec(lambdas.clone())) * um.clone().try_inverse().unwrap();
        let modal = modal_decomposition(&a).unwrap();
        let mut want = lambdas.clone();
        want.sort_by(|x, y| y.abs().total_cmp(&x.abs()).then(y.total_cmp(x)));
        // Exact inputs: ties in |lambda| are exact here, so this is the documented order.
        for (g, w) in modal.lambdas.iter().zip(&want) {
            prop_assert!((g - w).abs() < 1e-8, "{:?} vs {:?}", modal.lambdas, want);
        }
        let d = &modal.v * &a * &modal.v_inv;
        for r in 0..n {
            for c in 0..n {
                let target = if r == c { modal.lambdas[r] } else { 0.0 };
                prop_assert!((d[(r, c)] - target).abs() < 1e-7);
            }
        }
        // Same input, same bits.
        let again = modal_decomposition(&a).unwrap();
        prop_assert_eq!(again.v.as_slice(), modal.v.as_slice());
        let sys = System::new(a, vec![], DVector::zeros(n)).unwrap();
        prop_assert_eq!(sys.lambdas(), &modal.lambdas[..]);
    }

    /// A marginal mode (lambda = +-1) of `A = T diag(...) T^-1`, with a random well-conditioned
    /// `T`, is classified as marginal and in `Lambda_U` whatever rounding the decomposition
    /// adds (it comes out as 0.9999999999999999 or 1.0000000000000002 as often as 1), and the
    /// nodes that cannot see it estimate it by consensus and converge.
    #[test]
    fn marginal_modes_are_classified_and_estimated(
        sign in prop_oneof![Just(1.0f64), Just(-1.0f64)],
        others in proptest::collection::btree_set(
            // (None faster than 10/8: at 120 rounds the rounding of 13/8 or -12/8 in node 0's
            // innovations (1e8 on a mode of size 1) swamps the marginal mode, which then
            // cannot be judged; the verdict says so and does not call it converged.)
            prop_oneof![Just(-10i32), Just(-6), Just(-3), Just(2), Just(4), Just(7), Just(9), Just(10)],
            0..3,
        ),
        u in proptest::collection::vec(-1.0..1.0f64, 16),
    ) {
        let mut lambdas = vec![sign];
        lambdas.extend(others.iter().map(|&e| e as f64 / 8.0));
        let n = lambdas.len();
        let mut t = DMatrix::from_fn(n, n, |r, c| u[r * 4 + c]);
        t += DMatrix::identity(n, n) * 2.5;
        let a = &t * DMatrix::from_diagonal(&DVector::from_vec(lambdas.clone()))
            * t.clone().try_inverse().unwrap();
        // Node 0 measures the whole state; nodes 1 and 2 measure nothing.
        let c = vec![DMatrix::identity(n, n), DMatrix::zeros(0, n), DMatrix::zeros(0, n)];
        let system = System::new(a, c, DVector::from_element(n, 1.0)).unwrap();
        let modal = system.modal().clone();
        for (j, l) in modal.lambdas.iter().enumerate() {
            let truth = lambdas.iter().copied().min_by(|x, y| (x - l).abs().total_cmp(&(y - l).abs())).unwrap();
            prop_assert!((truth - l).abs() < 1e-8, "{:?} vs {:?}", modal.lambdas, lambdas);
            prop_assert_eq!(modal.in_lambda_u(j), truth.abs() >= 1.0, "mode {} = {}", j, l);
            prop_assert_eq!(modal.is_marginal(j), truth.abs() == 1.0, "mode {} = {}", j, l);
        }
        let marginal = (0..n).find(|&j| modal.is_marginal(j)).unwrap();
        let sc = Scenario {
            name: "marginal".into(),
            system,
            graph: Graph::complete(3).unwrap(),
            f: 0,
            rule: Rule::SwLfse,
            m: 2,
            channel: ChannelModel::Perfect,
            adversaries: vec![],
            rounds: 120,
            seed: 1,
            allow_non_f_local: false,
            tolerance: 1e-6,
            observer: Default::default(),
            weights: Default::default(),
        };
        let design = Design::new(&sc).unwrap();
        prop_assert!(design.analysis.omega_u.contains(&marginal));
        for i in [1, 2] {
            prop_assert!(design.plans[i].consensus.iter().any(|c| c.mode == marginal));
        }
        let mut trace = ErrorTrace::new(&sc, &design);
        simulate(&sc, &design, &mut trace).unwrap();
        let v = trace.verdict(&design.regular, sc.tolerance);
        prop_assert!(v.converged, "{:?} with eigenvalues {:?}", v, lambdas);
    }
}

/// The memory a trace keeps grows by exactly `bytes_per_round` a round (what the
/// orchestrator's up-front memory check relies on), with and without the estimates.
#[test]
fn a_trace_keeps_bytes_per_round_a_round() {
    let a = DMatrix::from_row_slice(2, 2, &[1.1, 0.2, 0.0, 0.5]);
    let c = vec![
        DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        DMatrix::zeros(0, 2),
        DMatrix::zeros(0, 2),
        DMatrix::zeros(0, 2),
    ];
    let system = System::new(a, c, DVector::from_vec(vec![1.0, -1.0])).unwrap();
    let sc = Scenario {
        name: "memory".into(),
        system,
        graph: Graph::complete(4).unwrap(),
        f: 0,
        rule: Rule::SwLfse,
        m: 2,
        channel: ChannelModel::Perfect,
        adversaries: vec![],
        rounds: 37,
        seed: 1,
        allow_non_f_local: false,
        tolerance: 1e-6,
        observer: Default::default(),
        weights: Default::default(),
    };
    let design = Design::new(&sc).unwrap();
    for estimates in [false, true] {
        let mut trace = ErrorTrace::new(&sc, &design);
        if estimates {
            trace = trace.keep_estimates();
        }
        simulate(&sc, &design, &mut trace).unwrap();
        assert_eq!(
            trace.recorded_bytes(),
            37 * ErrorTrace::bytes_per_round(4, 2, estimates),
            "estimates: {estimates}"
        );
    }
}
