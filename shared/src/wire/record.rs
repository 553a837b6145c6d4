//! What the plant and the processes publish for the record, off the control path: the
//! ground truth, what the plant applied and integrated each tick, its events, the
//! supervisor's step log, every process's per-tick timing, and the recorder's progress.
//! No process of the control path writes a file: the recorder subscribes to these (and
//! to every other service) and writes the run folder.

use iceoryx2::prelude::ZeroCopySend;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::*;

/// One body of the ground truth: `[mass, inertia, x, y, theta, vx, vy, omega]`.
pub type TruthBody = [f64; 8];

/// The plant's ground truth on [`services::TRUTH`]: every body as in `bodies.csv`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[type_name("float::Truth::v2")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Truth {
    /// Tick stamp.
    pub stamp: Stamp,
    /// Simulated time of the tick (s): the `t` of the tick's rows in `bodies.csv`.
    pub t_s: f64,
    /// Bodies in the order of `world::body_names`.
    pub bodies: [TruthBody; MAX_BODIES],
    /// The systems RS, MS, AS as in `systems.csv` (each system's centre of mass and
    /// rates, with what it holds and what is docked to it).
    pub systems: [TruthBody; 3],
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
            t_s: 0.0,
            bodies: [[0.0; 8]; MAX_BODIES],
            systems: [[0.0; 8]; 3],
            n: 0,
            latched: 0,
            thrust: [[0.0; 2]; 2],
        }
    }
}

/// What the plant applied and integrated over one tick, on [`services::PLANT_TICK`],
/// published once the tick is integrated (after the tick's frames and truth): the rows of
/// `thrust.csv`, `nozzles.csv` and `actuation.csv`, and the actuation half of the
/// boundary log. A driver of the real testbed publishes what it knows of these (the
/// applied commands; zeros where it measures nothing).
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("float::PlantTick::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct PlantTick {
    /// The stamp of the tick integrated (as its frames').
    pub stamp: Stamp,
    /// Simulated time at the tick's start (s).
    pub t_s: f64,
    /// Mean force of each thruster over the tick, in F (N).
    pub thrust: [[f64; 2]; 2],
    /// Each thruster's position in F at the tick's start (m): where the force applies.
    pub point: [[f64; 2]; 2],
    /// Mean thrust of each nozzle over the tick (N), `n1..n8` as in `nozzles.csv`.
    pub nozzle_n: [f64; NOZZLES],
    /// Valve-seconds open over the tick (sum over the nozzles).
    pub valves_open_s: f64,
    /// The valve timings applied (the command, or the dead-man's closed valves).
    pub valves: ValveCommand,
    /// The servo command applied (the command, or the dead-man's hold).
    pub servos: ServoCommand,
    /// 1: the rig's command of this tick came in time; 0: the dead-man applied.
    pub fresh: u8,
    /// 1: the joints were held during the tick.
    pub joints_held: u8,
    /// Reserved, zero.
    #[serde(skip)]
    pub _pad: [u8; 6],
}

wire_code!(
    /// [`PlantEventMsg::kind`]: what happened at a latch or a gripper.
    PlantEventCode, "plant event" {
        /// A latch captured a workpiece (or, for a release, a held part on a slot).
        Capture = 1,
        /// The workpiece moved from the table to the gripper; the latch ended.
        Pickup = 2,
        /// The part (and what is joined to it) moved to the slot; the latch ended.
        Release = 3,
        /// The prismatic joint lifted without a pickup or release.
        Unlatch = 4,
        /// A held part joined the part the other arm holds; its gripper let go.
        Join = 5,
        /// A gripper opened with nothing to join or release onto: the jaws keep the part.
        GripperFault = 6,
    }
);

impl PlantEventCode {
    /// The name in `plant_events.csv` (`capture`, `pickup`, ...).
    pub fn name(self) -> &'static str {
        match self {
            PlantEventCode::Capture => "capture",
            PlantEventCode::Pickup => "pickup",
            PlantEventCode::Release => "release",
            PlantEventCode::Unlatch => "unlatch",
            PlantEventCode::Join => "join",
            PlantEventCode::GripperFault => "gripper_fault",
        }
    }
}

/// "None" in the index fields of a [`PlantEventMsg`].
pub const NO_INDEX: u32 = u32::MAX;

/// One event of the plant, on [`services::PLANT_EVENTS`], published in the tick it
/// happened in: a row of `plant_events.csv`.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("float::PlantEvent::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct PlantEventMsg {
    /// The stamp of the tick it happened in.
    pub stamp: Stamp,
    /// Simulated time of the physics step it happened in (s).
    pub t_s: f64,
    /// What happened ([`PlantEventCode`]).
    pub kind: u8,
    /// The arm (0 A, 1 B).
    pub arm: u8,
    /// The table (0 material, 1 assembly; 255 none: a join, a gripper fault).
    pub table: u8,
    /// 1: the energies are given (a capture, a join).
    pub has_energy: u8,
    /// The workpiece at the latch or the gripper ([`NO_INDEX`]: none).
    pub part: u32,
    /// The slot of a release latch or a release ([`NO_INDEX`]: none).
    pub slot: u32,
    /// The part a join joined ([`NO_INDEX`]: none).
    pub to: u32,
    /// How far a capture's centering moved the table (m); 0 otherwise.
    pub offset_m: f64,
    /// How far it turned the table (rad, signed); 0 otherwise.
    pub offset_rad: f64,
    /// Kinetic energy of all bodies before the impact (J).
    pub ke_before: f64,
    /// Kinetic energy of all bodies after it (J).
    pub ke_after: f64,
}

impl PlantEventMsg {
    /// The event's kind.
    pub fn code(&self) -> Result<PlantEventCode, UnknownCode> {
        PlantEventCode::try_from(self.kind)
    }
}

/// One line of the supervisor's step log on [`services::STEP_LOG`]: a step's start or
/// end, an impulsive event, a hold, a re-plan; a row of `events.csv`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[type_name("float::StepLog::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct StepLog {
    /// Stamp of the estimate the supervisor acted on.
    pub stamp: Stamp,
    /// Time (s).
    pub t_s: f64,
    /// Rates `[vx, vy, omega]` of RS, MS, AS estimated then (m/s, rad/s).
    pub rates: [[f64; 3]; 3],
    /// Step index (0-based).
    pub step: u32,
    /// The step's primitive ([`Primitive`]); [`NO_PRIMITIVE`] after the last step.
    pub primitive: u8,
    /// Node 1..4 of a PDK/PDR; 0 none.
    pub node: u8,
    /// Reserved, zero.
    #[serde(skip)]
    pub _pad: [u8; 2],
    /// What happened (`start`, `end`, `dock-`, ...; UTF-8, NUL padded).
    #[serde(with = "super::text")]
    #[schemars(with = "String")]
    pub event: [u8; 96],
}

/// [`StepLog::primitive`] after the last step (`end` in `events.csv`).
pub const NO_PRIMITIVE: u8 = u8::MAX;

impl StepLog {
    /// The primitive's name as in `events.csv` (`S`, `PDK`, ...; `end` after the last
    /// step).
    pub fn primitive_name(&self) -> Result<&'static str, UnknownCode> {
        match self.primitive {
            NO_PRIMITIVE => Ok("end"),
            c => Primitive::try_from(c).map(Primitive::name),
        }
    }
}

impl Default for StepLog {
    fn default() -> Self {
        Self {
            stamp: Stamp::default(),
            t_s: 0.0,
            rates: [[0.0; 3]; 3],
            step: 0,
            primitive: 0,
            node: 0,
            _pad: [0; 2],
            event: [0; 96],
        }
    }
}

/// One cycle of one process on `float/<process>/timing`, published when the rig's
/// `[timing] record` is set: what `float bench` reads (all times
/// [`now_ns`](crate::rig::sys::now_ns); 0 = none).
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("float::TickRecord::v2")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
// A first-version record (in an older `run.mcap`) reads with the new fields 0.
#[serde(default)]
pub struct TickRecord {
    /// The hardware tick the cycle is for.
    pub tick: u64,
    /// The plant: when the tick was due. Others: 0.
    pub due_ns: u64,
    /// The cycle began: the plant woke for the tick; the others took their input.
    pub start_ns: u64,
    /// The input that ends this process's hop was taken: the plant, the valve command of
    /// this tick; the actuator, the supervisor's command of this tick; the others, their
    /// input (= `start_ns`). 0: it did not come in time.
    pub recv_ns: u64,
    /// The `sent_ns` stamped on the output (just before it was published).
    pub sent_ns: u64,
    /// The cycle's work: from taking the input to stamping the output (publishing not
    /// included: a woken subscriber may preempt the publisher). The plant: its whole
    /// busy time in the tick (frames, publishing, physics), the wait for the actuation
    /// excluded. Wall time: it counts the time others preempted the process.
    pub compute_ns: u64,
    /// CPU time the process's thread ran since its previous record (its CPU clock): its
    /// own cost of the cycle, the waits' system calls included.
    pub cpu_ns: u64,
    /// Time it was runnable but not running since its previous record (woken and waiting
    /// for the CPU, or preempted; the scheduler's `/proc/thread-self/schedstat`).
    pub runq_ns: u64,
    /// The plant's parts of the tick, wall time: making the frames, sending them, and
    /// the physics step with its records. Others: 0.
    pub parts_ns: [u64; 3],
}

/// The recorder's progress on [`services::RECORDER`] (history 1): in lockstep the plant
/// does not run more than [`RECORDER_LAG`] ticks ahead of it.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("float::RecorderProgress::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct RecorderProgress {
    /// When it was published (`tick` = the plant ticks recorded whole).
    pub stamp: Stamp,
    /// Samples recorded, all services.
    pub samples: u64,
    /// Samples known lost (gaps in a per-tick service's ticks, all services).
    pub lost: u64,
    /// Bytes written to `run.mcap`.
    pub bytes: u64,
    /// When the files were last flushed ([`now_ns`](crate::rig::sys::now_ns)).
    pub flushed_ns: u64,
}

/// How many ticks the plant may run ahead of the recorder in lockstep (well within the
/// subscribers' buffers of 64).
pub const RECORDER_LAG: u64 = 16;
