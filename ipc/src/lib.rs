//! The process runtime's shared layer. **Every iceoryx2 payload type lives here**: byte
//! slices carrying bincode-encoded [`wire::Frame`]s.
//!
//! - [`protocol`]: the round protocol as pure state machines (node, plant, recorder) and a
//!   deterministic in-process harness; no iceoryx2, clock, threads or IO;
//! - [`wire`]: frames, bodies, the per-pair MAC, the launch spec a child reads on stdin;
//! - [`bus`]: iceoryx2 inboxes (publish-subscribe) with isolated configs, and the run's
//!   doorbells (a futex per endpoint) to sleep on;
//! - [`cleanup`]: removing a run's resources and what crashed runs left behind;
//! - [`child`]: what every child process does first (read its launch, die with its parent,
//!   rebuild the scenario and design exactly as the orchestrator did).

pub mod bus;
pub mod child;
pub mod cleanup;
pub mod protocol;
pub mod wire;
