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
    /// Plant ground truth after every physics step (`[plant] truth = "physics"` only): a
    /// `Truth` per step, stamped with the tick being integrated and the step's end time.
    pub const TRUTH_PHYSICS: &str = "float/plant/truth_physics";
    /// What the plant applied and integrated each tick.
    pub const PLANT_TICK: &str = "float/plant/tick";
    /// The plant's events (captures, pickups, releases, joins).
    pub const PLANT_EVENTS: &str = "float/plant/events";
    /// The supervisor's step log.
    pub const STEP_LOG: &str = "float/sup/log";
    /// The recorder's progress.
    pub const RECORDER: &str = "float/recorder/progress";
    /// Every data service above (each process's health and timing apart).
    pub const ALL: [&str; 15] = [
        HW_PSD,
        HW_ENCODERS,
        HW_VALVES,
        HW_SERVOS,
        BULBS,
        STATE,
        COMMAND,
        SUPERVISOR,
        MEMBERSHIP,
        TRUTH,
        TRUTH_PHYSICS,
        PLANT_TICK,
        PLANT_EVENTS,
        STEP_LOG,
        RECORDER,
    ];
    /// Status of a process: `float/<process>/health`.
    pub fn health(process: &str) -> String {
        format!("float/{process}/health")
    }
    /// Per-tick timing records of a process: `float/<process>/timing`.
    pub fn timing(process: &str) -> String {
        format!("float/{process}/timing")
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
    /// [`services::TRUTH_PHYSICS`].
    pub const TRUTH_PHYSICS: Topic<Truth> = Topic::new(services::TRUTH_PHYSICS);

    /// See [`services::PLANT_TICK`].
    pub const PLANT_TICK: Topic<PlantTick> = Topic::new(services::PLANT_TICK);
    /// See [`services::PLANT_EVENTS`].
    pub const PLANT_EVENTS: Topic<PlantEventMsg> = Topic::new(services::PLANT_EVENTS);
    /// See [`services::STEP_LOG`].
    pub const STEP_LOG: Topic<StepLog> = Topic::new(services::STEP_LOG);
    /// See [`services::RECORDER`].
    pub const RECORDER: Topic<RecorderProgress> = Topic::new(services::RECORDER);

    /// The health of `process`.
    pub fn health(process: &str) -> Topic<Health> {
        Topic::named(services::health(process))
    }

    /// The per-tick timing records of `process`.
    pub fn timing(process: &str) -> Topic<TickRecord> {
        Topic::named(services::timing(process))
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
    Truth,
    PlantTick,
    PlantEventMsg,
    StepLog,
    RecorderProgress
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

    /// The primitive of a name ([`Primitive::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        (0..=7u8)
            .filter_map(|c| Primitive::try_from(c).ok())
            .find(|p| p.name() == name)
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
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("float::Stamp::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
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

impl Stamp {
    /// The stamp of tick `tick` of a clock started at 0 with period `period_ns`, not sent
    /// yet (`sent_ns` 0): what a simulated or replayed boundary stamps.
    pub const fn of_tick(tick: u64, period_ns: u64) -> Self {
        Self {
            tick,
            tick_ns: tick * period_ns,
            sent_ns: 0,
        }
    }
}

mod boundary;
mod control;
mod record;

pub use boundary::*;
pub use control::*;
pub use record::*;

/// Writes `s` into a fixed message field, truncated at a character boundary.
pub fn set_msg(field: &mut [u8; 96], s: &str) {
    *field = [0; 96];
    let mut n = s.len().min(96);
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    field[..n].copy_from_slice(&s.as_bytes()[..n]);
}

/// Serde of the fixed message fields as text, the NUL padding dropped (so a JSON record
/// of a payload shows `"msg": "step 3 of 9"`).
mod text {
    use serde::Deserialize;

    pub fn serialize<S: serde::Serializer>(f: &[u8; 96], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&super::msg(f))
    }

    pub fn deserialize<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[u8; 96], D::Error> {
        let s = String::deserialize(d)?;
        let mut f = [0; 96];
        super::set_msg(&mut f, &s);
        Ok(f)
    }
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
        assert_eq!(size_of::<Estimate>(), 24 + 72 + 72 + 144 + 96 + 24 + 8 + 16);
        assert_eq!(size_of::<SupervisorCommand>(), 24 + 64 + 96 + 8);
        assert_eq!(size_of::<SupervisorStatus>(), 24 + 8 + 8 + 16 + 8 + 96);
        assert_eq!(size_of::<Health>(), 24 + 48 + 8 + 96);
        assert_eq!(
            size_of::<Truth>(),
            24 + 8 + 8 * 8 * MAX_BODIES + 8 * 8 * 3 + 8 + 32
        );
        assert_eq!(
            size_of::<PlantTick>(),
            24 + 8 + 32 + 32 + 64 + 8 + 64 + 128 + 8
        );
        assert_eq!(size_of::<PlantEventMsg>(), 24 + 8 + 4 + 12 + 4 * 8);
        assert_eq!(size_of::<StepLog>(), 24 + 8 + 72 + 8 + 96);
        assert_eq!(size_of::<TickRecord>(), 88);
        assert_eq!(size_of::<RecorderProgress>(), 24 + 32);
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
