//! `secest-node`: one sensor node as its own process.
//!
//! Reads its launch spec on stdin, rebuilds the scenario and the design exactly as the
//! orchestrator did, and runs rounds: it takes `y_i[k]` from the plant, reports `zhat_i[k]`
//! to the orchestrator, sends its (authenticated) estimate to its out-neighbours, waits for
//! round `k` from every in-neighbour that is alive, applies the channel model
//! ([`secest::shim::ReceiverShim`]), and calls the same [`secest::node::NodeState::step`] as
//! the simulator. A compromised node runs the same harness with its adversary strategy,
//! which needs the orchestrator's omniscient view of the round before it sends (the channel's
//! decisions it computes itself from the scenario's channel model and seed).
//!
//! With the role `forger` it is instead a test process that sends frames in another node's
//! name (it has no key for that name) to show that they are rejected.

use secest::adversary::{Adversary, Forged, View};
use secest::node::{Incoming, NodeState, Payload};
use secest::shim::ReceiverShim;
use secest::sim::to_modal;
use secest_ipc::bus::{run_config, Bus, Layout, Outbox};
use secest_ipc::child;
use secest_ipc::wire::{decode, Body, Endpoint, Frame, Key, WireLink, WireStats};
use std::collections::{BTreeMap, BTreeSet};
use std::process::ExitCode;
use std::time::Duration;

fn main() -> ExitCode {
    child::die_with_parent();
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("secest-node: {e}");
            ExitCode::FAILURE
        }
    }
}

/// What arrived from an in-neighbour for one round.
#[derive(Clone, Debug)]
enum Msg {
    Estimate { stamp: u64, values: Vec<f64> },
    Undecodable,
}

// One per process: the size difference does not matter.
#[allow(clippy::large_enum_variant)]
enum Role {
    Regular(NodeState),
    Compromised(Box<Adversary>),
}

fn run() -> Result<(), String> {
    let parent = child::parent_pid();
    let launch = child::read_launch()?;
    if std::env::args().nth(1).as_deref() == Some("forger") {
        return forger(&launch, parent);
    }
    let Endpoint::Node(me32) = launch.role else {
        return Err(format!("launched as {}, expected a node", launch.role));
    };
    let me = me32 as usize;
    let me_ep = Endpoint::Node(me32);
    let (sc, design) = child::rebuild(&launch)?;
    if me >= sc.graph.len() {
        return Err(format!("node {me} does not exist in the scenario"));
    }
    let keys = child::key_map(&launch);
    let key = |a: Endpoint, b: Endpoint| child::key(&keys, a, b);
    let cfg = run_config(&launch.prefix, &launch.root).map_err(|e| e.to_string())?;
    let bus = Bus::new(&cfg, &format!("node-{me}")).map_err(|e| e.to_string())?;
    let layout = Layout::new(&sc, launch.window);
    let mailbox = layout.mailbox(&bus, me_ep).map_err(|e| e.to_string())?;
    let recipients: Vec<usize> = sc.graph.out_neighbours(me).to_vec();
    let mut outs: Vec<(usize, Outbox, Key)> = Vec::new();
    for &j in &recipients {
        let to = Endpoint::Node(j as u32);
        outs.push((
            j,
            layout.outbox(&bus, me_ep, to).map_err(|e| e.to_string())?,
            key(me_ep, to)?,
        ));
    }
    let orch = layout
        .outbox(&bus, me_ep, Endpoint::Orchestrator)
        .map_err(|e| e.to_string())?;
    let orch_key = key(me_ep, Endpoint::Orchestrator)?;
    for (_, o, _) in &outs {
        o.wait_connected(Duration::from_secs(60))
            .map_err(|e| e.to_string())?;
    }
    orch.wait_connected(Duration::from_secs(60))
        .map_err(|e| e.to_string())?;

    let in_nbrs: Vec<usize> = sc.graph.in_neighbours(me).to_vec();
    let mut role = match sc.adversaries.iter().find(|(a, _)| *a == me) {
        Some((_, strategy)) => Role::Compromised(Box::new(Adversary::new(
            design.plans[me].clone(),
            strategy.clone(),
            recipients.clone(),
            &sc.system,
            sc.seed,
            sc.channel,
        )?)),
        None => Role::Regular(NodeState::new(design.plans[me].clone())),
    };
    let mut shim: ReceiverShim<Msg> = ReceiverShim::new(sc.channel, sc.seed, me, &in_nbrs);
    let mut meas: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    let mut frames: BTreeMap<(u64, usize), Option<Msg>> = BTreeMap::new();
    let mut omni: BTreeMap<u64, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    let mut dead: BTreeSet<usize> = BTreeSet::new();
    let mut stats = WireStats::default();
    let mut losses: BTreeMap<usize, u64> = BTreeMap::new();
    let mut stop = false;
    let mut k: u64 = 0;
    let mut reported: Option<u64> = None;
    let mut sent: Option<u64> = None;
    let mut stats_sent = false;
    let send_stats = |body: &Body, losses: &mut BTreeMap<usize, u64>| {
        let f = Frame::seal(
            &orch_key,
            launch.run,
            sc.rounds,
            me_ep,
            Endpoint::Orchestrator,
            body,
        );
        send(&orch, &f, losses, usize::MAX);
    };
    let mut deliveries = Vec::new();
    let mut forged = Vec::new();
    let mut z = Vec::new();

    loop {
        // Intake.
        mailbox
            .drain(|bytes| {
                let Ok(frame) = decode::<Frame>(bytes) else {
                    stats.bad_frames += 1;
                    return;
                };
                if frame.run != launch.run || frame.to != me_ep {
                    stats.bad_frames += 1;
                    return;
                }
                let Some(key) = keys.get(&(frame.from, me_ep)) else {
                    stats.auth_failures += 1;
                    return;
                };
                if !frame.verify(key) {
                    stats.auth_failures += 1;
                    return;
                }
                let body = frame.open();
                match frame.from {
                    Endpoint::Plant => {
                        if let Ok(Body::Measurement(y)) = body {
                            meas.entry(frame.round).or_insert(y);
                        }
                    }
                    Endpoint::Orchestrator => match body {
                        Ok(Body::Omniscient { x, estimates }) => {
                            omni.entry(frame.round).or_insert((x, estimates));
                        }
                        Ok(Body::Dead { node }) => {
                            dead.insert(node as usize);
                        }
                        Ok(Body::Stop) => stop = true,
                        _ => {}
                    },
                    Endpoint::Node(j) => {
                        let j = j as usize;
                        if frame.round < k || in_nbrs.binary_search(&j).is_err() {
                            return;
                        }
                        let msg = match body {
                            Ok(Body::Estimate { stamp, values }) => {
                                Some(Msg::Estimate { stamp, values })
                            }
                            Ok(Body::Nothing) => None,
                            _ => Some(Msg::Undecodable),
                        };
                        frames.entry((frame.round, j)).or_insert(msg);
                    }
                }
            })
            .map_err(|e| e.to_string())?;
        if stop {
            // An early stop (Ctrl-C, an aborted run) still reports what this node saw.
            if !stats_sent {
                let body = final_stats(&role, stats, &losses, &dead, &shim);
                send_stats(&body, &mut losses);
            }
            return Ok(());
        }

        // Progress as far as the data allows.
        while k < sc.rounds {
            let Some(y) = meas.get(&k).cloned() else {
                break;
            };
            let estimate: Vec<f64> = match &role {
                Role::Regular(s) => s.estimate().to_vec(),
                Role::Compromised(a) => a.shadow_estimate().to_vec(),
            };
            if reported != Some(k) {
                let f = Frame::seal(
                    &orch_key,
                    launch.run,
                    k,
                    me_ep,
                    Endpoint::Orchestrator,
                    &Body::Report(estimate.clone()),
                );
                send(&orch, &f, &mut losses, usize::MAX);
                reported = Some(k);
            }
            if sent != Some(k) {
                match &mut role {
                    Role::Regular(_) => {
                        let body = secest_ipc::wire::encode(&Body::Estimate {
                            stamp: k,
                            values: estimate.clone(),
                        });
                        for (j, o, key) in &outs {
                            if dead.contains(j) {
                                continue;
                            }
                            let f = Frame::seal_bytes(
                                key,
                                launch.run,
                                k,
                                me_ep,
                                Endpoint::Node(*j as u32),
                                body.clone(),
                            );
                            send(o, &f, &mut losses, *j);
                        }
                    }
                    Role::Compromised(adv) => {
                        let Some((x, estimates)) = omni.get(&k) else {
                            break;
                        };
                        to_modal(&sc.system, x, &mut z);
                        let view = View {
                            round: k,
                            z: &z,
                            estimates,
                            regular: &design.regular,
                            plans: &design.plans,
                        };
                        adv.act(&view, &mut forged);
                        for (j, o, key) in &outs {
                            if dead.contains(j) {
                                continue;
                            }
                            let to = Endpoint::Node(*j as u32);
                            let bytes = match forged.iter().find(|(r, _)| r == j).map(|(_, m)| m) {
                                Some(Forged::Estimate { stamp, values }) => {
                                    secest_ipc::wire::encode(&Body::Estimate {
                                        stamp: *stamp,
                                        values: values.clone(),
                                    })
                                }
                                // Bytes that do not decode as a body.
                                Some(Forged::Undecodable) => vec![0xff, 0xfe, 0xfd, 0x00, 0x13],
                                None => secest_ipc::wire::encode(&Body::Nothing),
                            };
                            let f = Frame::seal_bytes(key, launch.run, k, me_ep, to, bytes);
                            send(o, &f, &mut losses, *j);
                        }
                    }
                }
                sent = Some(k);
            }
            // Round k from every live in-neighbour?
            let missing: Vec<usize> = in_nbrs
                .iter()
                .copied()
                .filter(|j| !frames.contains_key(&(k, *j)) && !dead.contains(j))
                .collect();
            if !missing.is_empty() {
                break;
            }
            deliveries.clear();
            shim.round(
                k,
                |idx| frames.remove(&(k, in_nbrs[idx])).flatten(),
                &mut deliveries,
            );
            let inbox: Vec<Incoming<'_>> = deliveries
                .iter()
                .map(|(from, _, m)| Incoming {
                    from: *from,
                    payload: match m {
                        Msg::Estimate { stamp, values } => Payload::Estimate {
                            stamp: *stamp,
                            values,
                        },
                        Msg::Undecodable => Payload::Undecodable,
                    },
                })
                .collect();
            match &mut role {
                Role::Regular(s) => s.step(k, &y, &inbox).map_err(|e| e.to_string())?,
                Role::Compromised(adv) => {
                    let fake = adv.measurement(&y);
                    adv.step(k, &fake, &inbox).map_err(|e| e.to_string())?;
                }
            }
            drop(inbox);
            meas.remove(&k);
            omni.remove(&k);
            frames.retain(|(r, _), _| *r > k);
            k += 1;
        }
        if k == sc.rounds && !stats_sent {
            let body = final_stats(&role, stats, &losses, &dead, &shim);
            send_stats(&body, &mut losses);
            stats_sent = true;
        }
        if !child::parent_alive(parent) {
            return Err("the orchestrator is gone".into());
        }
        mailbox
            .wait(Duration::from_millis(50))
            .map_err(|e| e.to_string())?;
    }
}

/// The `Stats` frame body: refusal counters and per-in-link channel counts.
fn final_stats(
    role: &Role,
    runtime: WireStats,
    losses: &BTreeMap<usize, u64>,
    dead: &BTreeSet<usize>,
    shim: &ReceiverShim<Msg>,
) -> Body {
    let mut stats = runtime;
    stats.node = match role {
        Role::Regular(s) => *s.stats(),
        Role::Compromised(_) => Default::default(),
    };
    stats.ipc_losses = losses
        .iter()
        .filter(|(j, _)| **j == usize::MAX || !dead.contains(j))
        .map(|(_, c)| c)
        .sum();
    let links = shim
        .counts()
        .iter()
        .map(|(from, c)| WireLink {
            from: *from as u32,
            counts: *c,
        })
        .collect();
    Body::Stats { stats, links }
}

fn send(o: &Outbox, f: &Frame, losses: &mut BTreeMap<usize, u64>, to: usize) {
    let ok = o.send(&secest_ipc::wire::encode(f)).unwrap_or(false);
    if !ok {
        *losses.entry(to).or_insert(0) += 1;
    }
}

/// A test process: sends, every few milliseconds until stopped, frames that claim to come
/// from `victim` to each of its out-neighbours, sealed with a key it made up.
fn forger(launch: &secest_ipc::wire::Launch, parent: i32) -> Result<(), String> {
    let Endpoint::Node(victim) = launch.role else {
        return Err("the forger needs a node to impersonate".into());
    };
    let (sc, _) = child::rebuild(launch)?;
    let cfg = run_config(&launch.prefix, &launch.root).map_err(|e| e.to_string())?;
    let bus = Bus::new(&cfg, &format!("forger-{victim}")).map_err(|e| e.to_string())?;
    let mut outs = Vec::new();
    for &j in sc.graph.out_neighbours(victim as usize) {
        let to = Endpoint::Node(j as u32);
        outs.push((
            to,
            Layout::new(&sc, launch.window)
                .outbox(&bus, Endpoint::Node(victim), to)
                .map_err(|e| e.to_string())?,
        ));
    }
    let fake_key = [0x42u8; 32];
    let mut round = 0u64;
    while child::parent_alive(parent) {
        for (to, o) in &outs {
            if o.connected() {
                let body = Body::Estimate {
                    stamp: round,
                    values: vec![1e9; sc.system.dim()],
                };
                let f = Frame::seal(
                    &fake_key,
                    launch.run,
                    round,
                    Endpoint::Node(victim),
                    *to,
                    &body,
                );
                let _ = o.send(&secest_ipc::wire::encode(&f));
            }
        }
        round = (round + 1) % sc.rounds.max(1);
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(())
}
