//! The orchestrator's side of the agent link: [`Client`].
//!
//! ```no_run
//! # use secest_agent::{Client, Program, Secret, Event};
//! # use std::time::Duration;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let secret = Secret::load("deploy.secret".as_ref())?;
//! let mut agent = Client::connect("tcp/10.0.0.2:7450", &secret, Duration::from_secs(10))?;
//! let run = agent.prepare(0x1234, 4)?; // run.prefix and run.root go into the launch specs
//! let launch_spec: Vec<u8> = Vec::new(); // secest_ipc::wire::encode(&launch)
//! let plant = agent.spawn(Program::Plant, &[], &[], &launch_spec)?;
//! while let Some(ev) = agent.poll_event(Duration::from_millis(20))? {
//!     if let Event::Exited { id, status } = ev { eprintln!("{id:?} ended: {status}") }
//! }
//! agent.stop(Duration::from_secs(30))?;
//! # Ok(()) }
//! ```

use crate::link::{handshake, HandshakeError, Incoming, Link, Role};
use crate::proto::{ChildStatus, FromAgent, Hello, Program, ToAgent};
use crate::secret::Secret;
use std::collections::VecDeque;
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

/// What went wrong with an agent; every variant names the host (as given to `connect`).
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("agent {host}: not reachable: {detail}")]
    Unreachable { host: String, detail: String },
    #[error("agent {host}: refused the link: {detail} (is its --secret the same file as ours?)")]
    Authentication { host: String, detail: String },
    #[error("agent {host}: {detail}")]
    VersionMismatch { host: String, detail: String },
    #[error("agent {host}: the link is lost (the agent or its host died, or the network is gone): {detail}")]
    Lost { host: String, detail: String },
    #[error("agent {host}: refused: {detail}")]
    Refused { host: String, detail: String },
    #[error("agent {host}: the run's resources could not all be removed: {}", leftovers.join(", "))]
    Leftovers {
        host: String,
        leftovers: Vec<String>,
    },
    #[error("agent {host}: {detail}")]
    Other { host: String, detail: String },
}

/// A child started through an agent (unique within its session).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ChildId(pub u32);

/// What the agent tells about its children.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Event {
    Exited {
        id: ChildId,
        status: ChildStatus,
    },
    /// A line of the child's standard error (at most 4 KiB; at most 1,000 lines per child).
    Stderr {
        id: ChildId,
        line: String,
    },
}

/// A run set up on the agent's host: what the launch specs of its children there must say.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Prepared {
    /// The iceoryx2 prefix of the run on this host.
    pub prefix: String,
    /// The iceoryx2 root path of the run on this host (ends with `/`).
    pub root: String,
}

/// One session with one agent: one run on its host. Dropping it without
/// [`stop`](Self::stop) closes the link, and the agent then kills the run's children and
/// cleans up as it does when an orchestrator vanishes.
pub struct Client {
    host: String,
    link: Link,
    rx: Receiver<Incoming<FromAgent>>,
    agent: Hello,
    next: u32,
    pending: VecDeque<Event>,
    lost: Option<String>,
    pids: std::collections::BTreeMap<ChildId, u32>,
}

fn parse_addr(host: &str) -> Result<SocketAddr, String> {
    let plain = host.strip_prefix("tcp/").unwrap_or(host);
    plain
        .to_socket_addrs()
        .map_err(|e| format!("{plain} is not an address (expected tcp/ADDR:PORT): {e}"))?
        .next()
        .ok_or_else(|| format!("{plain} resolves to no address"))
}

impl Client {
    /// Connects to the agent at `host` (`tcp/ADDR:PORT` or `ADDR:PORT`), runs the Noise
    /// handshake with `secret` and compares versions, all within `timeout` (each step).
    pub fn connect(host: &str, secret: &Secret, timeout: Duration) -> Result<Self, AgentError> {
        let name = host.to_string();
        let unreachable = |detail: String| AgentError::Unreachable {
            host: name.clone(),
            detail,
        };
        let addr = parse_addr(host).map_err(&unreachable)?;
        let mut stream = TcpStream::connect_timeout(&addr, timeout)
            .map_err(|e| unreachable(format!("connecting to {addr}: {e}")))?;
        let noise = handshake(&mut stream, secret, Role::Initiator).map_err(|e| match e {
            HandshakeError::Closed(d) => AgentError::Authentication {
                host: name.clone(),
                detail: format!("it closed the connection during the handshake ({d})"),
            },
            HandshakeError::Refused(d) => AgentError::Authentication {
                host: name.clone(),
                detail: d,
            },
            HandshakeError::Io(d) => AgentError::Other {
                host: name.clone(),
                detail: format!("handshake: {d}"),
            },
        })?;
        let (tx, rx) = std::sync::mpsc::channel();
        let link = Link::start(stream, noise, ToAgent::Ping, tx, |m| m).map_err(|d| {
            AgentError::Other {
                host: name.clone(),
                detail: d,
            }
        })?;
        let mut me = Self {
            host: name,
            link,
            rx,
            agent: Hello::ours(),
            next: 0,
            pending: VecDeque::new(),
            lost: None,
            pids: Default::default(),
        };
        let ours = Hello::ours();
        me.send(&ToAgent::Hello(ours.clone()))?;
        let deadline = Instant::now() + timeout;
        let theirs = me.wait_for(deadline, "its hello", |m| match m {
            FromAgent::Hello(h) => Ok(h),
            other => Err(other),
        })?;
        if let Some(why) = ours.mismatch("this orchestrator", &theirs, "the agent") {
            return Err(AgentError::VersionMismatch {
                host: me.host.clone(),
                detail: why,
            });
        }
        me.agent = theirs;
        Ok(me)
    }

    /// The host as given to `connect`.
    pub fn host(&self) -> &str {
        &self.host
    }

    /// The agent's version (equal to ours once connected).
    pub fn agent_version(&self) -> &Hello {
        &self.agent
    }

    fn err_lost(&self, detail: String) -> AgentError {
        AgentError::Lost {
            host: self.host.clone(),
            detail,
        }
    }

    fn send(&mut self, m: &ToAgent) -> Result<(), AgentError> {
        if let Some(why) = &self.lost {
            return Err(self.err_lost(why.clone()));
        }
        self.link.sender.send(m).map_err(|d| {
            self.lost = Some(d.clone());
            self.err_lost(d)
        })
    }

    /// Receives one message (skipping pings) until `deadline`: `Ok(None)` when it passes or
    /// when an event came (queued in `pending`).
    fn recv(&mut self, deadline: Instant) -> Result<Option<FromAgent>, AgentError> {
        loop {
            if let Some(why) = &self.lost {
                return Err(self.err_lost(why.clone()));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            let m = match self.rx.recv_timeout(left) {
                Ok(Incoming::Msg(m)) => m,
                Ok(Incoming::Closed(why)) => {
                    self.lost = Some(why.clone());
                    return Err(self.err_lost(why));
                }
                Err(RecvTimeoutError::Timeout) => return Ok(None),
                Err(RecvTimeoutError::Disconnected) => {
                    let why = "the link's reader ended".to_string();
                    self.lost = Some(why.clone());
                    return Err(self.err_lost(why));
                }
            };
            match m {
                FromAgent::Ping => continue,
                FromAgent::Refused(why) => {
                    self.lost = Some(format!("the agent ended the session: {why}"));
                    return Err(AgentError::Refused {
                        host: self.host.clone(),
                        detail: why,
                    });
                }
                FromAgent::Exited { id, status } => self.pending.push_back(Event::Exited {
                    id: ChildId(id),
                    status,
                }),
                FromAgent::Stderr { id, line } => self.pending.push_back(Event::Stderr {
                    id: ChildId(id),
                    line,
                }),
                other => return Ok(Some(other)),
            }
            // An event was queued.
            return Ok(None);
        }
    }

    /// Waits until `deadline` for the reply `pick` accepts (events are queued meanwhile).
    fn wait_for<T>(
        &mut self,
        deadline: Instant,
        what: &str,
        mut pick: impl FnMut(FromAgent) -> Result<T, FromAgent>,
    ) -> Result<T, AgentError> {
        loop {
            match self.recv(deadline)? {
                None if Instant::now() < deadline => continue,
                None => {
                    return Err(AgentError::Other {
                        host: self.host.clone(),
                        detail: format!("no {what} in time"),
                    })
                }
                Some(m) => match pick(m) {
                    Ok(t) => return Ok(t),
                    Err(other) => {
                        return Err(AgentError::Other {
                            host: self.host.clone(),
                            detail: format!("expected {what}, got {other:?}"),
                        })
                    }
                },
            }
        }
    }

    /// Sets up a run of `nodes` nodes on the agent's host (its private run directory, the
    /// doorbells); `run` is the run's id, for the agent's logs. Once per session.
    pub fn prepare(&mut self, run: u64, nodes: usize) -> Result<Prepared, AgentError> {
        let nodes = u32::try_from(nodes).map_err(|_| AgentError::Other {
            host: self.host.clone(),
            detail: format!("{nodes} nodes are too many"),
        })?;
        self.send(&ToAgent::Prepare { run, nodes })?;
        let deadline = Instant::now() + Duration::from_secs(60);
        self.wait_for(deadline, "reply to prepare", |m| match m {
            FromAgent::Prepared { prefix, root } => Ok(Prepared { prefix, root }),
            other => Err(other),
        })
    }

    /// Starts `program` on the agent's host with `args`, the environment `env` (names from
    /// [`crate::proto::ALLOWED_ENV`] only) and `stdin` (the launch spec) on its standard
    /// input; returns once the agent says it started.
    pub fn spawn(
        &mut self,
        program: Program,
        args: &[&str],
        env: &[(&str, &str)],
        stdin: &[u8],
    ) -> Result<ChildId, AgentError> {
        let id = self.next;
        self.next += 1;
        self.send(&ToAgent::Spawn {
            id,
            program,
            args: args.iter().map(|s| s.to_string()).collect(),
            env: env
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
            stdin: stdin.to_vec(),
        })?;
        let deadline = Instant::now() + Duration::from_secs(60);
        let host = self.host.clone();
        let (id, pid) = self.wait_for(deadline, "reply to spawn", |m| match m {
            FromAgent::Started { id: got, pid } if got == id => Ok(Ok((ChildId(id), pid))),
            FromAgent::SpawnFailed { id: got, error } if got == id => Ok(Err(AgentError::Other {
                host: host.clone(),
                detail: format!("starting {}: {error}", program.file_name()),
            })),
            other => Err(other),
        })??;
        self.pids.insert(id, pid);
        Ok(id)
    }

    /// The pid of a child on the agent's host (for messages; it means nothing here).
    pub fn pid(&self, id: ChildId) -> Option<u32> {
        self.pids.get(&id).copied()
    }

    /// `kill -9` of one child (fault injection); its exit comes as an event.
    pub fn kill(&mut self, id: ChildId) -> Result<(), AgentError> {
        self.send(&ToAgent::Kill { id: id.0 })
    }

    /// The next event, waiting at most `timeout`: `Ok(None)` when there was none. An error
    /// when the link is lost (the agent died, or its host, or the network).
    pub fn poll_event(&mut self, timeout: Duration) -> Result<Option<Event>, AgentError> {
        if let Some(e) = self.pending.pop_front() {
            return Ok(Some(e));
        }
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(m) = self.recv(deadline)? {
                return Err(AgentError::Other {
                    host: self.host.clone(),
                    detail: format!("unexpected message {m:?}"),
                });
            }
            if let Some(e) = self.pending.pop_front() {
                return Ok(Some(e));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    /// Ends the run on the agent's host: the agent kills the children that are left, waits
    /// for them and removes the run's resources. Returns the events that came meanwhile
    /// (exits, stderr); an error when the agent reports leftovers or does not answer within
    /// `timeout`.
    pub fn stop(mut self, timeout: Duration) -> Result<Vec<Event>, AgentError> {
        self.send(&ToAgent::Stop)?;
        let deadline = Instant::now() + timeout;
        let leftovers = self.wait_for(deadline, "reply to stop", |m| match m {
            FromAgent::Stopped { leftovers } => Ok(leftovers),
            other => Err(other),
        })?;
        if !leftovers.is_empty() {
            return Err(AgentError::Leftovers {
                host: self.host.clone(),
                leftovers,
            });
        }
        Ok(self.pending.drain(..).collect())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_client_can_move_to_another_thread() {
        fn send<T: Send>() {}
        send::<super::Client>();
    }

    #[test]
    fn addresses_are_parsed_with_or_without_the_transport() {
        assert_eq!(
            super::parse_addr("tcp/127.0.0.1:7450").unwrap().port(),
            7450
        );
        assert!(super::parse_addr("127.0.0.1:1").is_ok());
        let e = super::parse_addr("tcp/nowhere").unwrap_err();
        assert!(e.contains("tcp/ADDR:PORT"), "{e}");
    }
}
