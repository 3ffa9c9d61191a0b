//! `secest-agent`: runs a multi-host run's processes on this host for a remote
//! orchestrator. See docs/agent.md.

use clap::{Parser, Subcommand};
use secest_agent::agent::{self, Options, TEST_HOOKS_VAR};
use secest_agent::Secret;
use std::io::Write;
use std::net::{TcpListener, ToSocketAddrs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Parser)]
#[command(
    version,
    about = "The per-host agent of multi-host secest runs: starts a run's plant and nodes on this host for a remote orchestrator, over a link encrypted and authenticated with a shared secret",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
    /// Where to listen: tcp/ADDR:PORT (port 0: any free port; the address is printed).
    #[arg(long, value_name = "tcp/ADDR:PORT")]
    listen: Option<String>,
    /// The deployment's shared secret: a file of mode 0600 (make one with `keygen`).
    #[arg(long, value_name = "FILE")]
    secret: Option<PathBuf>,
    /// Where secest-node and secest-plant are (default: next to this executable).
    #[arg(long, value_name = "DIR")]
    bin_dir: Option<PathBuf>,
    /// Sessions (runs) served at once; further connections are dropped.
    #[arg(long, default_value_t = 16)]
    max_sessions: usize,
}

#[derive(Subcommand)]
enum Cmd {
    /// Writes a new secret (64 hex digits, mode 0600) to FILE; copy it to every host.
    Keygen { file: PathBuf },
}

fn main() -> ExitCode {
    // Internal modes, started by the agent itself (never from the wire).
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("__keeper") if args.len() == 4 => {
            return code(agent::keeper(&args[2], args[3].as_ref()))
        }
        Some("__test-child") => return code(agent::test_child(&args[2..])),
        _ => {}
    }
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("secest-agent: {e}");
            ExitCode::FAILURE
        }
    }
}

fn code(c: i32) -> ExitCode {
    ExitCode::from(u8::try_from(c).unwrap_or(1))
}

fn run(cli: Cli) -> Result<(), String> {
    if let Some(Cmd::Keygen { file }) = cli.command {
        Secret::generate(&file)?;
        println!("wrote a new secret to {} (mode 0600)", file.display());
        return Ok(());
    }
    let listen = cli
        .listen
        .ok_or("--listen tcp/ADDR:PORT is needed (or a subcommand: keygen)")?;
    let secret_path = cli.secret.ok_or("--secret FILE is needed")?;
    // Before the secret is read: no same-uid process may read this one's memory.
    secest_ipc::child::not_dumpable();
    let secret = Secret::load(&secret_path)?;
    let addr = listen.strip_prefix("tcp/").ok_or_else(|| {
        format!("--listen {listen}: expected tcp/ADDR:PORT (only the TCP transport exists)")
    })?;
    let addr = addr
        .to_socket_addrs()
        .map_err(|e| format!("--listen {listen}: {e}"))?
        .next()
        .ok_or_else(|| format!("--listen {listen}: no address"))?;
    let bin_dir = match cli.bin_dir {
        Some(d) => d,
        None => std::env::current_exe()
            .map_err(|e| format!("this executable: {e}"))?
            .parent()
            .ok_or("this executable's directory")?
            .to_path_buf(),
    };
    let listener = TcpListener::bind(addr).map_err(|e| format!("listening on {addr}: {e}"))?;
    let local = listener
        .local_addr()
        .map_err(|e| format!("the listener's address: {e}"))?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .map_err(|e| format!("installing the signal handler: {e}"))?;
    }
    let swept = secest_ipc::cleanup::sweep_stale(&secest_ipc::cleanup::base_dir());
    if !swept.is_empty() {
        eprintln!(
            "secest-agent: removed what {} crashed runs left: {}",
            swept.len(),
            swept.join(", ")
        );
    }
    let test_hooks = std::env::var(TEST_HOOKS_VAR).is_ok_and(|v| v == "1");
    // The one line on stdout: scripts and tests wait for it.
    println!("listening on tcp/{local}");
    let _ = std::io::stdout().flush();
    eprintln!(
        "secest-agent {}: listening on tcp/{local}, children from {}{}",
        env!("CARGO_PKG_VERSION"),
        bin_dir.display(),
        if test_hooks { " (test hooks on)" } else { "" }
    );
    let opts = Arc::new(Options {
        secret,
        bin_dir,
        max_sessions: cli.max_sessions.max(1),
        test_hooks,
    });
    agent::serve(listener, opts, stop);
    eprintln!("secest-agent: stopped");
    Ok(())
}
