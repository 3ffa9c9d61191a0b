//! Output directories: a command never mixes its results with another scenario's, so no
//! stale file is ever shown as this run's.
//!
//! A results directory records what it holds: `scenario.toml` (the scenario text) beside
//! `summary.json` (a `simulate`/`run`), `sweep.csv` (a `sweep`) or `pbar-table.csv`
//! (`figure pbar`). A command refuses a directory that holds results of another kind or of
//! another scenario unless given `--force`, which first removes every file of the names the
//! tool writes (and nothing else; the refusal lists them). A `simulate`/`run` into its own earlier directory replaces all of its
//! files; a `sweep` into its own directory resumes. A directory without results of the tool
//! but with files of the names it writes (the user's own `index.html`) is refused too, unless
//! it has the `scenario.toml` a claim writes first (the leftovers of a run killed early).

use anyhow::{bail, Context, Result};
use std::path::Path;

/// What a command writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Run,
    Sweep,
    /// One shard of a sweep (`sweep --shard`).
    Shard,
    Figure,
}

impl Kind {
    fn marker(self) -> &'static str {
        match self {
            Kind::Run => "summary.json",
            Kind::Sweep => "sweep.csv",
            Kind::Shard => "shard.json",
            Kind::Figure => "pbar-table.csv",
        }
    }
    fn describe(self) -> &'static str {
        match self {
            Kind::Run => "a run (summary.json)",
            Kind::Sweep => "a sweep (sweep.csv)",
            Kind::Shard => "a shard of a sweep (shard.json)",
            Kind::Figure => "a figure (pbar-table.csv)",
        }
    }
}

/// Files and prefixes the tool writes into an output directory.
const OURS: &[&str] = &[
    "summary.json",
    "scenario.toml",
    "trajectory.csv",
    "modes.csv",
    "links.csv",
    "network-links.csv",
    "state.csv",
    "estimates.csv",
    "errors.svg",
    "errors.png",
    "check.txt",
    "graph.dot",
    "graph.svg",
    "index.html",
    "sweep.csv",
    "sweep.csv.tmp",
    "mss.csv",
    "mss.csv.tmp",
    "mse.csv",
    "mse.csv.tmp",
    "pbar.svg",
    "pbar.png",
    "pbar-table.csv",
    "shard.json",
    "shard.json.tmp",
    "samples.jsonl",
];
/// The tool's per-mode files, `PREFIX<mode>.EXT`, and their extensions.
const PER_MODE: &[(&str, &[&str])] = &[
    ("medag-mode-", &["dot", "svg"]),
    ("theorem1-mode-", &["svg", "png"]),
];
/// The sweep's figures, `STEM.svg` and `STEM.png`.
const SWEEP_FIGURES: &[&str] = &["sweep", "sweep-growth", "sweep-mse", "sweep-mse-ratio"];

/// Whether `name` is a file the tool writes: exactly those names, so that a user's
/// `sweep-notes.txt` or `medag-mode-7-old.dot` beside the results is never taken for one
/// (a prefix match removed them with `--force`, and in a rerun without asking).
fn ours(name: &str) -> bool {
    if OURS.contains(&name) {
        return true;
    }
    let Some((stem, ext)) = name.rsplit_once('.') else {
        return false;
    };
    if SWEEP_FIGURES.contains(&stem) {
        return ext == "svg" || ext == "png";
    }
    PER_MODE.iter().any(|(prefix, exts)| {
        stem.strip_prefix(prefix).is_some_and(|j| {
            !j.is_empty() && j.bytes().all(|b| b.is_ascii_digit()) && exts.contains(&ext)
        })
    })
}

/// The files of `dir` of the names the tool writes, sorted: what [`clear`] removes.
fn ours_in(dir: &Path) -> Result<Vec<String>> {
    let mut names = Vec::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let e = e?;
        let name = e.file_name().to_string_lossy().into_owned();
        if e.file_type()?.is_file() && ours(&name) {
            names.push(name);
        }
    }
    names.sort();
    Ok(names)
}

fn clear(dir: &Path) -> Result<()> {
    for name in ours_in(dir)? {
        let path = dir.join(&name);
        std::fs::remove_file(&path).with_context(|| format!("removing {}", path.display()))?;
    }
    Ok(())
}

/// The most file names a refusal lists (then how many more).
const NAMES_SHOWN: usize = 24;

/// What `--force` would remove from `dir`, for a refusal: every file (up to
/// [`NAMES_SHOWN`], then how many more), so that none is a surprise (a user's `state.csv`
/// beside another run's summary went without a word).
fn what_force_removes(names: &[String]) -> String {
    let list = if names.len() <= NAMES_SHOWN {
        names.join(", ")
    } else {
        format!(
            "{}, and {} more",
            names[..NAMES_SHOWN].join(", "),
            names.len() - NAMES_SHOWN
        )
    };
    match names.len() {
        0 => "--force to write there".into(),
        1 => format!("--force, which first removes its file of a name the tool writes ({list}) and nothing else"),
        n => format!("--force, which first removes its {n} files of the names the tool writes ({list}) and nothing else"),
    }
}

/// What results `dir` holds, if any (by the file each kind of results is marked by).
pub fn held(dir: &Path) -> Option<Kind> {
    [Kind::Sweep, Kind::Shard, Kind::Run, Kind::Figure]
        .into_iter()
        .find(|k| dir.join(k.marker()).exists())
}

/// `report DIR`: DIR must hold results of this tool, or the page would be empty.
pub fn check_report_dir(dir: &Path) -> Result<()> {
    if !dir.is_dir() {
        bail!("{}: no such directory", dir.display());
    }
    if held(dir).is_none() {
        bail!(
            "{} holds no results of this tool (none of summary.json, sweep.csv, shard.json, \
             pbar-table.csv): nothing to report",
            dir.display()
        );
    }
    // A damaged summary would give a page without its verdict, or one that says "no" of
    // a run that converged.
    let summary = dir.join("summary.json");
    if summary.exists() {
        let text = std::fs::read_to_string(&summary)
            .with_context(|| format!("reading {}", summary.display()))?;
        // (Without the channel's per-link counts, which the page does not read: 40 % of a
        // 10,000-node run's file.)
        let v = match crate::report::read_page_summary(&text) {
            Ok(v) => v,
            // Not an object (or not JSON): what is wrong, below.
            Err(_) => serde_json::from_str(&text)
                .with_context(|| format!("{}: not valid JSON", summary.display()))?,
        };
        let fields = ["scenario", "converged", "rounds", "per_node"];
        if let Some(missing) = fields.iter().find(|f| v.get(**f).is_none()) {
            bail!(
                "{}: not a summary of this tool (no `{missing}`): nothing to report from it",
                summary.display()
            );
        }
        // An edited one (`"rounds": -1`) gave a page of it as it was.
        if let Some(why) = crate::report::summary_problem(&v) {
            bail!(
                "{}: {why} (damaged or edited; this tool never writes that): nothing to report from it; run it again",
                summary.display()
            );
        }
    }
    // An empty or truncated sweep.csv gave a page of the old figures and no table, exit 0.
    let sweep = dir.join("sweep.csv");
    if sweep.exists() {
        let text = std::fs::read_to_string(&sweep)
            .with_context(|| format!("reading {}", sweep.display()))?;
        let mut lines = text.lines();
        let header_ok = lines.next().is_some_and(|h| h.starts_with("point,"));
        if !header_ok || lines.next().is_none() {
            bail!(
                "{}: {} (not a sweep of this tool's, or damaged): nothing to report from it; run the sweep again",
                sweep.display(),
                if header_ok { "a header and no row" } else { "no sweep.csv header" }
            );
        }
    }
    Ok(())
}

/// `check --graph-out DIR`: the graphs of scenario `text` may go beside results of the same
/// scenario (they are the same graphs), never into another scenario's.
pub fn check_graph_dir(dir: &Path, text: &str) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        bail!(
            "--graph-out {}: that is a file, not a directory",
            dir.display()
        );
    }
    if let Some(h) = held(dir) {
        let old = std::fs::read_to_string(dir.join("scenario.toml")).ok();
        if old.as_deref() != Some(text) {
            bail!(
                "--graph-out {}: it holds {} of another scenario, whose graph.dot and MEDAG files these would replace: use another directory",
                dir.display(),
                h.describe()
            );
        }
    }
    Ok(())
}

/// Holds an exclusive lock on `dir` until this process ends (`flock` on the directory
/// itself: no file is added, and the kernel drops it when the process dies): two commands
/// writing into one directory at once mixed their files (one run's summary beside another's
/// trajectory), both exiting 0. Taken before anything in it is read or removed; a process
/// that holds it already (a second claim of the same directory) goes on.
fn lock(dir: &Path) -> Result<()> {
    use std::os::fd::AsRawFd;
    static HELD: std::sync::Mutex<Vec<(std::path::PathBuf, std::fs::File)>> =
        std::sync::Mutex::new(Vec::new());
    let path = dir
        .canonicalize()
        .with_context(|| format!("resolving {}", dir.display()))?;
    let mut held = HELD
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if held.iter().any(|(p, _)| *p == path) {
        return Ok(());
    }
    let f = std::fs::File::open(&path).with_context(|| format!("opening {}", dir.display()))?;
    // SAFETY: flock on a descriptor this function owns; it changes no memory.
    if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let e = std::io::Error::last_os_error();
        if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
            bail!(
                "--out {}: another orchestrator is writing into it now; wait for it to end, or use another --out",
                dir.display()
            );
        }
        return Err(e).with_context(|| format!("locking {}", dir.display()));
    }
    held.push((path, f));
    Ok(())
}

/// Makes `dir` ready for `kind`'s results of the scenario `text` (none for a figure).
pub fn claim(dir: &Path, text: Option<&str>, kind: Kind, force: bool) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        bail!(
            "--out {}: that is a file; --out names the directory the results go into",
            dir.display()
        );
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    lock(dir)?;
    let held = held(dir);
    let old_text = std::fs::read_to_string(dir.join("scenario.toml")).ok();
    // Files of the names the tool writes, in a directory the tool never claimed (no
    // scenario.toml, which a claim writes first): the user's own (an index.html, a
    // check.txt), which a run would replace. With a scenario.toml and no results they are
    // the leftovers of a run killed before its summary, the tool's.
    let tools_names = ours_in(dir)?;
    let conflict = match held {
        None => (old_text.is_none() && !tools_names.is_empty())
            .then(|| "holds no results of the tool but files of the names it writes".to_string()),
        Some(h) if h != kind => Some(format!("holds {}", h.describe())),
        Some(_) if kind == Kind::Figure => None,
        Some(h) => match (old_text.as_deref(), text) {
            (Some(a), Some(b)) if a == b => None,
            (Some(_), _) => Some(format!(
                "holds {} of another scenario (its scenario.toml differs)",
                h.describe()
            )),
            (None, _) => Some(format!(
                "holds {} without the scenario.toml that says which scenario it is",
                h.describe()
            )),
        },
    };
    match (conflict, force) {
        (Some(why), false) => bail!(
            "{} {why}: use another --out, or {}",
            dir.display(),
            what_force_removes(&tools_names)
        ),
        (Some(_), true) => clear(dir)?,
        // A run replaces all its files (an earlier --estimates must not linger).
        (None, _) if kind == Kind::Run => clear(dir)?,
        (None, _) => {}
    }
    if let Some(t) = text {
        std::fs::write(dir.join("scenario.toml"), t)
            .with_context(|| format!("writing {}", dir.join("scenario.toml").display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::ours;

    /// Every file a run writes is the tool's, and names that only look like them are not
    /// (a prefix match took a user's `sweep-notes.txt`).
    #[test]
    fn the_tools_files_are_ours_and_look_alikes_are_not() {
        let dir = std::env::temp_dir().join(format!("secest-ours-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let loaded = scenario::parse(scenario::embedded("quickstart").unwrap(), "q").unwrap();
        let rows = crate::stream::RowOptions {
            keep_estimates: true,
            every: 1,
        };
        let result = crate::summary::simulate(&loaded, rows, 1, &dir).unwrap();
        let written = result.write(&dir).unwrap();
        assert!(written.len() > 10, "{written:?}");
        for path in &written {
            let name = path.file_name().unwrap().to_string_lossy();
            assert!(ours(&name), "{name} is written by the tool");
        }
        for name in [
            "sweep.csv",
            "sweep.svg",
            "sweep-growth.png",
            "sweep-mse-ratio.svg",
            "mss.csv.tmp",
            "medag-mode-12.svg",
            "theorem1-mode-3.png",
        ] {
            assert!(ours(name), "{name}");
        }
        for name in [
            "sweep-notes.txt",
            "sweep.txt",
            "sweepy.csv",
            "medag-mode-.dot",
            "medag-mode-7-old.dot",
            "medag-mode-7.png",
            "theorem1-mode-x.svg",
            "errors.pdf",
            "notes",
        ] {
            assert!(!ours(name), "{name}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
