//! `bridge-probe`: a zenoh peer outside the rig, for checking a split rig's link from the
//! network's side. `bridge-probe put --connect ENDPOINT --key KEY` publishes valve
//! commands that open every valve for a whole period (the layout the rig's bridges send),
//! stamped with every tick from 0 to `--ticks` in turn, so that one would be taken for the
//! tick the hardware is at, as an intruder on the valve key would; its zenoh id is random
//! unless `--id` gives one. It prints what it did; the far bridge's access
//! control decides what arrives.

use std::time::{Duration, Instant};

use anyhow::anyhow;
use clap::{Parser, Subcommand};
use float_bridge::ports::layout;
use float_shared::wire::{Stamp, ValveCommand, NOZZLES};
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
}

fn main() -> anyhow::Result<()> {
    let Cmd::Put {
        connect,
        key,
        ticks,
        seconds,
        id,
    } = Cli::parse().cmd;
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
