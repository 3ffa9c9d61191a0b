//! Secure distributed state estimation of an LTI system over time-varying networks and
//! analog erasure channels (Mitra and Sundaram): the mathematics and a deterministic
//! in-process simulator.
//!
//! **This crate does no IO and reads no clock**; the only threads it starts are
//! [`sim::simulate_threads`]'s (the same bits for any number). The processes (`plant`,
//! `node`, `orchestrator`) are drivers around it.
//!
//! Where to start reading:
//! - [`model`]: the plant, Assumption 1, the modal decomposition, detectability, sources;
//! - [`design`]: MEDAGs, strong robustness with a witness, f-locality;
//! - [`observer`]: the local Luenberger observers of Lemma 1;
//! - [`node`]: one node's step function ([`node::NodeState::step`]), shared by all drivers,
//!   with the update [`rules`];
//! - [`channel`]: the channel models, pure functions of `(seed, link, round)` ([`rng`]),
//!   applied by the receiver-side [`shim`] in every driver;
//! - [`adversary`]: the Byzantine strategies;
//! - [`theory`]: `pbar`, the MSS criterion, the Theorem 1 bound;
//! - [`verdict`]: which theorem applies to a scenario and whether its conditions hold
//!   (what `orchestrator check` prints);
//! - [`sim`]: scenarios, the shared design phase ([`sim::Design`]) and [`sim::simulate`]
//!   (whose regular nodes of the common shape run on a network-wide, structure-of-arrays
//!   engine, the private `batch` module, held to `NodeState`'s bits by the tests);
//! - [`trace`]: errors (per mode: the verdict), the trace digest;
//! - [`mss`]: mean-square stability measured over seeds (Theorem 2), with its heavy tail;
//! - [`noise`], [`kalman`]: process and measurement noise, and the centralized Kalman
//!   filter that is the yardstick for noisy runs (beyond the paper);
//! - [`msetheory`]: what the theory says about a noisy run's steady-state errors (exact for
//!   the local observers, a hull-argument bound for consensus).

// Matrix code indexes several arrays with one loop variable; iterators would obscure it.
#![allow(clippy::needless_range_loop)]

pub mod adversary;
mod batch;
pub mod blockrules;
pub mod channel;
mod decide;
pub mod design;
pub mod graph;
mod intake;
pub mod kalman;
pub mod model;
pub mod msetheory;
pub mod mss;
mod networks;
pub mod node;
pub mod noise;
pub mod observer;
pub mod realform;
pub mod rng;
pub mod rules;
pub mod shim;
pub mod sim;
pub mod theory;
pub mod trace;
pub mod verdict;

pub use nalgebra;
