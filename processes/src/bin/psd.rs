//! PSD acquisition process: raw electrode voltages in, bulb positions on the granite out.
//!
//! Wakes on each PSD frame of the hardware boundary, converts it through the fitted
//! calibration (`float calibrate`), with a validity bit and a standard deviation per bulb,
//! and publishes it. Gaps and reordering of the tick sequence are counted; rejected values
//! (non-finite, out of range) are counted and never passed on.

use std::time::Duration;

use float_processes::acquire::{Acquisition, AcquisitionConfig};
use float_shared::ipc::{self, health_state, HealthPub, ProcArgs, RigNode, TickLog, TickRecord};
use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;
use float_shared::wire::{services, Bulbs, PsdFrame};

fn main() {
    ipc::die_with_parent();
    ipc::install_termination_handler();
    let args = ProcArgs::parse("psd");
    if let Err(e) = run(&args) {
        eprintln!("psd: {e:#}");
        std::process::exit(1);
    }
}

fn run(args: &ProcArgs) -> anyhow::Result<()> {
    let rig = RigConfig::from_file(&args.rig).map_err(anyhow::Error::msg)?;
    let sc = Scenario::from_file(&rig.resolve(&rig.scenario)).map_err(anyhow::Error::msg)?;
    let cal_path = rig.resolve(&rig.psd.calibration);
    let cal = float_processes::calibrate::read(&cal_path)
        .map_err(|e| anyhow::anyhow!("{e} (run `float calibrate` to make one)"))?;
    let mut acq = Acquisition::new(cal, AcquisitionConfig::from_rig(&rig, &sc.model.granite));
    let node = RigNode::for_process(&rig, "psd")?;
    let mut ticks = TickLog::create(&rig, args.run_dir.as_deref(), "psd")?;
    let frames = node.subscriber::<PsdFrame>(services::HW_PSD)?;
    let bulbs = node.publisher::<Bulbs>(services::BULBS)?;
    let mut health = HealthPub::new(&node, "psd", 10)?;
    health.set(health_state::READY, "waiting for PSD frames")?;
    let mut last: Option<u64> = None;
    while !ipc::termination_requested() {
        if !frames.wait(Duration::from_millis(100))? {
            continue;
        }
        while let Some(f) = frames.try_recv()? {
            let t0 = ipc::now_ns();
            if let Some(l) = last {
                if f.stamp.tick <= l {
                    health.health.stale += 1;
                    continue;
                }
                health.health.gaps += f.stamp.tick - l - 1;
            }
            last = Some(f.stamp.tick);
            let mut b = acq.convert(&f);
            b.stamp.sent_ns = ipc::now_ns();
            bulbs.send(b)?;
            let h = &mut health.health;
            h.stamp = f.stamp;
            h.cycles += 1;
            h.rejected = acq.counters().rejected;
            h.compute_ns = ipc::now_ns() - t0;
            h.state = health_state::RUNNING;
            ticks.push(&TickRecord {
                tick: f.stamp.tick,
                due_ns: 0,
                start_ns: t0,
                recv_ns: t0,
                sent_ns: b.stamp.sent_ns,
                compute_ns: b.stamp.sent_ns - t0,
            })?;
            health.tick()?;
        }
    }
    ticks.flush()?;
    health.set(health_state::STOPPED, "stopped")?;
    Ok(())
}
