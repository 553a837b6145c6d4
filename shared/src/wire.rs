//! Wire types of the rig: the payloads the processes exchange over iceoryx2, and the
//! service names, in one place.
//!
//! Every payload is `#[repr(C)]`, fixed size, `ZeroCopySend`, with a versioned type name
//! (a process built against another version refuses to connect instead of misreading
//! bytes). Every payload starts with a [`Stamp`]: the sequence number and time of the
//! hardware tick it derives from, and when it was published, so each process can tell
//! data age, gaps and reordering, and each hop's latency can be measured.
//!
//! Data flows one way: hardware (plant or driver) -> PSD acquisition -> estimator ->
//! supervisor -> actuator -> hardware. The estimator also reads the valve commands and
//! the supervisor's status of the previous cycle (what was commanded and announced).

use iceoryx2::prelude::ZeroCopySend;

/// Bulbs the PSD tracks: robot 0, 1; material table 0, 1; assembly table 0, 1.
pub const MAX_BULBS: usize = 6;
/// Rigid bodies in the ground truth: 7 robot bodies, 2 tables, up to 8 workpieces.
pub const MAX_BODIES: usize = 17;
/// Nozzles: 4 per quad-thruster.
pub const NOZZLES: usize = 8;
/// Revolute joints.
pub const JOINTS: usize = 6;

/// Service names. The iceoryx2 domain (config prefix) separates rigs and tests.
pub mod services {
    /// Hardware boundary, published by the plant or a driver: raw PSD frames.
    pub const HW_PSD: &str = "float/hw/psd";
    /// Hardware boundary, published by the plant or a driver: encoder counts and switches.
    pub const HW_ENCODERS: &str = "float/hw/encoders";
    /// Hardware boundary, consumed by the plant or a driver: valve timings.
    pub const HW_VALVES: &str = "float/hw/valves";
    /// Hardware boundary, consumed by the plant or a driver: servo, prismatic, gripper.
    pub const HW_SERVOS: &str = "float/hw/servos";
    /// Bulb positions in F, from the PSD acquisition.
    pub const BULBS: &str = "float/psd/bulbs";
    /// State estimates.
    pub const STATE: &str = "float/est/state";
    /// Supervisor commands to the actuator.
    pub const COMMAND: &str = "float/sup/command";
    /// Supervisor status: step, primitive, progress, announced events.
    pub const SUPERVISOR: &str = "float/sup/status";
    /// The membership the supervisor has announced (where each workpiece is, the
    /// docking), every tick: what a restarted estimator starts from.
    pub const MEMBERSHIP: &str = "float/sup/membership";
    /// Plant ground truth: for tests and evaluation only, never the control path.
    pub const TRUTH: &str = "float/plant/truth";
    /// Status of a process: `float/<process>/health`.
    pub fn health(process: &str) -> String {
        format!("float/{process}/health")
    }
    /// The event service that wakes subscribers of a data service.
    pub fn ready(service: &str) -> String {
        format!("{service}.ready")
    }
}

/// A service with the payload type it carries: publishers and subscribers opened on a
/// topic cannot disagree on the type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic<T> {
    name: std::borrow::Cow<'static, str>,
    payload: std::marker::PhantomData<fn() -> T>,
}

impl<T> Topic<T> {
    /// The topic of the service `name`.
    pub const fn new(name: &'static str) -> Self {
        Self {
            name: std::borrow::Cow::Borrowed(name),
            payload: std::marker::PhantomData,
        }
    }

    /// A topic whose name is made at run time (a process's health, a bench's services).
    pub fn named(name: String) -> Self {
        Self {
            name: std::borrow::Cow::Owned(name),
            payload: std::marker::PhantomData,
        }
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }
}

/// The rig's topics: the services of [`services`] with their payloads.
pub mod topics {
    use super::*;

    /// Raw PSD frames (hardware boundary, driver -> rig).
    pub const HW_PSD: Topic<PsdFrame> = Topic::new(services::HW_PSD);
    /// Encoder counts and switches (hardware boundary, driver -> rig).
    pub const HW_ENCODERS: Topic<EncoderFrame> = Topic::new(services::HW_ENCODERS);
    /// Valve timings (hardware boundary, rig -> driver).
    pub const HW_VALVES: Topic<ValveCommand> = Topic::new(services::HW_VALVES);
    /// Servo, prismatic and gripper commands (hardware boundary, rig -> driver).
    pub const HW_SERVOS: Topic<ServoCommand> = Topic::new(services::HW_SERVOS);
    /// Bulb positions, from the PSD acquisition.
    pub const BULBS: Topic<Bulbs> = Topic::new(services::BULBS);
    /// State estimates.
    pub const STATE: Topic<Estimate> = Topic::new(services::STATE);
    /// Supervisor commands to the actuator.
    pub const COMMAND: Topic<SupervisorCommand> = Topic::new(services::COMMAND);
    /// Supervisor status.
    pub const SUPERVISOR: Topic<SupervisorStatus> = Topic::new(services::SUPERVISOR);
    /// The supervisor's membership.
    pub const MEMBERSHIP: Topic<Membership> = Topic::new(services::MEMBERSHIP);
    /// Plant ground truth.
    pub const TRUTH: Topic<Truth> = Topic::new(services::TRUTH);

    /// The health of `process`.
    pub fn health(process: &str) -> Topic<Health> {
        Topic::named(services::health(process))
    }
}

/// A payload that carries a [`Stamp`].
pub trait Stamped {
    /// The sample's stamp.
    fn stamp(&self) -> Stamp;
}

macro_rules! stamped {
    ($($t:ty),*) => {$(
        impl Stamped for $t {
            fn stamp(&self) -> Stamp {
                self.stamp
            }
        }
    )*};
}

stamped!(
    PsdFrame,
    EncoderFrame,
    ValveCommand,
    ServoCommand,
    Bulbs,
    Estimate,
    SupervisorCommand,
    SupervisorStatus,
    Health,
    Membership,
    Truth
);

/// A wire code that names no variant of its enum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{what} code {code} is not defined")]
pub struct UnknownCode {
    /// Which code.
    pub what: &'static str,
    /// The value found.
    pub code: u8,
}

macro_rules! wire_code {
    ($(#[$m:meta])* $name:ident, $what:literal { $($(#[$vm:meta])* $v:ident = $n:literal),* $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name {
            $($(#[$vm])* $v = $n),*
        }

        impl TryFrom<u8> for $name {
            type Error = UnknownCode;
            fn try_from(code: u8) -> Result<Self, UnknownCode> {
                match code {
                    $($n => Ok($name::$v),)*
                    _ => Err(UnknownCode { what: $what, code }),
                }
            }
        }

        impl From<$name> for u8 {
            fn from(v: $name) -> u8 {
                v as u8
            }
        }
    };
}

wire_code!(
    /// [`SupervisorStatus::state`].
    RunState, "supervisor state" {
        /// Running the scenario.
        Running = 0,
        /// Holding (no thrust, joints held): the estimate is stale or too uncertain.
        Holding = 1,
        /// The scenario is done.
        Done = 2,
        /// The scenario failed.
        Failed = 3,
    }
);

impl RunState {
    /// Done or failed: the run is over.
    pub fn ended(self) -> bool {
        matches!(self, RunState::Done | RunState::Failed)
    }
}

wire_code!(
    /// [`SupervisorStatus::primitive`]: the primitive of the current step.
    Primitive, "primitive" {
        /// Self motion.
        S = 0,
        /// Propulsion.
        P = 1,
        /// Docking.
        D = 2,
        /// Pickup.
        K = 3,
        /// Release.
        R = 4,
        /// Propulsion, docking, pickup.
        Pdk = 5,
        /// Propulsion, docking, release.
        Pdr = 6,
        /// Drift.
        Wait = 7,
    }
);

impl Primitive {
    /// The name used in scenarios and records (`S`, `PDK`, `wait`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Primitive::S => "S",
            Primitive::P => "P",
            Primitive::D => "D",
            Primitive::K => "K",
            Primitive::R => "R",
            Primitive::Pdk => "PDK",
            Primitive::Pdr => "PDR",
            Primitive::Wait => "wait",
        }
    }
}

wire_code!(
    /// [`Health::state`].
    HealthState, "health state" {
        /// Setting up.
        Starting = 0,
        /// Every port created; waiting for data.
        Ready = 1,
        /// Cycling.
        Running = 2,
        /// In its safe state.
        Safe = 3,
        /// Stopped cleanly.
        Stopped = 4,
        /// Failed.
        Failed = 5,
    }
);

/// The bits of [`Estimate::valid`]: one per system.
pub mod valid {
    /// The robot system RS.
    pub const RS: u32 = 1;
    /// The material table system MS.
    pub const MS: u32 = 2;
    /// The assembly table system AS.
    pub const AS: u32 = 4;
    /// All three.
    pub const ALL: u32 = RS | MS | AS;
}

/// The hardware tick a sample derives from, and when it was sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("float::Stamp::v1")]
#[repr(C)]
pub struct Stamp {
    /// Sequence number of the hardware tick (starts at 0, +1 per tick).
    pub tick: u64,
    /// Time of that tick on the rig clock (ns): monotonic in `realtime`, simulated in
    /// `lockstep`.
    pub tick_ns: u64,
    /// Monotonic time when this sample was published (ns), for hop latencies.
    pub sent_ns: u64,
}

/// One raw PSD frame: electrode voltages per bulb. Published by the plant or a PSD driver
/// on [`services::HW_PSD`] once per tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("float::PsdFrame::v1")]
#[repr(C)]
pub struct PsdFrame {
    /// Tick stamp.
    pub stamp: Stamp,
    /// Electrode voltages `[x1, x2, y1, y2]` per bulb (V).
    pub volts: [[f32; 4]; MAX_BULBS],
    /// Bit per bulb: the spot was seen (on the detector, bright enough).
    pub seen: u32,
    /// Reserved, zero.
    pub _pad: u32,
}

/// Encoder counts and switch states. Published by the plant or the motion board driver
/// on [`services::HW_ENCODERS`] once per tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("float::EncoderFrame::v1")]
#[repr(C)]
pub struct EncoderFrame {
    /// Tick stamp.
    pub stamp: Stamp,
    /// Joint encoder counts, `[q1A, q2A, q3A, q1B, q2B, q3B]`.
    pub counts: [i32; JOINTS],
    /// Prismatic joint positions per arm: 0 up, 1 down.
    pub prismatic: [u8; 2],
    /// Gripper states per arm: 0 open, 1 closed.
    pub gripper: [u8; 2],
    /// Bit per arm (A = 1, B = 2): the gripper's latch has captured its target.
    pub latched: u8,
    /// Reserved, zero.
    pub _pad: [u8; 3],
}

/// Valve timings for one period: each valve opens at the start of the period for
/// `on_ns`. Consumed by the plant or the valve driver on [`services::HW_VALVES`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("float::ValveCommand::v1")]
#[repr(C)]
pub struct ValveCommand {
    /// Stamp of the tick this command answers.
    pub stamp: Stamp,
    /// On-time of each valve from the period start (ns); 0 = closed.
    pub on_ns: [u32; NOZZLES],
    /// The period these timings are for (ns).
    pub period_ns: u32,
    /// 1 when the actuator is in its safe state (all closed, joints held).
    pub safe: u8,
    /// Reserved, zero.
    pub _pad: [u8; 3],
}

/// Servo, prismatic and gripper commands. Consumed by the plant or the motion board
/// driver on [`services::HW_SERVOS`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("float::ServoCommand::v1")]
#[repr(C)]
pub struct ServoCommand {
    /// Stamp of the tick this command answers.
    pub stamp: Stamp,
    /// Joint position setpoints (rad).
    pub q_set: [f64; JOINTS],
    /// Joint rate feedforward (rad/s).
    pub qd_ff: [f64; JOINTS],
    /// 1: hold the joints where they are (setpoints ignored).
    pub hold: u8,
    /// Prismatic joints per arm: 0 up, 1 down.
    pub prismatic: [u8; 2],
    /// Grippers per arm: 0 open, 1 closed.
    pub gripper: [u8; 2],
    /// Reserved, zero.
    pub _pad: [u8; 3],
}

/// Bulb positions on the granite table, from the PSD acquisition on [`services::BULBS`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("float::Bulbs::v1")]
#[repr(C)]
pub struct Bulbs {
    /// Stamp of the PSD frame.
    pub stamp: Stamp,
    /// Position of each bulb in F (m).
    pub pos: [[f64; 2]; MAX_BULBS],
    /// Standard deviation of each position (m).
    pub sigma: [f64; MAX_BULBS],
    /// Bit per bulb: position valid.
    pub valid: u32,
    /// Reserved, zero.
    pub _pad: u32,
}

/// The estimator's output on [`services::STATE`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("float::Estimate::v1")]
#[repr(C)]
pub struct Estimate {
    /// Stamp of the newest input.
    pub stamp: Stamp,
    /// `X` of RS, MS, AS: `[x, y, theta]` (m, rad).
    pub x: [[f64; 3]; 3],
    /// Rates of RS, MS, AS (m/s, rad/s).
    pub xd: [[f64; 3]; 3],
    /// Variances of `[x, y, theta, vx, vy, omega]` per system.
    pub var: [[f64; 6]; 3],
    /// Joint angles (rad).
    pub q: [f64; JOINTS],
    /// Joint rates (rad/s).
    pub qd: [f64; JOINTS],
    /// Age of the newest bulb data per system (ns).
    pub age_ns: [u64; 3],
    /// Bit per system: estimate valid (RS = 1, MS = 2, AS = 4).
    pub valid: u32,
    /// Number of supervisor events applied (membership changes).
    pub events_applied: u32,
}

/// Supervisor commands to the actuator on [`services::COMMAND`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("float::SupervisorCommand::v1")]
#[repr(C)]
pub struct SupervisorCommand {
    /// Stamp of the estimate this answers.
    pub stamp: Stamp,
    /// Thrust demand per nozzle (N), push-only, `n1..n8` as in `nozzles.csv`.
    pub nozzle_n: [f64; NOZZLES],
    /// Joint position setpoints (rad).
    pub q_set: [f64; JOINTS],
    /// Joint rate feedforward (rad/s).
    pub qd_ff: [f64; JOINTS],
    /// 1: the command is valid and active; 0: hold safe (no thrust, joints held).
    pub active: u8,
    /// Prismatic joints per arm: 0 up, 1 down.
    pub prismatic: [u8; 2],
    /// Grippers per arm: 0 open, 1 closed.
    pub gripper: [u8; 2],
    /// 1: the supervisor stops, no command follows (the actuator goes safe at once and
    /// does not wait for the next one); 0 otherwise.
    pub end: u8,
    /// Reserved, zero.
    pub _pad: [u8; 2],
}

wire_code!(
    /// [`SupervisorStatus::event_kind`]: the kind of an announced event.
    EventKind, "event kind" {
        /// No event yet.
        None = 0,
        /// Docking: RS and a table now move as one.
        Dock = 1,
        /// Pickup: a workpiece moved from a table to a gripper.
        Pickup = 2,
        /// Release: a workpiece (and what is joined to it) moved to a table slot.
        Release = 3,
        /// Join: a workpiece joined another; its gripper let go.
        Join = 4,
    }
);

/// The supervisor's state on [`services::SUPERVISOR`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("float::SupervisorStatus::v1")]
#[repr(C)]
pub struct SupervisorStatus {
    /// Stamp of the estimate the supervisor last acted on.
    pub stamp: Stamp,
    /// Current step (0-based).
    pub step: u32,
    /// Number of steps.
    pub n_steps: u32,
    /// Progress within the step, 0..1.
    pub progress: f64,
    /// Sequence number of the last announced event (0 = none).
    pub event_seq: u32,
    /// Kind of the last event ([`EventKind`]).
    pub event_kind: u8,
    /// Workpiece index of the last event.
    pub event_part: u8,
    /// Arm of the last event (0 A, 1 B).
    pub event_arm: u8,
    /// Table of the last event (0 MS, 1 AS).
    pub event_table: u8,
    /// Slot index of the last event (release), or the joined-to workpiece (join).
    pub event_slot: u8,
    /// 0 running, 1 holding (bad estimate), 2 done, 3 failed.
    pub state: u8,
    /// Primitive code: 0 S, 1 P, 2 D, 3 K, 4 R, 5 PDK, 6 PDR, 7 wait.
    pub primitive: u8,
    /// Reserved, zero.
    pub _pad: u8,
    /// Tick at which the last event happened.
    pub event_tick: u64,
    /// A short message (UTF-8, NUL padded).
    pub msg: [u8; 96],
}

impl Default for SupervisorStatus {
    fn default() -> Self {
        Self {
            stamp: Stamp::default(),
            step: 0,
            n_steps: 0,
            progress: 0.0,
            event_seq: 0,
            event_kind: 0,
            event_part: 0,
            event_arm: 0,
            event_table: 0,
            event_slot: 0,
            state: 0,
            primitive: 0,
            _pad: 0,
            event_tick: 0,
            msg: [0; 96],
        }
    }
}

impl SupervisorStatus {
    /// The supervisor's state ([`SupervisorStatus::state`]).
    pub fn run_state(&self) -> Result<RunState, UnknownCode> {
        RunState::try_from(self.state)
    }

    /// The kind of the last announced event ([`SupervisorStatus::event_kind`]).
    pub fn event(&self) -> Result<EventKind, UnknownCode> {
        EventKind::try_from(self.event_kind)
    }

    /// The primitive of the current step ([`SupervisorStatus::primitive`]).
    pub fn step_primitive(&self) -> Result<Primitive, UnknownCode> {
        Primitive::try_from(self.primitive)
    }
}

/// Health of one process on `float/<process>/health`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("float::Health::v1")]
#[repr(C)]
pub struct Health {
    /// Stamp of the last input handled.
    pub stamp: Stamp,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that ended after their deadline.
    pub missed_deadlines: u64,
    /// Ticks missing in the input sequence.
    pub gaps: u64,
    /// Inputs older than their age limit, or out of order.
    pub stale: u64,
    /// Samples rejected (non-finite or out of range values).
    pub rejected: u64,
    /// Compute time of the last cycle (ns).
    pub compute_ns: u64,
    /// 0 starting, 1 ready, 2 running, 3 safe state, 4 stopped, 5 failed.
    pub state: u8,
    /// Reserved, zero.
    pub _pad: [u8; 7],
    /// A short message (UTF-8, NUL padded).
    pub msg: [u8; 96],
}

impl Health {
    /// The process's state ([`Health::state`]).
    pub fn health_state(&self) -> Result<HealthState, UnknownCode> {
        HealthState::try_from(self.state)
    }
}

impl Default for Health {
    fn default() -> Self {
        Self {
            stamp: Stamp::default(),
            cycles: 0,
            missed_deadlines: 0,
            gaps: 0,
            stale: 0,
            rejected: 0,
            compute_ns: 0,
            state: 0,
            _pad: [0; 7],
            msg: [0; 96],
        }
    }
}

/// Most workpieces a [`Membership`] carries.
pub const MAX_PARTS: usize = MAX_BODIES - 9;

wire_code!(
    /// [`Membership::kind`]: what holds a workpiece.
    HolderKind, "holder kind" {
        /// In a slot of a table (`index` = table, `slot` = slot).
        Slot = 0,
        /// In a gripper (`index` = arm).
        Gripper = 1,
        /// Joined to another workpiece (`index` = that workpiece).
        Joined = 2,
    }
);

/// The supervisor's membership on [`services::MEMBERSHIP`]: where each workpiece is and
/// the docking in force, as the announced events left them. Published every tick after
/// the status; a restarted estimator takes its membership from here.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("float::Membership::v1")]
#[repr(C)]
pub struct Membership {
    /// Stamp of the estimate the supervisor last acted on.
    pub stamp: Stamp,
    /// Sequence number of the last event announced (as on the status).
    pub event_seq: u32,
    /// Number of workpieces.
    pub n: u8,
    /// 1: docked (the `dock_*` fields hold).
    pub docked: u8,
    /// Docked table (0 MS, 1 AS).
    pub dock_table: u8,
    /// Docked arm (0 A, 1 B).
    pub dock_arm: u8,
    /// The workpiece at the contact.
    pub dock_part: u8,
    /// The slot of a release docking, 255 for a pickup docking.
    pub dock_slot: u8,
    /// Per workpiece: [`HolderKind`].
    pub kind: [u8; MAX_PARTS],
    /// Per workpiece: table, arm or workpiece index (see [`HolderKind`]).
    pub index: [u8; MAX_PARTS],
    /// Per workpiece: slot index (kind `SLOT`).
    pub slot: [u8; MAX_PARTS],
    /// Reserved, zero.
    pub _pad: [u8; 6],
    /// Per workpiece: its frame in the holder's frame `[x, y, theta]` (m, rad).
    pub rel: [[f64; 3]; MAX_PARTS],
}

impl Membership {
    /// The wire form of a membership (`None` if it has more than [`MAX_PARTS`] parts).
    pub fn from_world(
        holders: &[crate::world::Holder],
        dock: Option<crate::world::Dock>,
    ) -> Option<Self> {
        use crate::world::Holder;
        if holders.len() > MAX_PARTS {
            return None;
        }
        let mut m = Membership {
            n: holders.len() as u8,
            ..Membership::default()
        };
        for (i, h) in holders.iter().enumerate() {
            let (kind, index, slot, rel) = match *h {
                Holder::Slot { table, slot, rel } => (HolderKind::Slot, table.index(), slot, rel),
                Holder::Gripper { arm, rel } => (HolderKind::Gripper, arm.index(), 0, rel),
                Holder::Joined { to, rel } => (HolderKind::Joined, to, 0, rel),
            };
            m.kind[i] = kind.into();
            m.index[i] = index as u8;
            m.slot[i] = slot.min(255) as u8;
            m.rel[i] = [rel.p.x, rel.p.y, rel.theta];
        }
        if let Some(d) = dock {
            m.docked = 1;
            m.dock_table = d.table.index() as u8;
            m.dock_arm = d.arm.index() as u8;
            m.dock_part = d.part as u8;
            m.dock_slot = d.slot.map_or(255, |s| s.min(254) as u8);
        }
        Some(m)
    }

    /// The membership for `model`, checked: every index in range, every pose finite, no
    /// cycle of joined parts.
    #[allow(clippy::type_complexity)]
    pub fn to_world(
        &self,
        model: &crate::model::Model,
    ) -> Result<(Vec<crate::world::Holder>, Option<crate::world::Dock>), MembershipError> {
        self.checked_world(model).map_err(MembershipError)
    }

    #[allow(clippy::type_complexity)]
    fn checked_world(
        &self,
        model: &crate::model::Model,
    ) -> Result<(Vec<crate::world::Holder>, Option<crate::world::Dock>), String> {
        use crate::geom::Pose;
        use crate::model::{ArmId, TableId};
        use crate::world::{Dock, Holder};
        let n = self.n as usize;
        if n != model.workpieces.len() || n > MAX_PARTS {
            return Err(format!(
                "{n} workpieces, the model has {}",
                model.workpieces.len()
            ));
        }
        let table = |i: u8| match i {
            0 => Ok(TableId::Material),
            1 => Ok(TableId::Assembly),
            _ => Err(format!("table {i} does not exist")),
        };
        let arm = |i: u8| match i {
            0 => Ok(ArmId::A),
            1 => Ok(ArmId::B),
            _ => Err(format!("arm {i} does not exist")),
        };
        let mut holders = Vec::with_capacity(n);
        for i in 0..n {
            let [x, y, th] = self.rel[i];
            if !(x.is_finite() && y.is_finite() && th.is_finite()) {
                return Err(format!("workpiece {i}: pose not finite"));
            }
            let rel = Pose::new(x, y, th);
            holders.push(match HolderKind::try_from(self.kind[i]) {
                Ok(HolderKind::Slot) => {
                    let t = table(self.index[i])?;
                    let slot = self.slot[i] as usize;
                    if slot >= model.table(t).slots.len() {
                        return Err(format!("workpiece {i}: slot {slot} does not exist"));
                    }
                    Holder::Slot {
                        table: t,
                        slot,
                        rel,
                    }
                }
                Ok(HolderKind::Gripper) => Holder::Gripper {
                    arm: arm(self.index[i])?,
                    rel,
                },
                Ok(HolderKind::Joined) => {
                    let to = self.index[i] as usize;
                    if to >= n || to == i {
                        return Err(format!("workpiece {i}: joined to {to}"));
                    }
                    Holder::Joined { to, rel }
                }
                Err(e) => return Err(format!("workpiece {i}: {e}")),
            });
        }
        for i in 0..n {
            let mut j = i;
            for _ in 0..=n {
                match holders[j] {
                    Holder::Joined { to, .. } => j = to,
                    _ => break,
                }
            }
            if matches!(holders[j], Holder::Joined { .. }) {
                return Err(format!("workpiece {i}: a cycle of joined parts"));
            }
        }
        let dock = if self.docked == 1 {
            let part = self.dock_part as usize;
            if part >= n {
                return Err(format!("docking at workpiece {part}"));
            }
            let t = table(self.dock_table)?;
            let slot = (self.dock_slot != 255).then_some(self.dock_slot as usize);
            if slot.is_some_and(|k| k >= model.table(t).slots.len()) {
                return Err(format!(
                    "docking on slot {} that does not exist",
                    self.dock_slot
                ));
            }
            Some(Dock {
                table: t,
                arm: arm(self.dock_arm)?,
                part,
                slot,
            })
        } else {
            None
        };
        Ok((holders, dock))
    }
}

/// A membership that does not fit the model (an index out of range, a pose not finite, a
/// cycle of joined parts).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct MembershipError(pub String);

/// One body of the ground truth: `[mass, inertia, x, y, theta, vx, vy, omega]`.
pub type TruthBody = [f64; 8];

/// The plant's ground truth on [`services::TRUTH`]: every body as in `bodies.csv`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("float::Truth::v1")]
#[repr(C)]
pub struct Truth {
    /// Tick stamp.
    pub stamp: Stamp,
    /// Bodies in the order of `world::body_names`.
    pub bodies: [TruthBody; MAX_BODIES],
    /// Number of bodies used.
    pub n: u32,
    /// Bit per arm: latched.
    pub latched: u32,
    /// Total thrust force applied during the tick, per thruster, in F (N).
    pub thrust: [[f64; 2]; 2],
}

impl Default for Truth {
    fn default() -> Self {
        Self {
            stamp: Stamp::default(),
            bodies: [[0.0; 8]; MAX_BODIES],
            n: 0,
            latched: 0,
            thrust: [[0.0; 2]; 2],
        }
    }
}

/// Writes `s` into a fixed message field, truncated at a character boundary.
pub fn set_msg(field: &mut [u8; 96], s: &str) {
    *field = [0; 96];
    let mut n = s.len().min(96);
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    field[..n].copy_from_slice(&s.as_bytes()[..n]);
}

/// Reads a fixed message field.
pub fn msg(field: &[u8; 96]) -> String {
    let end = field.iter().position(|b| *b == 0).unwrap_or(96);
    String::from_utf8_lossy(&field[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The wire format is pinned: a size change is a version change.
    #[test]
    fn payload_sizes_are_pinned() {
        use std::mem::size_of;
        assert_eq!(size_of::<Stamp>(), 24);
        assert_eq!(size_of::<PsdFrame>(), 24 + 96 + 8);
        assert_eq!(size_of::<EncoderFrame>(), 24 + 24 + 8);
        assert_eq!(size_of::<ValveCommand>(), 24 + 32 + 8);
        assert_eq!(size_of::<ServoCommand>(), 24 + 96 + 8);
        assert_eq!(size_of::<Bulbs>(), 24 + 96 + 48 + 8);
        assert_eq!(size_of::<Estimate>(), 24 + 72 + 72 + 144 + 96 + 24 + 8);
        assert_eq!(size_of::<SupervisorCommand>(), 24 + 64 + 96 + 8);
        assert_eq!(size_of::<SupervisorStatus>(), 24 + 8 + 8 + 16 + 8 + 96);
        assert_eq!(size_of::<Health>(), 24 + 48 + 8 + 96);
        assert_eq!(size_of::<Truth>(), 24 + 8 * 8 * MAX_BODIES + 8 + 32);
        assert_eq!(
            size_of::<Membership>(),
            24 + 4 + 6 + 3 * MAX_PARTS + 6 + 24 * MAX_PARTS
        );
    }

    #[test]
    fn memberships_round_trip_and_bad_ones_are_refused() {
        use crate::geom::Pose;
        use crate::model::{ArmId, TableId};
        use crate::world::{Dock, Holder, World};
        let sc =
            crate::scenario::Scenario::from_str(crate::scenario::DEFAULT_SCENARIO, "l.toml", "l")
                .unwrap();
        let m = &sc.model;
        let mut holders = World::initial(&sc).holders;
        holders[0] = Holder::Gripper {
            arm: ArmId::A,
            rel: Pose::new(0.01, -0.02, 0.3),
        };
        holders[1] = Holder::Joined {
            to: 0,
            rel: Pose::new(0.1, 0.0, 1.5),
        };
        let dock = Some(Dock {
            table: TableId::Assembly,
            arm: ArmId::A,
            part: 0,
            slot: Some(0),
        });
        let w = Membership::from_world(&holders, dock).unwrap();
        assert_eq!(w.to_world(m).unwrap(), (holders.clone(), dock));
        let bad = |f: &dyn Fn(&mut Membership)| {
            let mut b = w;
            f(&mut b);
            b.to_world(m).unwrap_err().0
        };
        assert!(bad(&|b| b.kind[2] = 7).contains("holder kind"));
        assert!(bad(&|b| b.index[1] = 1).contains("joined to 1"));
        assert!(bad(&|b| {
            b.kind[0] = HolderKind::Joined.into();
            b.index[0] = 1;
        })
        .contains("cycle"));
        assert!(bad(&|b| b.slot[2] = 40).contains("slot 40"));
        assert!(bad(&|b| b.dock_slot = 9).contains("slot 9"));
        assert!(bad(&|b| b.n = 1).contains("workpieces"));
        assert!(bad(&|b| b.rel[1][2] = f64::NAN).contains("not finite"));
        assert!(bad(&|b| b.dock_table = 2).contains("table 2"));
    }

    #[test]
    fn messages_round_trip_and_truncate() {
        let mut f = [0u8; 96];
        set_msg(&mut f, "step 3 of 9: PDK");
        assert_eq!(msg(&f), "step 3 of 9: PDK");
        set_msg(&mut f, &"é".repeat(60));
        assert_eq!(msg(&f).chars().count(), 48);
    }
}
