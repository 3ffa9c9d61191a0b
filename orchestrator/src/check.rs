//! `orchestrator check`: the design-phase analysis and the guarantee verdict.

use anyhow::{Context, Result};
use scenario::Loaded;
use secest::sim::Design;
use serde::Serialize;
use std::fmt::Write as _;

#[derive(Serialize)]
pub struct Report {
    pub scenario: String,
    pub source: String,
    pub nodes: usize,
    pub edges: usize,
    pub state_dim: usize,
    pub spectral_radius: f64,
    pub f: usize,
    pub rule: String,
    /// `"uniform"` or `"inverse-variance"` (SW-LFSE's weights after trimming).
    pub weights: &'static str,
    pub m: usize,
    pub threshold: usize,
    pub channel: String,
    pub modes: Vec<ModeReport>,
    pub observers: ObserverReport,
    pub adversaries: AdversaryReport,
    /// The Theorem 2 numbers, for the erasure algorithm or an erasure channel.
    pub mss: Option<MssReport>,
    pub guarantee: Guarantee,
    /// What recording the scenario's rounds keeps in memory (`simulate`, `run`).
    pub memory: MemoryReport,
    /// A noisy plant: what the theory says about the steady-state MSE (`secest::msetheory`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseTheoryReport>,
}

/// Per mode, what the theory says about a noisy plant's steady-state MSE: the range of the
/// local observers' exact predictions, and of the consensus bounds, over regular nodes.
#[derive(Serialize)]
pub struct NoiseTheoryReport {
    pub modes: Vec<NoiseModeTheory>,
    /// Why the theory says nothing for some regular (node, mode) pairs.
    pub reasons: Vec<String>,
}

#[derive(Serialize)]
pub struct NoiseModeTheory {
    pub mode: usize,
    /// (nodes, smallest, largest) of the exact predictions.
    pub exact: Option<(usize, f64, f64)>,
    /// (nodes, smallest, largest) of the bounds.
    pub bound: Option<(usize, f64, f64)>,
    /// Regular nodes without a statement.
    pub none: usize,
}

fn noise_theory(sc: &secest::sim::Scenario, design: &Design) -> Option<NoiseTheoryReport> {
    use secest::msetheory::MseTheory;
    let t = secest::msetheory::steady_mse_theory(sc, design)?;
    let n = sc.system.dim();
    let mut reasons: Vec<String> = Vec::new();
    let range = |v: &[f64]| -> Option<(usize, f64, f64)> {
        (!v.is_empty()).then(|| {
            (
                v.len(),
                v.iter().copied().fold(f64::INFINITY, f64::min),
                v.iter().copied().fold(0.0, f64::max),
            )
        })
    };
    let modes = (0..n)
        .map(|j| {
            let (mut exact, mut bound, mut none) = (Vec::new(), Vec::new(), 0);
            for i in (0..sc.graph.len()).filter(|&i| design.regular[i]) {
                match &t[i][j] {
                    MseTheory::Exact(v) => exact.push(*v),
                    MseTheory::Bound(v) => bound.push(*v),
                    MseTheory::None(why) => {
                        none += 1;
                        if !reasons.contains(why) {
                            reasons.push(why.clone());
                        }
                    }
                }
            }
            NoiseModeTheory {
                mode: j,
                exact: range(&exact),
                bound: range(&bound),
                none,
            }
        })
        .collect();
    Some(NoiseTheoryReport { modes, reasons })
}

#[derive(Serialize)]
pub struct MemoryReport {
    pub rounds: u64,
    /// The trace's memory (bounded: about 1000 kept rounds whatever the length).
    pub bytes: u64,
    /// The files written, at least and at most about: the rows (`trajectory.csv`,
    /// `modes.csv`; row lengths vary with the numbers) and the files written once.
    pub disk_bytes_low: u64,
    pub disk_bytes: u64,
    /// With `--estimates` (`state.csv`, `estimates.csv` too).
    pub disk_bytes_with_estimates: u64,
    /// Of `disk_bytes`, the files written once whatever the rounds, at most about: the
    /// per-link counts of `summary.json` and the graph (`graph.dot`), large for dense graphs.
    pub once_bytes: u64,
}

#[derive(Serialize)]
pub struct ModeReport {
    pub mode: usize,
    /// `lambda_j`; for a complex pair its real part (the block's diagonal entry).
    pub lambda: f64,
    /// For a complex pair `lambda ± im i`: `im > 0` (`None` for a real mode).
    pub im: Option<f64>,
    /// `|lambda|`, the mode's growth per round (Theorem 2's `rho` for its block).
    pub abs: f64,
    /// For a complex pair: the other coordinate of its 2x2 block.
    pub pair_with: Option<usize>,
    /// `"stable"`, `"marginal"` or `"unstable"`.
    pub kind: &'static str,
    pub sources: Vec<usize>,
    /// Whether some node cannot detect it (`Omega_U`).
    pub in_omega_u: bool,
    /// The MEDAG of a mode in `Omega_U`.
    pub medag: Option<MedagReport>,
}

impl ModeReport {
    /// `lambda = 1.200000`, or for a complex pair
    /// `lambda = 0.909327 ± 0.525000i (|lambda| = 1.050000 at 30.00 degrees; one 2x2 block with mode 1)`.
    pub fn lambda_text(&self) -> String {
        match (self.im, self.pair_with) {
            (Some(im), Some(other)) => format!(
                "lambda = {:.6} ± {:.6}i (|lambda| = {:.6} at {:.2} degrees; one 2x2 block with mode {other})",
                self.lambda,
                im,
                self.abs,
                im.atan2(self.lambda).to_degrees()
            ),
            _ => format!("lambda = {:.6}", self.lambda),
        }
    }
}

#[derive(Serialize)]
pub struct MedagReport {
    pub threshold: usize,
    pub strongly_robust: bool,
    /// Nodes the design could not place: a set that is not threshold-reachable.
    pub witness: Vec<usize>,
    /// `levels[q]`: the nodes of level `q` (0 = sources).
    pub levels: Vec<Vec<usize>>,
    /// `N_i^(j)` of every placed non-source node, as `[node, [neighbours]]`.
    pub neighbours: Vec<(usize, Vec<usize>)>,
}

#[derive(Serialize)]
pub struct ObserverReport {
    pub max_spectral_radius: f64,
    pub worst_node: usize,
    pub per_node: Vec<f64>,
}

#[derive(Serialize)]
pub struct AdversaryReport {
    pub nodes: Vec<usize>,
    pub strategies: Vec<String>,
    pub f_local: bool,
    /// Regular nodes with more than f compromised in-neighbours: `[node, [adversaries]]`.
    pub violations: Vec<(usize, Vec<usize>)>,
}

#[derive(Serialize)]
pub struct MssReport {
    pub rho: f64,
    pub p: f64,
    pub pbar: f64,
    pub rho2_pbar: f64,
    pub max_tolerable_p: Option<f64>,
    pub m_at_least_3: bool,
    /// `m >= 3`, or `f = 0` where Remark 8 does not need it.
    pub m_ok: bool,
    pub criterion_holds: bool,
}

/// The verdict lives beside the theory, so a library user gets the same one as the CLI.
pub use secest::verdict::Guarantee;

pub fn analyse(loaded: &Loaded) -> Result<Report> {
    let mut sc = loaded.scenario.clone();
    // The verdict reports f-locality instead of refusing.
    sc.allow_non_f_local = true;
    let design = Design::new(&sc).with_context(|| format!("{}: design phase", loaded.source))?;
    let lambdas = sc.system.lambdas();
    let an = &design.analysis;
    let modes: Vec<ModeReport> = (0..lambdas.len())
        .map(|j| {
            let l = lambdas[j];
            let modal = sc.system.modal();
            let kind = if modal.is_marginal(j) {
                "marginal"
            } else if modal.in_lambda_u(j) {
                "unstable"
            } else {
                "stable"
            };
            let medag = design.medag(j).map(|m| MedagReport {
                threshold: m.threshold,
                strongly_robust: m.is_robust(),
                witness: m.witness.clone(),
                levels: m.levels(),
                neighbours: (0..sc.graph.len())
                    .filter(|&i| m.level[i].is_some_and(|q| q > 0))
                    .map(|i| (i, m.neighbours[i].clone()))
                    .collect(),
            });
            let (im, pair_with) = match modal.block_of(j) {
                Some(&secest::realform::Block::Pair { at, im, .. }) => {
                    (Some(im), Some(if j == at { at + 1 } else { at }))
                }
                _ => (None, None),
            };
            ModeReport {
                mode: j,
                lambda: l,
                im,
                abs: modal.modulus(j),
                pair_with,
                kind,
                sources: if modal.in_lambda_u(j) {
                    an.sources[j].clone()
                } else {
                    (0..sc.graph.len()).collect()
                },
                in_omega_u: an.omega_u.contains(&j),
                medag,
            }
        })
        .collect();
    let radii: Vec<f64> = design
        .plans
        .iter()
        .map(|p| p.observer.spectral_radius)
        .collect();
    let (worst_node, max_rho) = radii.iter().copied().enumerate().fold(
        (0, 0.0_f64),
        |acc, (i, r)| if r > acc.1 { (i, r) } else { acc },
    );
    let violations: Vec<(usize, Vec<usize>)> = design
        .f_local_violations
        .iter()
        .map(|v| (v.node, v.compromised_neighbours.clone()))
        .collect();
    let adversaries = AdversaryReport {
        nodes: sc.adversary_ids(),
        strategies: sc.adversaries.iter().map(|(_, s)| s.to_string()).collect(),
        f_local: violations.is_empty(),
        violations,
    };
    let rho = sc.system.spectral_radius();
    let mss = secest::verdict::erasure_p(&sc)
        .zip(secest::verdict::mss(&sc))
        .map(|(p, v)| MssReport {
            rho,
            p,
            pbar: v.pbar,
            rho2_pbar: v.effective,
            max_tolerable_p: v.max_tolerable_p,
            m_at_least_3: sc.m >= 3,
            m_ok: v.m_ok,
            criterion_holds: v.criterion_ok,
        });
    let guarantee = secest::verdict::guarantee(&sc, &design);
    Ok(Report {
        scenario: sc.name.clone(),
        source: loaded.source.clone(),
        nodes: sc.graph.len(),
        edges: sc.graph.edge_count(),
        state_dim: sc.system.dim(),
        spectral_radius: rho,
        f: sc.f,
        rule: sc.rule.to_string(),
        weights: match sc.weights {
            secest::sim::TrimWeights::Uniform => "uniform",
            secest::sim::TrimWeights::InverseVariance => "inverse-variance",
        },
        m: sc.m,
        threshold: design.threshold,
        channel: sc.channel.to_string(),
        modes,
        observers: ObserverReport {
            max_spectral_radius: max_rho,
            worst_node,
            per_node: radii,
        },
        adversaries,
        mss,
        guarantee,
        memory: {
            let plain = crate::memory::Need::of(&sc, false);
            MemoryReport {
                rounds: plain.rounds,
                bytes: plain.bytes,
                disk_bytes_low: plain.disk_low(),
                disk_bytes: plain.disk(),
                disk_bytes_with_estimates: crate::memory::Need::of(&sc, true).disk(),
                once_bytes: plain.files,
            }
        },
        noise: noise_theory(&sc, &design),
    })
}

fn list(v: &[usize]) -> String {
    const SHOW: usize = 16;
    let mut s: Vec<String> = v.iter().take(SHOW).map(|x| x.to_string()).collect();
    if v.len() > SHOW {
        s.push(format!("... ({} in all)", v.len()));
    }
    format!("{{{}}}", s.join(", "))
}

impl Report {
    pub fn human(&self) -> String {
        let mut o = String::new();
        let _ = writeln!(o, "scenario {} ({})", self.scenario, self.source);
        let _ = writeln!(
            o,
            "  {} nodes, {} edges; state dimension {}, spectral radius {:.6}",
            self.nodes, self.edges, self.state_dim, self.spectral_radius
        );
        let _ = writeln!(
            o,
            "  rule {}, f = {}, m = {}: MEDAG threshold m f + 1 = {}; channel {}",
            self.rule, self.f, self.m, self.threshold, self.channel
        );
        if self.weights != "uniform" {
            let _ = writeln!(
                o,
                "  weights after trimming: {} (each neighbour's predicted steady-state MSE, from the design phase; docs/model.md, \"Weights other than uniform\")",
                self.weights
            );
        }
        let _ = writeln!(o, "modes");
        for m in &self.modes {
            match &m.medag {
                None if m.kind == "stable" => {
                    let _ = writeln!(
                        o,
                        "  mode {}: {} (stable): every node estimates it locally",
                        m.mode,
                        m.lambda_text()
                    );
                }
                None => {
                    let _ = writeln!(
                        o,
                        "  mode {}: {} ({}): detected by every node",
                        m.mode,
                        m.lambda_text(),
                        m.kind
                    );
                }
                Some(d) => {
                    let _ = writeln!(
                        o,
                        "  mode {}: {} ({}), sources S = {}",
                        m.mode,
                        m.lambda_text(),
                        m.kind,
                        list(&m.sources)
                    );
                    if d.strongly_robust {
                        let _ = writeln!(
                            o,
                            "    strongly {}-robust w.r.t. S: yes, MEDAG depth {}",
                            d.threshold,
                            d.levels.len() - 1
                        );
                    } else {
                        let _ = writeln!(
                            o,
                            "    strongly {}-robust w.r.t. S: NO; witness (not {}-reachable): {}",
                            d.threshold,
                            d.threshold,
                            list(&d.witness)
                        );
                    }
                    for (q, l) in d.levels.iter().enumerate() {
                        let _ = writeln!(o, "    level {q}: {}", list(l));
                    }
                }
            }
        }
        let _ = writeln!(
            o,
            "observers: largest closed-loop spectral radius {:.4} (node {})",
            self.observers.max_spectral_radius, self.observers.worst_node
        );
        if self.adversaries.nodes.is_empty() {
            let _ = writeln!(o, "adversaries: none");
        } else {
            let _ = writeln!(o, "adversaries: {}", list(&self.adversaries.nodes));
            for (n, s) in self
                .adversaries
                .nodes
                .iter()
                .zip(&self.adversaries.strategies)
            {
                let _ = writeln!(o, "  node {n}: {s}");
            }
            if self.adversaries.f_local {
                let _ = writeln!(o, "  {}-local: yes", self.f);
            } else {
                let _ = writeln!(o, "  {}-local: NO", self.f);
                for (n, a) in self.adversaries.violations.iter().take(10) {
                    let _ = writeln!(o, "    node {n} hears {} of them: {}", a.len(), list(a));
                }
            }
        }
        if let Some(m) = &self.mss {
            let _ = writeln!(
                o,
                "erasure criterion (Theorem 2): rho = {:.4}, p = {}, pbar = {:.6}, rho^2 pbar = {:.6} ({})",
                m.rho,
                m.p,
                m.pbar,
                m.rho2_pbar,
                if m.criterion_holds { "< 1" } else { ">= 1" }
            );
            match m.max_tolerable_p {
                Some(p) => {
                    let _ = writeln!(
                        o,
                        "  largest tolerable erasure probability for this rho, f, m: {} (rounded down)",
                        crate::experiment::tolerable_p_text(p)
                    );
                }
                None => {
                    let _ = writeln!(
                        o,
                        "  no erasure probability is tolerable for this rho, f, m"
                    );
                }
            }
        }
        if let Some(nz) = &self.noise {
            let _ = writeln!(
                o,
                "noise: steady-state mean-square modal error per regular node (beyond the paper; docs/model.md, \"What the theory gives with noise\"):"
            );
            for m in &nz.modes {
                let mut parts = Vec::new();
                if let Some((c, a, b)) = m.exact {
                    parts.push(format!(
                        "{c} node(s) by their local observer, exactly {a:.3e} to {b:.3e}"
                    ));
                }
                if let Some((c, a, b)) = m.bound {
                    parts.push(format!(
                        "{c} node(s) by consensus, at most {a:.3e} to {b:.3e} (hull-argument bound)"
                    ));
                }
                if m.none > 0 {
                    parts.push(format!("{} node(s) without a statement", m.none));
                }
                let _ = writeln!(o, "  mode {}: {}", m.mode, parts.join("; "));
            }
            for r in &nz.reasons {
                let _ = writeln!(o, "  no statement: {r}");
            }
        }
        let _ = writeln!(
            o,
            "outputs: {} rounds write {} to {} (at most {} with --estimates; of it, {} of per-link counts and graph whatever the rounds); the trace keeps about {} in memory, whatever the length",
            self.memory.rounds,
            crate::memory::human(self.memory.disk_bytes_low),
            crate::memory::human(self.memory.disk_bytes),
            crate::memory::human(self.memory.disk_bytes_with_estimates),
            crate::memory::human(self.memory.once_bytes),
            crate::memory::human(self.memory.bytes)
        );
        let _ = writeln!(o, "guarantee: {}", self.guarantee.claim);
        for (c, ok) in &self.guarantee.conditions {
            let _ = writeln!(o, "  [{}] {c}", if *ok { "ok" } else { "FAIL" });
        }
        let _ = writeln!(
            o,
            "  => {}",
            if self.guarantee.holds {
                "the guarantee holds"
            } else {
                "the guarantee does NOT hold"
            }
        );
        o
    }
}

/// Graphviz DOT of the communication graph (`graph.dot`) and of each consensus mode's MEDAG
/// (`medag-mode-J.dot`, nodes ranked by level), with roles; SVG beside each when `dot` is on
/// the machine and the graph has at most `max_svg_edges` edges (Graphviz's layout takes
/// minutes for thousands). Returns the files written.
pub fn write_graphs(
    scenario: &secest::sim::Scenario,
    source: &str,
    dir: &std::path::Path,
    max_svg_edges: usize,
) -> Result<Vec<std::path::PathBuf>> {
    let mut sc = scenario.clone();
    sc.allow_non_f_local = true;
    let design = Design::new(&sc).with_context(|| format!("{source}: design phase"))?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let n = sc.graph.len();
    let source_of_any = |i: usize| design.medags.iter().any(|m| m.level[i] == Some(0));
    let style = |i: usize, extra: &str| {
        let (color, role) = if !design.regular[i] {
            ("#e76f51", "adversary")
        } else if source_of_any(i) {
            ("#8ecae6", "source")
        } else {
            ("#e9ecef", "regular")
        };
        format!("  {i} [label=\"{i}\\n{role}{extra}\", fillcolor=\"{color}\"];\n")
    };
    let head = "  node [shape=circle, style=filled, fontname=\"sans-serif\", fontsize=10];\n";
    let mut files = Vec::new();
    let mut g = format!(
        "digraph communication {{\n  label=\"{} ({} nodes, {} edges)\";\n{head}",
        sc.name,
        n,
        sc.graph.edge_count()
    );
    for i in 0..n {
        g.push_str(&style(i, ""));
    }
    // A pair of opposite edges is one line with arrows at both ends.
    let edges: std::collections::BTreeSet<(usize, usize)> = sc.graph.edges().collect();
    for &(from, to) in &edges {
        let both = edges.contains(&(to, from));
        if both && from > to {
            continue;
        }
        if both {
            g.push_str(&format!("  {from} -> {to} [dir=both];\n"));
        } else {
            g.push_str(&format!("  {from} -> {to};\n"));
        }
    }
    g.push_str("}\n");
    let path = dir.join("graph.dot");
    std::fs::write(&path, g)?;
    files.push(path);
    for m in &design.medags {
        let modal = sc.system.modal();
        let lambda = match modal.block_of(m.mode) {
            Some(&secest::realform::Block::Pair { re, im, .. }) => {
                format!("{re} ± {im}i, |lambda| = {}", re.hypot(im))
            }
            _ => sc.system.lambdas()[m.mode].to_string(),
        };
        let mut d = format!(
            "digraph medag_mode_{} {{\n  rankdir=TB;\n  label=\"MEDAG of mode {} (lambda = {lambda}), threshold {}{}\";\n{head}",
            m.mode,
            m.mode,
            m.threshold,
            if m.is_robust() { "" } else { ", NOT strongly robust: unplaced nodes below" }
        );
        for (q, level) in m.levels().iter().enumerate() {
            d.push_str("  { rank=same; ");
            for i in level {
                d.push_str(&format!("{i}; "));
            }
            d.push_str("}\n");
            for &i in level {
                d.push_str(&style(i, &format!("\\nL{q}")));
            }
        }
        if !m.witness.is_empty() {
            d.push_str(
                "  subgraph cluster_witness { label=\"witness: not r-reachable\"; color=red;\n",
            );
            for &i in &m.witness {
                d.push_str(&style(i, "\\nunplaced"));
            }
            d.push_str("  }\n");
        }
        for i in 0..n {
            for &l in &m.neighbours[i] {
                d.push_str(&format!("  {l} -> {i};\n"));
            }
        }
        d.push_str("}\n");
        let path = dir.join(format!("medag-mode-{}.dot", m.mode));
        std::fs::write(&path, d)?;
        files.push(path);
    }
    // SVG when Graphviz is there, and the graph small enough to lay out quickly.
    let dot_files: Vec<std::path::PathBuf> = if sc.graph.edge_count() <= max_svg_edges {
        files.clone()
    } else {
        vec![]
    };
    for f in dot_files {
        match crate::report::render_dot(&f) {
            crate::report::Dot::Rendered => files.push(f.with_extension("svg")),
            // Without Graphviz no file will render: do not try the others.
            crate::report::Dot::NoGraphviz => break,
            _ => {}
        }
    }
    Ok(files)
}
