//! `secest-plant`: the plant as its own process, a thin driver around
//! [`secest_ipc::protocol::PlantMachine`] (which runs `x[k+1] = A x[k]` with the simulator's
//! code, sends each node its own `y_i[k]` and the orchestrator `x[k]`, and keeps at most
//! `window` rounds ahead of the last round the orchestrator has recorded).
//!
//! It opens its inbox and one outbox per node and to the orchestrator, then loops: drain the
//! inbox into the machine, send what it produces, sleep on its doorbell. What its outboxes
//! lose (a full queue, a dead recipient) is counted and reported on `Stop` with the IPC
//! losses; in lockstep a lost measurement would also stall its node, which the
//! orchestrator's stall watchdog reports.

use secest_ipc::bus::{run_config, since_epoch, until, Bus, Doorbells, Layout, Outbox};
use secest_ipc::child;
use secest_ipc::protocol::{PlantMachine, Timing};
use secest_ipc::wire::Endpoint;
use std::collections::BTreeMap;
use std::process::ExitCode;
use std::time::Duration;

fn main() -> ExitCode {
    child::main("secest-plant", run)
}

fn run() -> Result<(), String> {
    let parent = child::parent_pid();
    let launch = child::read_launch()?;
    if launch.role != Endpoint::Plant {
        return Err(format!("launched as {}, expected the plant", launch.role));
    }
    child::fault_point(Endpoint::Plant, "launch");
    let (sc, _) = child::rebuild(&launch)?;
    let mut machine = PlantMachine::new(&sc, launch.run, launch.window, &child::key_map(&launch))?;
    // Deadline timing: round `k` is published at `k period` after the epoch.
    machine.set_timing(launch.timing);
    let epoch = match launch.timing {
        Timing::Deadline { epoch_unix_ns, .. } => Some(epoch_unix_ns),
        Timing::Lockstep => None,
    };
    let cfg = run_config(&launch.prefix, &launch.root).map_err(|e| e.to_string())?;
    let bells = Doorbells::open(
        &std::path::Path::new(&launch.root).join(Doorbells::FILE),
        sc.graph.len(),
    )
    .map_err(|e| e.to_string())?;
    let bus = Bus::new(&cfg, "plant", bells).map_err(|e| e.to_string())?;
    let layout = Layout::new(&sc, launch.window);
    // In a run that spans hosts: Zenoh to the endpoints on other hosts. (What the network
    // loses on the way to the plant, `Progress`, would stall it: the stall watchdog reports it.)
    let bus = layout
        .attach_net(bus, launch.net.as_ref(), Endpoint::Plant)
        .map_err(|e| e.to_string())?;
    let mailbox = layout
        .mailbox(&bus, Endpoint::Plant)
        .map_err(|e| e.to_string())?;
    child::fault_point(Endpoint::Plant, "inbox");
    let mut outs: BTreeMap<Endpoint, Outbox> = BTreeMap::new();
    for to in (0..sc.graph.len())
        .map(|i| Endpoint::Node(i as u32))
        .chain([Endpoint::Orchestrator])
    {
        let o = layout
            .outbox(&bus, Endpoint::Plant, to)
            .map_err(|e| e.to_string())?;
        outs.insert(to, o);
    }
    child::fault_point(Endpoint::Plant, "handshake");
    // No waiting for the nodes to open their inboxes: each outbox holds what is sent before
    // that (at most `window` rounds) and sends it once they have; a dead node's is dropped.
    let mut sent_any = false;
    let mut past_round0 = false;
    let mut watch = child::ParentWatch::new(parent);
    loop {
        mailbox
            .drain(|bytes| machine.handle_frame(bytes))
            .map_err(|e| e.to_string())?;
        if machine.is_stopped() {
            // Its refusal counters, then exit.
            while let Some((to, bytes)) = machine.poll_transmit() {
                if let Some(o) = outs.get_mut(&to) {
                    let _ = o.post(bytes);
                }
            }
            return Ok(());
        }
        if let Some(e) = epoch {
            machine.handle_timeout(since_epoch(e));
        }
        machine.drive();
        while let Some((to, bytes)) = machine.poll_transmit() {
            if let Some(o) = outs.get_mut(&to) {
                machine.note_losses(o.post(bytes));
            }
            sent_any = true;
        }
        for (to, o) in outs.iter_mut() {
            if machine.is_dead(*to) {
                o.forget();
            }
            machine.note_losses(o.flush());
        }
        if sent_any && !past_round0 {
            child::fault_point(Endpoint::Plant, "round0");
            past_round0 = true;
        }
        if watch.gone() {
            return Err("the orchestrator is gone".into());
        }
        let held = outs.values().any(|o| o.held() > 0);
        let most = Duration::from_millis(if held { 2 } else { 50 });
        let sleep = match epoch {
            Some(e) => until(machine.poll_timeout(), e, most),
            None => most,
        };
        watch.slept(
            mailbox
                .wait(machine.wanted(), sleep)
                .map_err(|e| e.to_string())?,
        );
    }
}
