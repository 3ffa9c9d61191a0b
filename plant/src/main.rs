//! `secest-plant`: the plant as its own process.
//!
//! Runs `x[k+1] = A x[k]` ([`secest::sim::Plant`], the same code as the simulator), sends each
//! node its own measurement `y_i[k]` and the orchestrator the true state, each frame
//! authenticated with the key of that pair. It runs at most `window` rounds ahead of the
//! last round the orchestrator has seen complete, which bounds every buffer of the run.

use secest::sim::Plant;
use secest_ipc::bus::{run_config, Bus, Layout, Outbox};
use secest_ipc::child;
use secest_ipc::wire::{decode, encode, Body, Endpoint, Frame, Key};
use std::collections::BTreeSet;
use std::process::ExitCode;
use std::time::Duration;

fn main() -> ExitCode {
    child::die_with_parent();
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("secest-plant: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), String> {
    let parent = child::parent_pid();
    let launch = child::read_launch()?;
    if launch.role != Endpoint::Plant {
        return Err(format!("launched as {}, expected the plant", launch.role));
    }
    let (sc, _) = child::rebuild(&launch)?;
    let keys = child::key_map(&launch);
    let key = |a: Endpoint, b: Endpoint| child::key(&keys, a, b);
    let cfg = run_config(&launch.prefix, &launch.root).map_err(|e| e.to_string())?;
    let bus = Bus::new(&cfg, "plant").map_err(|e| e.to_string())?;
    let layout = Layout::new(&sc, launch.window);
    let mailbox = layout
        .mailbox(&bus, Endpoint::Plant)
        .map_err(|e| e.to_string())?;
    let mut outs: Vec<(usize, Outbox, Key)> = Vec::new();
    for i in 0..sc.graph.len() {
        let to = Endpoint::Node(i as u32);
        outs.push((
            i,
            layout
                .outbox(&bus, Endpoint::Plant, to)
                .map_err(|e| e.to_string())?,
            key(Endpoint::Plant, to)?,
        ));
    }
    let orch = layout
        .outbox(&bus, Endpoint::Plant, Endpoint::Orchestrator)
        .map_err(|e| e.to_string())?;
    let orch_key = key(Endpoint::Plant, Endpoint::Orchestrator)?;
    for (_, o, _) in &outs {
        o.wait_connected(Duration::from_secs(60))
            .map_err(|e| e.to_string())?;
    }
    orch.wait_connected(Duration::from_secs(60))
        .map_err(|e| e.to_string())?;
    let from_orch = key(Endpoint::Orchestrator, Endpoint::Plant)?;

    let mut plant = Plant::new(&sc.system);
    let mut done: Option<u64> = None;
    let mut dead: BTreeSet<usize> = BTreeSet::new();
    let mut stop = false;
    let mut k = 0u64;
    let mut y = Vec::new();
    loop {
        mailbox
            .drain(|bytes| {
                let Ok(f) = decode::<Frame>(bytes) else {
                    return;
                };
                if f.run != launch.run || f.from != Endpoint::Orchestrator || !f.verify(&from_orch)
                {
                    return;
                }
                match f.open() {
                    Ok(Body::Progress) => done = Some(done.map_or(f.round, |d| d.max(f.round))),
                    Ok(Body::Dead { node }) => {
                        dead.insert(node as usize);
                    }
                    Ok(Body::Stop) => stop = true,
                    _ => {}
                }
            })
            .map_err(|e| e.to_string())?;
        if stop {
            return Ok(());
        }
        let limit = done.map_or(0, |d| d + 1) + launch.window;
        while k < sc.rounds && k < limit {
            for (i, o, key) in &outs {
                if dead.contains(i) {
                    continue;
                }
                plant.measure(*i, &mut y);
                let f = Frame::seal(
                    key,
                    launch.run,
                    k,
                    Endpoint::Plant,
                    Endpoint::Node(*i as u32),
                    &Body::Measurement(y.clone()),
                );
                let _ = o.send(&encode(&f));
            }
            let f = Frame::seal(
                &orch_key,
                launch.run,
                k,
                Endpoint::Plant,
                Endpoint::Orchestrator,
                &Body::Truth(plant.state().to_vec()),
            );
            let _ = orch.send(&encode(&f));
            plant.advance();
            k += 1;
        }
        if !child::parent_alive(parent) {
            return Err("the orchestrator is gone".into());
        }
        mailbox
            .wait(Duration::from_millis(50))
            .map_err(|e| e.to_string())?;
    }
}
