//! The control path's payloads between the rig's own processes: bulbs, estimates,
//! commands, the supervisor's status and membership, and every process's health.

use iceoryx2::prelude::ZeroCopySend;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::*;

/// Bulb positions on the granite table, from the PSD acquisition on [`services::BULBS`].
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("float::Bulbs::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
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
    #[serde(skip)]
    pub _pad: u32,
}

/// The estimator's output on [`services::STATE`].
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("float::Estimate::v2")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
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
    /// Bulb samples lost so far (a bulb the PSD did not see).
    pub bulbs_lost: u64,
    /// Bulb samples rejected as outliers so far.
    pub outliers: u64,
}

/// Supervisor commands to the actuator on [`services::COMMAND`].
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("float::SupervisorCommand::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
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
    #[serde(skip)]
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
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[type_name("float::SupervisorStatus::v2")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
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
    /// Reserved, zero (explicit up to `event_tick`'s alignment: v1 left 4 bytes of
    /// implicit padding here, undefined on the wire).
    #[serde(skip)]
    pub _pad: [u8; 5],
    /// Tick at which the last event happened.
    pub event_tick: u64,
    /// A short message (UTF-8, NUL padded).
    #[serde(with = "super::text")]
    #[schemars(with = "String")]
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
            _pad: [0; 5],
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
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema)]
#[type_name("float::Health::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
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
    #[serde(skip)]
    pub _pad: [u8; 7],
    /// A short message (UTF-8, NUL padded).
    #[serde(with = "super::text")]
    #[schemars(with = "String")]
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
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("float::Membership::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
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
    #[serde(skip)]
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
