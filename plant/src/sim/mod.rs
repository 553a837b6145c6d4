//! The plant emulator's simulation: the robot, the two tables and the workpieces on the
//! granite, driven by valve timings and servo commands, seen through emulated sensors.
//! A pure library (no IPC): the plant process wraps it.
//!
//! # State and integration
//!
//! - **Robot**: the 9-DOF equations of motion of [`crate::dynamics`] (base origin, base
//!   angle, six joints) in momentum form ([`crate::dynamics::MomentumForm`]): the state
//!   is the coordinates, the joint rates and the robot's total linear and angular
//!   momentum; the base rates follow from the momentum map at every RK4 stage. The
//!   momentum changes only by the impulses of the external forces (thrust, tilt), the
//!   drag, and the events' impulsive maps below; with none of them it keeps its bits,
//!   so the plant conserves momentum to rounding in free motion whatever the servo
//!   stiffness and the step. Parts held by a gripper, and a table latched to it, are
//!   lumped into that arm's link 3 (parallel-axis sums, as
//!   `float_shared::world::World::robot_inertia` does for parts), which keeps the tree
//!   dynamics exact: a docked table is just a heavier link 3. After an event (capture,
//!   pickup, release, unlatch, join) the momentum is taken again from the new state: the
//!   events conserve the total momentum, they move it between the robot and a table.
//! - **Free tables**: rigid bodies of 3 DOF whose mass properties include the workpieces
//!   in their slots; their motion under the uniform tilt force and the drag is integrated
//!   in closed form (exact: without drag and tilt their momentum is constant).
//! - One control period ([`PlantSim::step`]) is `rig.substeps()` physics steps of
//!   `h = 1 / physics_rate_hz`. Each physics step is integrated with `n` RK4 steps of
//!   `h / n`, chosen every period from the stiffest servo mode `s` (with the default
//!   gains and bare arms 3000-4500 1/s: the 0.5 kg link 3 on `kd = 4`; the other modes
//!   are 20 times slower) for its ACCURACY, not only its stability. The mode is
//!   disturbed by a kink of a servo reference (a new command's rate, every period; the
//!   rate limit; a hold), a change of thrust, or an event; for [`EXCITED_STEPS`] physics
//!   steps after that its transient is integrated with `h |s| / n <= FAST_MODE_STEP`
//!   (= 1, where RK4 follows `exp(s t)` to 2 % per step and the transient to 0.7 % of
//!   its amplitude; the former rule asked only for stability and integrated it at
//!   1.3-1.9, 10-25 % off per step). By then the transient has decayed by
//!   `exp(-2 h |s|)` (below 1e-3), and the quiet mode, which only follows the slow
//!   motion, is integrated at `h |s| / n <= QUIET_MODE_STEP` (= 2, stable). At 1 kHz and
//!   the default gains: `n = 4` then 2 (bare arms), 1 with a table on link 3. See
//!   [`FAST_MODE_STEP`], [`PlantSim::integration_substeps`] and
//!   [`PlantSim::quiet_integration_substeps`].
//! - [`PlantSim::step_observed`] shows the state after every physics step
//!   ([`PhysicsStep`]: the ground truth at the physics rate, with each thruster's
//!   impulse over the step, which is exactly what it added to the momentum).
//!
//! # Actuators
//!
//! - **Joint servos** (an 8-axis motion board, position-velocity mode): each period's
//!   command `(q_set, qd_ff)` defines a target that moves on at `qd_ff` through the
//!   period, `q_target(t) = q_set + qd_ff (t - t_cmd)`. The servo's reference `q_ref`
//!   follows the target at no more than `max_rate` (updated every physics step; linear
//!   within it, with rate `qd_ref`), and the torque is
//!   `clamp(kp (q_ref - q) + kd (qd_ref - qd), +-max_torque)`, evaluated at every RK4
//!   stage. Without rate limiting `q_ref = q_set + qd_ff (t - t_cmd)` and
//!   `qd_ref = qd_ff`. `hold = 1` holds the joints where they were when the hold began
//!   (the reference is reset there, bumpless). A command with a non-finite setpoint is
//!   ignored (the previous target goes on) and counted in [`PlantSim::rejected`].
//! - **Valves**: valve `k` is commanded open at the period start for `on_ns[k]` (at most
//!   the period; a valve open to the end of one period and from the start of the next is
//!   not closed in between). The thrust starts `valve_open_ms` after an open command and
//!   stops `valve_close_ms` after the close command (a pulse shorter than the difference
//!   gives nothing), so a single pulse gives `max_thrust (on + close - open)`. Each
//!   nozzle pushes `max_thrust` along `QuadThruster::nozzle_directions()` while open, at
//!   its thruster's point, fixed in F0; a physics step applies the time average over the
//!   step (exact impulse for the step). `Truth.thrust` is the period's average force per
//!   thruster in F.
//! - **Deviations** (`[plant.deviation]`): the emulated facility may differ from the
//!   scenario's model the controllers use: every unit's mass and inertia scaled, each
//!   nozzle's thrust scaled, valve delays longer or shorter than `[hardware]` says.
//! - **Prismatic joints**: command 0 up, 1 down; the end-effector moves over
//!   `prismatic_s`; `EncoderFrame.prismatic` is 1 only when fully down.
//! - **Grippers**: command 0 open, 1 closed; the reported state follows the command
//!   [`GRIPPER_DELAY_S`] later. The latch logic below uses the commanded state.
//!
//! # Environment
//!
//! - **Air-bearing drag** `drag` (1/s): every body feels `-drag m v` at its centre of mass
//!   and the moment `-drag I omega`, so a free body's velocity field decays as
//!   `exp(-drag t)`; on the robot this is exactly `-drag g_dot` in the accelerations.
//! - **Granite tilt** `tilt_deg = [about x, about y]`: a constant force `m a` on every
//!   body at its centre of mass, `a = g (sin(tilt_y), -sin(tilt_x))` (the surface turned
//!   by `tilt_x` about +X rises towards +Y, so things slide towards -Y).
//!
//! # Latch, pickup, release, join
//!
//! For arm `j` whose prismatic joint is fully down and which is not latched:
//! (a) gripper commanded open and holding nothing, its gripper frame within
//! `latch_tolerance` and `latch_angle_deg` of the grasp frame of a workpiece resting in a
//! slot (table pose o slot pose o grasp), or (b) holding parts, one of whose frames is
//! within tolerance of a free slot frame of a table: **capture**. A table already latched
//! by the other arm cannot be captured (the chain would close a loop).
//!
//! Capture, in three parts:
//! 1. *Centering*: the latch's cone moves the table (kinematically, a few mm at most) so
//!    the grasp frame lies exactly on the gripper frame (a) or the slot frame exactly on
//!    the part's frame (b). Its centre-of-mass velocity and rate are kept.
//! 2. *Plastic impact*: with the latch rigid, the system is the robot with the table
//!    lumped into link 3 of arm `j`, coordinates `g` and rates `g_dot+`; before, it was the
//!    robot (rates `g_dot-`) and the free table (centre-of-mass momentum `p_t = m_t v_t`,
//!    angular momentum `h_t = I_t omega_t`). The latch's impulse is internal and the
//!    servos' torques are finite, so the joints are free during the impulse: the impulse
//!    is orthogonal to the constrained velocity space `u = S g_dot` (`S = [I; J_3]`,
//!    `J_3` the 3x9 Jacobian of the table's centre of mass and angle as a point of
//!    link 3), and the generalized momentum projected on it is conserved:
//!    `M'(g) g_dot+ = M(g) g_dot- + J_3(c_t-)^T (p_t, h_t)`, where `M' = M + J_3^T M_t
//!    J_3` is the mass matrix with the table in link 3 and `c_t-` the table's centre of
//!    mass before the centering. Rows 0-2 of a generalized momentum are the total linear
//!    momentum and the angular momentum about the base origin, so both are conserved
//!    exactly, the centering included; the kinetic energy cannot increase (it is the
//!    `M`-orthogonal projection of the velocity; the centering's effect is of the order
//!    of the offset over the arm's reach times the relative motion). Joint rows: the
//!    momenta about each joint of what lies beyond it, as before the impact.
//! 3. *Rigid joint*: the table (with its workpieces) is part of link 3 until the latch
//!    ends; its pose follows the link. `EncoderFrame.latched` has the arm's bit.
//!
//! While latched by (a) with the gripper commanded closed and the prismatic commanded
//! up: **pickup**, the workpiece moves to the gripper (its pose in link 3 exactly
//! `gripper o grasp^-1`) and the latch ends. While latched by (b) with the gripper
//! commanded open and the prismatic commanded up: **release**, the part (and every part
//! joined to it) moves to the slot (exactly on the slot pose) and the latch ends. Any
//! other lift (the prismatic commanded up while latched) **unlatches** and leaves the
//! parts where they were. The table leaves with the velocity it has; no body's velocity
//! changes.
//!
//! When a gripper is commanded open while holding parts (and not latched on a slot), and
//! a feature of one of them lies within the latch tolerance of a feature of a part the
//! OTHER gripper holds: **join**. The part snaps to coincidence and its composite becomes
//! part of the other arm's link-3 load, with the same momentum-conserving projection as
//! a capture (the composite's momentum re-attached to the other link 3: if the two links
//! move alike, as at rest, nothing changes). Any other opening leaves the part held (the
//! jaws keep it) and records a [`PlantEventKind::GripperFault`].
//!
//! # Files
//!
//! This file holds [`PlantSim`], its construction, [`PlantSim::step`] and the physics
//! step; `actuators.rs` the valves, servos, prismatic joints and grippers; `latch.rs`
//! the latches and the events; `frames.rs` the sensor frames, the truth and the
//! accessors.

mod actuators;
mod frames;
mod latch;
mod observe;

pub use actuators::{EXCITED_STEPS, FAST_MODE_STEP, QUIET_MODE_STEP};
pub use latch::{EventBodies, Latch, LatchTarget, PlantEvent, PlantEventKind};
pub use observe::PhysicsStep;

use float_shared::geom::{rotate, Pose, Twist};
use float_shared::kinematics::{body_frames, RobotInertia, NB, NJ};
use float_shared::model::{ArmId, MassProps, Model, TableId};
use float_shared::rig::{Deviation, HardwareConfig, PlantConfig, RigConfig};
use float_shared::scenario::Scenario;
use float_shared::wire::{ServoCommand, ValveCommand, MAX_BODIES, NOZZLES};
use float_shared::world::{Owner, RobotState, TableState, World};
use glam::DVec2;

use crate::dynamics::{
    forward_dynamics, robot_momentum, Axes, DynError, ExternalForce, Momentum, MomentumForm,
    MomentumState, RobotDynState,
};
use crate::sensors::{NoiseRng, PsdSensor};
use actuators::{Servos, Valve};

/// Standard gravity (m/s^2), for the granite tilt.
pub const GRAVITY: f64 = 9.80665;
/// Time from a gripper command to the reported state (s).
pub const GRIPPER_DELAY_S: f64 = 0.1;
/// Most workpieces the plant carries: what [`Truth`](float_shared::wire::Truth) has room
/// for.
pub const MAX_WORKPIECES: usize = MAX_BODIES - NB - 2;
/// Most RK4 steps per physics step (servo gains needing more are integrated with this
/// many, which may be unstable: lower `kd` or raise `physics_rate_hz`).
pub const MAX_INTEGRATION_SUBSTEPS: usize = 64;

/// Why the simulation cannot be built or advanced.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The rig configuration's rates or plant section have problems (every
    /// `path: message`, one per line).
    #[error("rig configuration: {0}")]
    Rig(String),
    /// The scenario or the starting world cannot be simulated.
    #[error("scenario: {0}")]
    Scenario(String),
    /// The dynamics failed (a non-finite state or a degenerate mass matrix); the state
    /// is the one at the start of the failing physics step.
    #[error("dynamics at t = {t:.4} s: {source}")]
    Dynamics {
        /// Simulated time of the failing physics step (s).
        t: f64,
        /// What failed.
        source: DynError,
    },
}
/// The simulation of the whole facility. See the [module documentation](self).
#[derive(Debug, Clone)]
pub struct PlantSim {
    model: Model,
    cfg: PlantConfig,
    /// The facility's facts it emulates (valve delays, encoder counts, prismatic time).
    hw: HardwareConfig,
    /// Physics step (s).
    h: f64,
    substeps: usize,
    period_ns: u64,
    tick: u64,
    robot: RobotDynState,
    /// The robot's total momentum (its lumped loads included): the state the base rates
    /// follow from (see "State and integration").
    mom: Momentum,
    /// Tables, holders (canonical) and a copy of the robot state (synced every step).
    world: World,
    bare: RobotInertia,
    /// The robot's bodies with held parts and latched tables lumped into link 3.
    ri: RobotInertia,
    /// Table systems (table and the parts in its slots) in their table frames.
    table_mp: [MassProps; 2],
    latch: [Option<Latch>; 2],
    valves: [Valve; NOZZLES],
    servo: Servos,
    /// Commanded down, per arm.
    prismatic_cmd: [bool; 2],
    /// 0 up .. 1 fully down.
    prismatic_pos: [f64; 2],
    /// Commanded closed, per arm.
    grip_cmd: [bool; 2],
    /// Reported closed, per arm.
    grip_state: [bool; 2],
    /// Physics steps until the reported state follows the command.
    grip_pending: [u32; 2],
    grip_steps: u32,
    /// RK4 steps per physics step while the fast servo mode carries a transient, and
    /// while it is quiet.
    n_int: usize,
    n_quiet: usize,
    n_int_min: usize,
    n_int_stale: bool,
    /// Physics steps still to be integrated with `n_int` (after a disturbance).
    excited: u32,
    /// Each thruster's force in F0 over the last physics step (a change disturbs the
    /// fast mode).
    last_thrust: [DVec2; 2],
    thrust: [[f64; 2]; 2],
    /// Seconds each valve was open over the last tick.
    nozzle_open_s: [f64; NOZZLES],
    accel_tilt: DVec2,
    faults: Vec<float_shared::rig::Fault>,
    psd: PsdSensor,
    rng: NoiseRng,
    events: Vec<PlantEvent>,
    event_bodies: Vec<EventBodies>,
    rejected: u64,
}

/// The problems of the rig's rates and plant section, and of a world that the model's
/// workpieces do not fit.
fn check_rig_and_world(rig: &RigConfig, model: &Model, world: &World) -> Result<(), SimError> {
    // Only what the plant uses: the rates and the plant section.
    let problems: Vec<String> = rig
        .validate()
        .into_iter()
        .filter(|p| {
            p.starts_with("plant.")
                || p.starts_with("control_rate_hz")
                || p.starts_with("physics_rate_hz")
        })
        .collect();
    if !problems.is_empty() {
        return Err(SimError::Rig(problems.join("\n")));
    }
    if model.workpieces.len() > MAX_WORKPIECES {
        return Err(SimError::Scenario(format!(
            "{} workpieces: the plant's truth has room for {MAX_WORKPIECES}",
            model.workpieces.len()
        )));
    }
    if world.holders.len() != model.workpieces.len() {
        return Err(SimError::Scenario(format!(
            "the world places {} workpieces, the model has {}",
            world.holders.len(),
            model.workpieces.len()
        )));
    }
    Ok(())
}

/// The facility as emulated: the scenario's model with the masses and inertias of
/// `[plant.deviation]` (the controllers keep the scenario's).
fn deviated(model: &Model, dev: &Deviation) -> Model {
    let mut m = model.clone();
    let (ms, is) = (&dev.mass_scale, &dev.inertia_scale);
    let r = &mut m.robot;
    r.base.mass *= ms.robot;
    r.base.inertia *= is.robot;
    for link in r.arm_a.links.iter_mut().chain(r.arm_b.links.iter_mut()) {
        link.mass *= ms.robot;
        link.inertia *= is.robot;
    }
    for (t, (sm, si)) in m.tables.iter_mut().zip([(ms.ms, is.ms), (ms.as_, is.as_)]) {
        t.mass *= sm;
        t.inertia *= si;
    }
    for w in &mut m.workpieces {
        w.mass *= ms.workpieces;
        w.inertia *= is.workpieces;
    }
    m
}

/// `phi1 = (1 - e^{-d t}) / d` and `phi2 = (t - phi1) / d`, with their limits at `d = 0`.
fn drag_factors(d: f64, t: f64) -> (f64, f64) {
    let x = d * t;
    if x.abs() < 1e-4 {
        let phi1 = t * (1.0 - x / 2.0 + x * x / 6.0 - x * x * x / 24.0);
        let phi2 = t * t * (0.5 - x / 6.0 + x * x / 24.0);
        (phi1, phi2)
    } else {
        let phi1 = -(-x).exp_m1() / d;
        (phi1, (t - phi1) / d)
    }
}

impl PlantSim {
    /// The plant at the scenario's initial state: every workpiece in its slot, grippers
    /// open, prismatic joints up, the servos holding the initial posture until the first
    /// command. The sensor noise is seeded with `rig.seed`.
    pub fn new(scenario: &Scenario, rig: &RigConfig) -> Result<Self, SimError> {
        Self::with_world(scenario, rig, World::initial(scenario))
    }

    /// The plant starting from any state of the facility (a planned instant, a test set-up).
    /// A docking in `world.dock` becomes a latch of its arm (prismatic down); grippers
    /// holding a part start closed.
    pub fn with_world(
        scenario: &Scenario,
        rig: &RigConfig,
        world: World,
    ) -> Result<Self, SimError> {
        check_rig_and_world(rig, &scenario.model, &world)?;
        let model = deviated(&scenario.model, &rig.plant.deviation);
        let h = 1.0 / rig.physics_rate_hz;
        let p = &rig.plant;
        let [tx, ty] = p.tilt_deg;
        let r = &world.robot;
        let robot = RobotDynState {
            base: r.base,
            base_vel: [r.twist.v.x, r.twist.v.y, r.twist.omega],
            q: r.q,
            qd: r.qd,
        };
        let g = &model.granite;
        let psd = PsdSensor::new(&p.psd, (g.min + g.max) * 0.5);
        let servo = Servos::new(&p.servo, robot.q);
        let mut sim = PlantSim {
            bare: RobotInertia::bare(&model.robot),
            ri: RobotInertia::bare(&model.robot),
            table_mp: [MassProps::default(); 2],
            model,
            cfg: p.clone(),
            hw: rig.hardware.clone(),
            h,
            substeps: rig.substeps(),
            period_ns: rig.period_ns(),
            tick: 0,
            robot,
            mom: Momentum::ZERO,
            world,
            latch: [None; 2],
            valves: [Valve::CLOSED; NOZZLES],
            servo,
            prismatic_cmd: [false; 2],
            prismatic_pos: [0.0; 2],
            grip_cmd: [false; 2],
            grip_state: [false; 2],
            grip_pending: [0; 2],
            grip_steps: ((GRIPPER_DELAY_S / h).round() as u32).max(1),
            n_int: 1,
            n_quiet: 1,
            n_int_min: 1,
            n_int_stale: true,
            excited: EXCITED_STEPS,
            last_thrust: [DVec2::ZERO; 2],
            thrust: [[0.0; 2]; 2],
            nozzle_open_s: [0.0; NOZZLES],
            faults: rig.faults.clone(),
            accel_tilt: GRAVITY * DVec2::new(ty.to_radians().sin(), -tx.to_radians().sin()),
            psd,
            rng: NoiseRng::new(rig.seed),
            events: Vec::with_capacity(64),
            event_bodies: Vec::with_capacity(64),
            rejected: 0,
        };
        for arm in ArmId::BOTH {
            let holds = sim.held_part(arm).is_some();
            sim.grip_cmd[arm.index()] = holds;
            sim.grip_state[arm.index()] = holds;
        }
        sim.latch_from_dock();
        sim.refresh_mass_props();
        sim.sync();
        forward_dynamics(&sim.model.robot, &sim.ri, &sim.robot, &[0.0; NJ], &[])
            .map_err(|e| SimError::Scenario(format!("the robot cannot be simulated: {e}")))?;
        for t in TableId::BOTH {
            let mp = sim.table_mp[t.index()];
            if !(mp.mass > 0.0 && mp.inertia > 0.0) {
                return Err(SimError::Scenario(format!(
                    "the {} table needs a positive mass and inertia",
                    t.system_name()
                )));
            }
        }
        (sim.n_int, sim.n_quiet) = sim.servo_substeps();
        sim.n_int_stale = false;
        Ok(sim)
    }

    /// Integrates one control period: `substeps` physics steps of `1 / physics_rate_hz`
    /// with the valve timings and servo, prismatic and gripper commands of this period.
    /// Then the tick counter advances by one. On error the state is the one at the start
    /// of the failing physics step.
    pub fn step(&mut self, valves: &ValveCommand, servos: &ServoCommand) -> Result<(), SimError> {
        self.step_observed(valves, servos, |_| {})
    }

    /// [`step`](Self::step), calling `observe` after every physics step (after its
    /// events) with the state then: the ground truth at the physics rate. The observer
    /// sees the simulation read-only; nothing is computed for it unless it asks (a
    /// no-op observer costs nothing). See [`PhysicsStep`].
    pub fn step_observed<F>(
        &mut self,
        valves: &ValveCommand,
        servos: &ServoCommand,
        mut observe: F,
    ) -> Result<(), SimError>
    where
        F: FnMut(&PhysicsStep<'_>),
    {
        let t0 = self.time();
        let period = self.period_s();
        self.apply_servo_command(servos, t0);
        self.apply_tool_commands(servos, t0);
        self.apply_valve_command(valves, t0, period);
        // The fast mode depends on the posture: its substeps are chosen every period. A
        // join at the period start (an event) disturbs it.
        if self.n_int_stale {
            self.excited = EXCITED_STEPS;
        }
        (self.n_int, self.n_quiet) = self.servo_substeps();
        self.n_int_stale = false;
        let mut impulse = [DVec2::ZERO; 2];
        for n in 0..self.substeps {
            let ta = t0 + n as f64 * self.h;
            let tb = t0 + (n + 1) as f64 * self.h;
            let thrust = self.physics_step(ta, tb)?;
            for k in 0..2 {
                impulse[k] += thrust[k].linear;
            }
            observe(&PhysicsStep::new(self, n, tb, tb - ta, thrust));
            if self.n_int_stale {
                // An event changed the inertia or the rates: a disturbance.
                (self.n_int, self.n_quiet) = self.servo_substeps();
                self.n_int_stale = false;
                self.excited = EXCITED_STEPS;
            }
        }
        for (out, i) in self.thrust.iter_mut().zip(impulse) {
            let f = i / period;
            *out = [f.x, f.y];
        }
        for (o, v) in self.nozzle_open_s.iter_mut().zip(&self.valves) {
            *o = v.open_time(t0, t0 + period);
        }
        self.tick += 1;
        Ok(())
    }

    /// One physics step from `ta` to `tb`; returns each thruster's impulse over it (in F,
    /// and its moment about the origin of F), exactly what it added to the momentum.
    fn physics_step(&mut self, ta: f64, tb: f64) -> Result<[Momentum; 2], SimError> {
        let h = tb - ta;
        let robot_model = &self.model.robot;
        let mut ext = [ExternalForce::default(); 2 + NB];
        let mut n_ext = 0;
        let mut thruster_at = [None; 2];
        let f0 = self.thruster_forces(ta, tb);
        for (k, th) in robot_model.thrusters().iter().enumerate() {
            if f0[k] != DVec2::ZERO {
                ext[n_ext] = ExternalForce::base_fixed(th.position, f0[k]);
                thruster_at[k] = Some(n_ext);
                n_ext += 1;
            }
        }
        if self.accel_tilt != DVec2::ZERO {
            for b in 0..NB {
                let mp = &self.ri.bodies[b];
                ext[n_ext] =
                    ExternalForce::on_body(b, mp.com, self.accel_tilt * mp.mass, Axes::World);
                n_ext += 1;
            }
        }
        let kink = self.servo.advance(tb, h);
        if kink || f0 != self.last_thrust {
            self.excited = EXCITED_STEPS;
        }
        self.last_thrust = f0;
        let n = if self.excited > 0 {
            self.excited -= 1;
            self.n_int
        } else {
            self.n_quiet
        };
        let servo = &self.servo;
        let form = MomentumForm {
            robot: robot_model,
            inertia: &self.ri,
            ext: &ext[..n_ext],
            damping: self.cfg.drag,
        };
        let start = MomentumState {
            robot: self.robot,
            momentum: self.mom,
        };
        let mut imp = [Momentum::ZERO; 2 + NB];
        let end = form
            .rk4(&start, 0.0, h, n, &mut imp[..n_ext], |tau, st| {
                servo.torque(tau, st)
            })
            .map_err(|e| SimError::Dynamics { t: ta, source: e })?;
        self.robot = end.robot;
        self.mom = end.momentum;
        let thrust = thruster_at.map(|i| i.map_or(Momentum::ZERO, |i| imp[i]));
        self.integrate_tables(h);
        self.advance_tools(h);
        self.sync();
        self.latch_logic(tb);
        Ok(thrust)
    }

    /// Free tables: closed-form motion under the tilt force and the drag.
    fn integrate_tables(&mut self, h: f64) {
        let d = self.cfg.drag;
        let (phi1, phi2) = drag_factors(d, h);
        let decay = (-d * h).exp();
        let a = self.accel_tilt;
        for t in TableId::BOTH {
            if self.latched_table(t).is_some() {
                continue;
            }
            let mp = self.table_mp[t.index()];
            let ts = &mut self.world.tables[t.index()];
            let c = ts.pose.transform(mp.com);
            let v = ts.twist.velocity_at(c - ts.pose.p);
            let om = ts.twist.omega;
            let c1 = c + v * phi1 + a * phi2;
            let v1 = v * decay + a * phi1;
            let th1 = ts.pose.theta + om * phi1;
            let om1 = om * decay;
            let p1 = c1 - rotate(th1, mp.com);
            ts.pose = Pose { p: p1, theta: th1 };
            ts.twist = Twist { v: v1, omega: om1 }.shifted(p1 - c1);
        }
    }

    /// Recomputes the lumped robot inertia and the table systems from the holders and
    /// latches.
    fn refresh_mass_props(&mut self) {
        let m = &self.model;
        let mut ri = self.bare;
        let mut tmp = [m.tables[0].mass_props(), m.tables[1].mass_props()];
        for (i, wm) in m.workpieces.iter().enumerate() {
            let rel = self.world.pose_in_owner(i);
            let props = wm.mass_props().transformed(&rel);
            match self.world.owner(i) {
                Owner::Robot(arm) => {
                    let b = 3 + 3 * arm.index();
                    ri.bodies[b] = ri.bodies[b].combine(&props);
                }
                Owner::Table(t) => tmp[t.index()] = tmp[t.index()].combine(&props),
            }
        }
        for arm in ArmId::BOTH {
            if let Some(l) = self.latch[arm.index()] {
                let b = 3 + 3 * arm.index();
                ri.bodies[b] = ri.bodies[b].combine(&tmp[l.table.index()].transformed(&l.rel));
            }
        }
        self.ri = ri;
        self.table_mp = tmp;
        self.n_int_stale = true;
        self.resync_momentum();
    }

    /// The robot's momentum from its state: after anything that changed its inertia or
    /// its rates impulsively (an event), never in between.
    fn resync_momentum(&mut self) {
        self.mom = robot_momentum(&self.model.robot, &self.ri, &self.robot);
    }

    /// Updates the world's robot copy and the latched tables' poses and twists.
    fn sync(&mut self) {
        let s = &self.robot;
        self.world.robot = RobotState {
            base: s.base,
            twist: s.base_twist(),
            q: s.q,
            qd: s.qd,
        };
        if self.latch.iter().all(Option::is_none) {
            return;
        }
        let frames = body_frames(&self.model.robot, &s.base, &s.base_twist(), &s.q, &s.qd);
        for arm in ArmId::BOTH {
            if let Some(l) = self.latch[arm.index()] {
                let (lp, lt) = frames[3 + 3 * arm.index()];
                let pose = lp.compose(&l.rel);
                self.world.tables[l.table.index()] = TableState {
                    pose,
                    twist: lt.shifted(pose.p - lp.p),
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drag_factors_are_continuous_at_zero() {
        let t = 1e-3;
        let (a0, b0) = drag_factors(0.0, t);
        assert_eq!((a0, b0), (t, 0.5 * t * t));
        // Reference: the full series phi_k = t^k sum_n (-x)^n / (n + k)!.
        let series = |x: f64, k: i32| {
            let mut term = 1.0 / (1..=k).map(f64::from).product::<f64>();
            let mut sum = 0.0;
            for n in 0..30 {
                sum += term;
                term *= -x / f64::from(n + k + 1);
            }
            sum * t.powi(k)
        };
        for d in [1e-3, 0.05, 0.09, 0.11, 2.0, 50.0] {
            let (a, b) = drag_factors(d, t);
            let (a_ref, b_ref) = (series(d * t, 1), series(d * t, 2));
            assert!((a - a_ref).abs() <= 1e-14 * a_ref, "{d}: {a} vs {a_ref}");
            assert!((b - b_ref).abs() <= 1e-9 * b_ref, "{d}: {b} vs {b_ref}");
        }
    }
}
