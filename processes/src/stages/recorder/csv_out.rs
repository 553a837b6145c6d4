//! The run's CSV files and binary logs from the samples: what [`super::Recorder`] writes
//! live and `float export` writes from a `run.mcap`, so both give the same files.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use float_shared::boundary::{LogWriter, Record};
use float_shared::model::Model;
use float_shared::records::plan::write_shapes;
use float_shared::records::{
    ActuationRow, BodyRow, EstimateRow, EventRow, NozzleRow, PlantEventRow, TableWriter, ThrustRow,
    ACTUATION, BODIES, BODIES_PHYSICS, ESTIMATES, EVENTS, NOZZLES, PLANT_EVENTS, SYSTEMS, THRUST,
};
use float_shared::rig::timing::TickLog;
use float_shared::rig::{TimingConfig, PIPELINE};
use float_shared::wire::{
    services, EncoderFrame, Estimate, PlantEventMsg, PlantTick, PsdFrame, StepLog, TickRecord,
    Truth,
};
use float_shared::world::body_names;

use super::{rows, RecordError};

/// The open CSV files and binary logs of a run folder.
pub struct CsvOut {
    dir: PathBuf,
    model: Model,
    names: Vec<String>,
    bodies: TableWriter<BodyRow>,
    /// `bodies_physics.csv`, opened at the first physics-rate truth.
    bodies_physics: Option<TableWriter<BodyRow>>,
    /// Whether the files are continued (a restarted recorder).
    append: bool,
    systems: TableWriter<BodyRow>,
    thrust: TableWriter<ThrustRow>,
    nozzles: TableWriter<NozzleRow>,
    actuation: TableWriter<ActuationRow>,
    estimates: TableWriter<EstimateRow>,
    events: TableWriter<EventRow>,
    plant_events: TableWriter<PlantEventRow>,
    boundary: LogWriter<BufWriter<File>>,
    timing: Vec<TickLog>,
    /// The boundary's frames of the ticks not yet integrated (by tick).
    pending: BTreeMap<u64, (Option<EncoderFrame>, Option<PsdFrame>)>,
}

impl CsvOut {
    /// Opens the files in `dir` for `model` (`append`: a restarted recorder continues
    /// them; otherwise they are created and `shapes.csv` written). `timing`: the rig's
    /// `[timing]` (`timing_<process>.bin` only with `record`).
    pub fn create(
        dir: &Path,
        model: &Model,
        timing: &TimingConfig,
        append: bool,
    ) -> Result<Self, RecordError> {
        let io = |path: PathBuf| move |source| RecordError::Io { path, source };
        macro_rules! table {
            ($t:expr) => {
                if append {
                    $t.append(dir)?
                } else {
                    $t.create(dir)?
                }
            };
        }
        if !append {
            write_shapes(model, dir)?;
        }
        let bpath = dir.join("boundary.bin");
        if append && bpath.exists() {
            // What a killed recorder tore at the end is cut, so the log parses whole.
            float_shared::boundary::repair(&bpath).map_err(io(bpath.clone()))?;
        }
        let bfile = File::options()
            .create(true)
            .append(true)
            .open(&bpath)
            .map_err(io(bpath.clone()))?;
        let fresh = bfile.metadata().map_err(io(bpath.clone()))?.len() == 0;
        let out = BufWriter::with_capacity(64 * 1024, bfile);
        let boundary = if fresh {
            LogWriter::new(out).map_err(io(bpath))?
        } else {
            LogWriter::appending(out)
        };
        let mut tlogs = Vec::new();
        for p in PIPELINE {
            let path = dir.join(format!("timing_{p}.bin"));
            tlogs.push(TickLog::create(timing, Some(dir), p).map_err(io(path))?);
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            names: body_names(model),
            model: model.clone(),
            bodies: table!(BODIES),
            bodies_physics: None,
            append,
            systems: table!(SYSTEMS),
            thrust: table!(THRUST),
            nozzles: table!(NOZZLES),
            actuation: table!(ACTUATION),
            estimates: table!(ESTIMATES),
            events: table!(EVENTS),
            plant_events: table!(PLANT_EVENTS),
            boundary,
            timing: tlogs,
            pending: BTreeMap::new(),
        })
    }

    /// A raw PSD frame: in `boundary.bin` once its tick is integrated.
    pub fn psd(&mut self, f: &PsdFrame) {
        self.pending.entry(f.stamp.tick).or_default().1 = Some(*f);
    }

    /// An encoder frame: in `boundary.bin` once its tick is integrated.
    pub fn encoders(&mut self, f: &EncoderFrame) {
        self.pending.entry(f.stamp.tick).or_default().0 = Some(*f);
    }

    /// An estimate: `estimates.csv`.
    pub fn estimate(&mut self, e: &Estimate) -> Result<(), RecordError> {
        Ok(self.estimates.write(&rows::estimate(e))?)
    }

    /// The ground truth at a tick: `bodies.csv`, `systems.csv`.
    pub fn truth(&mut self, t: &Truth) -> Result<(), RecordError> {
        for r in rows::bodies(t, &self.names) {
            self.bodies.write(&r)?;
        }
        for r in rows::systems(t) {
            self.systems.write(&r)?;
        }
        Ok(())
    }

    /// The ground truth after one physics step: `bodies_physics.csv` (opened at the
    /// first).
    pub fn truth_physics(&mut self, t: &Truth) -> Result<(), RecordError> {
        let w = match &mut self.bodies_physics {
            Some(w) => w,
            None => {
                let w = if self.append {
                    BODIES_PHYSICS.append(&self.dir)?
                } else {
                    BODIES_PHYSICS.create(&self.dir)?
                };
                self.bodies_physics.insert(w)
            }
        };
        for r in rows::bodies(t, &self.names) {
            w.write(&r)?;
        }
        Ok(())
    }

    /// What the plant applied and integrated over a tick: `thrust.csv`, `nozzles.csv`,
    /// `actuation.csv`, and the tick in `boundary.bin`.
    pub fn plant_tick(&mut self, p: &PlantTick) -> Result<(), RecordError> {
        self.thrust.write(&rows::thrust(p))?;
        self.nozzles.write(&rows::nozzles(p))?;
        self.actuation.write(&rows::actuation(p))?;
        // The tick in `boundary.bin` in the plant's order, whatever order the samples
        // came in: its frames, then the commands applied (a lockstep run's log is the
        // same bytes every time). Frames of older ticks never integrated are dropped
        // here (they are in `run.mcap`).
        let k = p.stamp.tick;
        let (enc, psd) = self.pending.remove(&k).unwrap_or_default();
        self.pending = self.pending.split_off(&k);
        if let Some(e) = enc {
            self.boundary_record(&Record::Encoders(e))?;
        }
        if let Some(f) = psd {
            self.boundary_record(&Record::Psd(f))?;
        }
        self.boundary_record(&Record::Servos(p.servos))?;
        self.boundary_record(&Record::Valves(p.valves))
    }

    /// A plant event: `plant_events.csv`.
    pub fn plant_event(&mut self, e: &PlantEventMsg) -> Result<(), RecordError> {
        let row = rows::plant_event(e, &self.model).map_err(|source| RecordError::Code {
            service: services::PLANT_EVENTS,
            source,
        })?;
        Ok(self.plant_events.write(&row)?)
    }

    /// A line of the supervisor's step log: `events.csv`.
    pub fn step_log(&mut self, l: &StepLog) -> Result<(), RecordError> {
        let row = rows::event(l).map_err(|source| RecordError::Code {
            service: services::STEP_LOG,
            source,
        })?;
        Ok(self.events.write(&row)?)
    }

    /// A timing record of process `p` (an index into [`PIPELINE`]): `timing_<process>.bin`.
    pub fn timing(&mut self, p: usize, r: &TickRecord) -> Result<(), RecordError> {
        let path = self.dir.join(format!("timing_{}.bin", PIPELINE[p]));
        self.timing[p]
            .push(r)
            .map_err(|source| RecordError::Io { path, source })
    }

    fn boundary_record(&mut self, r: &Record) -> Result<(), RecordError> {
        let path = &self.dir;
        self.boundary.write(r).map_err(|source| RecordError::Io {
            path: path.join("boundary.bin"),
            source,
        })
    }

    /// Writes every file out.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.bodies.flush()?;
        if let Some(w) = &mut self.bodies_physics {
            w.flush()?;
        }
        self.systems.flush()?;
        self.thrust.flush()?;
        self.nozzles.flush()?;
        self.actuation.flush()?;
        self.estimates.flush()?;
        self.events.flush()?;
        self.plant_events.flush()?;
        let dir = &self.dir;
        self.boundary.flush().map_err(|source| RecordError::Io {
            path: dir.join("boundary.bin"),
            source,
        })?;
        for (t, p) in self.timing.iter_mut().zip(PIPELINE) {
            t.flush().map_err(|source| RecordError::Io {
                path: dir.join(format!("timing_{p}.bin")),
                source,
            })?;
        }
        Ok(())
    }
}
