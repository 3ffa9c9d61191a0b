//! Records the git commit the binary is built from (when built from a git checkout), so
//! `--version` and every output can say exactly which tool produced them.

use std::process::Command;

fn main() {
    let commit = Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    let dirty = Command::new("git")
        .args(["status", "--porcelain", "--untracked-files=no"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .is_some_and(|o| !o.stdout.is_empty());
    let version = env!("CARGO_PKG_VERSION");
    let long = match (commit.is_empty(), dirty) {
        (true, _) => version.to_string(),
        (false, false) => format!("{version} ({commit})"),
        (false, true) => format!("{version} ({commit}, modified)"),
    };
    println!("cargo:rustc-env=SECEST_VERSION={long}");
    // Rerun when the answer can change: a checkout moves HEAD, a commit moves the branch HEAD
    // points at (a loose ref or packed-refs), staging rewrites the index, and editing any
    // tracked file of the workspace changes "modified" (cargo scans a directory for changes;
    // a build that changes nothing else reruns these two git commands only).
    let git = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| String::from_utf8(o.stdout).ok())
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
    };
    let mut watched: Vec<String> = ["HEAD", "index", "packed-refs"]
        .iter()
        .filter_map(|p| git(&["rev-parse", "--path-format=absolute", "--git-path", p]))
        .collect();
    if let Some(branch) = git(&["symbolic-ref", "-q", "HEAD"]) {
        watched.extend(git(&[
            "rev-parse",
            "--path-format=absolute",
            "--git-path",
            &branch,
        ]));
    }
    if let Some(top) = git(&["rev-parse", "--show-toplevel"]) {
        let top = std::path::Path::new(&top);
        for member in [
            "Cargo.toml",
            "Cargo.lock",
            "secest",
            "scenario",
            "ipc",
            "node",
            "plant",
            "orchestrator/src",
            "orchestrator/Cargo.toml",
            "tests",
            "examples",
            "agent",
            "configs",
        ] {
            watched.push(top.join(member).to_string_lossy().into_owned());
        }
    }
    for p in watched {
        if std::path::Path::new(&p).exists() {
            println!("cargo:rerun-if-changed={p}");
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
