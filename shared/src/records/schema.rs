//! Every file schema of a record folder, in one place: the row types and their tables.
//!
//! A plan's record and a run's share `bodies.csv`, `systems.csv`, `thrust.csv`,
//! `events.csv` and `shapes.csv` with the same schemas; a run adds its own (estimates,
//! actuation, plant events, replay). All SI, angles in radians, in the granite's frame F.

use serde::{Deserialize, Serialize};

use super::table::Table;

/// One rigid body (or one system) at one time: `bodies.csv`, `systems.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyRow {
    /// Time (s).
    pub t: f64,
    /// Body name (`base`, `A1`.., `MS`, `AS`, `W1`..) or system (`RS`, `MS`, `AS`).
    pub name: String,
    /// Mass (kg).
    pub mass: f64,
    /// Centroidal inertia (kg m^2).
    pub inertia: f64,
    /// Centre of mass, x (m).
    pub x: f64,
    /// Centre of mass, y (m).
    pub y: f64,
    /// Frame angle, unwrapped (rad).
    pub theta: f64,
    /// Velocity of the centre of mass, x (m/s).
    pub vx: f64,
    /// Velocity of the centre of mass, y (m/s).
    pub vy: f64,
    /// Angular rate (rad/s).
    pub omega: f64,
}

impl BodyRow {
    /// `[mass, inertia, x, y, theta, vx, vy, omega]`.
    pub fn values(&self) -> [f64; 8] {
        [
            self.mass,
            self.inertia,
            self.x,
            self.y,
            self.theta,
            self.vx,
            self.vy,
            self.omega,
        ]
    }

    /// A row of `name` at `t` from `[mass, inertia, x, y, theta, vx, vy, omega]`.
    pub fn from_values(t: f64, name: &str, v: &[f64; 8]) -> Self {
        Self {
            t,
            name: name.to_string(),
            mass: v[0],
            inertia: v[1],
            x: v[2],
            y: v[3],
            theta: v[4],
            vx: v[5],
            vy: v[6],
            omega: v[7],
        }
    }
}

/// Every rigid body at every output time.
pub const BODIES: Table<BodyRow> = Table::new(
    "bodies.csv",
    &[
        "t", "body", "mass", "inertia", "x", "y", "theta", "vx", "vy", "omega",
    ],
);

/// `bodies_physics.csv` of a run with `[plant] truth = "physics"`: every body after every
/// physics step, the columns of [`BODIES`] (`t` the step's end).
pub const BODIES_PHYSICS: Table<BodyRow> = Table::new(
    "bodies_physics.csv",
    &[
        "t", "body", "mass", "inertia", "x", "y", "theta", "vx", "vy", "omega",
    ],
);

/// The systems RS, MS, AS: their `X`, rates, mass and inertia.
pub const SYSTEMS: Table<BodyRow> = Table::new(
    "systems.csv",
    &[
        "t", "system", "mass", "inertia", "x", "y", "theta", "vx", "vy", "omega",
    ],
);

/// The thrust of the two quad-thrusters: `thrust.csv`.
///
/// In a plan, the force at time `t` (at the end of a propulsion two rows share the time:
/// just before, then after); in a run, the force averaged over the tick that starts at
/// `t`. The point of action is where the force acts in F.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThrustRow {
    /// Time (s).
    pub t: f64,
    /// Force of thruster 1 in F, x (N).
    pub f1x: f64,
    /// Force of thruster 1 in F, y (N).
    pub f1y: f64,
    /// Force of thruster 2 in F, x (N).
    pub f2x: f64,
    /// Force of thruster 2 in F, y (N).
    pub f2y: f64,
    /// Point of action of thruster 1 in F, x (m).
    pub t1x: f64,
    /// Point of action of thruster 1 in F, y (m).
    pub t1y: f64,
    /// Point of action of thruster 2 in F, x (m).
    pub t2x: f64,
    /// Point of action of thruster 2 in F, y (m).
    pub t2y: f64,
}

/// The thrusters' forces and points of action.
pub const THRUST: Table<ThrustRow> = Table::new(
    "thrust.csv",
    &["t", "f1x", "f1y", "f2x", "f2y", "t1x", "t1y", "t2x", "t2y"],
);

/// The thrust of each nozzle: `nozzles.csv` (n1-n4 thruster 1: +u, -u, +perp u, -perp u;
/// n5-n8 thruster 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NozzleRow {
    /// Time (s).
    pub t: f64,
    /// Thrust of each nozzle (N).
    pub n: [f64; 8],
}

/// Nozzle thrusts.
pub const NOZZLES: Table<NozzleRow> = Table::new(
    "nozzles.csv",
    &["t", "n1", "n2", "n3", "n4", "n5", "n6", "n7", "n8"],
);

/// A step's start and end and the impulsive events, with the rates of RS, MS, AS:
/// `events.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRow {
    /// Time (s).
    pub t: f64,
    /// Step index (0-based).
    pub step: usize,
    /// The step's primitive (`S`, `P`, `PDK`, ...).
    pub primitive: String,
    /// What happened (`start`, `end`, `dock-`, `dock+`, `pickup+`, ...).
    pub event: String,
    /// Node 1..4 of a PDK/PDR (1 start, 2 just before docking, 3 just before pickup or
    /// release, 4 just after); empty otherwise.
    pub node: Option<u8>,
    /// Rates `[vx, vy, omega]` of RS, MS, AS (m/s, rad/s).
    pub rates: [[f64; 3]; 3],
}

/// Step events.
pub const EVENTS: Table<EventRow> = Table::new(
    "events.csv",
    &[
        "t",
        "step",
        "primitive",
        "event",
        "node",
        "rs_vx",
        "rs_vy",
        "rs_omega",
        "ms_vx",
        "ms_vy",
        "ms_omega",
        "as_vx",
        "as_vy",
        "as_omega",
    ],
);

/// One vertex of a body's outline, relative to its centre of mass in its frame
/// (`granite`: corners in F): `shapes.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShapeRow {
    /// Body name.
    pub body: String,
    /// Vertex index.
    pub vertex: usize,
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
}

/// Outlines.
pub const SHAPES: Table<ShapeRow> = Table::new("shapes.csv", &["body", "vertex", "x", "y"]);

/// One system's estimate: `[x, y, theta, vx, vy, omega]` and the standard deviations of
/// `[x, y, theta]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SystemEstimate {
    /// `X` and rates (m, rad, m/s, rad/s).
    pub state: [f64; 6],
    /// Standard deviations of x, y, theta (m, rad).
    pub sigma: [f64; 3],
}

/// The estimator's output per tick: `estimates.csv` of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EstimateRow {
    /// Time of the tick (s).
    pub t: f64,
    /// The tick.
    pub tick: u64,
    /// Bit per system: valid (RS 1, MS 2, AS 4).
    pub valid: u32,
    /// RS, MS, AS.
    pub systems: [SystemEstimate; 3],
    /// Bulb readings lost so far.
    pub bulbs_lost: u64,
    /// Bulb readings rejected as outliers so far.
    pub outliers: u64,
}

/// Estimates.
pub const ESTIMATES: Table<EstimateRow> = Table::new(
    "estimates.csv",
    &[
        "t",
        "tick",
        "valid",
        "rs_x",
        "rs_y",
        "rs_theta",
        "rs_vx",
        "rs_vy",
        "rs_omega",
        "rs_sx",
        "rs_sy",
        "rs_stheta",
        "ms_x",
        "ms_y",
        "ms_theta",
        "ms_vx",
        "ms_vy",
        "ms_omega",
        "ms_sx",
        "ms_sy",
        "ms_stheta",
        "as_x",
        "as_y",
        "as_theta",
        "as_vx",
        "as_vy",
        "as_omega",
        "as_sx",
        "as_sy",
        "as_stheta",
        "bulbs_lost",
        "outliers",
    ],
);

/// What the hardware applied over one tick: `actuation.csv` of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActuationRow {
    /// The tick.
    pub tick: u64,
    /// Its start (s).
    pub t: f64,
    /// The tick the applied valve command answered.
    pub cmd_tick: u64,
    /// 1: the commands of this tick came in time (or, in realtime, recent enough).
    pub fresh: u8,
    /// 1: the dead-man's closed valves and held joints.
    pub safe: u8,
    /// Valve-seconds open over the tick (sum of the 8 nozzles).
    pub valves_open_s: f64,
    /// 1: the joints were held.
    pub joints_held: u8,
}

/// Actuation applied.
pub const ACTUATION: Table<ActuationRow> = Table::new(
    "actuation.csv",
    &[
        "tick",
        "t",
        "cmd_tick",
        "fresh",
        "safe",
        "valves_open_s",
        "joints_held",
    ],
);

/// One event of the plant (a capture, a pickup, a release, a join): `plant_events.csv`
/// of a run. One value per field; what does not apply to the event is empty.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantEventRow {
    /// Time of the physics step it happened in (s).
    pub t: f64,
    /// The tick.
    pub tick: u64,
    /// What happened: `capture`, `pickup`, `release`, `unlatch`, `join`, `gripper_fault`.
    pub event: String,
    /// The arm (`A`, `B`).
    pub arm: String,
    /// The table (`MS` material, `AS` assembly).
    pub table: Option<String>,
    /// The workpiece at the latch or gripper.
    pub part: Option<String>,
    /// The slot (of a release latch or a release).
    pub slot: Option<u32>,
    /// The part a join joined.
    pub to: Option<String>,
    /// How far a capture's centering moved the table (m).
    pub offset_m: Option<f64>,
    /// How far it turned the table (rad, signed).
    pub offset_rad: Option<f64>,
    /// Kinetic energy of all bodies before the impact (J).
    pub ke_before_j: Option<f64>,
    /// Kinetic energy after it (J).
    pub ke_after_j: Option<f64>,
}

/// The plant's events.
pub const PLANT_EVENTS: Table<PlantEventRow> = Table::new(
    "plant_events.csv",
    &[
        "t",
        "tick",
        "event",
        "arm",
        "table",
        "part",
        "slot",
        "to",
        "offset_m",
        "offset_rad",
        "ke_before_j",
        "ke_after_j",
    ],
);

/// Whether the live actuation of a replayed tick matched the recorded one:
/// `replay.csv`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReplayRow {
    /// The tick.
    pub tick: u64,
    /// 1: the valve command matched.
    pub valves_match: u8,
    /// 1: the servo command matched.
    pub servos_match: u8,
}

/// Replay comparison.
pub const REPLAY: Table<ReplayRow> =
    Table::new("replay.csv", &["tick", "valves_match", "servos_match"]);
