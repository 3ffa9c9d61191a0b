//! `secest-agent`: the per-host agent of multi-host runs (issue 11), and the client side
//! the orchestrator uses to talk to it. See docs/agent.md.
//!
//! - [`secret`]: the deployment's shared secret (a file only its owner can read);
//! - [`link`]: TCP + Noise `NNpsk0` (the secret as pre-shared key), length-prefixed frames,
//!   heartbeats;
//! - [`proto`]: the messages and the version check;
//! - [`client`]: what the orchestrator calls ([`Client`]);
//! - [`agent`]: the daemon's side (sessions, children, cleanup, the keeper).

pub mod agent;
pub mod client;
pub mod link;
pub mod proto;
pub mod secret;

pub use client::{AgentError, ChildId, Client, Event, Prepared};
pub use proto::{ChildStatus, Program};
pub use secret::Secret;
