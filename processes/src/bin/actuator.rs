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

use float_processes::stages::actuator::{Actuator, ActuatorOutputs, ActuatorStage, Awaited};
use float_shared::rig::runner::{self, Cycle, NoExtra, Take};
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
        let send = |mut out: ActuatorOutputs| -> anyhow::Result<u64> {
            let now = now_ns();
            out.stamp_sent(now);
            servos.send(out.servos)?;
            valves.send(out.valves)?;
            Ok(now)
        };
        p.set_health(HealthState::Ready, "safe: waiting for commands")?;
        let mut batch = Vec::new();
        p.run_on(&ticks, Take::Newest, |p, frame| {
            let (tick, mut cmd_ns) = (frame.stamp.tick, 0);
            let deadline = Instant::now() + stage.command_wait();
            p.await_input(&commands, &mut batch, deadline, |b| {
                let a = stage.offer(b, tick);
                if a == Awaited::Command {
                    cmd_ns = now_ns();
                }
                a != Awaited::Pending
            })?;
            let t0 = now_ns();
            let out = stage.step(frame.stamp);
            let (state, changed) = (out.health_state(), out.safe_changed.clone());
            let sent_ns = send(out)?;
            let h = stage.actuator.health();
            (p.health.gaps, p.health.stale, p.health.rejected) = (h.gaps, h.stale, h.rejected);
            p.health.state = state.into();
            if let Some(line) = changed {
                eprintln!("actuator: tick {tick}: {line}");
                p.set_health(state, &line)?;
            }
            let (recv_ns, compute_ns) = (Some(cmd_ns), Some(sent_ns - t0));
            Ok(Cycle {
                sent_ns,
                recv_ns,
                compute_ns,
                ..Cycle::default()
            })
        })?;
        // Stopping: the hardware gets closed valves and held joints for the next tick
        // before the stream ends (the plant or driver also closes them by its own dead-man).
        if let Some(out) = stage.stop_outputs() {
            send(out)?;
        }
        p.set_health(HealthState::Stopped, "stopped: valves closed, joints held")?;
        Ok(())
    })
}
