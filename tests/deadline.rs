//! `orchestrator run --timing deadline`: rounds that close on the clock, over real processes
//! on one host. What the theorems promise must hold (regular nodes converge), and no process
//! can stall another: a SIGSTOPped node, a node that is alive and silent. These runs are not
//! bit-reproducible (timing decides what arrives); what is asserted does not depend on it.

use secest_tests::procs::{self, children_of, scratch, start_run_env, wait};
use std::time::{Duration, Instant};

/// The pid of node `i`'s process among the orchestrator's children (`secest-node-I`).
fn node_pid(orchestrator: u32, i: usize) -> Option<u32> {
    let want = format!("secest-node-{i}");
    children_of(orchestrator).into_iter().find(|p| {
        std::fs::read_to_string(format!("/proc/{p}/comm")).is_ok_and(|c| c.trim() == want)
    })
}

fn recorded(status: &std::path::Path) -> u64 {
    std::fs::read_to_string(status)
        .ok()
        .and_then(|t| t.trim().parse().ok())
        .unwrap_or(0)
}

/// The summary's per-link counts are consistent: every round of every reporting link counted
/// once, as on time, late or lost.
fn assert_link_counts(s: &serde_json::Value, rounds: u64) -> &serde_json::Value {
    let d = &s["processes"]["deadline"];
    assert!(d.is_object(), "no processes.deadline in {s}");
    let links = d["per_link"].as_array().expect("per_link");
    assert!(!links.is_empty());
    for l in links {
        let late: u64 = l["late"]
            .as_array()
            .expect("late")
            .iter()
            .map(|v| v.as_u64().unwrap_or(0))
            .sum();
        let total = l["on_time"].as_u64().unwrap_or(0) + late + l["lost"].as_u64().unwrap_or(0);
        assert_eq!(total, rounds, "link {l}");
    }
    d
}

#[test]
fn deadline_rounds_converge_and_lockstep_summaries_are_unchanged() {
    let _guard = procs::serial();
    let dir = scratch("dl-converge");
    let (st, s, err) = procs::run(
        &["quickstart", "--timing", "deadline", "--period", "10"],
        &dir,
        "deadline quickstart",
    );
    assert!(st.success(), "exit {st}; stderr:\n{err}");
    assert_eq!(s["processes"]["rounds_completed"], 300);
    assert_eq!(s["converged"], true, "{}", s["final_max_mode_error"]);
    let d = assert_link_counts(&s, 300);
    assert_eq!(d["period_ms"], 10.0);
    let page = std::fs::read_to_string(dir.join("out/index.html")).expect("index.html");
    assert!(page.contains("Deadline rounds: what the network did"));
    assert!(page.contains("<th>delay bound (rounds)</th>"));
    assert!(page.contains("the delay bound measured on the run's links"));
    // network-links.csv is processes.deadline.per_link, row by row: every round of a link
    // counted once.
    let csv =
        std::fs::read_to_string(dir.join("out/network-links.csv")).expect("network-links.csv");
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let links = d["per_link"].as_array().expect("per_link");
    assert_eq!(rows.len(), links.len());
    let col = |name: &str| head.iter().position(|h| *h == name).expect(name);
    for (r, l) in rows.iter().zip(links) {
        assert_eq!(r[0], l["from"].to_string(), "{csv}");
        assert_eq!(r[1], l["to"].to_string(), "{csv}");
        let count = |c: &str| r[col(c)].parse::<u64>().expect(c);
        let late: u64 = head
            .iter()
            .filter(|h| h.starts_with("late_") && *h != &"late_mean_rounds")
            .map(|h| count(h))
            .sum();
        assert_eq!(count("on_time") + late + count("lost"), 300, "{csv}");
        assert_eq!(count("lost"), l["lost"].as_u64().expect("lost"));
        assert_eq!(
            count("age_bound"),
            l["age_bound"].as_u64().expect("age_bound")
        );
    }
    assert!(page.contains("network-links.csv") && page.contains("links.csv"));
    // The deadline section is for deadline runs only.
    let dir = scratch("dl-lockstep");
    let (st, s, err) = procs::run(&["quickstart", "--rounds", "40"], &dir, "lockstep");
    assert!(st.success(), "exit {st}; stderr:\n{err}");
    assert!(
        s["processes"].get("deadline").is_none(),
        "{}",
        s["processes"]
    );
    assert!(dir.join("out/links.csv").exists() && !dir.join("out/network-links.csv").exists());
    // The printed summary says what the network did, the figures of summary.json (the
    // modelled channel's counts, which read "0 late" on a perfect channel, are labelled as
    // such).
    let dir = scratch("dl-human");
    let out = dir.join("out");
    let (st, stdout, err) = wait(
        start_run_env(
            &[
                "quickstart",
                "--timing",
                "deadline",
                "--period",
                "10",
                "--rounds",
                "60",
                "--out",
                out.to_str().unwrap(),
            ],
            &dir,
            &[],
        ),
        "deadline run, printed",
        Duration::from_secs(120),
    );
    assert!(st.success(), "exit {st}; stderr:\n{err}");
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("summary.json")).expect("summary.json"),
    )
    .expect("summary.json parses");
    let n = &s["processes"]["deadline"]["network"];
    let line = stdout
        .lines()
        .find(|l| l.contains("network (deadline timing"))
        .unwrap_or_else(|| panic!("no network line in:\n{stdout}"));
    for key in ["frames", "on_time", "late", "lost"] {
        let v = n[key].as_u64().unwrap_or_else(|| panic!("network.{key}"));
        let word = key.replace('_', " ");
        assert!(line.contains(&format!("{v} {word}")), "{key} = {v}: {line}");
    }
    assert!(stdout.contains("messages (the scenario's channel, on what the network delivered)"));
    // Theorem 1 is checked with the window the run had: the delay bound the receivers
    // measured on the links between regular nodes (the network in series with the
    // scenario's channel), unless some reports missed their recording deadline.
    secest_tests::assert_measured_theorem1(&s, Some(&stdout));
    // --period needs deadline timing, and deadline timing a period.
    for args in [
        &["quickstart", "--period", "10"][..],
        &["quickstart", "--timing", "deadline"][..],
        &["quickstart", "--timing", "deadline", "--period", "0.05"][..],
    ] {
        let (st, _, err) = wait(
            start_run_env(args, &dir, &[]),
            "bad flags",
            Duration::from_secs(30),
        );
        assert_eq!(st.code(), Some(2), "{args:?}: {err}");
    }
}

#[test]
fn a_sigstopped_node_stalls_no_one() {
    let _guard = procs::serial();
    let dir = scratch("dl-sigstop");
    let status = dir.join("status");
    let out = dir.join("out");
    let rounds = 400u64;
    // Node 3 is quickstart's Byzantine node: stopping it leaves the one fault f = 1 allows.
    let victim = 3;
    let child = start_run_env(
        &[
            "quickstart",
            "--rounds",
            &rounds.to_string(),
            "--timing",
            "deadline",
            "--period",
            "10",
            "--stall-timeout",
            "20",
            "--status",
            status.to_str().expect("path"),
            "--out",
            out.to_str().expect("path"),
            "--quiet",
        ],
        &dir,
        &[],
    );
    let orch = child.id();
    let start = Instant::now();
    let mut stopped = None;
    while start.elapsed() < Duration::from_secs(60) {
        if stopped.is_none() && recorded(&status) >= 50 {
            if let Some(p) = node_pid(orch, victim) {
                // SAFETY: a signal to a process of this test's own run.
                unsafe { libc::kill(p as i32, libc::SIGSTOP) };
                stopped = Some(p);
            }
        }
        if recorded(&status) >= rounds {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    // Every round was recorded with the node stopped; let it go so that it can leave.
    if let Some(p) = stopped {
        // SAFETY: as above.
        unsafe { libc::kill(p as i32, libc::SIGCONT) };
    }
    let (st, _, err) = wait(
        child,
        "deadline run with a stopped node",
        Duration::from_secs(60),
    );
    assert!(stopped.is_some(), "node {victim}'s process was not found");
    assert!(st.success(), "exit {st}; stderr:\n{err}");
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("summary.json")).expect("summary.json"),
    )
    .expect("summary parses");
    let p = &s["processes"];
    assert_eq!(p["rounds_completed"], rounds, "{}", p["aborted"]);
    assert_eq!(
        p["crashed"].as_array().map(Vec::len),
        Some(0),
        "stopped is not dead"
    );
    let d = &p["deadline"];
    let missing = d["per_node"][victim]["missing_reports"]
        .as_u64()
        .unwrap_or(0);
    assert!(
        missing >= 100,
        "node {victim} missed {missing} reports: {d}"
    );
    assert_eq!(s["converged"], true, "{}", s["final_max_mode_error"]);
    // The stopped node is the adversary: its links are not the theorem's, and the regular
    // nodes' Theorem 1 is still checked.
    secest_tests::assert_measured_theorem1(&s, None);
}

#[test]
fn a_silent_node_that_stays_alive_stalls_no_one() {
    let _guard = procs::serial();
    let dir = scratch("dl-silent");
    let out = dir.join("out");
    let victim = 3;
    let (st, s, err) = procs::run_env(
        &[
            "quickstart",
            "--timing",
            "deadline",
            "--period",
            "10",
            "--transport-adversary",
            "3:silent",
        ],
        &dir,
        "deadline run with a silent node",
        &[],
    );
    assert!(st.success(), "exit {st}; stderr:\n{err}");
    assert_eq!(s["processes"]["rounds_completed"], 300);
    assert_eq!(s["converged"], true, "{}", s["final_max_mode_error"]);
    secest_tests::assert_measured_theorem1(&s, None);
    // The summary says which attack ran, beside the node's strategy.
    let adv = s["adversaries"].as_array().expect("adversaries");
    assert!(
        adv.iter().any(|a| a["node"] == victim
            && a["transport"]
                .as_str()
                .is_some_and(|t| t.starts_with("silent"))),
        "{adv:?}"
    );
    let page = std::fs::read_to_string(out.join("index.html")).expect("index.html");
    assert!(
        page.contains("on the transport: silent"),
        "the page names it"
    );
    let d = assert_link_counts(&s, 300);
    for l in d["per_link"].as_array().expect("links") {
        if l["from"] == victim {
            assert_eq!(l["on_time"], 0, "{l}");
            assert_eq!(l["lost"], 300, "{l}");
        }
    }
    let _ = out;
    // A regular node cannot be made a transport adversary, nor can anyone in lockstep, nor a
    // node twice: refused before anything starts (exit 2, naming the node and the reason).
    for (args, why) in [
        (
            vec![
                "--timing",
                "deadline",
                "--period",
                "10",
                "--transport-adversary",
                "0:silent",
            ],
            "node 0 is regular",
        ),
        (
            vec!["--transport-adversary", "3:silent"],
            "--transport-adversary needs --timing deadline",
        ),
        (
            vec![
                "--timing",
                "deadline",
                "--period",
                "10",
                "--transport-adversary",
                "3:silent",
                "--transport-adversary",
                "3:late:2",
            ],
            "names node 3 twice",
        ),
        (
            vec![
                "--timing",
                "deadline",
                "--period",
                "10",
                "--transport-adversary",
                "3:loud",
            ],
            "3:loud",
        ),
    ] {
        let d = scratch("dl-silent-refused");
        let out = d.join("out");
        let out_s = out.to_string_lossy().into_owned();
        let mut all = vec!["quickstart", "--rounds", "20", "--quiet", "--out", &out_s];
        all.extend(args);
        let child = procs::start_run_env(&all, &d, &[]);
        let (st, _, err) = wait(
            child,
            "a refused transport adversary",
            Duration::from_secs(60),
        );
        assert_eq!(st.code(), Some(2), "{why}: exit {st}; stderr:\n{err}");
        assert!(err.contains(why), "expected {why:?} in:\n{err}");
        assert!(!out.join("summary.json").exists(), "{why}: nothing ran");
    }
}

/// Deadline timing across three network namespaces (Zenoh over TCP between them, iceoryx2
/// within each): the regular nodes converge, every link's rounds are counted once, and the
/// silent live node 3 (on another host than its out-neighbours' orchestrator) stalls no one.
/// Needs root and `ip`; skipped with the reason elsewhere.
#[test]
fn deadline_rounds_across_three_namespaces() {
    use secest_tests::netns::{unavailable, Hosts};
    if let Some(why) = unavailable() {
        eprintln!("skipped: {why}");
        return;
    }
    let _guard = procs::serial();
    let ns = Hosts::new(3).expect("namespaces");
    let dir = scratch("dl-netns");
    let mut hosts = String::from("plant = \"h1\"\n");
    for i in 0..3 {
        hosts.push_str(&format!(
            "\n[[host]]\nname = \"h{i}\"\nlisten = \"tcp/{}:17400\"\n",
            Hosts::addr_of(i)
        ));
        let exec = ns.exec(i);
        if i > 0 && !exec.is_empty() {
            let q: Vec<String> = exec.iter().map(|a| format!("\"{a}\"")).collect();
            hosts.push_str(&format!("exec = [{}]\n", q.join(", ")));
        }
    }
    let hf = dir.join("hosts.toml");
    std::fs::write(&hf, hosts).expect("writing the hosts file");
    let out = dir.join("out");
    let mut cmd = std::process::Command::new(procs::orchestrator());
    ns.command(0, &mut cmd);
    let child = cmd
        .args([
            "run",
            "quickstart",
            "--timing",
            "deadline",
            "--period",
            "10",
        ])
        .arg("--hosts")
        .arg(&hf)
        .arg("--out")
        .arg(&out)
        .args(["--quiet", "--stall-timeout", "30"])
        .args(["--transport-adversary", "3:silent"])
        .env("SECEST_RUN_DIR", dir.join("runs"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("starting the orchestrator");
    let (st, _, err) = wait(
        child,
        "deadline across namespaces",
        Duration::from_secs(120),
    );
    assert!(st.success(), "exit {st}; stderr:\n{err}");
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("summary.json")).expect("summary.json"),
    )
    .expect("summary parses");
    assert_eq!(s["processes"]["rounds_completed"], 300);
    assert_eq!(s["converged"], true, "{}", s["final_max_mode_error"]);
    let d = assert_link_counts(&s, 300);
    for l in d["per_link"].as_array().expect("links") {
        if l["from"] == 3 {
            assert_eq!(l["lost"], 300, "{l}");
        }
    }
}
