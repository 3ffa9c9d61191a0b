//! The `orchestrator` binary as a user runs it.

use std::path::PathBuf;
use std::process::{Command, Output};

fn orchestrator(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_orchestrator"))
        .args(args)
        .output()
        .expect("the orchestrator binary runs")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("secest-cli-{}-{name}", std::process::id()));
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
    for key in ["final_abs_error", "final_rel_error", "role", "modes"] {
        assert!(node.get(key).is_some(), "per_node lacks `{key}`");
    }
    for key in ["sent", "delivered", "dropped", "delayed"] {
        assert!(
            summary["channel"].get(key).is_some(),
            "channel lacks `{key}`"
        );
    }
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("round,node,role,abs_error,rel_error"));
    let rows = lines.count();
    assert_eq!(rows as u64, summary["rounds"].as_u64().unwrap() * 12);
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
