//! The plant as a process: it serves the hardware boundary as a testbed driver does.
//!
//! Per tick: wait until the tick is due (realtime), publish the encoder frame, then the
//! PSD frame (and, apart, the ground truth), await the rig's actuation of the tick until
//! [`TickClock::actuation_deadline`], let the [`ActuationLatch`] choose what is applied
//! (the driver's dead-man included), integrate the tick. It stops ticking when the
//! supervisor's status says the scenario ended, so the record ends at the same tick in
//! every run. After the step it publishes what it applied and integrated
//! ([`PlantTick`]) and its events; it writes no file: the recorder records. In lockstep it
//! runs at most [`RECORDER_LAG`] ticks ahead of a recorder that publishes its progress
//! (none: it does not wait).

use std::time::{Duration, Instant};

use float_shared::rig::hardware::{ActuationLatch, TickClock};
use float_shared::rig::runner::{Cycle, Process};
use float_shared::rig::sys::now_ns;
use float_shared::rig::transport::Sub;
use float_shared::rig::{Clock, TruthRate};
use float_shared::wire::{topics, HealthState, PlantTick, RecorderProgress, Truth, RECORDER_LAG};

use crate::PlantSim;

/// Runs the plant `sim` behind the boundary until SIGTERM (or the scenario's end, then
/// waits for SIGTERM).
///
/// About 100 lines: the plant's tick in the order the boundary contract fixes (frames
/// out, the actuation awaited, one control period integrated, the tick's records
/// published, the recorder's lag respected); each part is a call, kept in one place so
/// the order can be read.
pub fn serve(p: &mut Process, sim: &mut PlantSim) -> anyhow::Result<()> {
    let psd = p.node.publisher(&topics::HW_PSD)?;
    let enc = p.node.publisher(&topics::HW_ENCODERS)?;
    let truth_pub = p.node.publisher(&topics::TRUTH)?;
    // `[plant] truth = "physics"`: a truth after every physics step as well.
    let physics_pub = match p.rig.plant.truth {
        TruthRate::Physics => Some(p.node.publisher(&topics::TRUTH_PHYSICS)?),
        TruthRate::Tick => None,
    };
    let mut steps: Vec<Truth> = Vec::with_capacity(p.rig.substeps());
    let valves = p.node.subscriber(&topics::HW_VALVES)?;
    let servos = p.node.reader(&topics::HW_SERVOS)?;
    let status = p.node.reader(&topics::SUPERVISOR)?;
    let tick_pub = p.node.publisher(&topics::PLANT_TICK)?;
    let events_pub = p.node.publisher(&topics::PLANT_EVENTS)?;
    let mut recorder = RecorderGate::new(p)?;
    p.set_health(HealthState::Running, "ticking")?;
    let rig = &p.rig;
    let clock = TickClock::new(
        rig.clock,
        rig.period_ns(),
        rig.lockstep_timeout_ms,
        now_ns(),
    );
    let mut latch = ActuationLatch::new(rig.clock, rig.plant.command_timeout_periods);
    let r = (|| -> anyhow::Result<()> {
        while p.running() {
            let tick = sim.tick();
            if let Some(due) = clock.due(tick) {
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                } else if now - due > Duration::from_nanos(p.rig.period_ns()) {
                    p.health.missed_deadlines += 1;
                }
            }
            recorder.hold(p, tick)?;
            let tick_ns = clock.tick_ns(sim.time(), now_ns());
            let c0 = now_ns();
            let (mut e, mut f, mut tr) = (sim.encoder_frame(), sim.psd_frame(), sim.truth());
            let sent = now_ns();
            for s in [&mut e.stamp, &mut f.stamp, &mut tr.stamp] {
                (s.tick_ns, s.sent_ns) = (tick_ns, sent);
            }
            enc.send(e)?;
            psd.send(f)?;
            latch.begin(tick);
            let wait0 = now_ns();
            let deadline = clock.actuation_deadline(tick, Instant::now());
            let valves_ns = p.await_actuation(&valves, &servos, &mut latch, deadline)?;
            let waited = now_ns() - wait0;
            // The ground truth of the tick's start goes to the recorder after the actuation
            // came: it is no input of the control path, and sent before the wait it would
            // delay the stages on a shared CPU.
            tr.stamp.sent_ns = now_ns();
            truth_pub.send(tr)?;
            let applied = latch.resolve();
            if !applied.fresh {
                p.health.stale += 1;
            }
            let t_tick = sim.time();
            let points = thruster_points(sim);
            let n_events = sim.events().len();
            steps.clear();
            match physics_pub {
                Some(_) => sim.step_observed(&applied.valves, &applied.servos, |s| {
                    steps.push(s.truth());
                }),
                None => sim.step(&applied.valves, &applied.servos),
            }
            .map_err(|err| anyhow::anyhow!("tick {tick}: {err}"))?;
            if let Some(pb) = &physics_pub {
                let sent = now_ns();
                for mut s in steps.drain(..) {
                    s.stamp.sent_ns = sent;
                    pb.send(s)?;
                }
            }
            // What was applied and integrated, for the record (after the tick's frames).
            let mut done = PlantTick {
                stamp: e.stamp,
                t_s: t_tick,
                thrust: sim.thrust(),
                point: points,
                nozzle_n: sim.nozzle_thrust(),
                valves_open_s: sim.valves_open_s(),
                valves: applied.valves,
                servos: applied.servos,
                fresh: u8::from(applied.fresh),
                joints_held: u8::from(sim.joints_held()),
                ..PlantTick::default()
            };
            done.stamp.sent_ns = now_ns();
            for ev in &sim.events()[n_events..] {
                events_pub.send(ev.to_msg(done.stamp))?;
            }
            tick_pub.send(done)?;
            // The scenario has ended (the supervisor's status of this tick came before its
            // command): stop ticking, so the record ends at the same tick in every run.
            if status
                .drain()?
                .iter()
                .any(|s| s.run_state().is_ok_and(|r| r.ended()))
            {
                p.set_health(HealthState::Stopped, "scenario ended: ticking stopped")?;
                while p.running() {
                    std::thread::sleep(Duration::from_millis(10));
                }
                break;
            }
            p.health.rejected = sim.rejected();
            let end = now_ns();
            let compute = end - c0 - waited;
            let cycle = Cycle {
                sent_ns: sent,
                recv_ns: Some(valves_ns.unwrap_or(0)),
                compute_ns: Some(compute),
                tick: Some(tick),
                due_ns: clock.due_ns(tick),
                // Frames made, frames sent, then (after the actuation wait) the step
                // with its records.
                parts_ns: [sent - c0, wait0 - sent, end - wait0 - waited],
            };
            p.finish_cycle(e.stamp, c0, cycle)?;
        }
        Ok(())
    })();
    r
}

/// Each thruster's position in F now (where its force applies over the next tick).
fn thruster_points(sim: &PlantSim) -> [[f64; 2]; 2] {
    let base = sim.robot_state().base;
    let th = sim.model().robot.thrusters();
    [0, 1].map(|k| {
        let q = base.transform(th[k].position);
        [q.x, q.y]
    })
}

/// In lockstep, the plant's wait for the recorder: a tick is served only when the
/// recorder's progress is within [`RECORDER_LAG`] ticks, so nothing it records is lost
/// however fast the rig runs. With a recorder in the process list its first progress is
/// awaited too (the recorder runs at a lower priority: on a loaded machine the plant
/// would otherwise run hundreds of ticks ahead before the recorder's first sample came,
/// and the buffers would drop them). Without a recorder (a process list without one, a
/// test, a bench) or in realtime (the hardware does not wait) it does not hold. A
/// recorder that stops advancing holds each tick for at most the lockstep timeout,
/// reported; one that never reports is not waited for again.
struct RecorderGate {
    progress: Option<Sub<RecorderProgress>>,
    recorded: Option<u64>,
    /// A recorder is in the process list and has not yet failed to report.
    expected: bool,
    timeout: Duration,
    late: u64,
}

impl RecorderGate {
    fn new(p: &Process) -> anyhow::Result<Self> {
        let progress = match p.rig.clock {
            Clock::Lockstep => Some(p.node.reader(&topics::RECORDER)?),
            Clock::Realtime => None,
        };
        let expected = p
            .rig
            .process_list()
            .iter()
            .any(|e| e.role == float_shared::rig::processes::Role::Recorder);
        Ok(Self {
            progress,
            recorded: None,
            expected,
            timeout: Duration::from_secs_f64(p.rig.lockstep_timeout_ms * 1e-3),
            late: 0,
        })
    }

    /// Holds until the recorder has recorded tick `tick - RECORDER_LAG`.
    fn hold(&mut self, p: &mut Process, tick: u64) -> anyhow::Result<()> {
        let Some(sub) = &self.progress else {
            return Ok(());
        };
        let deadline = Instant::now() + self.timeout;
        loop {
            if let Some(s) = sub.latest()? {
                self.recorded = Some(s.stamp.tick);
            }
            match self.recorded {
                None if !self.expected || tick <= RECORDER_LAG => return Ok(()),
                Some(r) if r + RECORDER_LAG >= tick => return Ok(()),
                _ => {}
            }
            let now = Instant::now();
            if now >= deadline || !p.running() {
                if self.recorded.is_none() {
                    self.expected = false;
                    eprintln!(
                        "plant: tick {tick}: no progress from the recorder in the process \
                         list; not waiting for it"
                    );
                }
                self.late += 1;
                if self.late <= 3 {
                    eprintln!(
                        "plant: tick {tick}: the recorder is more than {RECORDER_LAG} ticks \
                         behind (recorded {:?}); going on",
                        self.recorded
                    );
                }
                p.health.stale += 1;
                return Ok(());
            }
            sub.wait(deadline - now)?;
        }
    }
}
