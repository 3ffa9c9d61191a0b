//! `orchestrator`: the researcher's entry point.
//!
//! - `simulate [CONFIG] --out DIR`: runs a scenario in-process, writes `summary.json` and
//!   `trajectory.csv`, prints a short summary;
//! - `check [CONFIG] [--json]`: the design-phase analysis and the verdict on the chosen
//!   algorithm's guarantee (exit 0 when it holds, 1 when it does not);
//! - `configs`: lists the embedded scenarios.
//!
//! CONFIG is a path to a TOML scenario, or the name of an embedded one (`configs/NAME.toml`);
//! without it, the embedded `quickstart`. Exit status 2 means the input was wrong.

mod check;
mod load;
mod summary;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "orchestrator",
    version,
    about = "Secure distributed state estimation experiments (Mitra & Sundaram)"
)]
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
        /// Print only the output paths.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Design-phase analysis; exit 0 when every condition of the algorithm's guarantee holds.
    Check {
        /// Scenario file, or the name of an embedded scenario; default: quickstart.
        config: Option<String>,
        /// Print the analysis as JSON.
        #[arg(long)]
        json: bool,
    },
    /// List the embedded scenarios with their descriptions.
    Configs,
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Simulate {
            config,
            out,
            overrides,
            quiet,
        } => {
            let mut loaded = load::load(config.as_deref())?;
            if let Some(s) = overrides.seed {
                loaded.scenario.seed = s;
            }
            if let Some(r) = overrides.rounds {
                anyhow::ensure!(r >= 1, "--rounds must be at least 1");
                loaded.scenario.rounds = r;
            }
            let result = summary::simulate(&loaded)?;
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let written = result.write(&out)?;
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
            Ok(ExitCode::SUCCESS)
        }
        Command::Check { config, json } => {
            let loaded = load::load(config.as_deref())?;
            let report = check::analyse(&loaded)?;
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
        Command::Configs => {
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
