//! Actuator process: supervisor commands in, valve timings and servo commands out, with
//! the dead-man watchdog.
//!
//! The hardware tick drives it: for each encoder frame (tick k) it waits a bounded time
//! for the supervisor's command of tick k, then runs one period of
//! [`float_processes::actuator::Actuator`] and publishes the servo command and then the
//! valve command for tick k. If commands stop, arrive late, out of order or invalid, the
//! watchdog closes every valve and holds the joints within `watchdog_periods` ticks, and
//! says so on its health.

use std::time::Duration;

use float_processes::actuator::Actuator;
use float_shared::ipc::{self, health_state, HealthPub, ProcArgs, RigNode, TickLog, TickRecord};
use float_shared::rig::{Clock, RigConfig};
use float_shared::scenario::Scenario;
use float_shared::wire::{services, EncoderFrame, ServoCommand, SupervisorCommand, ValveCommand};

fn main() {
    ipc::die_with_parent();
    ipc::install_termination_handler();
    let args = ProcArgs::parse("actuator");
    if let Err(e) = run(&args) {
        eprintln!("actuator: {e:#}");
        std::process::exit(1);
    }
}

fn run(args: &ProcArgs) -> anyhow::Result<()> {
    let rig = RigConfig::from_file(&args.rig).map_err(anyhow::Error::msg)?;
    let sc = Scenario::from_file(&rig.resolve(&rig.scenario)).map_err(anyhow::Error::msg)?;
    let r = &sc.model.robot;
    let mut max_thrust = [0.0; 8];
    for (i, t) in r.thrusters().iter().enumerate() {
        max_thrust[4 * i..4 * i + 4].fill(t.max_thrust);
    }
    let mut limits = [[0.0; 2]; 6];
    for (a, arm) in [&r.arm_a, &r.arm_b].iter().enumerate() {
        for j in 0..3 {
            limits[3 * a + j] = arm.joint_limits[j];
        }
    }
    let mut act = Actuator::try_new(&rig.actuator, rig.period_ns(), max_thrust, limits)
        .map_err(anyhow::Error::msg)?;
    let node = RigNode::for_process(&rig, "actuator")?;
    let mut tick_log = TickLog::create(&rig, args.run_dir.as_deref(), "actuator")?;
    let ticks = node.subscriber::<EncoderFrame>(services::HW_ENCODERS)?;
    let commands = node.subscriber::<SupervisorCommand>(services::COMMAND)?;
    let servos = node.publisher::<ServoCommand>(services::HW_SERVOS)?;
    let valves = node.publisher::<ValveCommand>(services::HW_VALVES)?;
    let mut health = HealthPub::new(&node, "actuator", 10)?;
    health.set(health_state::READY, "safe: waiting for commands")?;
    // How long to wait for the command of a tick: in lockstep the pipeline sets the pace,
    // in realtime a command later than half a period is late.
    let wait = match rig.clock {
        Clock::Lockstep => Duration::from_millis(rig.lockstep_timeout_ms as u64 / 4),
        Clock::Realtime => Duration::from_nanos(rig.period_ns() / 2),
    };
    let mut was_safe = true;
    // The supervisor ended its stream (it stopped): do not wait for commands until one
    // comes again.
    let mut ended = false;
    while !ipc::termination_requested() {
        if !ticks.wait(Duration::from_millis(100))? {
            continue;
        }
        let Some(frame) = ticks.drain()?.pop() else {
            continue;
        };
        let tick = frame.stamp.tick;
        let woke_ns = ipc::now_ns();
        let mut cmd_ns = 0;
        let deadline = std::time::Instant::now() + wait;
        loop {
            let mut got = false;
            for c in commands.drain()? {
                act.on_command(&c, tick);
                ended = c.end == 1;
                got |= c.stamp.tick >= tick && !ended;
            }
            if got {
                cmd_ns = ipc::now_ns();
            }
            if got || ended || ipc::termination_requested() {
                break;
            }
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() || !commands.wait(left)? {
                break;
            }
        }
        let t0 = ipc::now_ns();
        let (mut v, mut s) = act.cycle(frame.stamp);
        let now = ipc::now_ns();
        s.stamp.sent_ns = now;
        v.stamp.sent_ns = now;
        servos.send(s)?;
        valves.send(v)?;
        let safe = v.safe == 1;
        let mut h = act.health();
        h.compute_ns = ipc::now_ns() - t0;
        h.state = if safe {
            health_state::SAFE
        } else {
            health_state::RUNNING
        };
        h.msg = health.health.msg;
        health.health = h;
        tick_log.push(&TickRecord {
            tick,
            due_ns: 0,
            start_ns: woke_ns,
            recv_ns: cmd_ns,
            sent_ns: now,
            compute_ns: now - t0,
        })?;
        if safe != was_safe {
            was_safe = safe;
            let line = act.status_line();
            eprintln!("actuator: tick {tick}: {line}");
            health.set(h.state, &line)?;
        }
        health.tick()?;
    }
    // Stopping: the hardware gets closed valves and held joints for the next tick before
    // the stream ends (the plant or driver also closes them by its own dead-man).
    if let Some(last) = act.last_cycle() {
        let mut next = last;
        next.tick += 1;
        let (mut v, mut s) = act.safe_output(next);
        let now = ipc::now_ns();
        v.stamp.sent_ns = now;
        s.stamp.sent_ns = now;
        servos.send(s)?;
        valves.send(v)?;
    }
    tick_log.flush()?;
    health.set(health_state::STOPPED, "stopped: valves closed, joints held")?;
    Ok(())
}
