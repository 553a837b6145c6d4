//! `bridge-probe`: a zenoh peer outside the rig, for checking a split rig's link from the
//! network's side.
//!
//! - `bridge-probe put --connect ENDPOINT --key KEY` publishes valve commands that open
//!   every valve for a whole period (the layout the rig's bridges send), stamped with every
//!   tick from 0 to `--ticks` in turn, so that one would be taken for the tick the hardware
//!   is at, as an intruder on the valve key would; its zenoh id is random unless `--id`
//!   gives one. It prints what it did; the far bridge's access control decides what
//!   arrives.
//! - `bridge-probe pong --rig RIG --host NAME` and `bridge-probe ping --rig RIG --host
//!   NAME`: the bare zenoh hop of `float bench --split`, over the link of those hosts'
//!   bridges (their mode, endpoints, lease and TLS from the rig file) while the bridges are
//!   down. The ping sends a PSD frame's worth of bytes at the rig's rate, the pong answers
//!   each with a valve command's worth (the two payloads that cross in a tick of the rig),
//!   and the ping prints each round trip (ns) on its own clock, a line `rtt_ns=N` each (zenoh
//!   logs on the same output): no clock is shared between the hosts.

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use clap::{Parser, Subcommand};
use float_bridge::link;
use float_bridge::ports::layout;
use float_shared::rig::bridge::BridgeConfig;
use float_shared::rig::RigConfig;
use float_shared::wire::{PsdFrame, Stamp, ValveCommand, NOZZLES};
use zenoh::Wait;

#[derive(Parser)]
#[command(about = "A zenoh peer outside the rig, for probing a split rig's link")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Publishes valve commands (every valve open) on KEY.
    Put {
        /// The zenoh endpoint to connect to (`tcp/10.0.0.2:7447`).
        #[arg(long)]
        connect: String,
        /// The key expression (`float/hw/valves`).
        #[arg(long)]
        key: String,
        /// The commands are stamped with the ticks 0, 1, ... up to this, over and over.
        #[arg(long, default_value_t = 20_000)]
        ticks: u64,
        /// How long to publish (s), 50 commands a millisecond at most.
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// The zenoh id to claim (hex); default random.
        #[arg(long)]
        id: Option<String>,
    },
    /// Sends a ping every period and prints each round trip (ns), one a line.
    Ping {
        /// The split rig file.
        #[arg(long)]
        rig: PathBuf,
        /// The host this probe stands on (its link: mode, endpoints, TLS).
        #[arg(long)]
        host: String,
        /// Pings a second.
        #[arg(long, default_value_t = 100.0)]
        rate: f64,
        /// Pings to time (after the first answer).
        #[arg(long, default_value_t = 1000)]
        count: u64,
        /// How long to wait for the first answer (s).
        #[arg(long, default_value_t = 60.0)]
        wait: f64,
    },
    /// Answers every ping, until the ping says it is done or `--seconds` pass.
    Pong {
        /// The split rig file.
        #[arg(long)]
        rig: PathBuf,
        /// The host this probe stands on.
        #[arg(long)]
        host: String,
        /// The longest it serves (s).
        #[arg(long, default_value_t = 600.0)]
        seconds: f64,
    },
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::Put {
            connect,
            key,
            ticks,
            seconds,
            id,
        } => put(connect, key, ticks, seconds, id),
        Cmd::Ping {
            rig,
            host,
            rate,
            count,
            wait,
        } => ping(&rig, &host, rate, count, wait),
        Cmd::Pong { rig, host, seconds } => pong(&rig, &host, seconds),
    }
}

/// `put`: valve commands that open every valve, as an intruder would send them.
fn put(
    connect: String,
    key: String,
    ticks: u64,
    seconds: f64,
    id: Option<String>,
) -> anyhow::Result<()> {
    let mut c = serde_json::json!({
        "mode": "peer",
        "listen": { "endpoints": [] },
        "connect": { "endpoints": [connect] },
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
    });
    if let Some(id) = id {
        c["id"] = id.into();
    }
    let session = zenoh::open(
        zenoh::Config::from_json5(&c.to_string()).map_err(|e| anyhow!("zenoh config: {e}"))?,
    )
    .wait()
    .map_err(|e| anyhow!("zenoh session: {e}"))?;
    // Wait for the link (the far side may take a moment to accept it).
    let t0 = Instant::now();
    while session.info().peers_zid().wait().next().is_none() {
        if t0.elapsed() > Duration::from_secs(10) {
            anyhow::bail!("no peer at {connect} within 10 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let period_ns = 10_000_000;
    let layout = layout::<ValveCommand>();
    let mut n = 0u64;
    let t = Instant::now();
    while t.elapsed().as_secs_f64() < seconds {
        let tick = n % ticks.max(1);
        let cmd = ValveCommand {
            stamp: Stamp {
                tick,
                tick_ns: tick * u64::from(period_ns),
                sent_ns: 0,
            },
            on_ns: [period_ns; NOZZLES],
            period_ns,
            ..ValveCommand::default()
        };
        session
            .put(&key, bytemuck::bytes_of(&cmd).to_vec())
            .attachment(layout.as_str())
            .wait()
            .map_err(|e| anyhow!("put on {key}: {e}"))?;
        n += 1;
        if n.is_multiple_of(50) {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    println!(
        "bridge-probe {}: put {n} valve commands (every valve open, ticks 0..{ticks}) on \
         {key} via {connect}",
        session.zid()
    );
    let _ = session.close().wait();
    Ok(())
}

/// The bench's keys under the rig's prefix: ping, pong and done.
fn bench_keys(cfg: &BridgeConfig) -> [String; 3] {
    ["ping", "pong", "done"].map(|k| format!("{}/bench/{k}", cfg.key_prefix))
}

/// The rig file's bridge and a zenoh session on `host`'s link.
fn probe_session(
    rig: &std::path::Path,
    host: &str,
) -> anyhow::Result<(BridgeConfig, zenoh::Session)> {
    let mut rc = RigConfig::from_file(rig).map_err(|e| anyhow!("{}: {e}", rig.display()))?;
    rc.host = Some(host.to_string());
    let cfg = rc
        .bridge
        .clone()
        .ok_or_else(|| anyhow!("{}: no [bridge] section", rig.display()))?;
    if !cfg.hosts.contains_key(host) {
        bail!("{}: no host {host:?} in [bridge.hosts]", rig.display());
    }
    zenoh::init_log_from_env_or("warn");
    let session = zenoh::open(link::probe_config(&cfg, host, &rc)?)
        .wait()
        .map_err(|e| anyhow!("zenoh session of host {host:?}: {e}"))?;
    Ok((cfg, session))
}

/// `ping`: a PSD frame's bytes every period, the answer's arrival on this clock; prints
/// the round trips (ns), one a line, and a summary on stderr.
fn ping(rig: &std::path::Path, host: &str, rate: f64, count: u64, wait: f64) -> anyhow::Result<()> {
    if !(rate.is_finite() && rate > 0.0) {
        bail!("--rate must be > 0 (got {rate})");
    }
    let (cfg, session) = probe_session(rig, host)?;
    let [ping_key, pong_key, done_key] = bench_keys(&cfg);
    let (tx, rx) = mpsc::channel::<(u64, Instant)>();
    let _answers = session
        .declare_subscriber(&pong_key)
        .callback(move |s| {
            let at = Instant::now();
            let b = s.payload().to_bytes();
            if let Some(seq) = b.get(..8).and_then(|x| x.try_into().ok()) {
                let _ = tx.send((u64::from_le_bytes(seq), at));
            }
        })
        .wait()
        .map_err(|e| anyhow!("zenoh subscriber on {pong_key}: {e}"))?;
    let publisher = link::publisher(&session, ping_key.clone())?;
    let mut payload = vec![0u8; std::mem::size_of::<PsdFrame>()];
    let mut send = |seq: u64| -> anyhow::Result<Instant> {
        payload[..8].copy_from_slice(&seq.to_le_bytes());
        let at = Instant::now();
        publisher
            .put(payload.clone())
            .wait()
            .map_err(|e| anyhow!("zenoh put on {ping_key}: {e}"))?;
        Ok(at)
    };
    let period = Duration::from_secs_f64(1.0 / rate);
    // Until the pong answers (the link and its subscriber may take a moment): warm-up
    // pings, numbered from the top so they are not taken for timed ones.
    let t0 = Instant::now();
    let mut warm = u64::MAX;
    'warm: loop {
        if t0.elapsed().as_secs_f64() > wait {
            bail!("no answer from a pong on host {host:?}'s link within {wait} s");
        }
        send(warm)?;
        let until = Instant::now() + period.max(Duration::from_millis(10));
        while let Some(left) = until.checked_duration_since(Instant::now()) {
            match rx.recv_timeout(left) {
                Ok((seq, _)) if seq >= u64::MAX - 1_000_000 => break 'warm,
                Ok(_) => {}
                Err(_) => break,
            }
        }
        warm -= 1;
    }
    // Kept until the session is closed: zenoh logs on standard output, and a lock held
    // on it while the session runs could stall zenoh's own threads.
    let mut rtts: Vec<u128> = Vec::with_capacity(count.min(1 << 20) as usize);
    let (mut answered, mut lost) = (0u64, 0u64);
    let start = Instant::now() + period;
    for k in 0..count {
        let due = start + period.mul_f64(k as f64);
        if let Some(d) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        let sent = send(k)?;
        let deadline = due + period;
        let mut got = false;
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match rx.recv_timeout(left) {
                Ok((seq, at)) if seq == k => {
                    rtts.push(at.duration_since(sent).as_nanos());
                    got = true;
                    break;
                }
                Ok(_) => {}
                Err(_) => break,
            }
        }
        if got {
            answered += 1;
        } else {
            lost += 1;
        }
    }
    session
        .put(&done_key, vec![0u8])
        .wait()
        .map_err(|e| anyhow!("zenoh put on {done_key}: {e}"))?;
    eprintln!(
        "bridge-probe ping {host}: {count} pings of {} B at {rate} Hz, {answered} answered within \
         their period, {lost} not",
        std::mem::size_of::<PsdFrame>()
    );
    // The done message out before the session goes.
    std::thread::sleep(Duration::from_millis(200));
    let _ = session.close().wait();
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    for r in rtts {
        writeln!(out, "rtt_ns={r}")?;
    }
    out.flush()?;
    Ok(())
}

/// `pong`: answers each ping with a valve command's bytes (the ping's number first), from
/// zenoh's own callback, until the ping is done or `seconds` pass.
fn pong(rig: &std::path::Path, host: &str, seconds: f64) -> anyhow::Result<()> {
    let (cfg, session) = probe_session(rig, host)?;
    let [ping_key, pong_key, done_key] = bench_keys(&cfg);
    let publisher = link::publisher(&session, pong_key.clone())?;
    let (done_tx, done_rx) = mpsc::channel::<()>();
    let size = std::mem::size_of::<ValveCommand>();
    let counted = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let n = counted.clone();
    let _pings = session
        .declare_subscriber(&ping_key)
        .callback(move |s| {
            let b = s.payload().to_bytes();
            if let Some(seq) = b.get(..8) {
                let mut answer = vec![0u8; size];
                answer[..8].copy_from_slice(seq);
                if publisher.put(answer).wait().is_ok() {
                    n.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            }
        })
        .wait()
        .map_err(|e| anyhow!("zenoh subscriber on {ping_key}: {e}"))?;
    let _done = session
        .declare_subscriber(&done_key)
        .callback(move |_| {
            let _ = done_tx.send(());
        })
        .wait()
        .map_err(|e| anyhow!("zenoh subscriber on {done_key}: {e}"))?;
    let ended = done_rx
        .recv_timeout(Duration::from_secs_f64(seconds.max(0.0)))
        .is_ok();
    eprintln!(
        "bridge-probe pong {host}: answered {} pings with {} B; {}",
        counted.load(std::sync::atomic::Ordering::Relaxed),
        std::mem::size_of::<ValveCommand>(),
        if ended {
            "the ping is done"
        } else {
            "timed out"
        }
    );
    let _ = session.close().wait();
    if ended {
        Ok(())
    } else {
        Err(anyhow!("no ping said it was done within {seconds} s")).context("pong")
    }
}
