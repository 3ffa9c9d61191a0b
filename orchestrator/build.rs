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
    // A new commit or checkout changes HEAD (or what it points to).
    for p in ["../.git/HEAD", "../.git/index"] {
        if std::path::Path::new(p).exists() {
            println!("cargo:rerun-if-changed={p}");
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
