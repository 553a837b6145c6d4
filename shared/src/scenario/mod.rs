//! Scenario files: the units, their initial state, the assembly sequence and the strategy.
//!
//! A scenario is TOML (see `config/l_assembly.toml` and the README). Reading it fails
//! loudly, before anything starts: a file over [`limits::MAX_TEXT_BYTES`] is refused
//! unread; unknown keys, missing fields and wrong types are rejected by the parser with
//! the line and the key; then every semantic problem is collected with the path of the
//! field or the step that has it:
//!
//! - each field on its own (`validate`): numbers finite and within the bounds of
//!   [`limits`] (masses of an air-bearing unit, durations, rates, coordinates), outlines
//!   simple polygons of enough area, inertias that the mass and the outline allow,
//!   names that are identifiers and unique, counts within their bounds; the references
//!   between fields; the budgets of simulated time, integration steps and record size;
//! - where things are at the start (`placement`): slots on their table and apart, parts
//!   in their slots clear of each other, units on the granite and clear of each other,
//!   joints within their limits.
//!
//! All of it is linear (or `n log n`) in the size of the file. Echoed text is cut to
//! [`limits::MAX_ECHO`] characters (`text`) and at most [`limits::MAX_PROBLEMS`]
//! problems are listed.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use crate::geom::Pose;
use crate::kinematics::Elbow;
use crate::model::{
    deg, pose_deg, ArmId, Granite, Model, RobotModel, TableId, TableModel, WorkpieceModel,
};

pub mod limits;
mod placement;
pub(crate) mod polygon;
pub(crate) mod text;
mod validate;

pub use validate::{check_record, record_bytes, RESERVED_NAMES};

use text::Problems;

/// The built-in default scenario: the paper's Section 4.1 L assembly.
pub const DEFAULT_SCENARIO: &str = include_str!("../../../config/l_assembly.toml");

/// What to do when a cubic propulsion asks for more thrust than the nozzles give.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum OnInfeasible {
    /// Lengthen the propulsion to the shortest feasible duration (to 1 ms).
    #[default]
    Stretch,
    /// Stop with an error naming the step.
    Refuse,
}

/// Numerical settings.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    /// Integration step of self motion (s), within [`limits::INTEGRATION_STEP`]. Default
    /// 0.001.
    #[serde(default = "default_h")]
    pub integration_step: f64,
    /// Default output step of `float plan` (s), overridden by `--dt`, within
    /// [`limits::OUTPUT_STEP`] and small enough a record for [`limits::MAX_RECORD_BYTES`].
    /// Default 0.02.
    #[serde(default = "default_dt")]
    pub output_step: f64,
    /// Stretch or refuse an infeasible propulsion. Default `stretch`.
    #[serde(default)]
    pub on_infeasible_thrust: OnInfeasible,
    /// Longest duration a stretched propulsion may take (s), at most
    /// [`limits::MAX_STEP_DURATION`]. Default 600.
    #[serde(default = "default_max_duration")]
    pub max_propulsion_duration: f64,
    /// Position tolerance for a plain `D` step: the moving point must be this close to the
    /// target (m). Default 0.002.
    #[serde(default = "default_dock_tol")]
    pub dock_tolerance: f64,
    /// Angle tolerance for a plain `D` step (`dock_angle_tolerance_deg`). Default 1 degree.
    #[serde(
        rename = "dock_angle_tolerance_deg",
        deserialize_with = "deg",
        default = "default_dock_angle_tol"
    )]
    pub dock_angle_tolerance: f64,
}

fn default_h() -> f64 {
    0.001
}
fn default_dt() -> f64 {
    0.02
}
fn default_max_duration() -> f64 {
    600.0
}
fn default_dock_tol() -> f64 {
    0.002
}
fn default_dock_angle_tol() -> f64 {
    1f64.to_radians()
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            integration_step: default_h(),
            output_step: default_dt(),
            on_infeasible_thrust: OnInfeasible::Stretch,
            max_propulsion_duration: default_max_duration(),
            dock_tolerance: default_dock_tol(),
            dock_angle_tolerance: default_dock_angle_tol(),
        }
    }
}

/// Initial state of a table: pose of its frame and rates of its system (COM velocity and
/// angular rate, the paper's `X_MS` / `X_AS` rates).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialUnit {
    /// Pose of the unit's frame in F: `[x, y, theta_deg]`.
    #[serde(deserialize_with = "pose_deg")]
    pub pose: Pose,
    /// Rates of the unit's system: `[vx, vy, omega_deg_per_s]` (m/s, deg/s).
    #[serde(deserialize_with = "rates_deg", default)]
    pub rates: [f64; 3],
}

/// Initial state of the robot.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialRobot {
    /// Pose of the base frame F0 in F: `[x, y, theta0_deg]`.
    #[serde(deserialize_with = "pose_deg")]
    pub pose: Pose,
    /// Rates of RS: `[vx, vy, theta0_dot_deg_per_s]` of its centre of mass.
    #[serde(deserialize_with = "rates_deg", default)]
    pub rates: [f64; 3],
    /// Joint angles `[q1A, q2A, q3A, q1B, q2B, q3B]` (degrees). Joints start at rest.
    #[serde(rename = "q_deg", deserialize_with = "q_deg")]
    pub q: [f64; 6],
}

/// The initial state of everything.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Initial {
    /// The robot.
    pub robot: InitialRobot,
    /// The material table.
    pub material_table: InitialUnit,
    /// The assembly table.
    pub assembly_table: InitialUnit,
    /// Where each workpiece rests: workpiece name -> `"MS:slot"` or `"AS:slot"`.
    pub workpieces: BTreeMap<String, String>,
}

/// A gripper target of a self motion: the gripper frame of an arm in F0.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperTarget {
    /// Pose of the gripper frame in F0: `[x, y, angle_deg]`.
    #[serde(deserialize_with = "pose_deg")]
    pub pose: Pose,
    /// Elbow solution; default: the one nearest the current posture.
    #[serde(default)]
    pub elbow: Option<Elbow>,
}

/// One command of the assembly sequence.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "do", deny_unknown_fields)]
pub enum Step {
    /// Self motion: the joints follow smooth rest-to-rest trajectories to the targets;
    /// the base follows from momentum conservation.
    S {
        /// Duration of each leg (s).
        duration: f64,
        /// Gripper target for arm A (the arm is moved by inverse kinematics).
        #[serde(default)]
        a: Option<GripperTarget>,
        /// Gripper target for arm B.
        #[serde(default)]
        b: Option<GripperTarget>,
        /// Joint-space waypoints, each `[q1A, q2A, q3A, q1B, q2B, q3B]` in degrees, reached
        /// one after the other (each leg takes `duration`).
        #[serde(default, rename = "via_deg")]
        via: Vec<[f64; 6]>,
        /// Join two held workpieces: `["W2.feature", "W1.feature"]` moves the arm holding
        /// the first so that its feature meets the second's, then joins them; the gripper
        /// that held the first lets go, and the composite stays with the other arm.
        #[serde(default)]
        join: Option<[String; 2]>,
    },
    /// Propulsion to an absolute state of RS.
    P {
        /// Target `X_RS = [x, y, theta0_deg]`.
        #[serde(deserialize_with = "pose_deg")]
        to: Pose,
        /// Target rates `[vx, vy, omega_deg_per_s]`.
        #[serde(deserialize_with = "rates_deg", default)]
        rates: [f64; 3],
        /// Requested duration (s).
        duration: f64,
    },
    /// Docking now: the moving frame must already meet its target within tolerance.
    D {
        /// For a pickup docking: the workpiece (on a table) whose grasp frame the gripper
        /// meets. For a release docking: the held workpiece placed on `slot`.
        part: String,
        /// Arm for a pickup docking (omitted for a release docking).
        #[serde(default)]
        arm: Option<ArmId>,
        /// Slot of the assembly table for a release docking (`"AS:slot"` or `"slot"`).
        #[serde(default)]
        slot: Option<String>,
    },
    /// Pickup of the workpiece the docked gripper holds.
    K {},
    /// Release of the docked part onto its slot.
    R {},
    /// Propel, dock, pickup.
    PDK {
        /// Workpiece to pick.
        part: String,
        /// Arm that picks it.
        arm: ArmId,
        /// Requested propulsion duration (s).
        duration: f64,
        /// Time between docking and pickup (s), default 1, at most [`limits::MAX_DWELL`].
        #[serde(default = "one")]
        dwell: f64,
        /// Strategy: rates of MS wanted after the pickup `[vx, vy, omega_deg_per_s]`.
        #[serde(deserialize_with = "rates_deg")]
        ms_rates: [f64; 3],
    },
    /// Propel, dock, release.
    PDR {
        /// Held workpiece to place (its frame goes on the slot).
        part: String,
        /// Slot of the assembly table.
        slot: String,
        /// Requested propulsion duration (s).
        duration: f64,
        /// Time between docking and release (s), default 1, at most [`limits::MAX_DWELL`].
        #[serde(default = "one")]
        dwell: f64,
        /// Strategy: rates of AS wanted after the release `[vx, vy, omega_deg_per_s]`.
        #[serde(deserialize_with = "rates_deg")]
        as_rates: [f64; 3],
    },
    /// Drift with no thrust and joints locked.
    #[serde(rename = "wait")]
    Wait {
        /// Duration (s).
        duration: f64,
    },
}

fn one() -> f64 {
    1.0
}

impl Step {
    /// The command's name as in the paper (S, P, D, K, R, PDK, PDR) or `wait`.
    pub fn name(&self) -> &'static str {
        match self {
            Step::S { .. } => "S",
            Step::P { .. } => "P",
            Step::D { .. } => "D",
            Step::K {} => "K",
            Step::R {} => "R",
            Step::PDK { .. } => "PDK",
            Step::PDR { .. } => "PDR",
            Step::Wait { .. } => "wait",
        }
    }
}

fn rates_deg<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 3], D::Error> {
    let [x, y, w] = <[f64; 3]>::deserialize(d)?;
    Ok([x, y, w.to_radians()])
}

fn q_deg<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 6], D::Error> {
    Ok(<[f64; 6]>::deserialize(d)?.map(f64::to_radians))
}

/// The file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    settings: Settings,
    granite: Granite,
    robot: RobotModel,
    material_table: TableModel,
    assembly_table: TableModel,
    #[serde(rename = "workpiece")]
    workpieces: Vec<WorkpieceModel>,
    initial: Initial,
    #[serde(rename = "step")]
    steps: Vec<Step>,
}

/// A validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Name (from the file, or its stem).
    pub name: String,
    /// Numerical settings.
    pub settings: Settings,
    /// The facility.
    pub model: Model,
    /// Initial state.
    pub initial: Initial,
    /// Where each workpiece starts, by workpiece index.
    pub initial_slots: Vec<(TableId, usize)>,
    /// The assembly sequence.
    pub steps: Vec<Step>,
}

/// Why a scenario cannot be used. Displayed as `file: problem` lines.
#[derive(Debug, Clone, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read: {msg}")]
    Io {
        /// The file.
        file: String,
        /// The OS error.
        msg: String,
    },
    /// The TOML is malformed, has an unknown key, a missing field or a wrong type.
    #[error("{file}: {msg}")]
    Parse {
        /// The file.
        file: String,
        /// The parser's message, with line, column and key.
        msg: String,
    },
    /// Semantic problems, each with the path of the field or the step.
    #[error("{}", .problems.iter().map(|p| format!("{}: {}", .file, p)).collect::<Vec<_>>().join("\n"))]
    Invalid {
        /// The file.
        file: String,
        /// `path: message` per problem.
        problems: Vec<String>,
    },
}

/// Parses `"MS:slot"`, `"AS:slot"` into a table and a slot name.
pub fn parse_slot_ref(s: &str) -> Option<(TableId, &str)> {
    let (t, slot) = s.split_once(':')?;
    let t = match t {
        "MS" => TableId::Material,
        "AS" => TableId::Assembly,
        _ => return None,
    };
    Some((t, slot))
}

impl Scenario {
    /// Reads and validates a scenario file. A file longer than [`limits::MAX_TEXT_BYTES`]
    /// is refused without being read whole.
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        use std::io::Read;
        let file = path.display().to_string();
        let io = |e: std::io::Error| ScenarioError::Io {
            file: file.clone(),
            msg: e.to_string(),
        };
        let f = std::fs::File::open(path).map_err(io)?;
        let len = f.metadata().map(|m| m.len()).unwrap_or(0);
        let mut text = String::new();
        f.take(limits::MAX_TEXT_BYTES as u64 + 1)
            .read_to_string(&mut text)
            .map_err(io)?;
        if text.len() > limits::MAX_TEXT_BYTES {
            return Err(too_long(&file, len.max(text.len() as u64)));
        }
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scenario".into());
        Self::from_str(&text, &file, &stem)
    }

    /// Parses and validates scenario text; `file` names it in messages, `default_name`
    /// is the name when the file gives none (characters other than letters, digits, `_`
    /// and `-` become `_`).
    pub fn from_str(text: &str, file: &str, default_name: &str) -> Result<Self, ScenarioError> {
        if text.len() > limits::MAX_TEXT_BYTES {
            return Err(too_long(file, text.len() as u64));
        }
        let raw: ScenarioFile = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            file: file.to_string(),
            msg: text::clip_parse_message(&crate::tomlpath::describe(text, &e)),
        })?;
        let mut problems = Problems::default();
        let index = validate::fields(&raw, &mut problems);
        let initial = validate::initial_slots(&raw, &index, &mut problems);
        validate::steps(&raw, &index, &mut problems);
        placement::check(&raw, &index, &initial, &mut problems);
        drop(index);
        if !problems.is_empty() {
            return Err(ScenarioError::Invalid {
                file: file.to_string(),
                problems: problems.into_vec(),
            });
        }
        let initial_slots = initial.into_iter().flatten().collect();
        let name = raw.name.unwrap_or_else(|| sanitized(default_name));
        Ok(Scenario {
            name,
            settings: raw.settings,
            model: Model {
                robot: raw.robot,
                tables: [raw.material_table, raw.assembly_table],
                workpieces: raw.workpieces,
                granite: raw.granite,
            },
            initial: raw.initial,
            initial_slots,
            steps: raw.steps,
        })
    }

    /// The built-in default scenario (`config/l_assembly.toml`).
    pub fn default_l_assembly() -> Result<Self, ScenarioError> {
        Self::from_str(DEFAULT_SCENARIO, "config/l_assembly.toml", "l_assembly")
    }

    /// Whether the record of a plan of this scenario that ends at `t_end` (s), written at
    /// output step `dt` (s, e.g. `float plan --dt`), stays within
    /// [`limits::MAX_RECORD_BYTES`]: the message says how large it would be.
    pub fn check_record(&self, t_end: f64, dt: f64) -> Result<(), String> {
        if !(limits::OUTPUT_STEP[0]..=limits::OUTPUT_STEP[1]).contains(&dt) {
            return Err(format!(
                "the output step must be within [{}, {}] s (got {})",
                text::num(limits::OUTPUT_STEP[0]),
                text::num(limits::OUTPUT_STEP[1]),
                text::num(dt)
            ));
        }
        validate::check_record(self.model.workpieces.len(), self.steps.len(), t_end, dt)
    }
}

/// The error for a file longer than [`limits::MAX_TEXT_BYTES`].
fn too_long(file: &str, len: u64) -> ScenarioError {
    ScenarioError::Invalid {
        file: file.to_string(),
        problems: vec![format!(
            "the file is {}, more than the {} MiB a scenario may have",
            text::bytes(len as f64),
            limits::MAX_TEXT_BYTES >> 20
        )],
    }
}

/// `s` with every character that is not a letter, a digit, `_` or `-` replaced by `_`,
/// cut to [`limits::MAX_NAME_LEN`] characters (`"scenario"` if empty).
fn sanitized(s: &str) -> String {
    let n: String = s
        .chars()
        .take(limits::MAX_NAME_LEN)
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if n.is_empty() {
        "scenario".into()
    } else {
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scenario_loads() {
        let s = Scenario::default_l_assembly().unwrap();
        assert_eq!(s.model.workpieces.len(), 8);
        assert_eq!(s.initial_slots.len(), 8);
    }

    fn broken(from: &str, to: &str) -> String {
        assert!(
            DEFAULT_SCENARIO.contains(from),
            "fixture text {from:?} not found"
        );
        let e =
            Scenario::from_str(&DEFAULT_SCENARIO.replacen(from, to, 1), "x.toml", "x").unwrap_err();
        e.to_string()
    }

    #[test]
    fn unknown_key_is_named() {
        let e = broken("[robot.base]\n", "[robot.base]\ncolour = 3\n");
        assert!(e.contains("x.toml") && e.contains("colour"), "{e}");
    }

    #[test]
    fn negative_mass_is_named_with_its_path() {
        let e = broken("[robot.base]\nmass = ", "[robot.base]\nmass = -");
        assert!(e.contains("robot.base.mass: must be finite and > 0"), "{e}");
    }

    #[test]
    fn nan_is_rejected() {
        let e = broken(
            "[material_table]\nmass = ",
            "[material_table]\nmass = nan # ",
        );
        assert!(e.contains("material_table.mass"), "{e}");
    }

    #[test]
    fn unknown_workpiece_in_a_step_is_named() {
        let e = broken("part = \"W1\"\narm", "part = \"W9\"\narm");
        assert!(
            e.contains("unknown workpiece \"W9\"") && e.contains("(PDK)"),
            "{e}"
        );
    }
}
