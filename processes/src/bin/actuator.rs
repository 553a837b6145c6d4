//! Actuator process: supervisor commands in, valve timings and servo commands out, with
//! the dead-man watchdog.
//!
//! The hardware tick drives it without waking it: the encoder frames are read without a
//! listener, and the process sleeps on the supervisor's commands (the command of tick k
//! comes after frame k) or until [`ActuatorStage::look_by`]. For the newest frame not
//! answered yet (tick k) it offers the commands as they come until the command of tick k
//! is there (or the wait of [`ActuatorStage::command_deadline`] is over), then publishes
//! the servo command and the valve command of [`ActuatorStage::step`]. If commands stop,
//! arrive late, out of order or invalid, the watchdog closes every valve and holds the
//! joints within `watchdog_periods` ticks, and says so on its health. On SIGTERM the
//! hardware gets closed valves and held joints for the next tick.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use float_processes::stages::actuator::{Actuator, ActuatorOutputs, ActuatorStage, Awaited};
use float_shared::rig::runner::{self, Cycle, NoExtra};
use float_shared::rig::sys::now_ns;
use float_shared::wire::{topics, EncoderFrame, HealthState};

fn main() -> ExitCode {
    runner::run::<NoExtra>("actuator", "actuator", "actuator", |p| {
        let act = Actuator::for_model(&p.rig.actuator, p.rig.period_ns(), &p.scenario.model)
            .map_err(anyhow::Error::msg)?;
        let mut stage = ActuatorStage::new(act, p.rig.clock, p.rig.lockstep_timeout_ms);
        // Waited on only while no command is expected: while commands come the process
        // sleeps on them (iceoryx2 then sends this listener nothing past its first
        // notification), a wake-up per tick saved.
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
        let mut pending: Option<EncoderFrame> = None;
        let mut answered: Option<u64> = None;
        let mut woke = false;
        while p.running() {
            // Every frame not taken yet is a tick to answer (the newest of them): one of a
            // tick already answered, or lower, is the hardware's to account for (a
            // repeat, or its clock gone back: the actuator's cycle judges it).
            if let Some(f) = ticks.latest()? {
                stage.frame_seen(Instant::now());
                pending = Some(f);
            }
            let Some(frame) = pending.take() else {
                if let (true, Some(a)) = (woke, answered) {
                    // A command came and its frame is not here yet: taken now, for the
                    // tick awaited next (so no wait wakes on it again), and the frames
                    // waited on until it shows.
                    commands.drain_into(&mut batch)?;
                    stage.take_early(&batch, a + 1);
                }
                // No tick to answer: asleep until the command of the next tick comes (it
                // comes after its frame) or is overdue, or, when none is expected, until
                // a frame comes; at most 100 ms at a time, for SIGTERM.
                let now = Instant::now();
                let most = Duration::from_millis(100);
                woke = match stage.look_by(now) {
                    Some(due) => commands.wait(due.saturating_duration_since(now).min(most))?,
                    None => {
                        ticks.wait(most)?;
                        false
                    }
                };
                continue;
            };
            let start = now_ns();
            let (tick, mut cmd_ns) = (frame.stamp.tick, 0);
            let deadline = stage.command_deadline(Instant::now());
            let mut awaited = Awaited::Pending;
            p.await_input(&commands, &mut batch, deadline, |b| {
                awaited = stage.offer(b, tick);
                if awaited == Awaited::Command {
                    cmd_ns = now_ns();
                }
                awaited != Awaited::Pending
            })?;
            stage.waited(awaited);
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
            p.finish_cycle(
                frame.stamp,
                start,
                Cycle {
                    sent_ns,
                    recv_ns,
                    compute_ns,
                    ..Cycle::default()
                },
            )?;
            answered = Some(tick);
            woke = false;
        }
        // Stopping: the hardware gets closed valves and held joints for the next tick
        // before the stream ends (the plant or driver also closes them by its own dead-man).
        if let Some(out) = stage.stop_outputs() {
            send(out)?;
        }
        p.set_health(HealthState::Stopped, "stopped: valves closed, joints held")?;
        Ok(())
    })
}
