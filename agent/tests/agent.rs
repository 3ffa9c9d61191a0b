//! The agent and its client across network namespaces (root and `ip` needed; skipped with
//! a message elsewhere): an agent in one simulated host, a client in another, over the
//! namespaces' own addresses (never from the root namespace, where a sandbox proxy may
//! accept any connection). Every wait is bounded and generous; nothing asserts a speed.

use secest_agent::agent::TEST_HOOKS_VAR;
use secest_agent::proto::FAKE_VERSION_VAR;
use secest_agent::{AgentError, Client, Event, Program, Secret};
use secest_tests::netns::{unavailable, Hosts};
use std::io::{BufRead, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const PORT: u16 = 7450;
/// Generous bounds: the machine is shared and small.
const BOUND: Duration = Duration::from_secs(60);

fn skip() -> bool {
    if let Some(why) = unavailable() {
        eprintln!("skipped: {why}");
        return true;
    }
    false
}

/// A test's directory (its secrets, its agent's log and run directory), removed when dropped.
struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn scratch() -> Scratch {
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    static SWEEP: std::sync::Once = std::sync::Once::new();
    // What earlier test processes that are gone left (a failed test may leave its directory).
    SWEEP.call_once(|| {
        for e in std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
        {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some(pid) = name
                .strip_prefix("sat")
                .and_then(|r| r.split('-').next())
                .and_then(|p| p.parse::<i32>().ok())
            else {
                continue;
            };
            // SAFETY: kill with signal 0 only checks whether the process exists.
            if unsafe { libc::kill(pid, 0) } != 0 {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    });
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    // Short: the agent's runs live under it, and iceoryx2's socket paths are limited.
    let d = PathBuf::from(format!("/dev/shm/sat{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

fn secret_in(dir: &Path, name: &str) -> PathBuf {
    let p = dir.join(name);
    Secret::generate(&p).unwrap();
    p
}

/// An agent process in a simulated host; killed when dropped.
struct Agent {
    child: Child,
    addr: String,
    log: PathBuf,
}

impl Agent {
    fn start(hosts: &Hosts, host: usize, dir: &Path, secret: &Path, env: &[(&str, &str)]) -> Self {
        let log = dir.join(format!("agent{host}.log"));
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_secest-agent"));
        let addr = format!("tcp/{}:{PORT}", Hosts::addr_of(host));
        cmd.args(["--listen", &addr, "--secret"])
            .arg(secret)
            .env(TEST_HOOKS_VAR, "1")
            .env("SECEST_RUN_DIR", dir.join("runs"))
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).unwrap());
        let mut child = hosts
            .command(host, &mut cmd)
            .spawn()
            .expect("starting the agent");
        let out = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = std::io::BufReader::new(out).read_line(&mut line);
            let _ = tx.send(line);
        });
        let line = rx.recv_timeout(BOUND).expect("the agent says it listens");
        assert_eq!(line.trim(), format!("listening on {addr}"));
        Self { child, addr, log }
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Agent {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Whether a process is gone (or a zombie: it holds nothing any more).
fn gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(s) => s
            .rfind(')')
            .and_then(|i| s.get(i + 2..i + 3))
            .is_some_and(|st| st == "Z" || st == "X"),
    }
}

fn shm_entries(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect()
}

fn until(what: &str, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + BOUND;
    while !f() {
        assert!(Instant::now() < deadline, "not within {BOUND:?}: {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Nothing of the run is left: the process, `/dev/shm` entries of its prefix, its root.
fn assert_cleaned(pid: u32, prefix: &str, root: &str) {
    until(&format!("child {pid} gone"), || gone(pid));
    until(&format!("/dev/shm/{prefix}* removed"), || {
        shm_entries(prefix).is_empty()
    });
    until(&format!("{root} removed"), || !Path::new(root).exists());
}

/// Waits for an event that `want` accepts, skipping others.
fn event(c: &mut Client, mut want: impl FnMut(&Event) -> bool) -> Event {
    let deadline = Instant::now() + BOUND;
    loop {
        assert!(Instant::now() < deadline, "no such event within {BOUND:?}");
        match c.poll_event(Duration::from_millis(200)) {
            Ok(Some(e)) if want(&e) => return e,
            Ok(_) => {}
            Err(e) => panic!("{e}"),
        }
    }
}

fn stderr_has(e: &Event, id: secest_agent::ChildId, text: &str) -> bool {
    matches!(e, Event::Stderr { id: i, line } if *i == id && line.contains(text))
}

/// A sleeping test child in a fresh run; returns (prefix, root, pid).
fn sleeper(c: &mut Client) -> (String, String, u32) {
    let run = c.prepare(42, 2).expect("prepare");
    let id = c
        .spawn(Program::TestChild, &["sleep", &run.prefix], &[], b"spec")
        .expect("spawn");
    event(c, |e| stderr_has(e, id, "sleeping"));
    let pid = c.pid(id).unwrap();
    assert!(
        !shm_entries(&run.prefix).is_empty(),
        "the test child made its /dev/shm entry"
    );
    (run.prefix, run.root, pid)
}

#[test]
fn a_session_runs_children_reports_their_exits_and_cleans_up() {
    if skip() {
        return;
    }
    // secest-node must be next to the agent: build the workspace's binaries.
    let _ = secest_tests::procs::orchestrator();
    let dir = scratch();
    let secret = secret_in(&dir, "secret");
    let hosts = Hosts::new(2).expect("namespaces");
    let agent = Agent::start(&hosts, 0, &dir, &secret, &[]);
    let agent_pid = agent.pid();
    let addr = agent.addr.clone();
    let secret2 = secret.clone();
    let client = hosts.run_in(1, move || {
        let mut c = Client::connect(&addr, &Secret::load(&secret2).unwrap(), BOUND).unwrap();
        let run = c.prepare(0xabc, 3).expect("prepare");
        // The run's directory: private, owned by the agent, with the doorbells.
        let root = Path::new(&run.root);
        assert!(run.prefix.starts_with("sse") && run.root.ends_with('/'));
        assert!(root.join("doorbells").is_file(), "{}", run.root);
        assert_eq!(
            std::fs::read_to_string(root.join("owner.pid")).unwrap(),
            agent_pid.to_string()
        );
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(root).unwrap().permissions().mode();
            assert_eq!(mode & 0o077, 0, "the run directory is private");
        }
        // A child that reads its stdin and exits 7.
        let a = c
            .spawn(Program::TestChild, &["exit", "7"], &[], b"hello")
            .unwrap();
        event(&mut c, |e| stderr_has(e, a, "read 5 bytes of stdin"));
        let ended = event(&mut c, |e| matches!(e, Event::Exited { id, .. } if *id == a));
        let Event::Exited { status, .. } = ended else {
            unreachable!()
        };
        assert_eq!((status.code, status.signal), (Some(7), None));
        // A real secest-node with a launch spec that does not decode: it says so and fails.
        let n = c.spawn(Program::Node, &[], &[], b"not a launch spec").unwrap();
        let said = event(&mut c, |e| matches!(e, Event::Stderr { id, .. } if *id == n));
        eprintln!("secest-node said: {said:?}");
        let ended = event(&mut c, |e| matches!(e, Event::Exited { id, .. } if *id == n));
        let Event::Exited { status, .. } = ended else {
            unreachable!()
        };
        assert!(status.code.is_some_and(|c| c != 0), "{status}");
        // What the agent refuses: an environment variable outside the list.
        let e = c
            .spawn(Program::Node, &[], &[("LD_PRELOAD", "/x.so")], b"")
            .unwrap_err()
            .to_string();
        assert!(e.contains("LD_PRELOAD") && e.contains("not allowed"), "{e}");
        // A child that sleeps: killed by stop, and the run removed.
        let s = c
            .spawn(Program::TestChild, &["sleep", &run.prefix], &[], b"")
            .unwrap();
        event(&mut c, |e| stderr_has(e, s, "sleeping"));
        let pid = c.pid(s).unwrap();
        assert!(!shm_entries(&run.prefix).is_empty());
        let events = c.stop(BOUND).expect("stop");
        assert!(
            events.iter().any(|e| matches!(e, Event::Exited { id, status } if *id == s && status.signal == Some(9))),
            "{events:?}"
        );
        // Done by the time stop returns.
        assert!(gone(pid), "the sleeper is gone");
        assert!(shm_entries(&run.prefix).is_empty(), "/dev/shm is clean");
        assert!(!root.exists(), "the run's root is removed");
    });
    client.join().unwrap().unwrap();
    assert!(agent.log().contains("run stopped"), "{}", agent.log());
}

#[test]
fn a_peer_without_the_secret_or_sending_garbage_gets_nothing_and_the_agent_keeps_serving() {
    if skip() {
        return;
    }
    let dir = scratch();
    let secret = secret_in(&dir, "secret");
    let other = secret_in(&dir, "other");
    let hosts = Hosts::new(2).expect("namespaces");
    let agent = Agent::start(&hosts, 0, &dir, &secret, &[]);
    let (addr, ip) = (agent.addr.clone(), format!("{}:{PORT}", Hosts::addr_of(0)));
    let client = hosts.run_in(1, move || {
        // The wrong secret: refused, clearly.
        let e = Client::connect(&addr, &Secret::load(&other).unwrap(), BOUND)
            .err()
            .expect("a wrong secret is refused");
        assert!(matches!(e, AgentError::Authentication { .. }), "{e}");
        let shown = e.to_string();
        assert!(shown.contains(&addr) && shown.contains("secret"), "{shown}");
        // Garbage: a claimed length beyond the handshake's, then junk; and a flood.
        let nothing = |bytes: &[u8]| {
            let mut s = TcpStream::connect(&ip).unwrap();
            s.set_read_timeout(Some(BOUND)).unwrap();
            let _ = s.write_all(bytes);
            let mut got = Vec::new();
            let _ = s.read_to_end(&mut got);
            assert!(got.is_empty(), "a garbage peer got {} bytes", got.len());
        };
        nothing(&[0xff, 0xff, 1, 2, 3]);
        nothing(
            &[0x00, 0x30]
                .iter()
                .copied()
                .chain([7u8; 48])
                .collect::<Vec<_>>(),
        );
        nothing(&vec![0x5a; 1 << 20]);
        // A peer that claims a message and stalls does not hold up anyone else.
        let mut stalled = TcpStream::connect(&ip).unwrap();
        stalled.write_all(&[0x00, 0x30, 1]).unwrap();
        let mut c = Client::connect(&addr, &Secret::load(&secret).unwrap(), BOUND)
            .expect("the agent still serves");
        let run = c.prepare(1, 1).expect("prepare");
        c.stop(BOUND).expect("stop");
        assert!(!Path::new(&run.root).exists());
        // The stalled peer is dropped after the handshake timeout.
        stalled.set_read_timeout(Some(BOUND)).unwrap();
        let mut got = Vec::new();
        let _ = stalled.read_to_end(&mut got);
        assert!(got.is_empty());
    });
    client.join().unwrap().unwrap();
    let log = agent.log();
    assert!(log.contains("handshake failed"), "{log}");
}

#[test]
fn a_version_mismatch_is_refused_naming_both_versions_on_both_sides() {
    if skip() {
        return;
    }
    let dir = scratch();
    let secret = secret_in(&dir, "secret");
    let hosts = Hosts::new(2).expect("namespaces");
    let agent = Agent::start(&hosts, 0, &dir, &secret, &[(FAKE_VERSION_VAR, "9.9.9")]);
    let addr = agent.addr.clone();
    let e = hosts
        .run_in(1, move || {
            Client::connect(&addr, &Secret::load(&secret).unwrap(), BOUND)
                .err()
                .expect("refused")
        })
        .join()
        .unwrap()
        .unwrap();
    assert!(matches!(e, AgentError::VersionMismatch { .. }), "{e}");
    let ours = env!("CARGO_PKG_VERSION");
    let shown = e.to_string();
    assert!(shown.contains("9.9.9") && shown.contains(ours), "{shown}");
    until("the agent logs the mismatch", || {
        let log = agent.log();
        log.contains("version mismatch") && log.contains("9.9.9") && log.contains(ours)
    });
}

/// Not a test by itself: the client process of `killing_the_client_...` (the test binary
/// started again with `AGENT_TEST_CLIENT=ADDR SECRET`).
#[test]
fn client_process() {
    let Ok(v) = std::env::var("AGENT_TEST_CLIENT") else {
        return;
    };
    let (addr, secret) = v.split_once(' ').unwrap();
    let mut c = Client::connect(addr, &Secret::load(secret.as_ref()).unwrap(), BOUND).unwrap();
    let (prefix, root, pid) = sleeper(&mut c);
    println!("READY {prefix} {root} {pid}");
    std::io::stdout().flush().unwrap();
    std::thread::sleep(Duration::from_secs(120));
}

#[test]
fn killing_the_client_makes_the_agent_kill_the_children_and_clean_up() {
    if skip() {
        return;
    }
    let dir = scratch();
    let secret = secret_in(&dir, "secret");
    let hosts = Hosts::new(2).expect("namespaces");
    let agent = Agent::start(&hosts, 0, &dir, &secret, &[]);
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args([
        "--exact",
        "client_process",
        "--nocapture",
        "--test-threads=1",
    ])
    .env(
        "AGENT_TEST_CLIENT",
        format!("{} {}", agent.addr, secret.display()),
    )
    .stdout(Stdio::piped());
    let mut client = hosts.command(1, &mut cmd).spawn().unwrap();
    let out = std::io::BufReader::new(client.stdout.take().unwrap());
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in out.lines().map_while(Result::ok) {
            eprintln!("client process: {line}");
            // libtest may print "test client_process ... " before it on the same line.
            if let Some(at) = line.find("READY ") {
                let _ = tx.send(line[at + 6..].to_string());
            }
        }
    });
    let ready = rx.recv_timeout(BOUND).expect("the client is ready");
    let parts: Vec<&str> = ready.split(' ').collect();
    let (prefix, root, pid) = (parts[0], parts[1], parts[2].parse::<u32>().unwrap());
    client.kill().unwrap(); // SIGKILL
    let _ = client.wait();
    assert_cleaned(pid, prefix, root);
    until("the agent logs the lost link", || {
        agent.log().contains("link lost")
    });
}

#[test]
fn killing_the_agent_is_reported_to_the_client_and_its_keeper_cleans_up() {
    if skip() {
        return;
    }
    let dir = scratch();
    let secret = secret_in(&dir, "secret");
    let hosts = Hosts::new(2).expect("namespaces");
    let mut agent = Agent::start(&hosts, 0, &dir, &secret, &[]);
    let addr = agent.addr.clone();
    let (tx, rx) = std::sync::mpsc::channel();
    let client = hosts.run_in(1, move || {
        let mut c = Client::connect(&addr, &Secret::load(&secret).unwrap(), BOUND).unwrap();
        tx.send(sleeper(&mut c)).unwrap();
        let deadline = Instant::now() + BOUND;
        while Instant::now() < deadline {
            if let Err(e) = c.poll_event(Duration::from_millis(200)) {
                return Some(e);
            }
        }
        None
    });
    let (prefix, root, pid) = rx.recv_timeout(BOUND).expect("the run is up");
    agent.child.kill().unwrap(); // SIGKILL
    let _ = agent.child.wait();
    let e = client.join().unwrap().unwrap().expect("the client noticed");
    assert!(matches!(e, AgentError::Lost { .. }), "{e}");
    assert!(e.to_string().contains(&agent.addr), "{e}");
    assert_cleaned(pid, &prefix, &root);
}

#[test]
fn a_network_that_goes_away_ends_the_run_on_both_sides() {
    if skip() {
        return;
    }
    let dir = scratch();
    let secret = secret_in(&dir, "secret");
    let hosts = Hosts::new(2).expect("namespaces");
    let agent = Agent::start(&hosts, 0, &dir, &secret, &[]);
    let addr = agent.addr.clone();
    let (tx, rx) = std::sync::mpsc::channel();
    let client = hosts.run_in(1, move || {
        let mut c = Client::connect(&addr, &Secret::load(&secret).unwrap(), BOUND).unwrap();
        tx.send(sleeper(&mut c)).unwrap();
        let deadline = Instant::now() + BOUND;
        while Instant::now() < deadline {
            if let Err(e) = c.poll_event(Duration::from_millis(200)) {
                return Some(e);
            }
        }
        None
    });
    let (prefix, root, pid) = rx.recv_timeout(BOUND).expect("the run is up");
    // The client's host loses its link: no FIN, no RST, only silence.
    let st = Command::new("ip")
        .args(["-n", &hosts.names[1], "link", "set", "eth0", "down"])
        .status()
        .unwrap();
    assert!(st.success());
    let e = client.join().unwrap().unwrap().expect("the client noticed");
    assert!(
        matches!(e, AgentError::Lost { .. }) && e.to_string().contains("no word"),
        "{e}"
    );
    assert_cleaned(pid, &prefix, &root);
    assert!(
        agent.log().contains("no word from the peer"),
        "{}",
        agent.log()
    );
}

#[test]
fn two_sessions_at_once_are_two_runs_that_do_not_touch_each_other() {
    if skip() {
        return;
    }
    let dir = scratch();
    let secret = secret_in(&dir, "secret");
    let hosts = Hosts::new(2).expect("namespaces");
    let agent = Agent::start(&hosts, 0, &dir, &secret, &[]);
    let addr = agent.addr.clone();
    hosts
        .run_in(1, move || {
            let key = || Secret::load(&secret).unwrap();
            let mut a = Client::connect(&addr, &key(), BOUND).unwrap();
            let mut b = Client::connect(&addr, &key(), BOUND).unwrap();
            let (pa, ra, ka) = sleeper(&mut a);
            let (pb, rb, kb) = sleeper(&mut b);
            assert_ne!(pa, pb, "each run has its own prefix");
            a.stop(BOUND).expect("stop a");
            assert!(gone(ka) && shm_entries(&pa).is_empty() && !Path::new(&ra).exists());
            assert!(!gone(kb), "b's child lives on");
            assert!(!shm_entries(&pb).is_empty() && Path::new(&rb).exists());
            assert!(
                b.poll_event(Duration::from_millis(500)).is_ok(),
                "b's link lives on"
            );
            b.stop(BOUND).expect("stop b");
            assert!(gone(kb) && shm_entries(&pb).is_empty() && !Path::new(&rb).exists());
        })
        .join()
        .unwrap()
        .unwrap();
}

#[test]
fn a_terminated_agent_ends_its_runs_and_cleans_up_before_it_exits() {
    if skip() {
        return;
    }
    let dir = scratch();
    let secret = secret_in(&dir, "secret");
    let hosts = Hosts::new(2).expect("namespaces");
    let mut agent = Agent::start(&hosts, 0, &dir, &secret, &[]);
    let addr = agent.addr.clone();
    let (tx, rx) = std::sync::mpsc::channel();
    let client = hosts.run_in(1, move || {
        let mut c = Client::connect(&addr, &Secret::load(&secret).unwrap(), BOUND).unwrap();
        tx.send(sleeper(&mut c)).unwrap();
        let deadline = Instant::now() + BOUND;
        while Instant::now() < deadline {
            if let Err(e) = c.poll_event(Duration::from_millis(200)) {
                return Some(e);
            }
        }
        None
    });
    let (prefix, root, pid) = rx.recv_timeout(BOUND).expect("the run is up");
    // SAFETY: kill on our own child's pid.
    unsafe { libc::kill(agent.pid() as i32, libc::SIGTERM) };
    let e = client
        .join()
        .unwrap()
        .unwrap()
        .expect("the client was told");
    assert!(e.to_string().contains("shutting down"), "{e}");
    let st = agent.child.wait().unwrap();
    assert!(st.success(), "{st}");
    // Cleaned by the agent itself before it exited.
    assert!(gone(pid) && shm_entries(&prefix).is_empty() && !Path::new(&root).exists());
}

#[test]
fn an_agent_that_is_not_there_is_reported_as_not_reachable() {
    if skip() {
        return;
    }
    let dir = scratch();
    let secret = secret_in(&dir, "secret");
    let hosts = Hosts::new(2).expect("namespaces");
    // Host 0 exists but runs no agent.
    let addr = format!("tcp/{}:{PORT}", Hosts::addr_of(0));
    let shown = addr.clone();
    let e = hosts
        .run_in(1, move || {
            Client::connect(&addr, &Secret::load(&secret).unwrap(), BOUND)
                .err()
                .expect("nothing there")
        })
        .join()
        .unwrap()
        .unwrap();
    assert!(matches!(e, AgentError::Unreachable { .. }), "{e}");
    let e = e.to_string();
    assert!(e.contains(&shown) && e.contains("not reachable"), "{e}");
}
