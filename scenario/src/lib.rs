//! The TOML scenario format: one file describes a whole experiment (system, sensors, graph,
//! `f`, algorithm, channel, adversaries, rounds, seed). [`parse`] turns the text into a
//! validated [`secest::sim::Scenario`]; every error names the source, the field and what was
//! expected, and nothing here panics on input. The format is documented field by field in
//! `docs/scenario-format.md`; [`EMBEDDED`] holds the files of `configs/`.
//!
//! Node ids are 0-based everywhere.

use secest::adversary::{GarbageKind, Side, Strategy};
use secest::channel::{ChannelModel, Schedule};
use secest::graph::Graph;
use secest::model::System;
use secest::nalgebra::{DMatrix, DVector};
use secest::noise::Covariance;
use secest::rules::Rule;
use secest::sim::{ObserverWeights, Scenario, TrimWeights};
use serde::Deserialize;
use std::fmt;

/// The scenarios of `configs/`, by file stem.
pub const EMBEDDED: &[(&str, &str)] = &[
    ("quickstart", include_str!("../../configs/quickstart.toml")),
    (
        "noisy-plant",
        include_str!("../../configs/noisy-plant.toml"),
    ),
    (
        "price-of-resilience",
        include_str!("../../configs/price-of-resilience.toml"),
    ),
    (
        "theorem1-schedule",
        include_str!("../../configs/theorem1-schedule.toml"),
    ),
    (
        "corollary1-delay",
        include_str!("../../configs/corollary1-delay.toml"),
    ),
    (
        "proposition1-erasure-delay",
        include_str!("../../configs/proposition1-erasure-delay.toml"),
    ),
    (
        "theorem2-erasure",
        include_str!("../../configs/theorem2-erasure.toml"),
    ),
    (
        "example1-impossible",
        include_str!("../../configs/example1-impossible.toml"),
    ),
    (
        "remark-silent-m2",
        include_str!("../../configs/remark-silent-m2.toml"),
    ),
    (
        "baseline-mean",
        include_str!("../../configs/baseline-mean.toml"),
    ),
    (
        "baseline-lfse-schedule",
        include_str!("../../configs/baseline-lfse-schedule.toml"),
    ),
    (
        "marginal-mode",
        include_str!("../../configs/marginal-mode.toml"),
    ),
    (
        "hidden-slow-mode",
        include_str!("../../configs/hidden-slow-mode.toml"),
    ),
    (
        "theorem2-worst-case",
        include_str!("../../configs/theorem2-worst-case.toml"),
    ),
    (
        "oscillating-schedule",
        include_str!("../../configs/oscillating-schedule.toml"),
    ),
    (
        "oscillating-erasure",
        include_str!("../../configs/oscillating-erasure.toml"),
    ),
    (
        "weighted-trimming",
        include_str!("../../configs/weighted-trimming.toml"),
    ),
];

/// The benchmarks' scenario (`cargo bench -p secest-tests --bench processes`, `--bench
/// multihost`, `cargo bench -p secest-ipc --bench machines`): a random strongly 3-robust
/// graph of `nodes` nodes (4 sources), `f = 1`, two consensus modes, an erasure-delay channel
/// (`e = 0.2`, `T = 2`), one two-faced adversary, `rounds` rounds.
pub fn bench(nodes: usize, rounds: u64) -> String {
    format!(
        r#"
name = "bench-{nodes}"
description = "process benchmark"
seed = 1
rounds = {rounds}
f = 1

[system]
A = [[1.02, 0.2, 0.0], [0.0, -1.01, 0.1], [0.0, 0.0, 0.5]]
x0 = [1.0, -2.0, 0.5]

[[sensors]]
nodes = [0, 1, 2, 3]
C = [[1.0, 1.0, 1.0]]

[graph]
kind = "random-robust"
nodes = {nodes}
r = 3
roots = 4
seed = 3

[channel]
model = "erasure-delay"
e = 0.2
T = 2

[[adversary]]
nodes = [5]
strategy = "two-faced"
offset = 5.0
"#
    )
}

/// The text of an embedded scenario.
pub fn embedded(name: &str) -> Option<&'static str> {
    EMBEDDED.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// A scenario that could not be read.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    /// The file (or embedded name) it came from.
    pub source: String,
    /// The field, as a TOML path, when one is to blame.
    pub field: Option<String>,
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.field {
            Some(field) => write!(f, "{}: field `{field}`: {}", self.source, self.message),
            None => write!(f, "{}: {}", self.source, self.message),
        }
    }
}

impl std::error::Error for ScenarioError {}

/// A parsed scenario with the text around it.
#[derive(Clone, Debug)]
pub struct Loaded {
    pub scenario: Scenario,
    pub description: Option<String>,
    pub source: String,
    /// The text it was parsed from (handed on to the processes of a run).
    pub text: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: Option<String>,
    description: Option<String>,
    #[serde(default)]
    seed: u64,
    rounds: u64,
    #[serde(default)]
    f: usize,
    system: SystemSpec,
    #[serde(default)]
    sensors: Vec<SensorSpec>,
    graph: GraphSpec,
    #[serde(default)]
    algorithm: AlgorithmSpec,
    #[serde(default)]
    channel: ChannelSpec,
    #[serde(default)]
    adversary: Vec<AdversarySpec>,
    #[serde(default)]
    options: OptionsSpec,
    noise: Option<NoiseSpec>,
    observer: Option<ObserverSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ObserverSpec {
    /// `Q = q I` on a node's modes.
    #[serde(default = "one")]
    q: f64,
    /// `R = r I`.
    #[serde(default = "one")]
    r: f64,
}

/// A covariance: a number `s` (`s I`) or a matrix.
#[derive(Deserialize, Clone)]
#[serde(untagged)]
enum CovSpec {
    Scalar(f64),
    Matrix(Vec<Vec<f64>>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NoiseSpec {
    /// `Q`, the covariance of `w[k]`.
    process: Option<CovSpec>,
    /// `R_i` of every node with sensors, unless its sensor group gives its own.
    measurement: Option<CovSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SystemSpec {
    #[serde(rename = "A")]
    a: Option<Vec<Vec<f64>>>,
    eigenvalues: Option<Vec<f64>>,
    x0: Vec<f64>,
}

/// Which nodes: a list of ids or a selector (`"all"`, `"a..b"`, `"a..=b"`). Read by hand, not
/// as an untagged enum, whose error was "data did not match any variant of untagged enum
/// Nodes".
enum Nodes {
    List(Vec<usize>),
    Text(String),
}

impl<'de> Deserialize<'de> for Nodes {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Nodes;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a node list: [ids] (0-based), \"all\", \"a..b\" or \"a..=b\"")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Nodes, E> {
                Ok(Nodes::Text(v.to_string()))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Nodes, A::Error> {
                let mut ids = Vec::new();
                while let Some(id) = seq.next_element::<i64>()? {
                    let id = usize::try_from(id).map_err(|_| {
                        serde::de::Error::invalid_value(
                            serde::de::Unexpected::Signed(id),
                            &"a node id (0, 1, 2, ...)",
                        )
                    })?;
                    ids.push(id);
                }
                Ok(Nodes::List(ids))
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SensorSpec {
    nodes: Nodes,
    #[serde(rename = "C")]
    c: Vec<Vec<f64>>,
    /// The measurement noise covariance of these nodes (overrides `noise.measurement`).
    noise: Option<CovSpec>,
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
enum GraphSpec {
    Complete {
        nodes: usize,
    },
    Ring {
        nodes: usize,
    },
    Circulant {
        nodes: usize,
        k: usize,
    },
    Edges {
        nodes: usize,
        edges: Vec<(usize, usize)>,
        #[serde(default)]
        undirected: bool,
    },
    RandomRobust {
        nodes: usize,
        r: usize,
        roots: Option<usize>,
        #[serde(default)]
        extra_p: f64,
        #[serde(default)]
        undirected: bool,
        #[serde(default)]
        seed: u64,
    },
    ErdosRenyi {
        nodes: usize,
        p: f64,
        #[serde(default)]
        undirected: bool,
        #[serde(default)]
        seed: u64,
    },
}

#[derive(Deserialize, Clone, Copy)]
#[serde(rename_all = "kebab-case")]
enum RuleSpec {
    SwLfse,
    ErasureLfse,
    Median,
    Lfse,
    Mean,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AlgorithmSpec {
    #[serde(default = "default_rule")]
    rule: RuleSpec,
    m: Option<usize>,
    #[serde(default)]
    weights: WeightsSpec,
}

#[derive(Deserialize, Clone, Copy, Default, PartialEq)]
#[serde(rename_all = "kebab-case")]
enum WeightsSpec {
    #[default]
    Uniform,
    InverseVariance,
}

fn default_rule() -> RuleSpec {
    RuleSpec::SwLfse
}

impl Default for AlgorithmSpec {
    fn default() -> Self {
        Self {
            rule: RuleSpec::SwLfse,
            m: None,
            weights: WeightsSpec::Uniform,
        }
    }
}

#[derive(Deserialize, Clone, Copy)]
#[serde(rename_all = "kebab-case")]
enum Variant {
    Periodic,
    Random,
}

#[derive(Deserialize)]
#[serde(tag = "model", rename_all = "kebab-case", deny_unknown_fields)]
enum ChannelSpec {
    // (A struct variant, not a unit one: serde lets a unit variant of an internally tagged
    // enum take any other key, so `model = "perfect"` beside `p = 0.2` was accepted.)
    Perfect {},
    Schedule {
        variant: Variant,
        #[serde(rename = "T")]
        t: u64,
        #[serde(default)]
        up_probability: f64,
    },
    Erasure {
        p: f64,
    },
    Delay {
        #[serde(rename = "T")]
        t: u64,
    },
    ErasureDelay {
        e: f64,
        #[serde(rename = "T")]
        t: u64,
    },
}

impl Default for ChannelSpec {
    fn default() -> Self {
        ChannelSpec::Perfect {}
    }
}

#[derive(Deserialize, Clone, Copy)]
#[serde(rename_all = "kebab-case")]
enum SideSpec {
    High,
    Low,
}

#[derive(Deserialize, Clone, Copy)]
#[serde(rename_all = "kebab-case")]
enum GarbageSpec {
    Nan,
    Inf,
    Bytes,
    Mixed,
}

fn one() -> f64 {
    1.0
}
fn ramp_default() -> f64 {
    0.01
}
fn age_default() -> u64 {
    5
}
fn ahead_default() -> u64 {
    10
}
fn side_default() -> SideSpec {
    SideSpec::High
}
fn garbage_default() -> GarbageSpec {
    GarbageSpec::Mixed
}

#[derive(Deserialize)]
#[serde(tag = "strategy", rename_all = "kebab-case", deny_unknown_fields)]
enum AdversarySpec {
    Honest {
        nodes: Nodes,
    },
    Silent {
        nodes: Nodes,
    },
    Crash {
        nodes: Nodes,
        at: u64,
    },
    Constant {
        nodes: Nodes,
        value: f64,
    },
    Bias {
        nodes: Nodes,
        #[serde(default = "one")]
        offset: f64,
    },
    Random {
        nodes: Nodes,
        #[serde(default = "one")]
        scale: f64,
    },
    Ramp {
        nodes: Nodes,
        #[serde(default = "ramp_default")]
        slope: f64,
    },
    TwoFaced {
        nodes: Nodes,
        #[serde(default = "one")]
        offset: f64,
    },
    Stealthy {
        nodes: Nodes,
        #[serde(default = "side_default")]
        side: SideSpec,
    },
    FreshStale {
        nodes: Nodes,
        #[serde(default = "age_default")]
        age: u64,
    },
    FutureStamp {
        nodes: Nodes,
        #[serde(default = "ahead_default")]
        ahead: u64,
    },
    Opportunist {
        nodes: Nodes,
        #[serde(default = "one")]
        offset: f64,
        /// Default `2f + 1`.
        quorum: Option<usize>,
    },
    Freshest {
        nodes: Nodes,
        #[serde(default = "one")]
        offset: f64,
    },
    AncientStamp {
        nodes: Nodes,
        #[serde(default = "one")]
        offset: f64,
    },
    Garbage {
        nodes: Nodes,
        #[serde(default = "garbage_default")]
        kind: GarbageSpec,
    },
    ConflictingSource {
        nodes: Nodes,
        x0: Vec<f64>,
    },
}

fn tolerance_default() -> f64 {
    1e-6
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct OptionsSpec {
    #[serde(default)]
    allow_non_f_local: bool,
    #[serde(default = "tolerance_default")]
    tolerance: f64,
}

impl Default for OptionsSpec {
    fn default() -> Self {
        Self {
            allow_non_f_local: false,
            tolerance: tolerance_default(),
        }
    }
}

struct Ctx<'a> {
    source: &'a str,
}

impl Ctx<'_> {
    fn err(&self, field: impl Into<String>, message: impl Into<String>) -> ScenarioError {
        ScenarioError {
            source: self.source.to_string(),
            field: Some(field.into()),
            message: message.into(),
        }
    }

    fn matrix(
        &self,
        field: &str,
        rows: &[Vec<f64>],
        cols: Option<usize>,
        what: &str,
    ) -> Result<DMatrix<f64>, ScenarioError> {
        let width = cols.unwrap_or_else(|| rows.first().map_or(0, Vec::len));
        for (r, row) in rows.iter().enumerate() {
            if row.len() != width {
                return Err(self.err(
                    field,
                    format!(
                        "row {r} has {} entries, expected {width} ({what})",
                        row.len()
                    ),
                ));
            }
            if let Some(c) = row.iter().position(|v| !v.is_finite()) {
                return Err(self.err(field, format!("row {r}, column {c} is not a finite number")));
            }
        }
        Ok(DMatrix::from_row_iterator(
            rows.len(),
            width,
            rows.iter().flatten().copied(),
        ))
    }

    fn nodes(&self, field: &str, sel: &Nodes, n: usize) -> Result<Vec<usize>, ScenarioError> {
        let ids: Vec<usize> = match sel {
            // (As `"0..0"` is: a selection of no node is a table that does nothing.)
            Nodes::List(v) if v.is_empty() => {
                return Err(self.err(
                    field,
                    "is an empty list: give the nodes (or leave the table out)",
                ))
            }
            Nodes::List(v) => v.clone(),
            Nodes::Text(t) => {
                let t = t.trim();
                if t == "all" {
                    (0..n).collect()
                } else if let Some((a, b)) = t.split_once("..") {
                    let (inclusive, b) = match b.strip_prefix('=') {
                        Some(b) => (true, b),
                        None => (false, b),
                    };
                    let parse = |s: &str| {
                        s.trim().parse::<usize>().map_err(|_| {
                            self.err(field, format!("`{t}` is not a node list: expected [ids], \"all\", \"a..b\" or \"a..=b\""))
                        })
                    };
                    let (a, b) = (parse(a)?, parse(b)?);
                    if b < a || (b == a && !inclusive) {
                        return Err(self.err(
                            field,
                            format!("`{t}` is an empty range (a range runs upwards: \"a..b\" is a, a+1, ..., b-1)"),
                        ));
                    }
                    // Bounds first: a range is only built over existing nodes.
                    let last = if inclusive { b } else { b.saturating_sub(1) };
                    if (inclusive || b > a) && last >= n {
                        return Err(self.err(
                            field,
                            format!("`{t}` names node {last}, but the graph has nodes 0..{n}"),
                        ));
                    }
                    if inclusive {
                        (a..=b).collect()
                    } else {
                        (a..b).collect()
                    }
                } else {
                    return Err(self.err(field, format!("`{t}` is not a node list: expected [ids], \"all\", \"a..b\" or \"a..=b\"")));
                }
            }
        };
        if let Some(bad) = ids.iter().find(|&&i| i >= n) {
            return Err(self.err(
                field,
                format!("node {bad} does not exist: the graph has nodes 0..{n}"),
            ));
        }
        let mut sorted = ids.clone();
        sorted.sort_unstable();
        if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
            return Err(self.err(field, format!("node {} is listed twice", w[0])));
        }
        Ok(sorted)
    }
}

/// The `[noise]` table and the sensor groups' `noise`, onto `system`.
fn noise(
    ctx: &Ctx<'_>,
    file: &File,
    system: System,
    group_of: &[Option<usize>],
) -> Result<System, ScenarioError> {
    let spec = file.noise.as_ref();
    let any_group = file.sensors.iter().any(|s| s.noise.is_some());
    if spec.is_none() && !any_group {
        return Ok(system);
    }
    let cov = |field: &str, c: &CovSpec, dim: usize| -> Result<Covariance, ScenarioError> {
        let m = match c {
            CovSpec::Scalar(v) => {
                if !v.is_finite() || *v < 0.0 {
                    return Err(ctx.err(
                        field,
                        format!("a variance must be a finite number >= 0, got {v}"),
                    ));
                }
                DMatrix::identity(dim, dim) * *v
            }
            CovSpec::Matrix(rows) => {
                if rows.len() != dim {
                    return Err(ctx.err(
                        field,
                        format!(
                            "expected a {dim}x{dim} covariance (or one number), got {} rows",
                            rows.len()
                        ),
                    ));
                }
                ctx.matrix(field, rows, Some(dim), "a square covariance")?
            }
        };
        Covariance::new(field, m).map_err(|e| ctx.err(field, e.to_string()))
    };
    let n = system.dim();
    let process = match spec.and_then(|s| s.process.as_ref()) {
        Some(c) => cov("noise.process", c, n)?,
        None => Covariance::scalar("noise.process", n, 0.0)
            .map_err(|e| ctx.err("noise.process", e.to_string()))?,
    };
    let mut measurement = Vec::with_capacity(system.nodes());
    for (i, group) in group_of.iter().enumerate() {
        let r = system.c(i).nrows();
        let (field, c) = match group.and_then(|g| file.sensors[g].noise.as_ref().map(|c| (g, c))) {
            Some((g, c)) => (format!("sensors[{g}].noise"), Some(c)),
            None => (
                "noise.measurement".to_string(),
                spec.and_then(|s| s.measurement.as_ref()),
            ),
        };
        measurement.push(match c {
            Some(c) if r > 0 => cov(&field, c, r)?,
            _ => Covariance::scalar(&field, r, 0.0)
                .map_err(|e| ctx.err(field.clone(), e.to_string()))?,
        });
    }
    system
        .with_noise(process, measurement)
        .map_err(|e| ctx.err("noise", e.to_string()))
}

/// Parses and validates a scenario; `source` names the file in errors.
///
/// The library's whole path, from a scenario file to a verdict:
///
/// ```
/// use secest::sim::{simulate, Design};
/// use secest::trace::ErrorTrace;
///
/// let text = scenario::embedded("theorem1-schedule").unwrap();
/// let sc = scenario::parse(text, "theorem1-schedule").unwrap().scenario;
/// let design = Design::new(&sc).unwrap(); // the design phase: observers, MEDAGs
/// assert!(design.is_robust());
/// let mut trace = ErrorTrace::new(&sc, &design);
/// simulate(&sc, &design, &mut trace).unwrap();
/// let verdict = trace.verdict(&design.regular, sc.tolerance);
/// assert!(verdict.converged, "{verdict:?}");
/// ```
///
/// Errors name the source and the field:
///
/// ```
/// let e = scenario::parse("rounds = 0", "mine.toml").unwrap_err();
/// assert!(e.to_string().starts_with("mine.toml"));
/// ```
pub fn parse(text: &str, source: &str) -> Result<Loaded, ScenarioError> {
    parse_impl(text, source, true)
}

/// [`parse`] for a text the user never saw as it is (a scenario with `--set` or a sweep
/// point's values written into it, then serialized again): its syntax errors show the line
/// that is wrong without a line number, which would be the rewritten text's, not the file's.
pub fn parse_rewritten(text: &str, source: &str) -> Result<Loaded, ScenarioError> {
    parse_impl(text, source, false)
}

/// A TOML error shown on its line. Unknown keys of the tables that are tagged enums
/// (`[graph]`, `[channel]`, `[[adversary]]`: serde reports them at the table's header) are
/// shown on the key's own line.
fn toml_error(e: &toml::de::Error, text: &str, numbered: bool) -> String {
    let mut msg = e.message().trim_end().to_string();
    let Some(span) = e.span() else {
        return e.to_string().trim_end().to_string();
    };
    let floor = |mut i: usize| {
        i = i.min(text.len());
        while !text.is_char_boundary(i) {
            i -= 1;
        }
        i
    };
    let (mut start, mut end) = (floor(span.start), floor(span.end));
    let unknown = msg
        .strip_prefix("unknown field `")
        .and_then(|r| r.split_once('`'))
        .map(|(k, _)| k);
    if let Some(key) = unknown.filter(|_| text[start..].starts_with('[')) {
        if let Some(at) = key_in_table(text, start, key) {
            (start, end) = at;
        }
    }
    // A tagged table without its tag (`modle = "erasure"` in `[channel]`): serde says only
    // "missing field `model`" at the header. A key of the table close to the tag is named,
    // on its line, as the likely misspelling.
    let missing = msg
        .strip_prefix("missing field `")
        .and_then(|r| r.split_once('`'))
        .map(|(k, _)| k.to_string())
        .filter(|k| ["model", "kind", "strategy"].contains(&k.as_str()));
    if let Some(tag) = missing.filter(|_| text[start..].starts_with('[')) {
        let near = tables_of(text, start)
            .into_iter()
            .flat_map(|t| table_keys(text, t))
            .map(|(k, at)| (strsim::damerau_levenshtein(&k, &tag), k, at))
            .filter(|(d, _, _)| *d <= 2)
            .min_by_key(|(d, _, _)| *d);
        msg = match near {
            Some((_, key, at)) => {
                (start, end) = at;
                format!(
                    "unknown field `{key}`: is it a misspelt `{tag}`? (the table needs `{tag}`)"
                )
            }
            None => format!("{msg}: the table needs `{tag} = \"...\"` to say which kind it is"),
        };
    }
    // A value of the wrong type or out of a key's range in a tagged table: serde reports it
    // at the header without the key (the table is read whole before its tag picks the
    // fields). The key whose removal makes that error go is the one named.
    let typed = [
        "invalid type",
        "invalid value",
        "invalid length",
        "unknown variant",
    ]
    .iter()
    .any(|p| msg.starts_with(p));
    if typed && text[start..].starts_with('[') {
        if let Some((key, at)) = culprit(text, start, &msg) {
            (start, end) = at;
            msg = format!("`{key}`: {msg}");
        }
    }
    let msg = plain_types(&msg);
    let end = end.max(start);
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[start..].find('\n').map_or(text.len(), |i| start + i);
    let line = text[line_start..line_end].trim_end_matches('\r');
    let col = text[line_start..start].chars().count();
    let width = text[start..end.min(line_end)].chars().count().max(1);
    let caret = format!("{}{}", " ".repeat(col), "^".repeat(width));
    if numbered {
        let n = (text[..start].matches('\n').count() + 1).to_string();
        let pad = " ".repeat(n.len());
        format!(
            "TOML parse error at line {n}, column {}\n{pad} |\n{n} | {line}\n{pad} | {caret}\n{msg}",
            col + 1
        )
    } else {
        format!("TOML parse error in this line of the rewritten scenario:\n  | {line}\n  | {caret}\n{msg}")
    }
}

/// serde's names of Rust types in a message (`expected u64`, `struct SensorSpec with 3
/// elements`, `untagged enum CovSpec`) in the file's terms.
fn plain_types(msg: &str) -> String {
    let mut out = msg.to_string();
    for (rust, plain) in [
        (
            "untagged enum CovSpec",
            "a variance (a number) or a covariance matrix",
        ),
        ("expected usize", "expected a whole number, 0 or more"),
        ("expected u64", "expected a whole number, 0 or more"),
        ("expected u32", "expected a whole number, 0 or more"),
        ("expected i64", "expected a whole number"),
        ("expected f64", "expected a number"),
    ] {
        out = out.replace(rust, plain);
    }
    // `struct XSpec`, `internally tagged enum XSpec`, `enum XSpec`: a table of the file.
    for kind in ["internally tagged enum ", "struct ", "enum "] {
        while let Some(at) = out.find(kind) {
            let name_end = out[at + kind.len()..]
                .find(|c: char| !c.is_ascii_alphanumeric())
                .map_or(out.len(), |i| at + kind.len() + i);
            if !out[at + kind.len()..name_end].ends_with("Spec") {
                break;
            }
            out.replace_range(at..name_end, "a table");
        }
    }
    out
}

/// The byte range of `key`'s name in the table whose header starts at `header`.
fn key_in_table(text: &str, header: usize, key: &str) -> Option<(usize, usize)> {
    tables_of(text, header).into_iter().find_map(|t| {
        table_keys(text, t)
            .into_iter()
            .find(|(k, _)| k == key)
            .map(|(_, at)| at)
    })
}

/// The key of the table at `header` whose value is the one serde's error `msg` shows (`invalid
/// type: string "0.1", expected f64`; `unknown variant `x``; `invalid length 3`), looked for
/// in the key's value and, for an array, in its elements.
/// For an array of tables (`[[adversary]]`, whose errors serde reports at its first header),
/// every table of the array is looked in, in order.
fn culprit(text: &str, header: usize, msg: &str) -> Option<(String, (usize, usize))> {
    let line_of = |at: usize| text[..at].rfind('\n').map_or(0, |i| i + 1);
    tables_of(text, header).into_iter().find_map(|table| {
        let (keys, table_end) = table_keys_and_end(text, table);
        keys.iter().enumerate().find_map(|(i, (key, at))| {
            let to = keys
                .get(i + 1)
                .map_or(table_end, |(_, next)| line_of(next.0));
            let written = text[at.1..to].trim_start().strip_prefix('=')?;
            let value = toml::from_str::<toml::Table>(&format!("v = {written}")).ok()?;
            shown_in(msg, value.get("v")?).then(|| (key.clone(), *at))
        })
    })
}

/// The table whose header starts at `header`, and for an array of tables (`[[adversary]]`)
/// every later table of the array too, in order: serde reports an error of any of them at
/// the first one's header.
fn tables_of(text: &str, header: usize) -> Vec<usize> {
    let head = text[header..].lines().next().unwrap_or("").trim_end();
    let mut tables = vec![header];
    if head.starts_with("[[") {
        let mut at = header + head.len();
        while let Some(i) = text[at..].find('\n') {
            at += i + 1;
            if text[at..].lines().next().unwrap_or("").trim_end() == head {
                tables.push(at);
            }
        }
    }
    tables
}

/// Whether `v` (or an element of it) is the value serde's error `msg` shows.
fn shown_in(msg: &str, v: &toml::Value) -> bool {
    use toml::Value;
    let unexpected = ["invalid type: ", "invalid value: "]
        .iter()
        .find_map(|p| msg.strip_prefix(p))
        .and_then(|r| r.split(", expected").next());
    let this = match (unexpected, v) {
        (Some(u), Value::String(s)) => u == format!("string {s:?}"),
        (Some(u), Value::Integer(i)) => u == format!("integer `{i}`"),
        (Some(u), Value::Float(x)) => u
            .strip_prefix("floating point `")
            .and_then(|r| r.strip_suffix('`'))
            .and_then(|r| r.parse::<f64>().ok())
            .is_some_and(|y| y == *x || y.is_nan() && x.is_nan()),
        (Some(u), Value::Boolean(b)) => u == format!("boolean `{b}`"),
        (Some(u), Value::Array(_)) => u == "sequence",
        (Some(u), Value::Table(_)) => u == "map",
        (None, Value::String(s)) => msg.starts_with(&format!("unknown variant `{s}`")),
        (None, Value::Array(a)) => msg.starts_with(&format!("invalid length {},", a.len())),
        _ => false,
    };
    this || matches!(v, Value::Array(a) if a.iter().any(|e| shown_in(msg, e)))
}

/// A key of a table as written: its name and the byte range of the name in the file.
type Key = (String, (usize, usize));

/// The keys of the table whose header starts at `header` (bare or quoted), each with the
/// byte range of its name as written.
fn table_keys(text: &str, header: usize) -> Vec<Key> {
    table_keys_and_end(text, header).0
}

/// [`table_keys`], and where the table ends (the next header's line, or the end).
fn table_keys_and_end(text: &str, header: usize) -> (Vec<Key>, usize) {
    let mut keys = Vec::new();
    let Some(first) = text[header..].find('\n') else {
        return (keys, text.len());
    };
    let mut at = header + first + 1;
    while at < text.len() {
        let line_end = text[at..].find('\n').map_or(text.len(), |i| at + i);
        let line = &text[at..line_end];
        let body = line.trim_start();
        let indent = line.len() - body.len();
        // The next table's header (an array's row starts with a number, a sign or `[`).
        let after_brackets = body.trim_start_matches('[').trim_start();
        if body.starts_with('[')
            && after_brackets.starts_with(|c: char| c.is_alphabetic() || c == '_' || c == '"')
        {
            return (keys, at);
        }
        if let Some((name, _)) = body.split_once('=') {
            let written = name.trim_end();
            let bare = written.trim_matches(|c| c == '"' || c == '\'');
            let plain = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
            if !bare.is_empty() && bare.chars().all(plain) {
                keys.push((bare.to_string(), (at + indent, at + indent + written.len())));
            }
        }
        at = line_end + 1;
    }
    (keys, text.len())
}

fn parse_impl(text: &str, source: &str, numbered: bool) -> Result<Loaded, ScenarioError> {
    let ctx = Ctx { source };
    let file: File = toml::from_str(text).map_err(|e| ScenarioError {
        source: source.to_string(),
        field: None,
        message: toml_error(&e, text, numbered),
    })?;

    // System.
    let a = match (&file.system.a, &file.system.eigenvalues) {
        (Some(_), Some(_)) => {
            return Err(ctx.err("system", "give either `A` or `eigenvalues`, not both"))
        }
        (None, None) => {
            return Err(ctx.err(
                "system",
                "missing `A` (the system matrix) or `eigenvalues` (a diagonal A)",
            ))
        }
        (Some(rows), None) => {
            let n = rows.len();
            if n == 0 {
                return Err(ctx.err(
                    "system.A",
                    "is empty: the state needs at least one dimension",
                ));
            }
            ctx.matrix("system.A", rows, Some(n), "A must be square")?
        }
        (None, Some(eigs)) => {
            if eigs.is_empty() {
                return Err(ctx.err(
                    "system.eigenvalues",
                    "is empty: the state needs at least one dimension",
                ));
            }
            if let Some(j) = eigs.iter().position(|v| !v.is_finite()) {
                return Err(ctx.err(
                    "system.eigenvalues",
                    format!("entry {j} is not a finite number"),
                ));
            }
            DMatrix::from_diagonal(&DVector::from_vec(eigs.clone()))
        }
    };
    let n = a.nrows();
    let a_field = if file.system.a.is_some() {
        "system.A"
    } else {
        "system.eigenvalues"
    };
    if file.system.x0.len() != n {
        return Err(ctx.err(
            "system.x0",
            format!(
                "has {} entries, expected {n} (the state dimension)",
                file.system.x0.len()
            ),
        ));
    }

    // Graph.
    // Beyond these sizes the dense generators (an n x n table) or the complete graph's edges
    // would not fit comfortably in memory.
    const MAX_NODES: usize = 10_000;
    const MAX_COMPLETE: usize = 3_000;
    let declared = match &file.graph {
        GraphSpec::Complete { nodes }
        | GraphSpec::Ring { nodes }
        | GraphSpec::Circulant { nodes, .. }
        | GraphSpec::Edges { nodes, .. }
        | GraphSpec::RandomRobust { nodes, .. }
        | GraphSpec::ErdosRenyi { nodes, .. } => *nodes,
    };
    if declared > MAX_NODES {
        return Err(ctx.err(
            "graph.nodes",
            format!("{declared} nodes: at most {MAX_NODES} are supported"),
        ));
    }
    if matches!(file.graph, GraphSpec::Complete { .. }) && declared > MAX_COMPLETE {
        return Err(ctx.err(
            "graph.nodes",
            format!("a complete graph of {declared} nodes: at most {MAX_COMPLETE} are supported"),
        ));
    }
    // Every kind's edges, not only the complete graph's: an Erdos-Renyi graph with p = 1 (or
    // random-robust extra edges with extra_p = 1) of 10,000 nodes is a complete graph of
    // 10,000 nodes, 10^8 links, which took the machine's memory. The expected count before
    // generating, the count after.
    const MAX_EDGES: usize = MAX_COMPLETE * (MAX_COMPLETE - 1);
    let pairs = declared as f64 * declared.saturating_sub(1) as f64;
    let expected = match &file.graph {
        GraphSpec::Complete { .. } => pairs,
        GraphSpec::Ring { nodes } => 2.0 * *nodes as f64,
        GraphSpec::Circulant { nodes, k } => 2.0 * *nodes as f64 * *k as f64,
        GraphSpec::Edges { edges, .. } => edges.len() as f64,
        GraphSpec::RandomRobust {
            nodes, r, extra_p, ..
        } => *nodes as f64 * *r as f64 + extra_p.clamp(0.0, 1.0) * pairs,
        GraphSpec::ErdosRenyi { p, .. } => p.clamp(0.0, 1.0) * pairs,
    };
    let too_many = |edges: f64| {
        ctx.err(
            "graph",
            format!(
                "about {edges:.0} links: at most {MAX_EDGES} are supported (a complete graph of {MAX_COMPLETE} nodes); use fewer nodes or a sparser graph"
            ),
        )
    };
    if expected > MAX_EDGES as f64 {
        return Err(too_many(expected));
    }
    let gerr = |field: &str, e: secest::graph::GraphError| ctx.err(field, e.to_string());
    let graph = match &file.graph {
        GraphSpec::Complete { nodes } => {
            Graph::complete(*nodes).map_err(|e| gerr("graph.nodes", e))?
        }
        GraphSpec::Ring { nodes } => {
            Graph::circulant(*nodes, 1).map_err(|e| gerr("graph.nodes", e))?
        }
        GraphSpec::Circulant { nodes, k } => {
            Graph::circulant(*nodes, *k).map_err(|e| gerr("graph.k", e))?
        }
        GraphSpec::Edges {
            nodes,
            edges,
            undirected,
        } => if *undirected {
            Graph::from_undirected(*nodes, edges)
        } else {
            Graph::from_edges(*nodes, edges)
        }
        .map_err(|e| gerr("graph.edges", e))?,
        GraphSpec::RandomRobust {
            nodes,
            r,
            roots,
            extra_p,
            undirected,
            seed,
        } => Graph::random_robust(
            *nodes,
            *r,
            roots.unwrap_or(*r),
            *extra_p,
            *undirected,
            *seed,
        )
        .map_err(|e| gerr("graph", e))?,
        GraphSpec::ErdosRenyi {
            nodes,
            p,
            undirected,
            seed,
        } => Graph::erdos_renyi(*nodes, *p, *undirected, *seed).map_err(|e| gerr("graph.p", e))?,
    };
    let edges = graph.edges().count();
    if edges > MAX_EDGES {
        return Err(too_many(edges as f64));
    }
    let nodes = graph.len();

    // Sensors.
    let mut c: Vec<Option<(usize, DMatrix<f64>)>> = vec![None; nodes];
    for (s, spec) in file.sensors.iter().enumerate() {
        let ids = ctx.nodes(&format!("sensors[{s}].nodes"), &spec.nodes, nodes)?;
        let field = format!("sensors[{s}].C");
        let m = ctx.matrix(&field, &spec.c, Some(n), "the state dimension")?;
        // (The observers' design grows with the cube of the rows: 1,000 rows did not finish
        // in 300 s. More rows than the state has dimensions add no observability.)
        if m.nrows() > 64 {
            return Err(ctx.err(
                &field,
                format!("has {} rows: at most 64 are supported", m.nrows()),
            ));
        }
        for i in ids {
            if let Some((prev, _)) = &c[i] {
                return Err(ctx.err(
                    format!("sensors[{s}].nodes"),
                    format!(
                        "node {i} already has a sensor in sensors[{prev}]: list each node once"
                    ),
                ));
            }
            c[i] = Some((s, m.clone()));
        }
    }
    let group_of: Vec<Option<usize>> = c.iter().map(|o| o.as_ref().map(|(s, _)| *s)).collect();
    let c: Vec<DMatrix<f64>> = c
        .into_iter()
        .map(|o| o.map_or_else(|| DMatrix::zeros(0, n), |(_, m)| m))
        .collect();
    let system = System::new(a, c, DVector::from_vec(file.system.x0.clone())).map_err(|e| {
        use secest::model::ModelError as M;
        let field = match &e {
            M::X0Dimension { .. } => "system.x0".to_string(),
            M::NonFinite { field, .. } | M::TooLarge { field, .. } if field == "x0" => {
                "system.x0".to_string()
            }
            M::CDimension { .. } => "sensors".to_string(),
            M::NonFinite { field, .. } | M::TooLarge { field, .. } if field.starts_with("C[") => {
                "sensors".to_string()
            }
            _ => a_field.to_string(),
        };
        ctx.err(field, e.to_string())
    })?;
    let system = noise(&ctx, &file, system, &group_of)?;

    // Observer weights.
    let observer = match &file.observer {
        None => ObserverWeights::Auto,
        Some(o) => {
            for (field, v) in [("observer.q", o.q), ("observer.r", o.r)] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(ctx.err(
                        field,
                        format!(
                            "must be a finite number > 0 (the observers' design weight), got {v}"
                        ),
                    ));
                }
            }
            ObserverWeights::Scalar { q: o.q, r: o.r }
        }
    };

    // Algorithm.
    let rule = match file.algorithm.rule {
        RuleSpec::SwLfse => Rule::SwLfse,
        RuleSpec::ErasureLfse => Rule::ErasureLfse,
        RuleSpec::Median => Rule::Median,
        RuleSpec::Lfse => Rule::Lfse,
        RuleSpec::Mean => Rule::Mean,
    };
    let weights = match file.algorithm.weights {
        WeightsSpec::Uniform => TrimWeights::Uniform,
        WeightsSpec::InverseVariance => {
            if rule != Rule::SwLfse {
                return Err(ctx.err(
                    "algorithm.weights",
                    format!("\"inverse-variance\" weighs SW-LFSE's kept values; rule {rule} has no weights (use rule = \"sw-lfse\" or weights = \"uniform\")"),
                ));
            }
            if system.noise().is_none() {
                return Err(ctx.err(
                    "algorithm.weights",
                    "\"inverse-variance\" needs a noisy plant: add a [noise] section (without noise every estimate converges exactly and there is no variance to weigh by)",
                ));
            }
            TrimWeights::InverseVariance
        }
    };
    let m = file.algorithm.m.unwrap_or(rule.default_m());
    if m == 0 || m > secest::sim::MAX_M {
        return Err(ctx.err(
            "algorithm.m",
            format!(
                "must be between 1 and 10000 (MEDAGs are built for the threshold m f + 1), got {m}"
            ),
        ));
    }
    if file.f > nodes {
        return Err(ctx.err(
            "f",
            format!("is {}, but the graph has only {nodes} nodes", file.f),
        ));
    }
    if n > 64 {
        return Err(ctx.err(
            a_field,
            format!("the state has {n} dimensions: at most 64 are supported"),
        ));
    }

    // Channel.
    let channel = match file.channel {
        ChannelSpec::Perfect {} => ChannelModel::Perfect,
        ChannelSpec::Schedule {
            variant,
            t,
            up_probability,
        } => ChannelModel::Schedule(match variant {
            Variant::Periodic => {
                if up_probability != 0.0 {
                    return Err(ctx.err(
                        "channel.up_probability",
                        "only the random schedule has an up probability",
                    ));
                }
                Schedule::Periodic { t }
            }
            Variant::Random => Schedule::Random { t, up_probability },
        }),
        ChannelSpec::Erasure { p } => ChannelModel::Erasure { p },
        ChannelSpec::Delay { t } => ChannelModel::Delay { t },
        ChannelSpec::ErasureDelay { e, t } => ChannelModel::ErasureDelay { e, t },
    };
    channel.validate().map_err(|e| ctx.err("channel", e))?;
    let window = channel.history_rounds();
    if window > secest::sim::MAX_WINDOW {
        return Err(ctx.err(
            "channel.T",
            format!(
                "must be at most {} (drivers keep T rounds of history), got {window}",
                secest::sim::MAX_WINDOW
            ),
        ));
    }

    // Adversaries.
    let mut adversaries: Vec<(usize, Strategy)> = Vec::new();
    let mut owner: Vec<Option<usize>> = vec![None; nodes];
    for (g, spec) in file.adversary.iter().enumerate() {
        let field = format!("adversary[{g}].nodes");
        let (sel, strategy) = match spec {
            AdversarySpec::Honest { nodes } => (nodes, Strategy::Honest),
            AdversarySpec::Silent { nodes } => (nodes, Strategy::Silent),
            AdversarySpec::Crash { nodes, at } => (nodes, Strategy::Crash { at: *at }),
            AdversarySpec::Constant { nodes, value } => {
                (nodes, Strategy::Constant { value: *value })
            }
            AdversarySpec::Bias { nodes, offset } => (nodes, Strategy::Bias { offset: *offset }),
            AdversarySpec::Random { nodes, scale } => (nodes, Strategy::Random { scale: *scale }),
            AdversarySpec::Ramp { nodes, slope } => (nodes, Strategy::Ramp { slope: *slope }),
            AdversarySpec::TwoFaced { nodes, offset } => {
                (nodes, Strategy::TwoFaced { offset: *offset })
            }
            AdversarySpec::Stealthy { nodes, side } => (
                nodes,
                Strategy::Stealthy {
                    side: match side {
                        SideSpec::High => Side::High,
                        SideSpec::Low => Side::Low,
                    },
                },
            ),
            AdversarySpec::FreshStale { nodes, age } => (nodes, Strategy::FreshStale { age: *age }),
            AdversarySpec::FutureStamp { nodes, ahead } => {
                (nodes, Strategy::FutureStamp { ahead: *ahead })
            }
            AdversarySpec::AncientStamp { nodes, offset } => {
                (nodes, Strategy::AncientStamp { offset: *offset })
            }
            AdversarySpec::Opportunist {
                nodes,
                offset,
                quorum,
            } => (
                nodes,
                Strategy::Opportunist {
                    offset: *offset,
                    quorum: quorum.unwrap_or_else(|| file.f.saturating_mul(2).saturating_add(1)),
                },
            ),
            AdversarySpec::Freshest { nodes, offset } => {
                (nodes, Strategy::Freshest { offset: *offset })
            }
            AdversarySpec::Garbage { nodes, kind } => (
                nodes,
                Strategy::Garbage {
                    kind: match kind {
                        GarbageSpec::Nan => GarbageKind::Nan,
                        GarbageSpec::Inf => GarbageKind::Inf,
                        GarbageSpec::Bytes => GarbageKind::Bytes,
                        GarbageSpec::Mixed => GarbageKind::Mixed,
                    },
                },
            ),
            AdversarySpec::ConflictingSource { nodes, x0 } => {
                if x0.len() != n {
                    return Err(ctx.err(
                        format!("adversary[{g}].x0"),
                        format!(
                            "has {} entries, expected {n} (the state dimension)",
                            x0.len()
                        ),
                    ));
                }
                if x0.iter().any(|v| !v.is_finite()) {
                    return Err(ctx.err(format!("adversary[{g}].x0"), "has a non-finite entry"));
                }
                (nodes, Strategy::ConflictingSource { x0: x0.clone() })
            }
        };
        match &strategy {
            // (As `--kill-at` past the end is refused: an adversary that never acts is an
            // honest node under another name, whose run reads as an attack withstood.)
            Strategy::Crash { at } if *at >= file.rounds => {
                return Err(ctx.err(
                    format!("adversary[{g}].at"),
                    format!(
                        "is {at}, but the run has rounds 0..{}: the node would never crash",
                        file.rounds
                    ),
                ))
            }
            Strategy::Opportunist { quorum: 0, .. } => {
                return Err(ctx.err(
                    format!("adversary[{g}].quorum"),
                    "must be at least 1: the node attacks when fewer than `quorum` regular links are up, so 0 never attacks",
                ))
            }
            _ => {}
        }
        let finite = strategy.parameters_finite();
        if !finite {
            return Err(ctx.err(
                format!("adversary[{g}]"),
                "parameters must be finite numbers (use strategy = \"garbage\" to send NaN or inf)",
            ));
        }
        for i in ctx.nodes(&field, sel, nodes)? {
            if let Some(prev) = owner[i] {
                return Err(ctx.err(
                    field,
                    format!("node {i} is already compromised by adversary[{prev}]"),
                ));
            }
            owner[i] = Some(g);
            adversaries.push((i, strategy.clone()));
        }
    }
    adversaries.sort_by_key(|(i, _)| *i);

    if file.rounds == 0 {
        return Err(ctx.err("rounds", "must be at least 1"));
    }
    if file.rounds > 100_000_000 {
        return Err(ctx.err("rounds", "must be at most 100000000"));
    }
    // The relative error of an estimate of 0 is |z| / max(|z|, 1, ..) <= 1: a tolerance of 1
    // or more calls it converged, whatever the nodes do.
    if !(file.options.tolerance > 0.0 && file.options.tolerance < 1.0) {
        return Err(ctx.err(
            "options.tolerance",
            format!(
                "must be above 0 and below 1, got {} (the error is relative: at 1 or more, an estimate of 0 counts as converged)",
                file.options.tolerance
            ),
        ));
    }
    if file.name.as_deref().is_some_and(|n| n.trim().is_empty()) {
        return Err(ctx.err(
            "name",
            "is empty: give a name (it titles the outputs), or leave it out for the file's",
        ));
    }
    // Control characters, and the invisible ones that reorder or hide text on a page (bidi
    // controls, zero-width marks, the byte-order mark).
    let hidden = |c: char| {
        c.is_control()
            || matches!(c, '\u{200B}'..='\u{200F}' | '\u{202A}'..='\u{202E}' | '\u{2066}'..='\u{2069}' | '\u{FEFF}')
    };
    if let Some((i, c)) = file
        .name
        .as_deref()
        .and_then(|n| n.chars().enumerate().find(|&(_, c)| hidden(c)))
    {
        return Err(ctx.err(
            "name",
            format!(
                "must not hold control or invisible characters (U+{:04X} at character {i}); it is printed and put in the pages",
                c as u32
            ),
        ));
    }
    let name = file.name.clone().unwrap_or_else(|| {
        std::path::Path::new(source)
            .file_stem()
            .map_or_else(|| source.to_string(), |s| s.to_string_lossy().into_owned())
    });
    Ok(Loaded {
        scenario: Scenario {
            name,
            system,
            graph,
            f: file.f,
            rule,
            m,
            channel,
            adversaries,
            rounds: file.rounds,
            seed: file.seed,
            allow_non_f_local: file.options.allow_non_f_local,
            tolerance: file.options.tolerance,
            observer,
            weights,
        },
        description: file.description,
        source: source.to_string(),
        text: text.to_string(),
    })
}

#[cfg(test)]
mod tests;
