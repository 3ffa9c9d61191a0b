//! Runs that span hosts: the hosts file (`orchestrator run --hosts HOSTS.toml`), the
//! placement of the plant and the nodes on hosts, and the per-host set-up of a run (its
//! directory and doorbells), which the orchestrator does itself for the hosts it starts
//! processes on (its own, and `exec` hosts that share its file system) and which a host's
//! agent (`secest-agent`) does on its own host.
//!
//! ```toml
//! plant = "b"                         # optional: the plant's host (default: the first)
//! secret = "deploy.secret"            # optional: the agents' secret (relative: to this file)
//! frames = "udp"                      # optional, deadline timing only: see below
//!
//! [[host]]
//! name = "a"                          # the first host also runs the orchestrator
//! listen = "tcp/10.213.0.1:17400"     # address and base port: slot s listens on base + s
//!
//! [[host]]
//! name = "b"
//! listen = "tcp/10.213.0.2:17400"
//! nodes = [1, 4]                      # optional: nodes placed here
//! agent = "tcp/10.213.0.2:7450"       # optional: started by the agent there
//! secret = "b.secret"                 # optional: this agent's secret (else the top one)
//!
//! [[host]]
//! name = "c"
//! listen = "tcp/10.213.0.3:17400"
//! exec = ["ip", "netns", "exec", "c"] # optional: how to start a process on this host
//! ```
//!
//! `frames`: how frames from a node to a node on another host travel: `"tcp"` (the
//! default: Zenoh over TCP, reliable, so a packet lost on the wire comes late, retransmitted)
//! or `"udp"` (one UDP datagram per frame to the recipient's listen address and port, best
//! effort: a packet lost on the wire is a lost frame, the paper's erasure). Everything else
//! (measurements, reports, `Stop`, the counters) stays on Zenoh over TCP. Only for
//! `--timing deadline`: a lockstep run with `frames = "udp"` is refused (lockstep allows no
//! loss). A host then also receives on the UDP ports of its nodes' slots.
//!
//! `exec` and `agent` exclude each other. When the first host runs an agent, the orchestrator
//! is a host of its own in the plan ([`HostsFile::plan`]): on the first host's address and its
//! slot's port, with its own iceoryx2 prefix, so every process reaches it over Zenoh.
//!
//! A node no host names runs on host `i mod H` (round-robin by node number). Slots: node `i`
//! is `i`, the plant `n`, the orchestrator `n + 1`; so a host listens on ports
//! `base ..= base + n + 1` (one per process placed there; the others stay unused), and two
//! hosts on one address need disjoint ranges.

use crate::bus::Doorbells;
use crate::cleanup;
use crate::net::{slot, HostAddr, NetPlan};
use crate::wire::Endpoint;
use serde::Deserialize;
use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileDto {
    plant: Option<String>,
    secret: Option<String>,
    frames: Option<String>,
    #[serde(default)]
    host: Vec<HostDto>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct HostDto {
    name: String,
    listen: String,
    #[serde(default)]
    nodes: Vec<i64>,
    exec: Option<Vec<String>>,
    agent: Option<String>,
    secret: Option<String>,
}

/// The agent that starts a host's processes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AgentAt {
    /// Where it listens, `tcp/IP:PORT`.
    pub addr: String,
    /// The secret file (made absolute against the hosts file's directory).
    pub secret: PathBuf,
    /// Where the secret was given, for messages: `FILE: host "b": secret` or `FILE: secret`.
    pub secret_field: String,
}

/// One host of a hosts file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Host {
    pub name: String,
    pub addr: IpAddr,
    pub base_port: u16,
    /// The nodes the file places here.
    pub nodes: Vec<usize>,
    /// The launcher prefix of this host's processes (empty: started directly).
    pub exec: Vec<String>,
    /// The agent that starts this host's processes (then `exec` is empty).
    pub agent: Option<AgentAt>,
}

/// A validated hosts file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HostsFile {
    pub hosts: Vec<Host>,
    /// The plant's host, by index.
    pub plant: usize,
    /// `frames = "udp"`: node-to-node frames between hosts as datagrams (deadline timing).
    pub datagrams: bool,
    source: String,
}

/// `tcp/ADDR:PORT` (ADDR an IP address, IPv6 in brackets).
fn parse_listen(s: &str) -> Result<(IpAddr, u16), String> {
    let rest = s
        .strip_prefix("tcp/")
        .ok_or("expected tcp/ADDRESS:PORT (Zenoh listens on TCP; for frames as UDP datagrams in deadline timing give `frames = \"udp\"` at the top of the file: UDP uses the same address and ports)")?;
    let (addr, port) = rest
        .rsplit_once(':')
        .ok_or("expected tcp/ADDRESS:PORT: no port")?;
    if !addr.starts_with('[') && addr.contains(':') {
        return Err(format!(
            "an IPv6 address goes in brackets, as tcp/[{addr}]:{port} (without them the port cannot be told from the address)"
        ));
    }
    let addr = addr
        .strip_prefix('[')
        .and_then(|a| a.strip_suffix(']'))
        .unwrap_or(addr);
    let addr: IpAddr = addr
        .parse()
        .map_err(|_| format!("{addr:?} is not an IP address (host names are not resolved)"))?;
    if addr.is_unspecified() {
        return Err(format!(
            "{addr} is no address the other hosts can connect to: give this host's own"
        ));
    }
    let port: u16 = port
        .parse()
        .ok()
        .filter(|&p| p > 0)
        .ok_or_else(|| format!("port {port:?} is not a number in 1..=65535"))?;
    Ok((addr, port))
}

impl HostsFile {
    /// Parses and checks a hosts file (`source` names it in errors; relative secret paths
    /// are taken as they are). What depends on the scenario (node numbers, port ranges) is
    /// checked by [`place`](Self::place).
    pub fn parse(text: &str, source: &str) -> Result<Self, String> {
        Self::parse_in(text, source, Path::new(""))
    }

    /// [`parse`](Self::parse), with relative secret paths taken relative to `dir` (the hosts
    /// file's directory).
    pub fn parse_in(text: &str, source: &str, dir: &Path) -> Result<Self, String> {
        let dto: FileDto = toml::from_str(text).map_err(|e| format!("{source}: {e}"))?;
        let path_of = |p: &str| {
            let p = Path::new(p);
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                dir.join(p)
            }
        };
        if dto.secret.as_deref() == Some("") {
            return Err(format!("{source}: secret: expected a file name"));
        }
        let mut any_agent = false;
        if dto.host.is_empty() {
            return Err(format!(
                "{source}: no [[host]]: a hosts file names at least one host"
            ));
        }
        let mut hosts: Vec<Host> = Vec::new();
        for (i, h) in dto.host.into_iter().enumerate() {
            let at = format!("{source}: host[{i}] ({:?})", h.name);
            if h.name.is_empty()
                || !h
                    .name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            {
                return Err(format!(
                    "{at}: name: expected letters, digits, '-' or '_' (at least one)"
                ));
            }
            if hosts.iter().any(|o| o.name == h.name) {
                return Err(format!("{at}: name: host {:?} is named twice", h.name));
            }
            let (addr, base_port) = parse_listen(&h.listen)
                .map_err(|e| format!("{at}: listen = {:?}: {e}", h.listen))?;
            let exec = match h.exec {
                None => Vec::new(),
                Some(v) if v.first().is_some_and(|p| !p.is_empty()) => v,
                Some(_) => {
                    return Err(format!(
                        "{at}: exec: expected a command and its arguments, e.g. [\"ip\", \"netns\", \"exec\", \"NAME\"]"
                    ))
                }
            };
            if h.secret.is_some() && h.agent.is_none() {
                return Err(format!(
                    "{at}: secret: only a host with an `agent` has a secret (this host's processes are started by the orchestrator)"
                ));
            }
            let agent = match h.agent {
                None => None,
                Some(_) if !exec.is_empty() => {
                    return Err(format!(
                        "{at}: exec and agent exclude each other: a host's processes are started either through a launcher prefix (exec, on a file system shared with the orchestrator) or by the agent on that host"
                    ))
                }
                Some(a) => {
                    parse_listen(&a).map_err(|e| format!("{at}: agent = {a:?}: {e}"))?;
                    let (secret, secret_field) = match (&h.secret, &dto.secret) {
                        (Some(s), _) if s.is_empty() => {
                            return Err(format!("{at}: secret: expected a file name"))
                        }
                        (Some(s), _) => (path_of(s), format!("{source}: host {:?}: secret", h.name)),
                        (None, Some(s)) => (path_of(s), format!("{source}: secret")),
                        (None, None) => {
                            return Err(format!(
                                "{at}: agent: no secret: give `secret = \"FILE\"` on this host or at the top of the file (the file every agent was started with, --secret)"
                            ))
                        }
                    };
                    any_agent = true;
                    Some(AgentAt {
                        addr: a,
                        secret,
                        secret_field,
                    })
                }
            };
            let mut nodes = Vec::new();
            for &n in &h.nodes {
                let n = usize::try_from(n)
                    .map_err(|_| format!("{at}: nodes: {n} is not a node number"))?;
                nodes.push(n);
            }
            hosts.push(Host {
                name: h.name,
                addr,
                base_port,
                nodes,
                exec,
                agent,
            });
        }
        if dto.secret.is_some() && !any_agent {
            return Err(format!(
                "{source}: secret: no host has an `agent`, so no secret is used"
            ));
        }
        let plant = match dto.plant {
            None => 0,
            Some(p) => hosts.iter().position(|h| h.name == p).ok_or_else(|| {
                format!(
                    "{source}: plant = {p:?}: unknown host (the hosts are {})",
                    hosts
                        .iter()
                        .map(|h| format!("{:?}", h.name))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })?,
        };
        let datagrams = match dto.frames.as_deref() {
            None | Some("tcp") => false,
            Some("udp") => true,
            Some(other) => {
                return Err(format!(
                    "{source}: frames = {other:?}: expected \"tcp\" (the default: reliable) or \"udp\" (best-effort datagrams, --timing deadline only)"
                ))
            }
        };
        Ok(Self {
            hosts,
            plant,
            datagrams,
            source: source.into(),
        })
    }

    /// Reads and parses a hosts file (relative secret paths: relative to its directory).
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("reading the hosts file {}: {e}", path.display()))?;
        let dir = path.parent().unwrap_or(Path::new(""));
        Self::parse_in(&text, &path.display().to_string(), dir)
    }

    /// The file's name, as errors give it.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// Whether the orchestrator is a host of its own in the plan: when the first host's
    /// processes are started by its agent (they use the agent's iceoryx2 prefix, which the
    /// orchestrator does not share), the orchestrator is an extra host, index `hosts.len()`,
    /// on the first host's address; everything reaches it over Zenoh.
    pub fn orchestrator_apart(&self) -> bool {
        self.hosts.first().is_some_and(|h| h.agent.is_some())
    }

    /// The host of every endpoint of a run of `nodes` nodes, by [`slot`], checked against the
    /// scenario: node numbers in range and placed once, ports in range and not shared.
    pub fn place(&self, nodes: usize) -> Result<Vec<u16>, String> {
        let src = &self.source;
        let mut host_of: Vec<Option<u16>> = vec![None; nodes + 2];
        for (h, host) in self.hosts.iter().enumerate() {
            for &i in &host.nodes {
                let at = format!("{src}: host {:?}: nodes", host.name);
                let place = host_of.get_mut(i).filter(|_| i < nodes).ok_or_else(|| {
                    format!("{at}: node {i} does not exist (the scenario has nodes 0..{nodes})")
                })?;
                if let Some(other) = *place {
                    return Err(format!(
                        "{at}: node {i} is placed twice (also on host {:?})",
                        self.hosts[other as usize].name
                    ));
                }
                *place = Some(h as u16);
            }
        }
        let count = self.hosts.len();
        for (i, p) in host_of.iter_mut().enumerate().take(nodes) {
            p.get_or_insert((i % count) as u16);
        }
        host_of[slot(Endpoint::Plant, nodes)] = Some(self.plant as u16);
        host_of[slot(Endpoint::Orchestrator, nodes)] = Some(0);
        let last = nodes + 1;
        for (i, a) in self.hosts.iter().enumerate() {
            if a.base_port as usize + last > u16::MAX as usize {
                return Err(format!(
                    "{src}: host {:?}: listen: ports {}..={} do not fit below 65536 ({} processes' slots)",
                    a.name,
                    a.base_port,
                    a.base_port as usize + last,
                    nodes + 2
                ));
            }
            for b in &self.hosts[..i] {
                let (a0, b0) = (a.base_port as usize, b.base_port as usize);
                if a.addr == b.addr && a0 <= b0 + last && b0 <= a0 + last {
                    return Err(format!(
                        "{src}: hosts {:?} and {:?} listen on one address ({}) with overlapping ports ({}..={} and {}..={}): give them base ports at least {} apart",
                        b.name, a.name, a.addr, b0, b0 + last, a0, a0 + last, nodes + 2
                    ));
                }
            }
        }
        Ok(host_of.into_iter().map(|h| h.unwrap_or(0)).collect())
    }

    /// The plan every process of the run gets (`namespace`: the run's Zenoh namespace;
    /// `deadline`: the run has `--timing deadline`, without which `frames = "udp"` is
    /// refused). With [`orchestrator_apart`](Self::orchestrator_apart), the orchestrator's
    /// slot is on an extra host (index `hosts.len()`) with the first host's address and base
    /// port: its port is its slot's there, which no process of the first host uses.
    pub fn plan(
        &self,
        mut host_of: Vec<u16>,
        namespace: String,
        deadline: bool,
    ) -> Result<NetPlan, String> {
        if self.datagrams && !deadline {
            return Err(format!(
                "{}: frames = \"udp\" is for --timing deadline only: lockstep allows no loss (its frames go over TCP, and its digests equal simulate's); run with --timing deadline --period MS, or leave out frames",
                self.source
            ));
        }
        let mut hosts: Vec<HostAddr> = self
            .hosts
            .iter()
            .map(|h| HostAddr {
                addr: h.addr.to_string(),
                base_port: h.base_port,
            })
            .collect();
        if self.orchestrator_apart() {
            let nodes = host_of.len().saturating_sub(2);
            if let Some(o) = host_of.get_mut(slot(Endpoint::Orchestrator, nodes)) {
                *o = hosts.len() as u16;
            }
            hosts.push(hosts[0].clone());
        }
        Ok(NetPlan {
            namespace,
            host_of,
            hosts,
            datagrams: self.datagrams,
        })
    }
}

/// One host's part of a run, once prepared.
pub struct HostRun {
    /// The iceoryx2 prefix of this host's processes.
    pub prefix: String,
    /// The run directory (iceoryx2's root path), and the same with a trailing `/`, as the
    /// launch spec carries it.
    pub root: PathBuf,
    pub root_str: String,
    /// The doorbells of the run on this host (every endpoint has a slot; the processes of
    /// this host use theirs).
    pub bells: Arc<Doorbells>,
}

/// Prepares one host's part of a run of `nodes` nodes under `base` (the host's run
/// directory base, [`cleanup::base_dir`]): makes `base` private, sweeps what crashed runs
/// left, creates the run directory `base/prefix/` with `owner.pid` (`owner`: the process whose
/// death makes the run stale) and the doorbells. Refuses a run directory too long for
/// iceoryx2's socket paths before creating anything. The orchestrator calls it for every host
/// when hosts share a file system; a host's agent calls it on its own host.
pub fn prepare_host(
    base: &Path,
    prefix: &str,
    nodes: usize,
    owner: u32,
) -> Result<HostRun, String> {
    let root = base.join(prefix);
    let root_str = format!("{}/", root.display());
    // Checked before anything is created, so a refused directory leaves nothing behind.
    if root_str.len() > 48 {
        let max_base = 48usize.saturating_sub(prefix.len() + 2);
        return Err(format!(
            "the run directory {root_str} is too long ({} bytes): iceoryx2 keeps Unix sockets there, whose paths are limited to 108 bytes; set SECEST_RUN_DIR to a directory of at most {max_base} bytes (it is {})",
            root_str.len(),
            base.display().to_string().len()
        ));
    }
    cleanup::prepare_private_dir(base)?;
    cleanup::sweep_stale(base);
    // owner.pid is written under a temporary name and renamed, so a concurrent sweep never
    // sees a run directory without its owner.
    cleanup::prepare_private_dir(&root)?;
    let tmp_pid = root.join(".owner.pid.tmp");
    std::fs::write(&tmp_pid, owner.to_string())
        .map_err(|e| format!("writing {}: {e}", tmp_pid.display()))?;
    std::fs::rename(&tmp_pid, root.join("owner.pid"))
        .map_err(|e| format!("renaming {}: {e}", tmp_pid.display()))?;
    let bells = Doorbells::create(&root.join(Doorbells::FILE), nodes).map_err(|e| e.to_string())?;
    Ok(HostRun {
        prefix: prefix.into(),
        root,
        root_str,
        bells,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO: &str = r#"
plant = "b"
[[host]]
name = "a"
listen = "tcp/10.0.0.1:7000"
[[host]]
name = "b"
listen = "tcp/[fd00::2]:7000"
nodes = [1, 4]
exec = ["ip", "netns", "exec", "b"]
"#;

    fn err(text: &str, nodes: usize) -> String {
        match HostsFile::parse(text, "H").and_then(|h| h.place(nodes)) {
            Ok(p) => panic!("accepted: {p:?}"),
            Err(e) => e,
        }
    }

    #[test]
    fn placement_is_explicit_or_round_robin() {
        let h = HostsFile::parse(TWO, "H").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(h.hosts[1].exec.len(), 4);
        let p = h.place(5).unwrap_or_else(|e| panic!("{e}"));
        // nodes 0 2 3 round-robin (0, 0, 1), 1 and 4 on b, the plant on b, orchestrator a.
        assert_eq!(p, vec![0, 1, 0, 1, 1, 1, 0]);
        let plan = h
            .plan(p, "secest/x".into(), false)
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(!plan.datagrams);
        assert_eq!(
            plan.locator(Endpoint::Node(4)).ok().as_deref(),
            Some("tcp/[fd00::2]:7004")
        );
    }

    #[test]
    fn what_is_wrong_is_named() {
        let one = |extra: &str| {
            format!("[[host]]\nname = \"a\"\nlisten = \"tcp/127.0.0.1:7000\"\n{extra}\n")
        };
        assert!(err("", 3).contains("no [[host]]"));
        assert!(err(&one("nodes = [3]"), 3).contains("node 3 does not exist"));
        assert!(err(&one("nodes = [-1]"), 3).contains("-1 is not a node number"));
        assert!(err(&one("nodes = [1, 1]"), 3).contains("node 1 is placed twice"));
        assert!(err(&one("exec = []"), 3).contains("exec"));
        // An IPv6 address without brackets: its port cannot be told from it.
        let v6 = "[[host]]\nname = \"a\"\nlisten = \"tcp/::1:7000\"\n";
        assert!(err(v6, 3).contains("tcp/[::1]:7000"), "{}", err(v6, 3));
        assert!(err(&one("colour = 1"), 3).contains("unknown field"));
        assert!(
            err(&format!("plant = \"z\"\n{}", one("")), 3).contains("plant = \"z\": unknown host")
        );
        for (bad, why) in [
            ("udp/1.2.3.4:5", "give `frames = \"udp\"` at the top"),
            ("tcp/1.2.3.4", "no port"),
            ("tcp/example.org:80", "not an IP address"),
            (
                "tcp/0.0.0.0:80",
                "no address the other hosts can connect to",
            ),
            ("tcp/1.2.3.4:0", "not a number in 1..=65535"),
            ("tcp/1.2.3.4:99999", "not a number"),
        ] {
            let e = err(&format!("[[host]]\nname = \"a\"\nlisten = \"{bad}\"\n"), 3);
            assert!(
                e.contains("host[0] (\"a\"): listen") && e.contains(why),
                "{bad}: {e}"
            );
        }
        let two = format!(
            "{}[[host]]\nname = \"a\"\nlisten = \"tcp/127.0.0.1:9000\"\n",
            one("")
        );
        assert!(err(&two, 3).contains("named twice"));
        let near = format!(
            "{}[[host]]\nname = \"b\"\nlisten = \"tcp/127.0.0.1:7004\"\n",
            one("")
        );
        assert!(err(&near, 3).contains("overlapping ports"));
        assert!(
            HostsFile::parse(&near, "H")
                .and_then(|h| h.place(2))
                .is_ok(),
            "4 slots fit"
        );
        assert!(err(&one("").replace("7000", "65534"), 3).contains("do not fit"));
        let placed = format!(
            "{}[[host]]\nname = \"b\"\nlisten = \"tcp/10.0.0.2:7000\"\nnodes = [0]\n",
            one("nodes = [0]")
        );
        assert!(err(&placed, 3).contains("also on host \"a\""));
    }

    #[test]
    fn frames_over_udp_are_for_deadline_timing_only() {
        let text = format!("frames = \"udp\"\n{TWO}");
        let h = HostsFile::parse(&text, "H").unwrap_or_else(|e| panic!("{e}"));
        assert!(h.datagrams);
        let p = h.place(5).unwrap_or_else(|e| panic!("{e}"));
        let e = h
            .plan(p.clone(), "secest/x".into(), false)
            .err()
            .unwrap_or_else(|| panic!("lockstep with datagrams accepted"));
        assert!(
            e.contains("H: frames = \"udp\" is for --timing deadline only"),
            "{e}"
        );
        let plan = h
            .plan(p, "secest/x".into(), true)
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(plan.datagrams);
        // Node to node across hosts only: nodes 0 and 2 are on a, 1 and 4 on b.
        assert!(plan.datagram_link(Endpoint::Node(0), Endpoint::Node(1)));
        assert!(!plan.datagram_link(Endpoint::Node(0), Endpoint::Node(2)));
        assert!(!plan.datagram_link(Endpoint::Plant, Endpoint::Node(0)));
        assert!(!plan.datagram_link(Endpoint::Node(1), Endpoint::Orchestrator));
        let tcp = format!("frames = \"tcp\"\n{TWO}");
        assert!(!HostsFile::parse(&tcp, "H").is_ok_and(|h| h.datagrams));
        assert!(HostsFile::parse(&tcp, "H").is_ok());
        let e = err(&format!("frames = \"quic\"\n{TWO}"), 5);
        assert!(e.contains("H: frames = \"quic\": expected \"tcp\""), "{e}");
    }

    #[test]
    fn agents_and_their_secrets_are_checked() {
        let host = |name: &str, extra: &str| {
            format!("[[host]]\nname = \"{name}\"\nlisten = \"tcp/10.0.0.1:7000\"\n{extra}\n")
        };
        let agent = "agent = \"tcp/10.0.0.2:7450\"";
        let text = format!(
            "secret = \"all.secret\"\n{}{}",
            host("a", ""),
            host("b", &format!("{agent}\nsecret = \"/etc/b.secret\""))
        )
        .replace("10.0.0.1:7000\"\nagent", "10.0.0.2:7000\"\nagent");
        let h =
            HostsFile::parse_in(&text, "H", Path::new("/cfg")).unwrap_or_else(|e| panic!("{e}"));
        assert!(h.hosts[0].agent.is_none());
        let b = h.hosts[1]
            .agent
            .clone()
            .unwrap_or_else(|| panic!("b has an agent"));
        assert_eq!(b.secret, PathBuf::from("/etc/b.secret"));
        assert_eq!(b.secret_field, "H: host \"b\": secret");
        assert!(!h.orchestrator_apart());
        // The top-level secret, relative to the hosts file's directory.
        let text = format!("secret = \"all.secret\"\n{}", host("a", agent));
        let h =
            HostsFile::parse_in(&text, "H", Path::new("/cfg")).unwrap_or_else(|e| panic!("{e}"));
        let a = h.hosts[0]
            .agent
            .clone()
            .unwrap_or_else(|| panic!("a has an agent"));
        assert_eq!(a.secret, PathBuf::from("/cfg/all.secret"));
        // The first host runs an agent: the orchestrator is a host of its own on its address.
        assert!(h.orchestrator_apart());
        let p = h.place(2).unwrap_or_else(|e| panic!("{e}"));
        let plan = h
            .plan(p, "secest/x".into(), false)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(plan.host_of, vec![0, 0, 0, 1]);
        assert!(!plan.same_host(Endpoint::Orchestrator, Endpoint::Node(0)));
        assert_eq!(
            plan.locator(Endpoint::Orchestrator).ok().as_deref(),
            Some("tcp/10.0.0.1:7003")
        );
        for (text, why) in [
            (
                host("a", &format!("{agent}\nexec = [\"ip\"]")),
                "exec and agent exclude each other",
            ),
            (host("a", agent), "agent: no secret"),
            (
                host("a", "secret = \"s\""),
                "host[0] (\"a\"): secret: only a host with an `agent`",
            ),
            (
                format!("secret = \"s\"\n{}", host("a", "")),
                "H: secret: no host has an `agent`",
            ),
            (
                host("a", "agent = \"tcp/10.0.0.2\"\nsecret = \"s\""),
                "host[0] (\"a\"): agent = \"tcp/10.0.0.2\": expected tcp/ADDRESS:PORT: no port",
            ),
            (
                host("a", "agent = \"10.0.0.2:1\"\nsecret = \"s\""),
                "agent = \"10.0.0.2:1\": expected tcp/",
            ),
            (
                host("a", &format!("{agent}\nsecret = \"\"")),
                "secret: expected a file name",
            ),
        ] {
            let e = err(&text, 3);
            assert!(e.contains(why), "{text}: {e}");
        }
    }

    #[test]
    fn the_example_hosts_file_is_valid() {
        let text = include_str!("../../configs/hosts/agents.toml");
        let h = HostsFile::parse_in(text, "configs/hosts/agents.toml", Path::new("/d"))
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(h.hosts.iter().all(|h| h.agent.is_some()));
        let secrets: Vec<_> = h
            .hosts
            .iter()
            .filter_map(|h| h.agent.as_ref().map(|a| a.secret.clone()))
            .collect();
        assert_eq!(
            secrets,
            ["/d/deploy.secret", "/d/deploy.secret", "/d/c.secret"].map(PathBuf::from)
        );
        h.place(12).unwrap_or_else(|e| panic!("{e}"));
    }
}
