//! The record of a plan: `bodies.csv`, `systems.csv`, `thrust.csv`, `nozzles.csv`,
//! `events.csv` and `shapes.csv`, streamed to disk as they are produced (memory bounded
//! whatever the plan's length).
//!
//! Output times are the multiples of the output step plus the start of every segment, so
//! every impulsive event has a row at its time showing the rates after it; the last rows
//! are the plan's end state (after its last event). `thrust.csv` also has a row at the
//! end of each propulsion with the thrust just before it ends (two rows share that time),
//! so that integrating it by the trapezoidal rule sees the jump.

use std::path::Path;

use glam::DVec2;

use super::schema::{
    BodyRow, EventRow, NozzleRow, ShapeRow, ThrustRow, BODIES, EVENTS, NOZZLES, SHAPES, SYSTEMS,
    THRUST,
};
use super::table::TableError;
use crate::model::{link_rect, ArmId, Model};
use crate::plan::{Motion, Plan, Segment, Thrust};
use crate::world::{body_names, BodyState, World};

/// The output instants of one segment: its start, the grid points inside it, and its end
/// if it is the last segment.
fn segment_times(seg: &Segment, dt: f64, last: bool) -> impl Iterator<Item = f64> + '_ {
    let first = (seg.t0 / dt).floor() as i64 + 1;
    let inside = (first..)
        .map(move |k| k as f64 * dt)
        .take_while(move |t| *t < seg.t1 - 1e-9)
        .filter(move |t| *t > seg.t0 + 1e-9);
    let end = (last && seg.t1 > seg.t0).then_some(seg.t1);
    std::iter::once(seg.t0).chain(inside).chain(end)
}

/// Samples the plan at the output instants (see the module docs).
pub fn samples(plan: &Plan, dt: f64) -> impl Iterator<Item = (f64, &Segment)> + '_ {
    let n = plan.segments.len();
    plan.segments
        .iter()
        .enumerate()
        .filter(move |(i, s)| s.t1 > s.t0 || *i + 1 == n)
        .flat_map(move |(i, s)| segment_times(s, dt, i + 1 == n).map(move |t| (t, s)))
}

/// How many output instants [`samples`] gives, counted without evaluating the plan: the
/// size of the record before it is written.
pub fn sample_count(plan: &Plan, dt: f64) -> u64 {
    let n = plan.segments.len();
    plan.segments
        .iter()
        .enumerate()
        .filter(|(i, s)| s.t1 > s.t0 || *i + 1 == n)
        .map(|(i, s)| {
            // Grid points strictly inside, the start, and the end of the last.
            let inside = ((s.t1 - s.t0) / dt).ceil().max(0.0) as u64 + 1;
            inside + u64::from(i + 1 == n && s.t1 > s.t0)
        })
        .sum()
}

fn thrust_row(t: f64, th: &Thrust) -> ThrustRow {
    ThrustRow {
        t,
        f1x: th.force[0].x,
        f1y: th.force[0].y,
        f2x: th.force[1].x,
        f2y: th.force[1].y,
        t1x: th.point[0].x,
        t1y: th.point[0].y,
        t2x: th.point[1].x,
        t2y: th.point[1].y,
    }
}

fn nozzle_row(t: f64, th: &Thrust) -> NozzleRow {
    let mut n = [0.0; 8];
    for (o, x) in n.iter_mut().zip(th.nozzles.iter().flatten()) {
        *o = *x;
    }
    NozzleRow { t, n }
}

fn body_row(t: f64, name: &str, b: &BodyState) -> BodyRow {
    BodyRow {
        t,
        name: name.to_string(),
        mass: b.mass,
        inertia: b.inertia,
        x: b.com.x,
        y: b.com.y,
        theta: b.theta,
        vx: b.v.x,
        vy: b.v.y,
        omega: b.omega,
    }
}

/// The rows of `bodies.csv` for the world `w` at `t`, appended.
pub fn body_rows(model: &Model, names: &[String], t: f64, w: &World, out: &mut Vec<BodyRow>) {
    for (name, b) in names.iter().zip(w.bodies(model).iter()) {
        out.push(body_row(t, name, b));
    }
}

/// The rows of `systems.csv` (RS, MS, AS) for the world `w` at `t`, appended.
pub fn system_rows(model: &Model, t: f64, w: &World, out: &mut Vec<BodyRow>) {
    let s = w.systems(model);
    for (name, st) in [("RS", &s.rs), ("MS", &s.ms), ("AS", &s.as_)] {
        out.push(BodyRow {
            t,
            name: name.to_string(),
            mass: st.mass,
            inertia: st.inertia,
            x: st.com.x,
            y: st.com.y,
            theta: st.theta,
            vx: st.v.x,
            vy: st.v.y,
            omega: st.omega,
        });
    }
}

/// How much a record holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Written {
    /// Output instants.
    pub instants: u64,
    /// Rows over all files.
    pub rows: u64,
}

/// Writes the record of `plan` into `dir` (which must exist) at output step `dt`.
pub fn write_plan(plan: &Plan, dir: &Path, dt: f64) -> Result<Written, TableError> {
    let model = &plan.model;
    let names = body_names(model);
    let mut bodies = BODIES.create(dir)?;
    let mut systems = SYSTEMS.create(dir)?;
    let mut thrust = THRUST.create(dir)?;
    let mut nozzles = NOZZLES.create(dir)?;
    let mut written = Written::default();
    let (mut brows, mut srows) = (Vec::new(), Vec::new());
    let mut prev: Option<&Segment> = None;
    let mut it = samples(plan, dt).peekable();
    while let Some((t, seg)) = it.next() {
        if let Some(p) = prev {
            if !std::ptr::eq(p, seg) && matches!(p.motion, Motion::Propel(_)) {
                // The thrust just before the propulsion ended.
                let th = p.thrust_at(model, p.t1);
                thrust.write(&thrust_row(p.t1, &th))?;
                nozzles.write(&nozzle_row(p.t1, &th))?;
                written.rows += 2;
            }
        }
        prev = Some(seg);
        // The last instant shows the end state: after an event at the very end (a PDK or
        // PDR that ends the scenario) the segment's own state is the one before it.
        let w = if it.peek().is_none() {
            plan.end.clone()
        } else {
            seg.state_at(model, t)
        };
        brows.clear();
        srows.clear();
        body_rows(model, &names, t, &w, &mut brows);
        system_rows(model, t, &w, &mut srows);
        for r in &brows {
            bodies.write(r)?;
        }
        for r in &srows {
            systems.write(r)?;
        }
        let th = seg.thrust_at(model, t);
        thrust.write(&thrust_row(t, &th))?;
        nozzles.write(&nozzle_row(t, &th))?;
        written.instants += 1;
        written.rows += (brows.len() + srows.len() + 2) as u64;
    }
    bodies.flush()?;
    systems.flush()?;
    thrust.flush()?;
    nozzles.flush()?;
    let mut events = EVENTS.create(dir)?;
    for e in &plan.events {
        events.write(&EventRow {
            t: e.t,
            step: e.step,
            primitive: e.primitive.to_string(),
            event: e.event.to_string(),
            node: e.node,
            rates: e.rates,
        })?;
        written.rows += 1;
    }
    events.flush()?;
    written.rows += write_shapes(model, dir)?;
    Ok(written)
}

/// The outline of every body of `model` relative to its centre of mass in its frame, and
/// the granite's corners in F.
pub fn shapes(model: &Model) -> Vec<ShapeRow> {
    let mut out = Vec::new();
    let mut poly = |name: &str, vs: &[DVec2], origin: DVec2| {
        for (i, v) in vs.iter().enumerate() {
            let r = *v - origin;
            out.push(ShapeRow {
                body: name.to_string(),
                vertex: i,
                x: r.x,
                y: r.y,
            });
        }
    };
    let r = &model.robot;
    poly("base", &r.base.outline, r.base.com);
    for arm in ArmId::BOTH {
        for (i, l) in r.arm(arm).links.iter().enumerate() {
            let rect = link_rect(r.arm(arm).drawn_length(i));
            poly(&format!("{}{}", arm.name(), i + 1), &rect, l.com);
        }
    }
    for (name, t) in [("MS", &model.tables[0]), ("AS", &model.tables[1])] {
        poly(name, &t.outline, t.com);
    }
    for w in &model.workpieces {
        poly(&w.name, &w.outline, DVec2::ZERO);
    }
    let g = &model.granite;
    let corners = [
        g.min,
        DVec2::new(g.max.x, g.min.y),
        g.max,
        DVec2::new(g.min.x, g.max.y),
    ];
    poly("granite", &corners, DVec2::ZERO);
    out
}

/// Writes `shapes.csv` of `model` into `dir`; returns the rows written.
pub fn write_shapes(model: &Model, dir: &Path) -> Result<u64, TableError> {
    let rows = shapes(model);
    let mut w = SHAPES.create(dir)?;
    for r in &rows {
        w.write(r)?;
    }
    w.flush()?;
    Ok(rows.len() as u64)
}
