//! Leaving nothing behind: per-run resources, and what crashed runs left.
//!
//! Each run lives under `<base>/<prefix>/` (iceoryx2's root path for the run) with an
//! `owner.pid` file naming the orchestrator. After a run, [`remove_run`] removes dead nodes'
//! resources, the run's global management segment and its directory, and any `/dev/shm`
//! entry with the run's prefix. Before a run, [`sweep_stale`] does the same for every run
//! whose orchestrator is gone.

use crate::bus::run_config;
use iceoryx2::node::NodeState;
use iceoryx2::prelude::*;
use std::path::{Path as FsPath, PathBuf};
use std::time::Duration;

/// Where runs live: `$SECEST_RUN_DIR`, else `/dev/shm/secest-<uid>` when `/dev/shm` exists
/// (a tmpfs: iceoryx2 creates a few hundred files per run, which on a disk file system such
/// as ext4 takes about a second), else `/tmp/secest-<uid>`: one directory per user, so that
/// the first user's runs never lock the others out of the default.
pub fn base_dir() -> PathBuf {
    base_dir_from(std::env::var_os("SECEST_RUN_DIR"), current_uid(), has_shm())
}

fn has_shm() -> bool {
    FsPath::new("/dev/shm").is_dir()
}

fn current_uid() -> u32 {
    // SAFETY: geteuid has no memory effects and cannot fail.
    unsafe { libc::geteuid() }
}

/// [`base_dir`] for a given value of `SECEST_RUN_DIR`, uid, and whether `/dev/shm` exists.
/// Set but empty counts as unset: an empty path would put the run in the current directory.
fn base_dir_from(var: Option<std::ffi::OsString>, uid: u32, shm: bool) -> PathBuf {
    var.filter(|v| !v.is_empty())
        .map_or_else(|| default_base(uid, shm), PathBuf::from)
}

/// The default run directory of a uid: at most 26 bytes, what the socket paths allow.
fn default_base(uid: u32, shm: bool) -> PathBuf {
    if shm {
        PathBuf::from(format!("/dev/shm/secest-{uid}"))
    } else {
        PathBuf::from(format!("/tmp/secest-{uid}"))
    }
}

/// Creates `dir` (and missing parents) private to this user: mode 0700 for every directory
/// it creates. An existing directory must be a directory of this uid, not a symlink (a
/// directory in `/tmp` that someone else made first could hold the run's sockets and
/// segments); the default one is also closed to group and others if it is not already.
pub fn prepare_private_dir(dir: &FsPath) -> Result<(), String> {
    prepare_private_dir_as(
        dir,
        current_uid(),
        *dir == default_base(current_uid(), has_shm()),
    )
}

fn prepare_private_dir_as(dir: &FsPath, uid: u32, tighten: bool) -> Result<(), String> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    let shown = dir.display();
    match std::fs::symlink_metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir)
            .map_err(|e| format!("creating {shown}: {e}")),
        Err(e) => Err(format!("{shown}: {e}")),
        Ok(m) if m.file_type().is_symlink() => Err(format!(
            "{shown} is a symbolic link: the run directory must be a real directory of this user (remove it, or set SECEST_RUN_DIR to another directory)"
        )),
        Ok(m) if !m.is_dir() => Err(format!("{shown} exists and is not a directory")),
        Ok(m) if m.uid() != uid => Err(format!(
            "{shown} belongs to uid {}, not to this user (uid {uid}): the run's sockets and shared-memory names would be in another user's hands; remove it, or set SECEST_RUN_DIR to a directory of your own",
            m.uid()
        )),
        Ok(m) => {
            if tighten && m.mode() & 0o077 != 0 {
                std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
                    .map_err(|e| format!("making {shown} private (mode 0700): {e}"))?;
            }
            Ok(())
        }
    }
}

/// The prefix of a run: `sse`, the orchestrator's pid and 32 random bits, in hex. The pid
/// lets any later run recognise what a dead orchestrator left in `/dev/shm`, wherever its
/// run directory was.
pub fn prefix_of(run: u64, pid: u32) -> String {
    format!("sse{pid:08x}{:08x}_", run as u32)
}

/// The orchestrator pid encoded in a run prefix, if it is one.
pub fn owner_of(prefix: &str) -> Option<i32> {
    let hex = prefix.strip_prefix("sse")?.get(..8)?;
    let rest = prefix.get(19..20)?;
    if rest != "_" {
        return None;
    }
    i32::from_str_radix(hex, 16).ok()
}

/// Whether a process with this pid exists.
pub fn pid_alive(pid: i32) -> bool {
    // SAFETY: kill with signal 0 only checks for existence and permission.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// What a cleanup removed.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Removed {
    pub dead_nodes: usize,
    pub alive_nodes: usize,
    /// `/dev/shm` entries that were still there after iceoryx2's own cleanup (dead nodes'
    /// resources, the prefix's management segment) and had to be deleted by hand: empty when
    /// every process released what it held.
    pub forced: Vec<PathBuf>,
}

fn shm_entries(prefix: &str) -> Vec<PathBuf> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(Result::ok)
                .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default()
}

/// The `/dev/shm` entries a run still holds.
pub fn leftovers(prefix: &str) -> Vec<PathBuf> {
    shm_entries(prefix)
}

/// How long a process may leave a segment it has just created without a size: it sizes it
/// right after creating it (microseconds), so one still empty after this was abandoned.
const SIZING: Duration = Duration::from_millis(500);

/// Removes the run's abandoned, never-sized shared-memory segments, and returns them: a
/// process killed between creating a segment (`shm_open`) and sizing it (`ftruncate`) leaves
/// an empty `/dev/shm` entry, which iceoryx2 0.10 can never open and waits on without end
/// (`posix_shared_memory`'s `open_impl` retries a mapping of size zero with no timeout), in
/// its own stale-resource cleanup too: an orchestrator whose children were killed during
/// their start-up hung in its cleanup, and every later run's sweep with it. An empty entry
/// younger than [`SIZING`] may be one a live process is sizing: it is looked at again once
/// it is that old (so this waits at most that long, and only when there is such an entry).
pub fn remove_unsized_segments(prefix: &str) -> Vec<PathBuf> {
    remove_unsized_in(FsPath::new("/dev/shm"), prefix, SIZING)
}

fn remove_unsized_in(dir: &FsPath, prefix: &str, sizing: Duration) -> Vec<PathBuf> {
    let empty_for = |p: &FsPath| {
        std::fs::symlink_metadata(p)
            .ok()
            .filter(|m| m.is_file() && m.len() == 0)
            .map(|m| {
                m.modified()
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .unwrap_or(Duration::ZERO)
            })
    };
    let entries = std::fs::read_dir(dir).map(|d| {
        d.filter_map(Result::ok)
            .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
            .map(|e| e.path())
            .collect::<Vec<_>>()
    });
    let mut young = Vec::new();
    let mut removed = Vec::new();
    for p in entries.unwrap_or_default() {
        match empty_for(&p) {
            Some(age) if age >= sizing && std::fs::remove_file(&p).is_ok() => removed.push(p),
            Some(age) if age < sizing => young.push((p, sizing - age)),
            _ => {}
        }
    }
    if let Some(wait) = young.iter().map(|(_, w)| *w).max() {
        std::thread::sleep(wait);
        for (p, _) in young {
            if empty_for(&p).is_some() && std::fs::remove_file(&p).is_ok() {
                removed.push(p);
            }
        }
    }
    removed
}

/// The run prefix of an iceoryx2 configuration.
fn prefix_of_config(cfg: &Config) -> String {
    String::from_utf8_lossy(cfg.global.prefix.as_bytes()).into_owned()
}

/// Removes the resources of the run's dead processes (after a `kill -9`), so the live ones
/// stop delivering to them; returns how many were removed. (The run's abandoned, unsized
/// segments first: [`remove_unsized_segments`].)
pub fn remove_dead_nodes(cfg: &Config) -> usize {
    remove_unsized_segments(&prefix_of_config(cfg));
    let mut removed = 0;
    let _ = Node::<ipc::Service>::list(cfg, |state| {
        if let NodeState::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                removed += 1;
            }
        }
        CallbackProgression::Continue
    });
    removed
}

/// Removes what is left of a run whose processes have all exited (or died).
pub fn remove_run(prefix: &str, root: &FsPath) -> Removed {
    let mut removed = Removed {
        forced: remove_unsized_segments(prefix),
        ..Removed::default()
    };
    if let Ok(cfg) = run_config(prefix, &format!("{}/", root.display())) {
        let _ = Node::<ipc::Service>::list(&cfg, |state| {
            match state {
                NodeState::Dead(view) => {
                    removed.dead_nodes += usize::from(view.try_remove_stale_resources().is_ok())
                }
                NodeState::Alive(_) => removed.alive_nodes += 1,
                _ => {}
            }
            CallbackProgression::Continue
        });
        if removed.alive_nodes == 0 {
            // SAFETY: no process of this prefix is alive (checked just above); the segment
            // is recreated by the next node of the prefix if there ever is one.
            let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) };
        }
    }
    if removed.alive_nodes == 0 {
        for f in shm_entries(prefix) {
            if std::fs::remove_file(&f).is_ok() {
                removed.forced.push(f);
            }
        }
        let _ = std::fs::remove_dir_all(root);
    }
    removed
}

/// Cleans up every run under `base` whose orchestrator is no longer alive, and every run
/// prefix in `/dev/shm` whose orchestrator is gone (its run directory may be elsewhere);
/// returns the prefixes it cleaned.
pub fn sweep_stale(base: &FsPath) -> Vec<String> {
    let mut cleaned = Vec::new();
    let mut orphans: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(Result::ok)
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    let prefix = name.get(..20)?.to_string();
                    let owner = owner_of(&prefix)?;
                    (!pid_alive(owner)).then_some(prefix)
                })
                .collect()
        })
        .unwrap_or_default();
    orphans.sort();
    orphans.dedup();
    for prefix in orphans {
        remove_run(&prefix, &base.join(&prefix));
        cleaned.push(prefix);
    }
    let Ok(dir) = std::fs::read_dir(base) else {
        return cleaned;
    };
    for entry in dir.filter_map(Result::ok) {
        let name = entry.file_name().to_string_lossy().into_owned();
        if !name.starts_with("sse") {
            continue;
        }
        let owner = std::fs::read_to_string(entry.path().join("owner.pid"))
            .ok()
            .and_then(|s| s.trim().parse::<i32>().ok());
        if owner.is_some_and(pid_alive) || cleaned.contains(&name) {
            continue;
        }
        // A directory without its owner yet may be a run being set up right now.
        let young = entry
            .metadata()
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age.as_secs() < 60);
        if owner.is_none() && young {
            continue;
        }
        remove_run(&name, &entry.path());
        cleaned.push(name);
    }
    cleaned
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_run_dir_variable_means_the_default() {
        let (shm, tmp) = (
            PathBuf::from("/dev/shm/secest-1000"),
            PathBuf::from("/tmp/secest-1000"),
        );
        assert_eq!(base_dir_from(None, 1000, true), shm);
        assert_eq!(base_dir_from(Some("".into()), 1000, true), shm);
        assert_eq!(base_dir_from(None, 1000, false), tmp);
        assert_eq!(base_dir_from(Some("".into()), 1000, false), tmp);
        assert_eq!(
            base_dir_from(Some("/r".into()), 1000, true),
            PathBuf::from("/r")
        );
        // The longest default fits the 26 bytes the socket paths leave for it.
        assert!(default_base(u32::MAX, true).as_os_str().len() <= 26);
    }

    /// The child of the test below: a bus with an outbox and an inbox connected (so a
    /// publisher, a subscriber and their connection in `/dev/shm`), then a file `ready` in
    /// `dir`, then waiting to be killed.
    fn unsized_child(dir: &FsPath, prefix: &str) {
        use crate::bus::{Bus, Doorbells, InboxCaps, Ring};
        use crate::wire::Endpoint;
        let bells =
            Doorbells::create(&dir.join(Doorbells::FILE), 2).unwrap_or_else(|e| panic!("{e}"));
        let cfg =
            run_config(prefix, &format!("{}/", dir.display())).unwrap_or_else(|e| panic!("{e}"));
        let bus = Bus::new(&cfg, "child", bells).unwrap_or_else(|e| panic!("{e}"));
        let caps = InboxCaps {
            publishers: 2,
            buffer: 4,
            nodes: 4,
        };
        let to = Endpoint::Node(1);
        let mut out = bus
            .outbox(to, caps, 16, Ring::Always)
            .unwrap_or_else(|e| panic!("{e}"));
        let _inbox = bus.mailbox(to, caps).unwrap_or_else(|e| panic!("{e}"));
        out.post(vec![1; 3]);
        while out.held() > 0 {
            std::thread::sleep(Duration::from_millis(5));
            out.flush();
        }
        std::fs::write(dir.join("ready"), b"").unwrap_or_else(|e| panic!("{e}"));
        std::thread::sleep(Duration::from_secs(600));
    }

    /// A process killed between creating a segment and sizing it leaves an empty `/dev/shm`
    /// entry that iceoryx2 waits on forever: made here from a killed child's connection
    /// (emptied and made write-only, what `shm_open` leaves), the run's cleanup removes it
    /// and finishes, and nothing of the run is left. (Without `remove_unsized_segments`,
    /// `remove_run` never returns: the test then fails on its deadline.)
    #[test]
    fn a_segment_a_killed_process_left_unsized_does_not_hang_the_cleanup() {
        use std::os::unix::fs::PermissionsExt;
        const CHILD: &str = "SECEST_TEST_UNSIZED_CHILD";
        let prefix = format!("secest_unsz_{}_", std::process::id() % 100_000);
        if let Some(dir) = std::env::var_os(CHILD) {
            let prefix = std::env::var("SECEST_TEST_UNSIZED_PREFIX").unwrap_or(prefix);
            unsized_child(FsPath::new(&dir), &prefix);
            return;
        }
        let dir = scratch("unsized");
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        let exe = std::env::current_exe().unwrap_or_else(|e| panic!("{e}"));
        let mut child = std::process::Command::new(exe)
            .args([
                "--exact",
                "cleanup::tests::a_segment_a_killed_process_left_unsized_does_not_hang_the_cleanup",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(CHILD, &dir)
            .env("SECEST_TEST_UNSIZED_PREFIX", &prefix)
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("{e}"));
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        let ready = loop {
            if dir.join("ready").exists() {
                break true;
            }
            if std::time::Instant::now() > deadline || child.try_wait().ok().flatten().is_some() {
                break false;
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        child.kill().unwrap_or_else(|e| panic!("{e}"));
        child.wait().unwrap_or_else(|e| panic!("{e}"));
        assert!(ready, "the child did not set up its connection");
        let connection = leftovers(&prefix)
            .into_iter()
            .find(|p| p.to_string_lossy().ends_with(".connection"))
            .unwrap_or_else(|| panic!("the killed child left no connection"));
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(&connection)
            .unwrap_or_else(|e| panic!("{e}"));
        f.set_len(0).unwrap_or_else(|e| panic!("{e}"));
        drop(f);
        std::fs::set_permissions(&connection, std::fs::Permissions::from_mode(0o200))
            .unwrap_or_else(|e| panic!("{e}"));
        let (tx, rx) = std::sync::mpsc::channel();
        let (p, d) = (prefix.clone(), dir.clone());
        std::thread::spawn(move || {
            let _ = tx.send(remove_run(&p, &d));
        });
        let removed = rx
            .recv_timeout(Duration::from_secs(60))
            .unwrap_or_else(|_| panic!("the run's cleanup did not finish within 60 s"));
        assert!(removed.forced.contains(&connection), "{removed:?}");
        assert_eq!(removed.dead_nodes, 1, "{removed:?}");
        assert_eq!(leftovers(&prefix), Vec::<PathBuf>::new());
        assert!(!dir.exists(), "the run directory is left");
    }

    /// An empty entry is removed once it is [`SIZING`] old (a younger one is waited for),
    /// one that was sized meanwhile, or has a size, or another prefix, is kept.
    #[test]
    fn only_the_prefixs_entries_that_stay_empty_are_removed() {
        let dir = scratch("unsized-entries");
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        let make = |name: &str, len: u64| {
            let p = dir.join(name);
            let f = std::fs::File::create(&p).unwrap_or_else(|e| panic!("{e}"));
            f.set_len(len).unwrap_or_else(|e| panic!("{e}"));
            p
        };
        let empty = make("sseA_x.connection", 0);
        let sized = make("sseA_y.connection", 64);
        let other = make("sseB_z.connection", 0);
        let late = make("sseA_w.connection", 0);
        // Sized while the cleanup waits for it to be old enough.
        let l = late.clone();
        let sizer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(100));
            let f = std::fs::OpenOptions::new()
                .write(true)
                .open(&l)
                .unwrap_or_else(|e| panic!("{e}"));
            f.set_len(8).unwrap_or_else(|e| panic!("{e}"));
        });
        let removed = remove_unsized_in(&dir, "sseA_", Duration::from_millis(400));
        sizer
            .join()
            .unwrap_or_else(|_| panic!("the sizer panicked"));
        assert_eq!(removed, vec![empty.clone()]);
        assert!(!empty.exists() && sized.exists() && other.exists() && late.exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("secest-cleanup-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn mode(p: &FsPath) -> u32 {
        use std::os::unix::fs::PermissionsExt;
        std::fs::metadata(p).unwrap().permissions().mode() & 0o777
    }

    #[test]
    fn run_directories_are_made_private() {
        let d = scratch("private");
        let nested = d.join("a/b");
        prepare_private_dir_as(&nested, current_uid(), false).unwrap();
        assert_eq!(mode(&d), 0o700);
        assert_eq!(mode(&nested), 0o700);
        // An existing directory of ours is accepted; the default one is tightened.
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&nested, std::fs::Permissions::from_mode(0o755)).unwrap();
        prepare_private_dir_as(&nested, current_uid(), false).unwrap();
        assert_eq!(
            mode(&nested),
            0o755,
            "a directory the user chose is left as it is"
        );
        prepare_private_dir_as(&nested, current_uid(), true).unwrap();
        assert_eq!(mode(&nested), 0o700);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn someone_elses_or_a_linked_run_directory_is_refused() {
        let d = scratch("foreign");
        prepare_private_dir_as(&d, current_uid(), false).unwrap();
        // Another uid's directory: as seen by a user it does not belong to.
        let e = prepare_private_dir_as(&d, current_uid().wrapping_add(1), true).unwrap_err();
        assert!(e.contains("belongs to uid"), "{e}");
        let link = d.with_extension("link");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&d, &link).unwrap();
        let e = prepare_private_dir_as(&link, current_uid(), true).unwrap_err();
        assert!(e.contains("symbolic link"), "{e}");
        let file = d.join("file");
        std::fs::write(&file, "").unwrap();
        let e = prepare_private_dir_as(&file, current_uid(), true).unwrap_err();
        assert!(e.contains("not a directory"), "{e}");
        std::fs::remove_file(&link).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn prefixes_name_their_owner() {
        let p = prefix_of(0xdead_beef_1234_5678, 4242);
        assert_eq!(p.len(), 20);
        assert_eq!(owner_of(&p), Some(4242));
        assert_eq!(owner_of("iox2_something_long_"), None);
        assert_eq!(owner_of("sse"), None);
    }
}
