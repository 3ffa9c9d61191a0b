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
//! Needs root, `ip` and `nft`; skipped with the reason elsewhere.

use secest_tests::netns::{nft_unavailable, Hosts};
use secest_tests::procs::{self, scratch, wait};
use serde_json::Value;
use std::time::Duration;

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
    let hf = dir.join("hosts.toml");
    std::fs::write(&hf, &hosts).expect("writing the hosts file");
    let out = dir.join("out");
    let run = |args: &[&str], out: &std::path::Path| {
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
        wait(child, "a run across namespaces", Duration::from_secs(120))
    };

    // Lockstep allows no loss: datagrams are refused before anything starts.
    let (st, _, err) = run(&["--rounds", "10"], &dir.join("refused"));
    assert_eq!(st.code(), Some(2), "lockstep with frames = udp: {err}");
    assert!(
        err.contains("frames = \"udp\" is for --timing deadline only"),
        "{err}"
    );
    assert!(!dir.join("refused/summary.json").exists());

    let rounds = 300u64;
    let (st, _, err) = run(&["--timing", "deadline", "--period", "10"], &out);
    assert!(st.success(), "exit {st}; stderr:\n{err}");
    let s: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("summary.json")).expect("summary.json"),
    )
    .expect("summary parses");
    assert_eq!(s["processes"]["rounds_completed"], rounds);
    assert_eq!(s["converged"], true, "{}", s["final_max_mode_error"]);
    let d = &s["processes"]["deadline"];
    assert_eq!(
        d["unreported_links"].as_array().map(Vec::len),
        Some(0),
        "{d}"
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
    let host = |n: u64| n as usize % HOSTS;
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
    // Every drop is a lost frame; beyond the drops, at most 0.5 % of the rounds were lost
    // for other reasons (a receiver that fell behind on a loaded machine).
    assert!(
        cross[1] >= dropped,
        "a dropped frame was not counted lost: {report}"
    );
    assert!(
        cross[1] - dropped <= cross[0] / 200,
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
