use super::*;

const MINIMAL: &str = r#"
rounds = 10
f = 0
[system]
A = [[2.0, 0.0], [0.0, 0.5]]
x0 = [1.0, 1.0]
[[sensors]]
nodes = [0]
C = [[1.0, 0.0]]
[graph]
kind = "complete"
nodes = 3
"#;

fn err(text: &str) -> ScenarioError {
    match parse(text, "bad.toml") {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(e) => e,
    }
}

#[test]
fn every_embedded_config_parses() {
    for (name, text) in EMBEDDED {
        let l = parse(text, name).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            &l.scenario.name, name,
            "the `name` field matches the file name"
        );
        assert!(l.description.is_some(), "{name} has a description");
    }
}

#[test]
fn minimal_file_and_defaults() {
    let l = parse(MINIMAL, "min.toml").unwrap();
    let s = l.scenario;
    assert_eq!(s.name, "min");
    assert_eq!(s.rule, Rule::SwLfse);
    assert_eq!(s.m, 2);
    assert_eq!(s.channel, ChannelModel::Perfect);
    assert_eq!(s.seed, 0);
    assert_eq!(s.tolerance, 1e-6);
    assert_eq!(s.system.c(1).nrows(), 0);
}

#[test]
fn errors_name_the_file_and_the_field() {
    let e = err(&MINIMAL.replace("[[2.0, 0.0], [0.0, 0.5]]", "[[2.0, 0.0], [0.0, 0.5, 1.0]]"));
    assert_eq!(e.field.as_deref(), Some("system.A"));
    assert!(
        e.to_string()
            .starts_with("bad.toml: field `system.A`: row 1 has 3 entries, expected 2"),
        "{e}"
    );

    let e = err(&MINIMAL.replace("C = [[1.0, 0.0]]", "C = [[1.0, 0.0, 3.0]]"));
    assert_eq!(e.field.as_deref(), Some("sensors[0].C"));

    let e = err(&MINIMAL.replace("nodes = [0]", "nodes = [5]"));
    assert_eq!(e.field.as_deref(), Some("sensors[0].nodes"));
    assert!(e.message.contains("node 5 does not exist"));

    let e = err(&MINIMAL.replace("x0 = [1.0, 1.0]", "x0 = [1.0]"));
    assert_eq!(e.field.as_deref(), Some("system.x0"));

    // A complex pair is accepted (beyond Assumption 1); the same pair twice is not.
    let rotation = MINIMAL.replace("[[2.0, 0.0], [0.0, 0.5]]", "[[0.0, -1.0], [1.0, 0.0]]");
    assert!(parse(&rotation, "rotation").is_ok());
    let twice = MINIMAL
        .replace(
            "[[2.0, 0.0], [0.0, 0.5]]",
            "[[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, -1.0], [0.0, 0.0, 1.0, 0.0]]",
        )
        .replace("x0 = [1.0, 1.0]", "x0 = [1.0, 1.0, 1.0, 1.0]")
        .replace("C = [[1.0, 0.0]]", "C = [[1.0, 0.0, 0.0, 0.0]]");
    let e = err(&twice);
    assert_eq!(e.field.as_deref(), Some("system.A"));
    assert!(
        e.message.contains("twice") && e.message.contains("complex"),
        "{e}"
    );

    let e = err(&MINIMAL.replace("[[2.0, 0.0], [0.0, 0.5]]", "[[2.0, 1.0], [0.0, 2.0]]"));
    assert!(e.message.contains("repeated"), "{e}");

    let e = err(&MINIMAL.replace("rounds = 10", "rounds = 10\nrouns = 3"));
    assert!(e.message.contains("rouns"), "unknown keys are named: {e}");

    let e = err(&MINIMAL.replace("kind = \"complete\"", "kind = \"hypercube\""));
    assert!(
        e.message.contains("hypercube") && e.message.contains("random-robust"),
        "{e}"
    );

    let e = err(&format!(
        "{MINIMAL}\n[channel]\nmodel = \"erasure\"\np = 1.5\n"
    ));
    assert_eq!(e.field.as_deref(), Some("channel"));
    assert!(e.message.contains("probability"), "{e}");

    let e = err(&format!(
        "{MINIMAL}\n[[adversary]]\nnodes = [1]\nstrategy = \"bias\"\noffest = 2.0\n"
    ));
    assert!(e.message.contains("offest"), "{e}");

    let e = err(&format!(
        "{MINIMAL}\n[[adversary]]\nnodes = [1]\nstrategy = \"silent\"\n[[adversary]]\nnodes = [1, 2]\nstrategy = \"constant\"\nvalue = 1.0\n"
    ));
    assert_eq!(e.field.as_deref(), Some("adversary[1].nodes"));
    assert!(
        e.message.contains("already compromised by adversary[0]"),
        "{e}"
    );

    let e = err(&format!(
        "{MINIMAL}\n[[adversary]]\nnodes = \"0..x\"\nstrategy = \"silent\"\n"
    ));
    assert!(e.message.contains("not a node list"), "{e}");

    let e = err("this is not toml = = =");
    assert!(e.to_string().starts_with("bad.toml: "), "{e}");

    let e = err(&MINIMAL.replace("rounds = 10", "rounds = 0"));
    assert_eq!(e.field.as_deref(), Some("rounds"));

    // A misspelt tag is named on its line (serde says only "missing field" at the header).
    for (table, typo, tag) in [
        (
            "[channel]\nmodle = \"erasure\"\np = 0.2\n",
            "modle",
            "model",
        ),
        (
            "[[adversary]]\nnodes = [1]\nstartegy = \"silent\"\n",
            "startegy",
            "strategy",
        ),
    ] {
        let e = err(&format!("{MINIMAL}\n{table}"));
        assert!(
            e.message.contains(&format!(
                "unknown field `{typo}`: is it a misspelt `{tag}`?"
            )),
            "{e}"
        );
        assert!(
            e.message.contains(&format!("| {typo} = ")),
            "on its own line: {e}"
        );
    }
    let e = err(&MINIMAL.replace("kind = \"complete\"", "knd = \"complete\""));
    assert!(e.message.contains("misspelt `kind`"), "{e}");
    // No key near the tag: what is missing, and what it is for.
    let e = err(&format!("{MINIMAL}\n[channel]\np = 0.2\n"));
    assert!(
        e.message.contains("the table needs `model = \"...\"`"),
        "{e}"
    );

    // A value of the wrong type in a tagged table: serde says it at the header, without the
    // key; the key is named, on its line.
    for (table, key) in [
        ("[channel]\nmodel = \"erasure\"\np = \"0.1\"\n", "p"),
        (
            "[[adversary]]\nnodes = [1]\nstrategy = \"bias\"\noffset = \"big\"\n",
            "offset",
        ),
        (
            "[[adversary]]\nnodes = [1]\nstrategy = \"silent\"\n[[adversary]]\nnodes = [2]\nstrategy = \"stealthy\"\nside = \"middle\"\n",
            "side",
        ),
        (
            "[[adversary]]\nstrategy = \"conflicting-source\"\nx0 = [\n  1.0,\n  \"a\",\n]\nnodes = [1]\n",
            "x0",
        ),
    ] {
        let e = err(&format!("{MINIMAL}\n{table}"));
        assert!(e.message.contains(&format!("`{key}`: ")), "{e}");
        assert!(
            e.message.contains(&format!("| {key} = ")),
            "on its own line: {e}"
        );
    }
    // A node list of the wrong form says what a node list is, on its line.
    for (nodes, want) in [
        ("6", "expected a node list: [ids]"),
        ("[-1]", "invalid value: integer `-1`, expected a node id"),
        ("[0.5]", "invalid type: floating point"),
    ] {
        let e = err(&format!(
            "{MINIMAL}\n[[adversary]]\nstrategy = \"silent\"\nnodes = {nodes}\n"
        ));
        assert!(e.message.contains(want), "{nodes}: {e}");
        assert!(
            e.message.contains(&format!("| nodes = {nodes}")),
            "{nodes}: {e}"
        );
    }
    let e = err(&MINIMAL.replace("nodes = [0]", "nodes = 0"));
    assert!(e.message.contains("expected a node list"), "{e}");

    // An unknown key of a later [[adversary]] is shown on its line, not at the first header.
    let e = err(&format!(
        "{MINIMAL}\n[[adversary]]\nnodes = [1]\nstrategy = \"silent\"\n[[adversary]]\nnodes = [2]\nstrategy = \"bias\"\nofset = 2.0\n"
    ));
    assert!(e.message.contains("| ofset = 2.0"), "{e}");
    let e = err(&MINIMAL.replace("nodes = 3", "nodes = -3"));
    assert!(e.message.contains("`nodes`: invalid value"), "{e}");
    // In the file's terms, not Rust's.
    assert!(
        e.message.contains("expected a whole number, 0 or more"),
        "{e}"
    );
    assert!(e.message.contains("| nodes = -3"), "{e}");
    let e = err(&format!(
        "sensors = [1, 2]\n{}",
        MINIMAL.replace("[[sensors]]\nnodes = [0]\nC = [[1.0, 0.0]]", "")
    ));
    assert!(e.message.contains("expected a table"), "{e}");
    assert!(!e.message.contains("Spec"), "{e}");

    // A tolerance that calls an estimate of 0 converged; 0.5 is still taken.
    for bad in ["1.0", "1e308"] {
        let e = err(&format!(
            "{MINIMAL}
[options]
tolerance = {bad}
"
        ));
        assert_eq!(e.field.as_deref(), Some("options.tolerance"));
        assert!(e.message.contains("below 1"), "{e}");
    }
    assert!(parse(
        &format!(
            "{MINIMAL}
[options]
tolerance = 0.5
"
        ),
        "ok"
    )
    .is_ok());

    // Tables that would do nothing: an adversary that never acts, an empty node list.
    for (table, field, want) in [
        (
            "[[adversary]]\nnodes = [1]\nstrategy = \"crash\"\nat = 10\n",
            "adversary[0].at",
            "would never crash",
        ),
        (
            "[[adversary]]\nnodes = [1]\nstrategy = \"opportunist\"\nquorum = 0\n",
            "adversary[0].quorum",
            "0 never attacks",
        ),
        (
            "[[adversary]]\nnodes = []\nstrategy = \"silent\"\n",
            "adversary[0].nodes",
            "empty list",
        ),
    ] {
        let e = err(&format!("{MINIMAL}\n{table}"));
        assert_eq!(e.field.as_deref(), Some(field), "{e}");
        assert!(e.message.contains(want), "{e}");
    }
    let ok = "[[adversary]]\nnodes = [1]\nstrategy = \"crash\"\nat = 9\n";
    assert!(parse(&format!("{MINIMAL}\n{ok}"), "ok").is_ok());
    let e = err(&format!(
        "{MINIMAL}\n[[sensors]]\nnodes = []\nC = [[0.0, 1.0]]\n"
    ));
    assert!(e.message.contains("empty list"), "{e}");
    // An empty name, and invisible characters that reorder a page's text.
    let e = err(&format!("name = \"\"\n{MINIMAL}"));
    assert_eq!(e.field.as_deref(), Some("name"));
    for c in ["\\u202E", "\\uFEFF", "\\u200B"] {
        let e = err(&format!("name = \"run{c}x\"\n{MINIMAL}"));
        assert!(e.message.contains("invisible characters"), "{c}: {e}");
    }

    // A name is printed and put in the pages: no control characters.
    let e = err(&format!("name = \"run\\u0000x\"\n{MINIMAL}"));
    assert_eq!(e.field.as_deref(), Some("name"));
    assert!(e.message.contains("U+0000 at character 3"), "{e}");
}

#[test]
fn node_selectors() {
    let l = parse(
        &format!("{MINIMAL}\n[[adversary]]\nnodes = \"1..=2\"\nstrategy = \"silent\"\n"),
        "x",
    )
    .unwrap();
    assert_eq!(l.scenario.adversary_ids(), vec![1, 2]);
    let l = parse(&MINIMAL.replace("nodes = [0]", "nodes = \"all\""), "x").unwrap();
    assert!((0..3).all(|i| l.scenario.system.c(i).nrows() == 1));
}

#[test]
fn eigenvalue_shorthand() {
    let t = MINIMAL.replace("A = [[2.0, 0.0], [0.0, 0.5]]", "eigenvalues = [2.0, 0.5]");
    let l = parse(&t, "x").unwrap();
    assert_eq!(l.scenario.system.lambdas(), &[2.0, 0.5]);
    let both = MINIMAL.replace(
        "A = [[2.0, 0.0], [0.0, 0.5]]",
        "A = [[1.0]]\neigenvalues = [2.0]",
    );
    assert_eq!(err(&both).field.as_deref(), Some("system"));
}

/// Every number of every embedded config replaced, one at a time, by hostile values: the
/// parser, the design phase and a short simulation return errors or results, never panic.
#[test]
fn hostile_numbers_never_panic() {
    let hostile = [
        "0",
        "-1",
        "1e308",
        "9223372036854775807",
        "18446744073709551615",
        "1e-300",
        "nan",
        "inf",
        "3.5",
        "100000",
    ];
    let mut cases = 0;
    for (name, text) in EMBEDDED {
        // Byte ranges of the numeric literals outside comments.
        let mut spans = Vec::new();
        for (line_start, line) in text.split_inclusive('\n').scan(0, |pos, l| {
            let s = *pos;
            *pos += l.len();
            Some((s, l))
        }) {
            let code = line.split('#').next().unwrap_or("");
            let b = code.as_bytes();
            let mut i = 0;
            while i < b.len() {
                let starts = (b[i].is_ascii_digit() || b[i] == b'-')
                    && (i == 0
                        || !b[i - 1].is_ascii_alphanumeric()
                            && b[i - 1] != b'_'
                            && b[i - 1] != b'.');
                if starts {
                    let mut j = i + 1;
                    while j < b.len()
                        && (b[j].is_ascii_digit() || b[j] == b'.' || b[j] == b'e' || b[j] == b'-')
                    {
                        j += 1;
                    }
                    if j < b.len() && (b[j].is_ascii_alphabetic() || b[j] == b'_') {
                        i = j;
                        continue;
                    }
                    spans.push((line_start + i, line_start + j));
                    i = j;
                } else {
                    i += 1;
                }
            }
        }
        for &(a, b) in &spans {
            for h in hostile {
                let mutated = format!("{}{h}{}", &text[..a], &text[b..]);
                cases += 1;
                let outcome = std::panic::catch_unwind(|| {
                    if let Ok(l) = parse(&mutated, name) {
                        let mut sc = l.scenario;
                        sc.rounds = sc.rounds.min(12);
                        if sc.graph.len() <= 200 {
                            if let Ok(d) = secest::sim::Design::new(&sc) {
                                let _ = secest::sim::simulate(&sc, &d, &mut ());
                            }
                        }
                    }
                });
                assert!(
                    outcome.is_ok(),
                    "{name}: replacing `{}` by `{h}` panicked",
                    &text[a..b]
                );
            }
        }
    }
    assert!(cases > 1000, "only {cases} mutations");
}

#[test]
fn huge_node_selectors_are_errors() {
    for sel in [
        "\"0..=9223372036854775807\"",
        "\"0..=4000000000\"",
        "\"5..3\"",
        "\"2..=1\"",
        "\"0..99\"",
    ] {
        let t = MINIMAL.replace("nodes = [0]", &format!("nodes = {sel}"));
        let r = std::panic::catch_unwind(|| parse(&t, "x"));
        assert!(r.is_ok(), "{sel} panicked");
    }
    let t = MINIMAL.replace("nodes = [0]", "nodes = \"0..=4000000000\"");
    assert!(err(&t).message.contains("names node 4000000000"));
    let t = MINIMAL.replace("f = 0", "f = 200000");
    assert_eq!(err(&t).field.as_deref(), Some("f"));
    let t = format!("{MINIMAL}\n[algorithm]\nm = 100000\n");
    assert_eq!(err(&t).field.as_deref(), Some("algorithm.m"));
}

#[test]
fn channel_aware_strategies_parse_with_their_defaults() {
    let one = |strategy: &str| {
        let text = format!("{MINIMAL}\n[[adversary]]\nnodes = [1]\n{strategy}\n");
        let text = text.replace("f = 0", "f = 1");
        parse(&text, "adv.toml")
            .unwrap_or_else(|e| panic!("{e}"))
            .scenario
            .adversaries
    };
    assert_eq!(
        one("strategy = \"opportunist\""),
        vec![(
            1,
            Strategy::Opportunist {
                offset: 1.0,
                quorum: 3
            }
        )],
        "quorum defaults to 2f + 1"
    );
    assert_eq!(
        one("strategy = \"opportunist\"\noffset = 50.0\nquorum = 1"),
        vec![(
            1,
            Strategy::Opportunist {
                offset: 50.0,
                quorum: 1
            }
        )]
    );
    assert_eq!(
        one("strategy = \"freshest\"\noffset = -2.5"),
        vec![(1, Strategy::Freshest { offset: -2.5 })]
    );
    let e = err(&format!(
        "{MINIMAL}\n[[adversary]]\nnodes = [1]\nstrategy = \"freshest\"\nquorum = 2\n"
    ));
    assert!(e.message.contains("quorum"), "{e}");
    let e = err(&format!(
        "{MINIMAL}\n[[adversary]]\nnodes = [1]\nstrategy = \"opportunist\"\noffset = inf\n"
    ));
    assert!(e.message.contains("finite"), "{e}");
}

#[test]
fn an_unknown_key_of_a_tagged_table_is_shown_on_its_own_line() {
    // serde reports an internally tagged enum's unknown field at the table's header.
    let graph = MINIMAL.replace("nodes = 3\n", "nodes = 3\n\"extra\" = 1\n");
    let e = err(&graph).to_string();
    assert!(e.contains("at line 13, column 1"), "{e}");
    assert!(e.contains("13 | \"extra\" = 1\n   | ^^^^^^^"), "{e}");
    assert!(e.contains("unknown field `extra`"), "{e}");
    // An array's rows are not taken for the next table's header.
    let rows = MINIMAL.replace(
        "kind = \"complete\"\nnodes = 3\n",
        "kind = \"edges\"\nnodes = 3\nedges = [\n  [0, 1],\n  [1, 2],\n]\nbogus = 1\n",
    );
    let e = err(&rows).to_string();
    assert!(e.contains("17 | bogus = 1"), "{e}");
    // In a rewritten text (--set, a sweep's point), no line number: it would not be the
    // file's.
    let e = parse_rewritten(&graph, "bad.toml [--set x=1]")
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(!e.contains("line 13") && !e.contains("13 |"), "{e}");
    assert!(e.contains("  | \"extra\" = 1\n  | ^^^^^^^"), "{e}");
    // Other errors keep toml's own place.
    let e = err(&MINIMAL.replace("rounds = 10", "rounds = \"x\"")).to_string();
    assert!(e.contains("at line 2, column 10"), "{e}");
}

/// The perfect channel takes no other key: beside `p = 0.2` it was accepted (serde lets a
/// unit variant of an internally tagged enum take any key), and a sweep over `channel.p`
/// gave identical rows.
#[test]
fn the_perfect_channel_takes_no_other_key() {
    for extra in ["p = 0.2", "T = 3", "bogus = 1"] {
        let e = err(&format!(
            "{MINIMAL}[channel]\nmodel = \"perfect\"\n{extra}\n"
        ))
        .to_string();
        let key = extra.split(' ').next().unwrap_or_default();
        assert!(e.contains(&format!("unknown field `{key}`")), "{e}");
    }
    let l = parse(
        &format!("{MINIMAL}[channel]\nmodel = \"perfect\"\n"),
        "ok.toml",
    )
    .unwrap();
    assert_eq!(l.scenario.channel, secest::channel::ChannelModel::Perfect);
    assert_eq!(
        parse(MINIMAL, "ok.toml").unwrap().scenario.channel,
        secest::channel::ChannelModel::Perfect
    );
}

/// Every kind of graph is held to the complete graph's number of links, before it is
/// generated: an Erdos-Renyi graph with p = 1 of 10,000 nodes (10^8 links) took the
/// machine's memory.
#[test]
fn too_many_links_of_any_kind_are_refused_before_the_graph_is_drawn() {
    for graph in [
        "kind = \"erdos-renyi\"\nnodes = 10000\np = 1.0",
        "kind = \"erdos-renyi\"\nnodes = 5000\np = 0.5",
        "kind = \"random-robust\"\nnodes = 10000\nr = 3\nextra_p = 1.0",
        "kind = \"circulant\"\nnodes = 10000\nk = 4000",
    ] {
        let text = MINIMAL.replace("kind = \"complete\"\nnodes = 3", graph);
        let e = err(&text).to_string();
        assert!(
            e.contains("links: at most 8997000 are supported"),
            "{graph}: {e}"
        );
    }
    let ok = MINIMAL.replace(
        "kind = \"complete\"\nnodes = 3",
        "kind = \"erdos-renyi\"\nnodes = 200\np = 0.5",
    );
    parse(&ok, "ok.toml").unwrap();
}

/// A sensor of more than 64 rows is refused (the observers' design of 1,000 rows did not
/// finish in 300 s).
#[test]
fn a_sensor_of_too_many_rows_is_refused() {
    let rows = vec!["[1.0, 0.0]"; 65].join(", ");
    let e = err(&MINIMAL.replace("C = [[1.0, 0.0]]", &format!("C = [{rows}]"))).to_string();
    assert!(
        e.contains("sensors[0].C") && e.contains("65 rows: at most 64"),
        "{e}"
    );
    let rows = vec!["[1.0, 0.0]"; 64].join(", ");
    parse(
        &MINIMAL.replace("C = [[1.0, 0.0]]", &format!("C = [{rows}]")),
        "ok.toml",
    )
    .unwrap();
}
