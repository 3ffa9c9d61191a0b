//! Helpers for the scenario-level tests: load an embedded config, run it in-process, and
//! read the outcome.

use secest::sim::{simulate, Design, Outcome, Scenario};
use secest::trace::ErrorTrace;

/// An embedded scenario from `configs/`.
pub fn config(name: &str) -> Scenario {
    let text = scenario::embedded(name).unwrap_or_else(|| panic!("no embedded config {name}"));
    scenario::parse(text, name)
        .unwrap_or_else(|e| panic!("{e}"))
        .scenario
}

/// A finished in-process run.
pub struct Run {
    pub scenario: Scenario,
    pub design: Design,
    pub trace: ErrorTrace,
    pub outcome: Outcome,
}

impl Run {
    /// Final relative errors of the regular nodes, as `(node, error)`.
    pub fn final_regular_errors(&self) -> Vec<(usize, f64)> {
        let (_, rel) = self.trace.final_errors();
        (0..rel.len())
            .filter(|&i| self.design.regular[i])
            .map(|i| (i, rel[i]))
            .collect()
    }

    /// Every regular node's final relative error is below the scenario's tolerance.
    pub fn converged(&self) -> bool {
        self.final_regular_errors()
            .iter()
            .all(|(_, e)| *e < self.scenario.tolerance)
    }

    pub fn worst(&self) -> (usize, f64) {
        self.final_regular_errors()
            .into_iter()
            .fold(
                (usize::MAX, 0.0),
                |acc, (i, e)| if e >= acc.1 { (i, e) } else { acc },
            )
    }

    pub fn digest(&self) -> String {
        self.trace.digest.hex()
    }
}

/// Every compromised node is in some regular node's MEDAG neighbour set: otherwise an
/// attack could not reach anyone and a "converges despite" test would prove nothing.
pub fn assert_adversaries_reach_someone(run: &Run) {
    for (a, strategy) in &run.scenario.adversaries {
        let heard = run.design.plans.iter().enumerate().any(|(i, p)| {
            run.design.regular[i] && p.consensus.iter().any(|c| c.neighbours.contains(a))
        });
        assert!(
            heard,
            "{}: adversary {a} ({strategy}) is no regular node's MEDAG neighbour",
            run.scenario.name
        );
    }
}

pub fn run(scenario: Scenario) -> Run {
    let design = Design::new(&scenario).unwrap_or_else(|e| panic!("{}: {e}", scenario.name));
    let mut trace = ErrorTrace::new(scenario.system.modal().clone(), scenario.graph.len());
    let outcome = simulate(&scenario, &design, &mut trace)
        .unwrap_or_else(|e| panic!("{}: {e}", scenario.name));
    Run {
        scenario,
        design,
        trace,
        outcome,
    }
}
