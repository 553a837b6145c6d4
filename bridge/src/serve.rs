//! The bridge's loops: what comes from the other hosts is published here (the process's
//! main thread, which owns the publishers and the health), what is published here and
//! crosses goes out (a thread of its own, waiting on every outgoing service at once).
//!
//! Order is kept: each wake-up collects every outgoing sample until a pass finds none,
//! then sends them in the order they were published (their `sent_ns`, ties in the order
//! a tick's services are sent), so a subscriber on the far side sees, as here, the
//! supervisor's status before the command it belongs to and the encoders before the PSD
//! frame; zenoh keeps one session's order on a link, and one subscriber takes
//! everything that comes, in arrival order.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use float_shared::rig::bridge::Route;
use float_shared::rig::runner::Process;
use float_shared::rig::sys::termination_requested;
use float_shared::rig::transport::RigNode;
use float_shared::rig::RigConfig;
use float_shared::wire::HealthState;
use iceoryx2::prelude::*;
use zenoh::Wait;

use crate::link;
use crate::ports::{self, Item};

/// What the zenoh side hands to the main thread.
enum Event {
    /// A sample on `key`, with the layout it says it has.
    Sample {
        key: String,
        layout: String,
        bytes: Vec<u8>,
    },
    /// The bridge of `host` joined (`up`) or left (its link is down).
    Peer { host: String, up: bool },
    /// The sending thread stopped on an error.
    Failed(String),
}

/// What the two directions share.
#[derive(Default)]
struct Shared {
    /// The main thread is stopping: the sender stops too.
    stop: AtomicBool,
    /// Every other host's bridge has joined: the sender may send.
    joined: AtomicBool,
    /// Samples sent.
    sent: AtomicU64,
}

/// How often the health is published while nothing changes.
const HEALTH_PERIOD: Duration = Duration::from_secs(1);

/// At most this many refusals are logged one by one (then every 1000th).
const LOGGED_REFUSALS: u64 = 20;

/// Runs the bridge of the process's host until SIGTERM.
///
/// About 100 lines: the session, the two directions and the loop that publishes what
/// comes, watches the other hosts' bridges and reports, kept together so the lifecycle
/// reads in one place.
pub fn serve(p: &mut Process) -> anyhow::Result<()> {
    let host = p.rig.host.clone().ok_or_else(|| {
        anyhow!("the bridge runs on a host of a split rig: give --host NAME (float up --host sets FLOAT_HOST)")
    })?;
    let cfg = p
        .rig
        .bridge
        .clone()
        .ok_or_else(|| anyhow!("the rig has no [bridge] section"))?;
    let list = p.rig.process_list();
    let routes = cfg.routes(&list);
    let peers = link::peers(&p.rig, &host);
    // zenoh's warnings, and its access control's word on a peer that matches no subject,
    // in this process's log (RUST_LOG, if set, says otherwise).
    zenoh::init_log_from_env_or("warn,zenoh::net::routing::interceptor::access_control=info");
    let session = zenoh::open(link::session_config(&cfg, &host, &p.rig)?)
        .wait()
        .map_err(|e| anyhow!("zenoh session of host {host:?}: {e}"))?;
    let here = &cfg.hosts[&host];
    eprintln!(
        "bridge {host}: zenoh id {}, listening on {:?}, connecting to {:?}; sends {:?}; receives {:?}",
        session.zid(),
        here.listen,
        here.connect,
        routes.iter().filter(|r| r.from == host).map(|r| &r.service).collect::<Vec<_>>(),
        routes.iter().filter(|r| r.from != host).map(|r| &r.service).collect::<Vec<_>>(),
    );
    if cfg.tls.is_some() {
        // Seen here as links that drop every few seconds ("TX task failed: handshake not
        // complete": the writer finds rustls's state swapped out by the reader).
        eprintln!(
            "bridge {host}: warning: zenoh 1.10's TLS link reads and writes one rustls \
             connection from two tasks at once (eclipse-zenoh/zenoh#2557): links drop and \
             memory may be corrupted; prefer tcp/ links on a secured network until it is fixed"
        );
    }
    let mut ins = BTreeMap::new();
    for r in routes.iter().filter(|r| r.from != host) {
        ins.insert(
            r.key.clone(),
            (r.service.clone(), ports::incoming(&p.node, &r.service)?),
        );
    }
    let (tx, rx) = mpsc::channel::<Event>();
    let t = tx.clone();
    let _samples = session
        .declare_subscriber(format!("{}/**", cfg.key_prefix))
        .allowed_origin(zenoh::sample::Locality::Remote)
        .callback(move |s| {
            let _ = t.send(Event::Sample {
                key: s.key_expr().as_str().to_string(),
                layout: s
                    .attachment()
                    .and_then(|a| a.try_to_string().ok().map(|c| c.into_owned()))
                    .unwrap_or_default(),
                bytes: s.payload().to_bytes().into_owned(),
            });
        })
        .wait()
        .map_err(|e| anyhow!("zenoh subscriber: {e}"))?;
    let _token = session
        .liveliness()
        .declare_token(link::alive_key(&cfg, &host))
        .wait()
        .map_err(|e| anyhow!("zenoh liveliness token: {e}"))?;
    let t = tx.clone();
    let prefix = link::alive_key(&cfg, "");
    let own = host.clone();
    let _alive = session
        .liveliness()
        .declare_subscriber(link::alive_key(&cfg, "*"))
        .history(true)
        .callback(move |s| {
            let host = s
                .key_expr()
                .as_str()
                .trim_start_matches(&prefix)
                .to_string();
            // Its own token: not another bridge.
            if host == own {
                return;
            }
            let up = s.kind() == zenoh::sample::SampleKind::Put;
            let _ = t.send(Event::Peer { host, up });
        })
        .wait()
        .map_err(|e| anyhow!("zenoh liveliness subscriber: {e}"))?;
    let shared = Arc::new(Shared::default());
    let out: Vec<Route> = routes.iter().filter(|r| r.from == host).cloned().collect();
    let sender = {
        let (session, rig, shared) = (session.clone(), p.rig.clone(), shared.clone());
        let name = format!("{}-out", p.name);
        std::thread::Builder::new()
            .name(name.clone())
            .spawn(move || {
                if let Err(e) = send_loop(&rig, &name, &session, &out, &shared) {
                    let _ = tx.send(Event::Failed(format!("{e:#}")));
                }
            })
            .context("starting the sending thread")?
    };
    p.set_health(
        HealthState::Starting,
        &format!("waiting for the bridges of {peers:?}"),
    )?;
    let r = receive_loop(p, &session, &cfg, &peers, &ins, &rx, &shared);
    shared.stop.store(true, Ordering::Relaxed);
    let _ = sender.join();
    // zenoh does not flush its queues when the session closes: what the last wake-up
    // sent (the actuator's safe command, the plant's last frames) gets time to go.
    std::thread::sleep(Duration::from_millis(200));
    let _ = session.close().wait();
    r
}

/// Publishes what comes, follows the other bridges, reports; until SIGTERM.
fn receive_loop(
    p: &mut Process,
    session: &zenoh::Session,
    cfg: &float_shared::rig::bridge::BridgeConfig,
    peers: &BTreeSet<String>,
    ins: &BTreeMap<String, (String, Box<dyn ports::Incoming>)>,
    rx: &mpsc::Receiver<Event>,
    shared: &Shared,
) -> anyhow::Result<()> {
    let started = Instant::now();
    let join = Duration::from_secs_f64(cfg.join_timeout_s);
    let mut up: BTreeSet<String> = BTreeSet::new();
    let mut joined = false;
    let mut received = 0u64;
    let mut last_health = Instant::now();
    let allowed: BTreeSet<String> = peers.iter().map(|h| link::zid(cfg, h)).collect();
    let mut strangers: BTreeSet<String> = BTreeSet::new();
    let refuse = |p: &mut Process, why: String| {
        p.health.rejected += 1;
        let n = p.health.rejected;
        if n <= LOGGED_REFUSALS || n.is_multiple_of(1000) {
            eprintln!("bridge: refused (#{n}): {why}");
        }
    };
    while p.running() {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(Event::Sample { key, layout, bytes }) => match ins.get(&key) {
                None => refuse(
                    p,
                    format!("a sample on {key:?}, which is no service bridged to this host"),
                ),
                Some((service, port)) => match port.publish(&layout, &bytes)? {
                    Ok(()) => received += 1,
                    Err(why) => refuse(p, format!("{service}: {why}")),
                },
            },
            Ok(Event::Peer { host, up: is_up }) => {
                if !peers.contains(&host) {
                    eprintln!("bridge: {host:?} is no host of the rig; ignored");
                    continue;
                }
                let was = up.contains(&host);
                if is_up {
                    up.insert(host.clone());
                } else {
                    up.remove(&host);
                }
                if was != is_up {
                    eprintln!(
                        "bridge: link to {host:?} {} after {:.3} s",
                        if is_up { "up" } else { "down" },
                        started.elapsed().as_secs_f64()
                    );
                    if !is_up {
                        // A link lost is stale input for both sides: counted, reported.
                        p.health.stale += 1;
                    }
                    last_health = Instant::now() - HEALTH_PERIOD;
                }
            }
            Ok(Event::Failed(m)) => bail!("sending: {m}"),
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => bail!("the zenoh side stopped"),
        }
        if !joined && up.len() == peers.len() {
            joined = true;
            shared.joined.store(true, Ordering::Relaxed);
            eprintln!(
                "bridge: joined {peers:?} in {:.3} s",
                started.elapsed().as_secs_f64()
            );
        }
        if !joined && started.elapsed() > join {
            let missing: Vec<&String> = peers.difference(&up).collect();
            bail!(
                "the bridges of {missing:?} did not join within {} s (bridge.join_timeout_s)",
                cfg.join_timeout_s
            );
        }
        if last_health.elapsed() >= HEALTH_PERIOD {
            last_health = Instant::now();
            // Peers that are none of the rig's bridges: access control drops what they
            // send; each is logged once.
            for z in session.info().peers_zid().wait() {
                let z = z.to_string();
                if cfg.tls.is_none() && !allowed.contains(&z) && strangers.insert(z.clone()) {
                    eprintln!(
                        "bridge: rejected peer {z}: not a bridge of the rig (allow-list \
                         {allowed:?}); access control drops everything it publishes"
                    );
                    p.health.rejected += 1;
                }
            }
            let down: Vec<&String> = peers.difference(&up).collect();
            let msg = if down.is_empty() {
                format!("linked to {peers:?}")
            } else {
                format!("link down: {down:?}")
            };
            p.health.cycles = received + shared.sent.load(Ordering::Relaxed);
            let state = if joined {
                HealthState::Running
            } else {
                HealthState::Starting
            };
            p.set_health(state, &msg)?;
        }
    }
    Ok(())
}

/// Sends every outgoing service's samples in publication order until `stop`.
fn send_loop(
    rig: &RigConfig,
    name: &str,
    session: &zenoh::Session,
    routes: &[Route],
    shared: &Shared,
) -> anyhow::Result<()> {
    let node = RigNode::new(&rig.ipc, name)?;
    let mut readers = Vec::new();
    let mut listeners = Vec::new();
    let mut publishers = Vec::new();
    let mut layouts = Vec::new();
    for r in routes {
        let port = ports::outgoing(&node, &r.service)?;
        layouts.push(port.layout());
        readers.push(port);
        listeners.push(node.ready_listener(&r.service)?);
        publishers.push(link::publisher(session, r.key.clone())?);
    }
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("waitset: {e:?}"))?;
    let _guards = listeners
        .iter()
        .map(|l| waitset.attach_notification(l))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| anyhow!("waitset: {e:?}"))?;
    let mut batch: Vec<Item> = Vec::new();
    while !shared.stop.load(Ordering::Relaxed) && !termination_requested() {
        // Nothing goes before the other bridges have joined: their subscribers are
        // declared before their liveliness, so a sample sent now is not dropped for want of
        // a route (a status kept for late subscribers waits in the buffers).
        if !shared.joined.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        }
        if !routes.is_empty() {
            waitset
                .wait_and_process_once_with_timeout(
                    |_| CallbackProgression::Continue,
                    Duration::from_millis(100),
                )
                .map_err(|e| anyhow!("waitset: {e:?}"))?;
        } else {
            std::thread::sleep(Duration::from_millis(100));
        }
        // The notifications first: a sample that comes after the drain wakes the next wait.
        for l in &listeners {
            let _ = l.try_wait(|_| {});
        }
        // Until a pass finds nothing: what was published before a sample already taken
        // (on a service read earlier in the pass) is taken too, then all go in order.
        loop {
            let mut found = 0;
            for (i, r) in readers.iter().enumerate() {
                found += r.drain(i, &mut batch)?;
            }
            if found == 0 {
                break;
            }
        }
        batch.sort_by_key(|it| (it.sent_ns, it.rank));
        for it in batch.drain(..) {
            publishers[it.route]
                .put(it.bytes)
                .attachment(layouts[it.route].as_str())
                .wait()
                .map_err(|e| anyhow!("zenoh put on {}: {e}", routes[it.route].key))?;
            shared.sent.fetch_add(1, Ordering::Relaxed);
        }
    }
    Ok(())
}
