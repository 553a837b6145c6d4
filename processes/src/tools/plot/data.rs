//! Reading an output folder: the rows of `bodies.csv`, `shapes.csv`, `systems.csv`,
//! `nozzles.csv` and `events.csv`, each checked, gathered into a `Data`; and, in a run
//! folder of `float up`, `estimates.csv`, `actuation.csv` and `plant_events.csv`
//! (a [`Run`]).

use std::collections::HashMap;
use std::path::Path;

use anyhow::{bail, Result};
use float_shared::records::{
    TableError, ACTUATION, BODIES, ESTIMATES, EVENTS, NOZZLES, PLANT_EVENTS, SHAPES,
    SYSTEMS as SYSTEMS_TABLE,
};

/// An error on row `line` of `table`'s file in `dir`.
fn row_error(dir: &Path, file: &str, line: u64, msg: impl std::fmt::Display) -> TableError {
    TableError::Row {
        path: dir.join(file),
        line,
        msg: msg.to_string(),
    }
}

/// Checks that every value is finite.
fn finite(dir: &Path, file: &str, line: u64, values: &[(&str, f64)]) -> Result<(), TableError> {
    match values.iter().find(|(_, v)| !v.is_finite()) {
        Some((col, v)) => Err(row_error(
            dir,
            file,
            line,
            format!("column `{col}`: `{v}` is not a finite number"),
        )),
        None => Ok(()),
    }
}

/// A planar pose: centre of mass and orientation in F.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Pose {
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) theta: f64,
}

impl Pose {
    /// The vertices of `outline` (body frame, relative to the centre of mass) in F.
    pub(super) fn place(&self, outline: &[(f64, f64)]) -> Vec<(f64, f64)> {
        let (s, c) = self.theta.sin_cos();
        outline
            .iter()
            .map(|&(x, y)| (self.x + c * x - s * y, self.y + s * x + c * y))
            .collect()
    }
}

/// One output time of `bodies.csv`: the pose of each body (indexed as `Data::bodies`).
pub(super) struct Frame {
    pub(super) t: f64,
    pub(super) poses: Vec<Option<Pose>>,
}

/// One row of `systems.csv` (what the plots use of it).
#[derive(Clone, Copy)]
pub(super) struct SystemRow {
    pub(super) t: f64,
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) theta: f64,
    pub(super) vx: f64,
    pub(super) vy: f64,
    pub(super) omega: f64,
}

impl SystemRow {
    /// `[x, y, theta, vx, vy, omega]`, in the order of an estimate's state.
    pub(super) fn state(&self) -> [f64; 6] {
        [self.x, self.y, self.theta, self.vx, self.vy, self.omega]
    }
}

/// One row of `events.csv` (what the plots use of it).
pub(super) struct Event {
    pub(super) t: f64,
    pub(super) step: u64,
    pub(super) primitive: String,
    pub(super) event: String,
}

/// A step of the plan: a primitive between its `start` and `end` events.
pub(super) struct Span {
    pub(super) t0: f64,
    pub(super) t1: f64,
    pub(super) primitive: String,
}

/// The content of an output folder.
pub(super) struct Data {
    /// Body names, in order of first appearance in `bodies.csv`.
    pub(super) bodies: Vec<String>,
    pub(super) frames: Vec<Frame>,
    /// Outline of each body (indexed as `bodies`), empty when `shapes.csv` has none.
    pub(super) outlines: Vec<Vec<(f64, f64)>>,
    /// The granite corners in F, if `shapes.csv` gives them.
    pub(super) granite: Vec<(f64, f64)>,
    /// `RS`, `MS`, `AS` rows of `systems.csv`.
    pub(super) systems: [Vec<SystemRow>; 3],
    /// Rows of `nozzles.csv`: time and the eight thrusts.
    pub(super) nozzles: Vec<(f64, [f64; 8])>,
    pub(super) events: Vec<Event>,
    /// The closed-loop files of a run folder, when the folder has all three.
    pub(super) run: Option<Run>,
}

/// One row of `estimates.csv`: the estimator's output at a tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct EstimateSample {
    pub(super) t: f64,
    /// Bit per system: valid (RS 1, MS 2, AS 4).
    pub(super) valid: u32,
    /// Per system (RS, MS, AS): `[x, y, theta, vx, vy, omega]`.
    pub(super) state: [[f64; 6]; 3],
    /// Per system: the standard deviations of x, y, theta (the square roots of the
    /// filter's variances).
    pub(super) sigma: [[f64; 3]; 3],
}

/// One row of `actuation.csv`: what the hardware applied over a tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct ActuationSample {
    pub(super) t: f64,
    /// The command came in time.
    pub(super) fresh: bool,
    /// The dead-man's safe state: valves closed, joints held.
    pub(super) safe: bool,
    /// Valve-seconds open over the tick, summed over the eight nozzles.
    pub(super) valves_open_s: f64,
    pub(super) joints_held: bool,
}

/// One row of `plant_events.csv` (what the plots use of it).
#[derive(Clone, Debug, PartialEq)]
pub(super) struct PlantEvent {
    pub(super) t: f64,
    /// `capture`, `pickup`, `release`, `unlatch`, `join`, `gripper_fault`.
    pub(super) event: String,
    pub(super) arm: String,
    pub(super) table: Option<String>,
    pub(super) part: Option<String>,
    /// A capture's centering: how far it moved the table (m) and turned it (rad).
    pub(super) offset_m: Option<f64>,
    pub(super) offset_rad: Option<f64>,
}

/// The closed-loop files of a run folder.
pub(super) struct Run {
    pub(super) estimates: Vec<EstimateSample>,
    pub(super) actuation: Vec<ActuationSample>,
    pub(super) plant_events: Vec<PlantEvent>,
}

/// The files that make a folder a closed-loop run's, all three needed.
pub(super) const RUN_FILES: [&str; 3] = [ESTIMATES.file, ACTUATION.file, PLANT_EVENTS.file];

/// The systems of `systems.csv`, in the order of `Data::systems`.
const SYSTEMS: [&str; 3] = ["RS", "MS", "AS"];

impl Data {
    pub(super) fn read(dir: &Path) -> Result<Data> {
        let (bodies, frames) = read_bodies(dir)?;
        let (shapes, granite) = read_shapes(dir)?;
        let outlines = bodies
            .iter()
            .map(|b| shapes.get(b).cloned().unwrap_or_default())
            .collect();
        Ok(Data {
            bodies,
            frames,
            outlines,
            granite,
            systems: read_systems(dir)?,
            nozzles: read_nozzles(dir)?,
            events: read_events(dir)?,
            run: if RUN_FILES.iter().all(|f| dir.join(f).is_file()) {
                Some(Run {
                    estimates: read_estimates(dir)?,
                    actuation: read_actuation(dir)?,
                    plant_events: read_plant_events(dir)?,
                })
            } else {
                None
            },
        })
    }

    pub(super) fn body(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b == name)
    }

    /// The time span of the run.
    pub(super) fn time_range(&self) -> (f64, f64) {
        let times = self
            .frames
            .iter()
            .map(|f| f.t)
            .chain(self.systems.iter().flatten().map(|r| r.t))
            .chain(self.nozzles.iter().map(|r| r.0))
            .chain(self.events.iter().map(|e| e.t));
        let (lo, hi) = times.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), t| {
            (lo.min(t), hi.max(t))
        });
        if lo > hi {
            (0.0, 1.0)
        } else if hi - lo < 1e-9 {
            (lo, lo + 1.0)
        } else {
            (lo, hi)
        }
    }

    /// The primitives, from the `start` and `end` rows of `events.csv`.
    pub(super) fn spans(&self) -> Vec<Span> {
        let (_, t_last) = self.time_range();
        let mut spans = Vec::new();
        for (i, e) in self.events.iter().enumerate() {
            if e.event != "start" {
                continue;
            }
            let t1 = self.events[i + 1..]
                .iter()
                .find(|f| f.step == e.step && (f.event == "end" || f.event == "start"))
                .filter(|f| f.event == "end")
                .map_or(t_last, |f| f.t);
            spans.push(Span {
                t0: e.t,
                t1: t1.max(e.t),
                primitive: e.primitive.clone(),
            });
        }
        spans
    }
}

fn read_bodies(dir: &Path) -> Result<(Vec<String>, Vec<Frame>)> {
    let mut names: Vec<String> = Vec::new();
    let mut index: HashMap<String, usize> = HashMap::new();
    let mut frames: Vec<Frame> = Vec::new();
    let file = BODIES.file;
    BODIES.for_each(dir, |r, line| {
        finite(
            dir,
            file,
            line,
            &[("t", r.t), ("x", r.x), ("y", r.y), ("theta", r.theta)],
        )?;
        if r.name.is_empty() {
            return Err(row_error(dir, file, line, "empty body name"));
        }
        let pose = Pose {
            x: r.x,
            y: r.y,
            theta: r.theta,
        };
        let i = match index.get(&r.name) {
            Some(&i) => i,
            None => {
                index.insert(r.name.clone(), names.len());
                names.push(r.name.clone());
                names.len() - 1
            }
        };
        match frames.last_mut() {
            // Rows at the time of the last frame refine it: a later group wins.
            Some(f) if f.t == r.t => {}
            Some(f) if r.t < f.t => {
                let msg = format!("time {} is earlier than the previous row's {}", r.t, f.t);
                return Err(row_error(dir, file, line, msg));
            }
            _ => frames.push(Frame {
                t: r.t,
                poses: Vec::new(),
            }),
        }
        let frame = frames.last_mut().expect("a frame was just pushed");
        if frame.poses.len() <= i {
            frame.poses.resize(i + 1, None);
        }
        frame.poses[i] = Some(pose);
        Ok(())
    })?;
    if frames.is_empty() {
        bail!("{}: no data rows", BODIES.path(dir).display());
    }
    for f in &mut frames {
        f.poses.resize(names.len(), None);
    }
    Ok((names, frames))
}

/// The outlines by body, and the granite corners.
type Shapes = (HashMap<String, Vec<(f64, f64)>>, Vec<(f64, f64)>);

fn read_shapes(dir: &Path) -> Result<Shapes> {
    let mut vertices: HashMap<String, Vec<(usize, f64, f64)>> = HashMap::new();
    SHAPES.for_each(dir, |r, line| {
        finite(dir, SHAPES.file, line, &[("x", r.x), ("y", r.y)])?;
        if r.body.is_empty() {
            return Err(row_error(dir, SHAPES.file, line, "empty body name"));
        }
        vertices
            .entry(r.body)
            .or_default()
            .push((r.vertex, r.x, r.y));
        Ok(())
    })?;
    let mut outlines: HashMap<String, Vec<(f64, f64)>> = vertices
        .into_iter()
        .map(|(body, mut v)| {
            v.sort_by_key(|&(i, _, _)| i);
            (body, v.into_iter().map(|(_, x, y)| (x, y)).collect())
        })
        .collect();
    let granite = outlines.remove("granite").unwrap_or_default();
    Ok((outlines, granite))
}

fn read_systems(dir: &Path) -> Result<[Vec<SystemRow>; 3]> {
    let mut systems: [Vec<SystemRow>; 3] = Default::default();
    let file = SYSTEMS_TABLE.file;
    SYSTEMS_TABLE.for_each(dir, |r, line| {
        let Some(i) = SYSTEMS.iter().position(|s| *s == r.name) else {
            let msg = format!("unknown system `{}`, expected RS, MS or AS", r.name);
            return Err(row_error(dir, file, line, msg));
        };
        let v = [
            ("t", r.t),
            ("x", r.x),
            ("y", r.y),
            ("theta", r.theta),
            ("vx", r.vx),
            ("vy", r.vy),
            ("omega", r.omega),
        ];
        finite(dir, file, line, &v)?;
        systems[i].push(SystemRow {
            t: r.t,
            x: r.x,
            y: r.y,
            theta: r.theta,
            vx: r.vx,
            vy: r.vy,
            omega: r.omega,
        });
        Ok(())
    })?;
    Ok(systems)
}

fn read_nozzles(dir: &Path) -> Result<Vec<(f64, [f64; 8])>> {
    let mut rows = Vec::new();
    if !NOZZLES.path(dir).exists() {
        // A run folder of a rig that records no nozzle thrusts.
        return Ok(rows);
    }
    NOZZLES.for_each(dir, |r, line| {
        finite(dir, NOZZLES.file, line, &[("t", r.t)])?;
        let v: Vec<(&str, f64)> = NOZZLES.header[1..].iter().copied().zip(r.n).collect();
        finite(dir, NOZZLES.file, line, &v)?;
        rows.push((r.t, r.n));
        Ok(())
    })?;
    Ok(rows)
}

fn read_events(dir: &Path) -> Result<Vec<Event>> {
    let mut events = Vec::new();
    EVENTS.for_each(dir, |r, line| {
        finite(dir, EVENTS.file, line, &[("t", r.t)])?;
        if r.event.is_empty() {
            return Err(row_error(dir, EVENTS.file, line, "column `event` is empty"));
        }
        let rates: Vec<(&str, f64)> = EVENTS.header[5..]
            .iter()
            .copied()
            .zip(r.rates.iter().flatten().copied())
            .collect();
        finite(dir, EVENTS.file, line, &rates)?;
        events.push(Event {
            t: r.t,
            step: r.step as u64,
            primitive: r.primitive,
            event: r.event,
        });
        Ok(())
    })?;
    Ok(events)
}

fn read_estimates(dir: &Path) -> Result<Vec<EstimateSample>> {
    let mut rows: Vec<EstimateSample> = Vec::new();
    ESTIMATES.for_each(dir, |r, line| {
        // A non-finite value is kept (the supervisor holds on it); the plots leave it out.
        finite(dir, ESTIMATES.file, line, &[("t", r.t)])?;
        if rows.last().is_some_and(|p| r.t < p.t) {
            let msg = "time earlier than the previous row's";
            return Err(row_error(dir, ESTIMATES.file, line, msg));
        }
        rows.push(EstimateSample {
            t: r.t,
            valid: r.valid,
            state: r.systems.map(|s| s.state),
            sigma: r.systems.map(|s| s.sigma),
        });
        Ok(())
    })?;
    Ok(rows)
}

fn read_actuation(dir: &Path) -> Result<Vec<ActuationSample>> {
    let mut rows = Vec::new();
    ACTUATION.for_each(dir, |r, line| {
        let v = [("t", r.t), ("valves_open_s", r.valves_open_s)];
        finite(dir, ACTUATION.file, line, &v)?;
        rows.push(ActuationSample {
            t: r.t,
            fresh: r.fresh != 0,
            safe: r.safe != 0,
            valves_open_s: r.valves_open_s,
            joints_held: r.joints_held != 0,
        });
        Ok(())
    })?;
    Ok(rows)
}

fn read_plant_events(dir: &Path) -> Result<Vec<PlantEvent>> {
    let mut rows = Vec::new();
    PLANT_EVENTS.for_each(dir, |r, line| {
        let mut v = vec![("t", r.t)];
        v.extend(r.offset_m.map(|x| ("offset_m", x)));
        v.extend(r.offset_rad.map(|x| ("offset_rad", x)));
        finite(dir, PLANT_EVENTS.file, line, &v)?;
        if r.event.is_empty() {
            let msg = "column `event` is empty";
            return Err(row_error(dir, PLANT_EVENTS.file, line, msg));
        }
        rows.push(PlantEvent {
            t: r.t,
            event: r.event,
            arm: r.arm,
            table: r.table,
            part: r.part,
            offset_m: r.offset_m,
            offset_rad: r.offset_rad,
        });
        Ok(())
    })?;
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tools::plot::tests::TempDir;

    #[test]
    fn later_group_wins_at_an_impulsive_time() {
        let dir = TempDir::new("groups");
        std::fs::write(
            dir.0.join("bodies.csv"),
            "t,body,mass,inertia,x,y,theta,vx,vy,omega\n\
             0,base,1,1,0,0,0,0,0,0\n1,base,1,1,1,0,0,0,0,0\n1,base,1,1,2,0,0,0,0,0\n",
        )
        .unwrap();
        let (names, frames) = read_bodies(&dir.0).unwrap();
        assert_eq!(names, ["base"]);
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[1].poses[0].unwrap().x, 2.0);
    }
}
