//! Fuzz targets for every decoder that reads bytes from another process: frames (`decode`,
//! `peek_route`, the bodies, the MAC), the launch spec a child reads on stdin, and the
//! protocol machines (`NodeMachine`, `PlantMachine`, `Recorder`: their `handle_frame` runs the
//! protocol's gate, then acts on the body).
//!
//! They are proptest properties, so they run on stable and a bounded run is part of the test
//! suite. Inputs are purely arbitrary bytes, structure-aware mutations of real frames and
//! launch specs encoded by the code itself (bit flips, inserted, removed and overwritten
//! bytes, truncation, extension, length prefixes and other varints set to edge values up to
//! `2^64 - 1`, floats set to NaN and infinities), and *authentic* frames with arbitrary
//! contents, sealed with the right key: a Byzantine node holds valid keys and can send
//! anything authentic, which is what a MAC cannot refuse.
//!
//! `SECEST_FUZZ_CASES=N` runs every target for `N` cases (the defaults keep the suite fast);
//! `SECEST_FUZZ_SEED=S` changes the runner's seed (fixed otherwise, so CI sees the same cases).
//! A long run: `SECEST_FUZZ_CASES=100000 cargo test --release -p secest-ipc --test fuzz`.

use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngSeed};
use secest::sim::{Design, Scenario};
use secest::trace::ErrorTrace;
use secest_ipc::child::rebuild;
use secest_ipc::protocol::harness::harness_keys;
use secest_ipc::protocol::{
    keys_for, max_inbound_len, Keys, NodeMachine, PlantMachine, Recorder, Transmit,
};
use secest_ipc::wire::{
    decode, encode, peek_route, Body, Endpoint, Frame, Launch, Refusals, WireLink, WireStats,
};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::{Arc, OnceLock};
use std::time::Duration;

// ---------------------------------------------------------------------------------------
// The runner.

/// `cases` unless `SECEST_FUZZ_CASES` says otherwise.
fn config(cases: u32) -> Config {
    let env = |name: &str| std::env::var(name).ok().and_then(|v| v.parse::<u64>().ok());
    Config {
        cases: env("SECEST_FUZZ_CASES").map_or(cases, |n| n.min(u64::from(u32::MAX)) as u32),
        rng_seed: RngSeed::Fixed(env("SECEST_FUZZ_SEED").unwrap_or(0x0F02_25EC)),
        failure_persistence: None,
        ..Config::default()
    }
}

// ---------------------------------------------------------------------------------------
// Allocation accounting: the largest single allocation a thread asked for, so that a decode
// of a claimed-huge length is seen to allocate nothing of that size (proptest runs each test
// on its own thread; other tests' allocations are not counted).

struct Counting;

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

fn note(size: usize) {
    let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
}

// SAFETY: every call is forwarded to the system allocator unchanged; the thread-local is a
// const-initialised `Cell` (no allocation, no reentrancy).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// `f()` and the largest single allocation it made.
fn largest_allocation<R>(f: impl FnOnce() -> R) -> (R, usize) {
    LARGEST.with(|l| l.set(0));
    let r = f();
    (r, LARGEST.with(|l| l.get()))
}

/// What a decode of `len` input bytes may allocate at once: serde preallocates at most 1 MiB
/// for a sequence whatever length it claims, and a value is never larger than a few times
/// its encoding (bincode packs an `Endpoint` or a `u64` into one byte).
fn decode_bound(len: usize) -> usize {
    (1 << 20) + 64 * len
}

/// Every decoder of the runtime on `bytes`: none may panic or allocate beyond the bound.
fn decode_everything(bytes: &[u8]) {
    let (_, largest) = largest_allocation(|| {
        let _ = peek_route(bytes);
        if let Ok(f) = decode::<Frame>(bytes) {
            // What decodes re-encodes to something that decodes to the same frame (bincode
            // accepts non-minimal varints, so the bytes themselves may differ).
            assert_eq!(decode::<Frame>(&encode(&f)).as_ref(), Ok(&f));
            let _ = f.open();
        }
        if let Ok(b) = decode::<Body>(bytes) {
            let again = encode(&b);
            assert_eq!(decode::<Body>(&again).map(|b| encode(&b)), Ok(again));
        }
        let _ = decode::<Launch>(bytes);
        let _ = decode::<Endpoint>(bytes);
    });
    assert!(
        largest <= decode_bound(bytes.len()),
        "decoding {} bytes allocated {largest} bytes at once",
        bytes.len()
    );
}

// ---------------------------------------------------------------------------------------
// Inputs.

/// Anything that can sit in an `f64` slot.
fn float() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(-f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::MAX),
        Just(-f64::MAX),
        Just(f64::MIN_POSITIVE),
        Just(-0.0),
        Just(1e300),
        any::<f64>(),
        -10.0..10.0f64,
    ]
}

/// Value vectors of the right length `n` (often) or any other.
fn floats(n: usize) -> impl Strategy<Value = Vec<f64>> {
    prop_oneof![
        3 => prop::collection::vec(float(), n),
        1 => prop::collection::vec(float(), 0..3 * n + 3),
    ]
}

/// Integers at the edges, where arithmetic overflows.
fn edge_u64() -> impl Strategy<Value = u64> {
    prop_oneof![
        0..8u64,
        Just(250),
        Just(251),
        Just(u64::from(u32::MAX)),
        Just(1 << 40),
        Just(1 << 63),
        Just(u64::MAX - 1),
        Just(u64::MAX),
        any::<u64>(),
    ]
}

fn refusals() -> impl Strategy<Value = Refusals> {
    prop::array::uniform5(edge_u64()).prop_map(|[a, b, c, d, e]| Refusals {
        undecodable: a,
        wrong_run: b,
        bad_mac: c,
        oversized: d,
        replayed: e,
    })
}

fn stats() -> impl Strategy<Value = Body> {
    (
        prop::array::uniform8(edge_u64()),
        refusals(),
        prop::collection::vec((0..16u32, prop::array::uniform5(edge_u64())), 0..6),
    )
        .prop_map(|(s, refused, links)| Body::Stats {
            stats: WireStats {
                node: secest::node::NodeStats {
                    messages: s[0],
                    undecodable: s[1],
                    malformed: s[2],
                    future_stamps: s[3],
                    non_finite_values: s[4],
                    open_loop_updates: s[5],
                    held_updates: s[6],
                },
                refused,
                ipc_losses: s[7],
            },
            links: links
                .into_iter()
                .map(|(from, c)| WireLink {
                    from,
                    counts: secest::channel::LinkCounts {
                        sent: c[0],
                        on_time: c[1],
                        delayed: c[2],
                        dropped: c[3],
                        in_flight: c[4],
                    },
                })
                .collect(),
        })
}

/// Every body, with contents a hostile sender could choose (`n`: the state dimension).
fn body(n: usize, nodes: usize) -> impl Strategy<Value = Body> {
    prop_oneof![
        4 => (edge_u64(), floats(n)).prop_map(|(stamp, values)| Body::Estimate { stamp, values }),
        1 => prop::collection::vec(any::<u8>(), 0..40).prop_map(Body::Garbage),
        1 => Just(Body::Nothing),
        2 => floats(2).prop_map(Body::Measurement),
        2 => floats(n).prop_map(Body::Truth),
        2 => floats(n).prop_map(Body::Report),
        2 => (floats(n), floats(n * nodes)).prop_map(|(x, estimates)| Body::Omniscient { x, estimates }),
        1 => Just(Body::Progress),
        1 => prop_oneof![0..nodes as u32 + 2, any::<u32>()].prop_map(|node| Body::Dead { node }),
        1 => stats(),
        1 => Just(Body::Stop),
        1 => refusals().prop_map(Body::Refused),
        1 => edge_u64().prop_map(Body::PlantLosses),
    ]
}

/// A round stamp: mostly the first rounds, sometimes the last ones or an edge value.
fn round(rounds: u64) -> impl Strategy<Value = u64> {
    prop_oneof![
        6 => 0..4u64,
        1 => Just(rounds - 1),
        1 => Just(rounds),
        1 => edge_u64(),
    ]
}

/// One change to an encoded value.
#[derive(Clone, Debug)]
enum Mutation {
    Flip {
        at: Index,
        bit: u8,
    },
    Set {
        at: Index,
        byte: u8,
    },
    Insert {
        at: Index,
        bytes: Vec<u8>,
    },
    Remove {
        at: Index,
        len: u8,
    },
    Truncate {
        at: Index,
    },
    Extend {
        bytes: Vec<u8>,
    },
    /// Overwrites the bytes at `at` with a bincode varint (a length prefix, a round, a stamp,
    /// a variant index), whatever was there.
    Varint {
        at: Index,
        value: u64,
    },
    /// Overwrites eight bytes at `at` with a float.
    Float {
        at: Index,
        value: f64,
    },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        3 => (any::<Index>(), 0..8u8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
        2 => (any::<Index>(), any::<u8>()).prop_map(|(at, byte)| Mutation::Set { at, byte }),
        1 => (any::<Index>(), prop::collection::vec(any::<u8>(), 1..9))
            .prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
        1 => (any::<Index>(), 1..9u8).prop_map(|(at, len)| Mutation::Remove { at, len }),
        1 => any::<Index>().prop_map(|at| Mutation::Truncate { at }),
        1 => prop::collection::vec(any::<u8>(), 1..17).prop_map(|bytes| Mutation::Extend { bytes }),
        3 => (any::<Index>(), edge_u64()).prop_map(|(at, value)| Mutation::Varint { at, value }),
        1 => (any::<Index>(), float()).prop_map(|(at, value)| Mutation::Float { at, value }),
    ]
}

fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    prop::collection::vec(mutation(), 1..5)
}

/// bincode's varint (the standard configuration) of `v`.
fn varint(v: u64) -> Vec<u8> {
    match v {
        0..=250 => vec![v as u8],
        251..=0xffff => [&[251u8][..], &(v as u16).to_le_bytes()].concat(),
        0x1_0000..=0xffff_ffff => [&[252u8][..], &(v as u32).to_le_bytes()].concat(),
        _ => [&[253u8][..], &v.to_le_bytes()].concat(),
    }
}

fn overwrite(bytes: &mut Vec<u8>, at: usize, with: &[u8]) {
    let end = (at + with.len()).min(bytes.len());
    bytes.splice(at..end, with.iter().copied());
}

fn mutate(mut bytes: Vec<u8>, ms: &[Mutation]) -> Vec<u8> {
    for m in ms {
        let at = |i: &Index, len: usize| if len == 0 { 0 } else { i.index(len) };
        let len = bytes.len();
        match m {
            Mutation::Flip { at: i, bit } => {
                if len > 0 {
                    bytes[at(i, len)] ^= 1 << bit;
                }
            }
            Mutation::Set { at: i, byte } => {
                if len > 0 {
                    bytes[at(i, len)] = *byte;
                }
            }
            Mutation::Insert { at: i, bytes: b } => {
                let p = at(i, len + 1);
                bytes.splice(p..p, b.iter().copied());
            }
            Mutation::Remove { at: i, len: n } => {
                if len > 0 {
                    let p = at(i, len);
                    bytes.drain(p..(p + *n as usize).min(len));
                }
            }
            Mutation::Truncate { at: i } => bytes.truncate(at(i, len)),
            Mutation::Extend { bytes: b } => bytes.extend_from_slice(b),
            Mutation::Varint { at: i, value } => overwrite(&mut bytes, at(i, len), &varint(*value)),
            Mutation::Float { at: i, value } => {
                overwrite(&mut bytes, at(i, len), &value.to_le_bytes())
            }
        }
    }
    bytes
}

// ---------------------------------------------------------------------------------------
// The run the machines belong to.

const RUN: u64 = 0x5EC;

struct World {
    sc: Arc<Scenario>,
    design: Arc<Design>,
    keys: Keys,
    /// A regular node with in-neighbours, and a compromised one.
    regular: usize,
    compromised: usize,
}

fn world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        let text = scenario::embedded("quickstart").unwrap_or_default();
        let sc = scenario::parse(text, "quickstart")
            .unwrap_or_else(|e| panic!("{e}"))
            .scenario;
        let design = Design::new(&sc).unwrap_or_else(|e| panic!("{e}"));
        let keys = harness_keys(&sc.graph, 11);
        let regular = (0..sc.graph.len())
            .find(|&i| !sc.is_adversary(i) && sc.graph.in_neighbours(i).len() >= 3)
            .unwrap_or_else(|| panic!("no regular node with in-neighbours"));
        let compromised = sc.adversaries.first().map(|(a, _)| *a).unwrap_or(0);
        World {
            sc: Arc::new(sc),
            design: Arc::new(design),
            keys,
            regular,
            compromised,
        }
    })
}

fn dim() -> usize {
    world().sc.system.dim()
}

fn nodes() -> usize {
    world().sc.graph.len()
}

fn key(from: Endpoint, to: Endpoint) -> [u8; 32] {
    world().keys.get(&(from, to)).copied().unwrap_or([0; 32])
}

fn seal(from: Endpoint, to: Endpoint, round: u64, body: &Body) -> Vec<u8> {
    encode(&Frame::seal(&key(from, to), RUN, round, from, to, body))
}

/// One of the three machines, behind one interface: feed bytes, drive, collect.
#[allow(clippy::large_enum_variant)] // a few per case
enum Machine {
    Node(NodeMachine),
    Plant(PlantMachine),
    Recorder(Recorder),
}

impl Machine {
    fn new(me: Endpoint) -> Self {
        let w = world();
        let own = keys_for(&w.keys, me);
        match me {
            Endpoint::Node(i) => Machine::Node(
                NodeMachine::new(w.sc.clone(), w.design.clone(), RUN, i as usize, &own)
                    .unwrap_or_else(|e| panic!("{e}")),
            ),
            Endpoint::Plant => Machine::Plant(
                PlantMachine::new(&w.sc, RUN, 4, &own).unwrap_or_else(|e| panic!("{e}")),
            ),
            Endpoint::Orchestrator => {
                let trace = ErrorTrace::new(&w.sc, &w.design);
                Machine::Recorder(
                    Recorder::new(
                        w.sc.clone(),
                        &w.design,
                        RUN,
                        &own,
                        trace,
                        Duration::from_secs(60),
                        Duration::ZERO,
                    )
                    .unwrap_or_else(|e| panic!("{e}")),
                )
            }
        }
    }

    /// Hands `bytes` over and lets the machine act on them; what it sends, in order.
    fn feed(&mut self, bytes: &[u8]) -> Vec<Transmit> {
        match self {
            Machine::Node(m) => {
                m.handle_frame(bytes);
                if let Err(e) = m.drive() {
                    panic!("a frame made drive() fail: {e}; the frame: {bytes:?}");
                }
            }
            Machine::Plant(p) => {
                p.handle_frame(bytes);
                p.drive();
            }
            Machine::Recorder(r) => r.handle_frame(bytes, Duration::from_secs(1)),
        }
        self.drain()
    }

    fn drain(&mut self) -> Vec<Transmit> {
        let mut out = Vec::new();
        loop {
            let t = match self {
                Machine::Node(m) => m.poll_transmit(),
                Machine::Plant(p) => p.poll_transmit(),
                Machine::Recorder(r) => r.poll_transmit(),
            };
            match t {
                Some(t) => out.push(t),
                None => return out,
            }
        }
    }

    fn refused(&self) -> Refusals {
        match self {
            Machine::Node(m) => m.wire_stats().refused,
            Machine::Plant(p) => p.refusals(),
            Machine::Recorder(r) => r.refusals(),
        }
    }
}

/// Who sends to `me` in the run (the pairs `me` holds a key of as recipient).
fn senders(me: Endpoint) -> Vec<Endpoint> {
    world()
        .keys
        .keys()
        .filter(|(_, b)| *b == me)
        .map(|(a, _)| *a)
        .collect()
}

/// Every frame a machine sends is well formed: it decodes, is of this run, comes from `me`,
/// carries a MAC under the pair's key, and a report or estimate in it is finite and of the
/// state's dimension.
fn check_sent(me: Endpoint, out: &[Transmit]) {
    let n = world().sc.system.dim();
    for (to, bytes) in out {
        let f = decode::<Frame>(bytes).unwrap_or_else(|e| panic!("{me} sent garbage: {e}"));
        assert_eq!((f.run, f.from, f.to), (RUN, me, *to));
        assert!(f.verify(&key(me, *to)), "{me} -> {to}: bad MAC");
        match f.open() {
            Ok(Body::Report(v)) => {
                assert!(v.len() == n && v.iter().all(|x| x.is_finite()), "{v:?}")
            }
            Ok(Body::Estimate { values, .. }) if me != node_ep(world().compromised) => {
                assert!(
                    values.len() == n && values.iter().all(|x| x.is_finite()),
                    "{values:?}"
                )
            }
            Ok(_) => {}
            Err(_) => assert_eq!(me, node_ep(world().compromised), "only a garbage adversary"),
        }
    }
}

fn node_ep(i: usize) -> Endpoint {
    Endpoint::Node(i as u32)
}

/// Which machine: 0 a regular node, 1 the compromised node, 2 the plant, 3 the recorder.
fn target(which: u8) -> Endpoint {
    let w = world();
    match which % 4 {
        0 => node_ep(w.regular),
        1 => node_ep(w.compromised),
        2 => Endpoint::Plant,
        _ => Endpoint::Orchestrator,
    }
}

/// A valid frame of each kind its senders send `me` (and a few they do not), for the
/// mutation targets to start from.
fn seeds(me: Endpoint) -> Vec<Vec<u8>> {
    let w = world();
    let n = w.sc.system.dim();
    let nodes = w.sc.graph.len();
    let mut out = Vec::new();
    for from in senders(me) {
        let bodies = match (from, me) {
            (Endpoint::Node(_), Endpoint::Node(_)) => vec![
                Body::Estimate {
                    stamp: 0,
                    values: vec![0.5; n],
                },
                Body::Nothing,
                Body::Garbage(vec![0xff, 0xfe]),
            ],
            (Endpoint::Plant, Endpoint::Node(i)) => {
                vec![Body::Measurement(vec![
                    0.25;
                    w.sc.system.c(i as usize).nrows()
                ])]
            }
            (Endpoint::Plant, _) => vec![Body::Truth(vec![1.0; n])],
            (Endpoint::Orchestrator, _) => vec![
                Body::Omniscient {
                    x: vec![1.0; n],
                    estimates: vec![0.0; n * nodes],
                },
                Body::Dead { node: 1 },
                Body::Progress,
                Body::Stop,
            ],
            (Endpoint::Node(_), _) => vec![
                Body::Report(vec![0.0; n]),
                Body::Stats {
                    stats: WireStats::default(),
                    links: vec![WireLink {
                        from: 0,
                        counts: Default::default(),
                    }],
                },
            ],
        };
        for b in bodies {
            out.push(seal(from, me, 0, &b));
        }
    }
    out
}

/// Whether `bytes` get through the gate of `me` (replicated from the outside: decodes, run,
/// addressee, MAC under the claimed pair's key, size).
fn authentic(me: Endpoint, bytes: &[u8]) -> bool {
    if bytes.len() > max_inbound_len(&world().sc, me) {
        return false;
    }
    decode::<Frame>(bytes).is_ok_and(|f| {
        f.run == RUN && f.to == me && world().keys.get(&(f.from, me)).is_some_and(|k| f.verify(k))
    })
}

/// A valid opening of the run for `me`: what its senders send it in rounds `0..ROUNDS`, in
/// order, as `(sender, round, body)`.
fn valid_script(me: Endpoint) -> Vec<(Endpoint, u64, Body)> {
    let w = world();
    let n = w.sc.system.dim();
    let mut out = Vec::new();
    for k in 0..ROUNDS {
        match me {
            Endpoint::Node(i) => {
                let rows = w.sc.system.c(i as usize).nrows();
                out.push((
                    Endpoint::Plant,
                    k,
                    Body::Measurement(vec![0.1 * k as f64; rows]),
                ));
                if w.sc.is_adversary(i as usize) {
                    let omni = Body::Omniscient {
                        x: vec![1.0; n],
                        estimates: vec![0.5; n * w.sc.graph.len()],
                    };
                    out.push((Endpoint::Orchestrator, k, omni));
                }
                for &j in w.sc.graph.in_neighbours(i as usize) {
                    let est = Body::Estimate {
                        stamp: k,
                        values: vec![j as f64; n],
                    };
                    out.push((node_ep(j), k, est));
                }
            }
            Endpoint::Plant => out.push((Endpoint::Orchestrator, k, Body::Progress)),
            Endpoint::Orchestrator => {
                out.push((Endpoint::Plant, k, Body::Truth(vec![1.0; n])));
                for i in 0..w.sc.graph.len() {
                    out.push((node_ep(i), k, Body::Report(vec![i as f64; n])));
                }
            }
        }
    }
    out
}

/// Rounds of the valid openings.
const ROUNDS: u64 = 4;

/// The valid opening, sealed.
fn valid_schedule(me: Endpoint) -> Vec<Vec<u8>> {
    valid_script(me)
        .iter()
        .map(|(from, k, b)| seal(*from, me, *k, b))
        .collect()
}

/// How far a machine got: rounds stepped, produced or recorded.
fn progress(m: &Machine) -> u64 {
    match m {
        Machine::Node(n) => n.round_now(),
        Machine::Plant(p) => p.produced(),
        Machine::Recorder(r) => r.recorded(),
    }
}

/// A frame the gate must refuse, and the cause it must count (`None`: any one cause).
#[derive(Clone, Debug)]
enum Hostile {
    /// A structure-aware mutation of a frame of the schedule.
    Mutated(Index, Vec<Mutation>),
    /// Arbitrary bytes.
    Random(Vec<u8>),
    /// A bit of the MAC flipped.
    BadMac(Index, Index, u8),
    /// Sealed with the right key, for another run.
    OtherRun(Index, u64),
    /// Sealed with the right key, to another endpoint.
    OtherAddressee(Index, u32),
    /// Sealed under a made-up key.
    WrongKey(Index, [u8; 32]),
    /// Cut short.
    Truncated(Index, Index),
    /// Longer than anything the machine's senders can send it.
    Oversized(Index, u16),
}

fn hostile() -> impl Strategy<Value = Hostile> {
    prop_oneof![
        6 => (any::<Index>(), mutations()).prop_map(|(i, m)| Hostile::Mutated(i, m)),
        1 => prop::collection::vec(any::<u8>(), 0..200).prop_map(Hostile::Random),
        1 => (any::<Index>(), any::<Index>(), 0..8u8).prop_map(|(i, j, b)| Hostile::BadMac(i, j, b)),
        1 => (any::<Index>(), any::<u64>()).prop_map(|(i, r)| Hostile::OtherRun(i, r)),
        1 => (any::<Index>(), any::<u32>()).prop_map(|(i, t)| Hostile::OtherAddressee(i, t)),
        1 => (any::<Index>(), any::<[u8; 32]>()).prop_map(|(i, k)| Hostile::WrongKey(i, k)),
        1 => (any::<Index>(), any::<Index>()).prop_map(|(i, j)| Hostile::Truncated(i, j)),
        1 => (any::<Index>(), 1..2000u16).prop_map(|(i, e)| Hostile::Oversized(i, e)),
    ]
}

/// The bytes of `h` against the schedule `valid` of `me`, and the cause they must be counted
/// under (`None`: some cause).
fn hostile_bytes(me: Endpoint, valid: &[Vec<u8>], h: &Hostile) -> (Vec<u8>, Option<&'static str>) {
    let pick = |i: &Index| valid[i.index(valid.len())].clone();
    let frame = |i: &Index| decode::<Frame>(&pick(i)).unwrap_or_else(|e| panic!("{e}"));
    match h {
        Hostile::Mutated(i, ms) => (mutate(pick(i), ms), None),
        Hostile::Random(b) => (b.clone(), None),
        Hostile::BadMac(i, j, bit) => {
            let mut f = frame(i);
            f.mac[j.index(32)] ^= 1 << bit;
            (encode(&f), Some("bad_mac"))
        }
        Hostile::OtherRun(i, r) => {
            let f = frame(i);
            let run = if *r == RUN { RUN + 1 } else { *r };
            let g = Frame::seal_bytes(&key(f.from, f.to), run, f.round, f.from, f.to, f.body);
            (encode(&g), Some("wrong_run"))
        }
        Hostile::OtherAddressee(i, t) => {
            let f = frame(i);
            let to = match me {
                Endpoint::Node(m) if *t == m => Endpoint::Node(m.wrapping_add(1)),
                Endpoint::Node(_) => Endpoint::Node(*t),
                _ => Endpoint::Node(*t),
            };
            let g = Frame::seal_bytes(&key(f.from, me), RUN, f.round, f.from, to, f.body);
            (encode(&g), Some("wrong_run"))
        }
        Hostile::WrongKey(i, k) => {
            let f = frame(i);
            let k = if *k == key(f.from, me) {
                [0x42; 32]
            } else {
                *k
            };
            let g = Frame::seal_bytes(&k, RUN, f.round, f.from, me, f.body);
            (encode(&g), Some("bad_mac"))
        }
        Hostile::Truncated(i, at) => {
            let b = pick(i);
            let cut = at.index(b.len());
            (b[..cut].to_vec(), Some("undecodable"))
        }
        Hostile::Oversized(i, extra) => {
            let mut b = pick(i);
            b.resize(max_inbound_len(&world().sc, me) + *extra as usize, 0);
            (b, Some("oversized"))
        }
    }
}

fn cause(before: &Refusals, after: &Refusals) -> Vec<&'static str> {
    let mut c = Vec::new();
    for (name, a, b) in [
        ("undecodable", before.undecodable, after.undecodable),
        ("wrong_run", before.wrong_run, after.wrong_run),
        ("bad_mac", before.bad_mac, after.bad_mac),
        ("oversized", before.oversized, after.oversized),
        ("replayed", before.replayed, after.replayed),
    ] {
        for _ in a..b {
            c.push(name);
        }
    }
    c
}

/// A real launch spec, as the orchestrator writes it for the regular node.
fn launch() -> Launch {
    let w = world();
    let text = scenario::embedded("quickstart").unwrap_or_default();
    let me = node_ep(w.regular);
    Launch {
        run: RUN,
        prefix: "secest_fuzz_".into(),
        root: "/tmp/secest-fuzz".into(),
        scenario_text: text.into(),
        scenario_source: "quickstart".into(),
        seed: w.sc.seed,
        rounds: 20,
        allow_non_f_local: false,
        role: me,
        window: 4,
        net: None,
        timing: Default::default(),
        transport_fault: None,
        halt_at: None,
        keys: keys_for(&w.keys, me)
            .into_iter()
            .map(|((a, b), k)| (a, b, k))
            .collect(),
    }
}

// ---------------------------------------------------------------------------------------
// The targets. Each runs `cases` cases (or `SECEST_FUZZ_CASES`) with proptest's runner, then
// checks that its inputs reached what it means to test (a target whose inputs all fail at
// the first check would pass while testing nothing); `--nocapture` prints the figures.

/// Counters of what the inputs of a target reached.
#[derive(Default)]
struct Reach(std::cell::RefCell<std::collections::BTreeMap<&'static str, u64>>);

impl Reach {
    fn hit(&self, what: &'static str) {
        *self.0.borrow_mut().entry(what).or_insert(0) += 1;
    }
    fn get(&self, what: &str) -> u64 {
        self.0.borrow().get(what).copied().unwrap_or(0)
    }
}

fn fuzz<S: Strategy>(
    name: &str,
    cases: u32,
    strategy: S,
    test: impl Fn(S::Value, &Reach) -> Result<(), TestCaseError>,
) -> Reach {
    let config = config(cases);
    let total = config.cases;
    let mut runner = proptest::test_runner::TestRunner::new(config);
    let reach = Reach::default();
    quiet_panics();
    QUIET.with(|q| q.set(true));
    let result = runner.run(&strategy, |v| test(v, &reach));
    QUIET.with(|q| q.set(false));
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
    eprintln!("{name}: {total} cases, reached {:?}", reach.0.borrow());
    reach
}

thread_local! {
    static QUIET: Cell<bool> = const { Cell::new(false) };
}

/// While a target runs, the panics of its cases (caught by proptest, which reports the
/// minimal one) are not printed: shrinking would print hundreds.
fn quiet_panics() {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(|q| q.get()) {
                default(info)
            }
        }));
    });
}

/// `part` happened in at least `per_mille` of `cases`.
fn at_least(reach: &Reach, part: &str, cases: &str, per_mille: u64) {
    let (p, c) = (reach.get(part), reach.get(cases));
    assert!(
        p * 1000 >= c * per_mille,
        "only {p} of {c} inputs reached `{part}`"
    );
}

/// Arbitrary bytes: no decoder panics, none allocates beyond its bound, and what decodes
/// re-encodes to the same value.
#[test]
fn fuzz_arbitrary_bytes() {
    let r = fuzz(
        "fuzz_arbitrary_bytes",
        10000,
        prop_oneof![
            prop::collection::vec(any::<u8>(), 0..12),
            prop::collection::vec(any::<u8>(), 0..300),
            // Small values (variant indices, short lengths) and varint markers (251..=255)
            // are where bincode branches.
            prop::collection::vec(
                prop_oneof![3 => any::<u8>(), 2 => 0..4u8, 1 => 250..=255u8],
                0..300
            ),
        ],
        |bytes, r| {
            r.hit("cases");
            decode_everything(&bytes);
            if peek_route(&bytes).is_some() {
                r.hit("read as a frame's head");
            }
            if decode::<Body>(&bytes).is_ok() {
                r.hit("decoded as a body");
            }
            Ok(())
        },
    );
    at_least(&r, "read as a frame's head", "cases", 10);
}

/// Mutations of real frames (every body kind, every sender of every machine): no decoder
/// panics or over-allocates, and a mutated frame that still passes the MAC carries the very
/// fields that were sealed (only their encoding can differ: bincode accepts non-minimal
/// varints).
#[test]
fn fuzz_mutated_frames() {
    let r = fuzz(
        "fuzz_mutated_frames",
        10000,
        (0u8..4, any::<Index>(), mutations()),
        |(which, pick, ms), r| {
            r.hit("cases");
            let me = target(which);
            let seeds = seeds(me);
            let original = seeds[pick.index(seeds.len())].clone();
            let bytes = mutate(original.clone(), &ms);
            decode_everything(&bytes);
            if let Ok(f) = decode::<Frame>(&bytes) {
                r.hit("decoded as a frame");
                let o = decode::<Frame>(&original).unwrap_or_else(|e| panic!("{e}"));
                if world()
                    .keys
                    .get(&(f.from, f.to))
                    .is_some_and(|k| f.verify(k))
                {
                    r.hit("passed the MAC");
                    prop_assert_eq!(f, o, "a mutated frame passed the MAC");
                }
            }
            Ok(())
        },
    );
    at_least(&r, "decoded as a frame", "cases", 200);
}

/// Mutations of a real launch spec (what a child reads on stdin): decoding never panics or
/// over-allocates; one that decodes is rebuilt (scenario parsed, design computed) without
/// panicking.
#[test]
fn fuzz_launch_spec() {
    let original = encode(&launch());
    let r = fuzz("fuzz_launch_spec", 1000, mutations(), |ms, r| {
        r.hit("cases");
        let bytes = mutate(original.clone(), &ms);
        decode_everything(&bytes);
        if let Ok(l) = decode::<Launch>(&bytes) {
            r.hit("decoded");
            let _ = secest_ipc::child::key_map(&l);
            if rebuild(&l).is_ok() {
                r.hit("rebuilt");
            }
        }
        Ok(())
    });
    at_least(&r, "rebuilt", "cases", 100);
}

/// What the fuzzed script of a machine's inputs does at one place.
#[derive(Clone, Debug)]
enum Edit {
    /// An authentic frame from any sender, of any round, with any body bytes.
    Insert(Index, u64, Vec<u8>),
    /// The frame there gets other body bytes (same sender and round, resealed).
    Body(Vec<u8>),
    /// The body there keeps its kind and gets other values: vectors of any length, NaN,
    /// infinities (a stamp too, for an estimate).
    Reshape(Vec<f64>, Vec<f64>, u64),
    /// The frame there gets another round (resealed).
    Round(u64),
    /// The frame there is not delivered.
    Drop,
    /// The frame there is delivered twice.
    Twice,
    /// What else a driver tells a machine: a child's exit, the time, a lost send, stop.
    Event(u8),
}

fn body_bytes() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        6 => body(dim(), nodes()).prop_map(|b| encode(&b)),
        1 => (body(dim(), nodes()), mutations()).prop_map(|(b, m)| mutate(encode(&b), &m)),
        1 => prop::collection::vec(any::<u8>(), 0..24),
    ]
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        4 => (any::<Index>(), round(world().sc.rounds), body_bytes())
            .prop_map(|(s, k, b)| Edit::Insert(s, k, b)),
        4 => body_bytes().prop_map(Edit::Body),
        4 => (floats(dim()), floats(dim() * nodes()), edge_u64())
            .prop_map(|(a, b, k)| Edit::Reshape(a, b, k)),
        1 => round(world().sc.rounds).prop_map(Edit::Round),
        1 => Just(Edit::Drop),
        1 => Just(Edit::Twice),
        1 => (0..4u8).prop_map(Edit::Event),
    ]
}

/// Authentic frames with arbitrary contents (any body, any round, sealed with the right key
/// by any sender that holds one, inserted into or replacing the frames of a valid opening of
/// the run), to every machine: nothing panics, `drive` never fails, each input is counted as
/// refused at most once, and what the machine sends stays well formed (a regular node's
/// reports and estimates finite).
#[test]
fn fuzz_authentic_adversarial_frames() {
    let r = fuzz(
        "fuzz_authentic_adversarial_frames",
        3000,
        (
            0u8..4,
            prop::collection::vec((any::<Index>(), edit()), 1..12),
        ),
        |(which, edits), r| {
            r.hit("cases");
            let me = target(which);
            let from = senders(me);
            let mut script: Vec<Option<(Endpoint, u64, Vec<u8>)>> = valid_script(me)
                .into_iter()
                .map(|(f, k, b)| Some((f, k, encode(&b))))
                .collect();
            let mut events = Vec::new();
            for (at, e) in edits {
                let i = at.index(script.len());
                match e {
                    Edit::Insert(s, k, b) => {
                        script.insert(i, Some((from[s.index(from.len())], k, b)))
                    }
                    Edit::Body(b) => {
                        if let Some(x) = &mut script[i] {
                            x.2 = b;
                        }
                    }
                    Edit::Reshape(a, b, stamp) => {
                        if let Some(x) = &mut script[i] {
                            x.2 = match decode::<Body>(&x.2) {
                                Ok(Body::Estimate { .. }) => {
                                    encode(&Body::Estimate { stamp, values: a })
                                }
                                Ok(Body::Measurement(_)) => encode(&Body::Measurement(a)),
                                Ok(Body::Truth(_)) => encode(&Body::Truth(a)),
                                Ok(Body::Report(_)) => encode(&Body::Report(a)),
                                Ok(Body::Omniscient { .. }) => {
                                    encode(&Body::Omniscient { x: a, estimates: b })
                                }
                                _ => std::mem::take(&mut x.2),
                            };
                        }
                    }
                    Edit::Round(k) => {
                        if let Some(x) = &mut script[i] {
                            x.1 = k;
                        }
                    }
                    Edit::Drop => script[i] = None,
                    Edit::Twice => {
                        let x = script[i].clone();
                        script.insert(i, x);
                    }
                    Edit::Event(op) => events.push((i, op)),
                }
            }
            let mut m = Machine::new(me);
            let mut stopping = false;
            for (i, x) in script.into_iter().enumerate() {
                for &(_, op) in events.iter().filter(|(at, _)| *at == i) {
                    let sender = from[i % from.len()];
                    match (&mut m, op) {
                        (Machine::Recorder(rec), 1) => {
                            rec.child_exited(sender, "signal: 9", Duration::from_secs(2))
                        }
                        (Machine::Recorder(rec), 2) => rec.handle_timeout(Duration::from_secs(90)),
                        (Machine::Recorder(rec), 3) => {
                            rec.begin_stop();
                            stopping = true;
                        }
                        (Machine::Node(n), _) => n.lost(sender),
                        _ => {}
                    }
                    check_sent(me, &m.drain());
                }
                let Some((sender, k, body)) = x else {
                    continue;
                };
                let bytes = encode(&Frame::seal_bytes(
                    &key(sender, me),
                    RUN,
                    k,
                    sender,
                    me,
                    body,
                ));
                let before = m.refused();
                let out = m.feed(&bytes);
                let after = m.refused();
                if !stopping {
                    prop_assert!(
                        after.total() <= before.total() + 1,
                        "{:?} -> {:?}",
                        before,
                        after
                    );
                }
                check_sent(me, &out);
            }
            if progress(&m) > 0 {
                r.hit("made progress");
            }
            if let Machine::Recorder(rec) = m {
                let _ = rec.finish();
            }
            Ok(())
        },
    );
    at_least(&r, "made progress", "cases", 200);
}

/// Frames the gate must refuse, injected anywhere into a valid opening of the run: each is
/// counted once, under its cause, and the machine sends exactly what it sends without them
/// (a refused frame changes nothing).
#[test]
fn fuzz_refused_frames_change_nothing() {
    let r = fuzz(
        "fuzz_refused_frames_change_nothing",
        1500,
        (
            0u8..4,
            prop::collection::vec((any::<Index>(), hostile()), 1..12),
        ),
        |(which, hostile), r| {
            r.hit("cases");
            let me = target(which);
            let valid = valid_schedule(me);
            let mut clean = Machine::new(me);
            let mut dirty = Machine::new(me);
            let mut want = Vec::new();
            let mut got = Vec::new();
            let mut at: Vec<(usize, Vec<u8>, Option<&'static str>)> = hostile
                .iter()
                .map(|(i, h)| {
                    let (b, c) = hostile_bytes(me, &valid, h);
                    (i.index(valid.len() + 1), b, c)
                })
                .collect();
            at.sort_by_key(|(i, _, _)| *i);
            let mut next = at.into_iter().peekable();
            for pos in 0..=valid.len() {
                while let Some((_, bytes, c)) = next.next_if(|(i, _, _)| *i == pos) {
                    r.hit("hostile");
                    if authentic(me, &bytes) {
                        // A mutation that only re-encoded a field (a non-minimal varint) is
                        // the same authentic frame: both machines get it.
                        r.hit("authentic after all");
                        want.extend(clean.feed(&bytes));
                        got.extend(dirty.feed(&bytes));
                        continue;
                    }
                    let before = dirty.refused();
                    got.extend(dirty.feed(&bytes));
                    let causes = cause(&before, &dirty.refused());
                    prop_assert_eq!(causes.len(), 1, "{:?} counted as {:?}", bytes, causes);
                    if let Some(c) = c {
                        prop_assert_eq!(causes[0], c);
                    }
                }
                if let Some(b) = valid.get(pos) {
                    want.extend(clean.feed(b));
                    got.extend(dirty.feed(b));
                }
            }
            prop_assert_eq!(&got, &want, "a refused frame changed what {} sends", me);
            if progress(&dirty) >= 2 {
                r.hit("made progress");
            }
            Ok(())
        },
    );
    at_least(&r, "made progress", "cases", 900);
}

// ---------------------------------------------------------------------------------------
// Claimed-huge lengths, one by one.

/// A frame of `from -> to` whose body is a `Vec` claiming `claim` elements (and holding 3).
fn frame_claiming(claim: u64) -> Vec<u8> {
    let f = Frame::seal_bytes(
        &[1; 32],
        RUN,
        0,
        Endpoint::Node(0),
        Endpoint::Node(1),
        vec![7; 3],
    );
    let good = encode(&f);
    // run, round, from (variant 0, index 0), to (variant 0, index 1), then the body's length.
    let head = varint(RUN).len() + 1 + 2 + 2;
    assert_eq!(good[head], 3);
    [&good[..head], &varint(claim)[..], &good[head + 1..]].concat()
}

#[test]
fn claimed_huge_lengths_are_refused_without_allocating_them() {
    for claim in [1u64 << 20, 1 << 32, 1 << 40, 1 << 62, u64::MAX] {
        // A frame whose body claims 2^40 bytes.
        let bytes = frame_claiming(claim);
        let (r, largest) = largest_allocation(|| decode::<Frame>(&bytes));
        assert!(r.is_err(), "{claim}");
        assert!(largest <= decode_bound(bytes.len()), "{claim}: {largest}");
        // Bodies whose vectors claim as much: an estimate, garbage, the omniscient view,
        // the statistics' links.
        for (variant, prefix) in [
            (0u8, varint(5)),
            (1, vec![]),
            (3, vec![]),
            (6, vec![]),
            (9, encode(&WireStats::default())),
        ] {
            let bytes = [&[variant][..], &prefix, &varint(claim), &[0u8; 16][..]].concat();
            let (r, largest) = largest_allocation(|| decode::<Body>(&bytes));
            assert!(r.is_err(), "variant {variant}, {claim}");
            assert!(
                largest <= decode_bound(bytes.len()),
                "variant {variant}, {claim}: {largest}"
            );
        }
        // A launch spec whose strings claim as much (run, then `prefix`'s length), and one
        // whose key list does.
        let spec = encode(&launch());
        let at = varint(RUN).len();
        let bytes = [&spec[..at], &varint(claim)[..], &spec[at + 1..]].concat();
        let (r, largest) = largest_allocation(|| decode::<Launch>(&bytes));
        assert!(r.is_err(), "launch, {claim}");
        assert!(
            largest <= decode_bound(bytes.len()),
            "launch, {claim}: {largest}"
        );
    }
}

#[test]
fn a_byzantine_neighbours_frames_for_rounds_the_run_does_not_have_are_refused() {
    let w = world();
    let me = node_ep(w.regular);
    let j = node_ep(w.sc.graph.in_neighbours(w.regular)[0]);
    let mut m = Machine::new(me);
    let rounds = w.sc.rounds;
    for r in (rounds..rounds + 500).chain([u64::MAX - 1, u64::MAX]) {
        let est = Body::Estimate {
            stamp: r,
            values: vec![1.0; w.sc.system.dim()],
        };
        m.feed(&seal(j, me, r, &est));
    }
    assert_eq!(m.refused().total(), 502, "{:?}", m.refused());
}

/// Minimal inputs the targets found, kept: an authentic omniscient view of the wrong shape
/// made the compromised node index out of bounds (`to_modal`, a panic), an authentic
/// measurement of the wrong length made the node's `drive` fail; both are now refused when
/// they arrive, as `undecodable`.
#[test]
fn bodies_of_the_wrong_shape_are_refused_when_they_arrive() {
    let w = world();
    let n = w.sc.system.dim();
    let me = node_ep(w.compromised);
    let rows = w.sc.system.c(w.compromised).nrows();
    let mut m = Machine::new(me);
    m.feed(&seal(
        Endpoint::Plant,
        me,
        0,
        &Body::Measurement(vec![0.0; rows]),
    ));
    let omni = Body::Omniscient {
        x: vec![1.0; n + 1],
        estimates: vec![0.0; n * w.sc.graph.len()],
    };
    let out = m.feed(&seal(Endpoint::Orchestrator, me, 0, &omni));
    assert!(out.is_empty(), "nothing sent on a refused view");
    let omni = Body::Omniscient {
        x: vec![1.0; n],
        estimates: vec![0.0; 1],
    };
    m.feed(&seal(Endpoint::Orchestrator, me, 0, &omni));
    assert_eq!(m.refused().undecodable, 2);

    let me = node_ep(w.regular);
    let rows = w.sc.system.c(w.regular).nrows();
    let mut m = Machine::new(me);
    m.feed(&seal(
        Endpoint::Plant,
        me,
        0,
        &Body::Measurement(vec![0.0; rows + 2]),
    ));
    for &j in w.sc.graph.in_neighbours(w.regular) {
        let est = Body::Estimate {
            stamp: 0,
            values: vec![0.0; n],
        };
        m.feed(&seal(node_ep(j), me, 0, &est)); // `feed` panics if `drive` fails
    }
    assert_eq!(m.refused().undecodable, 1);
    let Machine::Node(node) = &m else {
        unreachable!()
    };
    assert_eq!(node.round_now(), 0, "no round without a measurement");
}

/// The recorder and the plant keep nothing of rounds or nodes the run does not have.
#[test]
fn the_recorder_and_the_plant_refuse_what_the_run_does_not_have() {
    let w = world();
    let n = w.sc.system.dim();
    let me = Endpoint::Orchestrator;
    let mut m = Machine::new(me);
    for r in [w.sc.rounds, w.sc.rounds + 1, u64::MAX] {
        m.feed(&seal(node_ep(0), me, r, &Body::Report(vec![0.0; n])));
        m.feed(&seal(Endpoint::Plant, me, r, &Body::Truth(vec![0.0; n])));
    }
    assert_eq!(m.refused().wrong_run, 6, "{:?}", m.refused());

    let mut p = Machine::new(Endpoint::Plant);
    let node = w.sc.graph.len() as u32;
    for node in [node, u32::MAX] {
        p.feed(&seal(
            Endpoint::Orchestrator,
            Endpoint::Plant,
            0,
            &Body::Dead { node },
        ));
    }
    assert_eq!(p.refused().undecodable, 2, "{:?}", p.refused());
}

/// Counters another process reports are summed saturating: two nodes reporting `u64::MAX`
/// refusals and losses wrapped (or panicked, with overflow checks).
#[test]
fn counts_from_other_processes_saturate() {
    let w = world();
    let me = Endpoint::Orchestrator;
    let Machine::Recorder(mut r) = Machine::new(me) else {
        unreachable!()
    };
    let max = Refusals {
        undecodable: u64::MAX,
        wrong_run: u64::MAX,
        bad_mac: u64::MAX,
        oversized: u64::MAX,
        replayed: u64::MAX,
    };
    for i in 0..2 {
        let stats = Body::Stats {
            stats: WireStats {
                node: Default::default(),
                refused: max,
                ipc_losses: u64::MAX,
            },
            links: vec![],
        };
        r.handle_frame(&seal(node_ep(i), me, w.sc.rounds, &stats), Duration::ZERO);
    }
    let out = r.finish();
    assert_eq!(out.refused, max);
    assert_eq!(out.refused.total(), u64::MAX);
    assert_eq!((out.auth_failures, out.bad_frames), (u64::MAX, u64::MAX));
    assert_eq!(out.ipc_losses, u64::MAX);
}
