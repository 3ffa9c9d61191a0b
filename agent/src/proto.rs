//! The messages of the agent link (bincode 2 over serde, like `secest_ipc::wire`), and the
//! version both sides compare in their `Hello`.

use serde::{Deserialize, Serialize};

/// The agent protocol's version: bumped whenever a message changes.
pub const PROTOCOL: u32 = 1;

/// The largest application message either side accepts (after reassembly of its Noise
/// messages): a launch spec holds a scenario's text and a process's keys, far below this.
pub const MAX_MESSAGE: usize = 16 << 20;

/// Children of one run: a plant, its nodes and a forger at most.
pub const MAX_NODES: u32 = 1 << 16;
/// Arguments of one child, and the length of each.
pub const MAX_ARGS: usize = 8;
pub const MAX_ARG_LEN: usize = 256;
/// Environment variables of one child, and the length of each value.
pub const MAX_ENV: usize = 8;
pub const MAX_ENV_LEN: usize = 1024;

/// What a child may get in its environment (everything else is cleared): the runtime's
/// test hooks, Zenoh's runtime threads (the orchestrator's setting for its children) and
/// Rust's backtrace switches.
pub const ALLOWED_ENV: &[&str] = &[
    "ZENOH_RUNTIME",
    "SECEST_FAULT_EXIT",
    "SECEST_FORGE_BYTES",
    "RUST_BACKTRACE",
    "RUST_LIB_BACKTRACE",
];

/// Test hook: `SECEST_AGENT_FAKE_VERSION=V` makes this process claim crate version `V` in
/// its `Hello` (to test the refusal of a version mismatch).
pub const FAKE_VERSION_VAR: &str = "SECEST_AGENT_FAKE_VERSION";

/// Who a side is, compared on both sides at the start of a session.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Hello {
    pub protocol: u32,
    /// The crate version (the workspace's).
    pub version: String,
}

impl Hello {
    pub fn ours() -> Self {
        Self {
            protocol: PROTOCOL,
            version: std::env::var(FAKE_VERSION_VAR)
                .ok()
                .filter(|v| !v.is_empty())
                .unwrap_or_else(|| env!("CARGO_PKG_VERSION").to_string()),
        }
    }

    /// `None` when the two sides can work together, else why not (naming both).
    pub fn mismatch(&self, ours_is: &str, other: &Hello, other_is: &str) -> Option<String> {
        (self.protocol != other.protocol || self.version != other.version).then(|| {
            format!(
                "version mismatch: {ours_is} is secest {} (agent protocol {}), {other_is} is secest {} (agent protocol {}); run the same build on every host",
                self.version, self.protocol, other.version, other.protocol
            )
        })
    }
}

/// A program the agent may start: resolved next to the agent's own executable, never a
/// path from the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Program {
    /// `secest-node`.
    Node,
    /// `secest-plant`.
    Plant,
    /// The agent's own executable in a harmless test mode; refused unless the agent was
    /// started with `SECEST_AGENT_TEST_HOOKS=1`.
    TestChild,
}

impl Program {
    pub fn file_name(self) -> &'static str {
        match self {
            Program::Node => "secest-node",
            Program::Plant => "secest-plant",
            Program::TestChild => "secest-agent",
        }
    }
}

/// Client (orchestrator) to agent.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum ToAgent {
    Hello(Hello),
    /// Set up a run on this host: its run id (for the logs) and its number of nodes (the
    /// doorbells have a slot per node, the plant and the orchestrator).
    Prepare {
        run: u64,
        nodes: u32,
    },
    /// Start a child; `stdin` (its launch spec) is written to its standard input, which is
    /// then closed.
    Spawn {
        id: u32,
        program: Program,
        args: Vec<String>,
        env: Vec<(String, String)>,
        stdin: Vec<u8>,
    },
    /// `kill -9` one child (fault injection); its exit is reported as usual.
    Kill {
        id: u32,
    },
    /// End the run: kill the children, wait for them, remove the run's resources.
    Stop,
    Ping,
}

/// How a child ended.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChildStatus {
    pub code: Option<i32>,
    pub signal: Option<i32>,
}

impl std::fmt::Display for ChildStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.code, self.signal) {
            (Some(c), _) => write!(f, "exit status: {c}"),
            (None, Some(s)) => write!(f, "signal: {s}"),
            (None, None) => write!(f, "unknown status"),
        }
    }
}

/// Agent to client.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum FromAgent {
    Hello(Hello),
    /// The session ends: why (a version mismatch, a request the agent does not accept).
    Refused(String),
    /// The run is set up: the iceoryx2 prefix and root its children on this host use (the
    /// agent chooses them: the prefix carries the agent's pid, so that other runs' sweeps
    /// on this host see a live owner).
    Prepared {
        prefix: String,
        root: String,
    },
    Started {
        id: u32,
        pid: u32,
    },
    SpawnFailed {
        id: u32,
        error: String,
    },
    Exited {
        id: u32,
        status: ChildStatus,
    },
    /// A line the child wrote to its standard error.
    Stderr {
        id: u32,
        line: String,
    },
    /// The run is over on this host: what was still in `/dev/shm` or on disk afterwards
    /// (empty when everything was removed).
    Stopped {
        leftovers: Vec<String>,
    },
    Ping,
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_MESSAGE>()
}

pub(crate) fn encode<T: Serialize>(v: &T) -> Result<Vec<u8>, String> {
    bincode::serde::encode_to_vec(v, config()).map_err(|e| format!("encoding: {e}"))
}

/// Decodes a whole buffer; trailing bytes are an error. Claimed lengths are checked against
/// `MAX_MESSAGE` before anything is allocated.
pub(crate) fn decode<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, String> {
    let (v, used): (T, usize) =
        bincode::serde::decode_from_slice(bytes, config()).map_err(|e| e.to_string())?;
    if used != bytes.len() {
        return Err(format!("{} trailing bytes", bytes.len() - used));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_round_trip_and_junk_is_refused() {
        let m = ToAgent::Spawn {
            id: 3,
            program: Program::Node,
            args: vec!["forger".into()],
            env: vec![("RUST_BACKTRACE".into(), "1".into())],
            stdin: vec![1, 2, 3],
        };
        let back: ToAgent = decode(&encode(&m).unwrap()).unwrap();
        assert!(matches!(back, ToAgent::Spawn { id: 3, .. }));
        // A string claiming 2^40 bytes: an error, not an allocation.
        let mut junk = encode(&ToAgent::Hello(Hello::ours())).unwrap();
        junk.truncate(5);
        junk.extend([0xff; 9]);
        assert!(decode::<ToAgent>(&junk).is_err());
        assert!(decode::<FromAgent>(&[0xfe; 64]).is_err());
    }

    #[test]
    fn a_mismatch_names_both_versions() {
        let a = Hello::ours();
        let b = Hello {
            protocol: PROTOCOL,
            version: "9.9.9".into(),
        };
        assert_eq!(a.mismatch("this", &a.clone(), "that"), None);
        let m = a.mismatch("this orchestrator", &b, "the agent").unwrap();
        assert!(m.contains("9.9.9") && m.contains(&a.version), "{m}");
    }
}
