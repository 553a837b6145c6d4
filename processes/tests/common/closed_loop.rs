//! The whole control loop in one process, without IPC: plant simulation, PSD
//! acquisition, estimator, supervisor and actuator, each called through its stage's step
//! with the inputs the lockstep process set gives it for a tick (the rules live in the
//! steps: this file only passes the previous tick's valve command and status on, as the
//! transport does).
//!
//! A test and study tool for the control logic (fast, deterministic, no shared memory),
//! used by the criterion benches and the examples; it does not replace the process set,
//! whose integration tests run the real binaries over iceoryx2. It lives here, not in the
//! `float-processes` library, so that the processes do not link the emulator.
#![allow(dead_code)]

use float_plant::PlantSim;
use float_processes::stages::actuator::{Actuator, ActuatorStage};
use float_processes::stages::estimator::{Estimator, EstimatorInputs};
use float_processes::stages::psd::{Acquisition, AcquisitionConfig};
use float_processes::stages::supervisor::{LogLine, Supervisor, SupervisorInputs};
use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;
use float_shared::wire::{
    Bulbs, EncoderFrame, Estimate, PsdFrame, ServoCommand, SupervisorCommand, SupervisorStatus,
    ValveCommand,
};
use float_shared::world::World;

/// What the processes produced in one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOut {
    /// The PSD acquisition's bulbs.
    pub bulbs: Bulbs,
    /// The estimate.
    pub estimate: Estimate,
    /// The supervisor's command.
    pub command: SupervisorCommand,
    /// The supervisor's status after the tick.
    pub status: SupervisorStatus,
    /// The actuator's valve command.
    pub valves: ValveCommand,
    /// The actuator's servo command.
    pub servos: ServoCommand,
}

/// The processes of the loop, without the plant.
pub struct Chain {
    /// PSD acquisition.
    pub acq: Acquisition,
    /// Estimator.
    pub est: Estimator,
    /// Supervisor.
    pub sup: Supervisor,
    /// Actuator.
    pub act: ActuatorStage,
    /// The valve command of the tick before (what the estimator reads of it).
    pub last_valves: Option<ValveCommand>,
    /// The supervisor's status of the tick before.
    pub last_status: Option<SupervisorStatus>,
}

impl Chain {
    /// The processes of `rig` for `sc`, in their start state.
    pub fn new(sc: &Scenario, rig: &RigConfig) -> Result<Self, String> {
        let cal = float_processes::tools::calibrate::read(&rig.resolve(&rig.psd.calibration))
            .map_err(|e| e.to_string())?;
        let acq = Acquisition::new(cal, AcquisitionConfig::from_rig(rig, &sc.model.granite));
        let act =
            Actuator::for_model(&rig.actuator, rig.period_ns(), &sc.model).map_err(|e| e.0)?;
        Ok(Self {
            acq,
            est: Estimator::from_rig(sc, rig),
            sup: Supervisor::new(sc, &rig.supervisor, rig.hardware.prismatic_s),
            act: ActuatorStage::new(act, rig.clock, rig.lockstep_timeout_ms),
            last_valves: None,
            last_status: None,
        })
    }

    /// The compute of one tick on the hardware's frames: every stage's step in the
    /// lockstep order.
    #[inline]
    pub fn tick(&mut self, psd: &PsdFrame, enc: &EncoderFrame) -> TickOut {
        let bulbs = self.acq.convert(psd);
        let encoders = std::slice::from_ref(enc);
        let estimate = self
            .est
            .step(EstimatorInputs {
                bulbs: &bulbs,
                encoders,
                valves: self.last_valves.as_slice(),
                status: self.last_status.as_slice(),
                membership: &[],
            })
            .estimate;
        let out = self.sup.step(SupervisorInputs {
            estimate: &estimate,
            encoders,
        });
        self.sup.after_command();
        self.last_status = Some(out.status);
        self.act
            .offer(std::slice::from_ref(&out.command), enc.stamp.tick);
        let a = self.act.step(enc.stamp);
        self.last_valves = Some(a.valves);
        TickOut {
            bulbs,
            estimate,
            command: out.command,
            status: out.status,
            valves: a.valves,
            servos: a.servos,
        }
    }
}

/// The hardware's frames of the plant's current tick, stamped with its time.
pub fn frames(sim: &mut PlantSim) -> (PsdFrame, EncoderFrame) {
    let tick_ns = (sim.time() * 1e9).round() as u64;
    let mut enc = sim.encoder_frame();
    let mut psd = sim.psd_frame();
    enc.stamp.tick_ns = tick_ns;
    psd.stamp.tick_ns = tick_ns;
    (psd, enc)
}

/// The plant and the processes: the closed loop.
pub struct Loop {
    /// The plant.
    pub sim: PlantSim,
    /// The processes.
    pub chain: Chain,
}

impl Loop {
    /// One tick of the closed loop: the plant's frames, the processes, the plant's step.
    #[inline]
    pub fn tick(&mut self) -> (PsdFrame, EncoderFrame, TickOut) {
        let (psd, enc) = frames(&mut self.sim);
        let out = self.chain.tick(&psd, &enc);
        self.sim.step(&out.valves, &out.servos).expect("plant tick");
        (psd, enc, out)
    }
}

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
    /// Every `every`-th tick: (time, estimate, truth world, tracking error).
    pub trace: Vec<(f64, Estimate, World, [f64; 3])>,
}

/// Runs `scenario` closed loop for at most `max_ticks`, keeping every `every`-th tick.
pub fn run(
    scenario: &Scenario,
    rig: &RigConfig,
    max_ticks: u64,
    every: u64,
) -> Result<LoopRun, String> {
    let mut lp = Loop {
        sim: PlantSim::new(scenario, rig).map_err(|e| e.to_string())?,
        chain: Chain::new(scenario, rig)?,
    };
    let (mut log, mut trace, mut ticks) = (Vec::new(), Vec::new(), 0);
    while ticks < max_ticks && !lp.chain.sup.finished() {
        let t = lp.sim.time();
        let world = (every > 0 && ticks % every == 0).then(|| lp.sim.world());
        let (psd, enc) = frames(&mut lp.sim);
        let out = lp.chain.tick(&psd, &enc);
        if let Some(w) = world {
            trace.push((t, out.estimate, w, lp.chain.sup.tracking_error));
        }
        lp.sim
            .step(&out.valves, &out.servos)
            .map_err(|e| e.to_string())?;
        log.extend(lp.chain.sup.take_log());
        ticks += 1;
    }
    let sup = &lp.chain.sup;
    Ok(LoopRun {
        ticks,
        log,
        failure: sup.failure().map(str::to_string),
        done: sup.finished() && sup.failure().is_none(),
        world: lp.sim.world(),
        trace,
    })
}
