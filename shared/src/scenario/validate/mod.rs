//! The checks of each field of a scenario on its own: numbers finite and within their
//! bounds, outlines simple polygons of enough area, inertias that the mass and the
//! outline allow, names that are identifiers and unique, counts within their bounds.
//! Then the references between fields (initial slots, the steps' parts and slots) and
//! the scenario's budgets (simulated time, integration steps, record size).
//!
//! Everything is linear in the file: names are looked up in hash maps, per-outline work
//! is bounded by [`MAX_VERTICES`], and a list longer than its bound is reported and
//! only its first bound-many items are checked.

use std::collections::HashMap;

use glam::DVec2;

use super::limits::*;
use super::polygon;
use super::text::{bytes, num, quote, Problems};
use super::{parse_slot_ref, ScenarioFile, Step};
use crate::geom::Pose;
use crate::kinematics::NB;
use crate::model::{ArmModel, TableId, TableModel, WorkpieceModel};

/// Names a workpiece may not take: the other bodies and systems of the record
/// (`bodies.csv`, `systems.csv`, `shapes.csv`).
pub const RESERVED_NAMES: [&str; 11] = [
    "base", "A1", "A2", "A3", "B1", "B2", "B3", "MS", "AS", "RS", "granite",
];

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

/// Three significant digits, for derived bounds.
pub(super) fn sig(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return num(v);
    }
    let e = v.abs().log10().floor() as i32;
    if !(-4..7).contains(&e) {
        return format!("{v:.2e}");
    }
    let d = (2 - e).max(0) as usize;
    format!("{v:.d$}")
}

/// An angle in radians shown in degrees, as written.
pub(super) fn deg(v: f64) -> String {
    // Twelve significant digits undo the round trip through radians.
    let d = v.to_degrees();
    num(format!("{d:.11e}").parse().unwrap_or(d))
}

/// `v` within `[lo, hi]` (or `(lo, hi]` when `open_lo`), `unit` and `why` in the message.
#[allow(clippy::too_many_arguments)]
fn within(
    v: f64,
    lo: f64,
    hi: f64,
    open_lo: bool,
    unit: &str,
    why: &str,
    path: &str,
    out: &mut Problems,
) -> bool {
    let ok = v.is_finite() && (if open_lo { v > lo } else { v >= lo }) && v <= hi;
    if !ok {
        let range = format!(
            "{}{}, {}]",
            if open_lo { "(" } else { "[" },
            num(lo),
            num(hi)
        );
        let fin = if v.is_finite() { "" } else { "finite and " };
        out.push(format!(
            "{path}: must be {fin}within {range}{unit}{why} (got {})",
            num(v)
        ));
    }
    ok
}

/// A positive number (`must be finite and > 0`).
fn positive(v: f64, path: &str, out: &mut Problems) -> bool {
    if !v.is_finite() || v <= 0.0 {
        out.push(format!("{path}: must be finite and > 0 (got {})", num(v)));
        return false;
    }
    true
}

/// A mass: positive, then within the range of what it is.
fn mass(v: f64, range: [f64; 2], what: &str, path: &str, out: &mut Problems) -> bool {
    positive(v, path, out)
        && within(
            v,
            range[0],
            range[1],
            false,
            " kg",
            &format!(", the range of {what}"),
            path,
            out,
        )
}

/// Coordinates: finite and within [`MAX_COORD`].
fn coords(vs: &[f64], path: &str, out: &mut Problems) -> bool {
    if let Some(v) = vs.iter().find(|v| !v.is_finite()) {
        out.push(format!("{path}: must be finite (got {})", num(*v)));
        return false;
    }
    if let Some(v) = vs.iter().find(|v| v.abs() > MAX_COORD) {
        out.push(format!(
            "{path}: coordinates must be within +-{} m (got {})",
            num(MAX_COORD),
            num(*v)
        ));
        return false;
    }
    true
}

fn point(v: DVec2, path: &str, out: &mut Problems) -> bool {
    coords(&[v.x, v.y], path, out)
}

/// An angle (radians) finite and within [`MAX_ANGLE_DEG`].
fn angle(a: f64, path: &str, out: &mut Problems) -> bool {
    if !a.is_finite() {
        out.push(format!("{path}: must be finite (got {})", num(a)));
        return false;
    }
    if a.to_degrees().abs() > MAX_ANGLE_DEG + 1e-9 {
        out.push(format!(
            "{path}: the angle must be within +-{} deg (got {})",
            num(MAX_ANGLE_DEG),
            deg(a)
        ));
        return false;
    }
    true
}

fn pose(p: &Pose, path: &str, out: &mut Problems) -> bool {
    coords(&[p.p.x, p.p.y], path, out) && angle(p.theta, path, out)
}

/// Rates `[vx, vy, omega]` (m/s, rad/s) a unit can have on the granite.
fn rates(r: &[f64; 3], path: &str, out: &mut Problems) -> bool {
    if let Some(v) = r.iter().find(|v| !v.is_finite()) {
        out.push(format!("{path}: must be finite (got {})", num(*v)));
        return false;
    }
    let speed = r[0].hypot(r[1]);
    if speed > MAX_SPEED {
        out.push(format!(
            "{path}: a speed of {} m/s is more than the {} m/s a unit may have on the granite",
            sig(speed),
            num(MAX_SPEED)
        ));
        return false;
    }
    if r[2].to_degrees().abs() > MAX_TURN_RATE_DEG + 1e-9 {
        out.push(format!(
            "{path}: a turn rate of {} deg/s is more than the {} deg/s a unit may have",
            deg(r[2]),
            num(MAX_TURN_RATE_DEG)
        ));
        return false;
    }
    true
}

/// A name: an identifier of at most [`MAX_NAME_LEN`] characters.
pub(super) fn name(s: &str, path: &str, out: &mut Problems) -> bool {
    if s.is_empty() {
        out.push(format!("{path}: a name cannot be empty"));
        return false;
    }
    if let Some(c) = s
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        out.push(format!(
            "{path}: {} is not a name ({c:?} in it): use letters, digits, _ and - only",
            quote(s)
        ));
        return false;
    }
    if s.len() > MAX_NAME_LEN {
        out.push(format!(
            "{path}: {} is longer than the {MAX_NAME_LEN} characters a name may have",
            quote(s)
        ));
        return false;
    }
    true
}

/// A list's length within `[min, max]`; `what` names its items.
fn count(n: usize, min: usize, max: usize, what: &str, path: &str, out: &mut Problems) -> bool {
    if n == 0 && min == 1 {
        out.push(format!("{path}: none given; at least one is needed"));
        false
    } else if n < min {
        out.push(format!("{path}: at least {min} {what} needed (got {n})"));
        false
    } else if n > max {
        out.push(format!("{path}: at most {max} {what} (got {n})"));
        false
    } else {
        true
    }
}

/// An outline: 3 to [`MAX_VERTICES`] finite vertices, a simple polygon of at least
/// `min_area`.
fn outline(vs: &[DVec2], min_area: f64, path: &str, out: &mut Problems) -> bool {
    if !count(vs.len(), 3, MAX_VERTICES, "vertices", path, out) {
        return false;
    }
    for (i, v) in vs.iter().enumerate() {
        if !point(*v, &format!("{path}[{i}]"), out) {
            return false;
        }
    }
    let a = polygon::area(vs);
    if a < min_area {
        out.push(format!(
            "{path}: encloses {} m^2; an outline must be a simple polygon of at least {} m^2",
            sig(a),
            num(min_area)
        ));
        return false;
    }
    if let Some(why) = polygon::not_simple(vs) {
        out.push(format!("{path}: not a simple polygon: {why}"));
        return false;
    }
    true
}

/// A centroidal inertia within what the mass and the outline allow: from
/// [`INERTIA_PLATE_FRACTION`] of the outline as a uniform plate to all the mass at the
/// outline's farthest vertex from the centre of mass `com`.
fn inertia(
    i: f64,
    m: Option<f64>,
    shape: Option<(&[DVec2], DVec2)>,
    what: &str,
    path: &str,
    out: &mut Problems,
) {
    if !positive(i, path, out) {
        return;
    }
    let (Some(m), Some((vs, com))) = (m, shape) else {
        return;
    };
    let plate = polygon::plate_inertia(vs, m);
    let lo = INERTIA_PLATE_FRACTION * plate;
    let hi = m * polygon::farthest_sq(vs, com);
    if i < lo * (1.0 - 1e-9) || i > hi * (1.0 + 1e-9) {
        out.push(format!(
            "{path}: must be within [{}, {}] kg m^2 for {} kg in {what}: from {} of it as a uniform plate ({}) to all the mass at its farthest point from the centre of mass (got {})",
            sig(lo),
            sig(hi),
            num(m),
            num(INERTIA_PLATE_FRACTION),
            sig(plate),
            num(i)
        ));
    }
}

/// Two bulbs, finite and apart.
fn bulbs(bs: &[DVec2], what: &str, path: &str, out: &mut Problems) {
    if bs.len() != 2 {
        out.push(format!("{path}: {what} has 2 bulbs (got {})", bs.len()));
        return;
    }
    let ok = bs
        .iter()
        .enumerate()
        .all(|(i, b)| point(*b, &format!("{path}[{i}]"), out));
    if ok && (bs[0] - bs[1]).length() < MIN_BULB_SEPARATION {
        out.push(format!(
            "{path}: the two bulbs must be at least {} m apart (the PSD tells the unit's angle from them)",
            num(MIN_BULB_SEPARATION)
        ));
    }
}

/// The centre of mass within the outline's convex hull (where a body's centre of mass
/// always is).
fn com_in_hull(com: DVec2, vs: &[DVec2], path: &str, out: &mut Problems) {
    let d = polygon::outside_hull_by(vs, com);
    if d > TOUCH {
        out.push(format!(
            "{path}: the centre of mass [{}, {}] is {} m outside the outline's convex hull, where a body's centre of mass lies",
            num(com.x),
            num(com.y),
            sig(d)
        ));
    }
}

fn arm(a: &ArmModel, an: &str, out: &mut Problems) {
    point(a.shoulder, &format!("robot.{an}.shoulder"), out);
    angle(a.zero_angle, &format!("robot.{an}.zero_angle_deg"), out);
    pose(&a.gripper, &format!("robot.{an}.gripper"), out);
    for (i, l) in a.links.iter().enumerate() {
        let p = format!("robot.{an}.links[{i}]");
        let len_ok = positive(l.length, &format!("{p}.length"), out)
            && within(
                l.length,
                LINK_LENGTH[0],
                LINK_LENGTH[1],
                false,
                " m",
                "",
                &format!("{p}.length"),
                out,
            );
        let m_ok = mass(
            l.mass,
            LINK_MASS,
            "a link of an arm",
            &format!("{p}.mass"),
            out,
        );
        let com_ok = point(l.com, &format!("{p}.com"), out);
        // The link drawn as a rectangle along its length (link 3 out to the gripper), as
        // in the record's shapes.
        let len = if i == 2 && a.gripper.p.x.abs() <= MAX_COORD {
            a.gripper.p.x.max(l.length)
        } else {
            l.length
        };
        let h = LINK_WIDTH / 2.0;
        let rect = [
            DVec2::new(0.0, -h),
            DVec2::new(len, -h),
            DVec2::new(len, h),
            DVec2::new(0.0, h),
        ];
        let shape = (len_ok && com_ok).then_some((&rect[..], l.com));
        inertia(
            l.inertia,
            m_ok.then_some(l.mass),
            shape,
            &format!("a link {} m long", sig(len)),
            &format!("{p}.inertia"),
            out,
        );
    }
    for (i, [lo, hi]) in a.joint_limits.iter().enumerate() {
        let p = format!("robot.{an}.joint_limits_deg[{i}]");
        if angle(*lo, &p, out) && angle(*hi, &p, out) && lo >= hi {
            out.push(format!("{p}: min must be below max"));
        }
    }
}

fn table<'a>(
    t: &'a TableModel,
    tn: &str,
    slots: &mut HashMap<&'a str, usize>,
    out: &mut Problems,
) -> bool {
    let m_ok = mass(
        t.mass,
        UNIT_MASS,
        "an air-bearing unit",
        &format!("{tn}.mass"),
        out,
    );
    let com_ok = point(t.com, &format!("{tn}.com"), out);
    let o_ok = outline(&t.outline, MIN_UNIT_AREA, &format!("{tn}.outline"), out);
    if o_ok && com_ok {
        com_in_hull(t.com, &t.outline, &format!("{tn}.com"), out);
    }
    inertia(
        t.inertia,
        m_ok.then_some(t.mass),
        (o_ok && com_ok).then_some((&t.outline[..], t.com)),
        "this outline",
        &format!("{tn}.inertia"),
        out,
    );
    bulbs(&t.bulbs, "a table", &format!("{tn}.bulbs"), out);
    count(
        t.slots.len(),
        0,
        MAX_SLOTS,
        "slots",
        &format!("{tn}.slots"),
        out,
    );
    for (i, sl) in t.slots.iter().enumerate().take(MAX_SLOTS) {
        let p = format!("{tn}.slots[{i}]");
        pose(&sl.pose, &format!("{p}.pose"), out);
        if name(&sl.name, &format!("{p}.name"), out) {
            if let Some(first) = slots.get(sl.name.as_str()) {
                out.push(format!(
                    "{p}.name: duplicate slot {} (also {tn}.slots[{first}])",
                    quote(&sl.name)
                ));
            }
        }
        slots.entry(sl.name.as_str()).or_insert(i);
    }
    o_ok
}

fn workpiece<'a>(
    w: &'a WorkpieceModel,
    i: usize,
    index: &mut HashMap<&'a str, usize>,
    out: &mut Problems,
) -> bool {
    let p = format!("workpiece[{i}]");
    if name(&w.name, &format!("{p}.name"), out) {
        if RESERVED_NAMES.contains(&w.name.as_str()) {
            out.push(format!(
                "{p}.name: {} names another body of the record ({})",
                quote(&w.name),
                RESERVED_NAMES.join(", ")
            ));
        } else if let Some(first) = index.get(w.name.as_str()) {
            out.push(format!(
                "{p}.name: duplicate workpiece {} (also workpiece[{first}])",
                quote(&w.name)
            ));
        }
    }
    index.entry(w.name.as_str()).or_insert(i);
    let m_ok = mass(
        w.mass,
        WORKPIECE_MASS,
        "a workpiece",
        &format!("{p}.mass"),
        out,
    );
    let o_ok = outline(&w.outline, MIN_WORKPIECE_AREA, &format!("{p}.outline"), out);
    if o_ok {
        com_in_hull(DVec2::ZERO, &w.outline, &format!("{p}.outline"), out);
    }
    inertia(
        w.inertia,
        m_ok.then_some(w.mass),
        o_ok.then_some((&w.outline[..], DVec2::ZERO)),
        "this outline",
        &format!("{p}.inertia"),
        out,
    );
    // Where a gripper holds it and where others join it: on the part.
    let on_part = |q: DVec2, what: &str, path: &str, out: &mut Problems| {
        let d = polygon::outside_by(&w.outline, q);
        if d > FEATURE_OFFSET {
            out.push(format!(
                "{path}: the {what} [{}, {}] is {} m outside the part's outline",
                num(q.x),
                num(q.y),
                sig(d)
            ));
        }
    };
    if pose(&w.grasp, &format!("{p}.grasp"), out) && o_ok {
        on_part(w.grasp.p, "grasp point", &format!("{p}.grasp"), out);
    }
    count(
        w.features.len(),
        0,
        MAX_FEATURES,
        "features",
        &format!("{p}.features"),
        out,
    );
    let mut seen: HashMap<&str, usize> = HashMap::new();
    for (k, f) in w.features.iter().enumerate().take(MAX_FEATURES) {
        let fp = format!("{p}.features[{k}]");
        if name(&f.name, &format!("{fp}.name"), out) {
            if let Some(first) = seen.get(f.name.as_str()) {
                out.push(format!(
                    "{fp}.name: duplicate feature {} (also {p}.features[{first}])",
                    quote(&f.name)
                ));
            }
        }
        seen.entry(f.name.as_str()).or_insert(k);
        if pose(&f.pose, &format!("{fp}.pose"), out) && o_ok {
            on_part(f.pose.p, "feature point", &format!("{fp}.pose"), out);
        }
    }
    o_ok
}

/// Every field on its own. Returns the lookups and which outlines are usable.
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

/// A name as a path element or in a message: itself if it is a valid name, else quoted
/// (and cut).
pub(super) fn key(k: &str) -> String {
    if !k.is_empty()
        && k.len() <= MAX_NAME_LEN
        && k.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        k.to_string()
    } else {
        quote(k)
    }
}

/// `"workpiece.feature"` naming a known workpiece and feature.
fn part_ref(s: &str, raw: &ScenarioFile, index: &Index, path: &str, out: &mut Problems) {
    let Some((w, f)) = s.split_once('.') else {
        out.push(format!("{path}: {} is not \"workpiece.feature\"", quote(s)));
        return;
    };
    let Some(&i) = index.workpieces.get(w) else {
        out.push(format!("{path}: unknown workpiece {}", quote(w)));
        return;
    };
    if !raw.workpieces[i].features.iter().any(|x| x.name == f) {
        out.push(format!(
            "{path}: workpiece {} has no feature {}",
            quote(w),
            quote(f)
        ));
    }
}

/// The joint limits of both arms, `[q1A, q2A, q3A, q1B, q2B, q3B]`, if they are valid.
fn limits(raw: &ScenarioFile) -> Option<[[f64; 2]; 6]> {
    let mut l = [[0.0; 2]; 6];
    for (a, arm) in [&raw.robot.arm_a, &raw.robot.arm_b].into_iter().enumerate() {
        for (i, [lo, hi]) in arm.joint_limits.iter().enumerate() {
            if !lo.is_finite() || !hi.is_finite() || lo >= hi {
                return None;
            }
            l[3 * a + i] = [*lo, *hi];
        }
    }
    Some(l)
}

/// Joint angles `q` (radians) within the joint limits.
pub(super) fn joints_within_limits(
    q: &[f64; 6],
    raw: &ScenarioFile,
    path: &str,
    out: &mut Problems,
) {
    let Some(l) = limits(raw) else {
        return;
    };
    for (j, v) in q.iter().enumerate() {
        let [lo, hi] = l[j];
        if v.is_finite() && (*v < lo - 1e-9 || *v > hi + 1e-9) {
            out.push(format!(
                "{path}[{j}]: {} deg is outside the limits [{}, {}] deg of joint {} of arm {}",
                deg(*v),
                deg(lo),
                deg(hi),
                j % 3 + 1,
                if j < 3 { "A" } else { "B" }
            ));
        }
    }
}

/// The steps: durations, references, and the scenario's budgets of simulated time,
/// integration steps and record size.
pub(super) fn steps(raw: &ScenarioFile, index: &Index, out: &mut Problems) {
    let mut total = 0.0;
    let mut integrated = 0.0;
    let as_slots = &index.slots[TableId::Assembly.index()];
    for (k, st) in raw.steps.iter().enumerate().take(MAX_STEPS) {
        let p = format!("step[{k}] ({})", st.name());
        let wp = |name: &str, out: &mut Problems| {
            if !index.workpieces.contains_key(name) {
                out.push(format!("{p}.part: unknown workpiece {}", quote(name)));
            }
        };
        let slot = |s: &str, out: &mut Problems| {
            let name = s.strip_prefix("AS:").unwrap_or(s);
            if !as_slots.contains_key(name) {
                out.push(format!(
                    "{p}.slot: the assembly table has no slot {}",
                    quote(name)
                ));
            }
        };
        let duration = |d: f64, lo: f64, out: &mut Problems| {
            within(
                d,
                lo,
                MAX_STEP_DURATION,
                false,
                " s",
                "",
                &format!("{p}.duration"),
                out,
            )
        };
        let dwell_ok = |d: f64, out: &mut Problems| {
            within(
                d,
                0.0,
                MAX_DWELL,
                false,
                " s",
                ": the dwell stands for the lift joint's stroke",
                &format!("{p}.dwell"),
                out,
            )
        };
        match st {
            Step::S {
                duration: d,
                a,
                b,
                via,
                join,
            } => {
                let legs = via.len().max(1) as f64;
                if within(
                    *d,
                    1e-3,
                    MAX_STEP_DURATION,
                    false,
                    " s",
                    "",
                    &format!("{p}.duration"),
                    out,
                ) {
                    if d * legs > MAX_STEP_DURATION {
                        out.push(format!(
                            "{p}.duration: {} legs of {} s last {} s, more than the {} s a step may take",
                            via.len(),
                            num(*d),
                            sig(d * legs),
                            num(MAX_STEP_DURATION)
                        ));
                    }
                    total += d * legs;
                    integrated += d * legs;
                }
                for (n, t) in [("a", a), ("b", b)] {
                    if let Some(t) = t {
                        pose(&t.pose, &format!("{p}.{n}.pose"), out);
                    }
                }
                if count(
                    via.len(),
                    0,
                    MAX_VIA,
                    "waypoints",
                    &format!("{p}.via_deg"),
                    out,
                ) {
                    for (i, v) in via.iter().enumerate() {
                        let vp = format!("{p}.via_deg[{i}]");
                        if v.iter().all(|x| x.is_finite()) {
                            joints_within_limits(&v.map(f64::to_radians), raw, &vp, out);
                        } else {
                            out.push(format!("{vp}: must be finite"));
                        }
                    }
                }
                if let Some([x, y]) = join {
                    part_ref(x, raw, index, &format!("{p}.join[0]"), out);
                    part_ref(y, raw, index, &format!("{p}.join[1]"), out);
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
                rates: r,
                duration: d,
            } => {
                if pose(to, &format!("{p}.to"), out)
                    && index.granite_ok
                    && !raw.granite.contains(to.p)
                {
                    out.push(format!(
                        "{p}.to: [{}, {}] is off the granite",
                        num(to.p.x),
                        num(to.p.y)
                    ));
                }
                rates(r, &format!("{p}.rates"), out);
                if duration(*d, 1e-2, out) {
                    total += d;
                    integrated += d;
                }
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
                duration: d,
                dwell,
                ms_rates,
                ..
            } => {
                wp(part, out);
                if duration(*d, 1e-2, out) {
                    total += d;
                    integrated += d;
                }
                if dwell_ok(*dwell, out) {
                    total += dwell;
                }
                rates(ms_rates, &format!("{p}.ms_rates"), out);
            }
            Step::PDR {
                part,
                slot: s,
                duration: d,
                dwell,
                as_rates,
            } => {
                wp(part, out);
                slot(s, out);
                if duration(*d, 1e-2, out) {
                    total += d;
                    integrated += d;
                }
                if dwell_ok(*dwell, out) {
                    total += dwell;
                }
                rates(as_rates, &format!("{p}.as_rates"), out);
            }
            Step::Wait { duration: d } => {
                if duration(*d, 1e-3, out) {
                    total += d;
                }
            }
        }
    }
    budgets(raw, total, integrated, out);
}

/// The scenario's simulated time, integration steps and record against their bounds.
fn budgets(raw: &ScenarioFile, total: f64, integrated: f64, out: &mut Problems) {
    // A relative 1e-9 lets sums of decimal durations meet a bound exactly.
    if total > MAX_SIMULATED_TIME * (1.0 + 1e-9) {
        out.push(format!(
            "step: the steps last {} s, more than the {} s of simulated time a scenario may take (an air-bearing unit's gas lasts less)",
            sig(total),
            num(MAX_SIMULATED_TIME)
        ));
    }
    let h = raw.settings.integration_step;
    if h.is_finite()
        && h >= INTEGRATION_STEP[0]
        && integrated / h > MAX_INTEGRATION_STEPS * (1.0 + 1e-9)
    {
        out.push(format!(
            "settings.integration_step: the self motions and propulsions last {} s, {} steps of {} s, more than the {} integration steps a scenario may take; raise integration_step or shorten the steps",
            sig(integrated),
            sig(integrated / h),
            num(h),
            num(MAX_INTEGRATION_STEPS)
        ));
    }
    let dt = raw.settings.output_step;
    if dt.is_finite() && dt >= OUTPUT_STEP[0] && total <= MAX_SIMULATED_TIME * (1.0 + 1e-9) {
        if let Err(e) = check_record(raw.workpieces.len(), raw.steps.len(), total, dt) {
            out.push(format!("settings.output_step: {e}"));
        }
    }
}

/// The estimated size of `float plan`'s record (bytes) for `workpieces` parts, `steps`
/// steps, `t_end` seconds at output step `dt`: per output instant one row per body
/// (the robot's, the two tables, the parts), per system, and for the thrust and the
/// nozzles; one instant per output step and per segment start.
pub fn record_bytes(workpieces: usize, steps: usize, t_end: f64, dt: f64) -> f64 {
    let instants = t_end / dt + 3.0 * steps as f64 + 1.0;
    let rows = (NB + 2 + workpieces + 3 + 2) as f64;
    instants * rows * RECORD_ROW_BYTES
}

/// Whether a record of `t_end` seconds at output step `dt` fits [`MAX_RECORD_BYTES`].
pub fn check_record(workpieces: usize, steps: usize, t_end: f64, dt: f64) -> Result<(), String> {
    let b = record_bytes(workpieces, steps, t_end, dt);
    if b > MAX_RECORD_BYTES {
        return Err(format!(
            "a record of {} s at {} s for {} bodies would take about {}, more than the {} a record may; raise the output step",
            sig(t_end),
            num(dt),
            NB + 2 + workpieces,
            bytes(b),
            bytes(MAX_RECORD_BYTES)
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_numbers() {
        assert_eq!(sig(0.0636), "0.0636");
        assert_eq!(sig(1.908), "1.91");
        assert_eq!(sig(0.000191), "0.000191");
        assert_eq!(sig(7200.0), "7200");
        assert_eq!(sig(2.5e9), "2.50e9");
        assert_eq!(deg(90f64.to_radians()), "90");
        assert_eq!(
            crate::kinematics::BODY_NAMES.len() + 4,
            RESERVED_NAMES.len()
        );
    }
}
