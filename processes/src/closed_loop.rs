//! The whole control loop in one process, without IPC: plant simulation, PSD
//! acquisition, estimator, supervisor and actuator called in the order the lockstep
//! process set runs them, with the same inputs per tick.
//!
//! This is a test and study tool for the control logic (fast, deterministic, no shared
//! memory); it does not replace the process set, whose integration tests run the real
//! binaries over iceoryx2.

use float_plant::PlantSim;
use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;
use float_shared::wire::{Estimate, SupervisorStatus, ValveCommand};
use float_shared::world::World;

use crate::acquire::{Acquisition, AcquisitionConfig};
use crate::actuator::Actuator;
use crate::estimator::Estimator;
use crate::supervisor::{LogLine, Supervisor};

/// The result of an in-process run.
pub struct LoopRun {
    /// Ticks run.
    pub ticks: u64,
    /// The supervisor's log.
    pub log: Vec<LogLine>,
    /// Error, if the supervisor failed.
    pub failure: Option<String>,
    /// Whether the scenario finished.
    pub done: bool,
    /// The plant's final world.
    pub world: World,
    /// Per tick: (time, estimate, truth world) every `every` ticks.
    pub trace: Vec<(f64, Estimate, World, [f64; 3])>,
}

/// Runs `scenario` closed loop for at most `max_ticks`, keeping every `every`-th tick.
pub fn run(
    scenario: &Scenario,
    rig: &RigConfig,
    max_ticks: u64,
    every: u64,
) -> Result<LoopRun, String> {
    let mut sim = PlantSim::new(scenario, rig).map_err(|e| e.to_string())?;
    let cal_path = rig.resolve(&rig.psd.calibration);
    let cal = crate::calibrate::read(&cal_path).map_err(|e| e.to_string())?;
    let mut acq = Acquisition::new(
        cal,
        AcquisitionConfig::from_rig(rig, &scenario.model.granite),
    );
    let mut est = Estimator::from_rig(scenario, rig);
    let mut sup = Supervisor::new(scenario, &rig.supervisor, rig.plant.prismatic_s);
    let mut act = Actuator::for_model(&rig.actuator, rig.period_ns(), &scenario.model)?;
    let mut last_valves: Option<ValveCommand> = None;
    let mut last_status: Option<SupervisorStatus> = None;
    let mut log = Vec::new();
    let mut trace = Vec::new();
    let mut ticks = 0;
    while ticks < max_ticks && !sup.finished() {
        let tick_ns = (sim.time() * 1e9).round() as u64;
        let mut enc = sim.encoder_frame();
        let mut psd = sim.psd_frame();
        enc.stamp.tick_ns = tick_ns;
        psd.stamp.tick_ns = tick_ns;
        let bulbs = acq.convert(&psd);
        if let Some(s) = &last_status {
            est.set_supervisor(s);
        }
        if let Some(v) = &last_valves {
            est.set_valves(v);
        }
        est.set_encoders(&enc);
        let e = est.update(&bulbs);
        let cmd = sup.update(&e, &enc);
        sup.after_command();
        last_status = Some(sup.status());
        act.on_command(&cmd, enc.stamp.tick);
        let (v, s) = act.cycle(enc.stamp);
        last_valves = Some(v);
        if every > 0 && ticks % every == 0 {
            trace.push((sim.time(), e, sim.world(), sup.tracking_error));
        }
        sim.step(&v, &s).map_err(|e| e.to_string())?;
        log.extend(sup.take_log());
        ticks += 1;
    }
    Ok(LoopRun {
        ticks,
        log,
        failure: sup.failure().map(str::to_string),
        done: sup.finished() && sup.failure().is_none(),
        world: sim.world(),
        trace,
    })
}
