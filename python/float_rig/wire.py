"""The hardware boundary's wire types, as ctypes mirrors of the rig's `#[repr(C)]` payloads.

Each class has the exact iceoryx2 type name of its Rust type (`type_name()`), so a port
opened with it connects to the rig's services, and iceoryx2 refuses one whose name,
size or alignment differ. Field for field, these match `shared/src/wire/boundary.rs`; a
test of the rig (`tests/driver.rs`) checks every size, alignment and offset against the
Rust types and decodes golden bytes written by Rust.
"""

import ctypes

MAX_BULBS = 6
"""Bulbs the PSD sees: robot 0-1, material table 2-3, assembly table 4-5."""
JOINTS = 6
"""Revolute joints: `[q1A, q2A, q3A, q1B, q2B, q3B]`."""
NOZZLES = 8
"""Nozzles: four per quad-thruster, arm A's then arm B's side."""


class Stamp(ctypes.Structure):
    """The tick a sample derives from, that tick's time, and its send time (ns)."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("tick_ns", ctypes.c_uint64),
        ("sent_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "float::Stamp::v1"


class PsdFrame(ctypes.Structure):
    """One raw PSD frame: electrode voltages `[x1, x2, y1, y2]` (V) per bulb, a bit per
    bulb seen. Published by the PSD driver on `float/hw/psd` once per tick, after the
    encoder frame."""

    _fields_ = [
        ("stamp", Stamp),
        ("volts", (ctypes.c_float * 4) * MAX_BULBS),
        ("seen", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "float::PsdFrame::v1"


class EncoderFrame(ctypes.Structure):
    """Joint encoder counts, prismatic joints (0 up, 1 down), grippers (0 open, 1
    closed), latched bits (A = 1, B = 2). Published by the motion board's driver on
    `float/hw/encoders` once per tick, first."""

    _fields_ = [
        ("stamp", Stamp),
        ("counts", ctypes.c_int32 * JOINTS),
        ("prismatic", ctypes.c_uint8 * 2),
        ("gripper", ctypes.c_uint8 * 2),
        ("latched", ctypes.c_uint8),
        ("_pad", ctypes.c_uint8 * 3),
    ]

    @staticmethod
    def type_name() -> str:
        return "float::EncoderFrame::v1"


class ValveCommand(ctypes.Structure):
    """Valve timings for one period: each valve opens at the period's start for
    `on_ns`; `safe` is 1 in the actuator's safe state. Read by the valve driver on
    `float/hw/valves`, one per tick."""

    _fields_ = [
        ("stamp", Stamp),
        ("on_ns", ctypes.c_uint32 * NOZZLES),
        ("period_ns", ctypes.c_uint32),
        ("safe", ctypes.c_uint8),
        ("_pad", ctypes.c_uint8 * 3),
    ]

    @staticmethod
    def type_name() -> str:
        return "float::ValveCommand::v1"


class ServoCommand(ctypes.Structure):
    """Joint setpoints (rad) and rate feed-forward (rad/s), hold, prismatic and gripper
    commands. Read by the motion board's driver on `float/hw/servos`, one per tick,
    published before the valves."""

    _fields_ = [
        ("stamp", Stamp),
        ("q_set", ctypes.c_double * JOINTS),
        ("qd_ff", ctypes.c_double * JOINTS),
        ("hold", ctypes.c_uint8),
        ("prismatic", ctypes.c_uint8 * 2),
        ("gripper", ctypes.c_uint8 * 2),
        ("_pad", ctypes.c_uint8 * 3),
    ]

    @staticmethod
    def type_name() -> str:
        return "float::ServoCommand::v1"


BOUNDARY_TYPES = [Stamp, PsdFrame, EncoderFrame, ValveCommand, ServoCommand]
"""Every type of the boundary, for layout checks."""

HW_PSD = "float/hw/psd"
HW_ENCODERS = "float/hw/encoders"
HW_VALVES = "float/hw/valves"
HW_SERVOS = "float/hw/servos"

SUBSCRIBER_BUFFER = 64
"""Samples each subscriber of a boundary service buffers (a full buffer loses its
oldest sample, never blocks the publisher)."""
HISTORY = 0
"""The boundary services keep no history for late subscribers."""


def ready(service: str) -> str:
    """The event service beside `service`: every publish is followed by a notify on it,
    which wakes the subscribers."""
    return service + ".ready"


def same_valves(a: ValveCommand, b: ValveCommand) -> bool:
    """Whether two valve commands decide the same (send times aside)."""
    return (
        list(a.on_ns) == list(b.on_ns)
        and a.safe == b.safe
        and a.stamp.tick == b.stamp.tick
    )


def same_servos(a: ServoCommand, b: ServoCommand) -> bool:
    """Whether two servo commands decide the same (send times aside)."""
    return (
        list(a.q_set) == list(b.q_set)
        and list(a.qd_ff) == list(b.qd_ff)
        and a.hold == b.hold
        and list(a.prismatic) == list(b.prismatic)
        and list(a.gripper) == list(b.gripper)
    )
