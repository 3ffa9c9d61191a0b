//! The process runtime's shared layer. **Every iceoryx2 payload type lives here**: byte
//! slices carrying bincode-encoded [`wire::Frame`]s.
//!
//! - [`protocol`]: the round protocol as pure state machines (node, plant, recorder) and a
//!   deterministic in-process harness; no iceoryx2, clock, threads or IO;
//! - [`wire`]: frames, bodies, the per-pair MAC, the launch spec a child reads on stdin;
//! - [`bus`]: the transport interface (inboxes, outboxes) over iceoryx2 on one host and
//!   Zenoh across hosts, with isolated configs, and the run's doorbells (a futex per
//!   endpoint) to sleep on;
//! - [`net`]: the Zenoh side of the transport, for runs that span hosts;
//! - [`hosts`]: the hosts file, placement on hosts, and one host's set-up of a run;
//! - [`cleanup`]: removing a run's resources and what crashed runs left behind;
//! - [`child`]: what every child process does first (read its launch, die with its parent,
//!   rebuild the scenario and design exactly as the orchestrator did).

pub mod bus;
pub mod child;
pub mod cleanup;
pub mod hosts;
pub mod net;
pub mod protocol;
pub mod wire;
