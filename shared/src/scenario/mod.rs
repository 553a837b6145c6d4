//! Scenario files: the units, their initial state, the assembly sequence and the strategy.
//!
//! A scenario is TOML (see `config/l_assembly.toml` and the README). Reading it fails
//! loudly: unknown keys, missing fields and wrong types are rejected by the parser with
//! the line and the key; then [`Scenario::validate`] collects every semantic problem
//! (non-finite or non-positive masses, unknown workpieces or slots...) with the path of
//! the field or the step that has it.

use std::collections::BTreeMap;
use std::path::Path;

use glam::DVec2;
use serde::Deserialize;

use crate::geom::Pose;
use crate::kinematics::Elbow;
use crate::model::{
    deg, pose_deg, ArmId, Granite, Model, RobotModel, TableId, TableModel, WorkpieceModel,
};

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
    /// Integration step of self motion (s). Default 0.001.
    #[serde(default = "default_h")]
    pub integration_step: f64,
    /// Default output step of `float plan` (s), overridden by `--dt`. Default 0.02.
    #[serde(default = "default_dt")]
    pub output_step: f64,
    /// Stretch or refuse an infeasible propulsion. Default `stretch`.
    #[serde(default)]
    pub on_infeasible_thrust: OnInfeasible,
    /// Longest duration a stretched propulsion may take (s). Default 600.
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
        /// Time between docking and pickup (s), default 1.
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
        /// Time between docking and release (s), default 1.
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
    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Io {
            file: file.clone(),
            msg: e.to_string(),
        })?;
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scenario".into());
        Self::from_str(&text, &file, &stem)
    }

    /// Parses and validates scenario text; `file` names it in messages.
    pub fn from_str(text: &str, file: &str, default_name: &str) -> Result<Self, ScenarioError> {
        let raw: ScenarioFile = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            file: file.to_string(),
            msg: crate::tomlpath::describe(text, &e),
        })?;
        let mut problems = Vec::new();
        validate(&raw, &mut problems);
        let mut initial_slots = Vec::new();
        let model = Model {
            robot: raw.robot,
            tables: [raw.material_table, raw.assembly_table],
            workpieces: raw.workpieces,
            granite: raw.granite,
        };
        for (name, at) in &raw.initial.workpieces {
            if model.workpiece_index(name).is_none() {
                problems.push(format!("initial.workpieces.{name}: unknown workpiece"));
            }
            match parse_slot_ref(at) {
                None => problems.push(format!(
                    "initial.workpieces.{name}: \"{at}\" is not \"MS:slot\" or \"AS:slot\""
                )),
                Some((t, slot)) if model.table(t).slot_index(slot).is_none() => {
                    problems.push(format!(
                        "initial.workpieces.{name}: no slot \"{slot}\" on {}",
                        t.system_name()
                    ))
                }
                _ => {}
            }
        }
        for (i, w) in model.workpieces.iter().enumerate() {
            match raw
                .initial
                .workpieces
                .get(&w.name)
                .and_then(|s| parse_slot_ref(s))
            {
                Some((t, slot)) => {
                    if let Some(k) = model.table(t).slot_index(slot) {
                        if initial_slots.contains(&(t, k)) {
                            problems.push(format!(
                                "initial.workpieces.{}: slot \"{slot}\" is already taken",
                                w.name
                            ));
                        }
                        initial_slots.push((t, k));
                    }
                }
                None if !raw.initial.workpieces.contains_key(&w.name) => problems.push(format!(
                    "initial.workpieces: workpiece[{i}] \"{}\" has no initial slot",
                    w.name
                )),
                None => {}
            }
        }
        validate_steps(&raw.steps, &model, &mut problems);
        if !problems.is_empty() {
            return Err(ScenarioError::Invalid {
                file: file.to_string(),
                problems,
            });
        }
        Ok(Scenario {
            name: raw.name.unwrap_or_else(|| default_name.to_string()),
            settings: raw.settings,
            model,
            initial: raw.initial,
            initial_slots,
            steps: raw.steps,
        })
    }

    /// The built-in default scenario (`config/l_assembly.toml`).
    pub fn default_l_assembly() -> Result<Self, ScenarioError> {
        Self::from_str(DEFAULT_SCENARIO, "config/l_assembly.toml", "l_assembly")
    }
}

fn check_pos(v: f64, path: &str, out: &mut Vec<String>) {
    if !v.is_finite() || v <= 0.0 {
        out.push(format!("{path}: must be finite and > 0 (got {v})"));
    }
}
fn check_range(v: f64, lo: f64, hi: f64, path: &str, out: &mut Vec<String>) {
    if !v.is_finite() || v < lo || v > hi {
        out.push(format!("{path}: must be within [{lo}, {hi}] (got {v})"));
    }
}
fn check_nonneg(v: f64, path: &str, out: &mut Vec<String>) {
    if !v.is_finite() || v < 0.0 {
        out.push(format!("{path}: must be finite and >= 0 (got {v})"));
    }
}
fn check_finite(vs: &[f64], path: &str, out: &mut Vec<String>) {
    if let Some(v) = vs.iter().find(|v| !v.is_finite()) {
        out.push(format!("{path}: must be finite (got {v})"));
    }
}
fn check_pose(p: &Pose, path: &str, out: &mut Vec<String>) {
    check_finite(&[p.p.x, p.p.y, p.theta], path, out);
}
fn check_vecs(vs: &[DVec2], path: &str, out: &mut Vec<String>) {
    for (i, v) in vs.iter().enumerate() {
        check_finite(&[v.x, v.y], &format!("{path}[{i}]"), out);
    }
}
fn check_outline(vs: &[DVec2], path: &str, out: &mut Vec<String>) {
    if vs.len() < 3 {
        out.push(format!("{path}: an outline needs at least 3 vertices"));
    }
    check_vecs(vs, path, out);
}

fn validate(raw: &ScenarioFile, out: &mut Vec<String>) {
    let s = &raw.settings;
    check_range(
        s.integration_step,
        1e-5,
        0.1,
        "settings.integration_step",
        out,
    );
    check_range(s.output_step, 1e-4, 10.0, "settings.output_step", out);
    check_pos(
        s.max_propulsion_duration,
        "settings.max_propulsion_duration",
        out,
    );
    check_pos(s.dock_tolerance, "settings.dock_tolerance", out);
    check_pos(
        s.dock_angle_tolerance,
        "settings.dock_angle_tolerance_deg",
        out,
    );
    let g = &raw.granite;
    check_finite(&[g.min.x, g.min.y, g.max.x, g.max.y], "granite", out);
    if g.max.x <= g.min.x || g.max.y <= g.min.y {
        out.push("granite: max must be above min on both axes".into());
    }
    let r = &raw.robot;
    check_pos(r.base.mass, "robot.base.mass", out);
    check_pos(r.base.inertia, "robot.base.inertia", out);
    check_vecs(&[r.base.com], "robot.base.com", out);
    check_outline(&r.base.outline, "robot.base.outline", out);
    for (an, a) in [("arm_a", &r.arm_a), ("arm_b", &r.arm_b)] {
        check_vecs(&[a.shoulder], &format!("robot.{an}.shoulder"), out);
        check_finite(&[a.zero_angle], &format!("robot.{an}.zero_angle_deg"), out);
        check_pose(&a.gripper, &format!("robot.{an}.gripper"), out);
        for (i, l) in a.links.iter().enumerate() {
            let p = format!("robot.{an}.links[{i}]");
            check_pos(l.length, &format!("{p}.length"), out);
            check_pos(l.mass, &format!("{p}.mass"), out);
            check_pos(l.inertia, &format!("{p}.inertia"), out);
            check_vecs(&[l.com], &format!("{p}.com"), out);
        }
        for (i, [lo, hi]) in a.joint_limits.iter().enumerate() {
            check_finite(
                &[*lo, *hi],
                &format!("robot.{an}.joint_limits_deg[{i}]"),
                out,
            );
            if lo >= hi {
                out.push(format!(
                    "robot.{an}.joint_limits_deg[{i}]: min must be below max"
                ));
            }
        }
    }
    for (tn, t) in [("thruster_1", &r.thruster_1), ("thruster_2", &r.thruster_2)] {
        check_vecs(&[t.position], &format!("robot.{tn}.position"), out);
        check_finite(&[t.axis], &format!("robot.{tn}.axis_deg"), out);
        check_pos(t.max_thrust, &format!("robot.{tn}.max_thrust"), out);
    }
    if (r.thruster_1.position - r.thruster_2.position).length() < 1e-6 {
        out.push("robot.thruster_2.position: the two thrusters must be at different points (no moment otherwise)".into());
    }
    check_vecs(&r.bulbs, "robot.bulbs", out);
    if r.bulbs.len() != 2 {
        out.push(format!(
            "robot.bulbs: the robot has 2 bulbs (got {})",
            r.bulbs.len()
        ));
    }
    for (tn, t) in [
        ("material_table", &raw.material_table),
        ("assembly_table", &raw.assembly_table),
    ] {
        check_pos(t.mass, &format!("{tn}.mass"), out);
        check_pos(t.inertia, &format!("{tn}.inertia"), out);
        check_vecs(&[t.com], &format!("{tn}.com"), out);
        check_outline(&t.outline, &format!("{tn}.outline"), out);
        check_vecs(&t.bulbs, &format!("{tn}.bulbs"), out);
        if t.bulbs.len() != 2 {
            out.push(format!(
                "{tn}.bulbs: a table has 2 bulbs (got {})",
                t.bulbs.len()
            ));
        }
        for (i, sl) in t.slots.iter().enumerate() {
            check_pose(&sl.pose, &format!("{tn}.slots[{i}].pose"), out);
            if t.slots[..i].iter().any(|o| o.name == sl.name) {
                out.push(format!(
                    "{tn}.slots[{i}].name: duplicate slot \"{}\"",
                    sl.name
                ));
            }
        }
    }
    if raw.workpieces.is_empty() {
        out.push("workpiece: at least one workpiece is needed".into());
    }
    for (i, w) in raw.workpieces.iter().enumerate() {
        let p = format!("workpiece[{i}]");
        check_pos(w.mass, &format!("{p}.mass"), out);
        check_pos(w.inertia, &format!("{p}.inertia"), out);
        check_outline(&w.outline, &format!("{p}.outline"), out);
        check_pose(&w.grasp, &format!("{p}.grasp"), out);
        for (k, f) in w.features.iter().enumerate() {
            check_pose(&f.pose, &format!("{p}.features[{k}].pose"), out);
        }
        if raw.workpieces[..i].iter().any(|o| o.name == w.name) {
            out.push(format!("{p}.name: duplicate workpiece \"{}\"", w.name));
        }
    }
    let ini = &raw.initial;
    check_pose(&ini.robot.pose, "initial.robot.pose", out);
    check_finite(&ini.robot.rates, "initial.robot.rates", out);
    check_finite(&ini.robot.q, "initial.robot.q_deg", out);
    for (n, u) in [
        ("material_table", &ini.material_table),
        ("assembly_table", &ini.assembly_table),
    ] {
        check_pose(&u.pose, &format!("initial.{n}.pose"), out);
        check_finite(&u.rates, &format!("initial.{n}.rates"), out);
    }
    if raw.steps.is_empty() {
        out.push("step: the sequence is empty".into());
    }
}

fn part_ref<'a>(
    s: &'a str,
    model: &Model,
    path: &str,
    out: &mut Vec<String>,
) -> Option<(usize, &'a str)> {
    let Some((w, f)) = s.split_once('.') else {
        out.push(format!("{path}: \"{s}\" is not \"workpiece.feature\""));
        return None;
    };
    let Some(i) = model.workpiece_index(w) else {
        out.push(format!("{path}: unknown workpiece \"{w}\""));
        return None;
    };
    if model.workpieces[i].feature(f).is_none() {
        out.push(format!("{path}: workpiece \"{w}\" has no feature \"{f}\""));
    }
    Some((i, f))
}

fn validate_steps(steps: &[Step], model: &Model, out: &mut Vec<String>) {
    for (k, st) in steps.iter().enumerate() {
        let p = format!("step[{k}] ({})", st.name());
        let wp = |name: &str, out: &mut Vec<String>| {
            if model.workpiece_index(name).is_none() {
                out.push(format!("{p}.part: unknown workpiece \"{name}\""));
            }
        };
        let slot = |s: &str, out: &mut Vec<String>| {
            let name = s.strip_prefix("AS:").unwrap_or(s);
            if model.table(TableId::Assembly).slot_index(name).is_none() {
                out.push(format!(
                    "{p}.slot: the assembly table has no slot \"{name}\""
                ));
            }
        };
        match st {
            Step::S {
                duration,
                a,
                b,
                via,
                join,
                ..
            } => {
                check_range(*duration, 1e-3, 3600.0, &format!("{p}.duration"), out);
                for (n, t) in [("a", a), ("b", b)] {
                    if let Some(t) = t {
                        check_pose(&t.pose, &format!("{p}.{n}.pose"), out);
                    }
                }
                for (i, v) in via.iter().enumerate() {
                    check_finite(v, &format!("{p}.via_deg[{i}]"), out);
                }
                if let Some([x, y]) = join {
                    part_ref(x, model, &format!("{p}.join[0]"), out);
                    part_ref(y, model, &format!("{p}.join[1]"), out);
                }
                let n = a.is_some() as u8 + b.is_some() as u8;
                if (n > 0) as u8 + (!via.is_empty()) as u8 + join.is_some() as u8 != 1 {
                    out.push(format!(
                        "{p}: give exactly one of: gripper targets (a, b), via_deg, join"
                    ));
                }
            }
            Step::P {
                to,
                rates,
                duration,
                ..
            } => {
                check_pose(to, &format!("{p}.to"), out);
                check_finite(rates, &format!("{p}.rates"), out);
                check_range(*duration, 1e-2, 3600.0, &format!("{p}.duration"), out);
            }
            Step::D { part, arm, slot: s } => {
                wp(part, out);
                match (arm, s) {
                    (Some(_), None) => {}
                    (None, Some(s)) => slot(s, out),
                    _ => out.push(format!(
                        "{p}: give `arm` (a pickup docking) or `slot` (a release docking)"
                    )),
                }
            }
            Step::K {} | Step::R {} => {}
            Step::PDK {
                part,
                duration,
                dwell,
                ms_rates,
                ..
            } => {
                wp(part, out);
                check_range(*duration, 1e-2, 3600.0, &format!("{p}.duration"), out);
                check_nonneg(*dwell, &format!("{p}.dwell"), out);
                check_finite(ms_rates, &format!("{p}.ms_rates"), out);
            }
            Step::PDR {
                part,
                slot: s,
                duration,
                dwell,
                as_rates,
            } => {
                wp(part, out);
                slot(s, out);
                check_range(*duration, 1e-2, 3600.0, &format!("{p}.duration"), out);
                check_nonneg(*dwell, &format!("{p}.dwell"), out);
                check_finite(as_rates, &format!("{p}.as_rates"), out);
            }
            Step::Wait { duration } => {
                check_range(*duration, 1e-3, 86400.0, &format!("{p}.duration"), out)
            }
        }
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
