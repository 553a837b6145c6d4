//! The assembly supervisor process: estimates in, status, commands and membership out.
//!
//! Wakes on each estimate and runs one cycle of [`Supervisor::step`] with the encoder
//! frames that came (the switches), publishes its status (first: the estimator applies
//! announced events on the next tick), its command, its membership (what a restarted
//! estimator starts from), then lets the supervisor start its re-plan off the latency
//! path, and publishes its step log (`float/sup/log`: the recorder's `events.csv`). Its
//! plans (a step's, the re-plans) run on a worker thread below the chain's priority,
//! each used `plan_lead_s` after its estimate. On SIGTERM its last command ends the
//! stream (hold, `end = 1`): the actuator goes safe at once.

use std::process::ExitCode;

use float_processes::stages::supervisor::{Supervisor, SupervisorInputs};
use float_shared::rig::runner::{self, Cycle, NoExtra, Take};
use float_shared::rig::sys::now_ns;
use float_shared::wire::{topics, HealthState};

fn main() -> ExitCode {
    runner::run::<NoExtra>("supervisor", "supervisor", "supervisor", |p| {
        let state = p.node.subscriber(&topics::STATE)?;
        let encoders = p.node.reader(&topics::HW_ENCODERS)?;
        let status = p.node.publisher(&topics::SUPERVISOR)?;
        let command = p.node.publisher(&topics::COMMAND)?;
        let membership = p.node.publisher(&topics::MEMBERSHIP)?;
        let log = p.node.publisher(&topics::STEP_LOG)?;
        let mut sup = Supervisor::new(&p.scenario, &p.rig.supervisor, p.rig.hardware.prismatic_s);
        sup.plan_on_worker()?;
        status.send(sup.status())?;
        p.set_health(HealthState::Ready, "waiting for estimates")?;
        let (mut switches, mut reported_end) = (Vec::new(), false);
        p.run_on(&state, Take::Each, |p, est| {
            encoders.drain_into(&mut switches)?;
            let inputs = SupervisorInputs {
                estimate: est,
                encoders: &switches,
            };
            let mut out = sup.step(inputs);
            let now = now_ns();
            out.stamp_sent(now);
            status.send(out.status)?;
            command.send(out.command)?;
            if let Some(m) = out.membership {
                membership.send(m)?;
            }
            // The command is out: the re-plan it asked for starts on the worker.
            sup.after_command();
            if let Some(tick) = out.stale_switches {
                p.health.stale += 1;
                if p.health.stale < 5 {
                    let k = est.stamp.tick;
                    eprintln!("supervisor: estimate of tick {k} but switches of tick {tick}");
                }
            }
            p.health.rejected = sup.rejected();
            for l in sup.take_log() {
                log.send(l.to_msg(est.stamp))?;
            }
            if let (Some((state, msg)), false) = (sup.outcome(), reported_end) {
                reported_end = true;
                p.set_health(state, &msg)?;
            }
            Ok(Cycle::sent(now))
        })?;
        // The end of the command stream: the actuator holds safe at once.
        let mut last = sup.final_command();
        last.stamp.sent_ns = now_ns();
        command.send(last)?;
        for l in sup.take_log() {
            log.send(l.to_msg(last.stamp))?;
        }
        p.set_health(HealthState::Stopped, "stopped: command stream ended (hold)")?;
        Ok(())
    })
}
