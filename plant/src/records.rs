//! The plant's records in the run folder, in the schemas of [`float_shared::records`]:
//! the ground truth (`bodies.csv`, `systems.csv`, `thrust.csv` per tick), what the
//! hardware applied (`actuation.csv`), the boundary log (`boundary.bin`) and the plant's
//! events (`plant_events.csv`). Every record is flushed at the end of each tick, so a
//! kill -9 loses nothing but the tick in progress.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::Context;
use float_shared::boundary::{LogWriter, Record};
use float_shared::records::plan::system_rows;
use float_shared::records::{
    ActuationRow, BodyRow, PlantEventRow, TableWriter, ThrustRow, ACTUATION, BODIES, PLANT_EVENTS,
    SYSTEMS, THRUST,
};
use float_shared::rig::hardware::Applied;
use float_shared::wire::{EncoderFrame, PsdFrame, Truth};

use crate::PlantSim;

/// The open record files of a run.
pub struct PlantRecords {
    bodies: TableWriter<BodyRow>,
    systems: TableWriter<BodyRow>,
    thrust: TableWriter<ThrustRow>,
    actuation: TableWriter<ActuationRow>,
    log: LogWriter<BufWriter<File>>,
    names: Vec<String>,
    systems_rows: Vec<BodyRow>,
    /// The thrusters' positions in F at the start of the tick being integrated.
    points: [[f64; 2]; 2],
}

impl PlantRecords {
    /// Creates the record files in `dir`; `names` are the bodies' names.
    pub fn create(dir: &Path, names: Vec<String>) -> anyhow::Result<Self> {
        let log_path = dir.join("boundary.bin");
        let log_file = File::create(&log_path).with_context(|| log_path.display().to_string())?;
        Ok(Self {
            bodies: BODIES.create(dir)?,
            systems: SYSTEMS.create(dir)?,
            thrust: THRUST.create(dir)?,
            actuation: ACTUATION.create(dir)?,
            log: LogWriter::new(BufWriter::new(log_file))?,
            names,
            systems_rows: Vec::new(),
            points: [[0.0; 2]; 2],
        })
    }

    /// The records of a tick before it is integrated: the boundary's frames and the
    /// actuation applied, and the ground truth at the tick.
    pub fn before_step(
        &mut self,
        sim: &PlantSim,
        e: &EncoderFrame,
        p: &PsdFrame,
        truth: &Truth,
        applied: &Applied,
    ) -> anyhow::Result<()> {
        self.log.write(&Record::Encoders(*e))?;
        self.log.write(&Record::Psd(*p))?;
        let t = sim.time();
        for (name, b) in self
            .names
            .iter()
            .zip(truth.bodies.iter())
            .take(truth.n as usize)
        {
            self.bodies.write(&BodyRow::from_values(t, name, b))?;
        }
        let world = sim.world();
        self.systems_rows.clear();
        system_rows(sim.model(), t, &world, &mut self.systems_rows);
        for r in &self.systems_rows {
            self.systems.write(r)?;
        }
        let base = world.robot.base;
        for (pt, th) in self.points.iter_mut().zip(sim.model().robot.thrusters()) {
            let q = base.transform(th.position);
            *pt = [q.x, q.y];
        }
        self.log.write(&Record::Servos(applied.servos))?;
        self.log.write(&Record::Valves(applied.valves))?;
        Ok(())
    }

    /// The records of the tick just integrated (it began at `t_tick`): the thrust
    /// applied (averaged over the tick, at the thrusters' positions at its start) and the
    /// actuation; then every file is flushed.
    pub fn after_step(
        &mut self,
        sim: &PlantSim,
        tick: u64,
        t_tick: f64,
        applied: &Applied,
    ) -> anyhow::Result<()> {
        let th = sim.truth().thrust;
        let [p1, p2] = self.points;
        self.thrust.write(&ThrustRow {
            t: t_tick,
            f1x: th[0][0],
            f1y: th[0][1],
            f2x: th[1][0],
            f2y: th[1][1],
            t1x: p1[0],
            t1y: p1[1],
            t2x: p2[0],
            t2y: p2[1],
        })?;
        self.actuation.write(&ActuationRow {
            tick,
            t: t_tick,
            cmd_tick: applied.valves.stamp.tick,
            fresh: u8::from(applied.fresh),
            safe: applied.valves.safe,
            valves_open_s: sim.valves_open_s(),
            joints_held: u8::from(sim.joints_held()),
        })?;
        // Complete up to this tick whatever happens next (kill -9 included).
        self.flush()
    }

    /// Writes everything out.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.bodies.flush()?;
        self.systems.flush()?;
        self.thrust.flush()?;
        self.actuation.flush()?;
        Ok(self.log.flush()?)
    }

    /// Writes `plant_events.csv` into `dir` (at the end of the run).
    pub fn write_events(sim: &PlantSim, dir: &Path) -> anyhow::Result<()> {
        let mut w = PLANT_EVENTS.create(dir)?;
        for e in sim.events() {
            w.write(&PlantEventRow {
                t: e.t,
                tick: e.tick,
                event: format!("{:?}", e.kind),
            })?;
        }
        Ok(w.flush()?)
    }
}
