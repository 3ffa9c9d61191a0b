//! The encrypted, authenticated link between an orchestrator and an agent.
//!
//! TCP, then a Noise `NNpsk0` handshake (X25519, ChaCha20-Poly1305, BLAKE2s) keyed by the
//! deployment's secret as pre-shared key, then Noise transport messages. On the wire every
//! Noise message is a big-endian `u16` length and that many bytes (at most 65,535, Noise's
//! own limit), so nothing an unauthenticated peer sends makes either side allocate more
//! than one such buffer. An application message is bincode, split into Noise messages whose
//! first plaintext byte says whether more follow; the reassembled message is bounded by
//! [`MAX_MESSAGE`]. Each side sends a `Ping` every [`HEARTBEAT`] and declares the link lost
//! after [`LIVENESS`] without a byte from the other.

use crate::proto::{decode, encode, MAX_MESSAGE};
use crate::secret::Secret;
use serde::de::DeserializeOwned;
use serde::Serialize;
use snow::StatelessTransportState;
use std::io::{Read, Write};
use std::net::{Shutdown, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The Noise protocol of the link.
pub const NOISE: &str = "Noise_NNpsk0_25519_ChaChaPoly_BLAKE2s";
/// Bound into the handshake: a peer speaking another protocol fails it.
const PROLOGUE: &[u8] = b"secest-agent link v1";
/// How often each side says it is alive.
pub const HEARTBEAT: Duration = Duration::from_secs(1);
/// How long a side waits without a byte from the other before it calls the link lost.
pub const LIVENESS: Duration = Duration::from_secs(10);
/// How long a handshake may take.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

const MAX_NOISE: usize = 65535;
const TAG: usize = 16;
/// Plaintext per Noise message: its limit less the tag and the continuation byte.
const CHUNK: usize = MAX_NOISE - TAG - 1;
/// Both handshake messages of NNpsk0 are an ephemeral key and a tag (48 bytes).
const MAX_HANDSHAKE: usize = 256;

fn params() -> snow::params::NoiseParams {
    // A constant that parses (checked by the tests).
    NOISE
        .parse()
        .unwrap_or_else(|_| unreachable!("{NOISE} parses"))
}

fn read_noise(stream: &mut TcpStream, buf: &mut [u8], max: usize) -> std::io::Result<usize> {
    let mut len = [0u8; 2];
    stream.read_exact(&mut len)?;
    let len = u16::from_be_bytes(len) as usize;
    if len > max || len > buf.len() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("a message of {len} bytes (at most {max} here)"),
        ));
    }
    stream.read_exact(&mut buf[..len])?;
    Ok(len)
}

fn write_noise(stream: &mut TcpStream, msg: &[u8]) -> std::io::Result<()> {
    let mut out = Vec::with_capacity(msg.len() + 2);
    out.extend((msg.len() as u16).to_be_bytes());
    out.extend(msg);
    stream.write_all(&out)
}

/// Which end of the handshake a side is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Initiator,
    Responder,
}

/// Why a handshake failed.
#[derive(Debug)]
pub enum HandshakeError {
    /// The peer closed or reset the connection (an agent does that to a wrong secret).
    Closed(String),
    /// What the peer sent did not authenticate (a wrong secret, or not our protocol).
    Refused(String),
    Io(String),
}

impl std::fmt::Display for HandshakeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            HandshakeError::Closed(d) => write!(f, "the peer closed the connection ({d})"),
            HandshakeError::Refused(d) | HandshakeError::Io(d) => f.write_str(d),
        }
    }
}

/// Runs the handshake on `stream`; on success the link's transport state.
pub fn handshake(
    stream: &mut TcpStream,
    secret: &Secret,
    role: Role,
) -> Result<StatelessTransportState, HandshakeError> {
    let io = |e: std::io::Error| match e.kind() {
        std::io::ErrorKind::UnexpectedEof
        | std::io::ErrorKind::ConnectionReset
        | std::io::ErrorKind::ConnectionAborted
        | std::io::ErrorKind::BrokenPipe => HandshakeError::Closed(e.to_string()),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut => HandshakeError::Io(
            format!("no handshake within {} s", HANDSHAKE_TIMEOUT.as_secs()),
        ),
        _ => HandshakeError::Io(e.to_string()),
    };
    let noise = |e: snow::Error| HandshakeError::Io(format!("noise: {e}"));
    stream
        .set_read_timeout(Some(HANDSHAKE_TIMEOUT))
        .map_err(io)?;
    stream
        .set_write_timeout(Some(HANDSHAKE_TIMEOUT))
        .map_err(io)?;
    let builder = snow::Builder::new(params())
        .prologue(PROLOGUE)
        .map_err(noise)?
        .psk(0, secret.key())
        .map_err(noise)?;
    let mut hs = match role {
        Role::Initiator => builder.build_initiator(),
        Role::Responder => builder.build_responder(),
    }
    .map_err(noise)?;
    let mut buf = [0u8; MAX_HANDSHAKE];
    let mut out = [0u8; MAX_HANDSHAKE];
    let refused = |e: snow::Error| {
        HandshakeError::Refused(format!(
            "the handshake did not authenticate ({e}): the peer holds another secret, or is not a secest agent link"
        ))
    };
    match role {
        Role::Initiator => {
            let n = hs.write_message(&[], &mut out).map_err(noise)?;
            write_noise(stream, &out[..n]).map_err(io)?;
            let n = read_noise(stream, &mut buf, MAX_HANDSHAKE).map_err(io)?;
            hs.read_message(&buf[..n], &mut out).map_err(refused)?;
        }
        Role::Responder => {
            let n = read_noise(stream, &mut buf, MAX_HANDSHAKE).map_err(io)?;
            hs.read_message(&buf[..n], &mut out).map_err(refused)?;
            let n = hs.write_message(&[], &mut out).map_err(noise)?;
            write_noise(stream, &out[..n]).map_err(io)?;
        }
    }
    hs.into_stateless_transport_mode().map_err(noise)
}

struct WriteHalf {
    stream: TcpStream,
    nonce: u64,
    broken: Option<String>,
}

/// The sending side of a link, shared by its owner and its heartbeat thread.
#[derive(Clone)]
pub struct LinkSender {
    half: Arc<Mutex<WriteHalf>>,
    noise: Arc<StatelessTransportState>,
}

impl LinkSender {
    /// Encrypts and sends one message; an error (also every later one) says why.
    pub fn send<T: Serialize>(&self, msg: &T) -> Result<(), String> {
        let mut plain = encode(msg)?;
        let r = self.send_bytes(&plain);
        secest_ipc::wire::wipe(&mut plain);
        r
    }

    fn send_bytes(&self, plain: &[u8]) -> Result<(), String> {
        if plain.len() > MAX_MESSAGE {
            return Err(format!(
                "a message of {} bytes is longer than the link's limit ({MAX_MESSAGE})",
                plain.len()
            ));
        }
        let mut half = self.half.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(why) = &half.broken {
            return Err(why.clone());
        }
        let pieces: Vec<&[u8]> = if plain.is_empty() {
            vec![plain]
        } else {
            plain.chunks(CHUNK).collect()
        };
        let mut chunk = Vec::with_capacity(CHUNK.min(plain.len()) + 1);
        let mut wire = vec![0u8; 2 + MAX_NOISE];
        let last = pieces.len() - 1;
        for (i, piece) in pieces.into_iter().enumerate() {
            chunk.clear();
            chunk.push(u8::from(i != last));
            chunk.extend_from_slice(piece);
            let nonce = half.nonce;
            let n = match self.noise.write_message(nonce, &chunk, &mut wire[2..]) {
                Ok(n) => n,
                Err(e) => {
                    secest_ipc::wire::wipe(&mut chunk);
                    return Err(format!("encrypting: {e}"));
                }
            };
            half.nonce += 1;
            wire[..2].copy_from_slice(&(n as u16).to_be_bytes());
            if let Err(e) = half.stream.write_all(&wire[..2 + n]) {
                let why = format!("sending: {e}");
                half.broken = Some(why.clone());
                secest_ipc::wire::wipe(&mut chunk);
                return Err(why);
            }
        }
        secest_ipc::wire::wipe(&mut chunk);
        Ok(())
    }

    /// Closes the connection in both directions (the peer sees the end at once).
    pub fn close(&self) {
        let mut half = self.half.lock().unwrap_or_else(|e| e.into_inner());
        let _ = half.stream.shutdown(Shutdown::Both);
        half.broken
            .get_or_insert_with(|| "the link is closed".into());
    }
}

/// What the reading side of a link hands on.
#[derive(Debug)]
pub enum Incoming<M> {
    Msg(M),
    /// The link is over: why (the peer closed it, went silent, sent what does not
    /// authenticate or decode).
    Closed(String),
}

/// A link after its handshake: a sender, a thread that reads, decrypts and decodes what
/// arrives and hands it to a channel, and a thread that sends `ping` every [`HEARTBEAT`].
pub struct Link {
    pub sender: LinkSender,
    stop: Arc<AtomicBool>,
}

impl Link {
    /// Starts the reader and the heartbeat. Messages arrive on `tx` through `wrap`; the
    /// last thing the reader sends is `Incoming::Closed`.
    pub fn start<M, P, X>(
        stream: TcpStream,
        noise: StatelessTransportState,
        ping: P,
        tx: Sender<X>,
        wrap: fn(Incoming<M>) -> X,
    ) -> Result<Self, String>
    where
        M: DeserializeOwned + Send + 'static,
        P: Serialize + Send + 'static,
        X: Send + 'static,
    {
        let _ = stream.set_nodelay(true);
        let reader = stream
            .try_clone()
            .map_err(|e| format!("cloning the socket: {e}"))?;
        reader
            .set_read_timeout(Some(LIVENESS))
            .map_err(|e| format!("setting the socket's read timeout: {e}"))?;
        stream
            .set_write_timeout(Some(LIVENESS))
            .map_err(|e| format!("setting the socket's write timeout: {e}"))?;
        let noise = Arc::new(noise);
        let sender = LinkSender {
            half: Arc::new(Mutex::new(WriteHalf {
                stream,
                nonce: 0,
                broken: None,
            })),
            noise: noise.clone(),
        };
        let stop = Arc::new(AtomicBool::new(false));
        std::thread::Builder::new()
            .name("agent-link-rx".into())
            .spawn(move || read_loop(reader, &noise, &tx, wrap))
            .map_err(|e| format!("starting the link's reader: {e}"))?;
        let (beat, stopped) = (sender.clone(), stop.clone());
        std::thread::Builder::new()
            .name("agent-link-hb".into())
            .spawn(move || {
                let step = Duration::from_millis(50);
                let mut since = Duration::ZERO;
                while !stopped.load(Ordering::SeqCst) {
                    std::thread::sleep(step);
                    since += step;
                    if since >= HEARTBEAT {
                        since = Duration::ZERO;
                        if beat.send(&ping).is_err() {
                            return;
                        }
                    }
                }
            })
            .map_err(|e| format!("starting the link's heartbeat: {e}"))?;
        Ok(Self { sender, stop })
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.sender.close();
    }
}

fn read_loop<M: DeserializeOwned, X>(
    mut stream: TcpStream,
    noise: &StatelessTransportState,
    tx: &Sender<X>,
    wrap: fn(Incoming<M>) -> X,
) {
    let why = (|| -> String {
        let mut buf = vec![0u8; MAX_NOISE];
        let mut plain = vec![0u8; MAX_NOISE];
        let mut msg: Vec<u8> = Vec::new();
        let mut nonce = 0u64;
        loop {
            let n = match read_noise(&mut stream, &mut buf, MAX_NOISE) {
                Ok(n) => n,
                Err(e) => {
                    secest_ipc::wire::wipe(&mut msg);
                    return match e.kind() {
                        std::io::ErrorKind::UnexpectedEof => "the peer closed the link".into(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut => format!(
                            "no word from the peer for {} s (its heartbeat is every {} s): it or the network is gone",
                            LIVENESS.as_secs(),
                            HEARTBEAT.as_secs()
                        ),
                        _ => format!("reading from the link: {e}"),
                    };
                }
            };
            let len = match noise.read_message(nonce, &buf[..n], &mut plain) {
                Ok(len) if len >= 1 => len,
                Ok(_) => return "an empty message on the link".into(),
                Err(e) => {
                    return format!("a message on the link does not authenticate ({e})");
                }
            };
            nonce += 1;
            if msg.len() + len - 1 > MAX_MESSAGE {
                secest_ipc::wire::wipe(&mut msg);
                return format!("a message longer than the link's limit ({MAX_MESSAGE} bytes)");
            }
            msg.extend_from_slice(&plain[1..len]);
            let more = plain[0] != 0;
            secest_ipc::wire::wipe(&mut plain[..len]);
            if more {
                continue;
            }
            let decoded = decode::<M>(&msg);
            secest_ipc::wire::wipe(&mut msg);
            msg.clear();
            match decoded {
                Ok(m) => {
                    if tx.send(wrap(Incoming::Msg(m))).is_err() {
                        return "the link's owner is gone".into();
                    }
                }
                Err(e) => return format!("a message on the link does not decode: {e}"),
            }
        }
    })();
    let _ = stream.shutdown(Shutdown::Both);
    let _ = tx.send(wrap(Incoming::Closed(why)));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_noise_pattern_parses() {
        let _ = params();
        assert_eq!(CHUNK + TAG + 1, MAX_NOISE);
    }
}
