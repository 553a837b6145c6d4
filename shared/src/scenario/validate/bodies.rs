//! The checks of the bodies: outlines, inertias, bulbs and centres of mass, then the
//! robot's arms, the tables (with their slots) and the workpieces (with their names,
//! grasps and features).

use std::collections::HashMap;

use glam::DVec2;

use super::values::{angle, count, mass, name, point, pose, positive, sig, within};
use crate::model::{link_rect, ArmModel, TableModel, WorkpieceModel};
use crate::scenario::limits::*;
use crate::scenario::polygon;
use crate::scenario::text::{num, quote, Problems};

/// Names a workpiece may not take: the other bodies and systems of the record
/// (`bodies.csv`, `systems.csv`, `shapes.csv`).
pub const RESERVED_NAMES: [&str; 11] = [
    "base", "A1", "A2", "A3", "B1", "B2", "B3", "MS", "AS", "RS", "granite",
];

/// An outline: 3 to [`MAX_VERTICES`] finite vertices, a simple polygon of at least
/// `min_area`.
pub(super) fn outline(vs: &[DVec2], min_area: f64, path: &str, out: &mut Problems) -> bool {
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
pub(super) fn inertia(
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
pub(super) fn bulbs(bs: &[DVec2], what: &str, path: &str, out: &mut Problems) {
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
pub(super) fn com_in_hull(com: DVec2, vs: &[DVec2], path: &str, out: &mut Problems) {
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

pub(super) fn arm(a: &ArmModel, an: &str, out: &mut Problems) {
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
        let len = if a.gripper.p.x.abs() <= MAX_COORD {
            a.drawn_length(i)
        } else {
            l.length
        };
        let rect = link_rect(len);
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

pub(super) fn table<'a>(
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

pub(super) fn workpiece<'a>(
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
