//! A scenario built in code is checked as a scenario file is: `Design::new` refuses what
//! the parser refuses (a library user's `p = 1.5`, a NaN tolerance, a NaN bias, `f` over the
//! nodes, `m = usize::MAX`, `T = 10^6`, negative observer weights ran and gave a verdict).

use secest::adversary::Strategy;
use secest::channel::ChannelModel;
use secest::graph::Graph;
use secest::model::System;
use secest::nalgebra::{DMatrix, DVector};
use secest::rules::Rule;
use secest::sim::{Design, DesignError, ObserverWeights, Scenario};

fn scenario() -> Scenario {
    let nodes = 8;
    let a = DMatrix::from_row_slice(2, 2, &[1.1, 0.0, 0.0, 0.5]);
    let c = (0..nodes)
        .map(|i| {
            if i < 4 {
                DMatrix::from_row_slice(1, 2, &[1.0, 1.0])
            } else {
                DMatrix::zeros(0, 2)
            }
        })
        .collect();
    Scenario {
        name: "checks".into(),
        system: System::new(a, c, DVector::from_vec(vec![1.0, -1.0])).expect("system"),
        graph: Graph::complete(nodes).expect("graph"),
        f: 1,
        rule: Rule::SwLfse,
        m: 2,
        channel: ChannelModel::Erasure { p: 0.2 },
        adversaries: vec![(5, Strategy::Bias { offset: 1.0 })],
        rounds: 50,
        seed: 1,
        allow_non_f_local: false,
        tolerance: 1e-6,
        observer: Default::default(),
        weights: Default::default(),
    }
}

#[test]
fn a_scenario_built_in_code_is_checked_as_a_file_is() {
    Design::new(&scenario()).expect("the base scenario is valid");
    type Edit = fn(&mut Scenario);
    let cases: Vec<(&str, Edit)> = vec![
        (
            "probability",
            (|s| s.channel = ChannelModel::Erasure { p: 1.5 }),
        ),
        (
            "probability",
            (|s| s.channel = ChannelModel::Erasure { p: f64::NAN }),
        ),
        ("tolerance", (|s| s.tolerance = -1.0)),
        ("tolerance", (|s| s.tolerance = f64::NAN)),
        ("tolerance", (|s| s.tolerance = 1.0)),
        (
            "finite",
            (|s| s.adversaries[0].1 = Strategy::Bias { offset: f64::NAN }),
        ),
        ("only 8 nodes", (|s| s.f = 100)),
        ("at most 10000", (|s| s.m = usize::MAX)),
        (
            "at most 10000",
            (|s| s.channel = ChannelModel::Delay { t: 1_000_000 }),
        ),
        (
            "observer weights",
            (|s| s.observer = ObserverWeights::Scalar { q: -1.0, r: 0.0 }),
        ),
    ];
    for (says, edit) in cases {
        let mut s = scenario();
        edit(&mut s);
        match Design::new(&s) {
            Err(e @ DesignError::Parameter(_)) => {
                assert!(e.to_string().contains(says), "{says}: {e}")
            }
            other => panic!("{says}: {:?}", other.map(|_| "a design")),
        }
    }
}
