//! The plant's side of the round protocol.

use super::{key_of, Keys, Transmit};
use crate::wire::{decode, encode, Body, Endpoint, Frame, Key};
use secest::sim::{Plant, Scenario};
use std::collections::{BTreeSet, VecDeque};

/// Runs `x[k+1] = A x[k]` ([`Plant`], the simulator's code): each round it sends every live
/// node its own `y_i[k]` and the orchestrator `x[k]`, at most `window` rounds ahead of the
/// last round the orchestrator reported recorded (`Progress`). It accepts only authentic
/// frames of its run from the orchestrator; anything else is ignored (the plant reports no
/// counters).
pub struct PlantMachine {
    run: u64,
    rounds: u64,
    window: u64,
    nodes: usize,
    plant: Plant,
    node_keys: Vec<Key>,
    orch_key: Key,
    from_orch: Key,
    done: Option<u64>,
    dead: BTreeSet<usize>,
    stop: bool,
    k: u64,
    out: VecDeque<Transmit>,
}

impl PlantMachine {
    pub fn new(sc: &Scenario, run: u64, window: u64, keys: &Keys) -> Result<Self, String> {
        let nodes = sc.graph.len();
        let mut node_keys = Vec::with_capacity(nodes);
        for i in 0..nodes {
            node_keys.push(key_of(keys, Endpoint::Plant, Endpoint::Node(i as u32))?);
        }
        Ok(Self {
            run,
            rounds: sc.rounds,
            window,
            nodes,
            plant: Plant::new(&sc.system),
            node_keys,
            orch_key: key_of(keys, Endpoint::Plant, Endpoint::Orchestrator)?,
            from_orch: key_of(keys, Endpoint::Orchestrator, Endpoint::Plant)?,
            done: None,
            dead: BTreeSet::new(),
            stop: false,
            k: 0,
            out: VecDeque::new(),
        })
    }

    /// Takes one frame as the transport delivered it.
    pub fn handle_frame(&mut self, bytes: &[u8]) {
        let Ok(f) = decode::<Frame>(bytes) else {
            return;
        };
        if f.run != self.run || f.from != Endpoint::Orchestrator || !f.verify(&self.from_orch) {
            return;
        }
        match f.open() {
            Ok(Body::Progress) => self.done = Some(self.done.map_or(f.round, |d| d.max(f.round))),
            Ok(Body::Dead { node }) => {
                self.dead.insert(node as usize);
            }
            Ok(Body::Stop) => self.stop = true,
            _ => {}
        }
    }

    /// Produces every round the window allows.
    pub fn drive(&mut self) {
        if self.stop {
            return;
        }
        let limit = self
            .done
            .map_or(0, |d| d.saturating_add(1))
            .saturating_add(self.window);
        let mut y = Vec::new();
        while self.k < self.rounds && self.k < limit {
            for i in 0..self.nodes {
                if self.dead.contains(&i) {
                    continue;
                }
                self.plant.measure(i, &mut y);
                let to = Endpoint::Node(i as u32);
                let f = Frame::seal(
                    &self.node_keys[i],
                    self.run,
                    self.k,
                    Endpoint::Plant,
                    to,
                    &Body::Measurement(y.clone()),
                );
                self.out.push_back((to, encode(&f)));
            }
            let f = Frame::seal(
                &self.orch_key,
                self.run,
                self.k,
                Endpoint::Plant,
                Endpoint::Orchestrator,
                &Body::Truth(self.plant.state().to_vec()),
            );
            self.out.push_back((Endpoint::Orchestrator, encode(&f)));
            self.plant.advance();
            self.k += 1;
        }
    }

    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        self.out.pop_front()
    }

    /// Whether `to` is a node the plant has been told is dead.
    pub fn is_dead(&self, to: Endpoint) -> bool {
        matches!(to, Endpoint::Node(j) if self.dead.contains(&(j as usize)))
    }

    /// Told to stop: the driver exits.
    pub fn is_stopped(&self) -> bool {
        self.stop
    }

    /// Rounds produced so far.
    pub fn produced(&self) -> u64 {
        self.k
    }
}
