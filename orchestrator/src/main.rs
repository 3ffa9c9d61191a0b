//! `orchestrator`: the researcher's entry point.
//!
//! - `simulate [CONFIG] --out DIR`: runs a scenario in-process, writes `summary.json` and
//!   `trajectory.csv`, prints a short summary;
//! - `run [CONFIG] --out DIR`: the same as real processes over iceoryx2 (same summary,
//!   `mode: "processes"`, and the same `trace_digest`);
//! - `check [CONFIG] [--json]`: the design-phase analysis and the verdict on the chosen
//!   algorithm's guarantee (exit 0 when it holds, 1 when it does not);
//! - `configs`: lists the embedded scenarios.
//!
//! CONFIG is a path to a TOML scenario, or the name of an embedded one (`configs/NAME.toml`);
//! without it, the embedded `quickstart`. Exit status 2 means the input was wrong.

// The doc comments of the CLI types are clap's help texts, written for a terminal: TOML
// paths like `adversary[0]` in them are not links.
#![allow(rustdoc::broken_intra_doc_links)]

mod check;
mod experiment;
mod json;
mod load;
mod memory;
mod outdir;
mod plot;
mod report;
mod run;
mod stream;
mod summary;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "orchestrator",
    version = env!("SECEST_VERSION"),
    about = "Secure distributed state estimation experiments (Mitra & Sundaram)"
)]
#[command(after_help = "\
Exit status:
  0    success (check: every condition of the guarantee holds)
  1    check: a condition fails; sweep: some points failed; simulate/run with
       --require-convergence: the run did not converge
  2    bad input (scenario, options, hosts file, an agent not reachable or refusing
       the link, an output directory holding other results)
  3    run: the run ended early (the plant died, a host's agent was lost, or no
       progress for --stall-timeout)
  4    an output could not be written for lack of space (a full disk or quota)
  130  interrupted (Ctrl-C); what was finished is written")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Clone)]
struct Overrides {
    /// Override the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Override the scenario's number of rounds.
    #[arg(long)]
    rounds: Option<u64>,
    /// Also write state.csv (the true state x and z = V x, every round) and estimates.csv
    /// (every node's xhat_i and zhat_i, every round), for analysis in other tools.
    #[arg(long)]
    estimates: bool,
    /// Write into --out even if it holds another scenario's or another command's results
    /// (the tool's files there are removed first).
    #[arg(long)]
    force: bool,
    /// Edit the scenario before running: KEY is a TOML path as in `sweep --vary`
    /// (channel.p, f, "adversary[0].strategy", ...), VALUE one TOML value. Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = load::parse_set)]
    set: Vec<(String, String)>,
    /// Exit with status 1 when the run does not converge (for scripts).
    #[arg(long)]
    require_convergence: bool,
    /// Write the rows of trajectory.csv and modes.csv (and with --estimates state.csv and
    /// estimates.csv) for every K-th round only, from round 0, and for the last round. The
    /// summary, the verdict and the plots still see every round. For large networks and long
    /// runs, where formatting the rows takes most of the time.
    #[arg(long, value_name = "K", default_value_t = 1,
          value_parser = clap::value_parser!(u64).range(1..))]
    rows_every: u64,
}

#[derive(Subcommand)]
enum FigureKind {
    /// rho^2 pbar against p for several m, with the rho^2 pbar = 1 line, and the table of the
    /// largest tolerable p per m.
    Pbar {
        /// The spectral radius rho of A (the paper's figure: 2).
        #[arg(long, default_value_t = 2.0)]
        rho: f64,
        /// The adversary bound f (the paper's figure: 3).
        #[arg(long, default_value_t = 3)]
        f: u64,
        /// The robustness multipliers m, one curve each (strong (m f + 1)-robustness).
        #[arg(long, value_delimiter = ',', default_value = "3,4,5,6,8")]
        m: Vec<u64>,
        /// A sweep.csv over channel.p (erasure algorithm) to draw beside the bound.
        #[arg(long)]
        sweep: Option<PathBuf>,
        /// Output directory: pbar.svg/png, pbar-table.csv, index.html.
        #[arg(long)]
        out: PathBuf,
        /// Write into --out even if it holds a run's or a sweep's results (the tool's files
        /// there are removed first).
        #[arg(long)]
        force: bool,
    },
}

#[derive(Subcommand)]
enum SweepAction {
    /// Combine the shards 1/N..N/N of one sweep (their directories) into one sweep.
    Merge {
        /// The shard directories, every one of 1/N..N/N once.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory of the merged sweep.
        #[arg(long)]
        out: PathBuf,
        /// Write into --out even if it holds other results.
        #[arg(long)]
        force: bool,
        /// Accepted as `sweep -q` is: a merge prints only the files written anyway.
        #[arg(short, long)]
        quiet: bool,
    },
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario in-process (deterministic) and write summary.json and trajectory.csv.
    Simulate {
        /// Scenario file, or the name of an embedded scenario; default: quickstart.
        config: Option<String>,
        /// Output directory (created if missing).
        #[arg(long, default_value = "out")]
        out: PathBuf,
        #[command(flatten)]
        overrides: Overrides,
        /// Threads for a round's node steps (default: all cores from 10,000 nodes up, one
        /// below, where handing a round to other threads costs more than it saves:
        /// BENCHMARKS.md, "The network-wide engine"); 0 means all cores; any number gives
        /// the same bits.
        #[arg(long)]
        threads: Option<usize>,
        /// Print only the output paths.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Run a scenario as real processes (plant, one per node) over iceoryx2 shared memory.
    Run {
        /// Scenario file, or the name of an embedded scenario; default: quickstart.
        config: Option<String>,
        /// Output directory (created if missing).
        #[arg(long, default_value = "out")]
        out: PathBuf,
        #[command(flatten)]
        overrides: Overrides,
        /// Rounds the plant may run ahead of the slowest node (bounds every buffer).
        #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(1..=4096))]
        window: u64,
        /// Fault injection (N:R): node N runs rounds 0..R and kills itself (kill -9), silent
        /// from round R on; `plant:R`: the plant is killed once round R - 1 is recorded, and
        /// the run ends after R rounds.
        #[arg(long, value_name = "N:R", value_parser = parse_kill)]
        kill_at: Option<(run::Victim, u64)>,
        /// Also start a process that sends frames in node N's name (they must be rejected).
        #[arg(long, value_name = "N")]
        forge_as: Option<usize>,
        /// Write the number of recorded rounds to this file every 50 rounds.
        #[arg(long, value_name = "FILE")]
        status: Option<PathBuf>,
        /// Give up when no round completes for this many seconds (at least 1).
        #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..))]
        stall_timeout: u64,
        /// Place the plant and the nodes on several hosts (a TOML file: docs/runtime.md,
        /// "Several hosts"): iceoryx2 within a host, Zenoh across hosts.
        #[arg(long, value_name = "HOSTS.toml")]
        hosts: Option<PathBuf>,
        /// How rounds are paced: `lockstep` (a node waits for every live in-neighbour's
        /// frame; `simulate`'s bits) or `deadline` (rounds close on the clock every
        /// `--period` ms; late frames are delayed messages within `--window` rounds, the rest
        /// erasures: docs/runtime.md, "Deadline timing").
        #[arg(long, value_enum, default_value_t = TimingArg::Lockstep)]
        timing: TimingArg,
        /// The round period of `--timing deadline`, in milliseconds (at least 0.1).
        #[arg(long, value_name = "MS", value_parser = parse_period)]
        period: Option<f64>,
        /// With `--timing deadline`: compromised node NODE also misbehaves at the transport
        /// level, KIND one of `silent` (alive, sends nothing), `flood:C` (every frame C
        /// times), `replay:A` (also its own frame of A rounds ago), `late:R` (every frame R
        /// rounds late). Repeatable, once per node.
        #[arg(long, value_name = "NODE:KIND", value_parser = parse_transport_fault)]
        transport_adversary: Vec<(usize, secest_ipc::protocol::TransportFault)>,
        /// Print only the output paths (and no progress bar).
        #[arg(long, short)]
        quiet: bool,
    },
    /// Design-phase analysis; exit 0 when every condition of the algorithm's guarantee holds.
    Check {
        /// Scenario file, or the name of an embedded scenario; default: quickstart.
        config: Option<String>,
        /// Edit the scenario first: KEY is a TOML path as in `sweep --vary`, VALUE one TOML
        /// value. Repeatable.
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = load::parse_set)]
        set: Vec<(String, String)>,
        /// Print the analysis as JSON.
        #[arg(long)]
        json: bool,
        /// Also write the communication graph and every MEDAG as Graphviz DOT (and SVG when
        /// `dot` is installed) into this directory.
        #[arg(long, value_name = "DIR")]
        graph_out: Option<PathBuf>,
    },
    /// List the embedded scenarios with their descriptions, or print one (to start a
    /// scenario of your own from).
    Configs {
        /// The embedded scenario to print.
        name: Option<String>,
    },
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell) to stdout.
    Completions { shell: clap_complete::Shell },
    /// Monte Carlo sweep over a grid of scenario values, on all cores; resumes. `sweep
    /// merge DIR... --out OUT` makes one sweep of the shards written with --shard.
    #[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
    Sweep {
        #[command(subcommand)]
        action: Option<SweepAction>,
        /// Scenario file, or the name of an embedded scenario.
        #[arg(required = true)]
        config: Option<String>,
        /// KEY=V1,V2,...: a scenario field as a TOML path (channel.p, algorithm.m, f,
        /// channel.T, "adversary[0].strategy", ...) and its values, TOML, split at the commas
        /// outside brackets, braces and quotes. Repeat for a grid.
        #[arg(long = "vary", value_name = "KEY=V1,V2,...", value_parser = experiment::parse_vary, required = true)]
        vary: Vec<experiment::Vary>,
        /// Edit the scenario before the grid is laid over it, as `simulate --set` (KEY a TOML
        /// path, VALUE one TOML value); the edited text is the sweep's scenario.toml.
        /// Repeatable.
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = load::parse_set)]
        set: Vec<(String, String)>,
        /// Seeds per grid point (the scenario's seed, +1, +2, ...). A mean-square verdict
        /// needs at least 30; the heavy tail of E|e|^2 on lossy channels often needs
        /// thousands (the verdict says "too few seeds" rather than guess).
        #[arg(long, default_value_t = 100)]
        seeds: u64,
        /// Rounds at which to report the mean-square error (default: K/4, K/2, K-1).
        #[arg(long, value_delimiter = ',')]
        at: Vec<u64>,
        /// Rounds FIRST..LAST (inclusive) over which the growth factor of the mean-square
        /// error is fitted; default: from round 1 as far as the seeds support (the heavy tail
        /// of E|e|^2 needs more seeds for longer horizons).
        #[arg(long, value_name = "FIRST..LAST", value_parser = experiment::parse_rounds)]
        mss_rounds: Option<(u64, u64)>,
        /// Output directory: sweep.csv, mss.csv, mse.csv, the figures, index.html (with
        /// --shard: shard.json and samples.jsonl).
        #[arg(long, required = true)]
        out: Option<PathBuf>,
        /// Run only the I-th of N disjoint slices of the grid's (point, seed) units, for
        /// batch systems (a Slurm job array, GNU parallel); `sweep merge` combines the N
        /// shard directories into the sweep, row for row what one machine would write.
        #[arg(long, value_name = "I/N", value_parser = experiment::parse_shard)]
        shard: Option<(u64, u64)>,
        /// Worker threads, at least 1 (default: all cores; at most 8 a core).
        #[arg(long)]
        jobs: Option<usize>,
        /// Write into --out even if it holds another scenario's or another command's results
        /// (the tool's files there are removed first).
        #[arg(long)]
        force: bool,
        /// Print only the files written (and no progress bar).
        #[arg(long, short)]
        quiet: bool,
    },
    /// Figures of the paper.
    Figure {
        #[command(subcommand)]
        which: FigureKind,
    },
    /// Rebuild DIR/index.html from the files in DIR.
    Report {
        /// A directory written by simulate, run, sweep or figure.
        dir: PathBuf,
    },
}

/// How long a run or a sweep may take to wind down after Ctrl-C (or `SIGTERM`, `SIGHUP`)
/// before the process exits anyway.
const WIND_DOWN: Duration = Duration::from_secs(30);

/// The flag Ctrl-C (`SIGINT`, `SIGTERM`, `SIGHUP`) sets: the run or sweep then stops and
/// writes what it has. A second signal, or [`WIND_DOWN`] after the first, exits at once
/// with status 130 (a run's processes exit when they see the orchestrator gone, and what
/// they leave is cleaned up by the next run): a process stuck where it does not look at
/// the flag still ends when asked.
fn on_interrupt() -> anyhow::Result<Arc<AtomicBool>> {
    let interrupt = Arc::new(AtomicBool::new(false));
    let flag = interrupt.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            eprintln!("interrupted again: exiting now");
            std::process::exit(130);
        }
        eprintln!("interrupted: stopping and writing what there is (again to exit at once)");
        std::thread::spawn(|| {
            std::thread::sleep(WIND_DOWN);
            eprintln!(
                "still winding down {} s after the interrupt: exiting now",
                WIND_DOWN.as_secs()
            );
            std::process::exit(130);
        });
    })
    .context("installing the Ctrl-C handler")?;
    Ok(interrupt)
}

/// The soft limit of open files raised to the hard one (at most 2^20), as Go's and Java's
/// runtimes do: every process of a run opens a few files per peer (about 95-115 each for 12
/// nodes), so a few hundred nodes pass Debian's default soft limit of 1,024 while the hard
/// one allows far more. The children inherit it. Where the hard limit is too low, the
/// processes' errors say so (`secest_ipc::bus::fd_hint`).
fn raise_open_files_limit() {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `getrlimit` and `setrlimit` read and write a valid `rlimit`.
    unsafe {
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) == 0 {
            let want = lim.rlim_max.min(1 << 20);
            if lim.rlim_cur < want {
                lim.rlim_cur = want;
                libc::setrlimit(libc::RLIMIT_NOFILE, &lim);
            }
        }
    }
}

fn main() -> ExitCode {
    // `orchestrator ... | head` ends quietly, as Unix tools do, instead of panicking on the
    // broken pipe: the default action of SIGPIPE (Rust ignores it by default).
    // SAFETY: setting a signal disposition to its default, before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // Zenoh panics on an empty `ZENOH_RUNTIME`; set but empty counts as unset here, as it
    // does for the children (run.rs). Before any thread starts.
    if std::env::var_os("ZENOH_RUNTIME").is_some_and(|v| v.is_empty()) {
        std::env::remove_var("ZENOH_RUNTIME");
    }
    raise_open_files_limit();
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            let code = exit_code_of(&e);
            if code == NO_SPACE {
                eprintln!("(exit {NO_SPACE}: an output could not be written for lack of space; free some and run it again)");
            }
            ExitCode::from(code)
        }
    }
}

/// The exit status of a run that could not write its outputs for lack of space (a full disk
/// or quota, a file past its size limit), mid-run too: not bad input.
const NO_SPACE: u8 = 4;

/// The exit status of an error: [`NO_SPACE`] when an I/O error of its chain says so, 2 (bad
/// input) otherwise.
fn exit_code_of(e: &anyhow::Error) -> u8 {
    use std::io::ErrorKind::{FileTooLarge, QuotaExceeded, StorageFull};
    let full = e
        .chain()
        .filter_map(|c| c.downcast_ref::<std::io::Error>())
        .any(|io| matches!(io.kind(), StorageFull | QuotaExceeded | FileTooLarge));
    if full {
        NO_SPACE
    } else {
        2
    }
}

fn parse_kill(s: &str) -> std::result::Result<(run::Victim, u64), String> {
    let (n, r) = s
        .split_once(':')
        .ok_or_else(|| format!("`{s}`: expected NODE:ROUND or plant:ROUND"))?;
    let v = match n.trim() {
        "plant" => run::Victim::Plant,
        other => run::Victim::Node(
            other
                .parse()
                .map_err(|_| format!("`{other}` is not a node id or `plant`"))?,
        ),
    };
    let r = r
        .trim()
        .parse()
        .map_err(|_| format!("`{r}` is not a round"))?;
    Ok((v, r))
}

impl Overrides {
    /// What the run's rows hold (`--estimates`, `--rows-every`).
    fn rows(&self) -> stream::RowOptions {
        stream::RowOptions {
            keep_estimates: self.estimates,
            every: self.rows_every,
        }
    }
}

/// `run`'s and `simulate`'s start: the scenario loaded and edited, and checked against the
/// machine's memory and disk. Whatever else can refuse it is checked next, and only then is
/// `out` claimed ([`claim_run`]): a refused run leaves `out` as it was.
fn prepare(
    config: Option<&str>,
    overrides: &Overrides,
    out: &std::path::Path,
) -> Result<scenario::Loaded> {
    let loaded = load::load_with(config, &edits(overrides)?)?;
    memory::preflight(&loaded.scenario, overrides.rows(), out)?;
    Ok(loaded)
}

/// The `--set` edits, then `--seed` and `--rounds` as edits of `seed` and `rounds` (they win
/// over a `--set` of the same key): the text `scenario.toml` records is then the scenario as
/// run (it kept the file's seed and rounds), and the parser checks them as it checks the
/// file's.
fn edits(o: &Overrides) -> Result<Vec<(String, String)>> {
    let mut sets = o.set.clone();
    if let Some(s) = o.seed {
        sets.push(("seed".into(), s.to_string()));
    }
    if let Some(r) = o.rounds {
        anyhow::ensure!(
            (1..=100_000_000).contains(&r),
            "--rounds must be between 1 and 100000000"
        );
        sets.push(("rounds".into(), r.to_string()));
    }
    Ok(sets)
}

/// `out` claimed for `loaded`'s results (cleared of an earlier run's).
fn claim_run(
    loaded: &scenario::Loaded,
    overrides: &Overrides,
    out: &std::path::Path,
) -> Result<()> {
    outdir::claim(out, Some(&loaded.text), outdir::Kind::Run, overrides.force)
}

/// Prints a sweep's failed points (the first three); true when there are any.
fn report_failed(failed: &[(String, String)]) -> bool {
    if failed.is_empty() {
        return false;
    }
    eprintln!(
        "error: {} of the grid's points failed (rows with the error in sweep.csv); the first:",
        failed.len()
    );
    for (k, e) in failed.iter().take(3) {
        eprintln!("  {k}: {e}");
    }
    true
}

fn report(result: &summary::RunResult, out: &std::path::Path, quiet: bool) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let written = result.write(out)?;
    if quiet {
        for p in written {
            println!("{}", p.display());
        }
    } else {
        print!("{}", result.human());
        for p in written {
            println!("  wrote {}", p.display());
        }
    }
    Ok(())
}

fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            config,
            out,
            overrides,
            window,
            kill_at,
            forge_as,
            stall_timeout,
            status,
            hosts,
            timing,
            period,
            transport_adversary,
            quiet,
        } => {
            let timing = match (timing, period) {
                (TimingArg::Lockstep, None) => run::TimingOption::Lockstep,
                (TimingArg::Lockstep, Some(_)) => {
                    anyhow::bail!("--period is for --timing deadline")
                }
                (TimingArg::Deadline, Some(ms)) => run::TimingOption::Deadline {
                    period: Duration::from_secs_f64(ms / 1e3),
                },
                (TimingArg::Deadline, None) => {
                    anyhow::bail!("--timing deadline needs --period MS")
                }
            };
            let loaded = prepare(config.as_deref(), &overrides, &out)?;
            if let Some(f) = &status {
                // Its directory must exist: the file is written every 50 rounds, and a run
                // that cannot write it would say nothing.
                anyhow::ensure!(
                    !f.is_dir(),
                    "--status {}: is a directory (give the file to write)",
                    f.display()
                );
                let dir = f.parent().filter(|d| !d.as_os_str().is_empty());
                if let Some(d) = dir.filter(|d| !d.is_dir()) {
                    anyhow::bail!(
                        "--status {}: the directory {} does not exist",
                        f.display(),
                        d.display()
                    );
                }
                // Written now (0 rounds recorded): a file that cannot be written is said
                // here, not left silently unwritten through the run.
                std::fs::write(f, "0\n")
                    .with_context(|| format!("--status {}: cannot write it", f.display()))?;
            }
            if let Some((_, r)) = kill_at {
                let rounds = loaded.scenario.rounds;
                anyhow::ensure!(
                    r < rounds,
                    "--kill-at ...:{r}: the run has rounds 0..{rounds}, so nothing would be killed"
                );
            }
            let interrupt = on_interrupt()?;
            let opts = run::RunOptions {
                window,
                kill_at,
                forge_as,
                stall_timeout: Duration::from_secs(stall_timeout),
                progress_bar: !quiet && std::io::IsTerminal::is_terminal(&std::io::stderr()),
                bin_dir: None,
                status,
                rows: overrides.rows(),
                out: out.clone(),
                hosts,
                timing,
                transport_faults: transport_adversary,
            };
            let checked = run::check(&loaded, &opts)?;
            claim_run(&loaded, &overrides, &out)?;
            let result = run::run_checked(&loaded, &opts, checked, interrupt)?;
            report(&result, &out, quiet)?;
            let p = result.summary.processes.as_ref();
            Ok(match p.and_then(|p| p.aborted.as_ref()) {
                Some(_) if p.is_some_and(|p| p.interrupted) => ExitCode::from(130),
                Some(_) => ExitCode::from(3),
                None if overrides.require_convergence && !result.summary.converged => {
                    ExitCode::from(1)
                }
                None => ExitCode::SUCCESS,
            })
        }
        Command::Simulate {
            config,
            out,
            overrides,
            threads,
            quiet,
        } => {
            let loaded = prepare(config.as_deref(), &overrides, &out)?;
            let threads = threads.unwrap_or(if loaded.scenario.graph.len() >= 10_000 {
                0
            } else {
                1
            });
            let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
            let nodes = loaded.scenario.graph.len();
            if threads > cores && !quiet {
                eprintln!(
                    "note: --threads {threads} on {cores} cores: the extra threads only take \
                     turns (the same bits, more time){}",
                    if threads > nodes {
                        format!("; at most {nodes} are started, one per node")
                    } else {
                        String::new()
                    }
                );
            }
            let design = summary::design(&loaded)?;
            claim_run(&loaded, &overrides, &out)?;
            let result =
                summary::simulate_designed(&loaded, &design, overrides.rows(), threads, &out)?;
            report(&result, &out, quiet)?;
            Ok(
                if overrides.require_convergence && !result.summary.converged {
                    ExitCode::from(1)
                } else {
                    ExitCode::SUCCESS
                },
            )
        }
        Command::Check {
            config,
            set,
            json,
            graph_out,
        } => {
            let analysed = load::load_with(config.as_deref(), &set)
                .and_then(|l| check::analyse(&l).map(|r| (l, r)));
            let (loaded, report) = match analysed {
                Ok(v) => v,
                Err(e) => {
                    // A script reading --json gets JSON on stdout for a refusal too (and
                    // exit 2, and the message on stderr, as always).
                    if json {
                        println!("{}", serde_json::json!({ "error": format!("{e:#}") }));
                    }
                    return Err(e);
                }
            };
            if let Some(dir) = &graph_out {
                outdir::check_graph_dir(dir, &loaded.text)?;
                for f in check::write_graphs(&loaded.scenario, &loaded.source, dir, 1500)? {
                    eprintln!("wrote {}", f.display());
                }
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.human());
            }
            Ok(if report.guarantee.holds {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        Command::Sweep {
            action: Some(SweepAction::Merge {
                dirs, out, force, ..
            }),
            ..
        } => {
            let done = experiment::merge(&dirs, &out, force)?;
            for f in &done.files {
                println!("  wrote {}", f.display());
            }
            if report_failed(&done.failed) {
                return Ok(ExitCode::from(1));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Sweep {
            action: None,
            config,
            vary,
            set,
            seeds,
            at,
            mss_rounds,
            out,
            shard,
            jobs,
            force,
            quiet,
        } => {
            let (Some(config), Some(out)) = (config, out) else {
                anyhow::bail!("sweep needs CONFIG and --out");
            };
            let loaded = load::load_with(Some(&config), &set)?;
            if let Some(mut j) = jobs {
                anyhow::ensure!(j >= 1, "--jobs must be at least 1");
                // (`--jobs 100000` spent minutes creating threads for a 0.02 s sweep.)
                let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
                let cap = 8 * cores;
                if j > cap {
                    eprintln!(
                        "note: --jobs {j} on {cores} cores: {cap} threads (8 a core; more only take turns and cost their start)"
                    );
                    j = cap;
                }
                rayon::ThreadPoolBuilder::new()
                    .num_threads(j)
                    .build_global()
                    .context("setting the number of jobs")?;
            }
            let interrupt = on_interrupt()?;
            let opts = experiment::SweepOptions {
                vary,
                seeds,
                at,
                mss_rounds,
                out,
                force,
                shard,
                progress: !quiet && std::io::IsTerminal::is_terminal(&std::io::stderr()),
            };
            let done = experiment::sweep(&loaded, &opts, interrupt)?;
            if let Some((i, n)) = shard {
                if !quiet {
                    println!(
                        "shard {i}/{n} of the sweep of {}: {} (point, seed) units run, {} already done",
                        loaded.scenario.name, done.rows, done.reused
                    );
                }
                for f in &done.files {
                    println!("  wrote {}", f.display());
                }
                return Ok(if done.interrupted {
                    ExitCode::from(130)
                } else {
                    ExitCode::SUCCESS
                });
            }
            if !quiet {
                let mut how = vec![format!("{} reused", done.reused)];
                if done.redone > 0 {
                    how.push(format!("{} run again ({})", done.redone, done.redone_why));
                }
                if done.retried > 0 {
                    how.push(format!("{} earlier errors retried", done.retried));
                }
                if done.dropped > 0 {
                    how.push(format!(
                        "{} rows of points not in this grid dropped (--force)",
                        done.dropped
                    ));
                }
                println!(
                    "sweep of {}: {} points run, {}{}",
                    loaded.scenario.name,
                    done.rows,
                    how.join(", "),
                    if done.interrupted {
                        " (interrupted: run it again to resume)"
                    } else {
                        ""
                    }
                );
            }
            for f in &done.files {
                println!("  wrote {}", f.display());
            }
            let failed = report_failed(&done.failed);
            Ok(if done.interrupted {
                ExitCode::from(130)
            } else if failed {
                ExitCode::from(1)
            } else {
                ExitCode::SUCCESS
            })
        }
        Command::Figure {
            which:
                FigureKind::Pbar {
                    rho,
                    f,
                    m,
                    sweep,
                    out,
                    force,
                },
        } => {
            let files = experiment::pbar_figure(rho, f, &m, sweep.as_deref(), &out, force)?;
            for p in &files {
                println!("  wrote {}", p.display());
            }
            let table = std::fs::read_to_string(out.join("pbar-table.csv"))?;
            // (`{rho}` of 1e308 printed 309 digits.)
            let rho = if rho != 0.0 && !(1e-4..1e6).contains(&rho.abs()) {
                format!("{rho:e}")
            } else {
                format!("{rho}")
            };
            print!("largest tolerable erasure probability (rho = {rho}, f = {f}):\n{table}");
            Ok(ExitCode::SUCCESS)
        }
        Command::Report { dir } => {
            outdir::check_report_dir(&dir)?;
            let p = report::write_index(&dir)?;
            println!("{}", p.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Configs { name: Some(name) } => {
            let stem = name.trim_end_matches(".toml");
            match scenario::embedded(stem) {
                Some(text) => {
                    print!("{text}");
                    Ok(ExitCode::SUCCESS)
                }
                None => {
                    let names: Vec<&str> = scenario::EMBEDDED.iter().map(|(n, _)| *n).collect();
                    anyhow::bail!(
                        "no embedded scenario `{name}` (embedded: {})",
                        names.join(", ")
                    )
                }
            }
        }
        Command::Completions { shell } => {
            use clap::CommandFactory;
            clap_complete::generate(
                shell,
                &mut Cli::command(),
                "orchestrator",
                &mut std::io::stdout(),
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Configs { name: None } => {
            for (name, text) in scenario::EMBEDDED {
                let d = scenario::parse(text, name)
                    .ok()
                    .and_then(|l| l.description)
                    .unwrap_or_default();
                println!("{name:28} {d}");
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// `--timing`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum TimingArg {
    Lockstep,
    Deadline,
}

/// `--period MS`: a finite number of milliseconds, at least 1.
/// `NODE:KIND` of `--transport-adversary`.
fn parse_transport_fault(s: &str) -> Result<(usize, secest_ipc::protocol::TransportFault), String> {
    let (node, kind) = s
        .split_once(':')
        .ok_or_else(|| format!("{s}: expected NODE:KIND, e.g. 3:silent or 2:late:4"))?;
    let node = node
        .parse::<usize>()
        .map_err(|_| format!("{s}: `{node}` is not a node number"))?;
    let fault = secest_ipc::protocol::TransportFault::parse(kind)?;
    Ok((node, fault))
}

fn parse_period(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && (0.1..=3.6e6).contains(&v) => Ok(v),
        Ok(_) => Err(format!("{s}: the period must be 0.1 to 3600000 ms")),
        Err(_) => Err(format!("{s}: expected a number of milliseconds")),
    }
}
