//! The start of every child process.

use crate::wire::{decode, Endpoint, Key, Launch};
use secest::sim::{Design, Scenario};
use std::collections::BTreeMap;
use std::io::Read;

/// How long a child waits for its launch spec, and its largest size.
const LAUNCH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(30);
const LAUNCH_MAX_BYTES: u64 = 256 << 20;

/// Reads the launch spec from standard input (bincode, until EOF), within
/// `LAUNCH_TIMEOUT` (30 s): a child started by hand, or whose stdin is never closed, says so and
/// ends instead of blocking forever.
pub fn read_launch() -> Result<Launch, String> {
    if std::io::IsTerminal::is_terminal(&std::io::stdin()) {
        return Err("this process is started by `orchestrator run`, which hands it its launch spec on stdin; it is not meant to be run by hand".into());
    }
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut buf = Vec::new();
        let r = std::io::stdin()
            .take(LAUNCH_MAX_BYTES)
            .read_to_end(&mut buf)
            .map(|_| buf);
        let _ = tx.send(r);
    });
    let mut buf = rx
        .recv_timeout(LAUNCH_TIMEOUT)
        .map_err(|_| {
            format!(
                "no launch spec on stdin within {} s (stdin was never closed)",
                LAUNCH_TIMEOUT.as_secs()
            )
        })?
        .map_err(|e| format!("reading the launch spec from stdin: {e}"))?;
    let launch = decode(&buf).map_err(|e| format!("the launch spec on stdin does not decode: {e}"));
    wipe(&mut buf);
    launch
}

/// Asks the kernel to kill this process when its parent (the orchestrator) dies, and exits
/// at once if that already happened.
pub fn die_with_parent() {
    // SAFETY: getppid and prctl(PR_SET_PDEATHSIG) have no memory effects.
    unsafe {
        let parent = libc::getppid();
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
        if libc::getppid() != parent || parent == 1 {
            std::process::exit(3);
        }
    }
}

/// Whether the parent that launched us is still there.
pub fn parent_alive(original_parent: i32) -> bool {
    // SAFETY: getppid has no memory effects.
    unsafe { libc::getppid() == original_parent }
}

pub fn parent_pid() -> i32 {
    // SAFETY: getppid has no memory effects.
    unsafe { libc::getppid() }
}

/// The scenario and its design, exactly as the orchestrator computed them.
pub fn rebuild(launch: &Launch) -> Result<(Scenario, Design), String> {
    let mut sc = scenario::parse(&launch.scenario_text, &launch.scenario_source)
        .map_err(|e| e.to_string())?
        .scenario;
    sc.seed = launch.seed;
    sc.rounds = launch.rounds;
    sc.allow_non_f_local = launch.allow_non_f_local;
    let design = Design::new(&sc).map_err(|e| e.to_string())?;
    Ok((sc, design))
}

/// The keys of a launch, by `(sender, recipient)`.
pub fn key_map(launch: &Launch) -> BTreeMap<(Endpoint, Endpoint), Key> {
    launch.keys.iter().map(|(a, b, k)| ((*a, *b), *k)).collect()
}

/// The key of `a -> b`, or an error naming the pair.
pub fn key(
    keys: &BTreeMap<(Endpoint, Endpoint), Key>,
    a: Endpoint,
    b: Endpoint,
) -> Result<Key, String> {
    keys.get(&(a, b))
        .copied()
        .ok_or_else(|| format!("no key for {a} -> {b}"))
}

/// Test-only fault injection: `SECEST_FAULT_EXIT=WHO:PHASE` (`WHO` a node number or
/// `plant`) makes that process `kill -9` itself when it reaches `phase` of its start-up
/// (`launch`: launch spec read; `inbox`: inbox open, no outbox yet; `handshake`: outboxes
/// created, nothing sent; `round0`: its first frames sent). Every process of the run inherits
/// the variable from the orchestrator; only the one named acts on it.
pub fn fault_point(me: Endpoint, phase: &str) {
    let Some(v) = std::env::var_os("SECEST_FAULT_EXIT") else {
        return;
    };
    let v = v.to_string_lossy();
    let Some((who, at)) = v.split_once(':') else {
        return;
    };
    let named = match me {
        Endpoint::Node(i) => who.parse::<u32>().ok() == Some(i),
        Endpoint::Plant => who == "plant",
        Endpoint::Orchestrator => false,
    };
    if named && at == phase {
        die();
    }
}

/// `kill -9` of this process (a crash: no cleanup, no last word), for the fault points and
/// `--kill-at` (`Launch::halt_at`).
pub fn die() {
    // SAFETY: kill on our own pid.
    unsafe {
        libc::kill(libc::getpid(), libc::SIGKILL);
    }
}

/// Renames this thread (`/proc/PID/comm`; at most 15 bytes are kept): test processes use it
/// to say how far they got.
pub fn set_name(name: &std::ffi::CStr) {
    // SAFETY: PR_SET_NAME reads a NUL-terminated string (the kernel copies at most 16 bytes).
    unsafe {
        libc::prctl(libc::PR_SET_NAME, name.as_ptr());
    }
}

/// Makes this process non-dumpable (`PR_SET_DUMPABLE` 0) before it holds any key: another
/// process of the same uid can then neither `ptrace` it nor read `/proc/PID/mem` (unless it
/// has `CAP_SYS_PTRACE`, as root normally has), and no core dump is written. Returns whether
/// the kernel took it.
pub fn not_dumpable() -> bool {
    // SAFETY: prctl(PR_SET_DUMPABLE) has no memory effects.
    unsafe { libc::prctl(libc::PR_SET_DUMPABLE, 0, 0, 0, 0) == 0 }
}

/// When a driver's loop checks that its parent is still there (a system call): after every
/// sleep (when nobody rings, as when the orchestrator is gone, every wait is one) and every
/// 16 turns, not every turn.
pub struct ParentWatch {
    parent: i32,
    turns: u32,
    slept: bool,
}

impl ParentWatch {
    /// For the parent this process had at its start (`parent_pid()` then).
    pub fn new(parent: i32) -> Self {
        Self {
            parent,
            turns: 0,
            slept: true,
        }
    }

    /// One turn of the loop: whether the parent is gone (checked when it is due).
    pub fn gone(&mut self) -> bool {
        self.turns = self.turns.wrapping_add(1);
        (self.slept || self.turns.is_multiple_of(16)) && !parent_alive(self.parent)
    }

    /// Whether the loop's last wait slept.
    pub fn slept(&mut self, slept: bool) {
        self.slept = slept;
    }
}

/// A child process's `main`: dies with its parent, becomes non-dumpable before any key
/// arrives, runs `run` and exits with failure (its error on stderr, after `name: `) when
/// that fails.
pub fn main(name: &str, run: impl FnOnce() -> Result<(), String>) -> std::process::ExitCode {
    die_with_parent();
    // Before any key arrives: no same-uid process may read this one's memory.
    not_dumpable();
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

pub use crate::wire::wipe;

#[cfg(test)]
mod tests {
    use super::*;

    /// The watch looks at the parent after a sleep and every 16th turn, and only then.
    #[test]
    fn the_parent_watch_checks_after_a_sleep_and_every_sixteenth_turn() {
        let mut here = ParentWatch::new(parent_pid());
        assert!((0..40).all(|_| !here.gone()), "the parent is there");
        // A parent this process never had: seen gone exactly when a check is due.
        let mut w = ParentWatch::new(-1);
        assert!(w.gone(), "the first turn, as after a sleep");
        w.slept(false);
        let due: Vec<u32> = (2..=40).filter(|_| w.gone()).collect();
        assert_eq!(due, vec![16, 32], "the turns a check is due on");
        w.slept(true);
        assert!(w.gone(), "after a sleep");
    }
}
