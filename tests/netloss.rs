//! Deadline timing across network namespaces with loss injected on the wire: the hosts
//! file's `frames = "udp"` sends every frame from a node to a node on another host as one
//! UDP datagram, and an nftables rule in every namespace drops a random `P` of the datagrams
//! to the nodes' ports (`numgen random`, as this kernel has no netem). Zenoh's TCP sessions
//! (measurements, reports, `Stop`, the counters) use the same port numbers over TCP and are
//! not touched, so the run is set up and ends as any other.
//!
//! What must match, exactly and statistically:
//! - a datagram carries one frame (never batched) and crosses exactly one output chain (the
//!   sender's namespace; the bridge namespace only forwards), so every dropped datagram is
//!   one round of one cross-host link that the receiver counts `lost`: the summary's lost
//!   count over the cross-host links is at least the rules' drop count, and exceeds it only by
//!   what the network did not do (a receiver that fell behind: a few at most);
//! - the drop count out of the datagrams sent is Binomial(sent, P), and the measured loss rate
//!   of the cross-host links is P within its Wilson interval. That interval is taken at
//!   z = 4, not the summary's 95 % (z = 1.96): at 95 % a correct implementation would fail
//!   one run in twenty; at z = 4 about one in 16,000, while the interval is still about
//!   +-1.2 points around P = 10 % for the ~10^4 frames of this run;
//! - links within a host (iceoryx2) lose nothing of what the rules do: their loss rate stays
//!   far below P (the rules hit only what crosses hosts);
//! - the regular nodes converge (the run's verdict) with a tenth of their cross-host frames
//!   erased, as the SW-LFSE memory promises.
//!
//! And with a delaying relay instead of loss (this kernel has no netem): every datagram to a
//! node on another host is redirected (nftables `dnat`) to a user-space relay in a fourth
//! namespace that sends it on after 2.5 periods; the receivers count those frames 2 rounds
//! late (the delay histogram), their memory uses them (a node with too few in-neighbours on
//! its own host still closes its consensus loop), and the regular nodes converge.
//!
//! Needs root, `ip` and `nft`; skipped with the reason elsewhere.

use secest_tests::netns::{nft_unavailable, Hosts};
use secest_tests::procs::{self, scratch, wait};
use serde_json::Value;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The injected loss, per mille (`numgen random mod 1000 < P`).
const LOSS_PER_MILLE: u64 = 100;
/// Hosts, and the base port of every host (node `i` receives datagrams on BASE + i).
const HOSTS: usize = 3;
const BASE: u16 = 17_400;

/// The Wilson score interval of `k` in `n` at `z` standard deviations.
fn wilson(k: u64, n: u64, z: f64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (n, p) = (n as f64, k as f64 / n as f64);
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

/// The ruleset of one namespace: count every datagram to a node's port, then drop a random
/// `LOSS_PER_MILLE` of them (and count those).
fn loss_rules(nodes: usize) -> String {
    let ports = format!("{BASE}-{}", BASE as usize + nodes - 1);
    format!(
        "table inet secest_loss {{\n  chain out {{\n    type filter hook output priority 0; policy accept;\n    udp dport {ports} counter comment \"sent\"\n    udp dport {ports} numgen random mod 1000 < {LOSS_PER_MILLE} counter drop comment \"dropped\"\n  }}\n}}\n"
    )
}

/// The hosts file of the three hosts (the first runs the orchestrator, started in it).
fn hosts_file(ns: &Hosts) -> String {
    let mut hosts = String::from("plant = \"h1\"\nframes = \"udp\"\n");
    for i in 0..HOSTS {
        hosts.push_str(&format!(
            "\n[[host]]\nname = \"h{i}\"\nlisten = \"tcp/{}:{BASE}\"\n",
            Hosts::addr_of(i)
        ));
        if i > 0 {
            let q: Vec<String> = ns.exec(i).iter().map(|a| format!("\"{a}\"")).collect();
            hosts.push_str(&format!("exec = [{}]\n", q.join(", ")));
        }
    }
    hosts
}

/// Runs quickstart over the hosts with `args`; returns the exit status and stderr.
fn run_quickstart(
    ns: &Hosts,
    dir: &std::path::Path,
    args: &[&str],
    out: &std::path::Path,
) -> (std::process::ExitStatus, String) {
    let hf = dir.join("hosts.toml");
    std::fs::write(&hf, hosts_file(ns)).expect("writing the hosts file");
    let mut cmd = std::process::Command::new(procs::orchestrator());
    ns.command(0, &mut cmd);
    let child = cmd
        .arg("run")
        .arg("quickstart")
        .args(args)
        .arg("--hosts")
        .arg(&hf)
        .arg("--out")
        .arg(out)
        .args(["--quiet", "--stall-timeout", "30"])
        .env("SECEST_RUN_DIR", dir.join("runs"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("starting the orchestrator");
    let (st, _, err) = wait(child, "a run across namespaces", Duration::from_secs(120));
    (st, err)
}

fn summary(out: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary.json"))
        .expect("summary parses")
}

/// Node `i`'s host (round-robin placement).
fn host_of(n: u64) -> usize {
    n as usize % HOSTS
}

#[test]
fn injected_wire_loss_is_measured_as_lost_frames() {
    if let Some(why) = nft_unavailable() {
        eprintln!("skipped: {why}");
        return;
    }
    let _guard = procs::serial();
    let ns = Hosts::new(HOSTS).expect("namespaces");
    let nodes = 12; // the quickstart's
    for i in 0..HOSTS {
        ns.nft(i, &loss_rules(nodes)).expect("loss rules");
    }
    let dir = scratch("netloss");
    let out = dir.join("out");
    // Lockstep allows no loss: datagrams are refused before anything starts.
    let (st, err) = run_quickstart(&ns, &dir, &["--rounds", "10"], &dir.join("refused"));
    assert_eq!(st.code(), Some(2), "lockstep with frames = udp: {err}");
    assert!(
        err.contains("frames = \"udp\" is for --timing deadline only"),
        "{err}"
    );
    assert!(!dir.join("refused/summary.json").exists());

    let rounds = 300u64;
    let (st, err) = run_quickstart(&ns, &dir, &["--timing", "deadline", "--period", "10"], &out);
    assert!(st.success(), "exit {st}; stderr:\n{err}");
    let s = summary(&out);
    assert_eq!(s["processes"]["rounds_completed"], rounds);
    assert_eq!(s["converged"], true, "{}", s["final_max_mode_error"]);
    let d = &s["processes"]["deadline"];
    assert_eq!(
        d["unreported_links"].as_array().map(Vec::len),
        Some(0),
        "{d}"
    );
    // Regular senders' frames were lost beyond the scenario's channel: Theorem 1 is checked
    // with the delay bound the receivers measured (the guarantee holds), never above it.
    assert_eq!(s["guarantee_holds"], true);
    secest_tests::assert_measured_theorem1(&s, None);
    eprintln!(
        "measured window {} (scenario's T = 3), theorem1 {}",
        s["theorem1"]["window"], s["theorem1"]
    );

    // What the rules did: datagrams sent to the nodes' ports, and dropped.
    let (mut sent, mut dropped) = (0, 0);
    for i in 0..HOSTS {
        let c = ns.nft_counters(i).expect("counters");
        sent += c.get("sent").copied().expect("the sent counter");
        dropped += c.get("dropped").copied().expect("the dropped counter");
    }
    // What the receivers counted, on links across hosts and within one (round-robin
    // placement: node i on host i mod 3).
    let host = host_of;
    let (mut cross, mut within) = ([0u64; 2], [0u64; 2]); // [rounds, lost]
    for l in d["per_link"].as_array().expect("per_link") {
        let late: u64 = l["late"].as_array().expect("late").iter().map(u).sum();
        let lost = u(&l["lost"]);
        let counted = u(&l["on_time"]) + late + lost;
        assert_eq!(counted, rounds, "every round counted once: {l}");
        let t = if host(u(&l["from"])) == host(u(&l["to"])) {
            &mut within
        } else {
            &mut cross
        };
        t[0] += counted;
        t[1] += lost;
    }
    let p = LOSS_PER_MILLE as f64 / 1000.0;
    let report = format!(
        "datagrams sent {sent}, dropped {dropped}; cross-host links: {} rounds, {} lost; within hosts: {} rounds, {} lost",
        cross[0], cross[1], within[0], within[1]
    );
    eprintln!("{report}");
    // Every cross-host frame was a datagram through the rules (the first rounds' frames
    // included: none is sent before the epoch).
    assert!(cross[0] > 1000 && within[0] > 0, "{report}");
    assert_eq!(
        sent, cross[0],
        "one datagram per cross-host frame: {report}"
    );
    // The rules drop at the injected rate.
    let [lo, hi] = wilson(dropped, sent, 4.0);
    assert!(lo <= p && p <= hi, "drop rate {lo}..{hi} vs {p}: {report}");
    // Every drop is a lost frame; beyond the drops, at most 1 in 5,000 rounds (3 here) was
    // lost for other reasons (a receiver more than the window behind the 10 ms clock;
    // measured: none). Round 0's frames used to go out at the launch and be lost to peers
    // whose socket was not bound yet: 9 here, which the earlier bound of 0.5 % let through.
    assert!(
        cross[1] >= dropped,
        "a dropped frame was not counted lost: {report}"
    );
    assert!(
        cross[1] - dropped <= cross[0] / 5000,
        "losses the rules did not make: {report}"
    );
    // The measured loss rate is the injected one.
    let [lo, hi] = wilson(cross[1], cross[0], 4.0);
    assert!(lo <= p && p <= hi, "measured {lo}..{hi} vs {p}: {report}");
    // Within a host nothing is dropped by the rules.
    let [_, hi] = wilson(within[1], within[0], 4.0);
    assert!(hi < p / 2.0, "within hosts: {report}");
    // The summary's totals are the sum of its links, with its 95 % interval.
    let net = &d["network"];
    assert_eq!(u(&net["lost"]), cross[1] + within[1], "{net}");
    assert_eq!(u(&net["frames"]), cross[0] + within[0], "{net}");
    let ci = net["loss_ci95"].as_array().expect("loss_ci95");
    let want = wilson(
        cross[1] + within[1],
        cross[0] + within[0],
        1.959_963_984_540_054,
    );
    for (got, want) in ci.iter().zip(want) {
        let got = got.as_f64().expect("a bound");
        assert!((got - want).abs() < 1e-9, "{net} vs {want}");
    }
}

/// A user-space relay in host `host`'s namespace: every datagram that comes to `listen` is
/// sent on to `to` after `delay` (what netem would do; this kernel has none). Ends when
/// `stop` is set; returns how many datagrams it forwarded.
fn relay(
    ns: &Hosts,
    host: usize,
    listen: SocketAddr,
    to: SocketAddr,
    delay: Duration,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<Result<Result<u64, String>, String>> {
    ns.run_in(host, move || {
        let sock = UdpSocket::bind(listen).map_err(|e| format!("relay on {listen}: {e}"))?;
        sock.set_read_timeout(Some(Duration::from_micros(500)))
            .map_err(|e| format!("relay on {listen}: {e}"))?;
        let mut held: std::collections::VecDeque<(Instant, Vec<u8>)> = Default::default();
        let mut buf = vec![0u8; 65_536];
        let mut forwarded = 0u64;
        while !stop.load(Ordering::Relaxed) {
            if let Ok(n) = sock.recv(&mut buf) {
                held.push_back((Instant::now() + delay, buf[..n].to_vec()));
            }
            while held.front().is_some_and(|(due, _)| *due <= Instant::now()) {
                if let Some((_, d)) = held.pop_front() {
                    let _ = sock.send_to(&d, to);
                    forwarded += 1;
                }
            }
        }
        Ok(forwarded)
    })
}

#[test]
fn frames_delayed_by_a_relay_are_late_and_used_by_the_memory() {
    if let Some(why) = nft_unavailable() {
        eprintln!("skipped: {why}");
        return;
    }
    let _guard = procs::serial();
    // Three hosts for the run, a fourth for the relay.
    let ns = Hosts::new(HOSTS + 1).expect("namespaces");
    let nodes = 12u16; // the quickstart's
    let relay_addr = Hosts::addr_of(HOSTS);
    let ports = format!("{BASE}-{}", BASE + nodes - 1);
    for i in 0..HOSTS {
        ns.nft(
            i,
            &format!(
                "table ip secest_delay {{\n  chain out {{\n    type nat hook output priority -100; policy accept;\n    udp dport {ports} dnat to {relay_addr}\n  }}\n}}\n"
            ),
        )
        .expect("redirect rules");
    }
    // 2.5 periods: the frame of round s, sent when round s begins, comes in the middle of the
    // receiver's round s + 2 (late by 2), or in s + 3 when someone ran late. A delay of
    // exactly k periods would land on the boundary of two rounds (measured: a fifth of the
    // frames counted k - 1 rounds late, the rest k).
    // On a loaded machine a receiver that fell behind reads it in s + 1 (seen in CI with
    // another build on the other core: 14 % late by 1): late by 1 to 3 counts as the
    // relay's delay; what it may not be is on time.
    let (period_ms, delay_ms, delay_rounds) = (10u64, 25u64, 2u64);
    let stop = Arc::new(AtomicBool::new(false));
    let relays: Vec<_> = (0..nodes)
        .map(|i| {
            let port = BASE + i;
            let listen = SocketAddr::new(relay_addr.parse().expect("an address"), port);
            let to = SocketAddr::new(
                Hosts::addr_of(host_of(i as u64))
                    .parse()
                    .expect("an address"),
                port,
            );
            relay(
                &ns,
                HOSTS,
                listen,
                to,
                Duration::from_millis(delay_ms),
                stop.clone(),
            )
        })
        .collect();
    let dir = scratch("netdelay");
    let out = dir.join("out");
    let period = period_ms.to_string();
    let (st, err) = run_quickstart(
        &ns,
        &dir,
        &["--timing", "deadline", "--period", &period],
        &out,
    );
    stop.store(true, Ordering::Relaxed);
    let forwarded: u64 = relays
        .into_iter()
        .map(|r| match r.join() {
            Ok(Ok(Ok(n))) => n,
            other => panic!("a relay failed: {other:?}"),
        })
        .sum();
    assert!(st.success(), "exit {st}; stderr:\n{err}");
    let s = summary(&out);
    let rounds = 300u64;
    assert_eq!(s["processes"]["rounds_completed"], rounds);
    assert_eq!(s["converged"], true, "{}", s["final_max_mode_error"]);
    let d = &s["processes"]["deadline"];
    // Cross-host links: late by the relay's delay in rounds, hardly ever on time.
    let (mut cross, mut near, mut on_time_cross) = (0u64, 0u64, 0u64);
    let (mut within, mut on_time_within) = (0u64, 0u64);
    let mut histogram = vec![0u64; 16];
    // Per node: in-neighbours on its own host.
    let mut same_host_in = vec![0usize; nodes as usize];
    for l in d["per_link"].as_array().expect("per_link") {
        let (from, to) = (u(&l["from"]), u(&l["to"]));
        let late: Vec<u64> = l["late"].as_array().expect("late").iter().map(u).collect();
        let counted = u(&l["on_time"]) + late.iter().sum::<u64>() + u(&l["lost"]);
        assert_eq!(counted, rounds, "every round counted once: {l}");
        if host_of(from) == host_of(to) {
            within += counted;
            on_time_within += u(&l["on_time"]);
            same_host_in[to as usize] += 1;
        } else {
            cross += counted;
            on_time_cross += u(&l["on_time"]);
            let d = delay_rounds as usize;
            near += late[d - 2] + late[d - 1] + late[d];
            for (h, n) in histogram.iter_mut().zip(&late) {
                *h += n;
            }
        }
    }
    let report = format!(
        "relay forwarded {forwarded}; cross-host: {cross} rounds, {near} late by {} to {} rounds, {on_time_cross} on time (late by 1, 2, .. rounds: {histogram:?}); within hosts: {within} rounds, {on_time_within} on time",
        delay_rounds - 1,
        delay_rounds + 1
    );
    eprintln!("{report}");
    assert_eq!(
        forwarded, cross,
        "every cross-host frame went through the relay: {report}"
    );
    assert!(
        near * 10 >= cross * 9,
        "late by the relay's delay: {report}"
    );
    assert!(
        on_time_cross * 100 <= cross,
        "on time despite the relay: {report}"
    );
    assert!(on_time_within * 10 >= within * 9, "within hosts: {report}");
    // The memory uses the late frames: a regular node with fewer than 2f + 1 = 3
    // in-neighbours on its own host gets its consensus values only from late frames, and
    // still closes its loop (rarely open loop: only before the first ones came in).
    let roles = s["per_node"].as_array().expect("per_node");
    let needy: Vec<usize> = (0..nodes as usize)
        .filter(|&i| same_host_in[i] < 3 && roles[i]["role"] == "regular")
        .filter(|&i| d["per_node"][i]["open_loop_fraction"].is_number())
        .collect();
    assert!(
        !needy.is_empty(),
        "no node depends on late frames: {same_host_in:?}"
    );
    for i in needy {
        let open = d["per_node"][i]["open_loop_fraction"]
            .as_f64()
            .expect("a fraction");
        eprintln!(
            "node {i}: {} in-neighbours on its host, open loop {open}",
            same_host_in[i]
        );
        assert!(open < 0.1, "node {i} ran open loop {open}: {report}");
    }
}
