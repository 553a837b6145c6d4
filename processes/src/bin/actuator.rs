//! Actuator process: supervisor commands in, valve timings and servo commands out, with
//! the dead-man watchdog.
//!
//! The hardware tick drives it: for the newest encoder frame (tick k) it offers the
//! supervisor's commands as they come until the command of tick k is there (or the wait
//! of [`ActuatorStage::command_wait`] is over), then publishes the servo command and the
//! valve command of [`ActuatorStage::step`]. If commands stop, arrive late, out of order
//! or invalid, the watchdog closes every valve and holds the joints within
//! `watchdog_periods` ticks, and says so on its health. On SIGTERM the hardware gets
//! closed valves and held joints for the next tick.

use std::process::ExitCode;
use std::time::Instant;

use float_processes::stages::actuator::{Actuator, ActuatorStage, Awaited};
use float_shared::rig::runner::{self, Cycle, NoExtra};
use float_shared::rig::sys::now_ns;
use float_shared::wire::{topics, HealthState};

fn main() -> ExitCode {
    runner::run::<NoExtra>("actuator", "actuator", "actuator", |p| {
        let act = Actuator::for_model(&p.rig.actuator, p.rig.period_ns(), &p.scenario.model)
            .map_err(anyhow::Error::msg)?;
        let mut stage = ActuatorStage::new(act, p.rig.clock, p.rig.lockstep_timeout_ms);
        let ticks = p.node.subscriber(&topics::HW_ENCODERS)?;
        let commands = p.node.subscriber(&topics::COMMAND)?;
        let servos = p.node.publisher(&topics::HW_SERVOS)?;
        let valves = p.node.publisher(&topics::HW_VALVES)?;
        p.set_health(HealthState::Ready, "safe: waiting for commands")?;
        let mut batch = Vec::new();
        while p.running() {
            // The actuator is not a stage of the sequence check: a tick it is late for is
            // over, and a tick that goes back is a restart of the clock ([`Actuator::cycle`]).
            if !ticks.wait(std::time::Duration::from_millis(100))? {
                continue;
            }
            let Some(frame) = ticks.latest()? else {
                continue;
            };
            let tick = frame.stamp.tick;
            let woke_ns = now_ns();
            let mut cmd_ns = 0;
            let deadline = Instant::now() + stage.command_wait();
            loop {
                commands.drain_into(&mut batch)?;
                match stage.offer(&batch, tick) {
                    Awaited::Command => cmd_ns = now_ns(),
                    Awaited::Ended => {}
                    Awaited::Pending => {
                        let left = deadline.saturating_duration_since(Instant::now());
                        if p.running() && !left.is_zero() && commands.wait(left)? {
                            continue;
                        }
                    }
                }
                break;
            }
            let t0 = now_ns();
            let mut out = stage.step(frame.stamp);
            let now = now_ns();
            out.servos.stamp.sent_ns = now;
            out.valves.stamp.sent_ns = now;
            servos.send(out.servos)?;
            valves.send(out.valves)?;
            let h = stage.actuator.health();
            let state = if out.valves.safe == 1 {
                HealthState::Safe
            } else {
                HealthState::Running
            };
            (p.health.gaps, p.health.stale, p.health.rejected) = (h.gaps, h.stale, h.rejected);
            p.health.state = state.into();
            if let Some(line) = out.safe_changed {
                eprintln!("actuator: tick {tick}: {line}");
                p.set_health(state, &line)?;
            }
            let cycle = Cycle {
                sent_ns: now,
                recv_ns: Some(cmd_ns),
                compute_ns: Some(now - t0),
                ..Cycle::default()
            };
            p.finish_cycle(frame.stamp, woke_ns, cycle)?;
        }
        // Stopping: the hardware gets closed valves and held joints for the next tick
        // before the stream ends (the plant or driver also closes them by its own dead-man).
        if let Some(mut next) = stage.actuator.last_cycle() {
            next.tick += 1;
            let (mut v, mut s) = stage.actuator.safe_output(next);
            let now = now_ns();
            (v.stamp.sent_ns, s.stamp.sent_ns) = (now, now);
            servos.send(s)?;
            valves.send(v)?;
        }
        p.set_health(HealthState::Stopped, "stopped: valves closed, joints held")?;
        Ok(())
    })
}
