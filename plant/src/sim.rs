//! The plant emulator's simulation: the robot, the two tables and the workpieces on the
//! granite, driven by valve timings and servo commands, seen through emulated sensors.
//! A pure library (no IPC): the plant process wraps it.
//!
//! # State and integration
//!
//! - **Robot**: the 9-DOF forward dynamics of [`crate::dynamics`] (base origin, base
//!   angle, six joints), RK4. Parts held by a gripper, and a table latched to it, are
//!   lumped into that arm's link 3 (parallel-axis sums, as
//!   `float_shared::world::World::robot_inertia` does for parts), which keeps the tree
//!   dynamics exact: a docked table is just a heavier link 3.
//! - **Free tables**: rigid bodies of 3 DOF whose mass properties include the workpieces
//!   in their slots; their motion under the uniform tilt force and the drag is integrated
//!   in closed form.
//! - One control period ([`PlantSim::step`]) is `rig.substeps()` physics steps of
//!   `h = 1 / physics_rate_hz`. Each physics step is integrated with `n` RK4 steps of
//!   `h / n`, `n >= 1` chosen each period so that the stiffest servo mode stays well
//!   inside RK4's stability region (`|h s| <= 2` for its roots `s`, see
//!   [`PlantSim::integration_substeps`]). With the default gains and bare arms the fastest
//!   root is 3000-4500 1/s (the 0.5 kg link 3 on `kd = 4`): `n = 2` or 3 at 1 kHz; with a
//!   table on link 3, `n = 1`.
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

use float_shared::geom::{cross, rotate, wrap_angle, Pose, Twist};
use float_shared::kinematics::{body_frames, link_frames, RobotInertia, NB, NJ};
use float_shared::model::{ArmId, MassProps, Model, TableId};
use float_shared::rig::{FaultKind, PlantConfig, RigConfig};
use float_shared::scenario::Scenario;
use float_shared::wire::{
    event_kind, EncoderFrame, PsdFrame, ServoCommand, Stamp, Truth, TruthBody, ValveCommand,
    MAX_BODIES, MAX_BULBS, NOZZLES,
};
use float_shared::world::{Dock, Holder, Owner, RobotState, TableState, World};
use glam::DVec2;
use nalgebra::{Cholesky, SMatrix};

use crate::dynamics::{
    forward_dynamics, mass_matrix, rk4_step_damped, Axes, DynError, ExternalForce, GenVector,
    RobotDynState, NDOF,
};
use crate::sensors::{encoder_counts, NoiseRng, PsdSensor};

/// Standard gravity (m/s^2), for the granite tilt.
pub const GRAVITY: f64 = 9.80665;
/// Time from a gripper command to the reported state (s).
pub const GRIPPER_DELAY_S: f64 = 0.1;
/// Most workpieces the plant carries: what [`Truth`] has room for.
pub const MAX_WORKPIECES: usize = MAX_BODIES - NB - 2;
/// Most RK4 steps per physics step (servo gains needing more are integrated with this
/// many, which may be unstable: lower `kd` or raise `physics_rate_hz`).
pub const MAX_INTEGRATION_SUBSTEPS: usize = 64;
/// Pending thrust intervals kept per valve (the delays span at most a few periods).
const VALVE_INTERVALS: usize = 16;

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

/// What a latch holds on to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LatchTarget {
    /// (a) A workpiece resting in a table slot, to pick up.
    Part(usize),
    /// (b) A free slot of the table, under a held part, to release onto.
    Slot {
        /// The held part whose frame met the slot.
        part: usize,
        /// Slot index on the table.
        slot: usize,
    },
}

/// A latch in force: the table is part of link 3 of the arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latch {
    /// The table latched.
    pub table: TableId,
    /// What was captured.
    pub target: LatchTarget,
    /// The table frame in the link-3 frame (constant while latched).
    pub rel: Pose,
}

/// What happened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlantEventKind {
    /// A latch captured: (a) `slot = None`, the workpiece `part` to pick; (b) the held
    /// `part` on the free `slot`.
    Capture {
        /// The arm.
        arm: ArmId,
        /// The table.
        table: TableId,
        /// The workpiece at the contact.
        part: usize,
        /// The slot, for a release latch.
        slot: Option<usize>,
        /// How far the centering moved the table at the contact (m).
        offset: f64,
        /// How far it turned the table (rad, signed).
        offset_angle: f64,
        /// Kinetic energy of all bodies before the impact (J).
        ke_before: f64,
        /// Kinetic energy of all bodies after it (J).
        ke_after: f64,
    },
    /// The workpiece moved from the table to the gripper; the latch ended.
    Pickup {
        /// The arm.
        arm: ArmId,
        /// The table it came from.
        table: TableId,
        /// The workpiece.
        part: usize,
    },
    /// The part (and what is joined to it) moved to the slot; the latch ended.
    Release {
        /// The arm.
        arm: ArmId,
        /// The table.
        table: TableId,
        /// The part placed on the slot.
        part: usize,
        /// The slot.
        slot: usize,
    },
    /// The prismatic joint lifted without a pickup or release: the latch ended, nothing
    /// changed hands.
    Unlatch {
        /// The arm.
        arm: ArmId,
        /// The table.
        table: TableId,
    },
    /// `part` (held by `arm`, which let go) joined `to`, held by the other arm.
    Join {
        /// The gripper that opened.
        arm: ArmId,
        /// The part whose feature met.
        part: usize,
        /// The part it joined.
        to: usize,
        /// Kinetic energy before (J).
        ke_before: f64,
        /// Kinetic energy after (J).
        ke_after: f64,
    },
    /// A gripper was opened holding `part` with nothing to join or release onto: the
    /// jaws keep the part.
    GripperFault {
        /// The arm.
        arm: ArmId,
        /// The part still held.
        part: usize,
    },
}

/// An event of the plant, at the physics step it happened in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantEvent {
    /// The tick (control period) it happened in: the tick counter before the step.
    pub tick: u64,
    /// Simulated time (s).
    pub t: f64,
    /// What happened.
    pub kind: PlantEventKind,
}

/// All bodies just before and just after an event (as in [`Truth::bodies`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EventBodies {
    /// Bodies before the event.
    pub before: [TruthBody; MAX_BODIES],
    /// Bodies after it.
    pub after: [TruthBody; MAX_BODIES],
    /// Number of bodies used.
    pub n: usize,
}

impl PlantEvent {
    /// The wire code of the event ([`event_kind`]); `None` for unlatch and faults.
    pub fn code(&self) -> Option<u8> {
        match self.kind {
            PlantEventKind::Capture { .. } => Some(event_kind::DOCK),
            PlantEventKind::Pickup { .. } => Some(event_kind::PICKUP),
            PlantEventKind::Release { .. } => Some(event_kind::RELEASE),
            PlantEventKind::Join { .. } => Some(event_kind::JOIN),
            PlantEventKind::Unlatch { .. } | PlantEventKind::GripperFault { .. } => None,
        }
    }
}

/// One solenoid valve: the thrust intervals still to come, in time order.
#[derive(Debug, Clone, Copy)]
struct Valve {
    /// `(start, end)` of each thrust interval (s); `end = inf` while the close has not
    /// been commanded. Starts and ends are both non-decreasing.
    iv: [(f64, f64); VALVE_INTERVALS],
    len: usize,
    /// The command at the end of the last period was "open".
    cmd_open: bool,
}

impl Valve {
    const CLOSED: Valve = Valve {
        iv: [(0.0, 0.0); VALVE_INTERVALS],
        len: 0,
        cmd_open: false,
    };

    /// Applies one period's command: open from `t0` for `on` (s, `0..=period`).
    fn command(&mut self, t0: f64, on: f64, period: f64, d_open: f64, d_close: f64) {
        // Intervals that ended cannot act any more (ends are sorted).
        let dead = self.iv[..self.len].iter().take_while(|i| i.1 <= t0).count();
        if dead > 0 {
            self.iv.copy_within(dead..self.len, 0);
            self.len -= dead;
        }
        if on > 0.0 {
            if !self.cmd_open {
                if self.len == VALVE_INTERVALS {
                    // Absurd delays: merge the two oldest (may overstate their gap).
                    self.iv[1].0 = self.iv[0].0;
                    self.iv.copy_within(1..self.len, 0);
                    self.len -= 1;
                }
                self.iv[self.len] = (t0 + d_open, f64::INFINITY);
                self.len += 1;
            }
            if on < period {
                self.close(t0 + on + d_close);
            } else {
                self.cmd_open = true;
            }
        } else if self.cmd_open {
            self.close(t0 + d_close);
        }
    }

    fn close(&mut self, end: f64) {
        if self.len > 0 && self.iv[self.len - 1].1 == f64::INFINITY {
            self.iv[self.len - 1].1 = end;
        }
        self.cmd_open = false;
    }

    /// Time the valve is open within `[a, b]` (s): the measure of the union of the
    /// intervals (sorted starts and ends: a sweep).
    fn open_time(&self, a: f64, b: f64) -> f64 {
        let mut cursor = a;
        let mut total = 0.0;
        for &(s, e) in &self.iv[..self.len] {
            if s >= b {
                break;
            }
            let lo = s.max(cursor);
            let hi = e.min(b);
            if hi > lo {
                total += hi - lo;
                cursor = hi;
            }
        }
        total
    }
}

/// The motion board's joint servos.
#[derive(Debug, Clone, Copy)]
struct Servos {
    kp: f64,
    kd: f64,
    max_torque: f64,
    max_rate: f64,
    /// The target: `q_target(t) = target + rate (t - t_cmd)`.
    target: [f64; NJ],
    rate: [f64; NJ],
    t_cmd: f64,
    /// Holding at `target` (rate 0) since the hold began.
    holding: bool,
    /// The reference at the end of the current physics step.
    q_ref: [f64; NJ],
    /// The reference at the start of the current physics step, and its rate in it.
    q_ref0: [f64; NJ],
    qd_ref: [f64; NJ],
}

impl Servos {
    /// The torque at `tau` seconds into the current physics step.
    #[inline]
    fn torque(&self, tau: f64, s: &RobotDynState) -> [f64; NJ] {
        std::array::from_fn(|j| {
            let qr = self.q_ref0[j] + self.qd_ref[j] * tau;
            let t = self.kp * (qr - s.q[j]) + self.kd * (self.qd_ref[j] - s.qd[j]);
            t.clamp(-self.max_torque, self.max_torque)
        })
    }

    /// Moves the reference on to time `tb`, a physics step `h` after the last.
    fn advance(&mut self, tb: f64, h: f64) {
        let lim = self.max_rate * h;
        for j in 0..NJ {
            let goal = self.target[j] + self.rate[j] * (tb - self.t_cmd);
            let d = (goal - self.q_ref[j]).clamp(-lim, lim);
            self.q_ref0[j] = self.q_ref[j];
            self.qd_ref[j] = d / h;
            self.q_ref[j] += d;
        }
    }
}

/// The simulation of the whole facility. See the [module documentation](self).
#[derive(Debug, Clone)]
pub struct PlantSim {
    model: Model,
    cfg: PlantConfig,
    /// Physics step (s).
    h: f64,
    substeps: usize,
    period_ns: u64,
    tick: u64,
    robot: RobotDynState,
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
    n_int: usize,
    n_int_min: usize,
    n_int_stale: bool,
    thrust: [[f64; 2]; 2],
    /// Valve-seconds open over the last tick (sum over the nozzles).
    open_s: f64,
    accel_tilt: DVec2,
    faults: Vec<float_shared::rig::Fault>,
    psd: PsdSensor,
    rng: NoiseRng,
    events: Vec<PlantEvent>,
    event_bodies: Vec<EventBodies>,
    rejected: u64,
}

/// Joint positions in F (joint `k` is link `k+1`'s frame origin).
fn joint_points(model: &Model, s: &RobotDynState) -> [DVec2; NJ] {
    let links = link_frames(&model.robot, &s.q);
    let mut out = [DVec2::ZERO; NJ];
    for k in 0..NJ {
        out[k] = s.base.transform(links[k].p);
    }
    out
}

/// `J^T (p, h)`: the generalized momentum of a body with linear momentum `p` and angular
/// momentum `h` about its centre of mass `c`, attached to link 3 of `arm`.
fn gen_momentum_on_link3(
    base: DVec2,
    joints: &[DVec2; NJ],
    arm: ArmId,
    c: DVec2,
    p: DVec2,
    h: f64,
) -> GenVector {
    let mut g = GenVector::zeros();
    g[0] = p.x;
    g[1] = p.y;
    g[2] = cross(c - base, p) + h;
    for k in 0..3 {
        let j = 3 * arm.index() + k;
        g[3 + j] = cross(c - joints[j], p) + h;
    }
    g
}

fn rates_vec(s: &RobotDynState) -> GenVector {
    GenVector::from_column_slice(&s.rates())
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
        let model = scenario.model.clone();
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
        let servo = Servos {
            kp: p.servo.kp,
            kd: p.servo.kd,
            max_torque: p.servo.max_torque,
            max_rate: p.servo.max_rate,
            target: robot.q,
            rate: [0.0; NJ],
            t_cmd: 0.0,
            holding: false,
            q_ref: robot.q,
            q_ref0: robot.q,
            qd_ref: [0.0; NJ],
        };
        let mut sim = PlantSim {
            bare: RobotInertia::bare(&model.robot),
            ri: RobotInertia::bare(&model.robot),
            table_mp: [MassProps::default(); 2],
            model,
            cfg: p.clone(),
            h,
            substeps: rig.substeps(),
            period_ns: rig.period_ns(),
            tick: 0,
            robot,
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
            n_int_min: 1,
            n_int_stale: true,
            thrust: [[0.0; 2]; 2],
            open_s: 0.0,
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
        if let Some(d) = sim.world.dock {
            let link3 = sim.link3(d.arm).0;
            let target = match d.slot {
                Some(slot) => LatchTarget::Slot { part: d.part, slot },
                None => LatchTarget::Part(d.part),
            };
            sim.latch[d.arm.index()] = Some(Latch {
                table: d.table,
                target,
                rel: link3
                    .inverse()
                    .compose(&sim.world.tables[d.table.index()].pose),
            });
            sim.prismatic_cmd[d.arm.index()] = true;
            sim.prismatic_pos[d.arm.index()] = 1.0;
        }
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
        sim.n_int = sim.servo_substeps();
        sim.n_int_stale = false;
        Ok(sim)
    }

    /// Integrates one control period: `substeps` physics steps of `1 / physics_rate_hz`
    /// with the valve timings and servo, prismatic and gripper commands of this period.
    /// Then the tick counter advances by one. On error the state is the one at the start
    /// of the failing physics step.
    pub fn step(&mut self, valves: &ValveCommand, servos: &ServoCommand) -> Result<(), SimError> {
        let t0 = self.time();
        let period = self.period_s();
        self.apply_servo_command(servos, t0);
        for arm in ArmId::BOTH {
            let a = arm.index();
            self.prismatic_cmd[a] = servos.prismatic[a] != 0;
            let closed = servos.gripper[a] != 0;
            if closed != self.grip_cmd[a] {
                self.grip_cmd[a] = closed;
                self.grip_pending[a] = self.grip_steps;
                if !closed {
                    self.gripper_opened(arm, t0);
                }
            }
        }
        let (d_open, d_close) = (
            self.cfg.valve_open_ms * 1e-3,
            self.cfg.valve_close_ms * 1e-3,
        );
        for (v, &on_ns) in self.valves.iter_mut().zip(valves.on_ns.iter()) {
            let on = (on_ns as f64 * 1e-9).min(period);
            v.command(t0, on, period, d_open, d_close);
        }
        if self.n_int_stale {
            self.n_int = self.servo_substeps();
            self.n_int_stale = false;
        }
        let mut impulse = [DVec2::ZERO; 2];
        for n in 0..self.substeps {
            let ta = t0 + n as f64 * self.h;
            let tb = t0 + (n + 1) as f64 * self.h;
            let f = self.physics_step(ta, tb)?;
            for k in 0..2 {
                impulse[k] += f[k] * self.h;
            }
            if self.n_int_stale {
                self.n_int = self.servo_substeps();
                self.n_int_stale = false;
            }
        }
        for (out, i) in self.thrust.iter_mut().zip(impulse) {
            let f = i / period;
            *out = [f.x, f.y];
        }
        self.open_s = self
            .valves
            .iter()
            .map(|v| v.open_time(t0, t0 + period))
            .sum();
        self.tick += 1;
        Ok(())
    }

    /// One physics step from `ta` to `tb`; returns each thruster's average force in F.
    fn physics_step(&mut self, ta: f64, tb: f64) -> Result<[DVec2; 2], SimError> {
        let h = tb - ta;
        let robot_model = &self.model.robot;
        let mut ext = [ExternalForce::default(); 2 + NB];
        let mut n_ext = 0;
        let mut f0 = [DVec2::ZERO; 2];
        for (k, th) in robot_model.thrusters().iter().enumerate() {
            let dirs = th.nozzle_directions();
            for (i, d) in dirs.iter().enumerate() {
                let frac = self.valves[4 * k + i].open_time(ta, tb) / h;
                f0[k] += *d * (th.max_thrust * frac);
            }
            if f0[k] != DVec2::ZERO {
                ext[n_ext] = ExternalForce::base_fixed(th.position, f0[k]);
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
        self.servo.advance(tb, h);
        let th_a = self.robot.base.theta;
        let om_a = self.robot.base_vel[2];
        let hi = h / self.n_int as f64;
        let servo = &self.servo;
        let mut s = self.robot;
        for i in 0..self.n_int {
            let off = i as f64 * hi;
            s = rk4_step_damped(
                robot_model,
                &self.ri,
                &s,
                off,
                hi,
                &ext[..n_ext],
                self.cfg.drag,
                |tau, st| servo.torque(tau, st),
            )
            .map_err(|e| SimError::Dynamics { t: ta, source: e })?;
        }
        self.robot = s;
        let th_b = s.base.theta;
        // Simpson's rule for the F-frame force of a body-fixed thrust over the step, with
        // the base angle at mid-step from the cubic Hermite through both ends' angles and
        // rates (error O(h^4); the plain mean of the ends would be O(h^2)).
        let th_m = 0.5 * (th_a + th_b) + h * (om_a - s.base_vel[2]) / 8.0;
        let mut f = [DVec2::ZERO; 2];
        for k in 0..2 {
            f[k] = (rotate(th_a, f0[k]) + 4.0 * rotate(th_m, f0[k]) + rotate(th_b, f0[k])) / 6.0;
        }
        self.integrate_tables(h);
        for a in 0..2 {
            let dz = h / self.cfg.prismatic_s;
            // Travel in whole physics steps: `prismatic_s / h` steps (to 1e-9) reach the end.
            let z = self.prismatic_pos[a] + if self.prismatic_cmd[a] { dz } else { -dz };
            self.prismatic_pos[a] = if z >= 1.0 - 1e-9 {
                1.0
            } else if z <= 1e-9 {
                0.0
            } else {
                z
            };
            if self.grip_pending[a] > 0 {
                self.grip_pending[a] -= 1;
                if self.grip_pending[a] == 0 {
                    self.grip_state[a] = self.grip_cmd[a];
                }
            }
        }
        self.sync();
        self.latch_logic(tb);
        Ok(f)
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

    fn apply_servo_command(&mut self, cmd: &ServoCommand, t0: f64) {
        let sv = &mut self.servo;
        if cmd.hold != 0 {
            if !sv.holding {
                sv.holding = true;
                sv.target = self.robot.q;
                sv.q_ref = self.robot.q;
            }
            sv.rate = [0.0; NJ];
            sv.t_cmd = t0;
            return;
        }
        sv.holding = false;
        if cmd
            .q_set
            .iter()
            .chain(cmd.qd_ff.iter())
            .all(|v| v.is_finite())
        {
            sv.target = cmd.q_set;
            for j in 0..NJ {
                sv.rate[j] = cmd.qd_ff[j].clamp(-sv.max_rate, sv.max_rate);
            }
            sv.t_cmd = t0;
        } else {
            self.rejected += 1;
        }
    }

    /// RK4 steps per physics step for the stiffest servo mode at the current posture.
    ///
    /// With the base free, the joints' effective inertia is `(M^-1)_qq^-1` (the Schur
    /// complement); the servo's stiffness and damping are `kp I` and `kd I`, so each mode
    /// with eigenvalue `mu` of `(M^-1)_qq` has `s^2 + kd mu s + kp mu = 0`. The largest
    /// `mu` (power iteration) gives the fastest root; `n = ceil(h |s| / 2)`.
    fn servo_substeps(&self) -> usize {
        let m = mass_matrix(&self.model.robot, &self.ri, &self.robot);
        let Some(ch) = Cholesky::new(m) else {
            return 1;
        };
        let inv = ch.inverse();
        let b: SMatrix<f64, NJ, NJ> = inv.fixed_view::<NJ, NJ>(3, 3).into_owned();
        let mut v = SMatrix::<f64, NJ, 1>::from_element(1.0);
        let mut mu = 0.0;
        for _ in 0..40 {
            let w = b * v;
            let n = w.norm();
            if n <= 0.0 || !n.is_finite() {
                return 1;
            }
            mu = v.dot(&w) / v.dot(&v);
            v = w / n;
        }
        let mu = 1.05 * mu;
        let (a, c) = (self.servo.kd * mu, self.servo.kp * mu);
        let s = if a * a >= 4.0 * c {
            0.5 * (a + (a * a - 4.0 * c).sqrt())
        } else {
            c.sqrt()
        };
        ((self.h * s / 2.0).ceil() as usize).clamp(self.n_int_min, MAX_INTEGRATION_SUBSTEPS)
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

    fn link3(&self, arm: ArmId) -> (Pose, Twist) {
        let s = &self.robot;
        body_frames(&self.model.robot, &s.base, &s.base_twist(), &s.q, &s.qd)[3 + 3 * arm.index()]
    }

    /// The arm latched to table `t`, if any.
    fn latched_table(&self, t: TableId) -> Option<ArmId> {
        ArmId::BOTH
            .into_iter()
            .find(|a| self.latch[a.index()].is_some_and(|l| l.table == t))
    }

    /// The part the gripper of `arm` holds directly, if any.
    fn held_part(&self, arm: ArmId) -> Option<usize> {
        self.world
            .holders
            .iter()
            .position(|h| matches!(h, Holder::Gripper { arm: a, .. } if *a == arm))
    }

    fn owned_by(&self, i: usize, arm: ArmId) -> bool {
        self.world.owner(i) == Owner::Robot(arm)
    }

    fn slot_taken(&self, t: TableId, k: usize) -> bool {
        self.world
            .holders
            .iter()
            .any(|h| matches!(h, Holder::Slot { table, slot, .. } if *table == t && *slot == k))
    }

    fn within_latch(&self, a: &Pose, b: &Pose) -> Option<f64> {
        let d = (a.p - b.p).length();
        let da = wrap_angle(a.theta - b.theta).abs();
        (d <= self.cfg.latch_tolerance && da <= self.cfg.latch_angle_deg.to_radians()).then_some(d)
    }

    fn bodies(&self) -> [TruthBody; MAX_BODIES] {
        let mut b = [[0.0; 8]; MAX_BODIES];
        self.bodies_into(&mut b);
        b
    }

    fn push_event(&mut self, t: f64, kind: PlantEventKind, before: [TruthBody; MAX_BODIES]) {
        let mut after = [[0.0; 8]; MAX_BODIES];
        let n = self.bodies_into(&mut after);
        self.events.push(PlantEvent {
            tick: self.tick,
            t,
            kind,
        });
        self.event_bodies.push(EventBodies { before, after, n });
    }

    fn latch_logic(&mut self, t: f64) {
        for arm in ArmId::BOTH {
            let a = arm.index();
            match self.latch[a] {
                Some(l) if !self.prismatic_cmd[a] => match l.target {
                    LatchTarget::Part(w) if self.grip_cmd[a] => self.pickup(arm, l, w, t),
                    LatchTarget::Slot { part, slot } if !self.grip_cmd[a] => {
                        self.release(arm, l, part, slot, t)
                    }
                    _ => {
                        let before = self.bodies();
                        self.latch[a] = None;
                        self.refresh_mass_props();
                        self.push_event(
                            t,
                            PlantEventKind::Unlatch {
                                arm,
                                table: l.table,
                            },
                            before,
                        );
                    }
                },
                None if self.prismatic_pos[a] >= 1.0 => self.try_capture(arm, t),
                _ => {}
            }
        }
    }

    fn try_capture(&mut self, arm: ArmId, t: f64) {
        let m = &self.model;
        let other = ArmId::BOTH[1 - arm.index()];
        let free = |tid: TableId| self.latch[other.index()].is_none_or(|l| l.table != tid);
        let link3 = self.link3(arm).0;
        let holds = (0..m.workpieces.len()).any(|i| self.owned_by(i, arm));
        // (target, table, new table pose, distance)
        let mut best: Option<(LatchTarget, TableId, Pose, f64)> = None;
        if !holds {
            if self.grip_cmd[arm.index()] {
                return;
            }
            let g = link3.compose(&m.robot.arm(arm).gripper);
            for (w, h) in self.world.holders.iter().enumerate() {
                let Holder::Slot { table, rel, .. } = *h else {
                    continue;
                };
                if !free(table) {
                    continue;
                }
                let grasp = m.workpieces[w].grasp;
                let frame = self.world.tables[table.index()]
                    .pose
                    .compose(&rel)
                    .compose(&grasp);
                if let Some(d) = self.within_latch(&g, &frame) {
                    if best.is_none_or(|b| d < b.3) {
                        let pose = g.compose(&grasp.inverse()).compose(&rel.inverse());
                        best = Some((LatchTarget::Part(w), table, pose, d));
                    }
                }
            }
        } else {
            for p in 0..m.workpieces.len() {
                if !self.owned_by(p, arm) {
                    continue;
                }
                let pf = link3.compose(&self.world.pose_in_owner(p));
                for tid in TableId::BOTH {
                    if !free(tid) {
                        continue;
                    }
                    let tpose = self.world.tables[tid.index()].pose;
                    for (k, slot) in m.table(tid).slots.iter().enumerate() {
                        if self.slot_taken(tid, k) {
                            continue;
                        }
                        let sf = tpose.compose(&slot.pose);
                        if let Some(d) = self.within_latch(&pf, &sf) {
                            if best.is_none_or(|b| d < b.3) {
                                let pose = pf.compose(&slot.pose.inverse());
                                best = Some((LatchTarget::Slot { part: p, slot: k }, tid, pose, d));
                            }
                        }
                    }
                }
            }
        }
        if let Some((target, table, pose, d)) = best {
            self.capture(arm, table, target, pose, d, t);
        }
    }

    /// Centering, plastic impact and rigid latch (see the module documentation).
    fn capture(
        &mut self,
        arm: ArmId,
        table: TableId,
        target: LatchTarget,
        new_pose: Pose,
        offset: f64,
        t: f64,
    ) {
        let before = self.bodies();
        let ke_before = self.kinetic_energy();
        let s = self.robot;
        let mp = self.table_mp[table.index()];
        let ts = self.world.tables[table.index()];
        let c_old = ts.pose.transform(mp.com);
        let v_old = ts.twist.velocity_at(c_old - ts.pose.p);
        let joints = joint_points(&self.model, &s);
        let p_gen = mass_matrix(&self.model.robot, &self.ri, &s) * rates_vec(&s)
            + gen_momentum_on_link3(
                s.base.p,
                &joints,
                arm,
                c_old,
                v_old * mp.mass,
                mp.inertia * ts.twist.omega,
            );
        let offset_angle = wrap_angle(new_pose.theta - ts.pose.theta);
        self.world.tables[table.index()].pose = new_pose;
        let link3 = self.link3(arm).0;
        self.latch[arm.index()] = Some(Latch {
            table,
            target,
            rel: link3.inverse().compose(&new_pose),
        });
        self.refresh_mass_props();
        self.set_rates_from_momentum(&p_gen);
        self.sync();
        let (part, slot) = match target {
            LatchTarget::Part(w) => (w, None),
            LatchTarget::Slot { part, slot } => (part, Some(slot)),
        };
        let ke_after = self.kinetic_energy();
        self.push_event(
            t,
            PlantEventKind::Capture {
                arm,
                table,
                part,
                slot,
                offset,
                offset_angle,
                ke_before,
                ke_after,
            },
            before,
        );
    }

    /// Solves `M(g) g_dot = p_gen` with the current (lumped) inertia for the rates.
    fn set_rates_from_momentum(&mut self, p_gen: &GenVector) {
        let m = mass_matrix(&self.model.robot, &self.ri, &self.robot);
        if let Some(ch) = Cholesky::new(m) {
            let gd = ch.solve(p_gen);
            if gd.iter().all(|v| v.is_finite()) {
                let mut r = [0.0; NDOF];
                r.copy_from_slice(gd.as_slice());
                self.robot = RobotDynState::from_coords(&self.robot.coords(), &r);
            }
        }
    }

    fn pickup(&mut self, arm: ArmId, l: Latch, w: usize, t: f64) {
        let before = self.bodies();
        let m = &self.model;
        let rel = m
            .robot
            .arm(arm)
            .gripper
            .compose(&m.workpieces[w].grasp.inverse());
        self.world.holders[w] = Holder::Gripper { arm, rel };
        self.latch[arm.index()] = None;
        self.refresh_mass_props();
        self.push_event(
            t,
            PlantEventKind::Pickup {
                arm,
                table: l.table,
                part: w,
            },
            before,
        );
    }

    fn release(&mut self, arm: ArmId, l: Latch, part: usize, slot: usize, t: f64) {
        let before = self.bodies();
        let n = self.model.workpieces.len();
        let frames = {
            let s = &self.robot;
            body_frames(&self.model.robot, &s.base, &s.base_twist(), &s.q, &s.qd)
        };
        let mut member = [false; MAX_WORKPIECES];
        let mut pose = [Pose::IDENTITY; MAX_WORKPIECES];
        for i in 0..n {
            member[i] = self.owned_by(i, arm);
            pose[i] = self.world.workpiece_frame(i, &frames).0;
        }
        let slot_pose = self.model.table(l.table).slots[slot].pose;
        for i in 0..n {
            if i == part {
                self.world.holders[i] = Holder::Slot {
                    table: l.table,
                    slot,
                    rel: slot_pose,
                };
            } else if member[i] {
                self.world.holders[i] = Holder::Joined {
                    to: part,
                    rel: pose[part].inverse().compose(&pose[i]),
                };
            }
        }
        self.latch[arm.index()] = None;
        self.refresh_mass_props();
        self.push_event(
            t,
            PlantEventKind::Release {
                arm,
                table: l.table,
                part,
                slot,
            },
            before,
        );
    }

    /// A gripper command went from closed to open.
    fn gripper_opened(&mut self, arm: ArmId, t: f64) {
        let n = self.model.workpieces.len();
        let Some(held) = self.held_part(arm) else {
            return;
        };
        if matches!(
            self.latch[arm.index()],
            Some(Latch {
                target: LatchTarget::Slot { .. },
                ..
            })
        ) {
            return; // the release comes with the lift
        }
        let other = ArmId::BOTH[1 - arm.index()];
        let frames = {
            let s = &self.robot;
            body_frames(&self.model.robot, &s.base, &s.base_twist(), &s.q, &s.qd)
        };
        let m = &self.model;
        // (x, feature of x, y, feature of y, distance)
        let mut best: Option<(usize, Pose, usize, Pose, f64)> = None;
        for x in 0..n {
            if !self.owned_by(x, arm) {
                continue;
            }
            let px = self.world.workpiece_frame(x, &frames).0;
            for y in 0..n {
                if !self.owned_by(y, other) {
                    continue;
                }
                let py = self.world.workpiece_frame(y, &frames).0;
                for fx in &m.workpieces[x].features {
                    for fy in &m.workpieces[y].features {
                        let a = px.compose(&fx.pose);
                        let b = py.compose(&fy.pose);
                        if let Some(d) = self.within_latch(&a, &b) {
                            if best.is_none_or(|bb| d < bb.4) {
                                best = Some((x, fx.pose, y, fy.pose, d));
                            }
                        }
                    }
                }
            }
        }
        match best {
            Some((x, fx, y, fy, _)) => self.join(arm, other, x, fx, y, fy, &frames, t),
            None => {
                let before = self.bodies();
                self.push_event(t, PlantEventKind::GripperFault { arm, part: held }, before)
            }
        }
    }

    /// Re-attaches the composite of `arm` to the part `y` of `other` with features `fx`
    /// and `fy` coincident, conserving the projected generalized momentum.
    #[allow(clippy::too_many_arguments)]
    fn join(
        &mut self,
        arm: ArmId,
        other: ArmId,
        x: usize,
        fx: Pose,
        y: usize,
        fy: Pose,
        frames: &[(Pose, Twist); NB],
        t: f64,
    ) {
        let before = self.bodies();
        let ke_before = self.kinetic_energy();
        let n = self.model.workpieces.len();
        let s = self.robot;
        let joints = joint_points(&self.model, &s);
        let mut p_gen = mass_matrix(&self.model.robot, &self.ri, &s) * rates_vec(&s);
        let mut member = [false; MAX_WORKPIECES];
        let mut pose = [Pose::IDENTITY; MAX_WORKPIECES];
        for i in 0..n {
            member[i] = self.owned_by(i, arm);
            let (pi, ti) = self.world.workpiece_frame(i, frames);
            pose[i] = pi;
            if member[i] {
                let wm = &self.model.workpieces[i];
                let (p, hh) = (ti.v * wm.mass, wm.inertia * ti.omega);
                p_gen += gen_momentum_on_link3(s.base.p, &joints, other, pi.p, p, hh)
                    - gen_momentum_on_link3(s.base.p, &joints, arm, pi.p, p, hh);
            }
        }
        let rel_xy = fy.compose(&fx.inverse());
        for i in 0..n {
            if i == x {
                self.world.holders[i] = Holder::Joined { to: y, rel: rel_xy };
            } else if member[i] {
                self.world.holders[i] = Holder::Joined {
                    to: x,
                    rel: pose[x].inverse().compose(&pose[i]),
                };
            }
        }
        self.refresh_mass_props();
        self.set_rates_from_momentum(&p_gen);
        self.sync();
        let ke_after = self.kinetic_energy();
        self.push_event(
            t,
            PlantEventKind::Join {
                arm,
                part: x,
                to: y,
                ke_before,
                ke_after,
            },
            before,
        );
    }

    /// Every body's `[mass, inertia, x, y, theta, vx, vy, omega]` (centre of mass, frame
    /// angle, centre-of-mass velocity) in the order of `world::body_names`; returns the
    /// count.
    fn bodies_into(&self, out: &mut [TruthBody; MAX_BODIES]) -> usize {
        let s = &self.robot;
        let frames = body_frames(&self.model.robot, &s.base, &s.base_twist(), &s.q, &s.qd);
        let body = |mp: &MassProps, pose: Pose, tw: Twist| -> TruthBody {
            let c = pose.transform(mp.com);
            let v = tw.velocity_at(c - pose.p);
            [
                mp.mass, mp.inertia, c.x, c.y, pose.theta, v.x, v.y, tw.omega,
            ]
        };
        let mut n = 0;
        for (b, (pose, tw)) in frames.iter().enumerate() {
            out[n] = body(&self.bare.bodies[b], *pose, *tw);
            n += 1;
        }
        for t in TableId::BOTH {
            let ts = &self.world.tables[t.index()];
            out[n] = body(&self.model.table(t).mass_props(), ts.pose, ts.twist);
            n += 1;
        }
        for (i, wm) in self.model.workpieces.iter().enumerate() {
            let (pose, tw) = self.world.workpiece_frame(i, &frames);
            out[n] = body(&wm.mass_props(), pose, tw);
            n += 1;
        }
        n
    }

    /// Total kinetic energy of all bodies (J).
    pub fn kinetic_energy(&self) -> f64 {
        let mut b = [[0.0; 8]; MAX_BODIES];
        let n = self.bodies_into(&mut b);
        b[..n]
            .iter()
            .map(|[m, i, _, _, _, vx, vy, w]| 0.5 * (m * (vx * vx + vy * vy) + i * w * w))
            .sum()
    }

    /// Total linear momentum (kg m/s) and angular momentum about the origin of F
    /// (kg m^2/s) of all bodies.
    pub fn momentum(&self) -> (DVec2, f64) {
        let mut b = [[0.0; 8]; MAX_BODIES];
        let n = self.bodies_into(&mut b);
        let mut p = DVec2::ZERO;
        let mut l = 0.0;
        for [m, i, x, y, _, vx, vy, w] in &b[..n] {
            p += DVec2::new(*vx, *vy) * *m;
            l += m * (x * vy - y * vx) + i * w;
        }
        (p, l)
    }

    fn stamp(&self) -> Stamp {
        Stamp {
            tick: self.tick,
            tick_ns: self.tick * self.period_ns,
            sent_ns: 0,
        }
    }

    /// Ticks simulated so far (+1 per [`step`](Self::step)).
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Simulated time (s): `tick * period`.
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.period_s()
    }

    /// The control period (s): `substeps / physics_rate_hz`.
    pub fn period_s(&self) -> f64 {
        self.substeps as f64 * self.h
    }

    /// Bulb positions in F: the robot's first two (F0), the material table's two, the
    /// assembly table's two (their table frames); `None` where the model has fewer.
    pub fn bulb_positions(&self) -> [Option<DVec2>; MAX_BULBS] {
        let mut out = [None; MAX_BULBS];
        let m = &self.model;
        for (k, b) in m.robot.bulbs.iter().take(2).enumerate() {
            out[k] = Some(self.robot.base.transform(*b));
        }
        for t in TableId::BOTH {
            let pose = self.world.tables[t.index()].pose;
            for (k, b) in m.table(t).bulbs.iter().take(2).enumerate() {
                out[2 + 2 * t.index() + k] = Some(pose.transform(*b));
            }
        }
        out
    }

    /// The PSD frame of the current state: the optics of `rig.plant.psd` and Gaussian
    /// electrode noise from the seeded generator (four draws per seen bulb).
    /// `stamp.tick` is the tick, `stamp.tick_ns` the simulated time in ns, `sent_ns` 0.
    ///
    /// The rig's `[[fault]]`s act here: a `psd_outlier` displaces its bulbs before the
    /// optics, a `psd_dropout` leaves them unseen (and draws no noise for them).
    pub fn psd_frame(&mut self) -> PsdFrame {
        let mut bulbs = self.bulb_positions();
        let stamp = self.stamp();
        let t = self.time();
        for f in &self.faults {
            for (i, b) in bulbs.iter_mut().enumerate() {
                if f.acts(t, i) {
                    match f.kind {
                        FaultKind::PsdDropout => *b = None,
                        FaultKind::PsdOutlier => {
                            *b = b.map(|p| p + DVec2::new(f.offset_m[0], f.offset_m[1]))
                        }
                    }
                }
            }
        }
        self.psd.frame(&bulbs, &mut self.rng, stamp)
    }

    /// Valve-seconds open over the last tick, summed over the eight nozzles (0: every
    /// valve was closed for the whole tick).
    pub fn valves_open_s(&self) -> f64 {
        self.open_s
    }

    /// Whether the servos hold the joints (the safe state of the motion board).
    pub fn joints_held(&self) -> bool {
        self.servo.holding
    }

    /// Encoder counts (`round(q * encoder_counts / 2 pi)`), prismatic positions (1 only
    /// when fully down), reported gripper states and latch bits (A = 1, B = 2).
    pub fn encoder_frame(&self) -> EncoderFrame {
        let counts = self
            .robot
            .q
            .map(|q| encoder_counts(q, self.cfg.encoder_counts));
        EncoderFrame {
            stamp: self.stamp(),
            counts,
            prismatic: self.prismatic_pos.map(|z| u8::from(z >= 1.0)),
            gripper: self.grip_state.map(u8::from),
            latched: self.latched_bits() as u8,
            _pad: [0; 3],
        }
    }

    fn latched_bits(&self) -> u32 {
        u32::from(self.latch[0].is_some()) | (u32::from(self.latch[1].is_some()) << 1)
    }

    /// The ground truth: every body as in `bodies.csv` (base, A1..B3, MS, AS, W1..),
    /// `[mass, inertia, x, y, theta, vx, vy, omega]` of each centre of mass; latch bits;
    /// the last period's average force of each thruster in F.
    pub fn truth(&self) -> Truth {
        let mut t = Truth {
            stamp: self.stamp(),
            latched: self.latched_bits(),
            thrust: self.thrust,
            ..Truth::default()
        };
        t.n = self.bodies_into(&mut t.bodies) as u32;
        t
    }

    /// The state as a [`World`]: the robot, the tables, where each workpiece is, and the
    /// latch of arm A (else B) as the docking.
    pub fn world(&self) -> World {
        let mut w = self.world.clone();
        w.dock = ArmId::BOTH.into_iter().find_map(|arm| {
            self.latch[arm.index()].map(|l| {
                let (part, slot) = match l.target {
                    LatchTarget::Part(p) => (p, None),
                    LatchTarget::Slot { part, slot } => (part, Some(slot)),
                };
                Dock {
                    table: l.table,
                    arm,
                    part,
                    slot,
                }
            })
        });
        w
    }

    /// Every event so far, in time order.
    pub fn events(&self) -> &[PlantEvent] {
        &self.events
    }

    /// All bodies just before and after each event, one per [`events`](Self::events)
    /// entry.
    pub fn event_bodies(&self) -> &[EventBodies] {
        &self.event_bodies
    }

    /// The latch of an arm, if any.
    pub fn latch(&self, arm: ArmId) -> Option<Latch> {
        self.latch[arm.index()]
    }

    /// The robot's mechanical state (base origin, base angle, joints, their rates).
    pub fn robot_state(&self) -> &RobotDynState {
        &self.robot
    }

    /// The robot's bodies with held parts and latched tables lumped into link 3.
    pub fn robot_inertia(&self) -> &RobotInertia {
        &self.ri
    }

    /// The facility's model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The joint torques the servos apply at the current state (N m).
    pub fn joint_torques(&self) -> [f64; NJ] {
        self.servo.torque(self.h, &self.robot)
    }

    /// The servos' current reference (rad): where the rate-limited setpoint is.
    pub fn servo_reference(&self) -> [f64; NJ] {
        self.servo.q_ref
    }

    /// Prismatic positions per arm: 0 up .. 1 fully down.
    pub fn prismatic_positions(&self) -> [f64; 2] {
        self.prismatic_pos
    }

    /// RK4 steps per physics step in use (1 unless the servo gains are stiff for the
    /// current inertia; see the module documentation).
    pub fn integration_substeps(&self) -> usize {
        self.n_int
    }

    /// Sets the fewest RK4 steps per physics step (default 1; more for accuracy studies).
    pub fn set_min_integration_substeps(&mut self, n: usize) {
        self.n_int_min = n.clamp(1, MAX_INTEGRATION_SUBSTEPS);
        self.n_int = self.servo_substeps();
    }

    /// Servo commands ignored for non-finite values.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> RigConfig {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rig.toml");
        RigConfig::from_file(&p).unwrap()
    }

    /// The default scenario with gripper A exactly on W1's grasp frame.
    fn aligned() -> Scenario {
        use float_shared::kinematics::{arm_ik, gripper_in_base};
        let mut sc = Scenario::default_l_assembly().unwrap();
        let m = &sc.model;
        let ms = m.table(TableId::Material);
        let grasp = sc
            .initial
            .material_table
            .pose
            .compose(&ms.slots[0].pose)
            .compose(&m.workpieces[0].grasp);
        let mut q = sc.initial.robot.q;
        let qa = arm_ik(
            &m.robot,
            ArmId::A,
            &Pose::new(0.42, 0.1, 0.0),
            None,
            [q[0], q[1], q[2]],
        )
        .unwrap();
        q[..3].copy_from_slice(&qa);
        let g = gripper_in_base(&m.robot, &link_frames(&m.robot, &q), ArmId::A);
        sc.initial.robot.pose = grasp.compose(&g.inverse());
        sc.initial.robot.q = q;
        sc
    }

    /// The capture's reduced-coordinate projection against the textbook constrained
    /// impulse in the 12 coordinates of robot and table: `M u+ = M u- + A^T lambda`,
    /// `A u+ = 0`, `A = [-J_3, I]` (table velocity = link 3's field at its centre of
    /// mass), solved as `lambda = -(A M^-1 A^T)^-1 A u-`.
    #[test]
    fn capture_equals_the_constrained_impulse_in_full_coordinates() {
        let mut sim = PlantSim::new(&aligned(), &rig()).unwrap();
        sim.robot.base_vel = [0.012, -0.004, 0.03];
        sim.robot.qd = [0.1, -0.2, 0.15, 0.05, 0.02, -0.1];
        sim.world.tables[0].twist = Twist::new(-0.003, 0.002, 0.01);
        sim.sync();
        let s = sim.robot;
        let mp = sim.table_mp[0];
        let ts = sim.world.tables[0];
        let c = ts.pose.transform(mp.com);
        let vc = ts.twist.velocity_at(c - ts.pose.p);
        let joints = joint_points(&sim.model, &s);
        let mut mfull = SMatrix::<f64, 12, 12>::zeros();
        mfull
            .fixed_view_mut::<9, 9>(0, 0)
            .copy_from(&mass_matrix(&sim.model.robot, &sim.ri, &s));
        mfull[(9, 9)] = mp.mass;
        mfull[(10, 10)] = mp.mass;
        mfull[(11, 11)] = mp.inertia;
        let mut a = SMatrix::<f64, 3, 12>::zeros();
        let mut col = |k: usize, r: DVec2| {
            let v = float_shared::geom::perp(r);
            a[(0, k)] = -v.x;
            a[(1, k)] = -v.y;
            a[(2, k)] = -1.0;
        };
        col(2, c - s.base.p);
        for (j, p) in joints.iter().take(3).enumerate() {
            col(3 + j, c - *p);
        }
        a[(0, 0)] = -1.0;
        a[(1, 1)] = -1.0;
        a[(2, 0)] = 0.0;
        a[(2, 1)] = 0.0;
        for i in 0..3 {
            a[(i, 9 + i)] = 1.0;
        }
        let mut u = SMatrix::<f64, 12, 1>::zeros();
        for i in 0..9 {
            u[i] = s.rates()[i];
        }
        u[9] = vc.x;
        u[10] = vc.y;
        u[11] = ts.twist.omega;
        let minv = mfull.try_inverse().unwrap();
        let lam = -(a * minv * a.transpose()).try_inverse().unwrap() * (a * u);
        let up = u + minv * a.transpose() * lam;
        assert!(
            (a * up).norm() < 1e-12 * up.norm(),
            "constraint residual {}",
            (a * up).norm()
        );
        let pose = ts.pose;
        sim.capture(
            ArmId::A,
            TableId::Material,
            LatchTarget::Part(0),
            pose,
            0.0,
            0.0,
        );
        let got = sim.robot.rates();
        let scale = up.norm();
        let err = (0..9).map(|i| (got[i] - up[i]).abs()).fold(0.0, f64::max) / scale;
        let ts1 = sim.world.tables[0];
        let c1 = ts1.pose.transform(mp.com);
        let v1 = ts1.twist.velocity_at(c1 - ts1.pose.p);
        let err_t = ((v1.x - up[9]).abs())
            .max((v1.y - up[10]).abs())
            .max((ts1.twist.omega - up[11]).abs())
            / scale;
        eprintln!(
            "capture vs 12-coordinate impulse: robot rates {err:.1e}, table {err_t:.1e} (relative)"
        );
        assert!(err < 1e-12 && err_t < 1e-12);
    }

    #[test]
    fn valve_intervals_merge_and_measure() {
        let mut v = Valve::CLOSED;
        let p = 0.01;
        let (o, c) = (0.003, 0.002);
        // A 5 ms pulse: thrust on [3, 7] ms.
        v.command(0.0, 0.005, p, o, c);
        assert!((v.open_time(0.0, p) - 0.004).abs() < 1e-15);
        assert!((v.open_time(0.0035, 0.0045) - 0.001).abs() < 1e-15);
        // Full periods: no gap between them; the close comes 2 ms after the last.
        let mut v = Valve::CLOSED;
        v.command(0.0, p, p, o, c);
        v.command(p, p, p, o, c);
        v.command(2.0 * p, 0.0, p, o, c);
        assert!((v.open_time(0.0, 3.0 * p) - (0.02 + c - o)).abs() < 1e-15);
        // A pulse shorter than the delay difference gives nothing.
        let mut v = Valve::CLOSED;
        v.command(0.0, 0.0005, p, o, c);
        assert_eq!(v.open_time(0.0, p), 0.0);
        // A close delay longer than the open delay merges back-to-back pulses.
        let mut v = Valve::CLOSED;
        v.command(0.0, 0.009, p, 0.001, 0.004);
        v.command(p, 0.009, p, 0.001, 0.004);
        // [1, 13] and [11, 23] ms: union [1, 23] ms.
        assert!((v.open_time(0.0, 0.05) - 0.022).abs() < 1e-15);
    }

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
