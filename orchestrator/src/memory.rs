//! The up-front check of what a run will take. Memory is flat in the number of rounds (the
//! trace keeps about [`crate::stream::PLOT_POINTS`] rounds, fewer for a large network, and
//! the latest; every round's rows are streamed to disk as they are recorded:
//! [`crate::stream`]), so what grows with a run's length is its files: `simulate` and `run`
//! estimate them before the first round, say so when they take much of the disk, and refuse
//! a run whose files would not fit instead of failing hours in. The memory figure is checked
//! the same way.

use anyhow::Result;
use secest::sim::Scenario;
use secest::trace::ErrorTrace;
use std::path::Path;

/// Bytes of a `trajectory.csv` row and a `modes.csv` row, at most about (measured: 84 and
/// 106 for a million rounds of marginal-mode, whose errors are long numbers; rounded up), and
/// at least about (measured: 29.5 and 34.5 for the 20-node scenario of the memory bench,
/// whose converged errors are often exact zeros; rounded down).
const TRAJECTORY_ROW: u64 = 90;
const MODES_ROW: u64 = 115;
const TRAJECTORY_ROW_MIN: u64 = 28;
const MODES_ROW_MIN: u64 = 32;
/// Bytes of one number in `state.csv` and `estimates.csv` (`{:e}`, about 22, and a comma).
const NUMBER: u64 = 24;
/// Bytes the files written once take per link, per node and per node and mode, at most
/// about: `summary.json`'s per-link channel counts (one line each, `crate::json`: 90 bytes
/// at 20 rounds, 97 at 3,000, measured on a complete graph of 300 nodes; 148 when they were
/// indented over 8 lines), `links.csv`'s row (80 bytes at 20 rounds, 94 at 3,000: its three
/// rates in full precision) and `graph.dot`'s edge (12); its per-node and per-mode entries.
/// A dense graph's are what count: a complete graph of 3,000 nodes wrote 1.3 GB of
/// `summary.json` and 118 MB of `graph.dot` however few its rounds (now about 0.9 GB).
const LINK_FILES: u64 = 225;
const NODE_FILES: u64 = 220;
const NODE_MODE_FILES: u64 = 200;

/// What a run keeps in memory and writes to disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Need {
    pub rounds: u64,
    /// Trace bytes per kept round.
    pub per_round: u64,
    /// The trace's memory: its kept rounds.
    pub bytes: u64,
    /// Bytes of the rows written per round, at most and at least about.
    pub disk_per_round: u64,
    pub low_per_round: u64,
    /// The rounds that have rows (all of them but with `--rows-every`).
    pub written: u64,
    /// The files written once whatever the rounds (the summary's per-link counts, the
    /// graph), at most about: the most of a dense graph's; at least about half of it.
    pub files: u64,
    /// `--rows-every`: one round in this many has rows.
    pub rows_every: u64,
}

impl Need {
    pub fn of(sc: &Scenario, keep_estimates: bool) -> Self {
        let (nodes, n) = (sc.graph.len() as u64, sc.system.dim() as u64);
        let per_round =
            ErrorTrace::bytes_per_round(sc.graph.len(), sc.system.dim(), keep_estimates);
        let rounds = sc.rounds;
        let kept = rounds.min(rounds / crate::stream::kept_stride(sc, keep_estimates) + 2);
        let mut disk_per_round = nodes * TRAJECTORY_ROW + nodes * n * MODES_ROW;
        let low_per_round = nodes * TRAJECTORY_ROW_MIN + nodes * n * MODES_ROW_MIN;
        if keep_estimates {
            disk_per_round += (2 * n + 1) * NUMBER + nodes * (2 * n + 3) * NUMBER;
        }
        let files = (sc.graph.edge_count() as u64)
            .saturating_mul(LINK_FILES)
            .saturating_add(nodes * (NODE_FILES + n * NODE_MODE_FILES));
        Self {
            rounds,
            per_round,
            bytes: per_round.saturating_mul(kept),
            disk_per_round,
            low_per_round,
            written: rounds,
            files,
            rows_every: 1,
        }
    }

    /// Only `rows.rounds_written(rounds)` of the rounds have rows (`--rows-every`).
    pub fn with_rows(self, rows: crate::stream::RowOptions, rounds: u64) -> Self {
        Self {
            written: rows.rounds_written(rounds),
            rows_every: rows.every.max(1),
            ..self
        }
    }

    /// The bytes the run writes, at most about.
    pub fn disk(&self) -> u64 {
        self.disk_per_round
            .saturating_mul(self.written)
            .saturating_add(self.files)
    }

    /// The bytes the run writes, at least about.
    pub fn disk_low(&self) -> u64 {
        self.low_per_round
            .saturating_mul(self.written)
            .saturating_add(self.files / 2)
    }
}

/// `MemAvailable` of `/proc/meminfo`, in bytes, when it can be read.
pub fn available() -> Option<u64> {
    parse_available(&std::fs::read_to_string("/proc/meminfo").ok()?)
}

fn parse_available(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// The space free to this user on the file system that will hold `dir` (its nearest
/// existing ancestor), in bytes. The hidden `SECEST_DISK_AVAILABLE` (bytes) replaces it.
pub fn disk_available(dir: &Path) -> Option<u64> {
    if let Some(v) = std::env::var("SECEST_DISK_AVAILABLE")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        return Some(v);
    }
    let mut at = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    while !at.exists() {
        at = at.parent().filter(|p| !p.as_os_str().is_empty())?;
    }
    let c = std::ffi::CString::new(at.as_os_str().as_encoded_bytes()).ok()?;
    // SAFETY: an all-zero statvfs is a valid value; statvfs fills it from a valid C string.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: as above.
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return None;
    }
    // A file system of no blocks (/proc, /sys) stores nothing: not "0 B free" of a disk
    // (creating the directory then says what is wrong).
    if st.f_blocks == 0 {
        return None;
    }
    (st.f_bavail as u64).checked_mul(st.f_frsize as u64)
}

/// Bytes as a person reads them.
pub fn human(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = bytes as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{bytes} B")
    } else {
        format!("{v:.1} {}", UNITS[u])
    }
}

/// What to do about a need, given what is available.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    Fine,
    /// A large share of the machine: say so before the run.
    Warn(String),
    /// Would not fit: refuse.
    Refuse(String),
}

/// A run may use up to 3/4 of the available memory; above 1/4 (or 1 GiB) it is told. Its
/// files are estimated between `disk_low` and `disk` (row lengths vary with the numbers): a
/// run is refused only when even the low estimate exceeds 9/10 of the free space, and told
/// when the high one exceeds 1/4 of it (or 10 GiB).
pub fn judge(need: Need, memory: Option<u64>, disk: Option<u64>) -> Verdict {
    let mem_what = format!(
        "the run keeps about {} in memory ({} for each of its kept rounds)",
        human(need.bytes),
        human(need.per_round)
    );
    let disk_what = if need.files > need.disk() / 2 {
        format!(
            "the run writes {} to {}, most of it the graph's {} of per-link counts and edges (summary.json, links.csv, graph.dot), whatever the rounds",
            human(need.disk_low()),
            human(need.disk()),
            human(need.files)
        )
    } else {
        format!(
            "{} rounds write {} to {} of rows (--rounds sets the length)",
            need.rounds,
            human(need.disk_low()),
            human(need.disk())
        )
    };
    let mut warn = Vec::new();
    match memory {
        Some(avail) if need.bytes > avail / 4 * 3 => {
            return Verdict::Refuse(format!(
                "{mem_what}, and this machine has {} available",
                human(avail)
            ))
        }
        Some(avail) if need.bytes > avail / 4 || need.bytes > 1 << 30 => {
            warn.push(format!("{mem_what}; {} available", human(avail)))
        }
        None if need.bytes > 1 << 30 => warn.push(mem_what),
        _ => {}
    }
    match disk {
        Some(free) if need.disk_low() > free / 10 * 9 => {
            if need.files / 2 > free / 10 * 9 {
                return Verdict::Refuse(format!(
                    "{disk_what}, and the output directory's file system has {} free: use another --out",
                    human(free)
                ));
            }
            let fit = ((free / 10 * 9 - need.files / 2) / need.disk_per_round.max(1))
                .saturating_mul(need.rows_every);
            return Verdict::Refuse(format!(
                "{disk_what}, and the output directory's file system has {} free: use at most {fit} rounds, rows for fewer of them (--rows-every), or another --out",
                human(free)
            ));
        }
        Some(free) if need.disk() > free / 4 || need.disk() > 10 << 30 => {
            warn.push(format!("{disk_what}; {} free", human(free)))
        }
        None if need.disk() > 10 << 30 => warn.push(disk_what),
        _ => {}
    }
    if warn.is_empty() {
        Verdict::Fine
    } else {
        Verdict::Warn(warn.join("; "))
    }
}

/// The check before `simulate` or `run` writes into `out`: an error when the run would not
/// fit, a note on stderr when it takes much of the machine.
pub fn preflight(sc: &Scenario, rows: crate::stream::RowOptions, out: &Path) -> Result<()> {
    match judge(
        Need::of(sc, rows.keep_estimates).with_rows(rows, sc.rounds),
        available(),
        disk_available(out),
    ) {
        Verdict::Fine => Ok(()),
        Verdict::Warn(w) => {
            eprintln!("note: {w}");
            Ok(())
        }
        Verdict::Refuse(r) => anyhow::bail!("{r}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn need(per_round: u64, disk_per_round: u64, rounds: u64) -> Need {
        Need {
            rounds,
            per_round,
            bytes: per_round * 1000,
            disk_per_round,
            low_per_round: disk_per_round / 3,
            written: rounds,
            files: 0,
            rows_every: 1,
        }
    }

    #[test]
    fn reads_meminfo() {
        let text = "MemTotal:       24000000 kB\nMemFree: 1 kB\nMemAvailable:   2048 kB\n";
        assert_eq!(parse_available(text), Some(2048 * 1024));
        assert_eq!(parse_available("MemTotal: 1 kB\n"), None);
        assert_eq!(parse_available("MemAvailable: lots kB\n"), None);
    }

    #[test]
    fn the_disk_is_measured_where_the_outputs_will_be() {
        let free = disk_available(Path::new("/tmp/no/such/dir/yet")).expect("statvfs of /tmp");
        assert!(free > 0);
    }

    #[test]
    fn small_runs_pass_large_ones_are_told_and_impossible_ones_refused() {
        let gib = 1u64 << 30;
        let (m, d) = (Some(16 * gib), Some(100 * gib));
        assert_eq!(judge(need(120, 1000, 10_000), m, d), Verdict::Fine);
        // 30 GB of rows: a quarter of the disk is told.
        assert!(matches!(
            judge(need(120, 1000, 30_000_000), m, d),
            Verdict::Warn(_)
        ));
        // 200 GB at most, 67 GB at least, on 100 GiB: told, not refused.
        assert!(matches!(
            judge(need(120, 1000, 200_000_000), m, d),
            Verdict::Warn(_)
        ));
        let Verdict::Refuse(r) = judge(need(120, 1000, 400_000_000), m, d) else {
            panic!("133 GB of rows at least on 100 GiB")
        };
        assert!(r.contains("use at most 96636764 rounds"), "{r}");
        // Memory: 1000 kept rounds of 10 MB a round.
        assert!(matches!(
            judge(need(10_000_000, 1, 10), Some(12 * gib), d),
            Verdict::Refuse(_)
        ));
        assert!(matches!(
            judge(need(2_000_000, 1, 10), Some(12 * gib), d),
            Verdict::Warn(_)
        ));
        assert_eq!(judge(need(120, 1000, 10_000), None, None), Verdict::Fine);
    }

    #[test]
    fn bytes_for_people() {
        assert_eq!(human(512), "512 B");
        assert_eq!(human(1536), "1.5 KiB");
        assert_eq!(human(3 << 30), "3.0 GiB");
    }
}
