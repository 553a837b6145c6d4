//! A rig split over hosts (`[bridge]`): which host each process runs on, the services
//! that cross between hosts, and how the hosts' bridges reach each other (zenoh
//! endpoints, TLS, the link's timeout).
//!
//! Each host runs its own iceoryx2 domain and one process of role `bridge`, which carries
//! the services named here between its domain and the others' over zenoh: a service goes
//! from the host of the process that publishes it to every other host, so its direction
//! follows from the process list; a `from` that says otherwise, or a service published on
//! two hosts, is refused. The checks here need no zenoh: the bridge process builds its
//! session from this.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::rig::processes::{ProcessEntry, Role};
use crate::wire::services as s;

/// `[bridge]`: the hosts of a split rig and the services between them.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    /// The first segment of every zenoh key expression (`<key_prefix>/hw/valves` for
    /// `float/hw/valves`): rigs on one network keep apart by it. Default `float`.
    #[serde(default = "d_prefix")]
    pub key_prefix: String,
    /// A link that carries nothing (not even zenoh's keep-alives) this long is down: the
    /// zenoh lease (ms). Default 500.
    #[serde(default = "d_link_timeout")]
    pub link_timeout_ms: f64,
    /// How long a bridge waits for the other hosts' bridges before it reports failure
    /// (s); `float up` waits this long for it to be ready. Default 60.
    #[serde(default = "d_join_timeout")]
    pub join_timeout_s: f64,
    /// The hosts (`[bridge.hosts.<name>]`), each named by the process entries' `host`.
    #[serde(default)]
    pub hosts: BTreeMap<String, BridgeHost>,
    /// The services that cross between hosts.
    #[serde(default)]
    pub services: Vec<BridgedService>,
    /// Mutual TLS between the bridges (`[bridge.tls]`): then every endpoint is `tls/`,
    /// every host has its certificate, and only peers with a certificate of this CA join.
    #[serde(default)]
    pub tls: Option<TlsConfig>,
}

fn d_prefix() -> String {
    "float".into()
}
fn d_link_timeout() -> f64 {
    500.0
}
fn d_join_timeout() -> f64 {
    60.0
}

/// How a host's bridge takes part in zenoh.
#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum ZenohMode {
    /// A peer: listens and connects as its endpoints say (the default).
    #[default]
    Peer,
    /// A client: only connects (to the other host's bridge, or to a zenoh router).
    Client,
}

impl ZenohMode {
    /// zenoh's name of the mode.
    pub fn name(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
        }
    }
}

/// `[bridge.hosts.<name>]`: one host of the rig.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BridgeHost {
    /// zenoh mode of its bridge: `peer` (default) or `client`.
    #[serde(default)]
    pub mode: ZenohMode,
    /// zenoh endpoints its bridge listens on (`tcp/10.0.0.1:7447`): only these
    /// interfaces.
    #[serde(default)]
    pub listen: Vec<String>,
    /// zenoh endpoints of other hosts' bridges it connects to (retried until they come).
    #[serde(default)]
    pub connect: Vec<String>,
    /// Its iceoryx2 domain, instead of the rig's `domain` (two hosts on one machine, as
    /// in the tests, need two).
    #[serde(default)]
    pub domain: Option<String>,
    /// With `[bridge.tls]`: its certificate (PEM), relative to the rig file; its common
    /// name is the host's name.
    #[serde(default)]
    pub cert: Option<PathBuf>,
    /// With `[bridge.tls]`: its private key (PEM).
    #[serde(default)]
    pub key: Option<PathBuf>,
}

/// `[bridge.tls]`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    /// The certificate authority every host's certificate is signed by (PEM).
    pub ca: PathBuf,
}

/// A service that crosses: its name, or `{ name, from }` with the host that publishes it.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum BridgedService {
    /// The service; it goes from its publisher's host.
    Name(String),
    /// The service and the host it goes from.
    Routed {
        /// The service.
        name: String,
        /// The host that publishes it (checked against the process list).
        from: String,
    },
}

impl BridgedService {
    /// The service name.
    pub fn name(&self) -> &str {
        match self {
            BridgedService::Name(n) | BridgedService::Routed { name: n, .. } => n,
        }
    }
}

/// A service with the host it goes from: every other host's bridge republishes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Route {
    /// The iceoryx2 service.
    pub service: String,
    /// The host whose bridge reads it from its domain and sends it.
    pub from: String,
    /// Its zenoh key expression.
    pub key: String,
}

/// The data services the rig's own processes of each role publish.
const PUBLISHED: [(Role, &[&str]); 6] = [
    (
        Role::Boundary,
        &[
            s::HW_PSD,
            s::HW_ENCODERS,
            s::TRUTH,
            s::TRUTH_PHYSICS,
            s::PLANT_TICK,
            s::PLANT_EVENTS,
        ],
    ),
    (Role::Psd, &[s::BULBS]),
    (Role::Estimator, &[s::STATE]),
    (
        Role::Supervisor,
        &[s::COMMAND, s::SUPERVISOR, s::MEMBERSHIP, s::STEP_LOG],
    ),
    (Role::Actuator, &[s::HW_VALVES, s::HW_SERVOS]),
    (Role::Recorder, &[s::RECORDER]),
];

/// The data services each role reads to do its job (the recorder: what it records
/// besides health and timing, which it records when they come).
const READ: [(Role, &[&str]); 6] = [
    (
        Role::Boundary,
        &[s::HW_VALVES, s::HW_SERVOS, s::SUPERVISOR, s::RECORDER],
    ),
    (Role::Psd, &[s::HW_PSD]),
    (
        Role::Estimator,
        &[
            s::BULBS,
            s::HW_ENCODERS,
            s::HW_VALVES,
            s::MEMBERSHIP,
            s::SUPERVISOR,
        ],
    ),
    (Role::Supervisor, &[s::HW_ENCODERS, s::STATE]),
    (Role::Actuator, &[s::COMMAND, s::HW_ENCODERS]),
    (
        Role::Recorder,
        &[
            s::HW_PSD,
            s::HW_ENCODERS,
            s::HW_VALVES,
            s::HW_SERVOS,
            s::BULBS,
            s::STATE,
            s::COMMAND,
            s::SUPERVISOR,
            s::MEMBERSHIP,
            s::STEP_LOG,
            s::TRUTH,
            s::PLANT_TICK,
            s::PLANT_EVENTS,
        ],
    ),
];

/// The processes of `list` that publish `service`, or `None` when no process of the
/// rig could (not a service of the rig).
pub fn publishers(service: &str, list: &[ProcessEntry]) -> Option<Vec<usize>> {
    let per_process = service.strip_prefix("float/").and_then(|r| {
        r.strip_suffix("/health")
            .or_else(|| r.strip_suffix("/timing"))
    });
    let found: Vec<usize> = match per_process {
        Some(name) => (0..list.len())
            .filter(|&i| list[i].health_name() == Some(name))
            .collect(),
        None => {
            let roles: Vec<Role> = PUBLISHED
                .iter()
                .filter(|(_, v)| v.contains(&service))
                .map(|(r, _)| *r)
                .collect();
            if roles.is_empty() {
                return None;
            }
            (0..list.len())
                .filter(|&i| roles.contains(&list[i].role))
                .collect()
        }
    };
    (!found.is_empty()).then_some(found)
}

/// Whether `endpoint` is a zenoh endpoint the bridge can use: `tcp/ADDR:PORT` or
/// `tls/ADDR:PORT` (ADDR an IPv4 address, `[IPv6]` or a host name; PORT 1-65535).
pub fn parse_endpoint(endpoint: &str) -> Result<(&str, &str, u16), String> {
    let (proto, rest) = endpoint
        .split_once('/')
        .ok_or_else(|| format!("{endpoint:?}: not PROTOCOL/ADDRESS:PORT"))?;
    if !matches!(proto, "tcp" | "tls") {
        return Err(format!(
            "{endpoint:?}: protocol {proto:?} is not one the bridge has (tcp, tls)"
        ));
    }
    let (addr, port) = rest
        .rsplit_once(':')
        .ok_or_else(|| format!("{endpoint:?}: no :PORT"))?;
    let port: u16 = port
        .parse()
        .ok()
        .filter(|p| *p > 0)
        .ok_or_else(|| format!("{endpoint:?}: port {port:?} is not 1-65535"))?;
    let ok = if let Some(v6) = addr.strip_prefix('[').and_then(|a| a.strip_suffix(']')) {
        v6.parse::<std::net::Ipv6Addr>().is_ok()
    } else if addr.chars().all(|c| c.is_ascii_digit() || c == '.') {
        addr.parse::<std::net::Ipv4Addr>().is_ok()
    } else {
        !addr.is_empty()
            && addr
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.')
    };
    if !ok {
        return Err(format!("{endpoint:?}: {addr:?} is not an address"));
    }
    Ok((proto, addr, port))
}

impl BridgeConfig {
    /// The zenoh key expression of `service` (`float/hw/valves` -> `<key_prefix>/hw/valves`).
    pub fn key(&self, service: &str) -> String {
        format!(
            "{}/{}",
            self.key_prefix,
            service.strip_prefix("float/").unwrap_or(service)
        )
    }

    /// Every service with the host it goes from (valid after [`validate`](Self::validate)).
    pub fn routes(&self, list: &[ProcessEntry]) -> Vec<Route> {
        self.services
            .iter()
            .filter_map(|b| {
                let from = match b {
                    BridgedService::Routed { from, .. } => from.clone(),
                    BridgedService::Name(n) => list[*publishers(n, list)?.first()?].host.clone(),
                };
                Some(Route {
                    service: b.name().to_string(),
                    from,
                    key: self.key(b.name()),
                })
            })
            .collect()
    }

    /// Every problem of the section with the process list, as `path: message`. Files
    /// (certificates) are checked for `host` only when one is given (each host has its
    /// own), else for every host.
    ///
    /// Long: one rule after the other (hosts, placement, services, endpoints, TLS), each
    /// with its message.
    pub fn validate(&self, list: &[ProcessEntry], base: &Path, out: &mut Vec<String>) {
        let key_ok = !self.key_prefix.is_empty()
            && self
                .key_prefix
                .split('/')
                .all(|c| !c.is_empty() && c.chars().all(|ch| !"*$?#@".contains(ch)));
        if !key_ok {
            out.push(format!(
                "bridge.key_prefix: {:?} is not a zenoh key expression without wildcards",
                self.key_prefix
            ));
        }
        if !(self.link_timeout_ms.is_finite() && self.link_timeout_ms >= 10.0) {
            out.push(format!(
                "bridge.link_timeout_ms: must be at least 10 (got {})",
                self.link_timeout_ms
            ));
        }
        if !(self.join_timeout_s.is_finite() && self.join_timeout_s > 0.0) {
            out.push(format!(
                "bridge.join_timeout_s: must be finite and > 0 (got {})",
                self.join_timeout_s
            ));
        }
        if self.hosts.len() < 2 {
            out.push("bridge.hosts: a split rig has at least two hosts".into());
        }
        for (i, p) in list.iter().enumerate() {
            if p.host.is_empty() {
                out.push(format!(
                    "process[{i}].host: missing; with [bridge] every process names its host \
                     (one of {:?})",
                    self.hosts.keys().collect::<Vec<_>>()
                ));
            } else if !self.hosts.contains_key(&p.host) {
                out.push(format!(
                    "process[{i}].host: {:?} is not a host of [bridge.hosts] ({:?})",
                    p.host,
                    self.hosts.keys().collect::<Vec<_>>()
                ));
            }
            if p.role == Role::Bridge && p.command != "bridge" {
                out.push(format!(
                    "process[{i}].command: a bridge is the rig's own `bridge` (got {:?})",
                    p.command
                ));
            }
        }
        for h in self.hosts.keys() {
            let bridges = list
                .iter()
                .filter(|p| p.role == Role::Bridge && &p.host == h)
                .count();
            if bridges != 1 {
                out.push(format!(
                    "bridge.hosts.{h}: has {bridges} processes of role \"bridge\" (one per host)"
                ));
            }
        }
        self.validate_services(list, out);
        self.validate_links(base, out);
    }

    fn validate_services(&self, list: &[ProcessEntry], out: &mut Vec<String>) {
        let mut seen = BTreeSet::new();
        for (i, b) in self.services.iter().enumerate() {
            let name = b.name();
            if !seen.insert(name) {
                out.push(format!(
                    "bridge.services[{i}]: {name:?} is listed twice (a service goes one way)"
                ));
                continue;
            }
            let Some(by) = publishers(name, list) else {
                out.push(format!(
                    "bridge.services[{i}]: {name:?} is not a service any process of the rig \
                     publishes"
                ));
                continue;
            };
            let hosts: BTreeSet<&str> = by.iter().map(|&j| list[j].host.as_str()).collect();
            let names = || {
                by.iter()
                    .map(|&j| format!("{:?} on {:?}", list[j].name, list[j].host))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            match b {
                BridgedService::Routed { from, .. } if !hosts.contains(from.as_str()) => {
                    out.push(format!(
                        "bridge.services[{i}].from: {name:?} from {from:?} conflicts with its \
                         publisher {} (both hosts would publish it)",
                        names()
                    ))
                }
                BridgedService::Name(_) if hosts.len() > 1 => out.push(format!(
                    "bridge.services[{i}]: {name:?} is published on more than one host ({}): \
                     a direction conflict; give {{ name, from }} or place them on one host",
                    names()
                )),
                _ => {}
            }
        }
        // What a process reads must be on its host: published there or bridged to it.
        let bridged: BTreeSet<&str> = self.services.iter().map(BridgedService::name).collect();
        for (i, p) in list.iter().enumerate() {
            let reads = READ
                .iter()
                .filter(|(r, _)| *r == p.role && p.health_name().is_some())
                .flat_map(|(_, v)| v.iter());
            for &svc in reads {
                let Some(by) = publishers(svc, list) else {
                    continue;
                };
                let elsewhere = by.iter().all(|&j| list[j].host != p.host);
                if elsewhere && !bridged.contains(svc) {
                    out.push(format!(
                        "bridge.services: {svc:?} is read by process[{i}] {:?} on {:?} and \
                         published by {:?} on {:?}: list it",
                        p.name, p.host, list[by[0]].name, list[by[0]].host
                    ));
                }
            }
        }
    }

    fn validate_links(&self, base: &Path, out: &mut Vec<String>) {
        for (h, host) in &self.hosts {
            if host.mode == ZenohMode::Client && !host.listen.is_empty() {
                out.push(format!(
                    "bridge.hosts.{h}.listen: a client listens on nothing (mode = \"client\"); \
                     give connect only"
                ));
            }
            if host.listen.is_empty() && host.connect.is_empty() {
                out.push(format!(
                    "bridge.hosts.{h}: neither listen nor connect (its bridge reaches nobody)"
                ));
            }
            for (field, v) in [("listen", &host.listen), ("connect", &host.connect)] {
                for (k, e) in v.iter().enumerate() {
                    match parse_endpoint(e) {
                        Err(m) => out.push(format!("bridge.hosts.{h}.{field}[{k}]: {m}")),
                        Ok((proto, _, _)) => {
                            let want = if self.tls.is_some() { "tls" } else { "tcp" };
                            if proto != want {
                                out.push(format!(
                                    "bridge.hosts.{h}.{field}[{k}]: {e:?} must be {want}/ \
                                     ({})",
                                    if self.tls.is_some() {
                                        "[bridge.tls] is set: every link is TLS"
                                    } else {
                                        "TLS needs [bridge.tls]"
                                    }
                                ));
                            }
                        }
                    }
                }
            }
            if let Some(d) = &host.domain {
                if d.is_empty() {
                    out.push(format!("bridge.hosts.{h}.domain: empty"));
                }
            }
            let file = |field: &str, p: &Option<PathBuf>, out: &mut Vec<String>| match p {
                None => out.push(format!(
                    "bridge.hosts.{h}.{field}: missing ([bridge.tls] needs each host's cert \
                     and key)"
                )),
                Some(p) => {
                    let path = if p.is_absolute() {
                        p.clone()
                    } else {
                        base.join(p)
                    };
                    if !path.is_file() {
                        out.push(format!(
                            "bridge.hosts.{h}.{field}: {} does not exist",
                            path.display()
                        ));
                    }
                }
            };
            if self.tls.is_some() {
                file("cert", &host.cert, out);
                file("key", &host.key, out);
            } else if host.cert.is_some() || host.key.is_some() {
                out.push(format!(
                    "bridge.hosts.{h}: cert and key need [bridge.tls] (its ca)"
                ));
            }
        }
        if let Some(tls) = &self.tls {
            let path = if tls.ca.is_absolute() {
                tls.ca.clone()
            } else {
                base.join(&tls.ca)
            };
            if !path.is_file() {
                out.push(format!("bridge.tls.ca: {} does not exist", path.display()));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_parse_or_say_why_not() {
        assert_eq!(
            parse_endpoint("tcp/10.0.0.1:7447"),
            Ok(("tcp", "10.0.0.1", 7447))
        );
        assert_eq!(parse_endpoint("tls/[::1]:1"), Ok(("tls", "[::1]", 1)));
        assert_eq!(
            parse_endpoint("tcp/robot-pc.lab:7447"),
            Ok(("tcp", "robot-pc.lab", 7447))
        );
        for (bad, why) in [
            ("10.0.0.1:7447", "not PROTOCOL/ADDRESS:PORT"),
            ("udp/10.0.0.1:7447", "protocol \"udp\""),
            ("tcp/10.0.0.1", "no :PORT"),
            ("tcp/10.0.0.1:0", "port \"0\""),
            ("tcp/10.0.0.1:99999", "port \"99999\""),
            ("tcp/10.0.0.300:7447", "is not an address"),
            ("tcp/:7447", "is not an address"),
        ] {
            let e = parse_endpoint(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }

    #[test]
    fn a_service_goes_from_its_publishers_host_under_the_rigs_key() {
        let entry = |name: &str, command: &str, role: Role, host: &str| ProcessEntry {
            name: name.into(),
            command: command.into(),
            args: Vec::new(),
            role,
            policy: crate::rig::Policy::Stop,
            ready: String::new(),
            after: Vec::new(),
            stop: None,
            host: host.into(),
        };
        let list = vec![
            entry("actuator", "actuator", Role::Actuator, "pc"),
            entry("plant", "plant", Role::Boundary, "robot"),
            entry("b1", "bridge", Role::Bridge, "pc"),
        ];
        let cfg = BridgeConfig {
            key_prefix: "lab/rig2".into(),
            link_timeout_ms: 500.0,
            join_timeout_s: 60.0,
            hosts: BTreeMap::new(),
            services: vec![
                BridgedService::Name(s::HW_VALVES.into()),
                BridgedService::Name(s::HW_PSD.into()),
                BridgedService::Name("float/plant/health".into()),
                BridgedService::Name("float/b1/health".into()),
            ],
            tls: None,
        };
        let r = cfg.routes(&list);
        let got: Vec<(&str, &str)> = r
            .iter()
            .map(|r| (r.key.as_str(), r.from.as_str()))
            .collect();
        assert_eq!(
            got,
            [
                ("lab/rig2/hw/valves", "pc"),
                ("lab/rig2/hw/psd", "robot"),
                ("lab/rig2/plant/health", "robot"),
                ("lab/rig2/b1/health", "pc"),
            ]
        );
        assert_eq!(publishers("float/hw/nozzles", &list), None);
        // Every data service of the rig has its publishing role in the table.
        for svc in s::ALL {
            assert!(PUBLISHED.iter().any(|(_, v)| v.contains(&svc)), "{svc}");
        }
        assert_eq!(
            publishers(s::BULBS, &list),
            None,
            "no PSD process in the list"
        );
    }
}
