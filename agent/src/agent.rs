//! The agent's side: a long-lived daemon serving several sessions at once, each on its own
//! thread; a session is one run of one orchestrator on this host.
//!
//! A session: the Noise handshake (a peer without the secret is logged and dropped), the
//! `Hello`s (a version mismatch is refused, naming both versions), `Prepare` (the run's
//! private directory, its doorbells, a keeper process), then `Spawn`s, `Kill`s and the
//! children's exits and stderr, until `Stop`, the end of the link or its silence. Whichever
//! way a session ends, its children are killed and waited for and the run's resources are
//! removed. The keeper (this executable with `__keeper`, in its own process group) holds a
//! pipe from the agent and the children's pids: if the agent itself dies, the pipe's end
//! makes the keeper kill the children and remove the run.

use crate::link::{handshake, Incoming, Link, Role, HANDSHAKE_TIMEOUT};
use crate::proto::{self, ChildStatus, FromAgent, Hello, Program, ToAgent};
use crate::secret::Secret;
use secest_ipc::cleanup;
use std::io::{BufRead, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{RecvTimeoutError, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The environment variable that allows [`Program::TestChild`] (the agent's tests set it).
pub const TEST_HOOKS_VAR: &str = "SECEST_AGENT_TEST_HOOKS";
/// The longest stderr line forwarded, and how many lines per child.
const MAX_LINE: usize = 4096;
const MAX_LINES: usize = 1000;
/// How long the agent tries to remove a run whose processes are still being torn down.
const CLEANUP_TIMEOUT: Duration = Duration::from_secs(20);

/// What a daemon serves with.
pub struct Options {
    pub secret: Secret,
    /// Where `secest-node` and `secest-plant` are (default: next to this executable).
    pub bin_dir: PathBuf,
    /// Sessions served at once; more connections are dropped.
    pub max_sessions: usize,
    /// Whether [`Program::TestChild`] may be started.
    pub test_hooks: bool,
}

fn log(msg: impl std::fmt::Display) {
    eprintln!("secest-agent: {msg}");
}

/// Accepts connections until `stop` is set, each session on a thread of its own; then
/// waits (a bounded time) for the sessions to end, which cleans up their runs.
pub fn serve(listener: TcpListener, opts: Arc<Options>, stop: Arc<AtomicBool>) {
    let active = Arc::new(AtomicUsize::new(0));
    if let Err(e) = listener.set_nonblocking(true) {
        log(format!("making the listener non-blocking: {e}"));
        return;
    }
    while !stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, peer)) => {
                if active.load(Ordering::SeqCst) >= opts.max_sessions {
                    log(format!(
                        "{peer}: dropped: already {} sessions (--max-sessions)",
                        opts.max_sessions
                    ));
                    continue;
                }
                active.fetch_add(1, Ordering::SeqCst);
                let (opts, active, stop) = (opts.clone(), active.clone(), stop.clone());
                let spawned = std::thread::Builder::new()
                    .name(format!("session {peer}"))
                    .spawn(move || {
                        session(stream, peer, &opts, &stop);
                        active.fetch_sub(1, Ordering::SeqCst);
                    });
                if let Err(e) = spawned {
                    log(format!("{peer}: no thread for its session: {e}"));
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(50))
            }
            Err(e) => {
                log(format!("accepting: {e}"));
                std::thread::sleep(Duration::from_millis(200));
            }
        }
    }
    let deadline = Instant::now() + CLEANUP_TIMEOUT + Duration::from_secs(10);
    while active.load(Ordering::SeqCst) > 0 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
}

enum Input {
    Link(Incoming<ToAgent>),
    Stderr(u32, String),
}

struct Kid {
    id: u32,
    program: Program,
    child: Child,
    exited: bool,
}

struct Run {
    prefix: String,
    root: PathBuf,
    nodes: u32,
    keeper: Option<(Child, ChildStdin)>,
}

struct Session<'a> {
    peer: SocketAddr,
    opts: &'a Options,
    link: Link,
    tx: Sender<Input>,
    run: Option<Run>,
    kids: Vec<Kid>,
}

/// Why a session ends.
enum End {
    Stop,
    Lost(String),
    Refused(String),
    Shutdown,
}

fn session(mut stream: TcpStream, peer: SocketAddr, opts: &Options, stop: &AtomicBool) {
    let noise = match handshake(&mut stream, &opts.secret, Role::Responder) {
        Ok(n) => n,
        Err(e) => {
            log(format!("{peer}: dropped: handshake failed: {e}"));
            return;
        }
    };
    let (tx, rx) = std::sync::mpsc::channel();
    let link = match Link::start(stream, noise, FromAgent::Ping, tx.clone(), Input::Link) {
        Ok(l) => l,
        Err(e) => {
            log(format!("{peer}: {e}"));
            return;
        }
    };
    // The client speaks first.
    let deadline = Instant::now() + HANDSHAKE_TIMEOUT;
    let theirs = loop {
        match rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
            Ok(Input::Link(Incoming::Msg(ToAgent::Hello(h)))) => break h,
            Ok(Input::Link(Incoming::Msg(ToAgent::Ping))) => continue,
            Ok(Input::Link(Incoming::Msg(other))) => {
                log(format!(
                    "{peer}: dropped: it spoke before its hello ({other:?})"
                ));
                return;
            }
            Ok(Input::Link(Incoming::Closed(why))) => {
                log(format!("{peer}: gone before its hello: {why}"));
                return;
            }
            Ok(Input::Stderr(..)) => continue,
            Err(_) => {
                log(format!("{peer}: dropped: no hello in time"));
                return;
            }
        }
    };
    let ours = Hello::ours();
    let _ = link.sender.send(&FromAgent::Hello(ours.clone()));
    if let Some(why) = ours.mismatch("this agent", &theirs, "the orchestrator") {
        log(format!("{peer}: refused: {why}"));
        let _ = link.sender.send(&FromAgent::Refused(why));
        linger(&rx);
        return;
    }
    log(format!("{peer}: session open"));
    let mut s = Session {
        peer,
        opts,
        link,
        tx,
        run: None,
        kids: Vec::new(),
    };
    let end = s.serve(&rx, stop);
    // Why the session ends is logged before the clean-up it starts, so that whoever sees the
    // run's resources gone also finds the reason in the log (a test read the log in between).
    match &end {
        End::Stop => log(format!("{peer}: run stopped")),
        End::Lost(why) => log(format!(
            "{peer}: link lost ({why}): the run's children are killed and its resources removed"
        )),
        End::Refused(why) => log(format!("{peer}: refused: {why}")),
        End::Shutdown => log(format!("{peer}: the agent is shutting down")),
    }
    let leftovers = s.finish();
    if !leftovers.is_empty() {
        log(format!("{peer}: left behind: {}", leftovers.join(", ")));
    }
    match end {
        End::Stop => {
            let _ = s.link.sender.send(&FromAgent::Stopped { leftovers });
            linger(&rx);
        }
        End::Refused(why) => {
            let _ = s.link.sender.send(&FromAgent::Refused(why));
            linger(&rx);
        }
        End::Shutdown => {
            let _ = s
                .link
                .sender
                .send(&FromAgent::Refused("the agent is shutting down".into()));
        }
        End::Lost(_) => {}
    }
}

/// Gives the client a moment to read what was sent last and close first (a close with
/// unread input resets the connection, which can discard what the client has not read).
fn linger(rx: &std::sync::mpsc::Receiver<Input>) {
    let deadline = Instant::now() + Duration::from_secs(5);
    while let Ok(m) = rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
        if matches!(m, Input::Link(Incoming::Closed(_))) {
            return;
        }
    }
}

impl Session<'_> {
    fn serve(&mut self, rx: &std::sync::mpsc::Receiver<Input>, stop: &AtomicBool) -> End {
        loop {
            if stop.load(Ordering::SeqCst) {
                return End::Shutdown;
            }
            match rx.recv_timeout(Duration::from_millis(100)) {
                Ok(Input::Link(Incoming::Msg(m))) => {
                    if let Some(end) = self.handle(m) {
                        return end;
                    }
                }
                Ok(Input::Link(Incoming::Closed(why))) => return End::Lost(why),
                Ok(Input::Stderr(id, line)) => {
                    let _ = self.link.sender.send(&FromAgent::Stderr { id, line });
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return End::Lost("no reader".into()),
            }
            self.reap();
        }
    }

    /// Reports the children that have exited. A dead node's iceoryx2 resources on this host
    /// are removed before its exit is reported (as the orchestrator does for its own
    /// children), so that its live neighbours here stop delivering to it before they hear of
    /// the death.
    fn reap(&mut self) {
        let run = self.run.as_ref();
        for k in self.kids.iter_mut().filter(|k| !k.exited) {
            if let Ok(Some(st)) = k.child.try_wait() {
                k.exited = true;
                if let Some(cfg) = run.and_then(|r| {
                    secest_ipc::bus::run_config(&r.prefix, &root_string(&r.root)).ok()
                }) {
                    cleanup::remove_dead_nodes(&cfg);
                }
                let status = ChildStatus {
                    code: st.code(),
                    signal: st.signal(),
                };
                log(format!(
                    "{}: child {} ({}, pid {}) exited: {status}",
                    self.peer,
                    k.id,
                    k.program.file_name(),
                    k.child.id()
                ));
                let _ = self
                    .link
                    .sender
                    .send(&FromAgent::Exited { id: k.id, status });
            }
        }
    }

    fn handle(&mut self, m: ToAgent) -> Option<End> {
        match m {
            ToAgent::Ping => None,
            ToAgent::Hello(_) => Some(End::Refused("a second hello".into())),
            ToAgent::Stop => Some(End::Stop),
            ToAgent::Prepare { run, nodes } => {
                if self.run.is_some() {
                    return Some(End::Refused("a second prepare in one session".into()));
                }
                if nodes == 0 || nodes > proto::MAX_NODES {
                    return Some(End::Refused(format!(
                        "a run of {nodes} nodes (1..={} accepted)",
                        proto::MAX_NODES
                    )));
                }
                match prepare(nodes) {
                    Ok(r) => {
                        log(format!(
                            "{}: run {run:016x} prepared: prefix {}, root {}",
                            self.peer,
                            r.prefix,
                            r.root.display()
                        ));
                        let reply = FromAgent::Prepared {
                            prefix: r.prefix.clone(),
                            root: root_string(&r.root),
                        };
                        self.run = Some(r);
                        let _ = self.link.sender.send(&reply);
                        None
                    }
                    Err(e) => Some(End::Refused(format!("preparing the run: {e}"))),
                }
            }
            ToAgent::Spawn {
                id,
                program,
                args,
                env,
                mut stdin,
            } => {
                let r = self.spawn(id, program, &args, &env, &mut stdin);
                secest_ipc::wire::wipe(&mut stdin);
                let reply = match r {
                    Ok(pid) => FromAgent::Started { id, pid },
                    Err(error) => {
                        log(format!("{}: spawn {id} refused: {error}", self.peer));
                        FromAgent::SpawnFailed { id, error }
                    }
                };
                let _ = self.link.sender.send(&reply);
                None
            }
            ToAgent::Kill { id } => {
                if let Some(k) = self.kids.iter_mut().find(|k| k.id == id && !k.exited) {
                    kill(k.child.id());
                }
                None
            }
        }
    }

    fn spawn(
        &mut self,
        id: u32,
        program: Program,
        args: &[String],
        env: &[(String, String)],
        stdin: &mut Vec<u8>,
    ) -> Result<u32, String> {
        let Some(run) = &mut self.run else {
            return Err("no run prepared in this session".into());
        };
        if program == Program::TestChild && !self.opts.test_hooks {
            return Err(format!(
                "the test child is allowed only when the agent runs with {TEST_HOOKS_VAR}=1"
            ));
        }
        if self.kids.iter().any(|k| k.id == id) {
            return Err(format!("child id {id} is taken"));
        }
        // The plant, the nodes and a forger.
        let most = run.nodes as usize + 2;
        if self.kids.len() >= most {
            return Err(format!(
                "a run of {} nodes has at most {most} children",
                run.nodes
            ));
        }
        if args.len() > proto::MAX_ARGS || args.iter().any(|a| a.len() > proto::MAX_ARG_LEN) {
            return Err(format!(
                "at most {} arguments of at most {} bytes each",
                proto::MAX_ARGS,
                proto::MAX_ARG_LEN
            ));
        }
        if env.len() > proto::MAX_ENV {
            return Err(format!("at most {} environment variables", proto::MAX_ENV));
        }
        for (k, v) in env {
            if !proto::ALLOWED_ENV.contains(&k.as_str()) {
                return Err(format!(
                    "environment variable {k:?} is not allowed (allowed: {})",
                    proto::ALLOWED_ENV.join(", ")
                ));
            }
            if v.len() > proto::MAX_ENV_LEN {
                return Err(format!("the value of {k} is too long"));
            }
        }
        let path = self.opts.bin_dir.join(program.file_name());
        if !path.is_file() {
            return Err(format!("{} is not on this host", path.display()));
        }
        let mut cmd = Command::new(&path);
        if program == Program::TestChild {
            cmd.arg("__test-child");
        }
        cmd.args(args)
            .env_clear()
            .envs(env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            // Its own process group: a signal to the agent's group does not reach it, and
            // the agent kills the child's whole group at the end.
            .process_group(0);
        let mut child = cmd
            .spawn()
            .map_err(|e| format!("starting {}: {e}", path.display()))?;
        let pid = child.id();
        if let Some((_, keeper_in)) = &mut run.keeper {
            if let Some(start) = start_time(pid) {
                let _ = writeln!(keeper_in, "{pid} {start}");
            }
        }
        // Written on a thread: a launch spec larger than the pipe would block the session
        // until the child reads it.
        if let Some(mut pipe) = child.stdin.take() {
            let mut bytes = std::mem::take(stdin);
            let _ = std::thread::Builder::new()
                .name(format!("stdin {id}"))
                .spawn(move || {
                    let _ = pipe.write_all(&bytes);
                    secest_ipc::wire::wipe(&mut bytes);
                });
        }
        if let Some(err) = child.stderr.take() {
            let tx = self.tx.clone();
            let _ = std::thread::Builder::new()
                .name(format!("stderr {id}"))
                .spawn(move || forward_stderr(err, id, &tx));
        }
        log(format!(
            "{}: child {id}: {} started, pid {pid}",
            self.peer,
            program.file_name()
        ));
        self.kids.push(Kid {
            id,
            program,
            child,
            exited: false,
        });
        Ok(pid)
    }

    /// Kills and waits for every child, removes the run; returns what is still there.
    fn finish(&mut self) -> Vec<String> {
        for k in self.kids.iter().filter(|k| !k.exited) {
            kill(k.child.id());
        }
        for k in self.kids.iter_mut().filter(|k| !k.exited) {
            let st = k.child.wait();
            k.exited = true;
            if let Ok(st) = st {
                let status = ChildStatus {
                    code: st.code(),
                    signal: st.signal(),
                };
                let _ = self
                    .link
                    .sender
                    .send(&FromAgent::Exited { id: k.id, status });
            }
        }
        let Some(mut run) = self.run.take() else {
            return Vec::new();
        };
        let left = remove(&run.prefix, &run.root, CLEANUP_TIMEOUT);
        if let Some((mut keeper, pipe)) = run.keeper.take() {
            drop(pipe);
            // It finds nothing left and exits; reaped here, or by init if it takes long.
            let deadline = Instant::now() + Duration::from_secs(5);
            while Instant::now() < deadline {
                if let Ok(Some(_)) = keeper.try_wait() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        left
    }
}

fn root_string(root: &Path) -> String {
    format!("{}/", root.display())
}

/// `kill -9` of a child and its process group.
fn kill(pid: u32) {
    let pid = pid as i32;
    // SAFETY: kill has no memory effects; the pid is our child's (not yet reaped).
    unsafe {
        libc::kill(-pid, libc::SIGKILL);
        libc::kill(pid, libc::SIGKILL);
    }
}

fn forward_stderr(err: std::process::ChildStderr, id: u32, tx: &Sender<Input>) {
    let mut r = std::io::BufReader::new(err);
    let mut lines = 0;
    let mut buf = Vec::new();
    loop {
        buf.clear();
        match (&mut r).take(MAX_LINE as u64).read_until(b'\n', &mut buf) {
            Ok(0) | Err(_) => return,
            Ok(_) => {}
        }
        lines += 1;
        if lines <= MAX_LINES {
            let line = String::from_utf8_lossy(&buf).trim_end().to_string();
            if tx.send(Input::Stderr(id, line)).is_err() {
                return;
            }
        } else if lines == MAX_LINES + 1 {
            let _ = tx.send(Input::Stderr(
                id,
                format!("(more than {MAX_LINES} lines: the rest is not forwarded)"),
            ));
        }
    }
}

/// The start time of a process (field 22 of `/proc/PID/stat`): with the pid, it names one
/// process even after its pid is reused.
pub fn start_time(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces.
    let rest = s.get(s.rfind(')')? + 2..)?;
    rest.split(' ').nth(19)?.parse().ok()
}

/// Sets up a run on this host: its prefix (the agent's pid and 32 random bits) and private
/// root under the run directory, `owner.pid`, the doorbells, the keeper.
fn prepare(nodes: u32) -> Result<Run, String> {
    use rand::RngCore;
    let base = cleanup::base_dir();
    cleanup::prepare_private_dir(&base)?;
    // What crashed runs of this host left (a run whose owner pid is gone).
    cleanup::sweep_stale(&base);
    let prefix = cleanup::prefix_of(rand::rng().next_u64(), std::process::id());
    let root = base.join(&prefix);
    let root_str = root_string(&root);
    if root_str.len() > 48 {
        return Err(format!(
            "the run directory {root_str} is too long ({} bytes, at most 48: iceoryx2 keeps Unix sockets there); start the agent with SECEST_RUN_DIR set to a shorter directory",
            root_str.len()
        ));
    }
    cleanup::prepare_private_dir(&root)?;
    let mut run = Run {
        prefix,
        root,
        nodes,
        keeper: None,
    };
    let r = (|| -> Result<(), String> {
        let tmp = run.root.join(".owner.pid.tmp");
        std::fs::write(&tmp, std::process::id().to_string())
            .map_err(|e| format!("writing {}: {e}", tmp.display()))?;
        std::fs::rename(&tmp, run.root.join("owner.pid"))
            .map_err(|e| format!("renaming {}: {e}", tmp.display()))?;
        secest_ipc::bus::Doorbells::create(
            &run.root.join(secest_ipc::bus::Doorbells::FILE),
            nodes as usize,
        )
        .map_err(|e| e.to_string())?;
        let exe = std::env::current_exe().map_err(|e| format!("this executable: {e}"))?;
        let mut keeper = Command::new(exe)
            .args(["__keeper", &run.prefix])
            .arg(&run.root)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .process_group(0)
            .spawn()
            .map_err(|e| format!("starting the keeper: {e}"))?;
        let pipe = keeper
            .stdin
            .take()
            .ok_or_else(|| "the keeper's stdin".to_string())?;
        run.keeper = Some((keeper, pipe));
        Ok(())
    })();
    match r {
        Ok(()) => Ok(run),
        Err(e) => {
            let _ = std::fs::remove_dir_all(&run.root);
            Err(e)
        }
    }
}

/// Removes a run whose processes are dead or dying, retrying while iceoryx2 still counts
/// some of them alive; returns what is still there afterwards.
fn remove(prefix: &str, root: &Path, timeout: Duration) -> Vec<String> {
    let deadline = Instant::now() + timeout;
    loop {
        let r = cleanup::remove_run(prefix, root);
        if r.alive_nodes == 0 || Instant::now() >= deadline {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let mut left: Vec<String> = cleanup::leftovers(prefix)
        .into_iter()
        .map(|p| p.display().to_string())
        .collect();
    if root.exists() {
        left.push(root.display().to_string());
    }
    left
}

/// The keeper (`secest-agent __keeper PREFIX ROOT`): reads `pid start-time` lines on stdin
/// until it ends (the agent closed it after its own cleanup, or died), then kills those of
/// the listed processes that still exist and removes the run.
pub fn keeper(prefix: &str, root: &Path) -> i32 {
    let mut kids = Vec::new();
    for line in std::io::stdin().lock().lines() {
        let Ok(line) = line else { break };
        let mut it = line.split(' ');
        if let (Some(Ok(pid)), Some(Ok(start))) = (
            it.next().map(str::parse::<u32>),
            it.next().map(str::parse::<u64>),
        ) {
            kids.push((pid, start));
        }
    }
    let mut killed = 0;
    for &(pid, start) in &kids {
        if start_time(pid) == Some(start) {
            kill(pid);
            killed += 1;
        }
    }
    let left = remove(prefix, root, Duration::from_secs(30));
    if killed > 0 {
        log(format!(
            "keeper of {prefix}: the agent is gone; killed {killed} children of its run"
        ));
    }
    if !left.is_empty() {
        log(format!(
            "keeper of {prefix}: left behind: {}",
            left.join(", ")
        ));
        return 1;
    }
    0
}

/// The test child (`secest-agent __test-child ...`, only started with the test hooks on):
/// reads its stdin, says how much on stderr, then `exit CODE`, or `sleep PREFIX` (creates
/// `/dev/shm/PREFIX` + `testchild<pid>` as a stand-in for a run's shared memory and sleeps
/// up to 300 s).
pub fn test_child(args: &[String]) -> i32 {
    let mut buf = Vec::new();
    let _ = std::io::stdin().take(1 << 20).read_to_end(&mut buf);
    eprintln!("test child: read {} bytes of stdin", buf.len());
    match args {
        [what, code] if what == "exit" => code.parse().unwrap_or(2),
        [what, prefix] if what == "sleep" => {
            if !prefix
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_')
            {
                eprintln!("test child: a strange prefix {prefix:?}");
                return 2;
            }
            let f = format!("/dev/shm/{prefix}testchild{}", std::process::id());
            if let Err(e) = std::fs::write(&f, b"") {
                eprintln!("test child: {f}: {e}");
                return 2;
            }
            eprintln!("test child: sleeping");
            std::thread::sleep(Duration::from_secs(300));
            0
        }
        _ => {
            eprintln!("test child: expected `exit CODE` or `sleep PREFIX`");
            2
        }
    }
}
