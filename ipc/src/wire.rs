//! What crosses process boundaries: serde types encoded with bincode, and their MACs.
//!
//! Every iceoryx2 payload is a byte slice holding one bincode-encoded [`Frame`]. A frame
//! names its run, round, sender and recipient, carries a bincode-encoded [`Body`], and is
//! authenticated with BLAKE3 in keyed mode under the key of its `(sender, recipient)` pair,
//! over the run id, round, sender, recipient and body bytes. A frame that does not decode,
//! belongs to another run, or fails its MAC counts as no message (and is counted).

use serde::{Deserialize, Serialize};

/// Who sends or receives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Endpoint {
    Node(u32),
    Plant,
    Orchestrator,
}

impl Endpoint {
    /// The iceoryx2 service name of this endpoint's inbox.
    pub fn inbox(self) -> String {
        match self {
            Endpoint::Node(i) => format!("secest/inbox/node-{i}"),
            Endpoint::Plant => "secest/inbox/plant".into(),
            Endpoint::Orchestrator => "secest/inbox/orchestrator".into(),
        }
    }
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Endpoint::Node(i) => write!(f, "node {i}"),
            Endpoint::Plant => write!(f, "the plant"),
            Endpoint::Orchestrator => write!(f, "the orchestrator"),
        }
    }
}

/// The frames a receiver refused, by cause, counted where they arrived.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Refusals {
    /// Bytes that are no frame (or an authentic frame whose body does not decode as what its
    /// sender sends).
    pub undecodable: u64,
    /// Frames of another run, or addressed to another endpoint, or (authentic) of a round
    /// after the run's last, or further ahead than an honest sender can be, where the
    /// receiver would buffer them.
    pub wrong_run: u64,
    /// Frames whose MAC fails, or from a sender that shares no key with the receiver.
    pub bad_mac: u64,
    /// Payloads longer than anything their sender can send to this receiver, refused before
    /// they are decoded.
    pub oversized: u64,
    /// Authentic frames for a round already closed, or already received from that sender (a
    /// replay; also the last frames of a dead node arriving after its death was announced).
    pub replayed: u64,
}

impl Refusals {
    pub fn total(&self) -> u64 {
        [self.wrong_run, self.bad_mac, self.oversized, self.replayed]
            .iter()
            .fold(self.undecodable, |t, c| t.saturating_add(*c))
    }
    /// What `auth_failures` counts: frames that failed authentication.
    pub fn auth_failures(&self) -> u64 {
        self.bad_mac
    }
    /// What `bad_frames` counts: frames refused before authentication for what they are
    /// (undecodable, another run's or addressee's, oversized).
    pub fn bad_frames(&self) -> u64 {
        self.undecodable
            .saturating_add(self.wrong_run)
            .saturating_add(self.oversized)
    }
    /// Saturating: the counts come from other processes (two of `u64::MAX` overflowed).
    pub fn add(&mut self, o: &Refusals) {
        self.undecodable = self.undecodable.saturating_add(o.undecodable);
        self.wrong_run = self.wrong_run.saturating_add(o.wrong_run);
        self.bad_mac = self.bad_mac.saturating_add(o.bad_mac);
        self.oversized = self.oversized.saturating_add(o.oversized);
        self.replayed = self.replayed.saturating_add(o.replayed);
    }
}

/// A node's counters as reported at the end of a run: its own, plus the runtime's.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct WireStats {
    pub node: secest::node::NodeStats,
    /// The frames it refused, by cause.
    pub refused: Refusals,
    /// Sends that reached fewer subscribers than connected (an IPC-layer loss; must stay 0).
    pub ipc_losses: u64,
}

/// One in-link's channel counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct WireLink {
    pub from: u32,
    pub counts: secest::channel::LinkCounts,
}

/// What a frame carries.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Body {
    /// Node to node: a time-stamped estimate of every mode (what the strategy says).
    Estimate { stamp: u64, values: Vec<f64> },
    /// Node to node: bytes that are no estimate (the garbage strategy).
    Garbage(Vec<u8>),
    /// Node to node: nothing this round (a silent or crashed strategy); closes the round.
    Nothing,
    /// Plant to node: `y_i[k]`.
    Measurement(Vec<f64>),
    /// Plant to orchestrator: `x[k]`.
    Truth(Vec<f64>),
    /// Node to orchestrator: `zhat_i[k]` (a compromised node's shadow estimate).
    Report(Vec<f64>),
    /// Orchestrator to a compromised node: `x[k]` and every node's `zhat[k]`.
    Omniscient { x: Vec<f64>, estimates: Vec<f64> },
    /// Orchestrator to plant: every report of this round is in.
    Progress,
    /// Orchestrator to node: `node` died; its missing frames count as nothing.
    Dead { node: u32 },
    /// Node to orchestrator, after its last round.
    Stats {
        stats: WireStats,
        links: Vec<WireLink>,
    },
    /// Orchestrator to everyone: exit now.
    Stop,
    /// Plant to orchestrator, on `Stop`: the frames the plant refused.
    Refused(Refusals),
    /// Node to orchestrator in deadline timing, before its `Stats`: what the network did on
    /// each in-link, and the rounds it closed with the observer's prediction for a
    /// measurement that never came (appended last: every lockstep frame keeps its bytes).
    NetStats {
        links: Vec<NetLink>,
        predicted_measurements: u64,
    },
    /// Plant to node: `y_i[k], .., y_i[k + rounds - 1]` (the frame's round is `k`), 2 to
    /// [`MEASUREMENT_BATCH`] rounds of the node's rows one after the other: the rounds the
    /// plant produces at once go to each node in one frame (appended last: every other frame
    /// keeps its bytes).
    Measurements { rounds: u64, values: Vec<f64> },
    /// Plant to orchestrator, on `Stop` before its `Refused`, when its outboxes lost frames
    /// (measurements, truths: a full queue or a dead recipient): how many (appended last).
    PlantLosses(u64),
}

/// The most rounds of measurements the plant packs into one frame to a node.
pub const MEASUREMENT_BATCH: u64 = 4;

/// The most lateness classes of [`NetLink::late`]: late by `1, 2, ..` rounds, the last class
/// holding every lateness from `LATE_CLASSES` on.
pub const LATE_CLASSES: usize = 16;

/// What the network itself did on one in-link in deadline timing, as its receiver saw it
/// (before the scenario's modelled channel): every round the receiver closed counts once, as
/// on time, late or lost.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetLink {
    pub from: u32,
    /// Frames of round `s` in before the receiver closed round `s`.
    pub on_time: u64,
    /// `late[d - 1]`: frames that arrived `d` rounds late (in the receiver's round `s + d`,
    /// `1 <= d <= window`); the last class holds `d >= LATE_CLASSES`.
    pub late: Vec<u64>,
    /// Rounds whose frame had not arrived when the late window closed (or the run ended).
    pub lost: u64,
    /// Frames that arrived after their round's late window had closed (already counted in
    /// `lost`: too late for the memory, an erasure).
    pub expired: u64,
    /// The delay bound the link had, after the network and the modelled channel: the
    /// smallest `T` such that at every round `k >= T` the receiver closed, the freshest value
    /// its memory held from this sender was at most `T` rounds old (Theorem 1's window
    /// condition, measured; one past the last round when the link went silent at the end).
    pub age_bound: u64,
}

impl NetLink {
    /// Frames that arrived late but in the window.
    pub fn late_total(&self) -> u64 {
        self.late.iter().fold(0u64, |t, c| t.saturating_add(*c))
    }
    /// Rounds counted: on time + late + lost.
    pub fn rounds(&self) -> u64 {
        self.on_time
            .saturating_add(self.late_total())
            .saturating_add(self.lost)
    }
    /// Saturating (the counts come from another process); the largest `age_bound`.
    pub fn add(&mut self, o: &NetLink) {
        self.on_time = self.on_time.saturating_add(o.on_time);
        self.lost = self.lost.saturating_add(o.lost);
        self.expired = self.expired.saturating_add(o.expired);
        self.age_bound = self.age_bound.max(o.age_bound);
        if self.late.len() < o.late.len() {
            self.late.resize(o.late.len(), 0);
        }
        for (a, b) in self.late.iter_mut().zip(&o.late) {
            *a = a.saturating_add(*b);
        }
    }
}

/// The unit on the wire.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    pub run: u64,
    pub round: u64,
    pub from: Endpoint,
    pub to: Endpoint,
    /// bincode of a [`Body`] (or, from a garbage adversary, anything).
    pub body: Vec<u8>,
    pub mac: [u8; 32],
}

/// A decoded [`Frame`] that borrows its body from the bytes it was decoded from (the same
/// encoding: bincode writes a `Vec<u8>` and a `&[u8]` alike). Receivers decode this, so
/// checking a frame allocates nothing.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
pub struct FrameView<'a> {
    pub run: u64,
    pub round: u64,
    pub from: Endpoint,
    pub to: Endpoint,
    #[serde(borrow)]
    pub body: &'a [u8],
    pub mac: [u8; 32],
}

impl<'a> FrameView<'a> {
    /// Decodes a whole buffer (trailing bytes are an error), borrowing the body from it.
    ///
    /// Read by hand ([`raw`]), exactly as bincode reads it (the same values from the same
    /// bytes, and an error wherever bincode gives one: a test compares the two on valid,
    /// damaged and random bytes): every frame a process receives goes through here, and
    /// serde's field-by-field path (the MAC one byte at a time) was most of its cost.
    pub fn decode(bytes: &'a [u8]) -> Result<Self, String> {
        let mut r = raw::Reader::new(bytes);
        let (run, round) = (r.u64()?, r.u64()?);
        let (from, to) = (r.endpoint()?, r.endpoint()?);
        let body = r.bytes()?;
        let mac = r.array::<32>()?;
        if r.left() != 0 {
            return Err(format!("{} trailing bytes", r.left()));
        }
        Ok(Self {
            run,
            round,
            from,
            to,
            body,
            mac,
        })
    }

    /// Whether the MAC is right for `key` (constant time).
    pub fn verify(&self, key: &Key) -> bool {
        mac(key, self.run, self.round, self.from, self.to, self.body)
            == blake3::Hash::from_bytes(self.mac)
    }

    /// The body, if it decodes.
    pub fn open(&self) -> Result<Body, String> {
        Body::decode(self.body)
    }
}

impl Body {
    /// Decodes a whole buffer, as [`decode`] does. The bodies of the hot path (estimates,
    /// measurements, the plant's truth, reports) are read by hand ([`raw`]), exactly as
    /// bincode reads them (a test compares the two on valid, damaged and random bytes); the
    /// others through serde.
    pub fn decode(bytes: &[u8]) -> Result<Body, String> {
        let mut r = raw::Reader::new(bytes);
        let body = match r.u32() {
            Ok(0) => Body::Estimate {
                stamp: r.u64()?,
                values: r.floats()?,
            },
            Ok(3) => Body::Measurement(r.floats()?),
            Ok(4) => Body::Truth(r.floats()?),
            Ok(5) => Body::Report(r.floats()?),
            Ok(13) => Body::Measurements {
                rounds: r.u64()?,
                values: r.floats()?,
            },
            _ => return decode(bytes),
        };
        if r.left() != 0 {
            return Err(format!("{} trailing bytes", r.left()));
        }
        Ok(body)
    }
}

/// The bytes of `Frame::seal_bytes(key, run, round, from, to, body)`, encoded, without
/// building the frame (one allocation: the result).
pub fn seal_encoded(
    key: &Key,
    run: u64,
    round: u64,
    from: Endpoint,
    to: Endpoint,
    body: &[u8],
) -> Vec<u8> {
    let mac = *mac(key, run, round, from, to, body).as_bytes();
    // Written by hand ([`raw`]): the bytes bincode writes for the `Frame` (tested), without
    // serde's path, which wrote the body and the MAC one byte at a time.
    let mut out = Vec::with_capacity(body.len() + 64);
    raw::put_u64(&mut out, run);
    raw::put_u64(&mut out, round);
    raw::put_endpoint(&mut out, from);
    raw::put_endpoint(&mut out, to);
    raw::put_u64(&mut out, body.len() as u64);
    out.extend_from_slice(body);
    out.extend_from_slice(&mac);
    out
}

/// bincode's standard encoding (little-endian, variable-length integers, no limit) of the
/// few types a frame's envelope has, written and read by hand: `u64`, `u32`, [`Endpoint`],
/// a byte slice (its length, then its bytes) and a byte array (its bytes). Reading accepts
/// exactly what bincode accepts, longer-than-needed integers included (bincode does not
/// insist on the shortest form), and refuses what it refuses.
mod raw {
    use super::Endpoint;

    /// The first byte of an integer: below it, the value itself; then the marks of a `u16`,
    /// `u32`, `u64` (and `u128`, never valid here) that follow in little-endian.
    const SINGLE_MAX: u8 = 250;
    const U16: u8 = 251;
    const U32: u8 = 252;
    const U64: u8 = 253;

    /// Where bytes are written: a `Vec`, or a small buffer on the stack.
    pub trait Out {
        fn put(&mut self, bytes: &[u8]);
    }

    impl Out for Vec<u8> {
        fn put(&mut self, bytes: &[u8]) {
            self.extend_from_slice(bytes);
        }
    }

    /// `N` bytes on the stack; what does not fit is not written (the callers' `N` holds the
    /// most they write).
    pub struct Stack<const N: usize> {
        pub bytes: [u8; N],
        pub len: usize,
    }

    impl<const N: usize> Default for Stack<N> {
        fn default() -> Self {
            Self {
                bytes: [0; N],
                len: 0,
            }
        }
    }

    impl<const N: usize> Out for Stack<N> {
        fn put(&mut self, bytes: &[u8]) {
            if let Some(dst) = self.bytes.get_mut(self.len..self.len + bytes.len()) {
                dst.copy_from_slice(bytes);
                self.len += bytes.len();
            }
        }
    }

    pub fn put_u64(out: &mut impl Out, v: u64) {
        if v <= u64::from(SINGLE_MAX) {
            out.put(&[v as u8]);
        } else if v <= u64::from(u16::MAX) {
            out.put(&[U16]);
            out.put(&(v as u16).to_le_bytes());
        } else if v <= u64::from(u32::MAX) {
            out.put(&[U32]);
            out.put(&(v as u32).to_le_bytes());
        } else {
            out.put(&[U64]);
            out.put(&v.to_le_bytes());
        }
    }

    /// An enum is its variant's index (a `u32`), then its fields.
    pub fn put_endpoint(out: &mut impl Out, e: Endpoint) {
        match e {
            Endpoint::Node(i) => {
                out.put(&[0]);
                put_u64(out, u64::from(i));
            }
            Endpoint::Plant => out.put(&[1]),
            Endpoint::Orchestrator => out.put(&[2]),
        }
    }

    /// Why bytes do not read: a small value on the hot path, made a message only when a
    /// frame is refused.
    #[derive(Clone, Copy, Debug)]
    pub enum Bad {
        Short { want: usize, left: usize },
        Mark { mark: u8, widest: usize },
        Variant(u32),
        Count(u64),
    }

    impl From<Bad> for String {
        fn from(b: Bad) -> String {
            match b {
                Bad::Short { want, left } => {
                    format!("the bytes end early: {want} more wanted, {left} left")
                }
                Bad::Mark { mark, widest } => {
                    format!("an integer marked {mark:#04x} where at most {widest} bytes fit")
                }
                Bad::Variant(v) => format!("no endpoint has the variant {v}"),
                Bad::Count(n) => format!("a length of {n}"),
            }
        }
    }

    pub struct Reader<'a> {
        bytes: &'a [u8],
    }

    impl<'a> Reader<'a> {
        pub fn new(bytes: &'a [u8]) -> Self {
            Self { bytes }
        }

        pub fn left(&self) -> usize {
            self.bytes.len()
        }

        #[inline]
        fn take(&mut self, n: usize) -> Result<&'a [u8], Bad> {
            match self.bytes.split_at_checked(n) {
                Some((head, rest)) => {
                    self.bytes = rest;
                    Ok(head)
                }
                None => Err(Bad::Short {
                    want: n,
                    left: self.bytes.len(),
                }),
            }
        }

        #[inline]
        pub fn array<const N: usize>(&mut self) -> Result<[u8; N], Bad> {
            let mut a = [0u8; N];
            a.copy_from_slice(self.take(N)?);
            Ok(a)
        }

        /// An integer of at most `widest` bytes after its mark (2, 4 or 8).
        #[inline]
        fn int(&mut self, widest: usize) -> Result<u64, Bad> {
            let (&first, rest) = self
                .bytes
                .split_first()
                .ok_or(Bad::Short { want: 1, left: 0 })?;
            if first <= SINGLE_MAX {
                self.bytes = rest;
                return Ok(u64::from(first));
            }
            let width = match first {
                U16 => 2,
                U32 => 4,
                U64 => 8,
                _ => 16,
            };
            if width > widest {
                return Err(Bad::Mark {
                    mark: first,
                    widest,
                });
            }
            self.bytes = rest;
            let mut le = [0u8; 8];
            le[..width].copy_from_slice(self.take(width)?);
            Ok(u64::from_le_bytes(le))
        }

        #[inline]
        pub fn u64(&mut self) -> Result<u64, Bad> {
            self.int(8)
        }

        #[inline]
        pub fn u32(&mut self) -> Result<u32, Bad> {
            // At most 4 bytes after the mark: always fits.
            self.int(4).map(|v| v as u32)
        }

        #[inline]
        pub fn endpoint(&mut self) -> Result<Endpoint, Bad> {
            match self.u32()? {
                0 => Ok(Endpoint::Node(self.u32()?)),
                1 => Ok(Endpoint::Plant),
                2 => Ok(Endpoint::Orchestrator),
                v => Err(Bad::Variant(v)),
            }
        }

        /// A length (a `u64`), then that many `f64`s (8 bytes each, little-endian).
        pub fn floats(&mut self) -> Result<Vec<f64>, Bad> {
            let n = self.u64()?;
            let bytes = usize::try_from(n)
                .ok()
                .and_then(|n| n.checked_mul(8))
                .ok_or(Bad::Count(n))?;
            Ok(self
                .take(bytes)?
                .chunks_exact(8)
                .map(|c| {
                    let mut le = [0u8; 8];
                    le.copy_from_slice(c);
                    f64::from_le_bytes(le)
                })
                .collect())
        }

        /// A length (a `u64`), then that many bytes, borrowed.
        #[inline]
        pub fn bytes(&mut self) -> Result<&'a [u8], Bad> {
            let n = self.u64()?;
            let n = usize::try_from(n).map_err(|_| Bad::Count(n))?;
            self.take(n)
        }
    }
}

/// The bodies the hot path sends, borrowing their values: encoded exactly as the [`Body`]
/// of the same variant (same variant index; a test compares them).
#[derive(Serialize)]
pub enum BodyRef<'a> {
    Estimate { stamp: u64, values: &'a [f64] },
    Garbage(&'a [u8]),
    Nothing,
    Measurement(&'a [f64]),
    Truth(&'a [f64]),
    Report(&'a [f64]),
}

/// The claimed sender and recipient of an encoded frame, read from its first bytes only
/// (nothing is allocated): a receiver checks the payload's length against what that sender
/// can send before decoding the rest.
pub fn peek_route(bytes: &[u8]) -> Option<(Endpoint, Endpoint)> {
    let head = bytes.get(..bytes.len().min(64))?;
    let mut r = raw::Reader::new(head);
    r.u64().ok()?;
    r.u64().ok()?;
    Some((r.endpoint().ok()?, r.endpoint().ok()?))
}

/// A 256-bit key of one `(sender, recipient)` pair.
pub type Key = [u8; 32];

/// Overwrites `bytes` with zeros in a way the compiler does not remove (keys when their holder
/// is dropped, the launch spec's buffer once decoded).
pub fn wipe(bytes: &mut [u8]) {
    for b in bytes.iter_mut() {
        // SAFETY: `b` is a valid, aligned, exclusive reference.
        unsafe { std::ptr::write_volatile(b, 0) };
    }
    std::sync::atomic::compiler_fence(std::sync::atomic::Ordering::SeqCst);
}

impl Drop for Launch {
    fn drop(&mut self) {
        for (_, _, k) in &mut self.keys {
            wipe(k);
        }
    }
}

fn config() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// bincode of any wire value.
pub fn encode<T: Serialize>(v: &T) -> Vec<u8> {
    // Room for a typical frame at once (growing from nothing reallocates five times).
    let mut out = Vec::with_capacity(128);
    // Encoding plain data into a Vec cannot fail.
    match bincode::serde::encode_into_std_write(v, &mut out, config()) {
        Ok(_) => out,
        Err(_) => Vec::new(),
    }
}

/// Decodes a whole buffer; trailing bytes are an error.
pub fn decode<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, String> {
    let (v, used): (T, usize) =
        bincode::serde::decode_from_slice(bytes, config()).map_err(|e| e.to_string())?;
    if used != bytes.len() {
        return Err(format!("{} trailing bytes", bytes.len() - used));
    }
    Ok(v)
}

/// The MAC of a frame: BLAKE3 keyed with the pair's key over a domain tag, the run id,
/// round, sender, recipient (bincode), the body's length and the body. Nothing is allocated:
/// a frame's input up to [`MAC_INLINE`] bytes (every frame of the hot path) is put together
/// on the stack and hashed at once (`blake3::keyed_hash`: one chunk, without the incremental
/// hasher's state, a few times faster for inputs this small), a longer one piece by piece;
/// both give the same hash.
fn mac(key: &Key, run: u64, round: u64, from: Endpoint, to: Endpoint, body: &[u8]) -> blake3::Hash {
    const TAG: &[u8] = b"secest-frame-v1";
    // The route as bincode writes it (at most 12 bytes), on the stack.
    let mut route = raw::Stack::<16>::default();
    raw::put_endpoint(&mut route, from);
    raw::put_endpoint(&mut route, to);
    let (route, at) = (route.bytes, route.len);
    let len = (body.len() as u64).to_le_bytes();
    let pieces = [
        TAG,
        &run.to_le_bytes(),
        &round.to_le_bytes(),
        &route[..at],
        &len,
        body,
    ];
    let total: usize = pieces.iter().map(|p| p.len()).sum();
    if total <= MAC_SMALL {
        // Most frames: a buffer that costs nothing to clear.
        return at_once::<MAC_SMALL>(key, &pieces);
    }
    if total <= MAC_INLINE {
        return at_once::<MAC_INLINE>(key, &pieces);
    }
    let mut h = blake3::Hasher::new_keyed(key);
    for piece in pieces {
        h.update(piece);
    }
    h.finalize()
}

/// `pieces` (at most `N` bytes in all) put together in an `N`-byte buffer on the stack and
/// hashed at once.
fn at_once<const N: usize>(key: &Key, pieces: &[&[u8]]) -> blake3::Hash {
    let mut buf = [0u8; N];
    let mut n = 0;
    for piece in pieces {
        if let Some(dst) = buf.get_mut(n..n + piece.len()) {
            dst.copy_from_slice(piece);
            n += piece.len();
        }
    }
    blake3::keyed_hash(key, &buf[..n])
}

/// The longest MAC input hashed at once from the stack (one BLAKE3 chunk).
const MAC_INLINE: usize = 1024;
/// The longest MAC input put together in a small buffer (two BLAKE3 blocks): an estimate or
/// a measurement of a state of a few dimensions.
const MAC_SMALL: usize = 128;

impl Frame {
    /// A frame with `body` bytes as they are, authenticated under `key`.
    pub fn seal_bytes(
        key: &Key,
        run: u64,
        round: u64,
        from: Endpoint,
        to: Endpoint,
        body: Vec<u8>,
    ) -> Self {
        let mac = *mac(key, run, round, from, to, &body).as_bytes();
        Self {
            run,
            round,
            from,
            to,
            body,
            mac,
        }
    }

    pub fn seal(
        key: &Key,
        run: u64,
        round: u64,
        from: Endpoint,
        to: Endpoint,
        body: &Body,
    ) -> Self {
        Self::seal_bytes(key, run, round, from, to, encode(body))
    }

    /// Whether the MAC is right for `key` (constant time).
    pub fn verify(&self, key: &Key) -> bool {
        mac(key, self.run, self.round, self.from, self.to, &self.body)
            == blake3::Hash::from_bytes(self.mac)
    }

    /// The body, if it decodes.
    pub fn open(&self) -> Result<Body, String> {
        Body::decode(&self.body)
    }
}

/// A string read in place from the input, then copied. bincode's `String` decoding allocates
/// the length the input claims before it reads a byte (a launch spec claiming 2^40 bytes for
/// a string aborted the child: "memory allocation of 1099511627776 bytes failed"); a `&str`
/// borrowed from the input is checked against the bytes actually there, so a claim longer
/// than the input is an error and nothing larger than the input is allocated.
pub(crate) fn string_in_place<'de, D: serde::Deserializer<'de>>(d: D) -> Result<String, D::Error> {
    struct InPlace;
    impl serde::de::Visitor<'_> for InPlace {
        type Value = String;
        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("a string")
        }
        fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<String, E> {
            Ok(s.to_owned())
        }
    }
    d.deserialize_str(InPlace)
}

/// What the orchestrator hands a child process on its standard input.
///
/// Its strings are decoded in place (`string_in_place`): a new `String` field needs the same
/// attribute, or a claimed length is allocated before it is checked (`ipc/tests/fuzz.rs`
/// finds that at once).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Launch {
    pub run: u64,
    /// iceoryx2 prefix and root path of this run.
    #[serde(deserialize_with = "string_in_place")]
    pub prefix: String,
    #[serde(deserialize_with = "string_in_place")]
    pub root: String,
    /// The scenario file's text and where it came from.
    #[serde(deserialize_with = "string_in_place")]
    pub scenario_text: String,
    #[serde(deserialize_with = "string_in_place")]
    pub scenario_source: String,
    /// Overrides applied after parsing.
    pub seed: u64,
    pub rounds: u64,
    pub allow_non_f_local: bool,
    pub role: Endpoint,
    /// How many rounds the plant may run ahead of the slowest report.
    pub window: u64,
    /// The keys of every pair this process is part of: `(sender, recipient, key)`.
    pub keys: Vec<(Endpoint, Endpoint, Key)>,
    /// In a run that spans hosts: where everyone runs and listens (`prefix` and `root` are
    /// then this process's host's).
    pub net: Option<crate::net::NetPlan>,
    /// Lockstep rounds, or rounds that close on the clock (`--timing deadline`).
    pub timing: crate::protocol::Timing,
    /// Deadline timing: how this (compromised) node misbehaves at the transport level
    /// (`orchestrator run --transport-adversary NODE:KIND`).
    pub transport_fault: Option<crate::protocol::TransportFault>,
    /// `orchestrator run --kill-at N:R`, for node N: the round it does not start; it then
    /// kills its own process (`kill -9`), so that it falls silent at round `R` exactly.
    pub halt_at: Option<u64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The MAC hashed at once from the stack is the MAC hashed piece by piece (as it was
    /// before: the same bytes in the same order), for every body length around the limit.
    #[test]
    fn the_mac_at_once_is_the_mac_piece_by_piece() {
        let key = [0x5au8; 32];
        let body: Vec<u8> = (0..1200u32).map(|i| (i * 31 % 251) as u8).collect();
        for (from, to) in [
            (Endpoint::Node(3), Endpoint::Node(70000)),
            (Endpoint::Plant, Endpoint::Orchestrator),
            (Endpoint::Orchestrator, Endpoint::Node(u32::MAX)),
        ] {
            for len in
                (0..1200).filter(|l| l % 7 == 0 || (60..100).contains(l) || (950..1030).contains(l))
            {
                let b = &body[..len];
                let mut h = blake3::Hasher::new_keyed(&key);
                h.update(b"secest-frame-v1");
                h.update(&u64::MAX.to_le_bytes());
                h.update(&12345u64.to_le_bytes());
                h.update(&encode(&from));
                h.update(&encode(&to));
                h.update(&(len as u64).to_le_bytes());
                h.update(b);
                assert_eq!(
                    mac(&key, u64::MAX, 12345, from, to, b),
                    h.finalize(),
                    "{len}"
                );
            }
        }
    }

    #[test]
    fn frames_round_trip_and_authenticate() {
        let key = [7u8; 32];
        let body = Body::Estimate {
            stamp: 3,
            values: vec![1.0, f64::NAN, -0.0],
        };
        let f = Frame::seal(&key, 9, 3, Endpoint::Node(1), Endpoint::Node(2), &body);
        let back: Frame = decode(&encode(&f)).unwrap();
        assert!(back.verify(&key));
        match back.open().unwrap() {
            Body::Estimate { stamp, values } => {
                assert_eq!(stamp, 3);
                assert!(values[1].is_nan() && values[2].to_bits() == (-0.0f64).to_bits());
            }
            other => panic!("{other:?}"),
        }
        // Any change breaks the MAC: sender, recipient, round, run, body, key.
        let mut forged = back.clone();
        forged.from = Endpoint::Node(5);
        assert!(!forged.verify(&key));
        let mut forged = back.clone();
        forged.round = 4;
        assert!(!forged.verify(&key));
        let mut forged = back.clone();
        forged.run = 10;
        assert!(!forged.verify(&key));
        let mut forged = back.clone();
        forged.body[0] ^= 1;
        assert!(!forged.verify(&key));
        assert!(!back.verify(&[8u8; 32]));
    }

    #[test]
    fn borrowed_frames_and_bodies_encode_as_the_owned_ones() {
        let key = [3u8; 32];
        let v = [1.5, -0.0, f64::MAX];
        let pairs: Vec<(Body, BodyRef<'_>)> = vec![
            (
                Body::Estimate {
                    stamp: 7,
                    values: v.to_vec(),
                },
                BodyRef::Estimate {
                    stamp: 7,
                    values: &v,
                },
            ),
            (Body::Garbage(vec![1, 2]), BodyRef::Garbage(&[1, 2])),
            (Body::Nothing, BodyRef::Nothing),
            (Body::Measurement(v.to_vec()), BodyRef::Measurement(&v)),
            (Body::Truth(v.to_vec()), BodyRef::Truth(&v)),
            (Body::Report(v.to_vec()), BodyRef::Report(&v)),
        ];
        for (owned, borrowed) in pairs {
            let body = encode(&owned);
            assert_eq!(body, encode(&borrowed), "{owned:?}");
            let (from, to) = (Endpoint::Node(300), Endpoint::Orchestrator);
            let bytes = seal_encoded(&key, u64::MAX, 1 << 40, from, to, &body);
            let f = Frame::seal_bytes(&key, u64::MAX, 1 << 40, from, to, body.clone());
            assert_eq!(bytes, encode(&f));
            let view = FrameView::decode(&bytes).unwrap();
            assert_eq!(
                (view.run, view.round, view.from, view.to, view.body, view.mac),
                (f.run, f.round, f.from, f.to, &f.body[..], f.mac)
            );
            assert!(view.verify(&key) && !view.verify(&[4u8; 32]));
            assert_eq!(view.open().unwrap(), owned);
            let mut longer = bytes.clone();
            longer.push(0);
            assert!(FrameView::decode(&longer).is_err(), "trailing bytes");
            assert!(FrameView::decode(&bytes[..bytes.len() - 1]).is_err());
        }
    }

    /// `bytes`, its first `cuts` prefixes, itself lengthened by a byte, and itself with the
    /// byte at each of `at` replaced by each of `marks`, each given to `f`.
    fn mutants(
        bytes: &[u8],
        cuts: usize,
        at: impl Iterator<Item = usize>,
        marks: &[u8],
        f: &mut impl FnMut(&[u8]),
    ) {
        f(bytes);
        for cut in 0..bytes.len().min(cuts) {
            f(&bytes[..cut]);
        }
        let mut longer = bytes.to_vec();
        longer.push(7);
        f(&longer);
        for i in at {
            for &m in marks {
                let mut d = bytes.to_vec();
                d[i] = m;
                f(&d);
            }
        }
    }

    fn xorshift(x: &mut u64) -> u64 {
        *x ^= *x << 13;
        *x ^= *x >> 7;
        *x ^= *x << 17;
        *x
    }

    /// What bincode itself makes of `bytes` as a frame (the reference of the hand-written
    /// reader): the fields, or `None` where it gives an error.
    type Fields<'a> = (u64, u64, Endpoint, Endpoint, &'a [u8], [u8; 32]);
    fn bincode_view(bytes: &[u8]) -> Option<Fields<'_>> {
        let (v, used): (FrameView<'_>, usize) =
            bincode::serde::borrow_decode_from_slice(bytes, config()).ok()?;
        (used == bytes.len()).then_some((v.run, v.round, v.from, v.to, v.body, v.mac))
    }
    fn hand_view(bytes: &[u8]) -> Option<Fields<'_>> {
        FrameView::decode(bytes)
            .ok()
            .map(|v| (v.run, v.round, v.from, v.to, v.body, v.mac))
    }
    fn bincode_route(bytes: &[u8]) -> Option<(Endpoint, Endpoint)> {
        #[derive(Deserialize)]
        struct Head {
            _run: u64,
            _round: u64,
            from: Endpoint,
            to: Endpoint,
        }
        let head = bytes.get(..bytes.len().min(64))?;
        let (h, _): (Head, usize) = bincode::serde::decode_from_slice(head, config()).ok()?;
        Some((h.from, h.to))
    }

    /// The hand-written envelope (`seal_encoded`, `FrameView::decode`, `peek_route`, the
    /// route in the MAC) is bincode's, byte for byte and error for error: frames whose
    /// integers sit on every width's boundary, bodies of lengths around 250 (the one-byte
    /// length's last), each of them cut short, lengthened, and with every single byte
    /// replaced by values that are marks of wider integers; and random bytes.
    #[test]
    fn the_hand_written_envelope_is_bincodes() {
        let ints = [
            0u64,
            1,
            250,
            251,
            255,
            256,
            65535,
            65536,
            u32::MAX as u64,
            u32::MAX as u64 + 1,
            u64::MAX,
        ];
        let ends = [
            Endpoint::Plant,
            Endpoint::Orchestrator,
            Endpoint::Node(0),
            Endpoint::Node(250),
            Endpoint::Node(251),
            Endpoint::Node(70000),
            Endpoint::Node(u32::MAX),
        ];
        let key = [9u8; 32];
        let mut checked = 0;
        let mut compare = |bytes: &[u8]| {
            assert_eq!(hand_view(bytes), bincode_view(bytes), "{bytes:02x?}");
            assert_eq!(peek_route(bytes), bincode_route(bytes), "{bytes:02x?}");
            checked += 1;
        };
        for (i, &run) in ints.iter().enumerate() {
            let round = ints[(i * 7 + 3) % ints.len()];
            for (j, &from) in ends.iter().enumerate() {
                let to = ends[(j + i) % ends.len()];
                for len in [0usize, 1, 249, 250, 251, 300] {
                    let body: Vec<u8> = (0..len).map(|b| (b * 31 + i) as u8).collect();
                    let bytes = seal_encoded(&key, run, round, from, to, &body);
                    let f = Frame::seal_bytes(&key, run, round, from, to, body.clone());
                    assert_eq!(bytes, encode(&f), "{run} {round} {from:?} {to:?} {len}");
                    assert!(FrameView::decode(&bytes).is_ok_and(|v| v.verify(&key)));
                    // The envelope's bytes (the first 30) and the MAC's last ones damaged.
                    let n = bytes.len();
                    let at = (0..n.min(30)).chain(n.saturating_sub(3)..n);
                    mutants(
                        &bytes,
                        40,
                        at,
                        &[0, 3, 250, 251, 252, 253, 254, 255],
                        &mut compare,
                    );
                }
            }
        }
        let mut x = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..200_000 {
            let x = xorshift(&mut x);
            let len = (x % 80) as usize;
            let bytes: Vec<u8> = (0..len)
                .map(|i| {
                    let b = (x >> ((i % 8) * 8)) as u8 ^ (i as u8).wrapping_mul(37);
                    // Marks and small values, where the formats branch.
                    if b.is_multiple_of(3) {
                        250 + b % 6
                    } else if b % 3 == 1 {
                        b % 4
                    } else {
                        b
                    }
                })
                .collect();
            compare(&bytes);
        }
        assert!(checked > 200_000);
    }

    /// The hand-read bodies are serde's: every variant, valid, cut short, lengthened, with
    /// bytes replaced by integer marks; and random bytes behind each variant's index.
    #[test]
    fn the_hand_read_bodies_are_serdes() {
        fn same(bytes: &[u8]) {
            let hand = Body::decode(bytes).ok();
            let serde = decode::<Body>(bytes).ok();
            // Compared by their encodings: NaN != NaN, and the bits must agree.
            assert_eq!(
                hand.as_ref().map(encode),
                serde.as_ref().map(encode),
                "{bytes:02x?}"
            );
        }
        let v: Vec<f64> = [1.5, -0.0, f64::NAN, f64::MAX, 5e-324]
            .into_iter()
            .cycle()
            .take(40)
            .collect();
        let mut bodies = vec![Body::Nothing, Body::Stop, Body::Dead { node: 300 }];
        for n in [0usize, 1, 3, 31, 32, 40] {
            let v = v[..n].to_vec();
            for stamp in [0u64, 250, 251, 1 << 20, u64::MAX] {
                bodies.push(Body::Estimate {
                    stamp,
                    values: v.clone(),
                });
                bodies.push(Body::Measurements {
                    rounds: stamp,
                    values: v.clone(),
                });
            }
            bodies.push(Body::Measurement(v.clone()));
            bodies.push(Body::Truth(v.clone()));
            bodies.push(Body::Report(v.clone()));
            bodies.push(Body::Omniscient {
                x: v.clone(),
                estimates: v,
            });
        }
        for b in &bodies {
            let bytes = encode(b);
            assert_eq!(Body::decode(&bytes).map(|d| encode(&d)), Ok(bytes.clone()));
            let at = 0..bytes.len().min(12);
            let marks = [0u8, 1, 8, 250, 251, 252, 253, 254, 255];
            mutants(&bytes, bytes.len(), at, &marks, &mut |b| same(b));
        }
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..100_000 {
            let x = xorshift(&mut x);
            let len = (x % 60) as usize;
            let mut bytes: Vec<u8> = (0..len)
                .map(|i| {
                    let b = (x >> ((i % 8) * 8)) as u8 ^ (i as u8).wrapping_mul(29);
                    if b.is_multiple_of(3) {
                        b % 9
                    } else {
                        b
                    }
                })
                .collect();
            if let Some(first) = bytes.first_mut() {
                // Every variant's index, and past the last.
                *first = (x >> 59) as u8 % 16;
            }
            same(&bytes);
        }
    }

    #[test]
    fn the_route_is_read_from_the_head_alone() {
        let f = Frame::seal(
            &[1; 32],
            u64::MAX,
            u64::MAX,
            Endpoint::Node(u32::MAX),
            Endpoint::Plant,
            &Body::Stop,
        );
        let bytes = encode(&f);
        assert_eq!(
            peek_route(&bytes),
            Some((Endpoint::Node(u32::MAX), Endpoint::Plant))
        );
        assert_eq!(peek_route(&bytes[..5]), None);
        assert_eq!(peek_route(&[]), None);
    }

    #[test]
    fn garbage_does_not_decode_and_does_not_panic() {
        assert!(decode::<Frame>(&[0xff; 7]).is_err());
        assert!(decode::<Frame>(&[]).is_err());
        let f = Frame::seal_bytes(
            &[1; 32],
            1,
            1,
            Endpoint::Node(0),
            Endpoint::Node(1),
            vec![0xde, 0xad, 0xbe, 0xef],
        );
        assert!(f.verify(&[1; 32]));
        assert!(f.open().is_err());
        let mut bytes = encode(&f);
        bytes.push(0);
        assert!(
            decode::<Frame>(&bytes).is_err(),
            "trailing bytes are refused"
        );
    }
}
