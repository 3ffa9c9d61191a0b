//! The up-front memory check. `simulate` and `run` record every round's errors in memory
//! (`secest::trace::ErrorTrace`) until the outputs are written, so a run's memory grows with
//! its length: the check says how much the chosen rounds will take before the first round,
//! warns when it is a large share of the machine, and refuses a run that would not fit
//! instead of letting the kernel kill it hours in.

use anyhow::Result;
use secest::sim::Scenario;
use secest::trace::ErrorTrace;

/// What recording a scenario's rounds keeps in memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Need {
    pub rounds: u64,
    pub per_round: u64,
    pub bytes: u64,
}

impl Need {
    pub fn of(sc: &Scenario, keep_estimates: bool) -> Self {
        let per_round =
            ErrorTrace::bytes_per_round(sc.graph.len(), sc.system.dim(), keep_estimates);
        let rounds = sc.rounds;
        Self {
            rounds,
            per_round,
            bytes: per_round.saturating_mul(rounds),
        }
    }
}

/// `MemAvailable` of `/proc/meminfo`, in bytes, when it can be read. The hidden
/// `SECEST_MEM_AVAILABLE` (bytes) replaces it, so that a test can play a small machine.
pub fn available() -> Option<u64> {
    if let Some(v) = std::env::var("SECEST_MEM_AVAILABLE")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        return Some(v);
    }
    parse_available(&std::fs::read_to_string("/proc/meminfo").ok()?)
}

fn parse_available(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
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

/// What to do about a need, given the memory available.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    Fine,
    /// A large share of the machine: say so before the run.
    Warn(String),
    /// Would not fit: refuse.
    Refuse(String),
}

/// A run may use up to 3/4 of the available memory; above 1/4 (or 1 GiB) it is told.
pub fn judge(need: Need, available: Option<u64>) -> Verdict {
    let what = format!(
        "recording {} rounds keeps about {} in memory ({} a round) until the outputs are written",
        need.rounds,
        human(need.bytes),
        human(need.per_round)
    );
    match available {
        Some(avail) if need.bytes > avail / 4 * 3 => {
            let fit = (avail / 4 * 3) / need.per_round.max(1);
            Verdict::Refuse(format!(
                "{what}, and this machine has {} available: use at most {} rounds (--rounds), or fewer nodes",
                human(avail),
                fit
            ))
        }
        Some(avail) if need.bytes > avail / 4 || need.bytes > 1 << 30 => Verdict::Warn(format!(
            "{what}; this machine has {} available",
            human(avail)
        )),
        None if need.bytes > 1 << 30 => Verdict::Warn(what),
        _ => Verdict::Fine,
    }
}

/// The check before `simulate` or `run`: an error when the run would not fit, a note on
/// stderr when it takes much of the machine.
pub fn preflight(sc: &Scenario, keep_estimates: bool) -> Result<()> {
    match judge(Need::of(sc, keep_estimates), available()) {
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

    fn need(per_round: u64, rounds: u64) -> Need {
        Need {
            rounds,
            per_round,
            bytes: per_round * rounds,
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
    fn small_runs_pass_large_ones_are_told_and_impossible_ones_refused() {
        let gib = 1u64 << 30;
        assert_eq!(judge(need(120, 10_000), Some(16 * gib)), Verdict::Fine);
        assert!(matches!(
            judge(need(120, 50_000_000), Some(16 * gib)),
            Verdict::Warn(_)
        ));
        assert!(matches!(
            judge(need(1000, 5_000_000), Some(16 * gib)),
            Verdict::Warn(_)
        ));
        let Verdict::Refuse(r) = judge(need(1000, 20_000_000), Some(16 * gib)) else {
            panic!("20 GB on 16 GiB")
        };
        // The advice fits: 3/4 of 16 GiB at 1000 B a round.
        assert!(r.contains("use at most 12884901 rounds"), "{r}");
        assert!(r.contains("18.6 GiB"), "{r}");
        assert_eq!(judge(need(120, 10_000), None), Verdict::Fine);
        assert!(matches!(
            judge(need(1000, 5_000_000), None),
            Verdict::Warn(_)
        ));
    }

    #[test]
    fn bytes_for_people() {
        assert_eq!(human(512), "512 B");
        assert_eq!(human(1536), "1.5 KiB");
        assert_eq!(human(3 << 30), "3.0 GiB");
    }
}
