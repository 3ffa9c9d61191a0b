//! `secest-node`: one sensor node as its own process, a thin driver around
//! [`secest_ipc::protocol::NodeMachine`], which holds the whole round protocol (verification,
//! buffering by round, the lockstep rule, the adversary's actions, `Dead`, `Stop`, `Stats`).
//!
//! It reads its launch spec on stdin, rebuilds the scenario and the design exactly as the
//! orchestrator did, opens its inbox and one outbox per recipient, then loops: drain the
//! inbox into the machine, let it run the rounds it can, send what it gives (reporting failed
//! sends back to it), sleep on its doorbell until what the machine waits for has come.
//!
//! With the role `forger` it is instead a test process that sends frames in another node's
//! name (it has no key for that name) to show that they are rejected.

use secest_ipc::bus::{
    run_config, since_epoch, until, until_epoch, Bus, Doorbells, Layout, Outbox, Ring,
};
use secest_ipc::child;
use secest_ipc::protocol::{self, NodeMachine, Timing};
use secest_ipc::wire::{Body, Endpoint, Frame};
use std::collections::BTreeMap;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

fn main() -> ExitCode {
    child::main("secest-node", run)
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
    let me_ep = Endpoint::Node(me32);
    // `secest-node-I` in `ps` and /proc/PID/comm (what a test looks for to stop node I).
    if let Ok(name) = std::ffi::CString::new(format!("secest-node-{me32}")) {
        child::set_name(&name);
    }
    child::fault_point(me_ep, "launch");
    let (sc, design) = child::rebuild(&launch)?;
    let mut machine = NodeMachine::new(
        Arc::new(sc.clone()),
        Arc::new(design),
        launch.run,
        me32 as usize,
        &child::key_map(&launch),
    )?;
    machine.set_report_batch(protocol::report_batch(&sc, launch.window));
    // Deadline timing: rounds close on the clock (the late window is `--window`).
    machine.set_timing(launch.timing, launch.window);
    let epoch = match launch.timing {
        Timing::Deadline { epoch_unix_ns, .. } => Some(epoch_unix_ns),
        Timing::Lockstep => None,
    };
    // Transport-level adversaries (deadline timing, compromised nodes only; the orchestrator
    // checked both before launching: `--transport-adversary`).
    if let Some(fault) = launch.transport_fault {
        machine
            .set_transport_fault(fault)
            .map_err(|e| format!("--transport-adversary {me32}: {e}"))?;
    }
    // `--kill-at`: this node runs rounds `0..R`, reports them and kills itself.
    if let Some(r) = launch.halt_at {
        machine.set_halt_at(r);
    }
    let cfg = run_config(&launch.prefix, &launch.root).map_err(|e| e.to_string())?;
    let bus = Bus::new(&cfg, &format!("node-{me32}"), doorbells(&launch, &sc)?)
        .map_err(|e| e.to_string())?;
    let layout = Layout::new(&sc, launch.window);
    // In a run that spans hosts: Zenoh to the peers on other hosts.
    let bus = layout
        .attach_net(bus, launch.net.as_ref(), me_ep)
        .map_err(|e| e.to_string())?;
    let mailbox = layout.mailbox(&bus, me_ep).map_err(|e| e.to_string())?;
    child::fault_point(me_ep, "inbox");
    let mut outs: BTreeMap<Endpoint, Outbox> = BTreeMap::new();
    for to in sc
        .graph
        .out_neighbours(me32 as usize)
        .iter()
        .map(|&j| Endpoint::Node(j as u32))
        .chain([Endpoint::Orchestrator])
    {
        let o = layout.outbox(&bus, me_ep, to).map_err(|e| e.to_string())?;
        outs.insert(to, o);
    }
    child::fault_point(me_ep, "handshake");

    // No waiting for the recipients to open their inboxes (one may be dead, or die before
    // it does): each outbox holds what is sent before that and sends it once they have.
    let mut sent_any = false;
    let mut past_round0 = false;
    let mut watch = child::ParentWatch::new(parent);
    // What the transport lost on the way here (over Zenoh; reported with the IPC losses).
    let mut lost_in = 0;
    loop {
        mailbox
            .drain(|bytes| machine.handle_frame(bytes))
            .map_err(|e| e.to_string())?;
        for _ in lost_in..mailbox.lost() {
            machine.lost(Endpoint::Orchestrator);
        }
        lost_in = lost_in.max(mailbox.lost());
        if let Some(e) = epoch.filter(|&e| until_epoch(e).is_none()) {
            machine.handle_timeout(since_epoch(e))?;
        }
        machine.drive()?;
        while let Some((to, bytes)) = machine.poll_transmit() {
            let lost = match outs.get_mut(&to) {
                Some(o) => o.post(bytes),
                None => 1,
            };
            for _ in 0..lost {
                machine.lost(to);
            }
            sent_any = true;
        }
        for (to, o) in outs.iter_mut() {
            if machine.is_dead(*to) {
                o.forget();
            }
            for _ in 0..o.flush() {
                machine.lost(*to);
            }
        }
        if sent_any && !past_round0 {
            child::fault_point(me_ep, "round0");
            past_round0 = true;
        }
        if machine.is_done() {
            return Ok(());
        }
        // Its rounds `0..R` all run and reported (to the orchestrator's inbox, not held).
        if machine.halted()
            && outs
                .get(&Endpoint::Orchestrator)
                .is_none_or(|o| o.held() == 0)
        {
            child::die();
        }
        if watch.gone() {
            return Err("the orchestrator is gone".into());
        }
        let held = outs.values().any(|o| o.held() > 0);
        let most = Duration::from_millis(if held { 2 } else { 50 });
        let sleep = match epoch {
            Some(e) => match until_epoch(e) {
                Some(left) => left.min(most),
                None => until(machine.poll_timeout(), e, most),
            },
            None => most,
        };
        watch.slept(
            mailbox
                .wait(machine.wanted(), sleep)
                .map_err(|e| e.to_string())?,
        );
    }
}

/// The run's doorbells, which the orchestrator created in the run directory.
fn doorbells(
    launch: &secest_ipc::wire::Launch,
    sc: &secest::sim::Scenario,
) -> Result<std::sync::Arc<Doorbells>, String> {
    Doorbells::open(
        &std::path::Path::new(&launch.root).join(Doorbells::FILE),
        sc.graph.len(),
    )
    .map_err(|e| e.to_string())
}

/// A test process: sends, every few milliseconds until stopped, frames that claim to come
/// from `victim` to each of its out-neighbours, sealed with a key it made up.
fn forger(launch: &secest_ipc::wire::Launch, parent: i32) -> Result<(), String> {
    let Endpoint::Node(victim) = launch.role else {
        return Err("the forger needs a node to impersonate".into());
    };
    let (sc, _) = child::rebuild(launch)?;
    let cfg = run_config(&launch.prefix, &launch.root).map_err(|e| e.to_string())?;
    let bus = Bus::new(&cfg, &format!("forger-{victim}"), doorbells(launch, &sc)?)
        .map_err(|e| e.to_string())?;
    if let Some(len) = std::env::var("SECEST_FORGE_BYTES")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
    {
        return oversized(launch, parent, &sc, &bus, victim, len, &[0x42u8; 32]);
    }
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

/// The forger's other mode (`SECEST_FORGE_BYTES=LEN`): one well-formed frame of about `LEN`
/// bytes (its body that long) in `victim`'s name to its first out-neighbour, the plant and
/// the orchestrator, over publishers of its own whose slices are that large (iceoryx2 lets a
/// publisher choose its own maximum), then it idles until stopped. A receiver that decoded it
/// would allocate `LEN` bytes.
fn oversized(
    launch: &secest_ipc::wire::Launch,
    parent: i32,
    sc: &secest::sim::Scenario,
    bus: &Bus,
    victim: u32,
    len: usize,
    key: &secest_ipc::wire::Key,
) -> Result<(), String> {
    let layout = Layout::new(sc, launch.window);
    let targets: Vec<Endpoint> = sc
        .graph
        .out_neighbours(victim as usize)
        .iter()
        .take(1)
        .map(|&j| Endpoint::Node(j as u32))
        .chain([Endpoint::Plant, Endpoint::Orchestrator])
        .collect();
    let mut outs = Vec::new();
    for to in targets {
        let o = bus
            .outbox(to, layout.caps(to), len + 128, Ring::Always)
            .map_err(|e| format!("an outbox to {to}: {e}"))?;
        outs.push((to, o, false));
    }
    while child::parent_alive(parent) {
        for (to, o, sent) in &mut outs {
            if !*sent && o.connected() {
                let f = Frame::seal_bytes(
                    key,
                    launch.run,
                    0,
                    Endpoint::Node(victim),
                    *to,
                    vec![0; len],
                );
                match o.send(&secest_ipc::wire::encode(&f)) {
                    Ok(_) => *sent = true,
                    Err(e) => eprintln!("secest-node forger: to {to}: {e}"),
                }
            }
        }
        if outs.iter().all(|(_, _, sent)| *sent) {
            // Tells a watching test that everything is sent (its name in /proc/PID/comm).
            child::set_name(c"forger-done");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}
