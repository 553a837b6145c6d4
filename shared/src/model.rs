//! The units of the facility and their geometry and inertia, in SI units.
//!
//! The model is read from a scenario file (see [`crate::scenario`]). In the file, angles are
//! in degrees (fields and tuple elements named `..._deg`); here they are radians.
//!
//! Frames:
//! - `F0`, the base frame of the robot: origin at the midpoint of the two shoulder joints,
//!   X axis pointing forward (towards the arms' working side).
//! - The link frame of link `i` of an arm: origin at joint `i`, X axis along the link to
//!   joint `i+1`. Its absolute angle is `theta0 + zero_angle + q1 + ... + qi`.
//! - The gripper frame: fixed in the link-3 frame; its origin is the gripper point (P on
//!   arm A, Q on arm B) and its X axis points out of the end-effector.
//! - A table frame: fixed to the table, axes parallel to its edges. Slots are frames in it.
//! - A workpiece frame: origin at the workpiece's centre of mass. A workpiece resting in a
//!   slot has its frame on the slot frame.

use glam::DVec2;
use serde::{Deserialize, Deserializer};

use crate::geom::Pose;

/// Index of an arm: A (holds gripper point P) or B (gripper point Q).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize)]
pub enum ArmId {
    /// Arm A, gripper point P.
    A,
    /// Arm B, gripper point Q.
    B,
}

impl ArmId {
    /// 0 for A, 1 for B.
    pub fn index(self) -> usize {
        match self {
            ArmId::A => 0,
            ArmId::B => 1,
        }
    }
    /// Both arms, A first.
    pub const BOTH: [ArmId; 2] = [ArmId::A, ArmId::B];
    /// "A" or "B".
    pub fn name(self) -> &'static str {
        match self {
            ArmId::A => "A",
            ArmId::B => "B",
        }
    }
}

/// Which free-floating table: the material table (MS) or the assembly table (AS).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TableId {
    /// The material table (system MS).
    Material,
    /// The assembly table (system AS).
    Assembly,
}

impl TableId {
    /// 0 for the material table, 1 for the assembly table.
    pub fn index(self) -> usize {
        match self {
            TableId::Material => 0,
            TableId::Assembly => 1,
        }
    }
    /// Both tables, material first.
    pub const BOTH: [TableId; 2] = [TableId::Material, TableId::Assembly];
    /// Name of the system the table heads: "MS" or "AS".
    pub fn system_name(self) -> &'static str {
        match self {
            TableId::Material => "MS",
            TableId::Assembly => "AS",
        }
    }
}

pub(crate) fn deg<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(f64::deserialize(d)?.to_radians())
}

pub(crate) fn pose_deg<'de, D: Deserializer<'de>>(d: D) -> Result<Pose, D::Error> {
    let [x, y, a] = <[f64; 3]>::deserialize(d)?;
    Ok(Pose::new(x, y, a.to_radians()))
}

pub(crate) fn vec2<'de, D: Deserializer<'de>>(d: D) -> Result<DVec2, D::Error> {
    let [x, y] = <[f64; 2]>::deserialize(d)?;
    Ok(DVec2::new(x, y))
}

pub(crate) fn vec2s<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<DVec2>, D::Error> {
    let v = Vec::<[f64; 2]>::deserialize(d)?;
    Ok(v.into_iter().map(|[x, y]| DVec2::new(x, y)).collect())
}

fn limits_deg<'de, D: Deserializer<'de>>(d: D) -> Result<[[f64; 2]; 3], D::Error> {
    let v = <[[f64; 2]; 3]>::deserialize(d)?;
    Ok(v.map(|[a, b]| [a.to_radians(), b.to_radians()]))
}

fn default_limits() -> [[f64; 2]; 3] {
    [[-std::f64::consts::PI, std::f64::consts::PI]; 3]
}

/// Mass properties of one rigid body in a frame of its unit.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MassProps {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the unit's frame (m).
    pub com: DVec2,
    /// Centroidal moment of inertia about +Z (kg m^2).
    pub inertia: f64,
}

impl MassProps {
    /// The mass properties of the union of `self` and `other` (both in the same frame):
    /// masses add, the centre of mass is the weighted mean, inertias add with the
    /// parallel-axis terms.
    pub fn combine(&self, other: &MassProps) -> MassProps {
        let m = self.mass + other.mass;
        if m <= 0.0 {
            return MassProps::default();
        }
        let com = (self.com * self.mass + other.com * other.mass) / m;
        let inertia = self.inertia
            + self.mass * (self.com - com).length_squared()
            + other.inertia
            + other.mass * (other.com - com).length_squared();
        MassProps {
            mass: m,
            com,
            inertia,
        }
    }

    /// The same body seen from a parent frame in which its frame has pose `pose`.
    pub fn transformed(&self, pose: &Pose) -> MassProps {
        MassProps {
            mass: self.mass,
            com: pose.transform(self.com),
            inertia: self.inertia,
        }
    }
}

/// One link of an arm.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkModel {
    /// Joint-to-joint length (m); for link 3, the distance to the wrist end.
    pub length: f64,
    /// Centre of mass in the link frame, `[along, lateral]` (m).
    #[serde(deserialize_with = "vec2")]
    pub com: DVec2,
    /// Mass (kg).
    pub mass: f64,
    /// Centroidal moment of inertia (kg m^2).
    pub inertia: f64,
}

/// One arm: three revolute joints in the plane (the prismatic lower/lift joint is not
/// modelled in the plane).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmModel {
    /// Position of joint 1 (the shoulder) in F0 (m).
    #[serde(deserialize_with = "vec2")]
    pub shoulder: DVec2,
    /// Angle of link 1 relative to the base X axis when q1 = 0 (`zero_angle_deg`).
    #[serde(rename = "zero_angle_deg", deserialize_with = "deg", default)]
    pub zero_angle: f64,
    /// The three links, shoulder first.
    pub links: [LinkModel; 3],
    /// Gripper frame in the link-3 frame: `[x, y, angle_deg]`.
    #[serde(deserialize_with = "pose_deg")]
    pub gripper: Pose,
    /// Joint limits `[[min_deg, max_deg]; 3]`; default +-180 degrees.
    #[serde(
        rename = "joint_limits_deg",
        deserialize_with = "limits_deg",
        default = "default_limits"
    )]
    pub joint_limits: [[f64; 2]; 3],
}

/// Width of a link drawn as a rectangle (m): its outline in the record's `shapes.csv`,
/// and the shape its inertia is bounded by.
pub const LINK_WIDTH: f64 = 0.04;

/// A link of length `len` drawn as a rectangle of [`LINK_WIDTH`] along its x axis, from
/// its joint, in its frame.
pub fn link_rect(len: f64) -> [DVec2; 4] {
    let h = LINK_WIDTH / 2.0;
    [
        DVec2::new(0.0, -h),
        DVec2::new(len, -h),
        DVec2::new(len, h),
        DVec2::new(0.0, h),
    ]
}

impl ArmModel {
    /// The length link `i` is drawn with: its own, link 3 out to the gripper.
    pub fn drawn_length(&self, i: usize) -> f64 {
        let l = self.links[i].length;
        match i {
            2 => self.gripper.p.x.max(l),
            _ => l,
        }
    }
}

/// A quad-thruster: four push-only nozzles at one point of the base, in two opposed
/// pairs along the thruster's axes `u = (cos a, sin a)` and `perp(u)` in F0.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuadThruster {
    /// Point where the nozzles' thrust acts, in F0 (m).
    #[serde(deserialize_with = "vec2")]
    pub position: DVec2,
    /// Angle `a` of the first nozzle pair's axis in F0 (`axis_deg`, default 0).
    #[serde(rename = "axis_deg", deserialize_with = "deg", default)]
    pub axis: f64,
    /// Maximum thrust of each nozzle (N).
    pub max_thrust: f64,
}

impl QuadThruster {
    /// Push directions of the four nozzles in F0: `+u, -u, +perp(u), -perp(u)`.
    pub fn nozzle_directions(&self) -> [DVec2; 4] {
        let u = DVec2::new(self.axis.cos(), self.axis.sin());
        let w = crate::geom::perp(u);
        [u, -u, w, -w]
    }
}

/// The base link of the robot.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseModel {
    /// Mass of the base with everything on it: batteries, tank, electronics (kg).
    pub mass: f64,
    /// Centroidal moment of inertia (kg m^2).
    pub inertia: f64,
    /// Centre of mass in F0 (m).
    #[serde(deserialize_with = "vec2")]
    pub com: DVec2,
    /// Outline polygon in F0 (m), counter-clockwise.
    #[serde(deserialize_with = "vec2s")]
    pub outline: Vec<DVec2>,
}

/// The dual-arm robot.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotModel {
    /// The base link.
    pub base: BaseModel,
    /// Arm A (gripper point P).
    pub arm_a: ArmModel,
    /// Arm B (gripper point Q).
    pub arm_b: ArmModel,
    /// The quad-thruster at T1.
    pub thruster_1: QuadThruster,
    /// The quad-thruster at T2.
    pub thruster_2: QuadThruster,
    /// Light-bulb positions in F0 (m), two.
    #[serde(deserialize_with = "vec2s")]
    pub bulbs: Vec<DVec2>,
}

impl RobotModel {
    /// The model of one arm.
    pub fn arm(&self, arm: ArmId) -> &ArmModel {
        match arm {
            ArmId::A => &self.arm_a,
            ArmId::B => &self.arm_b,
        }
    }
    /// Both thrusters, T1 first.
    pub fn thrusters(&self) -> [&QuadThruster; 2] {
        [&self.thruster_1, &self.thruster_2]
    }
}

/// A slot (groove) of a table, where a workpiece (or an assembly) rests.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Slot {
    /// Name used by the scenario's steps.
    pub name: String,
    /// Pose of the resting workpiece's frame in the table frame: `[x, y, angle_deg]`.
    #[serde(deserialize_with = "pose_deg")]
    pub pose: Pose,
}

/// A free-floating table (material or assembly).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableModel {
    /// Mass of the bare table (kg).
    pub mass: f64,
    /// Centroidal moment of inertia of the bare table (kg m^2).
    pub inertia: f64,
    /// Centre of mass in the table frame (m).
    #[serde(deserialize_with = "vec2")]
    pub com: DVec2,
    /// Outline polygon in the table frame (m).
    #[serde(deserialize_with = "vec2s")]
    pub outline: Vec<DVec2>,
    /// The slots.
    pub slots: Vec<Slot>,
    /// Light-bulb positions in the table frame (m).
    #[serde(deserialize_with = "vec2s")]
    pub bulbs: Vec<DVec2>,
}

impl TableModel {
    /// Index of the slot named `name`.
    pub fn slot_index(&self, name: &str) -> Option<usize> {
        self.slots.iter().position(|s| s.name == name)
    }
    /// Mass properties of the bare table in its frame.
    pub fn mass_props(&self) -> MassProps {
        MassProps {
            mass: self.mass,
            com: self.com,
            inertia: self.inertia,
        }
    }
}

/// A frame on a workpiece where another workpiece joins it: two workpieces are joined
/// when their feature frames coincide.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Feature {
    /// Name used by the scenario's steps.
    pub name: String,
    /// Pose in the workpiece frame: `[x, y, angle_deg]`.
    #[serde(deserialize_with = "pose_deg")]
    pub pose: Pose,
}

/// A workpiece W_i.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkpieceModel {
    /// Name (W1..W8).
    pub name: String,
    /// Mass (kg).
    pub mass: f64,
    /// Centroidal moment of inertia (kg m^2).
    pub inertia: f64,
    /// Outline polygon in the workpiece frame (origin at the centre of mass) (m).
    #[serde(deserialize_with = "vec2s")]
    pub outline: Vec<DVec2>,
    /// Grasp frame in the workpiece frame: a gripper holding the workpiece has its
    /// gripper frame here. `[x, y, angle_deg]`.
    #[serde(deserialize_with = "pose_deg")]
    pub grasp: Pose,
    /// Join features.
    #[serde(default)]
    pub features: Vec<Feature>,
}

impl WorkpieceModel {
    /// Mass properties in the workpiece frame.
    pub fn mass_props(&self) -> MassProps {
        MassProps {
            mass: self.mass,
            com: DVec2::ZERO,
            inertia: self.inertia,
        }
    }
    /// The feature named `name`.
    pub fn feature(&self, name: &str) -> Option<&Feature> {
        self.features.iter().find(|f| f.name == name)
    }
}

/// The granite surface: the units must stay on it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Granite {
    /// Lower-left corner in F (m).
    #[serde(deserialize_with = "vec2")]
    pub min: DVec2,
    /// Upper-right corner in F (m).
    #[serde(deserialize_with = "vec2")]
    pub max: DVec2,
}

impl Granite {
    /// Whether `p` lies on the surface.
    pub fn contains(&self, p: DVec2) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }
}

/// The whole facility.
#[derive(Debug, Clone)]
pub struct Model {
    /// The robot.
    pub robot: RobotModel,
    /// The tables, indexed by [`TableId::index`]: material, then assembly.
    pub tables: [TableModel; 2],
    /// The workpieces, in the order of the scenario.
    pub workpieces: Vec<WorkpieceModel>,
    /// The granite surface.
    pub granite: Granite,
}

impl Model {
    /// The model of a table.
    pub fn table(&self, t: TableId) -> &TableModel {
        &self.tables[t.index()]
    }
    /// Index of the workpiece named `name`.
    pub fn workpiece_index(&self, name: &str) -> Option<usize> {
        self.workpieces.iter().position(|w| w.name == name)
    }
}
