//! Deaths during start-up, with real processes: a node or the plant that dies before it opens
//! its inbox, while the connections are being made, or at round 0 is handled like a death
//! mid-run. A node's death is reported with its round and the run goes on without it; the
//! plant's ends the run with exit 3 and a summary. Neither waits for the stall timeout.
//!
//! The phases come from the hidden fault injection `SECEST_FAULT_EXIT=WHO:PHASE`
//! (`secest_ipc::child::fault_point`: the named child `kill -9`s itself at that point).
//!
//! Timing: every run here has `--stall-timeout 300`; a run that waited for the dead process
//! would end only after 300 s (before this was fixed: after the stall timeout, or exit 2 after
//! a 60 s handshake timeout, which the asserted outcome catches). The bound asserted, 120 s,
//! is far below that and far above what these runs take (about a second; 80 s was seen once
//! on a machine at load 15, which the earlier 30 s bound did not survive).

use secest_tests::procs::{self, scratch};
use serde_json::Value;
use std::time::{Duration, Instant};

const BOUND: Duration = Duration::from_secs(120);
const PHASES: [&str; 4] = ["launch", "inbox", "handshake", "round0"];

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or(u64::MAX)
}

fn clean(what: &str, s: &Value) {
    let p = &s["processes"];
    assert_eq!(u(&p["ipc_losses"]), 0, "{what}: IPC losses");
    assert_eq!(p["leftover_shm"], Value::Array(vec![]), "{what}: shm left");
}

/// A node that dies at any start-up phase (or is `kill -9`ed as soon as the run starts) is
/// reported dead at round 0 (round 1 at the latest when it had sent its round-0 report) and
/// every round is still recorded.
#[test]
fn a_node_dying_during_start_up_is_a_death_like_any() {
    let _serial = procs::serial();
    let victim = 0;
    let mut cases: Vec<(String, Vec<String>, Option<String>)> = PHASES
        .iter()
        .map(|ph| {
            (
                format!("node {victim} at {ph}"),
                vec![],
                Some(format!("{victim}:{ph}")),
            )
        })
        .collect();
    cases.push((
        "--kill-at 0:0".into(),
        vec!["--kill-at".into(), format!("{victim}:0")],
        None,
    ));
    for (what, extra, fault) in &cases {
        let dir = scratch("startup-node");
        let mut args = vec!["theorem1-schedule", "--stall-timeout", "300"];
        args.extend(extra.iter().map(String::as_str));
        let env: Vec<(&str, &str)> = fault
            .iter()
            .map(|f| ("SECEST_FAULT_EXIT", f.as_str()))
            .collect();
        let t = Instant::now();
        let (st, s, err) = procs::run_env(&args, &dir, what, &env);
        let took = t.elapsed();
        let p = &s["processes"];
        assert!(st.success(), "{what}: exit {st}, {}\n{err}", p["aborted"]);
        assert!(
            took < BOUND,
            "{what}: took {took:?}: someone waited for the dead node"
        );
        assert_eq!(u(&p["rounds_completed"]), 400, "{what}");
        let crashed = p["crashed"].as_array().cloned().unwrap_or_default();
        assert_eq!(crashed.len(), 1, "{what}: {crashed:?}");
        assert_eq!(u(&crashed[0]["node"]), victim, "{what}");
        assert!(u(&crashed[0]["round"]) <= 1, "{what}: {crashed:?}");
        assert_eq!(s["per_node"][victim as usize]["role"], "crashed", "{what}");
        clean(what, &s);
    }
}

/// The plant dying at any start-up phase ends the run with exit 3 and a summary that says so.
#[test]
fn the_plant_dying_during_start_up_ends_the_run_with_a_summary() {
    let _serial = procs::serial();
    for ph in PHASES {
        let what = format!("plant at {ph}");
        let dir = scratch("startup-plant");
        let fault = format!("plant:{ph}");
        let t = Instant::now();
        let (st, s, err) = procs::run_env(
            &["quickstart", "--stall-timeout", "300"],
            &dir,
            &what,
            &[("SECEST_FAULT_EXIT", fault.as_str())],
        );
        let took = t.elapsed();
        assert_eq!(st.code(), Some(3), "{what}: {err}");
        assert!(took < BOUND, "{what}: took {took:?}");
        let why = s["processes"]["aborted"].as_str().unwrap_or_default();
        assert!(why.contains("plant"), "{what}: {why}");
        // At round0 the plant has sent up to `window` rounds before dying.
        assert!(u(&s["processes"]["rounds_completed"]) <= 16, "{what}");
        clean(&what, &s);
    }
}

/// The run directory's length limit is checked before anything is created, and the message
/// gives the real limit. (An empty `SECEST_RUN_DIR` meaning the default is a unit test of
/// `secest_ipc::cleanup`: a run leaves no directory behind either way, so a process test
/// could not tell.)
#[test]
fn the_run_directory_is_checked_first() {
    let _serial = procs::serial();
    let orch = procs::orchestrator();
    let out = scratch("rundir");
    let long = format!("/tmp/{}", "d".repeat(22)); // 27 bytes: one too many
    let _ = std::fs::remove_dir_all(&long);
    let o = std::process::Command::new(&orch)
        .args(["run", "marginal-mode", "-q", "--out"])
        .arg(out.join("long"))
        .env("SECEST_RUN_DIR", &long)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("at most 26 bytes") && err.contains("it is 27"),
        "{err}"
    );
    assert!(
        !std::path::Path::new(&long).exists(),
        "a refused run directory was created"
    );
}

/// `orchestrator run` under a limit of open files: a soft limit under what a run needs is
/// raised to the hard one (the run goes through), and a hard limit under it is an error that
/// says so and how to raise it (it was iceoryx2's `UnableToCreateServiceTag` alone).
#[test]
fn a_low_limit_of_open_files_is_raised_or_named() {
    use std::os::unix::process::CommandExt;
    let _serial = procs::serial();
    let orch = procs::orchestrator();
    let run = |soft: u64, hard: u64, name: &str| {
        let dir = scratch(name);
        let mut cmd = std::process::Command::new(&orch);
        cmd.args(["run", "quickstart", "--rounds", "10", "-q", "--out"])
            .arg(dir.join("out"))
            .env("SECEST_RUN_DIR", dir.join("runs"));
        // SAFETY: only `setrlimit` between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                let lim = libc::rlimit {
                    rlim_cur: soft as libc::rlim_t,
                    rlim_max: hard as libc::rlim_t,
                };
                if libc::setrlimit(libc::RLIMIT_NOFILE, &lim) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        cmd.output().expect("running the orchestrator")
    };
    // 12 nodes take about 95-115 files a process.
    let o = run(60, 4096, "nofile-raised");
    assert!(
        o.status.success(),
        "a soft limit of 60 under a hard 4096: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = run(40, 40, "nofile-low");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("too many open files")
            && err.contains("limit is 40")
            && err.contains("ulimit -n"),
        "{err}"
    );
}
