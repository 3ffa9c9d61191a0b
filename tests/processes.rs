//! Integration tests with real processes over real iceoryx2: `orchestrator run` launches a
//! plant process and one process per node. Every wait has a watchdog; no test asserts a
//! duration.

use secest::design::f_local_violations;
use secest_tests::procs::{self, children_of, is_dead, scratch, start_run, wait};
use secest_tests::{config, run};
use serde_json::Value;
use std::time::{Duration, Instant};

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or(u64::MAX)
}

/// The in-process run of the same scenario, and the comparison with a process run: the
/// digest, and where they first differ when they do.
fn assert_same_as_simulate(name: &str, text: &str, summary: &Value, traj: &std::path::Path) {
    let sc = scenario::parse(text, name)
        .unwrap_or_else(|e| panic!("{e}"))
        .scenario;
    let sim = run(sc);
    let want = sim.digest();
    let got = summary["trace_digest"].as_str().unwrap_or_default();
    if got != want {
        let rows = procs::trajectory(traj);
        let nodes = sim.trace.nodes;
        for (k, i, abs, rel) in rows {
            let (sa, sr) = sim.trace.round_errors(k);
            let _ = nodes;
            if abs.to_bits() != sa[i].to_bits() || rel.to_bits() != sr[i].to_bits() {
                panic!(
                    "{name}: processes and simulate first differ at round {k}, node {i}: abs {abs:e} vs {:e}, rel {rel:e} vs {:e}",
                    sa[i], sr[i]
                );
            }
        }
        panic!("{name}: digests differ ({got} vs {want}) although every error matches");
    }
    secest_tests::assert_counts_and_verdict(name, summary, &sim);
}

fn assert_clean(name: &str, summary: &Value) {
    let p = &summary["processes"];
    assert_eq!(summary["mode"], "processes");
    assert_eq!(
        u(&p["ipc_losses"]),
        0,
        "{name}: the IPC layer lost messages"
    );
    assert_eq!(
        p["leftover_shm"],
        Value::Array(vec![]),
        "{name}: shared memory left behind"
    );
    let sleeps = &p["timing"]["rounds_sleeps"];
    for who in ["nodes", "plant", "orchestrator"] {
        assert!(
            sleeps[who].is_u64(),
            "{name}: rounds_sleeps.{who}: {sleeps}"
        );
    }
}

#[test]
fn processes_and_simulate_give_the_same_bits_for_every_config() {
    let _serial = procs::serial();
    for (name, text) in scenario::EMBEDDED {
        let dir = scratch(&format!("digest-{name}"));
        let (st, summary, err) = procs::run(&[name], &dir, &format!("orchestrator run {name}"));
        assert!(st.success(), "{name}: exit {st}\n{err}");
        assert_clean(name, &summary);
        assert_same_as_simulate(name, text, &summary, &dir.join("out/trajectory.csv"));
    }
}

/// One quickstart variant per strategy family, with the adversary at node 3 (a source of one
/// mode and a level-1 node of the other): SW-LFSE converges, bit for bit as in-process. The
/// channel-aware strategies also run on the delay and erasure-delay channels, where what they
/// compute from the channel (late and replayed messages) differs from the schedule's.
#[test]
fn adversary_injection_per_strategy_family() {
    let _serial = procs::serial();
    let base = scenario::embedded("quickstart").unwrap();
    let cut = base.find("[[adversary]]").unwrap();
    let families = [
        "strategy = \"honest\"",
        "strategy = \"silent\"",
        "strategy = \"crash\"\nat = 40",
        "strategy = \"constant\"\nvalue = 1e6",
        "strategy = \"bias\"\noffset = 3.0",
        "strategy = \"random\"\nscale = 10.0",
        "strategy = \"ramp\"\nslope = 0.5",
        "strategy = \"two-faced\"\noffset = 100.0",
        "strategy = \"stealthy\"\nside = \"low\"",
        "strategy = \"fresh-stale\"\nage = 8",
        "strategy = \"future-stamp\"\nahead = 3",
        "strategy = \"ancient-stamp\"\noffset = 5.0",
        "strategy = \"garbage\"\nkind = \"mixed\"",
        "strategy = \"conflicting-source\"\nx0 = [-5.0, 4.0, 1.0]",
        "strategy = \"opportunist\"\noffset = 100.0",
        "strategy = \"freshest\"\noffset = 100.0",
    ];
    let chan = base.find("[channel]").unwrap();
    let delay = "[channel]\nmodel = \"delay\"\nT = 3\n\n";
    let erasure_delay = "[channel]\nmodel = \"erasure-delay\"\ne = 0.4\nT = 3\n\n";
    let mut variants: Vec<(String, String)> = families
        .iter()
        .map(|fam| (fam.to_string(), base[..cut].to_string()))
        .collect();
    for fam in [
        "strategy = \"opportunist\"\noffset = 100.0",
        "strategy = \"freshest\"\noffset = 100.0",
    ] {
        for (name, channel) in [("delay", delay), ("erasure-delay", erasure_delay)] {
            variants.push((
                format!("{fam}\n# {name}"),
                format!("{}{channel}", &base[..chan]),
            ));
        }
    }
    for (fam, head) in &variants {
        let fam = fam.as_str();
        let text = format!("{head}[[adversary]]\nnodes = [3]\n{fam}\n");
        let first = fam.lines().next().unwrap_or(fam);
        let label = match fam.rsplit_once("# ") {
            Some((_, channel)) => format!("{first} {channel}"),
            None => first.to_string(),
        };
        let label = label.as_str();
        let dir = scratch(&format!("adv-{}", label.replace(['"', ' ', '='], "")));
        let file = dir.join("scenario.toml");
        std::fs::write(&file, &text).unwrap();
        let (st, summary, err) = procs::run(&[file.to_str().unwrap()], &dir, label);
        assert!(st.success(), "{label}: exit {st}\n{err}");
        assert_clean(label, &summary);
        assert_eq!(
            summary["converged"],
            Value::Bool(true),
            "{label}: {}",
            summary["final_max_rel_error"]
        );
        assert_same_as_simulate(label, &text, &summary, &dir.join("out/trajectory.csv"));
        if fam.contains("garbage") {
            let refused: u64 = summary["per_node"]
                .as_array()
                .unwrap()
                .iter()
                .map(|n| u(&n["counters"]["undecodable"]) + u(&n["counters"]["non_finite_values"]))
                .sum();
            assert!(refused > 0, "the garbage reached the nodes and was refused");
        }
    }
}

/// `kill -9` of a node process mid-run: the run goes on, the death is reported, and the
/// regular nodes converge since the dead node and the adversary stay f-local.
#[test]
fn a_killed_node_counts_as_silent_and_the_rest_converge() {
    let _serial = procs::serial();
    let sc = config("theorem1-schedule");
    let d = secest::sim::Design::new(&sc).unwrap();
    let mut faulty = sc.adversary_ids();
    let victim = (0..sc.graph.len())
        .filter(|&v| d.regular[v])
        .filter(|&v| {
            let mut with = faulty.clone();
            with.push(v);
            f_local_violations(&sc.graph, &with, sc.f).is_empty()
        })
        .find(|&v| {
            d.plans
                .iter()
                .any(|p| p.consensus.iter().any(|c| c.neighbours.contains(&v)))
        })
        .expect("a node whose death keeps the faults 2-local");
    faulty.push(victim);
    let dir = scratch("crash");
    let kill = format!("{victim}:100");
    let (st, summary, err) = procs::run(
        &["theorem1-schedule", "--kill-at", &kill],
        &dir,
        "crash run",
    );
    assert!(st.success(), "exit {st}\n{err}");
    assert_clean("crash", &summary);
    let crashed = summary["processes"]["crashed"].as_array().unwrap();
    assert_eq!(crashed.len(), 1, "{crashed:?}");
    assert_eq!(u(&crashed[0]["node"]), victim as u64);
    // Silent from round 100 exactly (killed from outside once round 100 was recorded, it
    // had run ahead by up to the window).
    assert_eq!(u(&crashed[0]["round"]), 100, "{crashed:?}");
    assert_eq!(summary["per_node"][victim]["role"], "crashed");
    assert_eq!(
        summary["converged"],
        Value::Bool(true),
        "{}",
        summary["final_max_rel_error"]
    );
    assert_eq!(u(&summary["processes"]["rounds_completed"]), 400);
    // A dead node is an adversary the design did not count: Theorem 1 is not checked, and
    // the summary says why.
    assert!(summary["theorem1"].is_null(), "{}", summary["theorem1"]);
    let why = summary["theorem1_not_checked"].as_str().unwrap_or_default();
    assert!(
        why.contains("died") && why.contains(&format!("node {victim}")),
        "{why}"
    );
}

/// The plant's death ends every process of the run, and the summary says why.
#[test]
fn the_plant_dying_ends_the_run_cleanly() {
    let _serial = procs::serial();
    let dir = scratch("plant");
    let (st, summary, _) = procs::run(
        &["quickstart", "--kill-at", "plant:50"],
        &dir,
        "plant death",
    );
    assert_eq!(st.code(), Some(3));
    let why = summary["processes"]["aborted"].as_str().unwrap_or_default();
    assert!(why.contains("plant"), "{why}");
    assert_eq!(u(&summary["processes"]["rounds_completed"]), 50);
    assert!(why.ends_with("at round 50"), "{why}");
    assert_eq!(summary["converged"], Value::Bool(false));
    assert_eq!(summary["processes"]["leftover_shm"], Value::Array(vec![]));
    // The page says why it is "no": the run was not judged (its errors may be tiny).
    let page = std::fs::read_to_string(dir.join("out").join("index.html")).expect("index.html");
    assert!(page.contains("so it is not judged"), "{page}");
}

#[test]
fn two_runs_at_once_do_not_see_each_other() {
    let _serial = procs::serial();
    let a = scratch("conc-a");
    let b = scratch("conc-b");
    let oa = a.join("out");
    let ob = b.join("out");
    let ca = start_run(
        &[
            "theorem1-schedule",
            "--quiet",
            "--out",
            oa.to_str().unwrap(),
        ],
        &a,
    );
    // The second run uses the first one's run directory too: isolation is by prefix.
    let cb = start_run(
        &[
            "theorem1-schedule",
            "--quiet",
            "--out",
            ob.to_str().unwrap(),
        ],
        &a,
    );
    let (sa, _, ea) = wait(ca, "concurrent run a", Duration::from_secs(300));
    let (sb, _, eb) = wait(cb, "concurrent run b", Duration::from_secs(300));
    assert!(sa.success() && sb.success(), "{ea}\n{eb}");
    let text = scenario::embedded("theorem1-schedule").unwrap();
    for (dir, name) in [(&oa, "run a"), (&ob, "run b")] {
        let s: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        assert_clean(name, &s);
        assert_eq!(
            u(&s["processes"]["auth_failures"]),
            0,
            "{name} saw frames of the other run"
        );
        assert_same_as_simulate(name, text, &s, &dir.join("trajectory.csv"));
    }
}

/// A separate process sends frames in node 0's name without its key: every one is rejected
/// and counted, and the estimates are exactly those of the undisturbed run.
#[test]
fn forged_messages_are_rejected() {
    let _serial = procs::serial();
    let dir = scratch("forge");
    let (st, summary, err) = procs::run(&["quickstart", "--forge-as", "0"], &dir, "forger run");
    assert!(st.success(), "exit {st}\n{err}");
    assert!(
        u(&summary["processes"]["auth_failures"]) > 0,
        "the forger's frames reached nobody"
    );
    assert_clean("forge", &summary);
    assert_same_as_simulate(
        "forge",
        scenario::embedded("quickstart").unwrap(),
        &summary,
        &dir.join("out/trajectory.csv"),
    );
}

/// A long `theorem1-schedule` run (14,000 rounds) in `dir`, started and waited on until it
/// has recorded at least 100 rounds (`--status`): a run to interrupt.
fn a_run_past_round_100(dir: &std::path::Path) -> std::process::Child {
    let out = dir.join("out");
    let status = dir.join("status");
    let child = start_run(
        &[
            "theorem1-schedule",
            "--rounds",
            "14000",
            "--quiet",
            "--status",
            status.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        dir,
    );
    let start = Instant::now();
    while std::fs::read_to_string(&status)
        .ok()
        .and_then(|s| s.trim().parse::<u64>().ok())
        .unwrap_or(0)
        < 100
    {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "watchdog: the run recorded no rounds"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    child
}

/// Ctrl-C (SIGINT) stops the run and still writes what it has.
#[test]
fn interrupt_writes_partial_results() {
    let _serial = procs::serial();
    let dir = scratch("sigint");
    let out = dir.join("out");
    let child = a_run_past_round_100(&dir);
    let pid = child.id();
    // SAFETY: signalling our own child.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let (st, _, err) = wait(child, "interrupted run", Duration::from_secs(120));
    assert_eq!(st.code(), Some(130), "{err}");
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["processes"]["interrupted"], Value::Bool(true));
    let done = u(&s["processes"]["rounds_completed"]);
    assert!((100..14000).contains(&done), "{done} rounds recorded");
    let rows = std::fs::read_to_string(out.join("trajectory.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(
        rows as u64,
        done * 24,
        "the trajectory holds every completed round"
    );
    assert_eq!(s["processes"]["leftover_shm"], Value::Array(vec![]));
}

/// A second Ctrl-C (or SIGTERM) does not wait for the run to wind down: the orchestrator
/// exits at once with 130, saying so (a run stuck in its wind-down still ends when asked
/// twice), and its processes go with it.
#[test]
fn a_second_interrupt_exits_at_once() {
    let _serial = procs::serial();
    let dir = scratch("sigint2");
    let child = a_run_past_round_100(&dir);
    let pid = child.id();
    let kids = procs::children_of(pid);
    assert!(!kids.is_empty(), "the run's processes");
    // SAFETY: signalling our own child, twice in a row (two signals of one kind sent
    // together may arrive as one: SIGINT, then SIGTERM, which the orchestrator takes alike).
    unsafe {
        libc::kill(pid as i32, libc::SIGINT);
        libc::kill(pid as i32, libc::SIGTERM);
    }
    let (st, _, err) = wait(child, "twice interrupted run", Duration::from_secs(120));
    assert_eq!(st.code(), Some(130), "{err}");
    assert!(err.contains("interrupted again: exiting now"), "{err}");
    // Its processes see it gone and exit.
    let start = Instant::now();
    let alive = |k: &u32| {
        std::fs::read_to_string(format!("/proc/{k}/stat"))
            .ok()
            .and_then(|st| {
                st.rsplit(')')
                    .next()
                    .map(|r| r.trim_start().starts_with('Z'))
            })
            .is_some_and(|zombie| !zombie)
    };
    while kids.iter().any(alive) {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the run's processes outlived the orchestrator"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `kill -9` of the orchestrator: every process of the run dies with it, and the next run
/// removes what the dead run left in shared memory.
#[test]
fn the_orchestrator_dying_takes_its_processes_along() {
    let _serial = procs::serial();
    let dir = scratch("orch-death");
    let out = dir.join("out");
    let child = start_run(
        &[
            "theorem1-schedule",
            "--rounds",
            "14000",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ],
        &dir,
    );
    let pid = child.id();
    let start = Instant::now();
    let mut kids = Vec::new();
    while kids.len() < 25 && start.elapsed() < Duration::from_secs(60) {
        kids = children_of(pid);
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(kids.len(), 25, "plant + 24 nodes started");
    // SAFETY: signalling our own child.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    let _ = wait(child, "killed orchestrator", Duration::from_secs(30));
    let start = Instant::now();
    while !kids.iter().all(|&k| is_dead(k)) {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "watchdog: children of the killed orchestrator still run"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let runs = dir.join("runs");
    let stale: Vec<String> = std::fs::read_dir(&runs)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        stale.len(),
        1,
        "the killed run left its directory: {stale:?}"
    );
    let prefix = &stale[0];
    let leftover = || {
        std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(prefix.as_str()))
            .count()
    };
    assert!(leftover() > 0, "a killed run leaves shared memory behind");
    // The next run (same run directory) cleans it up.
    let (st, _, err) = procs::run(&["remark-silent-m2"], &dir, "the run after");
    assert!(st.success(), "{err}");
    assert_eq!(
        leftover(),
        0,
        "the next run removed the dead run's shared memory"
    );
    assert!(!runs.join(prefix).exists());
}

/// `--rows-every K`: `run` and `simulate` write the rows of rounds 0, K, 2K, ... and of the
/// last round only, the same bytes as those rounds' rows of a full run; the digest and the
/// verdict are those of the full run (they see every round).
#[test]
fn rows_every_thins_the_rows_of_run_and_simulate_alike() {
    let _serial = procs::serial();
    let dir = scratch("rows-every");
    let (st, summary, err) = procs::run(&["quickstart", "--rows-every", "7"], &dir, "thinned run");
    assert!(st.success(), "exit {st}\n{err}");
    assert_clean("rows-every", &summary);
    assert_eq!(u(&summary["rows_every"]), 7);
    let simulate = |out: &str, k: &str| {
        let o = std::process::Command::new(procs::orchestrator())
            .args([
                "simulate",
                "quickstart",
                "--quiet",
                "--rows-every",
                k,
                "--out",
            ])
            .arg(dir.join(out))
            .output()
            .expect("simulate runs");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_str::<Value>(
            &std::fs::read_to_string(dir.join(out).join("summary.json")).unwrap(),
        )
        .unwrap()
    };
    let (thin, full) = (simulate("thin", "7"), simulate("full", "1"));
    let page =
        |out: &str| std::fs::read_to_string(dir.join(out).join("index.html")).unwrap_or_default();
    assert!(
        page("thin").contains("--rows-every 7"),
        "the page says the rows are thinned"
    );
    assert!(!page("full").contains("--rows-every"), "and only then");
    assert_eq!(u(&thin["rows_every"]), 7);
    assert_eq!(u(&full["rows_every"]), 1);
    for key in [
        "trace_digest",
        "converged",
        "final_max_mode_error",
        "channel",
        "per_node",
    ] {
        assert_eq!(
            summary[key], full[key],
            "run --rows-every 7 and a full simulate: {key}"
        );
        assert_eq!(
            thin[key], full[key],
            "simulate with and without --rows-every: {key}"
        );
    }
    let rounds = u(&full["rounds"]);
    let read = |p: std::path::PathBuf| {
        std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
    };
    for file in ["trajectory.csv", "modes.csv"] {
        let ran = read(dir.join("out").join(file));
        assert_eq!(
            ran,
            read(dir.join("thin").join(file)),
            "{file}: run and simulate"
        );
        // The full file's rows of the rounds kept, in order.
        let whole = read(dir.join("full").join(file));
        let mut lines = whole.lines();
        let header = lines.next().unwrap_or_default();
        let kept: Vec<&str> = std::iter::once(header)
            .chain(lines.filter(|l| {
                let k: u64 = l
                    .split(',')
                    .next()
                    .and_then(|c| c.parse().ok())
                    .unwrap_or(u64::MAX);
                k.is_multiple_of(7) || k + 1 == rounds
            }))
            .collect();
        assert_eq!(
            ran.lines().collect::<Vec<_>>(),
            kept,
            "{file}: the thinned rows"
        );
        let mut seen: Vec<u64> = ran
            .lines()
            .skip(1)
            .filter_map(|l| l.split(',').next()?.parse().ok())
            .collect();
        seen.dedup();
        let want: Vec<u64> = (0..rounds)
            .filter(|k| k.is_multiple_of(7) || k + 1 == rounds)
            .collect();
        assert_eq!(seen, want, "{file}: the rounds with rows");
    }
}
