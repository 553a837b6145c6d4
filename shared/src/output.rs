//! The CSV record of a plan: `bodies.csv`, `systems.csv`, `thrust.csv`, `nozzles.csv`,
//! `events.csv` and `shapes.csv` (formats in the README).
//!
//! Output times are the multiples of the output step plus the start of every segment, so
//! every impulsive event has a row at its time showing the rates after it. `thrust.csv`
//! also has a row at the end of each propulsion with the thrust just before it ends (two
//! rows share that time), so that integrating it by the trapezoidal rule sees the jump.

use std::io::Write;
use std::path::Path;

use crate::model::{ArmId, Model};
use crate::plan::{Motion, Plan, Segment, Thrust};
use crate::world::{body_names, BodyState};

/// Header of `bodies.csv` (and, with `system` for `body`, of `systems.csv`).
pub const BODIES_HEADER: &str = "t,body,mass,inertia,x,y,theta,vx,vy,omega";
/// Header of `systems.csv`.
pub const SYSTEMS_HEADER: &str = "t,system,mass,inertia,x,y,theta,vx,vy,omega";
/// Header of `thrust.csv`.
pub const THRUST_HEADER: &str = "t,f1x,f1y,f2x,f2y,t1x,t1y,t2x,t2y";
/// Header of `nozzles.csv`.
pub const NOZZLES_HEADER: &str = "t,n1,n2,n3,n4,n5,n6,n7,n8";
/// Header of `events.csv`.
pub const EVENTS_HEADER: &str =
    "t,step,primitive,event,node,rs_vx,rs_vy,rs_omega,ms_vx,ms_vy,ms_omega,as_vx,as_vy,as_omega";
/// Header of `shapes.csv`.
pub const SHAPES_HEADER: &str = "body,vertex,x,y";

/// The output instants of one segment: its start, the grid points inside it, and its end
/// if it is the last segment.
fn segment_times(seg: &Segment, dt: f64, last: bool) -> Vec<f64> {
    let mut ts = vec![seg.t0];
    let mut k = (seg.t0 / dt).floor() as i64 + 1;
    loop {
        let t = k as f64 * dt;
        if t >= seg.t1 - 1e-9 {
            break;
        }
        if t > seg.t0 + 1e-9 {
            ts.push(t);
        }
        k += 1;
    }
    if last && seg.t1 > seg.t0 {
        ts.push(seg.t1);
    }
    ts
}

/// Opens a record file of a run: appended to when `append` (a restarted process goes on
/// with the record of its run), else created empty.
pub fn record_file(path: &Path, append: bool) -> std::io::Result<std::fs::File> {
    if append {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
    } else {
        std::fs::File::create(path)
    }
}

/// Samples the plan at the output instants (see the module docs).
pub fn samples(plan: &Plan, dt: f64) -> impl Iterator<Item = (f64, &Segment)> + '_ {
    let n = plan.segments.len();
    plan.segments
        .iter()
        .enumerate()
        .filter(move |(i, s)| s.t1 > s.t0 || *i + 1 == n)
        .flat_map(move |(i, s)| {
            segment_times(s, dt, i + 1 == n)
                .into_iter()
                .map(move |t| (t, s))
        })
}

fn f(out: &mut String, x: f64) {
    use std::fmt::Write as _;
    out.push(',');
    let _ = write!(out, "{x}");
}

fn body_row(out: &mut String, t: f64, name: &str, b: &BodyState) {
    use std::fmt::Write as _;
    let _ = write!(out, "{t},{name}");
    for x in [
        b.mass, b.inertia, b.com.x, b.com.y, b.theta, b.v.x, b.v.y, b.omega,
    ] {
        f(out, x);
    }
    out.push('\n');
}

fn thrust_row(out: &mut String, t: f64, th: &Thrust) {
    use std::fmt::Write as _;
    let _ = write!(out, "{t}");
    for x in [
        th.force[0].x,
        th.force[0].y,
        th.force[1].x,
        th.force[1].y,
        th.point[0].x,
        th.point[0].y,
        th.point[1].x,
        th.point[1].y,
    ] {
        f(out, x);
    }
    out.push('\n');
}

fn nozzle_row(out: &mut String, t: f64, th: &Thrust) {
    use std::fmt::Write as _;
    let _ = write!(out, "{t}");
    for x in th.nozzles.iter().flatten() {
        f(out, *x);
    }
    out.push('\n');
}

/// Writes the record of `plan` into `dir` (which must exist) at output step `dt`.
pub fn write_all(plan: &Plan, dir: &Path, dt: f64) -> std::io::Result<()> {
    let model = &plan.model;
    let names = body_names(model);
    let mut bodies = String::with_capacity(1 << 20);
    let mut systems = String::with_capacity(1 << 18);
    let mut thrust = String::with_capacity(1 << 18);
    let mut nozzles = String::with_capacity(1 << 18);
    bodies.push_str(BODIES_HEADER);
    bodies.push('\n');
    systems.push_str(SYSTEMS_HEADER);
    systems.push('\n');
    thrust.push_str(THRUST_HEADER);
    thrust.push('\n');
    nozzles.push_str(NOZZLES_HEADER);
    nozzles.push('\n');
    let mut prev: Option<&Segment> = None;
    for (t, seg) in samples(plan, dt) {
        if let Some(p) = prev {
            if !std::ptr::eq(p, seg) && matches!(p.motion, Motion::Propel(_)) {
                // The thrust just before the propulsion ended.
                let th = p.thrust_at(model, p.t1);
                thrust_row(&mut thrust, p.t1, &th);
                nozzle_row(&mut nozzles, p.t1, &th);
            }
        }
        prev = Some(seg);
        let w = seg.state_at(model, t);
        for (name, b) in names.iter().zip(w.bodies(model).iter()) {
            body_row(&mut bodies, t, name, b);
        }
        let s = w.systems(model);
        for (name, st) in [("RS", &s.rs), ("MS", &s.ms), ("AS", &s.as_)] {
            let b = BodyState {
                mass: st.mass,
                inertia: st.inertia,
                com: st.com,
                theta: st.theta,
                v: st.v,
                omega: st.omega,
            };
            body_row(&mut systems, t, name, &b);
        }
        let th = seg.thrust_at(model, t);
        thrust_row(&mut thrust, t, &th);
        nozzle_row(&mut nozzles, t, &th);
    }
    std::fs::write(dir.join("bodies.csv"), bodies)?;
    std::fs::write(dir.join("systems.csv"), systems)?;
    std::fs::write(dir.join("thrust.csv"), thrust)?;
    std::fs::write(dir.join("nozzles.csv"), nozzles)?;
    write_events(plan, &dir.join("events.csv"))?;
    write_shapes(model, &dir.join("shapes.csv"))?;
    Ok(())
}

fn write_events(plan: &Plan, path: &Path) -> std::io::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    w.write_record(EVENTS_HEADER.split(','))?;
    for e in &plan.events {
        let mut rec = vec![
            e.t.to_string(),
            e.step.to_string(),
            e.primitive.to_string(),
            e.event.to_string(),
            e.node.map(|n| n.to_string()).unwrap_or_default(),
        ];
        rec.extend(e.rates.iter().flatten().map(|x| x.to_string()));
        w.write_record(&rec)?;
    }
    w.flush()?;
    Ok(())
}

/// Width of the rectangles drawn for the links (m).
const LINK_WIDTH: f64 = 0.04;

fn write_shapes(model: &Model, path: &Path) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(out, "{SHAPES_HEADER}")?;
    let mut poly = |name: &str, vs: &[glam::DVec2], origin: glam::DVec2| -> std::io::Result<()> {
        for (i, v) in vs.iter().enumerate() {
            let r = *v - origin;
            writeln!(out, "{name},{i},{},{}", r.x, r.y)?;
        }
        Ok(())
    };
    let r = &model.robot;
    poly("base", &r.base.outline, r.base.com)?;
    for arm in ArmId::BOTH {
        for (i, l) in r.arm(arm).links.iter().enumerate() {
            let len = if i == 2 {
                r.arm(arm).gripper.p.x.max(l.length)
            } else {
                l.length
            };
            let h = LINK_WIDTH / 2.0;
            let rect = [
                glam::DVec2::new(0.0, -h),
                glam::DVec2::new(len, -h),
                glam::DVec2::new(len, h),
                glam::DVec2::new(0.0, h),
            ];
            poly(&format!("{}{}", arm.name(), i + 1), &rect, l.com)?;
        }
    }
    for (name, t) in [("MS", &model.tables[0]), ("AS", &model.tables[1])] {
        poly(name, &t.outline, t.com)?;
    }
    for w in &model.workpieces {
        poly(&w.name, &w.outline, glam::DVec2::ZERO)?;
    }
    let g = &model.granite;
    let corners = [
        g.min,
        glam::DVec2::new(g.max.x, g.min.y),
        g.max,
        glam::DVec2::new(g.min.x, g.max.y),
    ];
    poly("granite", &corners, glam::DVec2::ZERO)?;
    out.flush()
}
