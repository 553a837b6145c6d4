//! Replay source: a second implementation of the hardware boundary that plays a recorded
//! boundary log back into the pipeline.
//!
//! For each recorded tick it publishes the encoder frame and then the PSD frame (as the
//! plant does), waits for the live actuation of that tick (lockstep), and compares it
//! with the recorded one ([`float_processes::stages::replay`]). It writes `replay.csv` (per tick:
//! whether valves and servos matched) and `replay_summary.toml` into the run folder and
//! exits 0 at the end of the log. It stands where the plant stands: its node, health and
//! CPU are the plant's.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use float_processes::stages::replay::Replay;
use float_shared::rig::hardware::{ActuationLatch, TickClock};
use float_shared::rig::runner::{self, Cycle};
use float_shared::rig::sys::now_ns;
use float_shared::rig::Clock;
use float_shared::wire::{topics, HealthState};

/// The replay source's own flags.
#[derive(Debug, Clone, clap::Args)]
struct ReplayArgs {
    /// The boundary log to play (default: the rig's `boundary.log`).
    #[arg(long)]
    log: Option<PathBuf>,
}

fn main() -> ExitCode {
    runner::run::<ReplayArgs>("replay", "plant", "plant", |p| {
        let log = Replay::log_of(&p.rig, p.args.extra.log.as_deref())?;
        let mut replay = Replay::open(&log, p.args.run_dir.as_deref())?;
        let (enc, psd) = (
            p.node.publisher(&topics::HW_ENCODERS)?,
            p.node.publisher(&topics::HW_PSD)?,
        );
        let valves = p.node.subscriber(&topics::HW_VALVES)?;
        let servos = p.node.reader(&topics::HW_SERVOS)?;
        let msg = format!("replaying {} ticks of {}", replay.len(), log.display());
        p.set_health(HealthState::Running, &msg)?;
        // The live pipeline answers each recorded tick before the next is played.
        let (period, timeout) = (p.rig.period_ns(), p.rig.lockstep_timeout_ms);
        let clock = TickClock::new(Clock::Lockstep, period, timeout, now_ns());
        let mut latch = ActuationLatch::new(Clock::Lockstep, 1);
        for (tick, mut e, mut ps) in replay.frames() {
            if !p.running() {
                break;
            }
            let start = now_ns();
            (e.stamp.sent_ns, ps.stamp.sent_ns) = (start, start);
            enc.send(e)?;
            psd.send(ps)?;
            latch.begin(tick);
            let deadline = clock.actuation_deadline(tick, Instant::now());
            let recv_ns = p.await_actuation(&valves, &servos, &mut latch, deadline)?;
            replay.compare(tick, latch.valves_of_tick(), latch.servos_of_tick())?;
            p.health.stale = replay.missing();
            let cycle = Cycle {
                sent_ns: start,
                recv_ns,
                ..Cycle::default()
            };
            p.finish_cycle(e.stamp, start, cycle)?;
        }
        let done = replay.finish()?;
        println!("replay: {done}");
        p.set_health(HealthState::Stopped, &format!("replay done: {done}"))?;
        Ok(())
    })
}
