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

/// Where runs live: `$SECEST_RUN_DIR`, else `/dev/shm/secest-runs` when `/dev/shm` exists
/// (a tmpfs: iceoryx2 creates a few hundred files per run, which on a disk file system such
/// as ext4 takes about a second), else `/tmp/secest-runs`.
pub fn base_dir() -> PathBuf {
    base_dir_from(
        std::env::var_os("SECEST_RUN_DIR"),
        FsPath::new("/dev/shm").is_dir(),
    )
}

/// [`base_dir`] for a given value of `SECEST_RUN_DIR`, and whether `/dev/shm` exists. Set
/// but empty counts as unset: an empty path would put the run in the current directory.
fn base_dir_from(var: Option<std::ffi::OsString>, shm: bool) -> PathBuf {
    let default = if shm {
        "/dev/shm/secest-runs"
    } else {
        "/tmp/secest-runs"
    };
    var.filter(|v| !v.is_empty())
        .map_or_else(|| PathBuf::from(default), PathBuf::from)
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

/// Removes the resources of the run's dead processes (after a `kill -9`), so the live ones
/// stop delivering to them; returns how many were removed.
pub fn remove_dead_nodes(cfg: &Config) -> usize {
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
    let mut removed = Removed::default();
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
            PathBuf::from("/dev/shm/secest-runs"),
            PathBuf::from("/tmp/secest-runs"),
        );
        assert_eq!(base_dir_from(None, true), shm);
        assert_eq!(base_dir_from(Some("".into()), true), shm);
        assert_eq!(base_dir_from(None, false), tmp);
        assert_eq!(base_dir_from(Some("".into()), false), tmp);
        assert_eq!(base_dir_from(Some("/r".into()), true), PathBuf::from("/r"));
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
