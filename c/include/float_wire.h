/*
 * float_wire.h: the FLOAT rig's hardware boundary, for drivers in C.
 *
 * Generated from shared/src/wire/mod.rs and shared/src/wire/boundary.rs by
 * tests/cheader.rs (`FLOAT_BLESS=1 cargo test --test driver` rewrites it; the test
 * fails while it differs). Do not edit.
 *
 * Each struct is the #[repr(C)] payload of the same name; open its iceoryx2 service
 * with the type name FLOAT_<NAME>_TYPE_NAME, its size and alignment. Publish the
 * encoder frame, then the PSD frame, of tick k with stamp.tick = k, each publish
 * followed by a notify on "<service>.ready"; apply the commands whose stamp.tick
 * is k. Subscriber buffer 64, history 0, safe overflow.
 */

#ifndef FLOAT_WIRE_H
#define FLOAT_WIRE_H

#include <stdint.h>

#define FLOAT_MAX_BULBS 6
#define FLOAT_JOINTS 6
#define FLOAT_NOZZLES 8

#define FLOAT_SERVICE_HW_PSD "float/hw/psd"
#define FLOAT_SERVICE_HW_ENCODERS "float/hw/encoders"
#define FLOAT_SERVICE_HW_VALVES "float/hw/valves"
#define FLOAT_SERVICE_HW_SERVOS "float/hw/servos"
#define FLOAT_SUBSCRIBER_BUFFER 64
#define FLOAT_HISTORY 0

/**
 * The hardware tick a sample derives from, and when it was sent.
 */
typedef struct float_Stamp {
    /**
     * Sequence number of the hardware tick (starts at 0, +1 per tick).
     */
    uint64_t tick;
    /**
     * Time of that tick on the rig clock (ns): monotonic in `realtime`, simulated in
     * `lockstep`.
     */
    uint64_t tick_ns;
    /**
     * Monotonic time when this sample was published (ns), for hop latencies.
     */
    uint64_t sent_ns;
} float_Stamp;

#define FLOAT_STAMP_TYPE_NAME "float::Stamp::v1"
_Static_assert(sizeof(float_Stamp) == 24, "float_Stamp differs from the Rust layout");

/**
 * One raw PSD frame: electrode voltages per bulb. Published by the plant or a PSD driver
 * on `services::HW_PSD` once per tick.
 */
typedef struct float_PsdFrame {
    /**
     * Tick stamp.
     */
    float_Stamp stamp;
    /**
     * Electrode voltages `[x1, x2, y1, y2]` per bulb (V).
     */
    float volts[FLOAT_MAX_BULBS][4];
    /**
     * Bit per bulb: the spot was seen (on the detector, bright enough).
     */
    uint32_t seen;
    /**
     * Reserved, zero.
     */
    uint32_t _pad;
} float_PsdFrame;

#define FLOAT_PSDFRAME_TYPE_NAME "float::PsdFrame::v1"
_Static_assert(sizeof(float_PsdFrame) == 128, "float_PsdFrame differs from the Rust layout");

/**
 * Encoder counts and switch states. Published by the plant or the motion board driver
 * on `services::HW_ENCODERS` once per tick.
 */
typedef struct float_EncoderFrame {
    /**
     * Tick stamp.
     */
    float_Stamp stamp;
    /**
     * Joint encoder counts, `[q1A, q2A, q3A, q1B, q2B, q3B]`.
     */
    int32_t counts[FLOAT_JOINTS];
    /**
     * Prismatic joint positions per arm: 0 up, 1 down.
     */
    uint8_t prismatic[2];
    /**
     * Gripper states per arm: 0 open, 1 closed.
     */
    uint8_t gripper[2];
    /**
     * Bit per arm (A = 1, B = 2): the gripper's latch has captured its target.
     */
    uint8_t latched;
    /**
     * Reserved, zero.
     */
    uint8_t _pad[3];
} float_EncoderFrame;

#define FLOAT_ENCODERFRAME_TYPE_NAME "float::EncoderFrame::v1"
_Static_assert(sizeof(float_EncoderFrame) == 56, "float_EncoderFrame differs from the Rust layout");

/**
 * Valve timings for one period: each valve opens at the start of the period for
 * `on_ns`. Consumed by the plant or the valve driver on `services::HW_VALVES`.
 */
typedef struct float_ValveCommand {
    /**
     * Stamp of the tick this command answers.
     */
    float_Stamp stamp;
    /**
     * On-time of each valve from the period start (ns); 0 = closed.
     */
    uint32_t on_ns[FLOAT_NOZZLES];
    /**
     * The period these timings are for (ns).
     */
    uint32_t period_ns;
    /**
     * 1 when the actuator is in its safe state (all closed, joints held).
     */
    uint8_t safe;
    /**
     * Reserved, zero.
     */
    uint8_t _pad[3];
} float_ValveCommand;

#define FLOAT_VALVECOMMAND_TYPE_NAME "float::ValveCommand::v1"
_Static_assert(sizeof(float_ValveCommand) == 64, "float_ValveCommand differs from the Rust layout");

/**
 * Servo, prismatic and gripper commands. Consumed by the plant or the motion board
 * driver on `services::HW_SERVOS`.
 */
typedef struct float_ServoCommand {
    /**
     * Stamp of the tick this command answers.
     */
    float_Stamp stamp;
    /**
     * Joint position setpoints (rad).
     */
    double q_set[FLOAT_JOINTS];
    /**
     * Joint rate feedforward (rad/s).
     */
    double qd_ff[FLOAT_JOINTS];
    /**
     * 1: hold the joints where they are (setpoints ignored).
     */
    uint8_t hold;
    /**
     * Prismatic joints per arm: 0 up, 1 down.
     */
    uint8_t prismatic[2];
    /**
     * Grippers per arm: 0 open, 1 closed.
     */
    uint8_t gripper[2];
    /**
     * Reserved, zero.
     */
    uint8_t _pad[3];
} float_ServoCommand;

#define FLOAT_SERVOCOMMAND_TYPE_NAME "float::ServoCommand::v1"
_Static_assert(sizeof(float_ServoCommand) == 128, "float_ServoCommand differs from the Rust layout");

#endif /* FLOAT_WIRE_H */
