//! Helpers for the scenario-level tests: load an embedded config, run it in-process, and
//! read the outcome.

use secest::sim::{simulate, Design, Outcome, Scenario};
use secest::trace::ErrorTrace;

/// An embedded scenario from `configs/`.
pub fn config(name: &str) -> Scenario {
    let text = scenario::embedded(name).unwrap_or_else(|| panic!("no embedded config {name}"));
    scenario::parse(text, name)
        .unwrap_or_else(|e| panic!("{e}"))
        .scenario
}

/// A finished in-process run.
pub struct Run {
    pub scenario: Scenario,
    pub design: Design,
    pub trace: ErrorTrace,
    pub outcome: Outcome,
}

impl Run {
    /// Final errors of the regular nodes, as `(node, error)`: each node's largest relative
    /// modal error (the measure of `secest::trace`, the one `converged` is judged on).
    pub fn final_regular_errors(&self) -> Vec<(usize, f64)> {
        let k = self.trace.rounds - 1;
        (0..self.trace.nodes)
            .filter(|&i| self.design.regular[i])
            .map(|i| (i, self.trace.worst_mode(k, i, self.scenario.tolerance).1))
            .collect()
    }

    /// The library's verdict on the last round.
    pub fn verdict(&self) -> secest::trace::Verdict {
        self.trace
            .verdict(&self.design.regular, self.scenario.tolerance)
    }

    /// Every regular node within tolerance on every mode.
    pub fn converged(&self) -> bool {
        self.verdict().converged
    }

    /// The regular node with the largest relative modal error, and that error.
    pub fn worst(&self) -> (usize, f64) {
        let v = self.verdict();
        (v.worst.map_or(usize::MAX, |w| w.0), v.max_mode_error)
    }

    pub fn digest(&self) -> String {
        self.trace.digest.hex()
    }
}

/// Every compromised node is in some regular node's MEDAG neighbour set: otherwise an
/// attack could not reach anyone and a "converges despite" test would prove nothing.
pub fn assert_adversaries_reach_someone(run: &Run) {
    for (a, strategy) in &run.scenario.adversaries {
        let heard = run.design.plans.iter().enumerate().any(|(i, p)| {
            run.design.regular[i] && p.consensus.iter().any(|c| c.neighbours.contains(a))
        });
        assert!(
            heard,
            "{}: adversary {a} ({strategy}) is no regular node's MEDAG neighbour",
            run.scenario.name
        );
    }
}

/// A process run's `summary.json` against the in-process run of the same scenario: the
/// channel counts (sent, delivered, delayed, dropped) and the verdict.
pub fn assert_counts_and_verdict(what: &str, summary: &serde_json::Value, sim: &Run) {
    let u = |v: &serde_json::Value| v.as_u64().unwrap_or(u64::MAX);
    let c = sim.outcome.channel_totals();
    let ch = &summary["channel"];
    assert_eq!(
        (
            u(&ch["sent"]),
            u(&ch["delivered"]),
            u(&ch["delayed"]),
            u(&ch["dropped"])
        ),
        (c.sent, c.delivered(), c.delayed, c.dropped),
        "{what}: channel counts differ"
    );
    assert_eq!(
        summary["converged"],
        serde_json::Value::Bool(sim.converged()),
        "{what}"
    );
    // Theorem 1's check, where the tool reports it, is the library's over the same rounds
    // (every round of these runs is kept) and nodes (none lost).
    let t = &summary["theorem1"];
    let lost = summary["processes"]["crashed"]
        .as_array()
        .is_some_and(|c| !c.is_empty());
    // Where it applies and nothing was lost, it is there.
    let applies = summary["guarantee_holds"] == true
        && matches!(
            sim.scenario.rule,
            secest::rules::Rule::SwLfse | secest::rules::Rule::Median
        )
        && sim.scenario.channel.window_guarantee().is_some()
        && sim.scenario.system.noise().is_none()
        && summary["processes"]["deadline"].is_null();
    if applies && !lost {
        assert!(t.is_object(), "{what}: no theorem1 in {summary}");
    }
    if t.is_object() && !lost {
        let constants = sim
            .trace
            .theorem1(&sim.design, sim.scenario.f as u64, u(&t["window"]));
        let checks = sim
            .trace
            .theorem1_check(&sim.design, &constants, &sim.design.regular);
        let sum = |f: fn(&secest::trace::RateCheck) -> u64| checks.iter().map(f).sum::<u64>();
        assert_eq!(
            (u(&t["checked"]), u(&t["violations"]), u(&t["at_floor"])),
            (
                sum(|c| c.checked),
                sum(|c| c.violations),
                sum(|c| c.at_floor)
            ),
            "{what}: Theorem 1's check differs"
        );
    }
}

/// A deadline run's Theorem 1: checked with the window the receivers measured (the largest
/// `age_bound` of a MEDAG link between regular nodes), and never above its bound; or not checked
/// because a regular node sent no network counts, which the console (`stdout`, where given)
/// says too.
pub fn assert_measured_theorem1(s: &serde_json::Value, stdout: Option<&str>) {
    let regular = |i: u64| s["per_node"][i as usize]["role"] == "regular";
    let links = s["processes"]["deadline"]["per_link"]
        .as_array()
        .expect("per_link");
    let between_regular = |l: &&serde_json::Value| {
        regular(l["from"].as_u64().expect("from")) && regular(l["to"].as_u64().expect("to"))
    };
    let bound = links
        .iter()
        .filter(between_regular)
        .filter(|l| l["in_medag"] == true)
        .map(|l| l["age_bound"].as_u64().expect("age_bound"))
        .max()
        .expect("MEDAG links between regular nodes");
    // A link between regular nodes with nothing late and nothing lost has at most the
    // scenario's own window (quickstart's random schedule: T = 3; an adversary sender's
    // stamps are its own).
    for l in links.iter().filter(between_regular) {
        let clean = l["lost"] == 0 && l["late"].as_array().expect("late").iter().all(|c| c == 0);
        if clean {
            assert!(l["age_bound"].as_u64().expect("age_bound") <= 3, "{l}");
        }
    }
    match s["theorem1_not_checked"].as_str() {
        Some(why) => {
            assert!(s["theorem1"].is_null(), "{}", s["theorem1"]);
            assert!(why.contains("sent no network counts"), "{why}");
            if let Some(out) = stdout {
                assert!(
                    out.contains(&format!("Theorem 1 not checked: {why}")),
                    "{out}"
                );
            }
        }
        None => {
            let t = &s["theorem1"];
            assert_eq!(t["window_from"], "measured", "{t}");
            // The rounds of reports that missed their deadline are left out, node by node.
            let missed: u64 = s["processes"]["deadline"]["per_node"]
                .as_array()
                .expect("per_node")
                .iter()
                .filter(|n| regular(n["node"].as_u64().expect("node")))
                .map(|n| n["missing_reports"].as_u64().expect("missing_reports"))
                .sum();
            if missed == 0 {
                assert_eq!(t["unobserved"], 0, "{t}");
            }
            assert_eq!(t["window"], bound, "{t}");
            assert_ne!(t["holds"], false, "{t}");
            if let Some(out) = stdout {
                assert!(
                    out.contains(&format!(
                        "Theorem 1 (T = {bound}, the delay bound measured on the run's links; the scenario's channel alone: 3)"
                    )),
                    "{out}"
                );
            }
        }
    }
}

pub fn run(scenario: Scenario) -> Run {
    let design = Design::new(&scenario).unwrap_or_else(|e| panic!("{}: {e}", scenario.name));
    let mut trace = ErrorTrace::new(&scenario, &design);
    let outcome = simulate(&scenario, &design, &mut trace)
        .unwrap_or_else(|e| panic!("{}: {e}", scenario.name));
    Run {
        scenario,
        design,
        trace,
        outcome,
    }
}

/// Driving the real binaries (`orchestrator run` and its processes).
pub mod procs {
    use std::path::{Path, PathBuf};
    use std::process::{Child, Command, ExitStatus, Stdio};
    use std::sync::Once;
    use std::time::{Duration, Instant};

    /// One process test at a time: each starts dozens of processes on a 2-core machine.
    pub fn serial() -> std::sync::MutexGuard<'static, ()> {
        static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
        LOCK.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The directory of the binaries of this build profile (`target/<profile>`).
    pub fn bin_dir() -> PathBuf {
        let exe = std::env::current_exe().expect("test executable path");
        // target/<profile>/deps/<test> -> target/<profile>
        exe.parent()
            .and_then(Path::parent)
            .expect("target dir")
            .to_path_buf()
    }

    /// The orchestrator binary, building the workspace's binaries once per test process.
    pub fn orchestrator() -> PathBuf {
        static BUILD: Once = Once::new();
        let dir = bin_dir();
        let needed = ["orchestrator", "secest-node", "secest-plant"];
        // Always (a no-op when they are fresh): `cargo test` does not rebuild another
        // package's binaries, and a stale `secest-node` would run against newer tests.
        BUILD.call_once(|| {
            let release = dir.file_name().is_some_and(|n| n == "release");
            let mut cmd = Command::new(env!("CARGO"));
            cmd.args(["build", "--bins", "--workspace", "--quiet"]);
            if release {
                cmd.arg("--release");
            }
            let st = cmd.status().expect("running cargo build");
            assert!(st.success(), "building the binaries failed");
        });
        for b in needed {
            assert!(dir.join(b).exists(), "{} is missing", dir.join(b).display());
        }
        dir.join("orchestrator")
    }

    /// A fresh directory for one test's outputs and runs. Short on purpose: iceoryx2 puts
    /// Unix sockets under the run directory, and their paths are limited to 108 bytes.
    pub fn scratch(_what: &str) -> PathBuf {
        static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        static SWEEP: Once = Once::new();
        // Scratch directories of earlier test processes that are gone.
        SWEEP.call_once(|| {
            for e in std::fs::read_dir("/tmp").into_iter().flatten().flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                let Some(pid) = name
                    .strip_prefix("sit")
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
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let d = PathBuf::from(format!("/tmp/sit{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("scratch dir");
        d
    }

    /// `orchestrator run ...` with its own run directory, started.
    pub fn start_run(args: &[&str], scratch: &Path) -> Child {
        start_run_env(args, scratch, &[])
    }

    /// [`start_run`] with extra environment variables (inherited by every child).
    pub fn start_run_env(args: &[&str], scratch: &Path, env: &[(&str, &str)]) -> Child {
        Command::new(orchestrator())
            .arg("run")
            .args(args)
            .envs(env.iter().copied())
            .env("SECEST_RUN_DIR", scratch.join("runs"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("starting the orchestrator")
    }

    /// Waits for a child with a watchdog: a hang fails the test with `what` in the message.
    pub fn wait(mut child: Child, what: &str, limit: Duration) -> (ExitStatus, String, String) {
        let start = Instant::now();
        loop {
            if let Some(_st) = child.try_wait().expect("waiting for the orchestrator") {
                let out = child.wait_with_output().expect("collecting output");
                return (
                    out.status,
                    String::from_utf8_lossy(&out.stdout).into_owned(),
                    String::from_utf8_lossy(&out.stderr).into_owned(),
                );
            }
            if start.elapsed() > limit {
                let _ = child.kill();
                let out = child.wait_with_output().ok();
                let err = out
                    .map(|o| String::from_utf8_lossy(&o.stderr).into_owned())
                    .unwrap_or_default();
                panic!(
                    "watchdog: `{what}` did not finish within {} s; stderr:\n{err}",
                    limit.as_secs()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Runs to the end and returns the parsed summary.json.
    pub fn run(
        args: &[&str],
        scratch: &Path,
        what: &str,
    ) -> (ExitStatus, serde_json::Value, String) {
        run_env(args, scratch, what, &[])
    }

    /// [`run`] with extra environment variables.
    pub fn run_env(
        args: &[&str],
        scratch: &Path,
        what: &str,
        env: &[(&str, &str)],
    ) -> (ExitStatus, serde_json::Value, String) {
        let out = scratch.join("out");
        let mut all: Vec<&str> = args.to_vec();
        let out_s = out.to_string_lossy().into_owned();
        all.extend(["--out", &out_s, "--quiet"]);
        let child = start_run_env(&all, scratch, env);
        let (st, _, err) = wait(child, what, Duration::from_secs(300));
        let text = std::fs::read_to_string(out.join("summary.json"))
            .unwrap_or_else(|e| panic!("{what}: no summary.json ({e}); exit {st}; stderr:\n{err}"));
        let v = serde_json::from_str(&text).expect("summary.json parses");
        (st, v, err)
    }

    /// `(round, node) -> (abs, rel)` from a trajectory.csv.
    pub fn trajectory(path: &Path) -> Vec<(u64, usize, f64, f64)> {
        let text = std::fs::read_to_string(path).expect("trajectory.csv");
        text.lines()
            .skip(1)
            .map(|l| {
                let c: Vec<&str> = l.split(',').collect();
                (
                    c[0].parse().expect("round"),
                    c[1].parse().expect("node"),
                    c[3].parse().expect("abs"),
                    c[4].parse().expect("rel"),
                )
            })
            .collect()
    }

    /// The pids of a process's children (from /proc).
    pub fn children_of(pid: u32) -> Vec<u32> {
        let mut out = Vec::new();
        if let Ok(dir) = std::fs::read_dir("/proc") {
            for e in dir.flatten() {
                let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
                    continue;
                };
                if let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) {
                    // pid (comm) state ppid ...
                    if let Some(rest) = stat.rsplit(')').next() {
                        let f: Vec<&str> = rest.split_whitespace().collect();
                        if f.get(1).and_then(|s| s.parse::<u32>().ok()) == Some(pid) {
                            out.push(p);
                        }
                    }
                }
            }
        }
        out
    }

    /// Whether a pid is gone or a zombie (dead, waiting to be reaped).
    pub fn is_dead(pid: u32) -> bool {
        match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
            Err(_) => true,
            Ok(stat) => {
                stat.rsplit(')')
                    .next()
                    .and_then(|r| r.split_whitespace().next())
                    == Some("Z")
            }
        }
    }
}

/// Simulated hosts for the several-hosts tests: network namespaces joined by veth pairs on
/// a bridge (in a namespace of its own), made with `ip` from iproute2 and removed when the
/// value is dropped (also when a test panics). Names carry the test process's pid, so a
/// later test process removes what a killed one left. Addresses are `10.213.0.(i + 1)/24`,
/// only ever inside these namespaces. Namespaces do not separate `/dev/shm` or Unix socket
/// paths: give every simulated host its own iceoryx2 prefix and root.
pub mod netns {
    use std::os::unix::process::CommandExt;
    use std::path::PathBuf;
    use std::process::Command;

    /// Why the namespace tests cannot run here, if they cannot (not root, no `ip`).
    ///
    /// With `SECEST_REQUIRE_NETNS` set (`.ci/run` sets it, CI has what these tests need), a
    /// reason is a failure, not a skip: CI cannot pass without running them.
    pub fn unavailable() -> Option<String> {
        required(unavailable_here())
    }

    fn unavailable_here() -> Option<String> {
        // SAFETY: geteuid has no memory effects.
        if unsafe { libc::geteuid() } != 0 {
            return Some("network namespaces need root".into());
        }
        match Command::new("ip").arg("-V").output() {
            Ok(o) if o.status.success() => None,
            _ => Some("no `ip` command (Debian's iproute2)".into()),
        }
    }

    /// `why`, unless `SECEST_REQUIRE_NETNS` is set: then a panic that says what is missing.
    fn required(why: Option<String>) -> Option<String> {
        if let (Some(why), Some(_)) = (&why, std::env::var_os("SECEST_REQUIRE_NETNS")) {
            panic!("SECEST_REQUIRE_NETNS is set but these tests cannot run here: {why}");
        }
        why
    }

    /// Why nftables rules cannot be set here, if they cannot (what [`unavailable`] says, or
    /// no `nft`: Debian's nftables).
    pub fn nft_unavailable() -> Option<String> {
        if let Some(why) = unavailable() {
            return Some(why);
        }
        required(match Command::new("nft").arg("--version").output() {
            Ok(o) if o.status.success() => None,
            _ => Some("no `nft` command (Debian's nftables)".into()),
        })
    }

    fn ip(args: &[&str]) -> Result<(), String> {
        let o = Command::new("ip")
            .args(args)
            .output()
            .map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
        if o.status.success() {
            Ok(())
        } else {
            Err(format!(
                "ip {}: {}",
                args.join(" "),
                String::from_utf8_lossy(&o.stderr).trim()
            ))
        }
    }

    fn prefix(pid: u32) -> String {
        format!("sn{pid}-")
    }

    /// Removes the namespaces of test processes that are gone.
    fn sweep_stale() {
        for e in std::fs::read_dir("/run/netns")
            .into_iter()
            .flatten()
            .flatten()
        {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some(pid) = name
                .strip_prefix("sn")
                .and_then(|r| r.split('-').next())
                .and_then(|p| p.parse::<i32>().ok())
            else {
                continue;
            };
            // SAFETY: kill with signal 0 only checks whether the process exists.
            if unsafe { libc::kill(pid, 0) } != 0 {
                let _ = ip(&["netns", "del", &name]);
            }
        }
    }

    /// `hosts` namespaces on one bridge.
    pub struct Hosts {
        pub names: Vec<String>,
        bridge: String,
    }

    impl Hosts {
        pub fn new(hosts: usize) -> Result<Self, String> {
            static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
            sweep_stale();
            let pid = std::process::id();
            let set = NEXT.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            let base = format!("{}{set}", prefix(pid));
            let mut me = Self {
                names: Vec::new(),
                bridge: format!("{base}-br"),
            };
            ip(&["netns", "add", &me.bridge])?;
            ip(&["-n", &me.bridge, "link", "set", "lo", "up"])?;
            ip(&["-n", &me.bridge, "link", "add", "br0", "type", "bridge"])?;
            ip(&["-n", &me.bridge, "link", "set", "br0", "up"])?;
            for i in 0..hosts {
                let name = format!("{base}-h{i}");
                ip(&["netns", "add", &name])?;
                me.names.push(name.clone());
                // veth names live in the root namespace until moved: unique per process,
                // set and host, and within the 15 bytes Linux allows.
                let (a, b) = (format!("v{pid:x}{set}{i}a"), format!("v{pid:x}{set}{i}b"));
                ip(&["link", "add", &a, "type", "veth", "peer", "name", &b])?;
                ip(&["link", "set", &a, "netns", &name])?;
                ip(&["link", "set", &b, "netns", &me.bridge])?;
                ip(&["-n", &name, "link", "set", &a, "name", "eth0"])?;
                let addr = format!("{}/24", Self::addr_of(i));
                ip(&["-n", &name, "addr", "add", &addr, "dev", "eth0"])?;
                ip(&["-n", &name, "link", "set", "eth0", "up"])?;
                ip(&["-n", &name, "link", "set", "lo", "up"])?;
                ip(&["-n", &me.bridge, "link", "set", &b, "master", "br0"])?;
                ip(&["-n", &me.bridge, "link", "set", &b, "up"])?;
            }
            Ok(me)
        }

        /// Host `i`'s address.
        pub fn addr_of(i: usize) -> String {
            format!("10.213.0.{}", i + 1)
        }

        /// The launcher prefix that starts a command in host `i` (a hosts file's `exec`).
        pub fn exec(&self, i: usize) -> Vec<String> {
            ["ip", "netns", "exec", &self.names[i]]
                .map(String::from)
                .to_vec()
        }

        fn path(&self, i: usize) -> PathBuf {
            PathBuf::from("/run/netns").join(&self.names[i])
        }

        /// `cmd`, to be run in host `i`'s network namespace.
        pub fn command<'a>(&self, i: usize, cmd: &'a mut Command) -> &'a mut Command {
            let path = std::ffi::CString::new(self.path(i).to_string_lossy().into_owned())
                .expect("a namespace path");
            // SAFETY: the closure runs in the forked child and only makes system calls on
            // memory prepared before the fork.
            unsafe {
                cmd.pre_exec(move || {
                    let fd = libc::open(path.as_ptr(), libc::O_RDONLY | libc::O_CLOEXEC);
                    if fd < 0 || libc::setns(fd, libc::CLONE_NEWNET) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    libc::close(fd);
                    Ok(())
                })
            }
        }

        /// Runs `f` on a thread of its own in host `i`'s network namespace.
        pub fn run_in<T: Send + 'static>(
            &self,
            i: usize,
            f: impl FnOnce() -> T + Send + 'static,
        ) -> std::thread::JoinHandle<Result<T, String>> {
            let path = self.path(i);
            std::thread::spawn(move || {
                let file = std::fs::File::open(&path).map_err(|e| format!("{path:?}: {e}"))?;
                // SAFETY: setns on a valid descriptor changes only this thread's namespace.
                let r = unsafe {
                    libc::setns(std::os::fd::AsRawFd::as_raw_fd(&file), libc::CLONE_NEWNET)
                };
                if r != 0 {
                    return Err(format!("setns: {}", std::io::Error::last_os_error()));
                }
                Ok(f())
            })
        }
    }

    impl Hosts {
        /// Loads an nftables ruleset (`nft -f -`) in host `i`'s namespace; it goes with the
        /// namespace.
        pub fn nft(&self, i: usize, ruleset: &str) -> Result<(), String> {
            use std::io::Write;
            let mut child = Command::new("ip")
                .args(["netns", "exec", &self.names[i], "nft", "-f", "-"])
                .stdin(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .map_err(|e| format!("nft in {}: {e}", self.names[i]))?;
            child
                .stdin
                .take()
                .ok_or("nft: no stdin")?
                .write_all(ruleset.as_bytes())
                .map_err(|e| format!("nft in {}: {e}", self.names[i]))?;
            let o = child
                .wait_with_output()
                .map_err(|e| format!("nft in {}: {e}", self.names[i]))?;
            if o.status.success() {
                Ok(())
            } else {
                Err(format!(
                    "nft -f in {}: {}\n{ruleset}",
                    self.names[i],
                    String::from_utf8_lossy(&o.stderr).trim()
                ))
            }
        }

        /// The packets counted by the rule with `comment "NAME"` of every `counter` rule in
        /// host `i`'s ruleset, by name.
        pub fn nft_counters(
            &self,
            i: usize,
        ) -> Result<std::collections::BTreeMap<String, u64>, String> {
            let o = Command::new("ip")
                .args(["netns", "exec", &self.names[i], "nft", "list", "ruleset"])
                .output()
                .map_err(|e| format!("nft list in {}: {e}", self.names[i]))?;
            let text = String::from_utf8_lossy(&o.stdout);
            let mut out = std::collections::BTreeMap::new();
            for line in text.lines() {
                let packets = line
                    .split_once("counter packets ")
                    .and_then(|(_, r)| r.split_whitespace().next())
                    .and_then(|n| n.parse::<u64>().ok());
                let name = line
                    .split_once("comment \"")
                    .and_then(|(_, r)| r.split('"').next());
                if let (Some(p), Some(n)) = (packets, name) {
                    out.insert(n.to_string(), p);
                }
            }
            Ok(out)
        }
    }

    impl Drop for Hosts {
        fn drop(&mut self) {
            for n in self.names.iter().chain([&self.bridge]) {
                let _ = ip(&["netns", "del", n]);
            }
        }
    }
}
