//! `index.html`: one self-contained page per output directory (summary, verdicts, figures),
//! readable offline. Built from the files in the directory alone, so `orchestrator report
//! DIR` can rebuild it at any time.

use anyhow::{Context, Result};
use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn num(v: &Value) -> String {
    match v {
        Value::Number(n) => match n.as_f64() {
            Some(f) if n.is_f64() => format!("{f:.3e}"),
            _ => n.to_string(),
        },
        Value::Null => "—".into(),
        Value::String(s) => esc(s),
        other => esc(&other.to_string()),
    }
}

/// `summary.json` as the page reads it: everything but the channel's per-link counts, which
/// the page does not show (it shows their totals) and which were 40 % of the file at 10,000
/// nodes (200,000 links), parsed into a tree for nothing. `None` when it is not JSON.
fn page_summary(text: &str) -> Option<Value> {
    read_page_summary(text).ok()
}

/// [`page_summary`], with what is wrong when it is not JSON.
pub fn read_page_summary(text: &str) -> Result<Value, serde_json::Error> {
    use serde::de::{DeserializeSeed, Deserializer, IgnoredAny, MapAccess, Visitor};
    use serde_json::Map;
    /// A map whose `skip` key is read and dropped, at the top level, or under `under`.
    struct Skipping {
        under: Option<&'static str>,
        skip: &'static str,
    }
    impl<'de> DeserializeSeed<'de> for Skipping {
        type Value = Value;
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
            d.deserialize_any(self)
        }
    }
    impl<'de> Visitor<'de> for Skipping {
        type Value = Value;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a JSON object")
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
            let mut out = Map::new();
            while let Some(key) = map.next_key::<String>()? {
                let value = match self.under {
                    Some(under) if key == under => map.next_value_seed(Skipping {
                        under: None,
                        skip: self.skip,
                    })?,
                    None if key == self.skip => {
                        map.next_value::<IgnoredAny>()?;
                        continue;
                    }
                    _ => map.next_value::<Value>()?,
                };
                out.insert(key, value);
            }
            Ok(Value::Object(out))
        }
    }
    let mut d = serde_json::Deserializer::from_str(text);
    let v = Skipping {
        under: Some("channel"),
        skip: "per_link",
    }
    .deserialize(&mut d)?;
    d.end()?;
    Ok(v)
}

/// What a value of `summary.json` must be for the page to show it as this tool wrote it.
#[derive(Clone, Copy)]
enum Want {
    /// A whole number, 0 or more (a count, a round, a node, a seed).
    Count,
    /// A number, or null (a NaN or an infinity is written as null).
    Number,
    /// A number 0 or more (an error, a rate, a time), or null.
    NonNegative,
    Text,
    Bool,
    /// The value, or null.
    Maybe(&'static Want),
    List(&'static Want),
    /// An object whose fields, where present, are as given (others are not read).
    Fields(&'static [(&'static str, Want)]),
}

impl Want {
    fn what(self) -> String {
        match self {
            Want::Count => "a whole number, 0 or more".into(),
            Want::Number => "a number or null".into(),
            Want::NonNegative => "a number 0 or more, or null".into(),
            Want::Text => "a string".into(),
            Want::Bool => "true or false".into(),
            Want::Maybe(w) => format!("{} or null", w.what()),
            Want::List(_) => "a list".into(),
            Want::Fields(_) => "an object".into(),
        }
    }
}

use Want::{Bool, Count, Fields, List, Maybe, NonNegative, Number, Text};

const REFUSALS: &[(&str, Want)] = &[
    ("undecodable", Count),
    ("wrong_run", Count),
    ("bad_mac", Count),
    ("oversized", Count),
    ("replayed", Count),
];

const REFUSALS_BY: &[(&str, Want)] = &[
    ("process", Text),
    ("undecodable", Count),
    ("wrong_run", Count),
    ("bad_mac", Count),
    ("oversized", Count),
    ("replayed", Count),
];

const DEADLINE: &[(&str, Want)] = &[
    ("period_ms", NonNegative),
    ("window", Count),
    (
        "network",
        Fields(&[
            ("frames", Count),
            ("on_time", Count),
            ("late", Count),
            ("lost", Count),
            ("expired", Count),
            ("loss_rate", NonNegative),
            ("loss_ci95", List(&NonNegative)),
        ]),
    ),
    (
        "per_link",
        List(&Fields(&[
            ("from", Count),
            ("to", Count),
            ("on_time", Count),
            ("late", List(&Count)),
            ("late_mean_rounds", NonNegative),
            ("lost", Count),
            ("expired", Count),
            ("loss_rate", NonNegative),
            ("age_bound", Count),
            ("in_medag", Bool),
        ])),
    ),
    ("unreported_links", List(&Count)),
    (
        "per_node",
        List(&Fields(&[
            ("node", Count),
            ("missing_reports", Count),
            ("missing_at_end", Bool),
            ("in_loss_rate", NonNegative),
            ("open_loop_fraction", NonNegative),
            ("pbar_predicted", NonNegative),
            ("measurements_predicted", Maybe(&Count)),
        ])),
    ),
    ("late_reports", Count),
    ("truth_missing", Count),
];

const PROCESSES: &[(&str, Want)] = &[
    ("run_id", Text),
    ("rounds_completed", Count),
    ("interrupted", Bool),
    ("aborted", Maybe(&Text)),
    (
        "crashed",
        List(&Fields(&[("node", Count), ("round", Count)])),
    ),
    ("auth_failures", Count),
    ("bad_frames", Count),
    ("refused", Fields(REFUSALS)),
    ("refused_by", List(&Fields(REFUSALS_BY))),
    ("ipc_losses", Count),
    ("leftover_shm", List(&Text)),
    (
        "timing",
        Fields(&[
            ("launch_seconds", NonNegative),
            ("rounds_seconds", NonNegative),
            ("rounds_cpu_seconds", NonNegative),
            // (`rounds_sleeps` is not read: a list of three before it was labelled.)
        ]),
    ),
    ("deadline", Fields(DEADLINE)),
];

const NOISE: &[(&str, Want)] = &[
    ("from_round", Count),
    ("rounds_counted", Count),
    (
        "centralized",
        Maybe(&List(&Fields(&[
            ("mode", Count),
            ("measured_mse", NonNegative),
            ("predicted_mse", NonNegative),
        ]))),
    ),
    ("max_mse_ratio", NonNegative),
    (
        "theory",
        Fields(&[
            ("exact", Count),
            ("exact_ratio_min", NonNegative),
            ("exact_ratio_max", NonNegative),
            ("bounds", Count),
            ("bounds_hold", Count),
            ("bound_ratio_max", NonNegative),
            ("no_statement", Count),
            ("reasons", List(&Text)),
        ]),
    ),
    (
        "per_node",
        List(&Fields(&[
            ("node", Count),
            ("role", Text),
            ("mse", List(&NonNegative)),
            ("ratio", List(&NonNegative)),
            ("theory", List(&Text)),
            ("theory_mse", List(&NonNegative)),
        ])),
    ),
];

const NODE: &[(&str, Want)] = &[
    ("node", Count),
    ("role", Text),
    ("final_max_mode_error", NonNegative),
    ("final_abs_error", NonNegative),
    ("final_rel_error", NonNegative),
    (
        "modes",
        List(&Fields(&[
            ("mode", Count),
            ("lambda", Number),
            ("abs", NonNegative),
            ("kind", Text),
            ("role", Text),
            ("level", Maybe(&Count)),
            ("final_abs_error", NonNegative),
            ("final_rel_error", NonNegative),
        ])),
    ),
    ("observer_spectral_radius", NonNegative),
    (
        "counters",
        Fields(&[
            ("messages", Count),
            ("undecodable", Count),
            ("malformed", Count),
            ("future_stamps", Count),
            ("non_finite_values", Count),
            ("open_loop_updates", Count),
            ("held_updates", Count),
        ]),
    ),
];

/// `summary.json` (`crate::summary::Summary`) as far as the page reads it: not the
/// channel's per-link counts, which it does not show.
const SUMMARY: &[(&str, Want)] = &[
    ("scenario", Text),
    ("source", Text),
    ("tool_version", Text),
    ("scenario_blake3", Text),
    ("description", Maybe(&Text)),
    ("mode", Text),
    ("rounds", Count),
    ("seed", Count),
    ("f", Count),
    ("rule", Text),
    ("m", Count),
    ("threshold", Count),
    ("converged", Bool),
    ("guarantee_holds", Bool),
    ("tolerance", NonNegative),
    ("final_max_mode_error", NonNegative),
    (
        "worst_mode",
        Maybe(&Fields(&[
            ("node", Count),
            ("mode", Count),
            ("lambda", Number),
        ])),
    ),
    ("final_max_mode_abs_error", NonNegative),
    ("modes_at_floor", Count),
    ("modes_swamped", Count),
    ("modes_judged", Count),
    ("settled_from_round", Maybe(&Count)),
    (
        "peak_mode_error",
        Maybe(&Fields(&[
            ("error", NonNegative),
            ("round", Count),
            ("node", Count),
            ("mode", Count),
        ])),
    ),
    ("final_max_rel_error", NonNegative),
    ("final_max_abs_error", NonNegative),
    ("per_node", List(&Fields(NODE))),
    (
        "adversaries",
        List(&Fields(&[
            ("node", Count),
            ("strategy", Text),
            ("detail", Text),
            ("transport", Text),
        ])),
    ),
    (
        "channel",
        Fields(&[
            ("model", Text),
            ("sent", Count),
            ("delivered", Count),
            ("on_time", Count),
            ("delayed", Count),
            ("dropped", Count),
            ("in_flight", Count),
        ]),
    ),
    ("wall_seconds", NonNegative),
    ("trace_digest", Text),
    ("rows_every", Count),
    ("processes", Fields(PROCESSES)),
    ("noise", Fields(NOISE)),
    (
        "theorem1",
        Fields(&[
            ("window", Count),
            ("window_from", Text),
            ("channel_window", Count),
            ("holds", Maybe(&Bool)),
            ("checked", Count),
            ("violations", Count),
            ("at_floor", Count),
            ("unobserved", Count),
        ]),
    ),
    ("theorem1_not_checked", Text),
];

/// A value as an error message shows it: short JSON as it is, else what it is.
fn shown(v: &Value) -> String {
    let text = v.to_string();
    if text.chars().count() <= 40 {
        return text;
    }
    match v {
        Value::Array(a) => format!("a list of {}", a.len()),
        Value::Object(_) => "an object".into(),
        Value::String(_) => "a long string".into(),
        _ => text.chars().take(40).collect::<String>() + "...",
    }
}

/// The first value of `v` at `path` that is not what `want` says, as `path` and why.
/// `all`: every field must be there (what this tool writes; a summary of an older version
/// may lack some, which the page shows as missing).
fn mismatch(v: &Value, want: Want, path: &str, all: bool) -> Option<(String, String)> {
    let fits = match want {
        Count => v.is_u64(),
        Number => v.is_number() || v.is_null(),
        NonNegative => v.is_null() || v.as_f64().is_some_and(|x| x >= 0.0),
        Text => v.is_string(),
        Bool => v.is_boolean(),
        Maybe(w) => {
            let (at, why) = mismatch(v, *w, path, all).filter(|_| !v.is_null())?;
            // The value itself (not one inside it): "... or null".
            return Some(if at == path {
                let why = format!("is {}, not {}", shown(v), want.what());
                (at, why)
            } else {
                (at, why)
            });
        }
        List(w) => {
            let Some(items) = v.as_array() else {
                return Some((path.into(), format!("is {}, not {}", shown(v), want.what())));
            };
            return items
                .iter()
                .enumerate()
                .find_map(|(i, x)| mismatch(x, *w, &format!("{path}[{i}]"), all));
        }
        Fields(fields) => {
            let Some(map) = v.as_object() else {
                return Some((path.into(), format!("is {}, not {}", shown(v), want.what())));
            };
            return fields.iter().find_map(|(key, w)| {
                let at = if path.is_empty() {
                    (*key).to_string()
                } else {
                    format!("{path}.{key}")
                };
                match map.get(*key) {
                    Some(x) => mismatch(x, *w, &at, all),
                    None if all => Some((at, "is missing".into())),
                    None => None,
                }
            });
        }
    };
    (!fits).then(|| (path.into(), format!("is {}, not {}", shown(v), want.what())))
}

/// Why the page cannot show `summary` (parsed `summary.json`) as this tool wrote it: the
/// first field, by its path (`rounds`, `per_node[3].counters.messages`), that holds what
/// the tool never writes there (`"rounds": -1`, a count as a string). `None` when every
/// field the page reads is of its kind (fields it lacks are shown as missing).
pub fn summary_problem(summary: &Value) -> Option<String> {
    if !summary.is_object() {
        return Some("not a JSON object".into());
    }
    mismatch(summary, Fields(SUMMARY), "", false).map(|(at, why)| format!("`{at}` {why}"))
}

/// The most rows a per-node table of the page has: a large network's page lists the nodes
/// with the largest `key`, in node order, and says where the others are.
pub const NODE_ROWS: usize = 100;

/// The rows of a per-node table (all of them up to [`NODE_ROWS`], else the `NODE_ROWS` with
/// the largest `key`, in node order; a missing or non-numeric value counts as the largest)
/// and the note to put before it (empty when every node is shown).
fn worst_nodes<'a>(nodes: &'a [Value], key: &str, what: &str) -> (Vec<&'a Value>, String) {
    if nodes.len() <= NODE_ROWS {
        return (nodes.iter().collect(), String::new());
    }
    let value = |n: &Value| {
        n[key]
            .as_f64()
            .filter(|v| !v.is_nan())
            .unwrap_or(f64::INFINITY)
    };
    let mut order: Vec<usize> = (0..nodes.len()).collect();
    order.sort_by(|&a, &b| {
        value(&nodes[b])
            .total_cmp(&value(&nodes[a]))
            .then(a.cmp(&b))
    });
    order.truncate(NODE_ROWS);
    order.sort_unstable();
    let note = format!(
        "<p>The {NODE_ROWS} of {} nodes with the largest {what}; every node is in summary.json.</p>",
        nodes.len()
    );
    (order.into_iter().map(|i| &nodes[i]).collect(), note)
}

/// Writes `dir/index.html` from what `dir` holds; returns its path.
pub fn write_index(dir: &Path) -> Result<PathBuf> {
    let mut h = String::new();
    let summary: Option<Value> = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| page_summary(&t));
    // Rendering any DOT file that has no picture yet (Graphviz may have been installed
    // since), within a time and size budget.
    let graphviz = render_dot_files(dir);
    let scenario_name = std::fs::read_to_string(dir.join("scenario.toml"))
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
        .and_then(|t| t.get("name").and_then(|n| n.as_str()).map(str::to_string));
    let title = match (&summary, scenario_name) {
        (Some(s), _) if s["scenario"].is_string() => format!(
            "{}: {}",
            s["scenario"].as_str().unwrap_or_default(),
            if s["mode"] == "processes" {
                "run as processes"
            } else {
                "simulation"
            }
        ),
        (_, Some(name)) if dir.join("sweep.csv").exists() => format!("{name}: sweep"),
        _ if dir.join("pbar-table.csv").exists() => {
            "effective erasure probability (figure pbar)".into()
        }
        (_, Some(name)) => name,
        _ => dir.file_name().map_or_else(
            || dir.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        ),
    };
    let _ = write!(
        h,
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title><style>\
body{{font-family:sans-serif;margin:2em;max-width:1100px;color:#222}}table{{border-collapse:collapse;margin:1em 0}}\
td,th{{border:1px solid #bbb;padding:3px 8px;text-align:right;white-space:nowrap}}th{{background:#eee}}td.l,th.l{{text-align:left}}\
td.note{{white-space:normal;min-width:24em;text-align:left}}.scroll{{overflow-x:auto;max-width:100%}}.missing{{color:#a60}}\
.ok{{color:#0a0;font-weight:bold}}.bad{{color:#c00;font-weight:bold}}pre{{background:#f6f6f6;padding:1em;overflow:auto}}\
img{{max-width:100%;border:1px solid #ddd}}</style></head><body><h1>{t}</h1>",
        t = esc(&title)
    );
    if let Some(s) = &summary {
        let conv = s["converged"].as_bool().unwrap_or(false);
        // A run that ended early is not judged, whatever its last recorded round's errors.
        let unjudged = s["processes"]["rounds_completed"]
            .as_u64()
            .zip(s["rounds"].as_u64())
            .and_then(|(done, rounds)| {
                let within = s["final_max_mode_error"]
                    .as_f64()
                    .zip(s["tolerance"].as_f64())
                    .is_some_and(|(e, t)| e < t);
                crate::summary::not_judged(done, rounds, within, &num(&s["tolerance"]))
            });
        let why = unjudged.map_or_else(
            || {
                format!(
                    "{} regular node within tolerance {} on every mode",
                    if conv { "every" } else { "not every" },
                    num(&s["tolerance"])
                )
            },
            |w| esc(&w),
        );
        let _ = write!(
            h,
            "<p>{}</p><p>Mode <b>{}</b>, rule <b>{}</b>, f = {}, {} rounds, seed {}. Converged: <span class=\"{}\">{}</span> \
({}). Largest relative modal error {} (node {}, mode {}); largest absolute modal error, at any node and mode, {}; \
whole state (no verdict: the fastest mode dominates it): relative {}, absolute {}. Trace digest <code>{}</code>.</p>",
            esc(s["description"].as_str().unwrap_or("")),
            num(&s["mode"]),
            num(&s["rule"]),
            num(&s["f"]),
            num(&s["rounds"]),
            num(&s["seed"]),
            if conv { "ok" } else { "bad" },
            if conv { "yes" } else { "no" },
            why,
            num(&s["final_max_mode_error"]),
            num(&s["worst_mode"]["node"]),
            num(&s["worst_mode"]["mode"]),
            num(&s["final_max_mode_abs_error"]),
            num(&s["final_max_rel_error"]),
            num(&s["final_max_abs_error"]),
            num(&s["trace_digest"]),
        );
        if let Some(k) = s["settled_from_round"].as_u64() {
            let _ = write!(
                h,
                "<p>Within tolerance from round {k} on (every regular node, every mode).</p>"
            );
        }
        if s["peak_mode_error"].is_object() {
            let p = &s["peak_mode_error"];
            let _ = write!(
                h,
                "<p>Largest relative modal error of the run: {} (round {}, node {}, mode {}).</p>",
                num(&p["error"]),
                num(&p["round"]),
                num(&p["node"]),
                num(&p["mode"])
            );
        }
        if let Some(n) = s["modes_at_floor"].as_u64().filter(|&n| n > 0) {
            let _ = write!(
                h,
                "<p class=\"note\">{n} of {} (node, mode) pairs are within tolerance only at their rounding floor: their absolute errors are at least tolerance &times; max(|z_j|, 1), set by a faster mode in the terms of z_j (docs/model.md, Convergence).</p>",
                num(&s["modes_judged"])
            );
        }
        if let Some(n) = s["modes_swamped"].as_u64().filter(|&n| n > 0) {
            let _ = write!(
                h,
                "<p class=\"note\">{n} of {} (node, mode) pairs cannot be judged: their mode is swamped, the rounding floor set by a faster mode is at least the mode's own size, so rounding could account for an estimate of 0 or of the wrong sign; they are not counted as converged (docs/model.md, Convergence).</p>",
                num(&s["modes_judged"])
            );
        }
        if let Some(t) = s.get("theorem1").filter(|t| t.is_object()) {
            let text = match t["holds"].as_bool() {
                Some(true) => format!(
                    "<span class=\"ok\">every regular node's error is under the bound of its MEDAG level</span> at all {} (node, mode, round) triples compared",
                    num(&t["checked"])
                ),
                Some(false) => format!(
                    "<span class=\"bad\">{} of {} (node, mode, round) triples are above the bound of their MEDAG level</span>",
                    num(&t["violations"]),
                    num(&t["checked"])
                ),
                None => "undecided: no (node, mode, round) triple could be compared".to_string(),
            };
            let mut left = match t["at_floor"].as_u64() {
                Some(n) if n > 0 => format!("; {n} more left out, their bound within rounding"),
                _ => String::new(),
            };
            if let Some(n) = t["unobserved"].as_u64().filter(|&n| n > 0) {
                let _ = write!(
                    left,
                    "; {n} without the node's report, which missed its recording deadline"
                );
            }
            let _ = write!(
                h,
                "<p>Theorem 1 ({}): {text}{left} (the figures per mode below).</p>",
                esc(&crate::summary::window_text(
                    t["window"].as_u64().unwrap_or(0),
                    (t["window_from"].as_str() == Some("measured"))
                        .then(|| t["channel_window"].as_u64().unwrap_or(0))
                )),
            );
        }
        if let Some(why) = s["theorem1_not_checked"].as_str() {
            let _ = write!(
                h,
                "<p class=\"note\">Theorem 1 not checked: {}.</p>",
                esc(why)
            );
        }
        if let Some(k) = s["rows_every"].as_u64().filter(|&k| k > 1) {
            let _ = write!(
                h,
                "<p>The CSV files hold the rows of every {k}-th round from round 0 and of the last round (<code>--rows-every {k}</code>); everything above is over every round.</p>"
            );
        }
        if let Some(adv) = s["adversaries"].as_array().filter(|a| !a.is_empty()) {
            h.push_str("<p>Adversaries: ");
            let list: Vec<String> = adv
                .iter()
                .map(|a| match a["transport"].as_str() {
                    Some(t) => format!(
                        "node {} ({}; on the transport: {})",
                        num(&a["node"]),
                        num(&a["detail"]),
                        esc(t)
                    ),
                    None => format!("node {} ({})", num(&a["node"]), num(&a["detail"])),
                })
                .collect();
            h.push_str(&list.join(", "));
            h.push_str("</p>");
        }
        if let Some(nz) = s.get("noise").filter(|n| n.is_object()) {
            let _ = write!(
                h,
                "<p>Noisy plant: the errors do not go to 0 (no convergence is expected). Mean-square modal errors over rounds {} to {} ({} rounds), beside the centralized Kalman filter over every regular node's measurements (no network, no adversary); largest regular node MSE / centralized prediction: <b>{}</b>.</p>",
                num(&nz["from_round"]),
                s["rounds"].as_u64().map_or("?".into(), |r| r.saturating_sub(1).to_string()),
                num(&nz["rounds_counted"]),
                num(&nz["max_mse_ratio"])
            );
            if let Some(c) = nz["centralized"].as_array() {
                h.push_str("<table><tr><th>mode</th><th>centralized MSE, measured</th><th>Riccati prediction</th></tr>");
                for m in c {
                    let _ = write!(
                        h,
                        "<tr><td>{}</td><td>{}</td><td>{}</td></tr>",
                        num(&m["mode"]),
                        num(&m["measured_mse"]),
                        num(&m["predicted_mse"])
                    );
                }
                h.push_str("</table>");
            }
            let t = &nz["theory"];
            if t.is_object() {
                let _ = write!(
                    h,
                    "<p>Theory (docs/model.md, \"What the theory gives with noise\"): {} (node, mode) pairs predicted exactly by their local observer's Lyapunov equation, measured / predicted {} to {} (one run's time average); {} of {} consensus bounds (hull argument) hold, largest measured / bound {}; no statement for {} pairs{}.</p>",
                    num(&t["exact"]),
                    num(&t["exact_ratio_min"]),
                    num(&t["exact_ratio_max"]),
                    num(&t["bounds_hold"]),
                    num(&t["bounds"]),
                    num(&t["bound_ratio_max"]),
                    num(&t["no_statement"]),
                    t["reasons"]
                        .as_array()
                        .filter(|r| !r.is_empty())
                        .map(|r| format!(
                            " ({})",
                            esc(&r.iter().map(num).collect::<Vec<_>>().join("; "))
                        ))
                        .unwrap_or_default()
                );
            }
            if let Some(nodes) = nz["per_node"].as_array() {
                h.push_str("<div class=\"scroll\"><table><tr><th>node</th><th class=\"l\">role</th><th class=\"l\">MSE per mode</th><th class=\"l\">ratio to the centralized prediction</th><th class=\"l\">theory per mode</th></tr>");
                let list = |v: &Value| {
                    v.as_array()
                        .map(|a| a.iter().map(num).collect::<Vec<_>>().join(", "))
                        .unwrap_or_default()
                };
                for n in nodes {
                    let theory = n["theory"]
                        .as_array()
                        .zip(n["theory_mse"].as_array())
                        .map(|(k, v)| {
                            k.iter()
                                .zip(v)
                                .map(|(k, v)| match k.as_str() {
                                    Some("exact") => format!("= {}", num(v)),
                                    Some("bound") => format!("&le; {}", num(v)),
                                    _ => "-".to_string(),
                                })
                                .collect::<Vec<_>>()
                                .join(", ")
                        })
                        .unwrap_or_default();
                    let _ = write!(
                        h,
                        "<tr><td>{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td></tr>",
                        num(&n["node"]),
                        num(&n["role"]),
                        list(&n["mse"]),
                        list(&n["ratio"]),
                        theory
                    );
                }
                h.push_str("</table></div>");
            }
        }
        if let Some(p) = s.get("processes").filter(|p| p.is_object()) {
            let _ = write!(
                h,
                "<p>Processes: run {}, {} rounds completed; crashed: {}; frames failing authentication {}, undecodable {}, IPC losses {}.</p>",
                num(&p["run_id"]),
                num(&p["rounds_completed"]),
                crashed_text(&p["crashed"]),
                num(&p["auth_failures"]),
                num(&p["bad_frames"]),
                num(&p["ipc_losses"])
            );
            if let Some(r) = p.get("refused").filter(|r| r.is_object()) {
                let causes = [
                    "undecodable",
                    "wrong_run",
                    "bad_mac",
                    "oversized",
                    "replayed",
                ];
                h.push_str("<table><tr><th>refused by</th>");
                for c in causes {
                    let _ = write!(h, "<th>{}</th>", c.replace('_', " "));
                }
                h.push_str("</tr>");
                let by = p["refused_by"].as_array().cloned().unwrap_or_default();
                for row in by.iter().chain([r]) {
                    let who = row["process"].as_str().unwrap_or("all processes");
                    let _ = write!(h, "<tr><td>{}</td>", esc(who));
                    for c in causes {
                        let _ = write!(h, "<td>{}</td>", num(&row[c]));
                    }
                    h.push_str("</tr>");
                }
                h.push_str("</table>");
            }
            if let Some(d) = p.get("deadline").filter(|d| d.is_object()) {
                deadline_section(&mut h, d);
            }
        }
        let c = &s["channel"];
        let _ = write!(
            h,
            "<p>Channel {}: {} sent, {} delivered ({} of them delayed by the channel model), {} dropped, {} in flight at the end.</p>",
            num(&c["model"]),
            num(&c["sent"]),
            num(&c["delivered"]),
            num(&c["delayed"]),
            num(&c["dropped"]),
            num(&c["in_flight"])
        );
        if c["model"]
            .as_str()
            .is_some_and(|m| m.starts_with("erasure-delay"))
        {
            let _ = write!(h, "<p>{}.</p>", crate::summary::REPLAYS_COUNTED);
        }
    }
    for (img, caption) in [
        ("errors", "Largest relative modal error of every regular node, coloured by MEDAG level; dashed lines, where drawn: the Theorem 1 bound per level on the modes of Omega_U, which it bounds (drawn for SW-LFSE and the median when check's guarantee holds on a windowed channel; no lower than the rounding floor, under which errors are floating-point rounding); the curves are over every mode, so a stable mode a node runs open loop, or a source's observer transient, may lie above it; the Theorem 1 figures below compare each mode with its own bound"),
        ("pbar", "Effective erasure probability rho^2 pbar against p"),
        ("sweep", "Sweep: measured growth factor of the absolute mean-square modal error per round, beside rho^2 pbar"),
        ("sweep-growth", "Sweep: measured growth factor against rho^2 pbar (Theorem 2 predicts decay left of 1)"),
        ("sweep-mse", "Sweep: absolute mean-square modal error at the chosen rounds"),
        ("sweep-mse-ratio", "Sweep, noisy plant: the regular nodes' steady-state MSE as a ratio to the centralized Kalman filter's prediction (the price of the network and of resilience); points without a steady state are listed above the plot, not drawn"),
        ("graph", "Communication graph"),
    ] {
        if img == "graph" && !dir.join("graph.svg").exists() && dir.join("graph.dot").exists() {
            let _ = write!(
                h,
                "<h2>Communication graph</h2><p class=\"missing\">{}</p>",
                esc(&graphviz)
            );
            continue;
        }
        let svg = format!("{img}.svg");
        let png = format!("{img}.png");
        let file = if dir.join(&svg).exists() {
            svg
        } else if dir.join(&png).exists() {
            png
        } else {
            continue;
        };
        let _ = write!(h, "<h2>{}</h2><p><img src=\"{file}\" alt=\"{}\"></p>", esc(caption), esc(caption));
    }
    let mut rates: Vec<(u64, String)> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter_map(|n| {
                    let mode = n.strip_prefix("theorem1-mode-")?.strip_suffix(".svg")?;
                    Some((mode.parse().ok()?, n.clone()))
                })
                .collect()
        })
        .unwrap_or_default();
    rates.sort();
    for (mode, file) in rates {
        let caption = format!("Theorem 1 on mode {mode} (a complex pair's figure is named by its first mode): per MEDAG level, the worst absolute error of its regular nodes (solid) and the level's bound (dashed, the same colour), drawn where summary.json's theorem1 compares them; level 0 is the sources, whose bound beta gamma^k is the fit");
        let _ = write!(
            h,
            "<h2>{c}</h2><p><img src=\"{f}\" alt=\"{c}\"></p>",
            c = esc(&caption),
            f = esc(&file)
        );
    }
    let mut medags: Vec<String> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with("medag-mode-") && n.ends_with(".svg"))
                .collect()
        })
        .unwrap_or_default();
    medags.sort();
    for m in medags {
        let mode = m.trim_start_matches("medag-mode-").trim_end_matches(".svg");
        let _ = write!(
            h,
            "<h2>MEDAG of mode {m2}</h2><p><img src=\"{f}\" alt=\"MEDAG of mode {m2}\"></p>",
            m2 = esc(mode),
            f = esc(&m)
        );
    }
    if let Ok(check) = std::fs::read_to_string(dir.join("check.txt")) {
        let _ = write!(h, "<h2>Design-phase check</h2><pre>{}</pre>", esc(&check));
    }
    for table in ["pbar-table.csv", "sweep.csv", "mss.csv"] {
        if let Ok(csv) = std::fs::read_to_string(dir.join(table)) {
            let _ = write!(h, "<h2>{table}</h2><div class=\"scroll\"><table>");
            let mut head: Vec<String> = Vec::new();
            for (i, line) in csv.lines().enumerate() {
                let cells = csv_cells(line);
                h.push_str("<tr>");
                if i == 0 {
                    for cell in &cells {
                        let _ = write!(h, "<th>{}</th>", esc(cell));
                    }
                    head = cells;
                } else {
                    for (c, cell) in cells.iter().enumerate() {
                        let name = head.get(c).map_or("", String::as_str);
                        let class = if name.ends_with("note") || name == "error" {
                            " class=\"note\""
                        } else if cell.parse::<f64>().is_err() {
                            " class=\"l\""
                        } else {
                            ""
                        };
                        let _ = write!(h, "<td{class}>{}</td>", esc(&short_number(cell)));
                    }
                }
                h.push_str("</tr>");
            }
            h.push_str("</table></div>");
        }
    }
    if let Some(s) = &summary {
        if let Some(all) = s["per_node"].as_array() {
            let (nodes, note) = worst_nodes(
                all,
                "final_max_mode_error",
                "final max relative modal error",
            );
            h.push_str("<h2>Nodes</h2>");
            h.push_str(&note);
            h.push_str("<table><tr><th>node</th><th class=\"l\">role</th><th>final max relative modal error</th><th>final whole-state absolute error</th><th class=\"l\">levels (mode: level)</th><th>observer radius</th><th>refused</th><th>open-loop updates</th></tr>");
            for n in nodes {
                let levels: Vec<String> = n["modes"]
                    .as_array()
                    .map(|m| {
                        m.iter()
                            .map(|x| format!("{}: {}", num(&x["mode"]), num(&x["level"])))
                            .collect()
                    })
                    .unwrap_or_default();
                let r = &n["counters"];
                let refused = [
                    "undecodable",
                    "malformed",
                    "future_stamps",
                    "non_finite_values",
                ]
                .iter()
                .map(|k| r[k].as_u64().unwrap_or(0))
                .fold(0u64, u64::saturating_add);
                let _ = write!(
                    h,
                    "<tr><td>{}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td class=\"l\">{}</td><td>{}</td><td>{refused}</td><td>{}</td></tr>",
                    num(&n["node"]),
                    num(&n["role"]),
                    num(&n["final_max_mode_error"]),
                    num(&n["final_abs_error"]),
                    esc(&levels.join(", ")),
                    num(&n["observer_spectral_radius"]),
                    num(&r["open_loop_updates"]),
                );
            }
            h.push_str("</table>");
        }
    }
    // The files that are really here, as links.
    let mut files: Vec<String> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(Result::ok)
                .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n != "index.html")
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    let links: Vec<String> = files
        .iter()
        .map(|f| format!("<a href=\"{0}\">{0}</a>", esc(f)))
        .collect();
    let _ = writeln!(
        h,
        "<p>Files beside this page: {}.</p></body></html>",
        links.join(", ")
    );
    let path = dir.join("index.html");
    std::fs::write(&path, h).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// One CSV line's cells, with RFC 4180 quoting (sweep notes hold commas).
pub(crate) fn csv_cells(line: &str) -> Vec<String> {
    let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            (c, _) => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// A number cell shortened to 4 significant digits (text cells as they are).
fn short_number(cell: &str) -> String {
    match cell.parse::<f64>() {
        Ok(v) if cell.contains('.') || cell.contains('e') => {
            if v == 0.0 || (1e-3..1e4).contains(&v.abs()) {
                let s = format!("{v:.4}");
                let s = s.trim_end_matches('0').trim_end_matches('.');
                s.to_string()
            } else {
                format!("{v:.3e}")
            }
        }
        _ => cell.to_string(),
    }
}

/// `processes.deadline`: the real network as the paper's erasure-and-delay channel.
fn deadline_section(h: &mut String, d: &Value) {
    let t = &d["network"];
    let ci = t["loss_ci95"].as_array().cloned().unwrap_or_default();
    let _ = write!(
        h,
        "<h3>Deadline rounds: what the network did</h3><p>Rounds of {} ms, late window {} rounds. Over every link that reported: {} frames, {} on time, {} late (past their round's deadline, inside the window), {} lost ({} of them came after the window); loss rate {} (95 % interval {} to {}). Reports recorded late: {}; nodes without network counts: {}.</p>",
        num(&d["period_ms"]),
        num(&d["window"]),
        num(&t["frames"]),
        num(&t["on_time"]),
        num(&t["late"]),
        num(&t["lost"]),
        num(&t["expired"]),
        num(&t["loss_rate"]),
        ci.first().map(num).unwrap_or_default(),
        ci.get(1).map(num).unwrap_or_default(),
        num(&d["late_reports"]),
        esc(&d["unreported_links"].to_string()),
    );
    h.push_str("<table><tr><th>node</th><th>reports missing</th><th>loss rate of its in-links</th><th>open-loop fraction (measured)</th><th>pbar (Theorem 2, from the measured loss)</th><th>measurements lost (predicted instead)</th></tr>");
    let all = d["per_node"].as_array().cloned().unwrap_or_default();
    let (nodes, note) = worst_nodes(&all, "in_loss_rate", "loss rate of its in-links");
    h.push_str(&note);
    for n in nodes {
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            num(&n["node"]),
            num(&n["missing_reports"]),
            num(&n["in_loss_rate"]),
            num(&n["open_loop_fraction"]),
            num(&n["pbar_predicted"]),
            num(&n["measurements_predicted"])
        );
    }
    h.push_str("</table>");
    let links = d["per_link"].as_array().cloned().unwrap_or_default();
    // Large graphs: the links that were not perfect only.
    let shown: Vec<&Value> = links
        .iter()
        .filter(|l| {
            links.len() <= 200
                || l["lost"].as_u64().unwrap_or(0) > 0
                || l["late_mean_rounds"].as_f64().unwrap_or(0.0) > 0.0
        })
        .collect();
    let _ = write!(
        h,
        "<div class=\"scroll\"><table><tr><th>link</th><th>on time</th><th>late by 1, 2, .. rounds</th><th>mean lateness</th><th>lost</th><th>after the window</th><th>loss rate</th><th>delay bound (rounds)</th><th>values used (MEDAG link)</th></tr>"
    );
    for l in shown {
        let late: Vec<String> = l["late"]
            .as_array()
            .cloned()
            .unwrap_or_default()
            .iter()
            .map(num)
            .collect();
        let _ = write!(
            h,
            "<tr><td>{} &rarr; {}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            num(&l["from"]),
            num(&l["to"]),
            num(&l["on_time"]),
            esc(&late.join(", ")),
            num(&l["late_mean_rounds"]),
            num(&l["lost"]),
            num(&l["expired"]),
            num(&l["loss_rate"]),
            num(&l["age_bound"]),
            match l["in_medag"].as_bool() {
                Some(true) => "yes",
                Some(false) => "no",
                None => "",
            }
        );
    }
    h.push_str("</table></div>");
}

/// `processes.crashed` as words.
fn crashed_text(v: &Value) -> String {
    match v.as_array() {
        Some(a) if !a.is_empty() => a
            .iter()
            .map(|c| format!("node {} from round {}", num(&c["node"]), num(&c["round"])))
            .collect::<Vec<_>>()
            .join(", "),
        _ => "none".into(),
    }
}

/// Largest DOT file rendered to SVG, in bytes, and the time one may take.
const DOT_MAX_BYTES: u64 = 400_000;
const DOT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(20);

/// What became of one DOT file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dot {
    Rendered,
    NoGraphviz,
    TooLarge,
    TimedOut,
    Failed,
}

/// Renders `dot` to the `.svg` beside it with Graphviz, within [`DOT_TIMEOUT`] and for
/// files of at most [`DOT_MAX_BYTES`]: a large graph never hangs a command.
pub fn render_dot(dot: &Path) -> Dot {
    if std::fs::metadata(dot).map_or(true, |m| m.len() > DOT_MAX_BYTES) {
        return Dot::TooLarge;
    }
    let svg = dot.with_extension("svg");
    let Ok(mut child) = std::process::Command::new("dot")
        .arg("-Tsvg")
        .arg(dot)
        .arg("-o")
        .arg(&svg)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
    else {
        return Dot::NoGraphviz;
    };
    let start = std::time::Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(st)) if st.success() => return Dot::Rendered,
            Ok(Some(_)) => {
                let _ = std::fs::remove_file(&svg);
                return Dot::Failed;
            }
            Ok(None) if start.elapsed() < DOT_TIMEOUT => {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                let _ = std::fs::remove_file(&svg);
                return Dot::TimedOut;
            }
        }
    }
}

/// Renders every `*.dot` in `dir` without an `.svg` beside it ([`render_dot`]); returns what
/// to tell the reader about graphs that have no picture.
pub fn render_dot_files(dir: &Path) -> String {
    let mut dots: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "dot"))
                .filter(|p| !p.with_extension("svg").exists())
                .collect()
        })
        .unwrap_or_default();
    dots.sort();
    let mut skipped = Vec::new();
    for dot in dots {
        let name = dot
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        match render_dot(&dot) {
            Dot::Rendered => {}
            Dot::NoGraphviz => {
                return "Graphviz's `dot` is not installed: the graph is in the .dot files beside this page (apt-get install graphviz, then `orchestrator report DIR` draws it)".into();
            }
            Dot::TooLarge => skipped.push(format!("{name} (too large to lay out quickly)")),
            Dot::TimedOut => skipped.push(format!(
                "{name} (Graphviz took longer than {} s)",
                DOT_TIMEOUT.as_secs()
            )),
            Dot::Failed => skipped.push(format!("{name} (Graphviz failed)")),
        }
    }
    if skipped.is_empty() {
        "the graph has no picture: its .dot file is beside this page".into()
    } else {
        format!(
            "not drawn: {}; the .dot files are beside this page",
            skipped.join(", ")
        )
    }
}

#[cfg(test)]
mod tests {
    use super::page_summary;
    use serde_json::{json, Value};

    /// A large network's page lists the nodes with the largest error (all of them below the
    /// cap), in node order, and says so; a node without the value counts as the worst.
    #[test]
    fn a_large_networks_page_lists_its_worst_nodes() {
        let small: Vec<Value> = (0..5).map(|i| json!({"node": i, "e": i})).collect();
        let (rows, note) = super::worst_nodes(&small, "e", "error");
        assert_eq!(rows.len(), 5);
        assert!(note.is_empty());
        let n = 3 * super::NODE_ROWS;
        let mut big: Vec<Value> = (0..n)
            .map(|i| json!({"node": i, "e": ((i * 7919) % n) as f64}))
            .collect();
        big[5] = json!({"node": 5, "e": null});
        let (rows, note) = super::worst_nodes(&big, "e", "error");
        assert_eq!(rows.len(), super::NODE_ROWS);
        assert!(
            note.contains(&format!("of {n} nodes with the largest error")),
            "{note}"
        );
        let ids: Vec<u64> = rows.iter().map(|r| r["node"].as_u64().unwrap()).collect();
        assert!(ids.windows(2).all(|w| w[0] < w[1]), "node order");
        assert!(ids.contains(&5), "the node without a value is listed");
        let shown_min = rows
            .iter()
            .filter_map(|r| r["e"].as_f64())
            .fold(f64::INFINITY, f64::min);
        let hidden_max = big
            .iter()
            .filter(|b| !ids.contains(&b["node"].as_u64().unwrap()))
            .filter_map(|b| b["e"].as_f64())
            .fold(0.0, f64::max);
        assert!(shown_min > hidden_max, "{shown_min} {hidden_max}");
    }

    /// A summary edited to hold what the tool never writes there is named by its field:
    /// `"rounds": -1` gave a page of "-1 rounds". Fields it lacks (an older version's) and
    /// nulls where a number may be NaN pass.
    #[test]
    fn an_edited_summary_is_named_by_its_field() {
        let good = json!({
            "scenario": "s", "converged": true, "rounds": 10, "tolerance": 1e-6,
            "final_max_mode_error": null, "worst_mode": null, "settled_from_round": 3,
            "per_node": [{"node": 0, "role": "regular", "modes": [{"mode": 0, "lambda": -0.5, "level": null}],
                          "counters": {"messages": 4}}],
            "channel": {"sent": 3, "per_link": [{"from": -1}]},
        });
        assert_eq!(super::summary_problem(&good), None);
        for (path, bad, says) in [
            (
                "/rounds",
                json!(-1),
                "`rounds` is -1, not a whole number, 0 or more",
            ),
            ("/rounds", json!(2.5), "`rounds` is 2.5, not a whole number"),
            (
                "/rounds",
                json!("10"),
                "`rounds` is \"10\", not a whole number",
            ),
            (
                "/converged",
                json!("yes"),
                "`converged` is \"yes\", not true or false",
            ),
            (
                "/tolerance",
                json!(-1e-6),
                "`tolerance` is -1e-6, not a number 0 or more",
            ),
            ("/scenario", json!(3), "`scenario` is 3, not a string"),
            (
                "/settled_from_round",
                json!(-3),
                "`settled_from_round` is -3, not a whole number, 0 or more or null",
            ),
            (
                "/worst_mode",
                json!({"node": "a"}),
                "`worst_mode.node` is \"a\"",
            ),
            (
                "/per_node",
                json!({"node": 0}),
                "`per_node` is {\"node\":0}, not a list",
            ),
            ("/per_node/0/node", json!(-2), "`per_node[0].node` is -2"),
            (
                "/per_node/0/modes/0/lambda",
                json!("x"),
                "`per_node[0].modes[0].lambda` is \"x\", not a number or null",
            ),
            (
                "/per_node/0/counters/messages",
                json!(-4),
                "`per_node[0].counters.messages` is -4",
            ),
            ("/channel/sent", json!(true), "`channel.sent` is true"),
            (
                "/per_node/0",
                Value::from(vec![0; 30]),
                "`per_node[0]` is a list of 30, not an object",
            ),
        ] {
            let mut v = good.clone();
            *v.pointer_mut(path).expect(path) = bad;
            let got = super::summary_problem(&v).unwrap_or_default();
            assert!(got.starts_with(says), "{path}: {got}");
        }
        assert!(super::summary_problem(&json!([1])).is_some());
    }

    /// What `summary_problem` checks is what the tool writes: every field it names is in a
    /// real run's summary (a simulation, a noisy one, and a run of processes with every
    /// list filled) and of the kind it says.
    #[test]
    fn the_checked_summary_fields_are_those_the_tool_writes() {
        use crate::summary::{
            Crash, DeadlineNode, DeadlineSummary, NetLinkSummary, ProcessInfo, ProcessRefusals,
        };
        let dir = std::env::temp_dir().join(format!("secest-report-fields-{}", std::process::id()));
        for name in ["quickstart", "noisy-plant"] {
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            let text = scenario::embedded(name).unwrap();
            let loaded = scenario::parse(text, name).unwrap();
            let rows = crate::stream::RowOptions {
                keep_estimates: false,
                every: 1000,
            };
            let mut result = crate::summary::simulate(&loaded, rows, 1, &dir).unwrap();
            let s = &mut result.summary;
            assert!(!s.adversaries.is_empty(), "{name}");
            for a in &mut s.adversaries {
                a.transport = Some("silent".into());
            }
            s.theorem1_not_checked = Some("a reason".into());
            s.processes = Some(ProcessInfo {
                aborted: Some("stopped".into()),
                crashed: vec![Crash { node: 1, round: 2 }],
                refused_by: vec![ProcessRefusals {
                    process: "plant".into(),
                    refused: Default::default(),
                }],
                leftover_shm: vec!["x".into()],
                deadline: Some(DeadlineSummary {
                    per_link: vec![NetLinkSummary {
                        late: vec![1],
                        ..Default::default()
                    }],
                    unreported_links: vec![3],
                    per_node: vec![DeadlineNode {
                        measurements_predicted: Some(1),
                        ..Default::default()
                    }],
                    ..Default::default()
                }),
                ..Default::default()
            });
            let v: Value = serde_json::from_str(&crate::json::to_string(&*s).unwrap()).unwrap();
            if name == "noisy-plant" {
                assert!(v["noise"].is_object());
            }
            let mut fields = super::SUMMARY.to_vec();
            // (Quickstart has no noise; the noisy plant no Theorem 1.)
            let absent = if name == "quickstart" {
                "noise"
            } else {
                "theorem1"
            };
            assert!(v[absent].is_null(), "{name}: {absent}");
            assert!(!v[if name == "quickstart" {
                "theorem1"
            } else {
                "noise"
            }]
            .is_null());
            fields.retain(|(k, _)| *k != absent);
            let fields: &'static [(&str, super::Want)] = Box::leak(fields.into_boxed_slice());
            assert_eq!(
                super::mismatch(&v, super::Want::Fields(fields), "", true),
                None,
                "{name}"
            );
            assert_eq!(super::summary_problem(&v), None, "{name}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The page's summary is the file's, less `channel.per_link` only.
    #[test]
    fn the_page_reads_the_summary_without_the_per_link_counts() {
        let full = json!({
            "scenario": "s",
            "per_link": [1, 2],
            "per_node": [{"node": 0, "counters": {"per_link": 3}}],
            "channel": {"model": "erasure", "sent": 10, "per_link": [{"from": 1, "to": 0}], "dropped": 2},
            "process": {"deadline": {"per_link": [{"late": 1}]}},
        });
        let text = serde_json::to_string_pretty(&full).expect("json");
        let got = page_summary(&text).expect("parsed");
        let mut want = full.clone();
        want["channel"]
            .as_object_mut()
            .expect("object")
            .remove("per_link");
        assert_eq!(got, want);
        assert_eq!(got["channel"]["sent"], 10);
        assert_eq!(got["channel"]["per_link"], Value::Null);
        // Not JSON, or JSON and more: no summary.
        assert_eq!(page_summary("{\"a\": "), None);
        assert_eq!(page_summary("{\"a\": 1} x"), None);
        assert_eq!(page_summary(""), None);
    }
}
