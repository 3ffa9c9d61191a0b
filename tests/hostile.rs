//! Hostile processes against a real run: a forger that hands every receiver it can reach a
//! well-formed frame of 256 MiB over a publisher of its own (iceoryx2 lets each publisher pick
//! its maximum sample size, so no subscriber-side setting can stop it arriving).

use secest_tests::procs::{self, children_of, scratch, start_run_env, wait};
use serde_json::Value;
use std::time::{Duration, Instant};

const LEN: usize = 256 << 20;
/// Peak resident memory allowed for any receiver: a receiver that decoded the frame would
/// hold at least `LEN` (256 MiB) at once; the whole orchestrator of this run needs about
/// 30 MiB (its trace of 14000 rounds included), a node or the plant under 10 MiB.
const BOUND_KB: u64 = 64 << 10;

fn status_kb(pid: u32, field: &str) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = s.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn comm(pid: u32) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .unwrap_or_default()
        .trim()
        .to_string()
}

/// Every receiver refuses the 256 MiB frame before decoding it (its peak resident memory,
/// `VmHWM`, stays small) and counts it as `oversized`: the first out-neighbour of node 0, the
/// plant and the orchestrator.
#[test]
fn an_oversized_frame_is_refused_unread_and_counted() {
    let _serial = procs::serial();
    let dir = scratch("oversized");
    let out = dir.join("out");
    let len = LEN.to_string();
    let child = start_run_env(
        &[
            "theorem1-schedule",
            "--rounds",
            "14000",
            "--window",
            "1",
            "--quiet",
            "--forge-as",
            "0",
            "--out",
            out.to_str().unwrap(),
        ],
        &dir,
        &[("SECEST_FORGE_BYTES", len.as_str())],
    );
    let orch = child.id();
    let start = Instant::now();
    let forger = loop {
        if let Some(p) = children_of(orch)
            .into_iter()
            .find(|&p| comm(p) == "forger-done")
        {
            break p;
        }
        assert!(
            start.elapsed() < Duration::from_secs(240),
            "watchdog: the forger never finished sending"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    // Receivers wake up within 50 ms of a notification; give them ample time.
    std::thread::sleep(Duration::from_secs(2));
    let mut peaks = Vec::new();
    for p in children_of(orch).into_iter().filter(|&p| p != forger) {
        peaks.push((comm(p), status_kb(p, "VmHWM:").unwrap_or(0)));
    }
    peaks.push((
        "orchestrator".into(),
        status_kb(orch, "VmHWM:").unwrap_or(0),
    ));
    let forger_shm = status_kb(forger, "RssShmem:").unwrap_or(0);
    // SAFETY: signalling our own child.
    unsafe { libc::kill(orch as i32, libc::SIGINT) };
    let (st, _, err) = wait(child, "oversized run", Duration::from_secs(120));
    assert_eq!(
        st.code(),
        Some(130),
        "the run ended before the forger was done: {err}"
    );
    assert!(
        forger_shm >= (LEN as u64 >> 10),
        "the forger did put {LEN} bytes in shared memory ({forger_shm} kB)"
    );
    assert!(peaks.len() >= 26, "{peaks:?}");
    for (who, kb) in &peaks {
        assert!(
            *kb > 0 && *kb < BOUND_KB,
            "{who}: peak RSS {kb} kB: {peaks:?}"
        );
    }
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let p = &s["processes"];
    let sc = secest_tests::config("theorem1-schedule");
    let first = sc.graph.out_neighbours(0)[0];
    let targets = 3;
    assert_eq!(p["refused"]["oversized"].as_u64(), Some(targets), "{p}");
    let by = p["refused_by"].as_array().cloned().unwrap_or_default();
    for who in ["plant", "orchestrator", &format!("node {first}")] {
        assert!(
            by.iter()
                .any(|r| r["process"] == who && r["oversized"].as_u64() == Some(1)),
            "{who} did not count it: {by:?}"
        );
    }
    assert_eq!(p["ipc_losses"].as_u64(), Some(0));
}

const NOBODY: u32 = 65534;

/// `cmd` will run as uid and gid `NOBODY`, without supplementary groups (and so, as a
/// non-root uid, without capabilities).
fn as_nobody(cmd: &mut std::process::Command) -> &mut std::process::Command {
    use std::os::unix::process::CommandExt;
    // SAFETY: the closure runs in the forked child and only makes system calls.
    unsafe {
        cmd.pre_exec(|| {
            if libc::setgroups(0, std::ptr::null()) != 0
                || libc::setgid(NOBODY) != 0
                || libc::setuid(NOBODY) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        })
    }
}

/// Opens `/proc/PID/mem` from a helper process running as `NOBODY` (forked by `Command`,
/// before it runs `/bin/true`): `Ok` when it may, the error otherwise.
fn open_mem_as_nobody(pid: u32) -> std::io::Result<()> {
    use std::os::unix::process::CommandExt;
    let path = std::ffi::CString::new(format!("/proc/{pid}/mem")).unwrap();
    let mut cmd = std::process::Command::new("/bin/true");
    as_nobody(&mut cmd);
    // SAFETY: the closure runs in the forked child and only makes system calls on memory
    // prepared before the fork.
    unsafe {
        cmd.pre_exec(move || {
            let fd = libc::open(path.as_ptr(), libc::O_RDONLY);
            if fd < 0 {
                return Err(std::io::Error::last_os_error());
            }
            libc::close(fd);
            Ok(())
        });
    }
    let mut child = cmd.spawn()?;
    let _ = child.wait();
    Ok(())
}

/// The processes that hold keys are not dumpable, so a process of the same uid cannot open
/// their `/proc/PID/mem`. The run is started as an unprivileged uid (`nobody`), since the
/// test runs as root in CI and root with `CAP_SYS_PTRACE` may read any process, dumpable or
/// not (docs/runtime.md, threat model). The control: a plain process of that uid can be read
/// by another of the same uid.
#[test]
fn key_holders_memory_is_closed_to_same_uid_processes() {
    let _serial = procs::serial();
    // SAFETY: geteuid has no memory effects.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: switching to another uid needs root");
        return;
    }
    let mut control = std::process::Command::new("sleep");
    let mut control = as_nobody(control.arg("60"))
        .spawn()
        .expect("sleep as nobody");
    std::thread::sleep(Duration::from_millis(200));
    let ctl = open_mem_as_nobody(control.id());
    let _ = control.kill();
    let _ = control.wait();
    assert!(ctl.is_ok(), "the control: {ctl:?}");

    let dir = scratch("dumpable");
    // SAFETY: chmod on a path we made.
    let cdir = std::ffi::CString::new(dir.to_str().unwrap()).unwrap();
    assert_eq!(unsafe { libc::chmod(cdir.as_ptr(), 0o777) }, 0);
    let out = dir.join("out");
    let mut cmd = std::process::Command::new(procs::orchestrator());
    cmd.args([
        "run",
        "theorem1-schedule",
        "--rounds",
        "14000",
        "--quiet",
        "--out",
    ])
    .arg(&out)
    .env("SECEST_RUN_DIR", dir.join("runs"))
    .stdout(std::process::Stdio::null())
    .stderr(std::process::Stdio::piped());
    let child = as_nobody(&mut cmd).spawn().expect("orchestrator as nobody");
    let orch = child.id();
    let start = Instant::now();
    let mut kids = Vec::new();
    while kids.len() < 25 && start.elapsed() < Duration::from_secs(60) {
        kids = children_of(orch);
        std::thread::sleep(Duration::from_millis(20));
    }
    // Let every child get past its first lines (where it makes itself non-dumpable).
    std::thread::sleep(Duration::from_millis(500));
    let mut results = Vec::new();
    for &p in kids.iter().chain([&orch]) {
        results.push((p, comm(p), open_mem_as_nobody(p)));
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(orch as i32, libc::SIGINT) };
    let (_, _, err) = wait(child, "dumpable run", Duration::from_secs(120));
    assert_eq!(results.len(), 26, "plant + 24 nodes + orchestrator: {err}");
    for (p, name, r) in &results {
        let e = r.as_ref().err();
        assert!(
            e.is_some_and(|e| matches!(e.raw_os_error(), Some(libc::EACCES | libc::EPERM))),
            "{name} ({p}): /proc/{p}/mem opened by a same-uid process: {r:?}"
        );
    }
}

/// Where a uid's runs go by default (`ipc::cleanup`): under `/dev/shm` where there is one.
fn default_base(uid: u32) -> std::path::PathBuf {
    if std::path::Path::new("/dev/shm").is_dir() {
        format!("/dev/shm/secest-{uid}").into()
    } else {
        format!("/tmp/secest-{uid}").into()
    }
}

/// The default run directory is one per user, private (0700): a first user's runs do not
/// lock another user out of the default (before: one `/tmp/secest-runs`, made 0755 by
/// whoever ran first, and "Permission denied" for everyone else).
#[test]
fn the_default_run_directory_is_per_user_and_private() {
    use std::os::unix::fs::MetadataExt;
    let _serial = procs::serial();
    // SAFETY: geteuid has no memory effects.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: switching to another uid needs root");
        return;
    }
    let dir = scratch("peruser");
    let cdir = std::ffi::CString::new(dir.to_str().unwrap()).unwrap();
    // SAFETY: chmod on a path we made.
    assert_eq!(unsafe { libc::chmod(cdir.as_ptr(), 0o777) }, 0);
    for (who, uid) in [("root", 0u32), ("nobody", NOBODY)] {
        // A default left by an earlier run would pass unmade: remove it when it is empty
        // (a non-empty one may hold a run going on now).
        let _ = std::fs::remove_dir(default_base(uid));
        let mut cmd = std::process::Command::new(procs::orchestrator());
        cmd.args(["run", "marginal-mode", "--rounds", "30", "-q", "--out"])
            .arg(dir.join(who))
            .env_remove("SECEST_RUN_DIR");
        if uid == NOBODY {
            as_nobody(&mut cmd);
        }
        let o = cmd.output().expect("orchestrator");
        assert!(
            o.status.success(),
            "{who}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let base = std::fs::symlink_metadata(default_base(uid)).expect("the default");
        assert!(base.is_dir());
        assert_eq!(base.uid(), uid, "{who}'s run directory's owner");
        assert_eq!(base.mode() & 0o777, 0o700, "{who}'s run directory's mode");
    }
}
