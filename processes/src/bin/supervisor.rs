//! The assembly supervisor process: estimates in, commands and status out.
//!
//! Wakes on each estimate, reads the switches from the encoder frame of the same tick,
//! runs one control cycle of [`float_processes::supervisor::Supervisor`], publishes its
//! status (first: the estimator applies announced events on the next tick) and then the
//! command, then its membership (what a restarted estimator starts from). Writes the step
//! log to `events.csv` in the run folder, flushed as it is written. A stale or too
//! uncertain estimate makes it hold (no thrust, joints held), reported on its status. On
//! SIGTERM/SIGINT it sends a last command that ends the stream (hold, `end = 1`), so the
//! actuator goes safe at once.

use std::io::Write;
use std::time::Duration;

use anyhow::Context;
use float_processes::supervisor::Supervisor;
use float_shared::ipc::{self, health_state, HealthPub, ProcArgs, RigNode, TickLog, TickRecord};
use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;
use float_shared::wire::{
    services, EncoderFrame, Estimate, Membership, SupervisorCommand, SupervisorStatus,
};

fn main() {
    ipc::die_with_parent();
    ipc::install_termination_handler();
    let args = ProcArgs::parse("supervisor");
    if let Err(e) = run(&args) {
        eprintln!("supervisor: {e:#}");
        std::process::exit(1);
    }
}

fn run(args: &ProcArgs) -> anyhow::Result<()> {
    let rig = RigConfig::from_file(&args.rig).map_err(anyhow::Error::msg)?;
    let sc = Scenario::from_file(&rig.resolve(&rig.scenario)).map_err(anyhow::Error::msg)?;
    let node = RigNode::for_process(&rig, "supervisor")?;
    let mut ticks = TickLog::create(&rig, args.run_dir.as_deref(), "supervisor")?;
    let state = node.subscriber::<Estimate>(services::STATE)?;
    let encoders = node.reader::<EncoderFrame>(services::HW_ENCODERS)?;
    let status_pub = node.publisher::<SupervisorStatus>(services::SUPERVISOR)?;
    let command = node.publisher::<SupervisorCommand>(services::COMMAND)?;
    let membership = node.publisher::<Membership>(services::MEMBERSHIP)?;
    let mut health = HealthPub::new(&node, "supervisor", 10)?;
    let mut sup = Supervisor::new(&sc, &rig.supervisor, rig.plant.prismatic_s);
    let mut log = match &args.run_dir {
        Some(d) => {
            let p = d.join("events.csv");
            let mut f = std::io::BufWriter::new(
                std::fs::File::create(&p).with_context(|| p.display().to_string())?,
            );
            writeln!(f, "t,step,primitive,event,rs_vx,rs_vy,rs_omega,ms_vx,ms_vy,ms_omega,as_vx,as_vy,as_omega")?;
            Some(f)
        }
        None => None,
    };
    status_pub.send(sup.status())?;
    health.set(health_state::READY, "waiting for estimates")?;
    let mut last_enc = EncoderFrame::default();
    let mut last_tick: Option<u64> = None;
    let mut reported_end = false;
    while !ipc::termination_requested() {
        if !state.wait(Duration::from_millis(100))? {
            continue;
        }
        for e in encoders.drain()? {
            last_enc = e;
        }
        while let Some(est) = state.try_recv()? {
            let t0 = ipc::now_ns();
            let h = &mut health.health;
            if let Some(lt) = last_tick {
                if est.stamp.tick <= lt {
                    h.stale += 1;
                    continue;
                }
                h.gaps += est.stamp.tick - lt - 1;
            }
            last_tick = Some(est.stamp.tick);
            if last_enc.stamp.tick != est.stamp.tick {
                // The switches must be of the same tick; take what is there and count it.
                for e in encoders.drain()? {
                    last_enc = e;
                }
                if last_enc.stamp.tick != est.stamp.tick {
                    h.stale += 1;
                    if h.stale < 5 {
                        eprintln!(
                            "supervisor: estimate of tick {} (sent {}) but switches of tick {} (sent {}), now {}",
                            est.stamp.tick,
                            est.stamp.sent_ns,
                            last_enc.stamp.tick,
                            last_enc.stamp.sent_ns,
                            ipc::now_ns()
                        );
                    }
                }
            }
            let mut cmd = sup.update(&est, &last_enc);
            let mut st = sup.status();
            let now = ipc::now_ns();
            st.stamp.sent_ns = now;
            status_pub.send(st)?;
            cmd.stamp.sent_ns = now;
            command.send(cmd)?;
            if let Some(m) = sup.membership() {
                membership.send(m)?;
            }
            // The command is out: the re-plan it asked for, off the latency path.
            sup.after_command();
            let h = &mut health.health;
            h.cycles += 1;
            h.rejected = sup.rejected();
            h.stamp = est.stamp;
            h.compute_ns = ipc::now_ns() - t0;
            h.state = health_state::RUNNING;
            ticks.push(&TickRecord {
                tick: est.stamp.tick,
                due_ns: 0,
                start_ns: t0,
                recv_ns: t0,
                sent_ns: now,
                compute_ns: now - t0,
            })?;
            if let Some(f) = log.as_mut() {
                let lines = sup.take_log();
                let any = !lines.is_empty();
                for l in lines {
                    write!(
                        f,
                        "{},{},{},{}",
                        l.t,
                        l.step,
                        l.primitive,
                        l.event.replace(',', ";")
                    )?;
                    for x in l.rates.iter().flatten() {
                        write!(f, ",{x}")?;
                    }
                    writeln!(f)?;
                }
                if any {
                    f.flush()?;
                }
            }
            if sup.finished() && !reported_end {
                reported_end = true;
                let msg = sup
                    .failure()
                    .map(|m| format!("failed: {m}"))
                    .unwrap_or_else(|| "scenario done".into());
                health.set(
                    if sup.failure().is_some() {
                        health_state::FAILED
                    } else {
                        health_state::STOPPED
                    },
                    &msg,
                )?;
                if let Some(f) = log.as_mut() {
                    f.flush()?;
                }
            }
            health.tick()?;
        }
    }
    // The end of the command stream: the actuator holds safe at once.
    let mut last = sup.final_command();
    last.stamp.sent_ns = ipc::now_ns();
    command.send(last)?;
    if let Some(mut f) = log {
        f.flush()?;
    }
    ticks.flush()?;
    health.set(
        health_state::STOPPED,
        "stopped: command stream ended (hold)",
    )?;
    Ok(())
}
