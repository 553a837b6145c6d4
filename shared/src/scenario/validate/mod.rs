//! The checks of each field of a scenario on its own: numbers finite and within their
//! bounds, outlines simple polygons of enough area, inertias that the mass and the
//! outline allow, names that are identifiers and unique, counts within their bounds.
//! Then the references between fields (initial slots, the steps' parts and slots) and
//! the scenario's budgets (simulated time, integration steps, record size).
//!
//! Everything is linear in the file: names are looked up in hash maps, per-outline work
//! is bounded by [`MAX_VERTICES`], and a list longer than its bound is reported and
//! only its first bound-many items are checked.
//!
//! The checks are cut by what they check: `values` the generic checks of one number,
//! point, angle, rate, name or count; `bodies` the outlines, inertias, bulbs and the
//! robot's arms, the tables and the workpieces; `steps` the steps and their references;
//! `budgets` the scenario's simulated time, integration steps and record size.

use std::collections::HashMap;

use super::limits::*;
use super::text::{num, quote, Problems};
use super::{parse_slot_ref, ScenarioFile};
use crate::model::TableId;

mod bodies;
mod budgets;
mod steps;
mod values;

pub use bodies::RESERVED_NAMES;
use bodies::{arm, bulbs, com_in_hull, inertia, outline, table, workpiece};
pub use budgets::{check_record, record_bytes};
pub(super) use steps::{joints_within_limits, steps};
use values::{angle, coords, count, deg, mass, name, point, pose, positive, rates, within};
pub(super) use values::{key, sig};

/// The lookups the later checks need, and which outlines are usable for geometry.
pub(super) struct Index<'a> {
    /// Workpiece name -> index (first occurrence).
    pub workpieces: HashMap<&'a str, usize>,
    /// Per table, slot name -> index (first occurrence).
    pub slots: [HashMap<&'a str, usize>; 2],
    /// The robot base's outline is a valid polygon.
    pub base_ok: bool,
    /// Each table's outline is a valid polygon.
    pub table_ok: [bool; 2],
    /// Each workpiece's outline is a valid polygon (only the first [`MAX_WORKPIECES`]).
    pub workpiece_ok: Vec<bool>,
    /// The granite's corners are valid.
    pub granite_ok: bool,
}

/// Every field on its own. Returns the lookups and which outlines are usable.
///
/// Long: one check per field of the scenario file in the file's order (a list, no logic
/// between the checks).
pub(super) fn fields<'a>(raw: &'a ScenarioFile, out: &mut Problems) -> Index<'a> {
    if let Some(n) = &raw.name {
        name(n, "name", out);
    }
    let s = &raw.settings;
    within(
        s.integration_step,
        INTEGRATION_STEP[0],
        INTEGRATION_STEP[1],
        false,
        " s",
        ": finer gains nothing (1 ms and 0.1 ms agree to 2e-14 rad), coarser misses the joint paths",
        "settings.integration_step",
        out,
    );
    within(
        s.output_step,
        OUTPUT_STEP[0],
        OUTPUT_STEP[1],
        false,
        " s",
        "",
        "settings.output_step",
        out,
    );
    within(
        s.max_propulsion_duration,
        0.0,
        MAX_STEP_DURATION,
        true,
        " s",
        ", the longest a step may take",
        "settings.max_propulsion_duration",
        out,
    );
    within(
        s.dock_tolerance,
        0.0,
        MAX_DOCK_TOLERANCE,
        true,
        " m",
        ": farther is not a docking",
        "settings.dock_tolerance",
        out,
    );
    if !s.dock_angle_tolerance.is_finite()
        || s.dock_angle_tolerance <= 0.0
        || s.dock_angle_tolerance.to_degrees() > MAX_DOCK_ANGLE_TOLERANCE_DEG + 1e-9
    {
        out.push(format!(
            "settings.dock_angle_tolerance_deg: must be {}within (0, {}] deg: farther is not a docking (got {})",
            if s.dock_angle_tolerance.is_finite() { "" } else { "finite and " },
            num(MAX_DOCK_ANGLE_TOLERANCE_DEG),
            deg(s.dock_angle_tolerance)
        ));
    }

    let g = &raw.granite;
    let mut granite_ok = coords(&[g.min.x, g.min.y, g.max.x, g.max.y], "granite", out);
    if granite_ok {
        let side = g.max - g.min;
        if side.x <= 0.0 || side.y <= 0.0 {
            out.push("granite: max must be above min on both axes".into());
            granite_ok = false;
        } else if side.x > MAX_GRANITE_SIDE || side.y > MAX_GRANITE_SIDE {
            out.push(format!(
                "granite: its sides are {} x {} m; a granite table is at most {} m on a side",
                num(side.x),
                num(side.y),
                num(MAX_GRANITE_SIDE)
            ));
            granite_ok = false;
        }
    }

    let r = &raw.robot;
    let m_ok = mass(
        r.base.mass,
        UNIT_MASS,
        "an air-bearing unit",
        "robot.base.mass",
        out,
    );
    let com_ok = point(r.base.com, "robot.base.com", out);
    let base_ok = outline(&r.base.outline, MIN_UNIT_AREA, "robot.base.outline", out);
    if base_ok && com_ok {
        com_in_hull(r.base.com, &r.base.outline, "robot.base.com", out);
    }
    inertia(
        r.base.inertia,
        m_ok.then_some(r.base.mass),
        (base_ok && com_ok).then_some((&r.base.outline[..], r.base.com)),
        "this outline",
        "robot.base.inertia",
        out,
    );
    arm(&r.arm_a, "arm_a", out);
    arm(&r.arm_b, "arm_b", out);
    let mut thrusters_ok = true;
    for (tn, t) in [("thruster_1", &r.thruster_1), ("thruster_2", &r.thruster_2)] {
        thrusters_ok &= point(t.position, &format!("robot.{tn}.position"), out);
        angle(t.axis, &format!("robot.{tn}.axis_deg"), out);
        if positive(t.max_thrust, &format!("robot.{tn}.max_thrust"), out) {
            within(
                t.max_thrust,
                NOZZLE_THRUST[0],
                NOZZLE_THRUST[1],
                false,
                " N",
                ", the range of a cold-gas nozzle",
                &format!("robot.{tn}.max_thrust"),
                out,
            );
        }
    }
    if thrusters_ok && (r.thruster_1.position - r.thruster_2.position).length() < 1e-6 {
        out.push("robot.thruster_2.position: the two thrusters must be at different points (no moment otherwise)".into());
    }
    bulbs(&r.bulbs, "the robot", "robot.bulbs", out);

    let mut slots: [HashMap<&str, usize>; 2] = Default::default();
    let mut table_ok = [false; 2];
    for (k, (tn, t)) in [
        ("material_table", &raw.material_table),
        ("assembly_table", &raw.assembly_table),
    ]
    .into_iter()
    .enumerate()
    {
        table_ok[k] = table(t, tn, &mut slots[k], out);
    }

    count(
        raw.workpieces.len(),
        1,
        MAX_WORKPIECES,
        "workpieces",
        "workpiece",
        out,
    );
    let mut workpieces = HashMap::with_capacity(raw.workpieces.len().min(MAX_WORKPIECES));
    let mut workpiece_ok = Vec::new();
    for (i, w) in raw.workpieces.iter().enumerate() {
        if i < MAX_WORKPIECES {
            workpiece_ok.push(workpiece(w, i, &mut workpieces, out));
        } else {
            workpieces.entry(w.name.as_str()).or_insert(i);
        }
    }

    let ini = &raw.initial;
    pose(&ini.robot.pose, "initial.robot.pose", out);
    rates(&ini.robot.rates, "initial.robot.rates", out);
    for (i, q) in ini.robot.q.iter().enumerate() {
        angle(*q, &format!("initial.robot.q_deg[{i}]"), out);
    }
    for (n, u) in [
        ("material_table", &ini.material_table),
        ("assembly_table", &ini.assembly_table),
    ] {
        pose(&u.pose, &format!("initial.{n}.pose"), out);
        rates(&u.rates, &format!("initial.{n}.rates"), out);
    }
    count(raw.steps.len(), 1, MAX_STEPS, "steps", "step", out);
    Index {
        workpieces,
        slots,
        base_ok,
        table_ok,
        workpiece_ok,
        granite_ok,
    }
}

/// Where each workpiece starts, by workpiece index: every workpiece in one free slot,
/// every entry of `[initial.workpieces]` a known workpiece and slot.
pub(super) fn initial_slots(
    raw: &ScenarioFile,
    index: &Index,
    out: &mut Problems,
) -> Vec<Option<(TableId, usize)>> {
    let tables = [&raw.material_table, &raw.assembly_table];
    let mut at: HashMap<&str, (TableId, usize)> = HashMap::new();
    let mut taken: HashMap<(TableId, usize), &str> = HashMap::new();
    for (wname, place) in &raw.initial.workpieces {
        let p = format!("initial.workpieces.{}", key(wname));
        if !index.workpieces.contains_key(wname.as_str()) {
            out.push(format!("{p}: unknown workpiece {}", quote(wname)));
        }
        match parse_slot_ref(place) {
            None => out.push(format!(
                "{p}: {} is not \"MS:slot\" or \"AS:slot\"",
                quote(place)
            )),
            Some((t, slot)) => match index.slots[t.index()].get(slot) {
                None => out.push(format!(
                    "{p}: no slot {} on {}",
                    quote(slot),
                    t.system_name()
                )),
                Some(&k) => {
                    if let Some(other) = taken.get(&(t, k)) {
                        out.push(format!(
                            "{p}: slot {} of {} is already taken by {}",
                            quote(&tables[t.index()].slots[k].name),
                            t.system_name(),
                            quote(other)
                        ));
                    } else {
                        taken.insert((t, k), wname.as_str());
                    }
                    at.insert(wname.as_str(), (t, k));
                }
            },
        }
    }
    let mut slots = Vec::with_capacity(raw.workpieces.len());
    for (i, w) in raw.workpieces.iter().enumerate() {
        let s = at.get(w.name.as_str()).copied();
        if s.is_none() && !raw.initial.workpieces.contains_key(&w.name) {
            out.push(format!(
                "initial.workpieces: workpiece[{i}] {} has no initial slot",
                quote(&w.name)
            ));
        }
        slots.push(s);
    }
    slots
}
