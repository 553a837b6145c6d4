//! Bounds on every number, count and duration of a scenario, and why each is what it is.
//!
//! Two kinds of reasons set them. **What the facility can be**: a granite table of a few
//! metres, air-bearing units of a kilogram to a tonne that float on the gas of their tank
//! for well under two hours, workpieces that a gripper picks. **What the machine can
//! take**: `float plan` must plan any valid scenario in well under a minute, in bounded
//! memory, and write a record a disk takes. The planner's work and memory are
//! (measured on the 2-core VM in the dev profile; release is about 8 times faster: one
//! self-motion step is 0.36 us there):
//!
//! - per integration step of self motion: 3 momentum solves (~3 us) and one `f64` kept
//!   in the plan (the base angle); per integration step of a propulsion: one nozzle
//!   allocation, about ten times over when a propulsion is stretched (the growth and
//!   bisection search). Both are bounded by [`MAX_INTEGRATION_STEPS`].
//! - per 0.1 s of simulated time (the granite check): one state of the world, linear in
//!   the workpieces plus the square of the longest chain of joined parts (at most
//!   [`MAX_WORKPIECES`]): ~16 us for 256 loose parts. Bounded by [`MAX_SIMULATED_TIME`].
//! - per step: a few segments (each a copy of the world: ~40 bytes per workpiece) and
//!   impulses (two lists of every body: ~56 bytes per body); bounded by [`MAX_STEPS`].
//!
//! The costliest plans within the bounds (`shared/tests/bounds.rs`, ignored by default)
//! take 35 s (1e7 self-motion steps at 0.1 ms, 64 parts, 7200 s simulated) and 13 s (a
//! propulsion of weak nozzles stretched to 626 s at 0.1 ms) in the dev profile, with a
//! peak of 80 MB (the base angles).

/// Largest scenario file (bytes): 4 MiB. The largest scenario within every count bound
/// (64 workpieces of 64 vertices and 16 features, 2 x 256 slots, 2000 steps) is under
/// 1 MB of TOML; the parser holds about 60 bytes per byte of text, so 4 MiB is at most
/// ~250 MB while parsing. A longer file is refused before it is parsed.
pub const MAX_TEXT_BYTES: usize = 4 << 20;

/// Most problems reported for one file; the rest are counted.
pub const MAX_PROBLEMS: usize = 100;

/// Longest echoed text (a value, a name, a line) in a message, in characters; longer
/// text is cut and its length given.
pub const MAX_ECHO: usize = 80;

/// Longest name (workpiece, slot, feature, scenario), in characters. Names go into CSV
/// files and folder names: letters, digits, `_` and `-` only.
pub const MAX_NAME_LEN: usize = 32;

/// Most workpieces: 64. A lab granite's tables hold a few dozen bar-sized parts; the
/// planner's work per instant is linear in the parts and quadratic in the longest chain
/// of joined parts, which is shorter than this.
pub const MAX_WORKPIECES: usize = 64;

/// Most slots on one table: 256 (empty slots are cheap: one lookup per docking).
pub const MAX_SLOTS: usize = 256;

/// Most join features on one workpiece.
pub const MAX_FEATURES: usize = 16;

/// Most vertices of one outline: 64 (a circle of 64 sides is within 0.12 % of its area).
/// Outline checks are quadratic in the vertices of one outline, so linear in the file.
pub const MAX_VERTICES: usize = 64;

/// Most steps of a sequence: 2000 (on average 3.6 s each over [`MAX_SIMULATED_TIME`]).
pub const MAX_STEPS: usize = 2000;

/// Most joint-space waypoints of one self motion.
pub const MAX_VIA: usize = 100;

/// Longest simulated time of a scenario (s): 2 h. An air-bearing unit floats and pushes
/// with the gas of its tank, which lasts tens of minutes; this is the requested durations'
/// sum at load time and the planned time (stretched propulsions included) in the planner.
pub const MAX_SIMULATED_TIME: f64 = 7200.0;

/// Longest duration of one step (s): a self motion's legs together, a propulsion, a
/// wait, and `max_propulsion_duration`. Half an hour: a quarter of the scenario's time.
pub const MAX_STEP_DURATION: f64 = 1800.0;

/// Longest dwell between a docking and the pickup or release (s). The dwell stands for the
/// prismatic lift joint's stroke, a few seconds.
pub const MAX_DWELL: f64 = 60.0;

/// Most integration steps of a scenario: the duration of its self motions and
/// propulsions divided by `integration_step`, 1e7: the whole of [`MAX_SIMULATED_TIME`] at
/// the default 1 ms step, 1000 s at 0.1 ms. Self motion keeps one base angle per step
/// (80 MB at the bound) and costs ~3 us a step (30 s, dev profile); a propulsion is one
/// allocation per step per candidate duration.
pub const MAX_INTEGRATION_STEPS: f64 = 1e7;

/// The range of `settings.integration_step` (s). Finer than 0.1 ms gains nothing: 1 ms
/// and 0.1 ms already agree to 2e-14 rad; coarser than 0.1 s misses the joint paths.
pub const INTEGRATION_STEP: [f64; 2] = [1e-4, 0.1];

/// The range of `settings.output_step` (s); the record's size bounds it further
/// ([`MAX_RECORD_BYTES`]).
pub const OUTPUT_STEP: [f64; 2] = [1e-4, 10.0];

/// Largest record `float plan` may write (bytes, estimated): 2 GB. The record holds one
/// row of about [`RECORD_ROW_BYTES`] per body, system and thrust file per output instant.
pub const MAX_RECORD_BYTES: f64 = 2e9;

/// Estimated size of one CSV row of the record (bytes): ten numbers of up to 18 digits;
/// the default scenario's record has 123 bytes a row (checked in `shared/tests/bounds.rs`).
pub const RECORD_ROW_BYTES: f64 = 160.0;

/// Mass of an air-bearing unit, the robot base or a bare table (kg): from 1 kg (three
/// pads and a frame) to a tonne (the load a lab granite's pads carry).
pub const UNIT_MASS: [f64; 2] = [1.0, 1000.0];

/// Mass of one link of an arm (kg).
pub const LINK_MASS: [f64; 2] = [0.01, 100.0];

/// Mass of a workpiece (kg): from a gram to what a planar arm lifts out of a groove.
pub const WORKPIECE_MASS: [f64; 2] = [0.001, 100.0];

/// Smallest area of a unit's outline (m^2): 10 x 10 cm, the least that carries three air
/// pads.
pub const MIN_UNIT_AREA: f64 = 0.01;

/// Smallest area of a workpiece's outline (m^2): 1 cm^2, the least a gripper grasps.
pub const MIN_WORKPIECE_AREA: f64 = 1e-4;

/// Lower bound of a centroidal inertia, as a fraction of the inertia of the outline as a
/// uniform plate of the same mass: a tenth, the inertia of the plate shrunk to 32 % of
/// its size. No real unit is that compact: its pads, tank and frame spread to its
/// edges. The upper bound needs no factor: no mass distribution within the outline
/// exceeds `mass * r^2`, `r` the distance from the centre of mass to the outline's
/// farthest vertex (a uniform plate has a third to a half of it).
pub const INERTIA_PLATE_FRACTION: f64 = 0.1;

/// Length of a link (m).
pub const LINK_LENGTH: [f64; 2] = [1e-3, 2.0];

/// Largest side of the granite (m): the largest lapped granite blocks are under 10 m.
pub const MAX_GRANITE_SIDE: f64 = 20.0;

/// Largest coordinate of any position (m), in F or in a unit's frame.
pub const MAX_COORD: f64 = 100.0;

/// Largest angle of a pose, a joint angle or a joint limit (degrees): one turn.
pub const MAX_ANGLE_DEG: f64 = 360.0;

/// Fastest speed of a unit's centre of mass (m/s): it crosses a 3.6 m granite in 3.6 s.
pub const MAX_SPEED: f64 = 1.0;

/// Fastest turn of a unit (deg/s): a quarter turn a second.
pub const MAX_TURN_RATE_DEG: f64 = 90.0;

/// Thrust of one nozzle (N): cold-gas nozzles of an air-bearing unit give 0.1 to 10 N.
pub const NOZZLE_THRUST: [f64; 2] = [1e-3, 100.0];

/// Largest docking tolerance of a plain `D` step (m) and its angle (degrees): farther
/// is not a docking.
pub const MAX_DOCK_TOLERANCE: f64 = 0.1;
/// See [`MAX_DOCK_TOLERANCE`].
pub const MAX_DOCK_ANGLE_TOLERANCE_DEG: f64 = 10.0;

/// Two slots of a table closer than this (m) are at the same pose.
pub const MIN_SLOT_SEPARATION: f64 = 1e-3;

/// Two bulbs of a unit closer than this (m) cannot tell the unit's angle on the PSD.
pub const MIN_BULB_SEPARATION: f64 = 0.01;

/// Overlap shallower than this (m) is touching: parts side by side in their slots, units
/// edge to edge.
pub const TOUCH: f64 = 1e-6;

/// How far a feature or a grasp point may lie outside its workpiece's outline (m).
pub const FEATURE_OFFSET: f64 = 1e-3;
