//! The checks of where things are at the start: slots on their table and apart, parts in
//! their slots clear of each other, the units on the granite and clear of each other,
//! the joints within their limits.
//!
//! Linear or `n log n` in the file: slots are bucketed on a grid of
//! [`MIN_SLOT_SEPARATION`], parts are swept along x by their boxes, and each polygon
//! test is bounded by [`MAX_VERTICES`] squared.

use std::collections::HashMap;

use glam::DVec2;

use super::limits::*;
use super::polygon::{self, aabb, placed};
use super::text::{num, quote, Problems};
use super::validate::{joints_within_limits, key, sig, Index};
use super::ScenarioFile;
use crate::geom::Pose;
use crate::model::{TableId, TableModel};

fn finite_pose(p: &Pose) -> bool {
    p.p.x.is_finite()
        && p.p.y.is_finite()
        && p.theta.is_finite()
        && p.p.x.abs() <= MAX_COORD
        && p.p.y.abs() <= MAX_COORD
}

fn table_name(t: TableId) -> &'static str {
    match t {
        TableId::Material => "material_table",
        TableId::Assembly => "assembly_table",
    }
}

/// Slots within their table's outline (the resting part's centre of mass over the table,
/// or it falls off) and no two at the same position.
fn slots(t: &TableModel, tid: TableId, outline_ok: bool, out: &mut Problems) {
    let tn = table_name(tid);
    let cell = MIN_SLOT_SEPARATION;
    let cell_of = |p: DVec2| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, s) in t.slots.iter().enumerate().take(MAX_SLOTS) {
        if !finite_pose(&s.pose) {
            continue;
        }
        let p = s.pose.p;
        if outline_ok {
            let d = polygon::outside_by(&t.outline, p);
            if d > TOUCH {
                out.push(format!(
                    "{tn}.slots[{i}].pose: the slot [{}, {}] is {} m outside the table's outline (a part resting there would fall off)",
                    num(p.x),
                    num(p.y),
                    sig(d)
                ));
            }
        }
        let (cx, cy) = cell_of(p);
        let mut clash = None;
        'near: for dx in -1..=1 {
            for dy in -1..=1 {
                if let Some(v) = grid.get(&(cx + dx, cy + dy)) {
                    if let Some(&j) = v
                        .iter()
                        .find(|&&j| (t.slots[j].pose.p - p).length() < MIN_SLOT_SEPARATION)
                    {
                        clash = Some(j);
                        break 'near;
                    }
                }
            }
        }
        match clash {
            Some(j) => out.push(format!(
                "{tn}.slots[{i}].pose: slot {} is at the position of slot {} ({tn}.slots[{j}]), closer than {} m",
                quote(&s.name),
                quote(&t.slots[j].name),
                num(MIN_SLOT_SEPARATION)
            )),
            None => grid.entry((cx, cy)).or_default().push(i),
        }
    }
}

/// Parts resting in their initial slots must not overlap.
fn resting_parts(
    raw: &ScenarioFile,
    index: &Index,
    initial: &[Option<(TableId, usize)>],
    out: &mut Problems,
) {
    let tables = [&raw.material_table, &raw.assembly_table];
    for tid in TableId::BOTH {
        let t = tables[tid.index()];
        // (workpiece, slot, outline in the table frame, its box)
        let mut parts: Vec<(usize, usize, Vec<DVec2>, polygon::Aabb)> = Vec::new();
        let mut claimed = std::collections::HashSet::new();
        for (w, at) in initial.iter().enumerate().take(MAX_WORKPIECES) {
            let Some((tt, k)) = *at else { continue };
            if tt != tid || !index.workpiece_ok.get(w).copied().unwrap_or(false) {
                continue;
            }
            // A duplicate name or a slot already taken is reported already.
            let name = raw.workpieces[w].name.as_str();
            if index.workpieces.get(name) != Some(&w) || !claimed.insert(k) {
                continue;
            }
            let pose = &t.slots[k].pose;
            if !finite_pose(pose) {
                continue;
            }
            let vs = placed(&raw.workpieces[w].outline, pose);
            let b = aabb(&vs);
            parts.push((w, k, vs, b));
        }
        parts.sort_by(|a, b| a.3.min.x.total_cmp(&b.3.min.x));
        for i in 0..parts.len() {
            for j in i + 1..parts.len() {
                if parts[j].3.min.x >= parts[i].3.max.x - TOUCH {
                    break;
                }
                if polygon::overlap(&parts[i].2, &parts[j].2, TOUCH) {
                    let (wi, ki) = (parts[i].0, parts[i].1);
                    let (wj, kj) = (parts[j].0, parts[j].1);
                    let (wi, ki, wj, kj) = if wi < wj {
                        (wi, ki, wj, kj)
                    } else {
                        (wj, kj, wi, ki)
                    };
                    let wn = key(&raw.workpieces[wj].name);
                    out.push(format!(
                        "initial.workpieces.{wn}: {wn} in slot {} overlaps {} in slot {} on {}",
                        key(&t.slots[kj].name),
                        key(&raw.workpieces[wi].name),
                        key(&t.slots[ki].name),
                        tid.system_name()
                    ));
                }
            }
        }
    }
}

/// The units on the granite and clear of each other at the start.
fn units(raw: &ScenarioFile, index: &Index, out: &mut Problems) {
    let ini = &raw.initial;
    let g = &raw.granite;
    let units: [(&str, &str, bool, &[DVec2], &Pose); 3] = [
        (
            "initial.robot.pose",
            "the robot base",
            index.base_ok,
            &raw.robot.base.outline,
            &ini.robot.pose,
        ),
        (
            "initial.material_table.pose",
            "the material table (MS)",
            index.table_ok[0],
            &raw.material_table.outline,
            &ini.material_table.pose,
        ),
        (
            "initial.assembly_table.pose",
            "the assembly table (AS)",
            index.table_ok[1],
            &raw.assembly_table.outline,
            &ini.assembly_table.pose,
        ),
    ];
    let mut shapes: Vec<Option<Vec<DVec2>>> = Vec::with_capacity(3);
    for (path, what, ok, outline, pose) in units {
        if !ok || !finite_pose(pose) {
            shapes.push(None);
            continue;
        }
        let vs = placed(outline, pose);
        if index.granite_ok {
            if let Some(v) = vs.iter().find(|v| !g.contains(**v)) {
                out.push(format!(
                    "{path}: {what} starts off the granite: its outline reaches [{}, {}] in F, the granite is [{}, {}] to [{}, {}]",
                    sig(v.x),
                    sig(v.y),
                    num(g.min.x),
                    num(g.min.y),
                    num(g.max.x),
                    num(g.max.y)
                ));
            }
        }
        shapes.push(Some(vs));
    }
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        if let (Some(a), Some(b)) = (&shapes[i], &shapes[j]) {
            if polygon::overlap(a, b, TOUCH) {
                out.push(format!(
                    "{}: {} starts on top of {}: their outlines overlap",
                    units[i].0, units[i].1, units[j].1
                ));
            }
        }
    }
}

/// Every check of where things are at the start. `initial` is each workpiece's initial
/// slot, by workpiece index (`None` where it has none).
pub(super) fn check(
    raw: &ScenarioFile,
    index: &Index,
    initial: &[Option<(TableId, usize)>],
    out: &mut Problems,
) {
    for tid in TableId::BOTH {
        let t = [&raw.material_table, &raw.assembly_table][tid.index()];
        slots(t, tid, index.table_ok[tid.index()], out);
    }
    resting_parts(raw, index, initial, out);
    units(raw, index, out);
    joints_within_limits(&raw.initial.robot.q, raw, "initial.robot.q_deg", out);
}
