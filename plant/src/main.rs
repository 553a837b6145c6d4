//! The plant process: emulates the air-bearing units behind the hardware boundary.
//!
//! It serves exactly what a testbed driver serves (raw PSD frames on `float/hw/psd`,
//! encoder counts and switches on `float/hw/encoders`) and consumes exactly what a driver
//! consumes (valve timings on `float/hw/valves`, servo, prismatic and gripper commands on
//! `float/hw/servos`). Separately it publishes its ground truth on `float/plant/truth`,
//! for tests and evaluation only.
//!
//! Clocks: in `lockstep` it advances tick k+1 only when the actuation for tick k has
//! arrived (or `lockstep_timeout_ms` passed: then valves closed, joints held, counted); in
//! `realtime` it ticks on the monotonic clock at the control rate and applies the newest
//! actuation, at most `plant.command_timeout_periods - 1` ticks old: with none, the
//! driver's own dead-man closes every valve and holds the joints. It records, in the run
//! folder: the ground truth (`bodies.csv`, `systems.csv`, `thrust.csv` per tick), what
//! the hardware applied (`actuation.csv`: the command's tick, whether it was fresh and
//! safe, the valve-seconds open, the joints held), the boundary log (`boundary.bin`) and
//! its events (`plant_events.csv`). Every record is flushed at the end of each tick, so a
//! kill -9 loses nothing but the tick in progress.

use std::io::{BufWriter, Write};
use std::time::{Duration, Instant};

use anyhow::Context;
use float_plant::PlantSim;
use float_shared::boundary::{LogWriter, Record};
use float_shared::ipc::{self, health_state, HealthPub, ProcArgs, RigNode, TickLog, TickRecord};
use float_shared::rig::{Clock, RigConfig};
use float_shared::scenario::Scenario;
use float_shared::wire::{
    services, EncoderFrame, PsdFrame, ServoCommand, SupervisorStatus, Truth, ValveCommand,
};
use float_shared::world::body_names;

fn main() {
    ipc::die_with_parent();
    ipc::install_termination_handler();
    let args = ProcArgs::parse("plant");
    if let Err(e) = run(&args) {
        eprintln!("plant: {e:#}");
        std::process::exit(1);
    }
}

/// The run folder's records.
struct Recorder {
    bodies: BufWriter<std::fs::File>,
    systems: BufWriter<std::fs::File>,
    thrust: BufWriter<std::fs::File>,
    actuation: BufWriter<std::fs::File>,
    log: LogWriter<BufWriter<std::fs::File>>,
    names: Vec<String>,
}

impl Recorder {
    fn new(dir: &std::path::Path, names: Vec<String>) -> anyhow::Result<Self> {
        let f = |n: &str| -> anyhow::Result<BufWriter<std::fs::File>> {
            let p = dir.join(n);
            Ok(BufWriter::new(
                std::fs::File::create(&p).with_context(|| p.display().to_string())?,
            ))
        };
        let mut bodies = f("bodies.csv")?;
        writeln!(bodies, "{}", float_shared::output::BODIES_HEADER)?;
        let mut systems = f("systems.csv")?;
        writeln!(systems, "{}", float_shared::output::SYSTEMS_HEADER)?;
        let mut thrust = f("thrust.csv")?;
        // Average thrust force of each quad-thruster in F over the tick starting at t (N).
        writeln!(thrust, "t,f1x,f1y,f2x,f2y")?;
        let mut actuation = f("actuation.csv")?;
        // Per tick: the valve/servo command applied (its tick; fresh = of this tick or,
        // in realtime, recent enough; safe = the dead-man's closed valves and held joints),
        // the valve-seconds open over the tick (sum of 8 nozzles), the joints held.
        writeln!(
            actuation,
            "tick,t,cmd_tick,fresh,safe,valves_open_s,joints_held"
        )?;
        let log = LogWriter::new(f("boundary.bin")?)?;
        Ok(Self {
            bodies,
            systems,
            thrust,
            actuation,
            log,
            names,
        })
    }

    fn truth(&mut self, sim: &PlantSim, truth: &Truth) -> anyhow::Result<()> {
        let t = sim.time();
        for (name, b) in self
            .names
            .iter()
            .zip(truth.bodies.iter())
            .take(truth.n as usize)
        {
            write!(self.bodies, "{t},{name}")?;
            for x in b {
                write!(self.bodies, ",{x}")?;
            }
            writeln!(self.bodies)?;
        }
        let s = sim.world().systems(sim.model());
        for (n, st) in [("RS", &s.rs), ("MS", &s.ms), ("AS", &s.as_)] {
            writeln!(
                self.systems,
                "{t},{n},{},{},{},{},{},{},{},{}",
                st.mass, st.inertia, st.com.x, st.com.y, st.theta, st.v.x, st.v.y, st.omega
            )?;
        }
        Ok(())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.bodies.flush()?;
        self.systems.flush()?;
        self.thrust.flush()?;
        self.actuation.flush()?;
        self.log.flush()
    }
}

fn run(args: &ProcArgs) -> anyhow::Result<()> {
    let rig = RigConfig::from_file(&args.rig).map_err(anyhow::Error::msg)?;
    let sc = Scenario::from_file(&rig.resolve(&rig.scenario)).map_err(anyhow::Error::msg)?;
    let mut sim = PlantSim::new(&sc, &rig).map_err(|e| anyhow::anyhow!("{e}"))?;
    let node = RigNode::for_process(&rig, "plant")?;
    let mut ticks = TickLog::create(&rig, args.run_dir.as_deref(), "plant")?;
    let psd = node.publisher::<PsdFrame>(services::HW_PSD)?;
    let enc = node.publisher::<EncoderFrame>(services::HW_ENCODERS)?;
    let truth_pub = node.publisher::<Truth>(services::TRUTH)?;
    let valves_sub = node.subscriber::<ValveCommand>(services::HW_VALVES)?;
    let servos_sub = node.reader::<ServoCommand>(services::HW_SERVOS)?;
    let status_sub = node.reader::<SupervisorStatus>(services::SUPERVISOR)?;
    let mut health = HealthPub::new(&node, "plant", 10)?;
    let mut rec = match &args.run_dir {
        Some(d) => Some(Recorder::new(d, body_names(&sc.model))?),
        None => None,
    };
    health.set(health_state::RUNNING, "ticking")?;
    let r = tick_loop(
        &rig,
        &mut sim,
        &psd,
        &enc,
        &truth_pub,
        (&valves_sub, &servos_sub, &status_sub),
        &mut health,
        rec.as_mut(),
        &mut ticks,
    );
    ticks.flush()?;
    if let Some(rec) = rec.as_mut() {
        rec.flush()?;
        if let Some(d) = &args.run_dir {
            let mut f = BufWriter::new(std::fs::File::create(d.join("plant_events.csv"))?);
            writeln!(f, "t,tick,event")?;
            for e in sim.events() {
                writeln!(f, "{},{},{:?}", e.t, e.tick, e.kind)?;
            }
            f.flush()?;
        }
    }
    let msg = match &r {
        Ok(()) => "stopped".to_string(),
        Err(e) => format!("failed: {e}"),
    };
    let _ = health.set(
        if r.is_ok() {
            health_state::STOPPED
        } else {
            health_state::FAILED
        },
        &msg,
    );
    r
}

#[allow(clippy::too_many_arguments)]
fn tick_loop(
    rig: &RigConfig,
    sim: &mut PlantSim,
    psd: &ipc::Pub<PsdFrame>,
    enc: &ipc::Pub<EncoderFrame>,
    truth_pub: &ipc::Pub<Truth>,
    (valves_sub, servos_sub, status_sub): (
        &ipc::Sub<ValveCommand>,
        &ipc::Sub<ServoCommand>,
        &ipc::Sub<SupervisorStatus>,
    ),
    health: &mut HealthPub,
    mut rec: Option<&mut Recorder>,
    ticks: &mut TickLog,
) -> anyhow::Result<()> {
    let period = Duration::from_nanos(rig.period_ns());
    let timeout = Duration::from_secs_f64(rig.lockstep_timeout_ms * 1e-3);
    let start = Instant::now();
    let t0_ns = ipc::now_ns();
    let mut valves = ValveCommand::default();
    let mut servos = ServoCommand {
        hold: 1,
        ..ServoCommand::default()
    };
    while !ipc::termination_requested() {
        let tick = sim.tick();
        // In realtime the tick time is the monotonic clock; in lockstep, simulated time.
        if rig.clock == Clock::Realtime {
            let due = start + period * tick as u32;
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            } else if now - due > period {
                health.health.missed_deadlines += 1;
            }
        }
        let tick_ns = match rig.clock {
            Clock::Lockstep => (sim.time() * 1e9).round() as u64,
            Clock::Realtime => ipc::now_ns() - t0_ns,
        };
        let c0 = ipc::now_ns();
        // When the tick was due on the monotonic clock (realtime; lockstep: none).
        let due_ns = match rig.clock {
            Clock::Lockstep => 0,
            Clock::Realtime => t0_ns + rig.period_ns() * tick,
        };
        let mut e = sim.encoder_frame();
        let mut p = sim.psd_frame();
        let tr = sim.truth();
        e.stamp.tick_ns = tick_ns;
        p.stamp.tick_ns = tick_ns;
        let sent = ipc::now_ns();
        e.stamp.sent_ns = sent;
        p.stamp.sent_ns = sent;
        enc.send(e)?;
        psd.send(p)?;
        let mut trs = tr;
        trs.stamp.tick_ns = tick_ns;
        trs.stamp.sent_ns = sent;
        truth_pub.send(trs)?;
        // The actuation for this tick.
        // The actuation for this tick: in realtime until shortly before the next tick is
        // due (the step's compute fits in the rest), so the hardware keeps its rate
        // whatever the rig does; a later command is applied at the next tick.
        let deadline = match rig.clock {
            Clock::Lockstep => Instant::now() + timeout,
            Clock::Realtime => {
                let next = start + period * (tick as u32 + 1);
                next.checked_sub(period / 10)
                    .unwrap_or(next)
                    .max(Instant::now())
            }
        };
        let (mut got_v, mut got_s) = (false, false);
        let (wait0, mut valves_ns) = (ipc::now_ns(), 0);
        loop {
            for s in servos_sub.drain()? {
                if s.stamp.tick == tick {
                    servos = s;
                    got_s = true;
                } else if rig.clock == Clock::Realtime && s.stamp.tick < tick {
                    servos = s;
                }
            }
            for v in valves_sub.drain()? {
                if v.stamp.tick == tick {
                    valves = v;
                    got_v = true;
                    valves_ns = ipc::now_ns();
                } else if rig.clock == Clock::Realtime && v.stamp.tick < tick {
                    valves = v;
                }
            }
            if (got_v && got_s) || ipc::termination_requested() {
                break;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            valves_sub.wait(left.min(Duration::from_millis(50)))?;
        }
        let wait1 = ipc::now_ns();
        let fresh = got_v && got_s;
        if !fresh {
            health.health.stale += 1;
        }
        // The driver's dead-man: in lockstep a missing actuation, in realtime one older
        // than the timeout, closes every valve and holds the joints.
        let age = tick.saturating_sub(valves.stamp.tick.min(servos.stamp.tick));
        let dead = match rig.clock {
            Clock::Lockstep => !fresh,
            Clock::Realtime => {
                !fresh && (age >= u64::from(rig.plant.command_timeout_periods) || tick == 0)
            }
        };
        if dead {
            valves = ValveCommand {
                stamp: valves.stamp,
                safe: 1,
                ..ValveCommand::default()
            };
            servos.hold = 1;
        }
        // The records of this tick, written while nothing waits on the plant (after the
        // actuation came), so the frames' subscribers run first on a shared core.
        if let Some(r) = rec.as_deref_mut() {
            r.log.write(&Record::Encoders(e))?;
            r.log.write(&Record::Psd(p))?;
            r.truth(sim, &tr)?;
            r.log.write(&Record::Servos(servos))?;
            r.log.write(&Record::Valves(valves))?;
        }
        let t_tick = sim.time();
        sim.step(&valves, &servos)
            .map_err(|e| anyhow::anyhow!("tick {tick}: {e}"))?;
        if let Some(r) = rec.as_deref_mut() {
            // The thrust applied over the tick just integrated.
            let th = sim.truth().thrust;
            writeln!(
                r.thrust,
                "{t_tick},{},{},{},{}",
                th[0][0], th[0][1], th[1][0], th[1][1]
            )?;
            writeln!(
                r.actuation,
                "{tick},{t_tick},{},{},{},{},{}",
                valves.stamp.tick,
                u8::from(fresh),
                valves.safe,
                sim.valves_open_s(),
                u8::from(sim.joints_held())
            )?;
            // Complete up to this tick whatever happens next (kill -9 included).
            r.flush()?;
        }
        // The scenario has ended (the supervisor's status of this tick came before its
        // command): stop ticking, so the record ends at the same tick in every run.
        let sts = status_sub.drain()?;
        if sts.iter().any(|s| s.state >= 2) {
            if let Some(r) = rec.as_deref_mut() {
                r.flush()?;
            }
            health.set(health_state::STOPPED, "scenario ended: ticking stopped")?;
            while !ipc::termination_requested() {
                std::thread::sleep(Duration::from_millis(10));
            }
            break;
        }
        let h = &mut health.health;
        h.stamp = e.stamp;
        h.cycles += 1;
        h.rejected = sim.rejected();
        h.compute_ns = ipc::now_ns() - c0;
        ticks.push(&TickRecord {
            tick,
            due_ns,
            start_ns: c0,
            recv_ns: valves_ns,
            sent_ns: sent,
            compute_ns: h.compute_ns - (wait1 - wait0),
        })?;
        health.tick()?;
    }
    Ok(())
}
