//! The hardware boundary's payloads: what a testbed driver (or the plant) serves. The
//! frames of the sensors come in once per tick; the commands of the actuators go out.

use iceoryx2::prelude::ZeroCopySend;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::*;

/// One raw PSD frame: electrode voltages per bulb. Published by the plant or a PSD driver
/// on [`services::HW_PSD`] once per tick.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("float::PsdFrame::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct PsdFrame {
    /// Tick stamp.
    pub stamp: Stamp,
    /// Electrode voltages `[x1, x2, y1, y2]` per bulb (V).
    pub volts: [[f32; 4]; MAX_BULBS],
    /// Bit per bulb: the spot was seen (on the detector, bright enough).
    pub seen: u32,
    /// Reserved, zero.
    #[serde(skip)]
    pub _pad: u32,
}

/// Encoder counts and switch states. Published by the plant or the motion board driver
/// on [`services::HW_ENCODERS`] once per tick.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("float::EncoderFrame::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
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
    #[serde(skip)]
    pub _pad: [u8; 3],
}

/// Valve timings for one period: each valve opens at the start of the period for
/// `on_ns`. Consumed by the plant or the valve driver on [`services::HW_VALVES`].
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("float::ValveCommand::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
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
    #[serde(skip)]
    pub _pad: [u8; 3],
}

/// Servo, prismatic and gripper commands. Consumed by the plant or the motion board
/// driver on [`services::HW_SERVOS`].
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[type_name("float::ServoCommand::v1")]
#[derive(bytemuck::Pod, bytemuck::Zeroable)]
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
    #[serde(skip)]
    pub _pad: [u8; 3],
}
