//! Embedding the simulator in one's own program: a scenario from the embedded configs, an
//! adversary strategy of one's own, and a sink that watches every round.
//!
//! ```sh
//! cargo run --release -p secest-examples --example custom_sink
//! ```
//!
//! The adversary ("lurker") behaves honestly until the recipient's regular MEDAG neighbours
//! are mostly cut off by the channel, then sends a value far off: the kind of attack a
//! researcher might want to try without touching the library. The sink records, per round,
//! the largest relative modal error over the regular nodes (the measure `converged` is
//! judged on) and prints a few rounds of it. SW-LFSE filters the attack out; the plain mean
//! is pulled far off whenever the lurker strikes (and recovers in between, so look at the
//! largest error over the second half, not only at the last round). Last, SW-LFSE's run is
//! held against Theorem 1's rate bound (`ErrorTrace::theorem1_check`).

use secest::adversary::{Custom, CustomContext, CustomStrategy, Forged, Strategy};
use secest::rules::Rule;
use secest::sim::{simulate, Design, RoundView, Sink};
use secest::trace::{mode_scale, ErrorTrace, RoundingFloors};

/// Honest, except on rounds when at most one of the recipient's regular MEDAG neighbours
/// gets its message through; then `z_j + offset max(|z_j|, 1)` on every consensus mode.
#[derive(Debug)]
struct Lurker {
    offset: f64,
}

impl CustomStrategy for Lurker {
    fn describe(&self) -> String {
        format!("lurker, offset {}", self.offset)
    }

    fn message(&self, ctx: &CustomContext<'_>) -> Option<Forged> {
        let k = ctx.view.round;
        let mut values = ctx.honest.to_vec();
        if let Some(plan) = ctx.view.plans.get(ctx.to) {
            for cm in &plan.consensus {
                let up = cm
                    .neighbours
                    .iter()
                    .filter(|&&l| ctx.view.regular.get(l).copied().unwrap_or(false))
                    .filter(|&&l| ctx.channel.decide(ctx.seed, l, ctx.to, k).on_time())
                    .count();
                if up <= 1 {
                    let z = ctx.view.z[cm.mode];
                    values[cm.mode] = z + self.offset * z.abs().max(1.0);
                }
            }
        }
        Some(Forged::Estimate { stamp: k, values })
    }
}

/// The largest relative modal error over the regular nodes, per round.
struct WorstError {
    floors: RoundingFloors,
    tolerance: f64,
    per_round: Vec<f64>,
}

impl Sink for WorstError {
    fn round(&mut self, view: &RoundView<'_>) {
        let n = view.z.len();
        // Judged as `ErrorTrace` judges: the floor no larger than the observers' errors show.
        let errors: Vec<f64> = view
            .estimates
            .chunks_exact(n.max(1))
            .flat_map(|zhat| zhat.iter().zip(view.z).map(|(zh, z)| zh - z))
            .collect();
        let floors = self.floors.observed(view.x, view.z, &errors);
        let mut worst = 0.0_f64;
        for (i, _) in view.regular.iter().enumerate().filter(|(_, r)| **r) {
            let zhat = &view.estimates[i * n..(i + 1) * n];
            for ((zh, &z), &floor) in zhat.iter().zip(view.z).zip(&floors) {
                let e = (zh - z).abs();
                worst = worst.max(e / mode_scale(z, floor, self.tolerance));
            }
        }
        self.per_round.push(worst);
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let text = scenario::embedded("quickstart").ok_or("no embedded quickstart")?;
    let mut sc = scenario::parse(text, "quickstart")?.scenario;
    // Replace the two-faced adversary of node 3 by the lurker.
    sc.adversaries = vec![(3, Strategy::Custom(Custom::new(Lurker { offset: 50.0 })))];
    for rule in [Rule::SwLfse, Rule::Mean] {
        sc.rule = rule;
        let design = Design::new(&sc)?;
        let mut sink = WorstError {
            floors: RoundingFloors::new(sc.system.modal()).with_observers(&design),
            tolerance: sc.tolerance,
            per_round: Vec::new(),
        };
        // Two sinks at once: ours, and the library's own trace for the verdict.
        let mut trace = ErrorTrace::new(&sc, &design);
        simulate(&sc, &design, &mut (&mut sink, &mut trace))?;
        let verdict = trace.verdict(&design.regular, sc.tolerance);
        let late = sink.per_round[150..].iter().fold(0.0_f64, |a, &b| a.max(b));
        println!(
            "{rule}: worst relative modal error at rounds 0, 50, 100: {:.2e} {:.2e} {:.2e}; largest over rounds 150..299: {late:.2e}; converged at the end: {}",
            sink.per_round[0], sink.per_round[50], sink.per_round[100], verdict.converged
        );
        // The sink and the library agree on the last round.
        let last = *sink.per_round.last().ok_or("no rounds")?;
        assert!((last - verdict.max_mode_error).abs() <= 1e-12 * last.max(1.0));
        // Theorem 1's rate bound against this run (SW-LFSE over a windowed channel; the
        // orchestrator also asks for check's guarantee, which quickstart meets), with the
        // constants estimated from it: the adversary of our own cannot push an estimate over.
        if let (Rule::SwLfse, Some(t)) = (rule, sc.channel.window_guarantee()) {
            let constants = trace.theorem1(&design, sc.f as u64, t);
            let checks = trace.theorem1_check(&design, &constants, &design.regular);
            let checked: u64 = checks.iter().map(|c| c.checked).sum();
            let above: u64 = checks.iter().map(|c| c.violations).sum();
            println!(
                "{rule}: Theorem 1, {checked} (node, mode, round) triples compared with the bound of their MEDAG level, {above} above it"
            );
        }
    }
    Ok(())
}
