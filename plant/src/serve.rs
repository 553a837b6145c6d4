//! The plant as a process: it serves the hardware boundary as a testbed driver does.
//!
//! Per tick: wait until the tick is due (realtime), publish the encoder frame, then the
//! PSD frame (and, apart, the ground truth), await the rig's actuation of the tick until
//! [`TickClock::actuation_deadline`], let the [`ActuationLatch`] choose what is applied
//! (the driver's dead-man included), integrate the tick. It stops ticking when the
//! supervisor's status says the scenario ended, so the record ends at the same tick in
//! every run.

use std::time::{Duration, Instant};

use float_shared::rig::hardware::{ActuationLatch, TickClock};
use float_shared::rig::runner::{Cycle, Process};
use float_shared::rig::sys::now_ns;
use float_shared::wire::{topics, HealthState};
use float_shared::world::body_names;

use crate::records::PlantRecords;
use crate::PlantSim;

/// Runs the plant `sim` behind the boundary until SIGTERM (or the scenario's end, then
/// waits for SIGTERM).
pub fn serve(p: &mut Process, sim: &mut PlantSim) -> anyhow::Result<()> {
    let psd = p.node.publisher(&topics::HW_PSD)?;
    let enc = p.node.publisher(&topics::HW_ENCODERS)?;
    let truth_pub = p.node.publisher(&topics::TRUTH)?;
    let valves = p.node.subscriber(&topics::HW_VALVES)?;
    let servos = p.node.reader(&topics::HW_SERVOS)?;
    let status = p.node.reader(&topics::SUPERVISOR)?;
    let mut rec = match &p.args.run_dir {
        Some(d) => Some(PlantRecords::create(d, body_names(&p.scenario.model))?),
        None => None,
    };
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
            let tick_ns = clock.tick_ns(sim.time(), now_ns());
            let c0 = now_ns();
            let (mut e, mut f, mut tr) = (sim.encoder_frame(), sim.psd_frame(), sim.truth());
            let sent = now_ns();
            for s in [&mut e.stamp, &mut f.stamp, &mut tr.stamp] {
                (s.tick_ns, s.sent_ns) = (tick_ns, sent);
            }
            enc.send(e)?;
            psd.send(f)?;
            truth_pub.send(tr)?;
            latch.begin(tick);
            let wait0 = now_ns();
            let deadline = clock.actuation_deadline(tick, Instant::now());
            let valves_ns = p.await_actuation(&valves, &servos, &mut latch, deadline)?;
            let waited = now_ns() - wait0;
            let applied = latch.resolve();
            if !applied.fresh {
                p.health.stale += 1;
            }
            // The records of this tick, written while nothing waits on the plant (after the
            // actuation came), so the frames' subscribers run first on a shared core.
            if let Some(r) = rec.as_mut() {
                r.before_step(sim, &e, &f, &tr, &applied)?;
            }
            let t_tick = sim.time();
            sim.step(&applied.valves, &applied.servos)
                .map_err(|err| anyhow::anyhow!("tick {tick}: {err}"))?;
            if let Some(r) = rec.as_mut() {
                r.after_step(sim, tick, t_tick, &applied)?;
            }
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
            let compute = now_ns() - c0 - waited;
            let cycle = Cycle {
                sent_ns: sent,
                recv_ns: Some(valves_ns.unwrap_or(0)),
                compute_ns: Some(compute),
                tick: Some(tick),
                due_ns: clock.due_ns(tick),
            };
            p.finish_cycle(e.stamp, c0, cycle)?;
        }
        Ok(())
    })();
    if let Some(r) = rec.as_mut() {
        r.flush()?;
        if let Some(d) = &p.args.run_dir {
            PlantRecords::write_events(sim, d)?;
        }
    }
    r
}
