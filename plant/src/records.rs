//! The plant's records in the run folder: the ground truth (`bodies.csv`, `systems.csv`,
//! `thrust.csv` per tick), what the hardware applied (`actuation.csv`), the boundary log
//! (`boundary.bin`) and the plant's events (`plant_events.csv`). Every record is flushed
//! at the end of each tick, so a kill -9 loses nothing but the tick in progress.

use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::Context;
use float_shared::boundary::{LogWriter, Record};
use float_shared::rig::hardware::Applied;
use float_shared::wire::{EncoderFrame, PsdFrame, Truth};

use crate::PlantSim;

/// The open record files of a run.
pub struct PlantRecords {
    bodies: BufWriter<std::fs::File>,
    systems: BufWriter<std::fs::File>,
    thrust: BufWriter<std::fs::File>,
    actuation: BufWriter<std::fs::File>,
    log: LogWriter<BufWriter<std::fs::File>>,
    names: Vec<String>,
}

impl PlantRecords {
    /// Creates the record files in `dir`; `names` are the bodies' names.
    pub fn create(dir: &Path, names: Vec<String>) -> anyhow::Result<Self> {
        let f = |n: &str| -> anyhow::Result<BufWriter<std::fs::File>> {
            let p = dir.join(n);
            Ok(BufWriter::new(
                std::fs::File::create(&p).with_context(|| p.display().to_string())?,
            ))
        };
        let mut bodies = f("bodies.csv")?;
        writeln!(bodies, "{}", float_shared::output::BODIES_HEADER)?;
        let mut systems = f("systems.csv")?;
        writeln!(systems, "{}", float_shared::output::SYSTEMS_HEADER)?;
        let mut thrust = f("thrust.csv")?;
        // Average thrust force of each quad-thruster in F over the tick starting at t (N).
        writeln!(thrust, "t,f1x,f1y,f2x,f2y")?;
        let mut actuation = f("actuation.csv")?;
        // Per tick: the valve/servo command applied (its tick; fresh = of this tick or,
        // in realtime, recent enough; safe = the dead-man's closed valves and held joints),
        // the valve-seconds open over the tick (sum of 8 nozzles), the joints held.
        writeln!(
            actuation,
            "tick,t,cmd_tick,fresh,safe,valves_open_s,joints_held"
        )?;
        let log = LogWriter::new(f("boundary.bin")?)?;
        Ok(Self {
            bodies,
            systems,
            thrust,
            actuation,
            log,
            names,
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
            write!(self.bodies, "{t},{name}")?;
            for x in b {
                write!(self.bodies, ",{x}")?;
            }
            writeln!(self.bodies)?;
        }
        let s = sim.world().systems(sim.model());
        for (n, st) in [("RS", &s.rs), ("MS", &s.ms), ("AS", &s.as_)] {
            writeln!(
                self.systems,
                "{t},{n},{},{},{},{},{},{},{},{}",
                st.mass, st.inertia, st.com.x, st.com.y, st.theta, st.v.x, st.v.y, st.omega
            )?;
        }
        self.log.write(&Record::Servos(applied.servos))?;
        self.log.write(&Record::Valves(applied.valves))?;
        Ok(())
    }

    /// The records of the tick just integrated (it began at `t_tick`): the thrust
    /// applied and the actuation; then every file is flushed.
    pub fn after_step(
        &mut self,
        sim: &PlantSim,
        tick: u64,
        t_tick: f64,
        applied: &Applied,
    ) -> anyhow::Result<()> {
        let th = sim.truth().thrust;
        writeln!(
            self.thrust,
            "{t_tick},{},{},{},{}",
            th[0][0], th[0][1], th[1][0], th[1][1]
        )?;
        writeln!(
            self.actuation,
            "{tick},{t_tick},{},{},{},{},{}",
            applied.valves.stamp.tick,
            u8::from(applied.fresh),
            applied.valves.safe,
            sim.valves_open_s(),
            u8::from(sim.joints_held())
        )?;
        // Complete up to this tick whatever happens next (kill -9 included).
        Ok(self.flush()?)
    }

    /// Writes everything out.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.bodies.flush()?;
        self.systems.flush()?;
        self.thrust.flush()?;
        self.actuation.flush()?;
        self.log.flush()
    }

    /// Writes `plant_events.csv` into `dir` (at the end of the run).
    pub fn write_events(sim: &PlantSim, dir: &Path) -> std::io::Result<()> {
        let mut f = BufWriter::new(std::fs::File::create(dir.join("plant_events.csv"))?);
        writeln!(f, "t,tick,event")?;
        for e in sim.events() {
            writeln!(f, "{},{},{:?}", e.t, e.tick, e.kind)?;
        }
        f.flush()
    }
}
