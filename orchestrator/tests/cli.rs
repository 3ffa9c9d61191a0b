//! The `orchestrator` binary as a user runs it.

use std::path::PathBuf;
use std::process::{Command, Output};

fn orchestrator(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_orchestrator"))
        .args(args)
        .output()
        .expect("the orchestrator binary runs")
}

/// The orchestrator with `base` then `extra`, which must succeed.
fn run_ok(base: &[&str], extra: &[&str]) {
    let args: Vec<&str> = base.iter().chain(extra).copied().collect();
    let o = orchestrator(&args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A fresh directory for one test. It stays while this test process lives (to look at after
/// a failure); the first call removes those of test processes that are gone, so that runs of
/// the suite do not pile up in the temporary directory (a run writes about 250 MB).
fn tmp(name: &str) -> PathBuf {
    static SWEEP: std::sync::Once = std::sync::Once::new();
    let root = std::env::temp_dir();
    SWEEP.call_once(|| {
        for e in std::fs::read_dir(&root).into_iter().flatten().flatten() {
            let file = e.file_name().to_string_lossy().into_owned();
            let Some(pid) = file
                .strip_prefix("secest-cli-")
                .and_then(|r| r.split('-').next())
                .and_then(|p| p.parse::<i32>().ok())
            else {
                continue;
            };
            // SAFETY: kill with signal 0 only checks whether the process exists.
            let alive = unsafe { libc::kill(pid, 0) } == 0;
            if !alive && pid != std::process::id() as i32 {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    });
    let d = root.join(format!("secest-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn simulate_default_writes_summary_and_trajectory() {
    let out = tmp("default");
    let o = orchestrator(&["simulate", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("quickstart") && stdout.contains("converged: yes"),
        "{stdout}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in [
        "scenario",
        "mode",
        "rounds",
        "seed",
        "converged",
        "final_max_mode_error",
        "worst_mode",
        "final_max_mode_abs_error",
        "final_max_rel_error",
        "final_max_abs_error",
        "per_node",
        "channel",
        "wall_seconds",
        "trace_digest",
    ] {
        assert!(summary.get(key).is_some(), "summary.json lacks `{key}`");
    }
    assert_eq!(summary["mode"], "in-process");
    assert_eq!(summary["scenario"], "quickstart");
    assert_eq!(summary["converged"], true);
    let node = &summary["per_node"][0];
    for key in [
        "final_max_mode_error",
        "final_abs_error",
        "final_rel_error",
        "role",
        "modes",
    ] {
        assert!(node.get(key).is_some(), "per_node lacks `{key}`");
    }
    // Every mode of every node, with its final errors; the verdict is their maximum.
    let mut max_mode = 0.0_f64;
    for n in summary["per_node"].as_array().unwrap() {
        let modes = n["modes"].as_array().unwrap();
        assert_eq!(modes.len(), 3, "quickstart has 3 modes");
        for m in modes {
            for key in ["kind", "role", "final_abs_error", "final_rel_error"] {
                assert!(m.get(key).is_some(), "modes lack `{key}`");
            }
            if n["role"] == "regular" {
                max_mode = max_mode.max(m["final_rel_error"].as_f64().unwrap());
            }
        }
    }
    assert_eq!(summary["final_max_mode_error"].as_f64().unwrap(), max_mode);
    for key in ["sent", "delivered", "dropped", "delayed"] {
        assert!(
            summary["channel"].get(key).is_some(),
            "channel lacks `{key}`"
        );
    }
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("round,node,role,abs_error,rel_error,max_mode_rel_error")
    );
    let rows = lines.count();
    assert_eq!(rows as u64, summary["rounds"].as_u64().unwrap() * 12);
    let modes = std::fs::read_to_string(out.join("modes.csv")).unwrap();
    let mut lines = modes.lines();
    assert_eq!(
        lines.next(),
        Some("round,node,role,mode,lambda,error,abs_error,rel_error")
    );
    // modes.csv has every round (no --rows-every): the round the network settled from and
    // the run's largest relative modal error are those of its regular rows.
    let (mut last_outside, mut peak) = (None, (0.0_f64, String::new()));
    let tol = summary["tolerance"].as_f64().unwrap();
    for l in modes.lines().skip(1) {
        let c: Vec<&str> = l.split(',').collect();
        if c[2] != "regular" {
            continue;
        }
        let rel: f64 = c[7].parse().unwrap();
        if rel >= tol || rel.is_nan() {
            last_outside = Some(c[0].parse::<u64>().unwrap());
        }
        if rel > peak.0 {
            peak = (rel, format!("{},{},{}", c[0], c[1], c[3]));
        }
    }
    let settled = summary["settled_from_round"].as_u64().expect("converged");
    assert_eq!(Some(settled), last_outside.map(|k| k + 1));
    assert!(settled > 10 && settled < 299, "{settled}");
    let p = &summary["peak_mode_error"];
    assert_eq!(p["error"].as_f64().unwrap(), peak.0);
    assert_eq!(
        format!("{},{},{}", p["round"], p["node"], p["mode"]),
        peak.1
    );
    assert!(
        stdout.contains(&format!("within tolerance from round {settled} on")),
        "{stdout}"
    );
    assert!(!out.join("estimates.csv").exists(), "only with --estimates");
}

#[test]
fn simulate_is_reproducible_and_seed_overrides_change_the_digest() {
    let digest = |seed: &str| {
        let out = tmp(&format!("seed{seed}"));
        let o = orchestrator(&[
            "simulate",
            "quickstart",
            "--seed",
            seed,
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        s["trace_digest"].as_str().unwrap().to_string()
    };
    assert_eq!(digest("5"), digest("5"));
    assert_ne!(digest("5"), digest("6"));
}

#[test]
fn check_exit_status_follows_the_guarantee() {
    for (name, holds) in [
        ("quickstart", true),
        ("theorem1-schedule", true),
        ("corollary1-delay", true),
        ("proposition1-erasure-delay", true),
        ("theorem2-erasure", true),
        ("theorem2-worst-case", true),
        ("oscillating-schedule", true),
        ("oscillating-erasure", true),
        ("weighted-trimming", true),
        ("marginal-mode", true),
        ("hidden-slow-mode", false),
        ("example1-impossible", false),
        ("remark-silent-m2", false),
        ("baseline-mean", false),
        ("baseline-lfse-schedule", false),
    ] {
        let o = orchestrator(&["check", name]);
        assert_eq!(
            o.status.code(),
            Some(if holds { 0 } else { 1 }),
            "{name}: {}",
            String::from_utf8_lossy(&o.stdout)
        );
    }
    let o = orchestrator(&["check", "example1-impossible", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["modes"][0]["medag"]["strongly_robust"], false);
    assert_eq!(
        v["modes"][0]["medag"]["witness"],
        serde_json::json!([2, 3, 4, 5, 6, 7])
    );
    let o = orchestrator(&["check", "theorem2-erasure", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["mss"]["rho2_pbar"].as_f64().unwrap() < 1.0);
    // A refused scenario: still JSON on stdout (the message on stderr too), exit 2.
    let o = orchestrator(&["check", "--json", "--set", "graph.nodes=0"]);
    assert_eq!(o.status.code(), Some(2));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let e = v["error"].as_str().unwrap();
    assert!(e.contains("the graph has no nodes"), "{e}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("the graph has no nodes"));
}

/// A run refused after its scenario was read (the design phase, the rounds the plant can
/// take, a transport adversary on a regular node) leaves `--out` as it was: no directory
/// holding only a scenario.toml, and an earlier run's results kept (they used to be cleared
/// before the refusal).
#[test]
fn a_refused_run_leaves_its_out_directory_as_it_was() {
    let dir = tmp("refused");
    let fresh = dir.join("fresh");
    let refusals: [&[&str]; 3] = [
        &[
            "simulate",
            "quickstart",
            "--set",
            "adversary[0].nodes=[3,4,5,6]",
        ],
        &["simulate", "quickstart", "--rounds", "20000"],
        &[
            "run",
            "quickstart",
            "--transport-adversary",
            "2:flood:5",
            "--timing",
            "deadline",
            "--period",
            "20",
        ],
    ];
    let earlier = dir.join("earlier");
    let o = orchestrator(&["simulate", "quickstart", "--out", earlier.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = std::fs::read(earlier.join("summary.json")).unwrap();
    for args in refusals {
        for (out, existed) in [(&fresh, false), (&earlier, true)] {
            let mut all = args.to_vec();
            all.extend(["--out", out.to_str().unwrap()]);
            let o = orchestrator(&all);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
            if existed {
                assert_eq!(
                    std::fs::read(out.join("summary.json")).ok().as_ref(),
                    Some(&summary),
                    "{args:?}: the earlier results were touched"
                );
            } else {
                assert!(!out.exists(), "{args:?}: {} was created", out.display());
            }
        }
    }
}

#[test]
fn bad_input_is_a_clear_error_with_exit_2() {
    let dir = tmp("bad");
    let file = dir.join("broken.toml");
    std::fs::write(
        &file,
        "rounds = 10\n[system]\nA = [[1.0, 2.0], [3.0]]\nx0 = [0.0, 0.0]\n[graph]\nkind = \"complete\"\nnodes = 3\n",
    )
    .unwrap();
    let o = orchestrator(&[
        "simulate",
        file.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("broken.toml")
            && err.contains("system.A")
            && err.contains("row 1 has 1 entries, expected 2"),
        "{err}"
    );
    assert!(
        !dir.join("summary.json").exists(),
        "nothing is written for a bad scenario"
    );

    // A range that runs downwards (or is empty) names no node: refused, not an empty set.
    for range in ["4..0", "3..3"] {
        let set = format!("sensors[0].nodes=\"{range}\"");
        let o = orchestrator(&["check", "--set", &set]);
        assert_eq!(o.status.code(), Some(2), "{range}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("is an empty range"), "{range}: {err}");
    }
    assert!(
        orchestrator(&["check", "--set", "sensors[0].nodes=\"0..=0\""])
            .status
            .code()
            .is_some_and(|c| c != 2)
    );

    // Every node an adversary: nothing to estimate, refused (not a vacuous "converged").
    for cmd in ["simulate", "check"] {
        let out = dir.join("all-adversaries");
        let mut args = vec![cmd, "--set", "adversary[0].nodes=\"all\""];
        if cmd == "simulate" {
            args.extend(["--out", out.to_str().unwrap()]);
        }
        let o = orchestrator(&args);
        assert_eq!(o.status.code(), Some(2), "{cmd}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("no regular node is left"), "{cmd}: {err}");
        assert!(!out.join("summary.json").exists());
    }

    // A bad initial state is named as `system.x0`, not as `A`.
    let o = orchestrator(&["check", "--set", "system.x0=[1e308, 0, 0]"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("system.x0") && !err.contains("system.A"),
        "{err}"
    );

    // A file system that stores nothing is not a full disk.
    let o = orchestrator(&["simulate", "--out", "/proc/secest-out"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("creating /proc/secest-out") && !err.contains("free"),
        "{err}"
    );

    // Run options that would silently do nothing, or fail at round 0: refused up front.
    let nowhere = dir.join("no-such-dir").join("status");
    for (args, want) in [
        (
            vec!["--status", nowhere.to_str().unwrap()],
            "does not exist",
        ),
        (vec!["--status", dir.to_str().unwrap()], "is a directory"),
        // (Not even root can create a file in /proc.)
        (vec!["--status", "/proc/secest-status"], "cannot write it"),
        (vec!["--stall-timeout", "0"], "--stall-timeout"),
        (
            vec!["--kill-at", "5:500", "--rounds", "100"],
            "nothing would be killed",
        ),
        (
            vec![
                "--timing",
                "deadline",
                "--period",
                "5",
                "--transport-adversary",
                "3:late:17",
            ],
            "later than the late window of 16 rounds",
        ),
    ] {
        let out = dir.join("refused-run");
        let mut all = vec!["run", "--out", out.to_str().unwrap()];
        all.extend(args.iter().copied());
        let o = orchestrator(&all);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!out.join("summary.json").exists());
    }

    // A "scenario" that never ends is refused at a size, not read until memory is gone.
    let o = orchestrator(&["check", "/dev/zero"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("too large for a scenario file"), "{err}");

    // An output the disk has no room for is not bad input: exit 4, said so (/dev/full
    // answers every write with "no space left on device").
    let out = dir.join("full-run");
    let o = orchestrator(&[
        "run",
        "--out",
        out.to_str().unwrap(),
        "--status",
        "/dev/full",
    ]);
    assert_eq!(o.status.code(), Some(4));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--status /dev/full") && err.contains("lack of space"),
        "{err}"
    );

    // A forger for a node the graph does not have: refused before anything starts.
    let o = orchestrator(&[
        "run",
        "--forge-as",
        "99",
        "--out",
        dir.join("forge").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--forge-as 99: the graph has nodes 0..12"),
        "{err}"
    );
    assert!(!dir.join("forge").join("summary.json").exists());

    // `--out` naming a file, `report` of a directory without results, an empty `--vary`
    // value: each named, none a silent no-op.
    let file_out = dir.join("a-file");
    std::fs::write(&file_out, "mine").unwrap();
    let o = orchestrator(&["simulate", "--out", file_out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("that is a file"), "{err}");
    assert_eq!(std::fs::read_to_string(&file_out).unwrap(), "mine");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    for d in [empty.clone(), dir.join("missing")] {
        let o = orchestrator(&["report", d.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{}", d.display());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("nothing to report") || err.contains("no such directory"),
            "{err}"
        );
        assert!(!d.join("index.html").exists());
    }
    let o = orchestrator(&[
        "sweep",
        "theorem2-erasure",
        "--vary",
        "channel.p=0.1,,0.2",
        "--seeds",
        "2",
        "--out",
        dir.join("sweep-typo").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("value 2 of 3 is empty"), "{err}");
    assert!(!dir.join("sweep-typo").join("sweep.csv").exists());

    let o = orchestrator(&["check", "no-such-scenario"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no embedded scenario"));

    // Not f-local: refused with the offending nodes named.
    let text = scenario::embedded("quickstart")
        .unwrap()
        .replace("nodes = [3]\nstrategy", "nodes = [0, 1]\nstrategy");
    let file = dir.join("two.toml");
    std::fs::write(&file, text).unwrap();
    let o = orchestrator(&[
        "simulate",
        file.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("not 1-local") && err.contains("allow_non_f_local"),
        "{err}"
    );
}

fn is_png(path: &std::path::Path) -> bool {
    std::fs::read(path).is_ok_and(|b| b.len() > 10_000 && b.starts_with(b"\x89PNG\r\n\x1a\n"))
}

fn is_svg(path: &std::path::Path) -> bool {
    std::fs::read_to_string(path)
        .is_ok_and(|t| t.len() > 5_000 && t.contains("<svg") && t.trim_end().ends_with("</svg>"))
}

#[test]
fn every_simulation_writes_its_plot_check_and_page() {
    let out = tmp("plots");
    let o = orchestrator(&[
        "simulate",
        "theorem1-schedule",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(is_svg(&out.join("errors.svg")), "errors.svg is a real SVG");
    assert!(is_png(&out.join("errors.png")), "errors.png is a real PNG");
    let svg = std::fs::read_to_string(out.join("errors.svg")).unwrap();
    assert!(
        svg.contains("level 1") && svg.contains("Theorem 1 bound"),
        "legend by level with the bound"
    );
    assert!(
        svg.contains("adversary: node 1"),
        "adversaries named in the legend"
    );
    let page = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(
        page.contains("errors.svg")
            && page.contains("Design-phase check")
            && page.contains("theorem1-schedule")
    );
    assert!(std::fs::read_to_string(out.join("check.txt"))
        .unwrap()
        .contains("the guarantee holds"));
}

#[test]
fn figure_pbar_reproduces_the_papers_numbers() {
    let out = tmp("pbar");
    let o = orchestrator(&[
        "figure",
        "pbar",
        "--rho",
        "2",
        "--f",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = std::fs::read_to_string(out.join("pbar-table.csv")).unwrap();
    let want = [
        (3, 0.0403),
        (4, 0.2609),
        (5, 0.4090),
        (6, 0.5091),
        (8, 0.6340),
    ];
    let rows: Vec<(u64, f64)> = table
        .lines()
        .skip(1)
        .map(|l| {
            let (m, p) = l.split_once(',').unwrap();
            (m.parse().unwrap(), p.parse().unwrap())
        })
        .collect();
    assert_eq!(rows.len(), want.len());
    for ((m, p), (wm, wp)) in rows.iter().zip(want) {
        assert_eq!(*m, wm);
        assert!((p - wp).abs() < 1e-4, "m = {m}: {p} vs {wp}");
    }
    assert!(is_svg(&out.join("pbar.svg")) && is_png(&out.join("pbar.png")));
}

/// `figure pbar --sweep` draws a sweep's network over the curves of its own rho and f, and
/// refuses another rho or f (it drew the points over them without a word), writing nothing.
#[test]
fn figure_pbar_takes_a_sweep_of_its_own_rho_and_f_only() {
    let dir = tmp("pbar-sweep");
    let sweep = dir.join("sweep");
    let o = orchestrator(&[
        "sweep",
        "theorem2-worst-case",
        "--vary",
        "channel.p=0.1,0.3",
        "--seeds",
        "3",
        "--out",
        sweep.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = sweep.join("sweep.csv");
    let fig = |rho: &str, f: &str, out: &std::path::Path| {
        orchestrator(&[
            "figure",
            "pbar",
            "--rho",
            rho,
            "--f",
            f,
            "--sweep",
            csv.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let good = dir.join("good");
    let o = fig("1.2", "1", &good);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg = std::fs::read_to_string(good.join("pbar.svg")).unwrap();
    assert!(
        svg.contains("network (rho = 1.200)"),
        "the sweep's series are drawn"
    );
    for (rho, f, why) in [("2", "1", "rho = 1.2"), ("1.2", "3", "f = 1")] {
        let bad = dir.join(format!("bad-{rho}-{f}"));
        let o = fig(rho, f, &bad);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{rho} {f}: {err}");
        assert!(err.contains(why), "{rho} {f}: {err}");
        assert!(!bad.exists(), "{rho} {f}: {} was created", bad.display());
    }
}

fn sweep_rows(dir: &std::path::Path) -> Vec<std::collections::BTreeMap<String, String>> {
    let text = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| head.iter().cloned().zip(csv_cells(l)).collect())
        .collect()
}

/// One CSV line's cells, with RFC 4180 quoting.
fn csv_cells(line: &str) -> Vec<String> {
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

#[test]
fn sweep_rows_carry_the_theory_and_resume_without_redoing_work() {
    // Where Theorem 2's hypotheses fail (node 4 loses a source: not strongly 4-robust),
    // rho^2 pbar < 1 predicts nothing: `mss_predicted` is false (it was true beside a
    // measured growth of 1.44).
    let out = tmp("sweep-not-robust");
    let o = orchestrator(&[
        "sweep",
        "theorem2-worst-case",
        "--set",
        "graph.edges=[[1, 4], [2, 4], [3, 4], [0, 5], [1, 5], [2, 5], [3, 5]]",
        "--vary",
        "channel.p=0.1",
        "--seeds",
        "3",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = sweep_rows(&out);
    let r = &rows[0];
    assert_eq!(r["guarantee_holds"], "false", "{r:?}");
    let rho2_pbar: f64 = r["rho2_pbar"].parse().unwrap();
    assert!(rho2_pbar < 1.0, "{r:?}");
    assert_eq!(r["mss_predicted"], "false", "{r:?}");

    let out = tmp("sweep");
    let args = [
        "sweep",
        "theorem2-erasure",
        "--vary",
        "channel.p=0.1,0.45,0.6",
        "--vary",
        "algorithm.m=3,4",
        "--seeds",
        "3",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    let o = orchestrator(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = sweep_rows(&out);
    assert_eq!(rows.len(), 6, "one row per grid point");
    for r in &rows {
        let p: f64 = r["channel.p"].parse().unwrap();
        let m: u64 = r["algorithm.m"].parse().unwrap();
        let v = secest::theory::MssVerdict::new(1.2, p, 1, m);
        assert_eq!(r["mss_predicted"], v.holds().to_string(), "{r:?}");
        let got: f64 = r["rho2_pbar"].parse().unwrap();
        assert!((got - v.effective).abs() < 1e-12);
        assert_eq!(r["seeds"], "3");
        let conv: f64 = r["converged_fraction"].parse().unwrap();
        assert!((0.0..=1.0).contains(&conv));
        assert_eq!(r["error"], "");
        // Three seeds are too few for a mean-square verdict, and the row says so.
        assert_eq!(r["ms_trend"], "undecided", "{r:?}");
        assert!(r["ms_note"].contains("too few seeds"), "{r:?}");
        assert_eq!(r["ms_group"], "mode 0, non-source regular nodes");
    }
    // The settling columns are the seeds' own runs: the lower median of `simulate`'s
    // settled_from_round over the point's three seeds (the scenario's seed, +1, +2; at p = 0.6, m = 3 they settle
    // later than elsewhere in the grid), and
    // the median and largest of their peak_mode_error.
    let (mut settled, mut peaks, mut base_seed) = (Vec::new(), Vec::new(), None);
    for k in 0..3 {
        let dir = out.join(format!("seed-{k}"));
        let mut args = vec![
            "simulate",
            "theorem2-erasure",
            "--set",
            "channel.p=0.6",
            "--set",
            "algorithm.m=3",
            "--quiet",
            "--out",
            dir.to_str().unwrap(),
        ];
        // The first with the scenario's own seed, which its summary says.
        let seed = base_seed.map(|b: u64| (b + k).to_string());
        if let Some(seed) = &seed {
            args.extend(["--seed", seed.as_str()]);
        }
        let o = orchestrator(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        base_seed = base_seed.or(s["seed"].as_u64());
        settled.push(s["settled_from_round"].as_u64().unwrap_or(u64::MAX));
        peaks.push(s["peak_mode_error"]["error"].as_f64().unwrap());
        std::fs::remove_dir_all(&dir).unwrap();
    }
    settled.sort_unstable();
    peaks.sort_by(f64::total_cmp);
    let row = rows
        .iter()
        .find(|r| r["point"] == "channel.p=0.6;algorithm.m=3")
        .unwrap();
    let want = if settled[1] == u64::MAX {
        String::new()
    } else {
        settled[1].to_string()
    };
    assert_eq!(row["settled_round_median"], want, "{settled:?}");
    assert_eq!(row["peak_error_median"].parse::<f64>().unwrap(), peaks[1]);
    assert_eq!(row["peak_error_max"].parse::<f64>().unwrap(), peaks[2]);

    // Order follows the grid.
    assert_eq!(rows[0]["point"], "channel.p=0.1;algorithm.m=3");
    assert_eq!(rows[5]["point"], "channel.p=0.6;algorithm.m=4");
    assert!(is_svg(&out.join("sweep.svg")) && is_png(&out.join("sweep.png")));

    // Interrupted sweep: keep two rows only, as if Ctrl-C had stopped it there; rerun.
    let text = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let kept: Vec<&str> = text.lines().take(3).collect();
    std::fs::write(out.join("sweep.csv"), kept.join("\n") + "\n").unwrap();
    let o = orchestrator(
        &args[..args.len() - 3]
            .iter()
            .copied()
            .chain(["--out", out.to_str().unwrap()])
            .collect::<Vec<_>>(),
    );
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(msg.contains("4 points run, 2 reused"), "{msg}");
    let again = sweep_rows(&out);
    assert_eq!(again.len(), 6);
    assert_eq!(again, rows, "resuming gives the very same rows");

    // A finished sweep run again does nothing.
    let o = orchestrator(
        &args[..args.len() - 3]
            .iter()
            .copied()
            .chain(["--out", out.to_str().unwrap()])
            .collect::<Vec<_>>(),
    );
    assert!(String::from_utf8_lossy(&o.stdout).contains("0 points run, 6 reused"));
    // Its long rows lost (mse.csv deleted, or a kill between the appends): the points run
    // again, not reused with their per-round data gone for good.
    let mse = std::fs::read_to_string(out.join("mse.csv")).unwrap();
    std::fs::remove_file(out.join("mse.csv")).unwrap();
    let o = orchestrator(
        &args[..args.len() - 3]
            .iter()
            .copied()
            .chain(["--out", out.to_str().unwrap()])
            .collect::<Vec<_>>(),
    );
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(
        msg.contains(
            "6 points run, 0 reused, 6 run again (its rows of mss.csv or mse.csv were missing)"
        ),
        "{msg}"
    );
    assert_eq!(std::fs::read_to_string(out.join("mse.csv")).unwrap(), mse);
    // A row edited by hand (a number the tool did not write): that point runs again, not
    // reused into the figures as if measured.
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    let head = csv_cells(&lines[0]);
    let col = head.iter().position(|h| h == "ms_growth").unwrap();
    let mut cells = csv_cells(&lines[2]);
    cells[col] = "0.9x".to_string();
    lines[2] = cells
        .iter()
        .map(|c| {
            if c.contains([',', '"']) {
                format!("\"{}\"", c.replace('"', "\"\""))
            } else {
                c.clone()
            }
        })
        .collect::<Vec<_>>()
        .join(",");
    std::fs::write(out.join("sweep.csv"), lines.join("\n") + "\n").unwrap();
    let o = orchestrator(
        &args[..args.len() - 3]
            .iter()
            .copied()
            .chain(["--out", out.to_str().unwrap()])
            .collect::<Vec<_>>(),
    );
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(
        msg.contains("1 points run, 5 reused, 1 run again (a cell of its row is not one the tool writes (ms_growth = \"0.9x\": edited?))"),
        "{msg}"
    );
    assert_eq!(std::fs::read_to_string(out.join("sweep.csv")).unwrap(), csv);

    // More seeds: every row's identity changed, every point runs again, and the rows say so.
    let more: Vec<&str> = args[..args.len() - 3]
        .iter()
        .map(|a| if *a == "3" { "4" } else { a })
        .chain(["--out", out.to_str().unwrap()])
        .collect();
    let o = orchestrator(&more);
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(
        msg.contains("6 points run, 0 reused, 6 run again (--seeds 3 then, 4 now)"),
        "{msg}"
    );
    let rows4 = sweep_rows(&out);
    assert!(rows4.iter().all(|r| r["seeds"] == "4"), "{rows4:?}");
    // Other rounds measured: said as such (written to another directory: the copy keeps
    // this one's rows for the checks below).
    let copy = tmp("sweep-at");
    for f in ["sweep.csv", "scenario.toml", "mss.csv", "mse.csv"] {
        std::fs::copy(out.join(f), copy.join(f)).unwrap();
    }
    let at: Vec<&str> = more[..more.len() - 2]
        .iter()
        .copied()
        .chain(["--at", "10", "--out", copy.to_str().unwrap()])
        .collect();
    let o = orchestrator(&at);
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(
        msg.contains("6 run again (the rounds measured (--at, --mss-rounds) or the tool version"),
        "{msg}"
    );
    assert!(rows4.iter().zip(&rows).all(|(a, b)| a["id"] != b["id"]));
    // The long-format files hold exactly the current points' rows.
    let mse = std::fs::read_to_string(out.join("mse.csv")).unwrap();
    let ids: std::collections::BTreeSet<&str> = rows4.iter().map(|r| r["id"].as_str()).collect();
    for line in mse.lines().skip(1) {
        let id = csv_cells(line)[1].clone();
        assert!(ids.contains(id.as_str()), "stale row in mse.csv: {line}");
    }
}

/// A `--vary` key that fits the scenario nowhere is an error before anything runs or is
/// written; TOML values with commas are single values; a strategy sweep replaces the
/// strategy's parameters.
/// A sweep that varies `rounds` reports each point at its own rounds (by default a quarter,
/// half and the last of them), not at the base scenario's: the 40-round point's last row
/// is round 39, the 120-round point's 119 (the base has 40).
#[test]
fn a_sweep_over_rounds_reports_each_point_at_its_own_end() {
    let out = tmp("sweep-rounds");
    let o = orchestrator(&[
        "sweep",
        "theorem2-worst-case",
        "--vary",
        "rounds=40,120",
        "--seeds",
        "2",
        "--quiet",
        "--force",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = sweep_rows(&out);
    assert_eq!(rows.len(), 2);
    for (r, last) in rows.iter().zip(["39", "119"]) {
        assert!(r["error"].is_empty(), "{r:?}");
        assert_eq!(r["mse_round"], last, "{r:?}");
    }
    let mse = std::fs::read_to_string(out.join("mse.csv")).unwrap();
    assert!(mse.contains(",119,") && mse.contains(",60,"), "{mse}");

    // `--at` and `--mss-rounds` are held to every point's own rounds, up front: a round
    // past the base scenario's end that every point has runs; one that a point lacks is
    // refused before anything is written, not an error row after the others ran.
    let sweep = |vary: &str, extra: &[&str], dir: &str| {
        let dir = out.join(dir);
        let mut args = vec![
            "sweep",
            "theorem2-worst-case",
            "--vary",
            vary,
            "--seeds",
            "2",
            "--quiet",
        ];
        args.extend(extra);
        let d = dir.to_str().unwrap().to_string();
        args.extend(["--out", &d]);
        (orchestrator(&args), dir)
    };
    let (o, dir) = sweep("rounds=400,500", &["--at", "350"], "past-base");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(sweep_rows(&dir).iter().all(|r| r["mse_round"] == "350"));
    for (extra, said) in [
        (
            ["--at", "100"],
            "point rounds=40: --at 100: this point has rounds 0..40 (and 1 more point)",
        ),
        (
            ["--mss-rounds", "5..60"],
            "point rounds=40: --mss-rounds 5..60: this point has rounds 0..40 (and 1 more point)",
        ),
    ] {
        let (o, dir) = sweep("rounds=40,50,120", &extra, "short");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(said), "{err}");
        assert!(!dir.exists(), "nothing written");
    }
}

#[test]
fn sweep_keys_and_values_are_checked_first() {
    let out = tmp("sweep-keys");
    let fresh = out.join("fresh");
    let o = orchestrator(&[
        "sweep",
        "theorem2-worst-case",
        "--vary",
        "chanel.p=0.1,0.2",
        "--quiet",
        "--out",
        fresh.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no point of the grid") && err.contains("chanel"),
        "{err}"
    );
    assert!(!fresh.exists(), "nothing is written");
    // One key varied twice, or a key and a key inside it: refused (the rows would be
    // labelled with values another --vary overwrote).
    for (a, b, want) in [
        ("channel.p=0.1,0.2", "channel.p=0.3", "varied twice"),
        (
            "adversary[0]={strategy=\"silent\"}",
            "adversary[0].nodes=[1]",
            "inside --vary adversary[0]",
        ),
        (
            "system.x0=[1, 2, 3]",
            "system=1",
            "--vary system.x0 is inside --vary system",
        ),
    ] {
        let o = orchestrator(&[
            "sweep",
            "theorem2-worst-case",
            "--vary",
            a,
            "--vary",
            b,
            "--quiet",
            "--out",
            fresh.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{a} {b}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(want), "{a} {b}: {err}");
        assert!(!fresh.exists(), "nothing is written");
    }
    let o = orchestrator(&[
        "sweep",
        "quickstart",
        "--vary",
        "adversary[0].strategy=silent,stealthy,bias",
        "--vary",
        "system.x0=[1, -2, 0.5],[2, 1, 0]",
        "--seeds",
        "1",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = sweep_rows(&out);
    assert_eq!(rows.len(), 6);
    assert!(rows.iter().all(|r| r["error"].is_empty()), "{rows:?}");
    assert_eq!(rows[0]["system.x0"], "[1, -2, 0.5]");
}

#[test]
fn a_sweep_point_that_cannot_run_says_why() {
    let out = tmp("sweep-bad");
    let o = orchestrator(&[
        "sweep",
        "quickstart",
        "--vary",
        "channel.up_probability=0.5,1.5",
        "--seeds",
        "1",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "a sweep with a failed point fails"
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("1 of the grid's points failed"), "{err}");
    let text = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3, "{text}");
    assert!(
        lines[1].ends_with(','),
        "the good point has no error: {}",
        lines[1]
    );
    assert!(
        lines[2].contains("up_probability") && lines[2].contains("probability in [0, 1]"),
        "{}",
        lines[2]
    );
    // Run again: the good row is reused, the error row is not a result and runs again.
    let o = orchestrator(&[
        "sweep",
        "quickstart",
        "--vary",
        "channel.up_probability=0.5,1.5",
        "--seeds",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(
        msg.contains("1 points run, 1 reused, 1 earlier errors retried"),
        "{msg}"
    );
}

#[test]
fn check_writes_the_graph_and_every_medag_as_dot() {
    let out = tmp("dot");
    let o = orchestrator(&["check", "quickstart", "--graph-out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0));
    let g = std::fs::read_to_string(out.join("graph.dot")).unwrap();
    assert!(
        g.starts_with("digraph") && g.contains("3 [label=\"3\\nadversary\""),
        "{g}"
    );
    // Every edge of the quickstart graph, an undirected pair drawn as one double arrow.
    let lines = g.matches(" -> ").count();
    let both = g.matches("[dir=both]").count();
    assert_eq!(lines + both, 80, "every edge of the quickstart graph");
    assert_eq!(both, 40, "quickstart's graph is undirected");
    for mode in [0, 1] {
        let m = std::fs::read_to_string(out.join(format!("medag-mode-{mode}.dot"))).unwrap();
        assert!(m.contains("rank=same") && m.contains("L1"), "{m}");
    }
    let o = orchestrator(&[
        "check",
        "example1-impossible",
        "--graph-out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let m = std::fs::read_to_string(out.join("medag-mode-0.dot")).unwrap();
    assert!(m.contains("cluster_witness") && m.contains("NOT strongly robust"));
}

/// Ctrl-C during a sweep keeps the finished rows; the same command again runs only the rest.
#[test]
fn an_interrupted_sweep_resumes_where_it_stopped() {
    let out = tmp("sweep-int");
    let seeds: Vec<String> = (1..=600).map(|s| s.to_string()).collect();
    let vary = format!("seed={}", seeds.join(","));
    let args = [
        "sweep",
        "theorem1-schedule",
        "--vary",
        vary.as_str(),
        "--seeds",
        "2",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    let mut child = Command::new(env!("CARGO_BIN_EXE_orchestrator"))
        .args(args)
        .spawn()
        .unwrap();
    let csv = out.join("sweep.csv");
    let start = std::time::Instant::now();
    loop {
        let rows = std::fs::read_to_string(&csv)
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if rows >= 3 {
            break;
        }
        assert!(
            start.elapsed().as_secs() < 120,
            "watchdog: the sweep wrote no rows"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let st = child.wait().unwrap();
    assert_eq!(st.code(), Some(130), "an interrupted sweep exits 130");
    let before = sweep_rows(&out);
    assert!(
        !before.is_empty() && before.len() < 600,
        "{} rows",
        before.len()
    );
    let loud: Vec<&str> = args.iter().copied().filter(|a| *a != "--quiet").collect();
    let o = orchestrator(&loud);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(
        msg.contains(&format!(
            "{} points run, {} reused",
            600 - before.len(),
            before.len()
        )),
        "{msg}"
    );
    let after = sweep_rows(&out);
    assert_eq!(after.len(), 600);
    for r in &before {
        assert!(
            after.contains(r),
            "a finished row was kept as it was: {r:?}"
        );
    }
}

/// `--estimates` writes the true state and every estimate; they agree with the per-mode
/// errors of `modes.csv`. And the verdict is per mode: hidden-slow-mode does not converge on
/// mode 1 although its whole-state relative error is tiny.
#[test]
fn estimates_and_per_mode_verdict() {
    let out = tmp("estimates");
    let o = orchestrator(&[
        "simulate",
        "hidden-slow-mode",
        "--estimates",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["converged"], false);
    assert_eq!(s["worst_mode"]["mode"], 1);
    assert!(s["final_max_mode_error"].as_f64().unwrap() > 0.5);
    assert!(s["final_max_rel_error"].as_f64().unwrap() < 1e-6);
    let read = |name: &str| -> Vec<Vec<String>> {
        std::fs::read_to_string(out.join(name))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(String::from).collect())
            .collect()
    };
    let state = read("state.csv");
    let est = read("estimates.csv");
    let modes = read("modes.csv");
    assert_eq!(state.len(), 200);
    assert_eq!(est.len(), 200 * 8);
    let f = |c: &str| c.parse::<f64>().unwrap();
    // Round 150, node 3, mode 1: zhat - z from the two files equals modes.csv's error.
    let (k, i, j) = (150usize, 3usize, 1usize);
    let z = f(&state[k][1 + 2 + j]);
    let zhat = f(&est[k * 8 + i][3 + 2 + j]);
    let row = &modes[(k * 8 + i) * 2 + j];
    assert_eq!(
        (row[0].as_str(), row[1].as_str(), row[3].as_str()),
        ("150", "3", "1")
    );
    assert_eq!(zhat - z, f(&row[5]));
}

/// An output directory never mixes results: another scenario's (or another command's)
/// directory is refused unless `--force`, and a rerun replaces every file of the earlier run.
#[test]
fn output_directories_hold_one_scenarios_results() {
    let out = tmp("outdir");
    let dir = out.to_str().unwrap();
    let o = orchestrator(&[
        "simulate",
        "marginal-mode",
        "--estimates",
        "-q",
        "--out",
        dir,
    ]);
    assert!(o.status.success());
    assert!(out.join("estimates.csv").exists() && out.join("scenario.toml").exists());
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(s["tool_version"]
        .as_str()
        .unwrap()
        .starts_with(env!("CARGO_PKG_VERSION")));
    assert_eq!(s["scenario_blake3"].as_str().unwrap().len(), 64);
    // The same scenario again, without --estimates: the old estimates.csv is gone.
    let o = orchestrator(&["simulate", "marginal-mode", "-q", "--out", dir]);
    assert!(o.status.success());
    assert!(!out.join("estimates.csv").exists(), "a stale file stayed");
    // Another scenario, or a sweep, is refused and writes nothing.
    let o = orchestrator(&["simulate", "quickstart", "-q", "--out", dir]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("another scenario"));
    let o = orchestrator(&[
        "sweep",
        "marginal-mode",
        "--vary",
        "seed=1,2",
        "--seeds",
        "1",
        "-q",
        "--out",
        dir,
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.join("sweep.csv").exists());
    let page = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(page.contains("marginal-mode"));
    // --force replaces the tool's files, and only those.
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let o = orchestrator(&["simulate", "quickstart", "-q", "--force", "--out", dir]);
    assert!(o.status.success());
    assert!(out.join("notes.txt").exists());
    assert!(
        !out.join("medag-mode-1.dot").exists() || {
            let t = std::fs::read_to_string(out.join("scenario.toml")).unwrap();
            t.contains("quickstart")
        }
    );
    let t = std::fs::read_to_string(out.join("scenario.toml")).unwrap();
    assert!(t.contains("name = \"quickstart\""));
}

/// A refusal without --force lists every file --force would remove: the user's own
/// `state.csv` and `medag-mode-7.dot` beside another scenario's run went with --force
/// while the refusal named only summary.json.
#[test]
fn a_refusal_lists_what_force_would_remove() {
    let out = tmp("force-lists");
    let dir = out.to_str().unwrap();
    let o = orchestrator(&["simulate", "--rounds", "5", "-q", "--out", dir]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for mine in ["state.csv", "medag-mode-7.dot", "notes.txt"] {
        std::fs::write(out.join(mine), "mine").unwrap();
    }
    let mut ours: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != "notes.txt")
        .collect();
    ours.sort();
    assert!(ours.len() > 10 && ours.len() <= 24, "{ours:?}");
    let o = orchestrator(&["simulate", "marginal-mode", "-q", "--out", dir]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!(
            "another scenario (its scenario.toml differs): use another --out, or --force, which first removes its {} files of the names the tool writes ({}) and nothing else",
            ours.len(),
            ours.join(", ")
        )),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("state.csv")).unwrap(),
        "mine"
    );
    // Many files: the first ones and how many more.
    for k in 0..30 {
        std::fs::write(out.join(format!("medag-mode-{}.svg", 100 + k)), "").unwrap();
    }
    let o = orchestrator(&["simulate", "marginal-mode", "-q", "--out", dir]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let n = ours.len() + 30;
    assert!(
        err.contains(&format!(
            "removes its {n} files of the names the tool writes (check.txt, "
        )) && err.contains(&format!(", and {} more) and nothing else", n - 24)),
        "{err}"
    );
}

/// A scenario file that is not there is said so in the same words whether its name is
/// bare (looked up among the embedded scenarios too) or a path: the latter read "reading
/// t/nonexist.toml: No such file or directory (os error 2)".
#[test]
fn a_missing_scenario_file_is_named_alike() {
    for (cmd, arg, more) in [
        (
            "check",
            "nonexist.toml",
            ", and no embedded scenario of that name (embedded: ",
        ),
        ("simulate", "t/nonexist.toml", "\n"),
        ("check", "t/nonexist.toml", "\n"),
        (
            "simulate",
            "nonexist.toml",
            ", and no embedded scenario of that name",
        ),
    ] {
        let o = orchestrator(&[cmd, arg]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{cmd} {arg}: {err}");
        assert!(
            err.starts_with(&format!("error: {arg}: no such file{more}")),
            "{cmd} {arg}: {err}"
        );
    }
}

/// `--set` edits a scenario for check/simulate/run; `configs NAME` prints an embedded one;
/// `completions` prints a script; `--require-convergence` makes a failed run exit 1; a
/// closed pipe ends the output quietly.
#[test]
fn scripting_conveniences() {
    let o = orchestrator(&["check", "theorem2-worst-case", "--set", "channel.p=0.5"]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "rho^2 pbar = 1.26 fails the check"
    );
    let o = orchestrator(&["check", "theorem2-worst-case", "--set", "channel.p=0.2"]);
    assert_eq!(o.status.code(), Some(0));
    let o = orchestrator(&["check", "quickstart", "--set", "chanel.p=0.2"]);
    assert_eq!(o.status.code(), Some(2));
    let out = tmp("scripting");
    let dir = out.to_str().unwrap();
    let o = orchestrator(&[
        "simulate",
        "theorem2-worst-case",
        "--set",
        "rounds=17",
        "--set",
        "seed=4",
        "-q",
        "--out",
        dir,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        (s["rounds"].as_u64(), s["seed"].as_u64()),
        (Some(17), Some(4))
    );
    // `--rounds` and `--seed` are in the scenario.toml written (it kept the file's), and
    // win over a `--set` of the same key: that text runs again to the same bits.
    let o = orchestrator(&[
        "simulate",
        "theorem2-worst-case",
        "--set",
        "rounds=9",
        "--rounds",
        "13",
        "--seed",
        "42",
        "-q",
        "--force",
        "--out",
        dir,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = |d: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
    };
    let first = summary(&out);
    assert_eq!(
        (first["rounds"].as_u64(), first["seed"].as_u64()),
        (Some(13), Some(42))
    );
    let again = tmp("scripting-again");
    let o = orchestrator(&[
        "simulate",
        out.join("scenario.toml").to_str().unwrap(),
        "-q",
        "--out",
        again.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let second = summary(&again);
    assert_eq!(second["trace_digest"], first["trace_digest"]);
    assert_eq!(
        (second["rounds"].as_u64(), second["seed"].as_u64()),
        (Some(13), Some(42))
    );
    let o = orchestrator(&[
        "simulate",
        "hidden-slow-mode",
        "--require-convergence",
        "-q",
        "--force",
        "--out",
        dir,
    ]);
    assert_eq!(o.status.code(), Some(1));
    // A run that converges where the guarantee does not hold (past Theorem 2's criterion)
    // says that the theory promises nothing of it.
    let o = orchestrator(&[
        "simulate",
        "theorem2-worst-case",
        "--set",
        "channel.p=0.6",
        "--rounds",
        "40",
        "--force",
        "--out",
        dir,
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("converged: yes") && text.contains("the guarantee does not hold"),
        "{text}"
    );
    // More jobs than threads can use: capped, said, and the sweep runs (100,000 threads took
    // minutes to start).
    let jobs = tmp("scripting-jobs");
    let o = orchestrator(&[
        "sweep",
        "quickstart",
        "--vary",
        "rounds=10",
        "--seeds",
        "2",
        "--jobs",
        "100000",
        "-q",
        "--out",
        jobs.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("note: --jobs 100000 on"), "{err}");
    // `report` of a sweep whose sweep.csv is empty, or only a header: refused, the page kept.
    let page = std::fs::read_to_string(jobs.join("index.html")).unwrap();
    let csv = std::fs::read_to_string(jobs.join("sweep.csv")).unwrap();
    for cut in [
        String::new(),
        csv.lines().next().unwrap().to_string() + "\n",
    ] {
        std::fs::write(jobs.join("sweep.csv"), &cut).unwrap();
        let o = orchestrator(&["report", jobs.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains("nothing to report from it"), "{err}");
        assert_eq!(
            std::fs::read_to_string(jobs.join("index.html")).unwrap(),
            page
        );
    }
    let o = orchestrator(&["configs", "marginal-mode"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(text, scenario::embedded("marginal-mode").unwrap());
    assert_eq!(orchestrator(&["configs", "nope"]).status.code(), Some(2));
    let o = orchestrator(&["completions", "bash"]);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("orchestrator"));
    let help = String::from_utf8_lossy(&orchestrator(&["--help"]).stdout).into_owned();
    assert!(
        help.contains("Exit status:") && help.contains("130"),
        "{help}"
    );
    // A reader that goes away: no panic, no error message.
    let mut child = Command::new(env!("CARGO_BIN_EXE_orchestrator"))
        .args(["check", "quickstart", "--json"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert!(
        o.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A sweep of a noisy plant reports the regular nodes' steady-state MSE over seeds beside the
/// centralized Kalman filter's, and their ratio (issue 12's price of resilience); a rule whose
/// error still grows (the mean baseline under attack) is marked as having no steady state
/// instead of getting a ratio that reads as one; shards carry the noise measures exactly.
#[test]
fn a_noisy_sweep_reports_the_price_of_resilience() {
    let out = tmp("price");
    let d = |n: &str| out.join(n).to_str().unwrap().to_string();
    let base = [
        "sweep",
        "price-of-resilience",
        "--vary",
        "algorithm.rule=\"sw-lfse\",\"mean\"",
        "-q",
    ];
    let run = |extra: &[&str]| run_ok(&base, extra);
    run(&["--seeds", "12", "--out", &d("full")]);
    let rows = sweep_rows(&out.join("full"));
    let num = |r: &std::collections::BTreeMap<String, String>, k: &str| -> f64 {
        r[k].parse().unwrap_or_else(|_| panic!("{k} = {:?}", r[k]))
    };
    let lfse = &rows[0];
    assert_eq!(lfse["mse_steady"], "true", "{lfse:?}");
    assert_eq!(lfse["noise_note"], "", "{lfse:?}");
    let (ratio, lo, hi) = (
        num(lfse, "mse_ratio"),
        num(lfse, "mse_ratio_lo"),
        num(lfse, "mse_ratio_hi"),
    );
    assert!(lo <= ratio && ratio <= hi, "{lo} {ratio} {hi}");
    // The network and the trimming cost accuracy, but not orders of magnitude.
    assert!(lo > 1.0 && hi < 5.0, "ratio {ratio} in [{lo}, {hi}]");
    assert!(
        (num(lfse, "mse_ratio") - num(lfse, "steady_mse") / num(lfse, "kf_mse_predicted")).abs()
            < 1e-9
    );
    // The centralized filter, measured over the seeds, is near its Riccati prediction.
    let kf = num(lfse, "kf_mse") / num(lfse, "kf_mse_predicted");
    assert!((0.8..1.25).contains(&kf), "measured / predicted {kf}");
    assert!(num(lfse, "steady_mse_worst") >= num(lfse, "steady_mse"));
    // Every cell of a noisy row is one a resume takes as the tool's own.
    let full = d("full");
    let again: Vec<&str> = base[..base.len() - 1]
        .iter()
        .copied()
        .chain(["--seeds", "12", "--out", &full])
        .collect();
    let o = orchestrator(&again);
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(msg.contains("0 points run, 2 reused"), "{msg}");
    let mean = &rows[1];
    assert_eq!(mean["mse_steady"], "false", "{mean:?}");
    assert!(mean["noise_note"].contains("not steady"), "{mean:?}");
    assert!(out.join("full").join("sweep-mse-ratio.svg").exists());
    let page = std::fs::read_to_string(out.join("full").join("index.html")).unwrap();
    assert!(
        page.contains("<img src=\"sweep-mse-ratio.svg\""),
        "the page shows the figure (not only lists the file)"
    );
    // Shards carry the measures bit for bit.
    for i in 1..=2 {
        run(&[
            "--seeds",
            "12",
            "--shard",
            &format!("{i}/2"),
            "--out",
            &d(&format!("s{i}")),
        ]);
    }
    let o = orchestrator(&["sweep", "merge", &d("s1"), &d("s2"), "--out", &d("merged")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read_to_string(out.join("full").join("sweep.csv")).unwrap(),
        std::fs::read_to_string(out.join("merged").join("sweep.csv")).unwrap()
    );
    // Too few seeds: the row says so.
    run(&["--seeds", "4", "--out", &d("few")]);
    let few = sweep_rows(&out.join("few"));
    assert!(few[0]["noise_note"].contains("too few"), "{:?}", few[0]);
}

/// A sweep's rows carry Theorem 1's check per seed where it applies (quickstart at f = 1,
/// every seed under the bound), and leave it empty where it does not (f = 2: no guarantee;
/// the erasure rule); two shards merged give the same rows.
#[test]
fn sweep_rows_carry_theorem1_per_seed() {
    let out = tmp("sweep-theorem1");
    let d = |n: &str| out.join(n).to_str().unwrap().to_string();
    let base = [
        "sweep",
        "quickstart",
        "--vary",
        "f=1,2",
        "--seeds",
        "3",
        "-q",
    ];
    let run = |extra: &[&str]| run_ok(&base, extra);
    run(&["--out", &d("full")]);
    let rows = sweep_rows(&out.join("full"));
    assert_eq!(rows.len(), 2);
    for r in &rows {
        let (fraction, seeds) = (&r["theorem1_holds_fraction"], &r["theorem1_seeds"]);
        match r["f"].as_str() {
            "1" => {
                assert_eq!(r["guarantee_holds"], "true", "{r:?}");
                assert_eq!((fraction.as_str(), seeds.as_str()), ("1", "3"), "{r:?}");
            }
            _ => {
                assert_eq!(r["guarantee_holds"], "false", "{r:?}");
                assert_eq!((fraction.as_str(), seeds.as_str()), ("", ""), "{r:?}");
            }
        }
    }
    for i in 1..=2 {
        run(&["--shard", &format!("{i}/2"), "--out", &d(&format!("s{i}"))]);
    }
    let o = orchestrator(&["sweep", "merge", &d("s1"), &d("s2"), "--out", &d("merged")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let a = std::fs::read_to_string(out.join("full").join("sweep.csv")).unwrap();
    let b = std::fs::read_to_string(out.join("merged").join("sweep.csv")).unwrap();
    assert_eq!(a, b, "sweep.csv differs");
    // The erasure rule: Theorem 1 is not its theorem.
    let o = orchestrator(&[
        "sweep",
        "theorem2-erasure",
        "--vary",
        "channel.p=0.1",
        "--seeds",
        "2",
        "-q",
        "--out",
        &d("erasure"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = &sweep_rows(&out.join("erasure"))[0];
    assert_eq!(r["guarantee_holds"], "true", "{r:?}");
    assert_eq!(r["theorem1_seeds"], "", "{r:?}");
}

/// `sweep --shard I/N` runs disjoint slices of the (point, seed) units; `sweep merge` of the
/// three shards writes exactly the files of the unsharded sweep, and refuses a missing
/// shard or a shard of another sweep.
#[test]
fn three_shards_merge_into_the_unsharded_sweep() {
    let out = tmp("shards");
    let d = |n: &str| out.join(n).to_str().unwrap().to_string();
    let base = [
        "sweep",
        "theorem2-worst-case",
        "--vary",
        "channel.p=0.1,0.3,0.5",
        "--vary",
        "algorithm.m=3,4",
        "--seeds",
        "40",
        "-q",
    ];
    let run = |extra: &[&str]| run_ok(&base, extra);
    run(&["--out", &d("full")]);
    for i in 1..=3 {
        run(&["--shard", &format!("{i}/3"), "--out", &d(&format!("s{i}"))]);
    }
    let o = orchestrator(&[
        "sweep",
        "merge",
        &d("s2"),
        &d("s3"),
        &d("s1"),
        "--out",
        &d("merged"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["sweep.csv", "mss.csv", "mse.csv"] {
        let a = std::fs::read_to_string(out.join("full").join(f)).unwrap();
        let b = std::fs::read_to_string(out.join("merged").join(f)).unwrap();
        assert_eq!(a, b, "{f} differs");
    }
    assert!(out.join("merged").join("sweep.png").exists());
    // Into one of its own shards, even with --force: refused, the shard kept.
    let o = orchestrator(&[
        "sweep",
        "merge",
        &d("s1"),
        &d("s2"),
        &d("s3"),
        "--out",
        &format!("{}/", d("s1")),
        "--force",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("it is one of the shards merged"), "{err}");
    assert!(out.join("s1/shard.json").exists() && out.join("s1/samples.jsonl").exists());
    // A damaged record (a seed without its open-loop fractions, or its squared errors): the
    // point's row says so, and nothing panics.
    for (field, empty) in [
        ("open_loop", "[]"),
        ("squared", "[]"),
        ("squared", "[[1,2]]"),
    ] {
        let bad = out.join(format!("s1-{field}-{}", empty.len()));
        std::fs::create_dir_all(&bad).unwrap();
        for f in ["shard.json", "samples.jsonl", "scenario.toml"] {
            std::fs::copy(out.join("s1").join(f), bad.join(f)).unwrap();
        }
        let text = std::fs::read_to_string(bad.join("samples.jsonl")).unwrap();
        let mut lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        lines[0][field] = serde_json::from_str(empty).unwrap();
        let text: String = lines.iter().map(|v| format!("{v}\n")).collect();
        std::fs::write(bad.join("samples.jsonl"), text).unwrap();
        let o = orchestrator(&[
            "sweep",
            "merge",
            bad.to_str().unwrap(),
            &d("s2"),
            &d("s3"),
            "--out",
            &format!("{}-merged", bad.display()),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{field} = {empty}: {err}");
        assert!(err.contains("damaged results"), "{field} = {empty}: {err}");
    }
    // A shard directory run again with another grid (or a damaged shard.json) keeps its
    // units unless given --force.
    let s1 = d("s1b");
    std::fs::create_dir_all(&s1).unwrap();
    for f in ["shard.json", "samples.jsonl", "scenario.toml"] {
        std::fs::copy(out.join("s1").join(f), out.join("s1b").join(f)).unwrap();
    }
    let before = std::fs::read_to_string(out.join("s1b/samples.jsonl")).unwrap();
    let other: Vec<&str> = base
        .iter()
        .map(|a| if *a == "40" { "41" } else { a })
        .chain(["--shard", "1/3", "--out", &s1])
        .collect();
    let o = orchestrator(&other);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("units of another shard") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("s1b/samples.jsonl")).unwrap(),
        before
    );
    let forced: Vec<&str> = other.iter().copied().chain(["--force"]).collect();
    assert!(orchestrator(&forced).status.success());
    assert_ne!(
        std::fs::read_to_string(out.join("s1b/samples.jsonl")).unwrap(),
        before
    );
    // Shards of splits into different N.
    let o = orchestrator(&[
        "sweep",
        "theorem2-worst-case",
        "--vary",
        "channel.p=0.1,0.3,0.5",
        "--vary",
        "algorithm.m=3,4",
        "--seeds",
        "40",
        "-q",
        "--shard",
        "2/2",
        "--out",
        &d("half2"),
    ]);
    assert!(o.status.success());
    let o = orchestrator(&["sweep", "merge", &d("s1"), &d("half2"), "--out", &d("m-n")]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("splits into different N"), "{err}");
    // Missing shard; shard of another sweep.
    let o = orchestrator(&["sweep", "merge", &d("s1"), &d("s2"), "--out", &d("m2")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("exactly once"));
    let o = orchestrator(&[
        "sweep",
        "theorem2-worst-case",
        "--vary",
        "channel.p=0.1",
        "--seeds",
        "40",
        "-q",
        "--shard",
        "3/3",
        "--out",
        &d("other"),
    ]);
    assert!(o.status.success());
    let o = orchestrator(&[
        "sweep",
        "merge",
        &d("s1"),
        &d("s2"),
        &d("other"),
        "--out",
        &d("m3"),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("another sweep"));
    assert!(
        orchestrator(&[
            "sweep",
            "x",
            "--vary",
            "f=1",
            "--shard",
            "4/3",
            "--out",
            &d("bad")
        ])
        .status
        .code()
            == Some(2)
    );
}

/// The up-front check of what a run takes: memory is flat in the rounds, so the rows its
/// files take grow with the length; a run whose rows would not fit on the output's file
/// system is refused before anything is created (exit 2, with the rounds that fit), one that
/// takes a large share is told on stderr and runs. (`SECEST_DISK_AVAILABLE` plays a small
/// disk; marginal-mode is estimated at 276 to 960 bytes of rows a round, so 100,000 rounds
/// write 27.6 to 96 MB, and write about 85 MB.)
/// `simulate marginal-mode --rounds 100000` into `dir/out` with `free` bytes of disk said free.
fn long_simulate(dir: &std::path::Path, out: &str, free: &str, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_orchestrator"))
        .args(["simulate", "marginal-mode", "--rounds", "100000", "-q"])
        .args(extra)
        .arg("--out")
        .arg(dir.join(out))
        .env("SECEST_DISK_AVAILABLE", free)
        .output()
        .unwrap()
}

/// The bytes of `trajectory.csv` and `modes.csv` in `dir`.
fn row_bytes(dir: &std::path::Path) -> u64 {
    ["trajectory.csv", "modes.csv"]
        .iter()
        .map(|f| std::fs::metadata(dir.join(f)).unwrap().len())
        .sum()
}

#[test]
fn a_run_too_long_for_the_disk_is_refused_up_front() {
    let dir = tmp("disk");
    let with_disk = |free: &str, out: &str| long_simulate(&dir, out, free, &[]);
    let o = with_disk("25000000", "small");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("100000 rounds write 26.3 MiB to 91.6 MiB of rows")
            && err.contains("use at most 23435 rounds"),
        "{err}"
    );
    assert!(
        !dir.join("small").exists(),
        "a refused run created its outputs"
    );

    let o = with_disk("200000000", "tight");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("note: 100000 rounds write"), "{err}");
    // What the estimate says is what was written, within a quarter.
    let written = row_bytes(&dir.join("tight"));
    assert!(
        (72_000_000..=96_000_000).contains(&written),
        "{written} bytes of rows against 96 MB estimated"
    );

    let o = with_disk("24000000000", "roomy");
    assert!(o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("note:"));
}

/// `--rows-every` shrinks what the disk check expects: a run refused for its rows fits with
/// one round's rows in ten, and writes about a tenth.
#[test]
fn rows_every_makes_a_long_run_fit() {
    let dir = tmp("rows-every");
    let run = |out: &str, extra: &[&str]| long_simulate(&dir, out, "25000000", extra);
    let o = run("all", &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--rows-every"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = run("tenth", &["--rows-every", "10"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let written = row_bytes(&dir.join("tenth"));
    assert!(
        (7_200_000..=9_600_000).contains(&written),
        "{written} bytes of rows, a tenth of the full run's 72-96 MB"
    );
    let o = run("zero", &["--rows-every", "0"]);
    assert_eq!(o.status.code(), Some(2), "--rows-every 0 is bad input");
}

/// A noisy plant's outputs carry its measure: the steady-state MSE per node and mode beside
/// the centralized Kalman filter's, in summary.json, the printed summary and the run page.
#[test]
fn a_noisy_run_reports_its_mse_against_the_centralized_filter() {
    let dir = tmp("noisy");
    let o = orchestrator(&["simulate", "noisy-plant", "--out", dir.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("noisy plant: errors do not go to 0")
            && out.contains("centralized Kalman filter"),
        "{out}"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let nz = &s["noise"];
    assert_eq!(nz["from_round"], 150);
    let c = nz["centralized"]
        .as_array()
        .expect("the centralized filter");
    assert_eq!(c.len(), 3);
    for m in c {
        let (meas, pred) = (
            m["measured_mse"].as_f64().unwrap(),
            m["predicted_mse"].as_f64().unwrap(),
        );
        assert!(pred > 0.0 && meas > 0.0 && meas < 10.0 * pred, "{m}");
    }
    let ratio = nz["max_mse_ratio"].as_f64().unwrap();
    assert!((1.0..100.0).contains(&ratio), "{ratio}");
    assert_eq!(nz["per_node"].as_array().unwrap().len(), 8);
    let page = std::fs::read_to_string(dir.join("index.html")).unwrap();
    assert!(
        page.contains("Noisy plant") && page.contains("ratio to the centralized prediction"),
        "the run page has no noise section"
    );
    // A noise-free run has no noise section.
    let dir2 = tmp("noise-free");
    let o = orchestrator(&["simulate", "quickstart", "--out", dir2.to_str().unwrap()]);
    assert!(o.status.success());
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir2.join("summary.json")).unwrap()).unwrap();
    assert!(s.get("noise").is_none());
}

/// A dense graph's files written once (summary.json's per-link counts, links.csv, graph.dot) are in
/// the estimate that `check` prints and the disk check uses: a complete graph of 3,000
/// nodes wrote 1.3 GB of them for a few rounds, unannounced.
#[test]
fn a_dense_graphs_files_are_in_the_estimate() {
    let dir = tmp("dense");
    let sets = [
        "graph={kind=\"complete\", nodes=300}",
        "sensors[0].nodes=\"0..3\"",
        "sensors[1].nodes=\"3..6\"",
        "sensors[2].nodes=\"6..9\"",
    ];
    let mut args = vec!["check", "--json"];
    for s in &sets {
        args.extend(["--set", s]);
    }
    let o = orchestrator(&args);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let once = v["memory"]["once_bytes"].as_u64().unwrap();
    let (low, high) = (
        v["memory"]["disk_bytes_low"].as_u64().unwrap(),
        v["memory"]["disk_bytes"].as_u64().unwrap(),
    );
    let out = dir.join("run");
    let mut args = vec![
        "simulate",
        "--rounds",
        "20",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    for s in &sets {
        args.extend(["--set", s]);
    }
    // The estimate for the scenario's own rounds, less the rows of the rounds not run.
    let o = orchestrator(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let size = |f: &str| std::fs::metadata(out.join(f)).map_or(0, |m| m.len());
    let written = size("summary.json") + size("links.csv") + size("graph.dot");
    assert!(
        written <= once && written >= once / 2,
        "summary.json, links.csv and graph.dot: {written} bytes written, {once} estimated"
    );
    assert!(low <= high && high >= once, "{low} {high} {once}");
    // Too little disk for them: refused, with the reason.
    let o = Command::new(env!("CARGO_BIN_EXE_orchestrator"))
        .args(&args)
        .env("SECEST_DISK_AVAILABLE", (once / 4).to_string())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("per-link counts and edges"), "{err}");
}

/// An erasure-delay run's counts add up to more than it sent (replays are deliveries, the
/// erasures drops): the summary and the page say why, and the counts are what they say.
#[test]
fn erasure_delay_counts_say_why_they_exceed_what_was_sent() {
    let out = tmp("erasure-delay");
    let o = orchestrator(&[
        "simulate",
        "proposition1-erasure-delay",
        "--rounds",
        "60",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("delivered + dropped exceeds sent"), "{text}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let c = &s["channel"];
    let n = |k: &str| c[k].as_u64().unwrap();
    assert!(n("delivered") + n("dropped") > n("sent"), "{c}");
    let page = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(page.contains("delivered + dropped exceeds sent"));
    // Other channels do not carry the note.
    let o = orchestrator(&[
        "simulate",
        "--rounds",
        "20",
        "--out",
        out.join("qs").to_str().unwrap(),
    ]);
    assert!(!String::from_utf8_lossy(&o.stdout).contains("exceeds sent"));
}

/// A directory that holds no results of the tool but files of the names it writes (the
/// user's own index.html, check.txt) is refused without --force: a run replaced them. And
/// `check --graph-out` writes beside a run of its own scenario only: it replaced another
/// scenario's graph.dot and MEDAG files.
#[test]
fn the_users_files_and_another_scenarios_graphs_are_not_replaced() {
    let dir = tmp("strangers");
    let mine = dir.join("mine");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("index.html"), "<html>mine").unwrap();
    std::fs::write(mine.join("notes.txt"), "mine").unwrap();
    let o = orchestrator(&[
        "simulate",
        "--rounds",
        "5",
        "-q",
        "--out",
        mine.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("(index.html)") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(mine.join("index.html")).unwrap(),
        "<html>mine"
    );
    assert!(!mine.join("scenario.toml").exists());
    // With --force: the tool's names are replaced, the rest is left.
    let o = orchestrator(&[
        "simulate",
        "--rounds",
        "5",
        "-q",
        "--force",
        "--out",
        mine.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read_to_string(mine.join("notes.txt")).unwrap(),
        "mine"
    );
    // A run's leftovers (killed before its summary: its scenario.toml, no summary.json) are
    // the tool's, whichever scenario runs next (tests/processes.rs kills a run and starts
    // another scenario in its directory).
    std::fs::remove_file(mine.join("summary.json")).unwrap();
    let o = orchestrator(&[
        "simulate",
        "theorem2-erasure",
        "--rounds",
        "5",
        "-q",
        "--out",
        mine.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_file(mine.join("summary.json")).unwrap();
    let o = orchestrator(&[
        "simulate",
        "--rounds",
        "5",
        "-q",
        "--out",
        mine.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // check --graph-out: another scenario's run is refused, its own is fine.
    let dot = std::fs::read_to_string(mine.join("graph.dot")).unwrap();
    let o = orchestrator(&[
        "check",
        "theorem2-erasure",
        "--graph-out",
        mine.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("another scenario"), "{err}");
    assert_eq!(
        std::fs::read_to_string(mine.join("graph.dot")).unwrap(),
        dot
    );
    // (The run's scenario.toml records its `--rounds 5`: the same edit is the same scenario.)
    let o = orchestrator(&[
        "check",
        "quickstart",
        "--set",
        "rounds=5",
        "--graph-out",
        mine.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// `report DIR` of a damaged summary.json is refused, naming it, and the page is left as
/// it was: a truncated or foreign summary gave a page without its verdict, or "Converged:
/// no" of a run that converged, with exit 0.
#[test]
fn report_refuses_a_damaged_summary() {
    let dir = tmp("report-damaged");
    let out = dir.join("run");
    let o = orchestrator(&[
        "simulate",
        "--rounds",
        "5",
        "-q",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = orchestrator(&["report", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let page = std::fs::read_to_string(out.join("index.html")).unwrap();
    let whole = std::fs::read_to_string(out.join("summary.json")).unwrap();
    // Edited to hold what the tool never writes: it gave a page of "-1 rounds", exit 0.
    let edited = |path: &str, to: serde_json::Value| {
        let mut v: serde_json::Value = serde_json::from_str(&whole).unwrap();
        *v.pointer_mut(path).expect(path) = to;
        serde_json::to_string_pretty(&v).unwrap()
    };
    for (bad, says) in [
        (whole[..whole.len() / 2].to_string(), "not valid JSON"),
        ("{}".into(), "not a summary of this tool"),
        ("[1, 2]".into(), "not a summary of this tool"),
        (
            edited("/rounds", serde_json::json!(-1)),
            "`rounds` is -1, not a whole number, 0 or more",
        ),
        (
            edited("/converged", serde_json::json!("yes")),
            "`converged` is \"yes\", not true or false",
        ),
        (
            edited("/per_node/2/counters/messages", serde_json::json!("many")),
            "`per_node[2].counters.messages` is \"many\", not a whole number",
        ),
        (
            edited("/final_max_mode_error", serde_json::json!(-0.5)),
            "`final_max_mode_error` is -0.5, not a number 0 or more",
        ),
    ] {
        std::fs::write(out.join("summary.json"), bad).unwrap();
        let o = orchestrator(&["report", out.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains("summary.json") && err.contains(says), "{err}");
        assert_eq!(
            std::fs::read_to_string(out.join("index.html")).unwrap(),
            page
        );
    }
}

/// A sweep of another grid into a sweep's directory keeps the earlier points' rows unless
/// given --force: it dropped them ("2 rows of points not in this grid left out", exit 0).
#[test]
fn another_grid_does_not_drop_a_sweeps_rows_unasked() {
    let out = tmp("grid-drop");
    let d = out.join("s");
    let sweep = |p: &str, force: bool| {
        let mut args = vec![
            "sweep",
            "theorem2-worst-case",
            "--vary",
            p,
            "--seeds",
            "30",
            "-q",
            "--out",
            d.to_str().unwrap(),
        ];
        if force {
            args.push("--force");
        }
        orchestrator(&args)
    };
    assert!(sweep("channel.p=0.1,0.2", false).status.success());
    let rows = std::fs::read_to_string(d.join("sweep.csv")).unwrap();
    let o = sweep("channel.p=0.3", false);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("holds 2 points not in this grid") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(d.join("sweep.csv")).unwrap(), rows);
    // A grid that holds them (and more) resumes; --force drops them.
    let o = sweep("channel.p=0.1,0.2,0.3", false);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let grown = std::fs::read_to_string(d.join("sweep.csv")).unwrap();
    assert!(
        rows.lines().all(|l| grown.lines().any(|g| g == l)),
        "{grown}"
    );
    assert_eq!(grown.lines().count(), 4);
    let o = sweep("channel.p=0.3", true);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read_to_string(d.join("sweep.csv"))
            .unwrap()
            .lines()
            .count(),
        2
    );
}

/// On resume, a row whose id is not even one the tool writes is said to be corrupted, by
/// its file and line: it was explained as "the rounds measured ... or the tool version
/// changed", which sent the user looking for a change they had not made. A well-formed id
/// of another identity still says that.
#[test]
fn a_resumed_sweep_names_a_corrupted_row_id_by_its_line() {
    let d = tmp("sweep-bad-id").join("s");
    let sweep = |quiet: bool| {
        let mut args = vec![
            "sweep",
            "theorem2-worst-case",
            "--vary",
            "channel.p=0.1,0.2",
            "--seeds",
            "2",
            "--out",
            d.to_str().unwrap(),
        ];
        if quiet {
            args.push("-q");
        }
        orchestrator(&args)
    };
    let o = sweep(true);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(d.join("sweep.csv")).unwrap();
    let with_id = |id: &str| {
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        assert_eq!(csv_cells(&lines[2])[1].len(), 16, "{}", lines[2]);
        // (The point cell holds no comma or quote: the id is the second cell.)
        let (first, rest) = lines[2].split_once(',').unwrap();
        let (_, rest) = rest.split_once(',').unwrap();
        lines[2] = format!("{first},{id},{rest}");
        std::fs::write(d.join("sweep.csv"), lines.join("\n") + "\n").unwrap();
    };
    for bad in ["0123456789abcdeX", "12ab", ""] {
        with_id(bad);
        let o = sweep(false);
        let msg = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let csv = d.join("sweep.csv");
        assert!(
            msg.contains(&format!(
                "1 points run, 1 reused, 1 run again (line 3 of {} is corrupted: its id {bad:?} is not one the tool writes (16 hex digits))",
                csv.display()
            )),
            "{bad}: {msg}"
        );
        assert!(!msg.contains("tool version"), "{msg}");
        assert_eq!(std::fs::read_to_string(&csv).unwrap(), text, "{bad}");
    }
    with_id("0123456789abcdef");
    let o = sweep(false);
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(
        msg.contains("1 run again (the rounds measured (--at, --mss-rounds) or the tool version"),
        "{msg}"
    );
    // A row cut short (a write that did not finish): said so, by its line, and run again.
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let cells = csv_cells(&lines[2]).len();
    let cut: Vec<&str> = lines[2].splitn(6, ',').take(5).collect();
    lines[2] = cut.join(",");
    std::fs::write(d.join("sweep.csv"), lines.join("\n") + "\n").unwrap();
    let o = sweep(false);
    let msg = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = d.join("sweep.csv");
    assert!(
        msg.contains(&format!(
            "1 run again (line 3 of {} is damaged: 5 cells of {cells})",
            csv.display()
        )),
        "{msg}"
    );
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), text);
}

/// `sweep --set` edits the scenario before the grid is laid over it, as `simulate --set`
/// does: the sweep's scenario.toml is the edited text, and its points run it.
#[test]
fn sweep_takes_set_edits_under_its_grid() {
    let out = tmp("sweep-set");
    let d = out.join("s");
    let o = orchestrator(&[
        "sweep",
        "theorem2-worst-case",
        "--set",
        "rounds=30",
        "--vary",
        "channel.p=0.1,0.2",
        "--seeds",
        "30",
        "-q",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(d.join("scenario.toml")).unwrap();
    assert!(text.lines().any(|l| l.trim() == "rounds = 30"), "{text}");
    let csv = std::fs::read_to_string(d.join("mse.csv")).unwrap();
    // The default rounds of mse.csv are the point's K/4, K/2 and K-1: 7, 15 and 29.
    assert!(
        csv.lines()
            .skip(1)
            .all(|l| [",7,", ",15,", ",29,"].iter().any(|k| l.contains(k))),
        "{csv}"
    );
    let o = orchestrator(&[
        "sweep",
        "theorem2-worst-case",
        "--set",
        "bogus.key=1",
        "--vary",
        "channel.p=0.1",
        "--out",
        out.join("bad").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.join("bad").exists());
}

/// `figure pbar --m 3,4,3` gave duplicate table rows and curves; `sweep --jobs 0` meant 1.
#[test]
fn repeated_m_and_zero_jobs_are_refused() {
    let dir = tmp("dup-m");
    let o = orchestrator(&[
        "figure",
        "pbar",
        "--m",
        "3,4,3",
        "--out",
        dir.join("p").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--m 3 is given twice"), "{err}");
    assert!(!dir.join("p").exists());
    let o = orchestrator(&[
        "sweep",
        "quickstart",
        "--vary",
        "f=1",
        "--jobs",
        "0",
        "--out",
        dir.join("s").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--jobs must be at least 1"), "{err}");
}

/// Two commands writing into one directory at once mixed their files (one run's
/// summary.json beside another's trajectory.csv, both exit 0). A directory another process
/// holds (here the test, with the lock a claim takes) is refused before anything in it is
/// touched; once it is let go, the command runs.
#[test]
fn a_directory_another_process_is_writing_into_is_refused() {
    use std::os::fd::AsRawFd;
    let dir = tmp("locked");
    std::fs::write(dir.join("keep.txt"), "mine").unwrap();
    let held = std::fs::File::open(&dir).unwrap();
    // SAFETY: flock on a descriptor the test owns.
    assert_eq!(
        unsafe { libc::flock(held.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) },
        0
    );
    let d = dir.to_str().unwrap();
    // (`run` claims its directory as `simulate` does, in `claim_run`; it is left out here
    // because it needs the node and plant binaries, which this package's tests do not build.)
    for args in [
        vec!["simulate", "--out", d],
        vec![
            "sweep",
            "quickstart",
            "--vary",
            "seed=1,2",
            "--seeds",
            "1",
            "--out",
            d,
        ],
        vec!["figure", "pbar", "--out", d],
    ] {
        let o = orchestrator(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("another orchestrator is writing into it now"),
            "{err}"
        );
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names, ["keep.txt"], "{args:?}: nothing written");
    }
    drop(held);
    std::fs::remove_file(dir.join("keep.txt")).unwrap();
    let o = orchestrator(&["simulate", "--out", d]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
