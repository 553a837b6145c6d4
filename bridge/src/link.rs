//! The zenoh session of a host's bridge, from `[bridge]`: peer mode, only the rig's
//! endpoints (no scouting: it listens only where the rig file says), the link's lease,
//! and who may publish what.
//!
//! Access control (zenoh's own, default deny): each other host's bridge is a subject,
//! known by its zenoh id, which the rig file fixes ([`zid`]), or, with `[bridge.tls]`, by
//! its certificate's common name (mutual TLS with the rig's CA); it may put only on the
//! keys of the services that come from its host. Any other peer matches no subject:
//! everything it sends is dropped (zenoh logs that it matched no subject; the bridge logs
//! every peer it sees that is not one of the rig's). A zenoh id is not a secret: without
//! TLS, a peer that claims another bridge's id is taken for it; with TLS only a holder of
//! a certificate of the CA is.

use std::collections::BTreeSet;

use anyhow::anyhow;
use float_shared::rig::bridge::{BridgeConfig, Route};
use float_shared::rig::processes::Role;
use float_shared::rig::RigConfig;
use serde_json::{json, Value};

/// The liveliness key of `host`'s bridge (`<key_prefix>/bridge-alive/<host>`; `*`: all).
pub fn alive_key(cfg: &BridgeConfig, host: &str) -> String {
    format!("{}/bridge-alive/{host}", cfg.key_prefix)
}

/// The zenoh id of `host`'s bridge: fixed by the rig file (the key prefix and the host's
/// name), so the other bridges can allow it; 32 hex digits.
pub fn zid(cfg: &BridgeConfig, host: &str) -> String {
    // FNV-1a, 64 bits, twice with different offsets: an id, not a secret.
    let fnv = |seed: u64| {
        let mut h = seed;
        for b in cfg.key_prefix.bytes().chain([0]).chain(host.bytes()) {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
        h
    };
    // The top bit set: never all zero, no leading zero digit for zenoh to drop.
    format!(
        "{:016x}{:016x}",
        fnv(0xcbf2_9ce4_8422_2325) | 1 << 63,
        fnv(0x8422_2325_cbf2_9ce4)
    )
}

/// The hosts of the rig other than `host` that run a bridge.
pub fn peers(rig: &RigConfig, host: &str) -> BTreeSet<String> {
    rig.process_list()
        .iter()
        .filter(|e| e.role == Role::Bridge && e.host != host)
        .map(|e| e.host.clone())
        .collect()
}

/// The access control of `host`'s bridge: a policy per other bridge.
fn access_control(
    cfg: &BridgeConfig,
    host: &str,
    routes: &[Route],
    peers: &BTreeSet<String>,
) -> Value {
    let keys = |from: &str| -> Vec<&str> {
        routes
            .iter()
            .filter(|r| r.from == from)
            .map(|r| r.key.as_str())
            .collect()
    };
    let all = format!("{}/**", cfg.key_prefix);
    let alive = format!("{}/bridge-alive/**", cfg.key_prefix);
    let (mut rules, mut subjects, mut policies) = (vec![], vec![], vec![]);
    for peer in peers {
        let mut ids = vec![];
        let mut rule = |id: String, messages: &[&str], flows: &[&str], key_exprs: Vec<&str>| {
            if !key_exprs.is_empty() {
                rules.push(json!({
                    "id": id, "messages": messages, "flows": flows,
                    "permission": "allow", "key_exprs": key_exprs,
                }));
                ids.push(id);
            }
        };
        // What comes from its host, what goes from this one.
        rule(format!("{peer}_in"), &["put"], &["ingress"], keys(peer));
        rule(format!("{peer}_out"), &["put"], &["egress"], keys(host));
        rule(
            format!("{peer}_subscribers"),
            &["declare_subscriber"],
            &["ingress", "egress"],
            vec![all.as_str()],
        );
        rule(
            format!("{peer}_alive"),
            &[
                "liveliness_token",
                "declare_liveliness_subscriber",
                "liveliness_query",
            ],
            &["ingress", "egress"],
            vec![alive.as_str()],
        );
        let subject = format!("{peer}_bridge");
        subjects.push(match cfg.tls {
            Some(_) => json!({ "id": subject, "cert_common_names": [peer] }),
            None => json!({ "id": subject, "zids": [zid(cfg, peer)] }),
        });
        policies
            .push(json!({ "id": format!("{peer}_policy"), "rules": ids, "subjects": [subject] }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// The session's configuration for the bridge of `host`.
pub fn session_config(
    cfg: &BridgeConfig,
    host: &str,
    rig: &RigConfig,
) -> anyhow::Result<zenoh::Config> {
    let routes = cfg.routes(&rig.process_list());
    let mut c = link_config(cfg, host, rig);
    c["id"] = json!(zid(cfg, host));
    c["access_control"] = access_control(cfg, host, &routes, &peers(rig, host));
    zenoh::Config::from_json5(&c.to_string())
        .map_err(|e| anyhow!("zenoh config of host {host:?}: {e}"))
}

/// The configuration of a bench probe on `host` (`bridge-probe ping|pong`): the link of
/// that host's bridge (its mode, endpoints, lease and TLS), a zenoh id of its own and no
/// access control, for a bare zenoh hop over the same link while the bridges are down.
pub fn probe_config(
    cfg: &BridgeConfig,
    host: &str,
    rig: &RigConfig,
) -> anyhow::Result<zenoh::Config> {
    zenoh::Config::from_json5(&link_config(cfg, host, rig).to_string())
        .map_err(|e| anyhow!("zenoh config of host {host:?}: {e}"))
}

/// What a session on `host` takes from the rig file: mode, endpoints, the link's lease,
/// TLS, no scouting.
fn link_config(cfg: &BridgeConfig, host: &str, rig: &RigConfig) -> Value {
    let h = &cfg.hosts[host];
    let lease = cfg.link_timeout_ms.round() as u64;
    let mut link = json!({ "tx": { "lease": lease, "keep_alive": 4 } });
    if let Some(tls) = &cfg.tls {
        let path = |p: &std::path::Path| rig.resolve(p).display().to_string();
        let (cert, key) = (
            h.cert.as_deref().map(path).unwrap_or_default(),
            h.key.as_deref().map(path).unwrap_or_default(),
        );
        link["tls"] = json!({
            "root_ca_certificate": path(&tls.ca),
            "listen_certificate": cert, "listen_private_key": key,
            "connect_certificate": cert, "connect_private_key": key,
            "enable_mtls": true,
            // Peers are known by their certificate's common name (the host's name), not by
            // the address they are reached at.
            "verify_name_on_connect": false,
        });
    }
    json!({
        "mode": h.mode.name(),
        // Given even when empty: a peer without listen endpoints would listen on every
        // interface.
        "listen": { "endpoints": h.listen },
        "connect": {
            "endpoints": h.connect,
            "timeout_ms": -1,
            "exit_on_failure": false,
            "retry": { "period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2 },
        },
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
        "transport": { "link": link },
    })
}

/// A publisher on `key` as the bridge puts: express (no batching delay) and blocking
/// congestion control (a sample is never dropped for a full queue). The bench's bare
/// zenoh hop declares its publishers here too, so it puts as the bridge does.
pub fn publisher(
    session: &zenoh::Session,
    key: String,
) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    use zenoh::Wait;
    session
        .declare_publisher(key.clone())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(|e| anyhow!("zenoh publisher on {key}: {e}"))
}
