//! The recorder: every sample of every service of a run recorded once, off the control
//! path, into the run folder.
//!
//! The processes of the control path write no file: they publish (their outputs, the
//! plant's ground truth, what it applied each tick and its events, the supervisor's step
//! log, every process's health and per-tick timing), and the recorder process takes every
//! sample of every service and writes
//!
//! * `run.mcap`: one channel per service, JSON with JSON Schema ([`mcap_out`]); the one
//!   source of truth (`float export` writes the CSV files from it);
//! * the CSV files in the schemas of [`float_shared::records`], those of `float plan`
//!   where the file is the same (`bodies`, `systems`, `thrust` with its application
//!   points, `nozzles`, `events`, `shapes`) and the run's own (`estimates`, `actuation`,
//!   `plant_events`);
//! * `boundary.bin`, the hardware boundary's frames and the applied actuation of every
//!   tick the plant integrated, in the plant's order, for the replay source (which reads
//!   that compact binary log directly);
//! * `timing_<process>.bin` with the rig's `[timing] record` (what `float bench` reads);
//! * `recording.toml`: per service the samples taken and the gaps in its ticks.
//!
//! [`Recorder`] is the library (no IPC): the recorder process drains every service into
//! it and publishes its progress. It flushes every file at least every
//! [`FLUSH_EVERY`]: a kill -9 of the recorder loses at most that much, which the
//! restarted recorder reports as the gap in the ticks between its files.

pub mod mcap_out;
pub mod rows;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use float_shared::boundary::{LogWriter, Record};
use float_shared::model::Model;
use float_shared::records::plan::write_shapes;
use float_shared::records::{
    ActuationRow, BodyRow, EstimateRow, EventRow, NozzleRow, PlantEventRow, TableError,
    TableWriter, ThrustRow, ACTUATION, BODIES, ESTIMATES, EVENTS, NOZZLES, PLANT_EVENTS, SYSTEMS,
    THRUST,
};
use float_shared::rig::timing::TickLog;
use float_shared::rig::transport::type_name;
use float_shared::rig::{RigConfig, PIPELINE};
use float_shared::scenario::Scenario;
use float_shared::wire::{
    services, Bulbs, EncoderFrame, Estimate, Health, Membership, PlantEventMsg, PlantTick,
    PsdFrame, RecorderProgress, ServoCommand, Stamp, StepLog, SupervisorCommand, SupervisorStatus,
    TickRecord, Truth, UnknownCode, ValveCommand,
};
use float_shared::world::body_names;
use mcap_out::{Channel, McapError, McapOut};
use serde::Serialize;

/// The longest the recorder keeps records unwritten.
pub const FLUSH_EVERY: Duration = Duration::from_millis(100);

/// An error of the recorder: the run cannot be recorded (a full disk, an unwritable
/// folder, a sample that cannot be encoded).
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// `run.mcap`.
    #[error(transparent)]
    Mcap(#[from] McapError),
    /// A CSV file.
    #[error(transparent)]
    Table(#[from] TableError),
    /// Another file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A sample with a code no version of this recorder knows.
    #[error("{service}: {source}")]
    Code {
        /// The service.
        service: &'static str,
        /// The code.
        source: UnknownCode,
    },
}

/// What the recorder knows of one service.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ServiceStats {
    /// Samples recorded.
    pub samples: u64,
    /// Ticks missing between consecutive samples (one sample per tick expected): not
    /// published (a process down) or lost.
    pub gaps: u64,
    /// Samples whose tick was not after the one before (repeated or reordered).
    pub repeated: u64,
    /// The first and the last tick seen.
    pub first_tick: Option<u64>,
    /// The last tick seen.
    pub last_tick: Option<u64>,
}

struct Service {
    name: String,
    channel: Channel,
    /// One sample per tick is expected: gaps in the ticks count.
    per_tick: bool,
    stats: ServiceStats,
}

/// The services with one channel each, in the order of [`Recorder::services`]: the fixed
/// ones, then each process's health and timing.
const FIXED: [&str; 13] = [
    services::HW_PSD,
    services::HW_ENCODERS,
    services::HW_VALVES,
    services::HW_SERVOS,
    services::BULBS,
    services::STATE,
    services::COMMAND,
    services::SUPERVISOR,
    services::MEMBERSHIP,
    services::TRUTH,
    services::PLANT_TICK,
    services::PLANT_EVENTS,
    services::STEP_LOG,
];
/// Indices into [`FIXED`].
mod svc {
    pub const PSD: usize = 0;
    pub const ENC: usize = 1;
    pub const VALVES: usize = 2;
    pub const SERVOS: usize = 3;
    pub const BULBS: usize = 4;
    pub const STATE: usize = 5;
    pub const COMMAND: usize = 6;
    pub const STATUS: usize = 7;
    pub const MEMBERSHIP: usize = 8;
    pub const TRUTH: usize = 9;
    pub const PLANT_TICK: usize = 10;
    pub const PLANT_EVENTS: usize = 11;
    pub const STEP_LOG: usize = 12;
}

/// The open records of a run.
pub struct Recorder {
    dir: PathBuf,
    model: Model,
    names: Vec<String>,
    mcap: McapOut,
    services: Vec<Service>,
    bodies: TableWriter<BodyRow>,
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
    /// The plant ticks recorded whole (the next tick's number).
    ticks: u64,
    bytes: u64,
    last_flush: Instant,
    flushed_ns: u64,
    /// Whether this recorder was started again after one died (it appends).
    restarted: bool,
}

impl Recorder {
    /// Opens the records of a run in `dir`: `run.mcap` (a restarted recorder: the next
    /// free `run.<n>.mcap`) and the CSV files (a restarted recorder appends to them).
    pub fn create(
        dir: &Path,
        sc: &Scenario,
        rig: &RigConfig,
        restarted: bool,
    ) -> Result<Self, RecordError> {
        let io = |path: PathBuf| move |source| RecordError::Io { path, source };
        let meta = BTreeMap::from([
            ("scenario".to_string(), sc.name.clone()),
            (
                "clock".to_string(),
                format!("{:?}", rig.clock).to_lowercase(),
            ),
            (
                "control_rate_hz".to_string(),
                format!("{}", rig.control_rate_hz),
            ),
            ("domain".to_string(), rig.domain.clone()),
        ]);
        let mut mcap = McapOut::create(dir, &mcap_out::next_free(dir), meta)?;
        let mut services = Vec::new();
        let mut add = |name: &str, channel: Channel, per_tick: bool| {
            services.push(Service {
                name: name.to_string(),
                channel,
                per_tick,
                stats: ServiceStats::default(),
            });
        };
        macro_rules! fixed {
            ($($i:expr => $t:ty, $per_tick:expr);* $(;)?) => {$(
                add(FIXED[$i], mcap.channel::<$t>(FIXED[$i], type_name::<$t>())?, $per_tick);
            )*};
        }
        fixed!(
            svc::PSD => PsdFrame, true;
            svc::ENC => EncoderFrame, true;
            svc::VALVES => ValveCommand, true;
            svc::SERVOS => ServoCommand, true;
            svc::BULBS => Bulbs, true;
            svc::STATE => Estimate, true;
            svc::COMMAND => SupervisorCommand, true;
            svc::STATUS => SupervisorStatus, false;
            svc::MEMBERSHIP => Membership, true;
            svc::TRUTH => Truth, true;
            svc::PLANT_TICK => PlantTick, true;
            svc::PLANT_EVENTS => PlantEventMsg, false;
            svc::STEP_LOG => StepLog, false;
        );
        for p in PIPELINE {
            let h = services::health(p);
            add(
                &h,
                mcap.channel::<Health>(&h, type_name::<Health>())?,
                false,
            );
        }
        for p in PIPELINE {
            let t = services::timing(p);
            add(
                &t,
                mcap.channel::<TickRecord>(&t, type_name::<TickRecord>())?,
                true,
            );
        }
        macro_rules! table {
            ($t:expr) => {
                if restarted {
                    $t.append(dir)?
                } else {
                    $t.create(dir)?
                }
            };
        }
        if !restarted {
            write_shapes(&sc.model, dir)?;
        }
        let bpath = dir.join("boundary.bin");
        let bfile = File::options()
            .create(true)
            .append(true)
            .open(&bpath)
            .map_err(io(bpath.clone()))?;
        let fresh = bfile.metadata().map_err(io(bpath.clone()))?.len() == 0;
        let boundary = if fresh {
            LogWriter::new(BufWriter::with_capacity(64 * 1024, bfile))
        } else {
            Ok(LogWriter::appending(BufWriter::with_capacity(
                64 * 1024,
                bfile,
            )))
        }
        .map_err(io(bpath))?;
        let mut timing = Vec::new();
        for p in PIPELINE {
            timing.push(
                TickLog::create(&rig.timing, Some(dir), p)
                    .map_err(io(dir.join(format!("timing_{p}.bin"))))?,
            );
        }
        let mut r = Self {
            dir: dir.to_path_buf(),
            names: body_names(&sc.model),
            model: sc.model.clone(),
            mcap,
            services,
            bodies: table!(BODIES),
            systems: table!(SYSTEMS),
            thrust: table!(THRUST),
            nozzles: table!(NOZZLES),
            actuation: table!(ACTUATION),
            estimates: table!(ESTIMATES),
            events: table!(EVENTS),
            plant_events: table!(PLANT_EVENTS),
            boundary,
            timing,
            pending: BTreeMap::new(),
            ticks: 0,
            bytes: 0,
            last_flush: Instant::now(),
            flushed_ns: 0,
            restarted,
        };
        r.flush()?;
        Ok(r)
    }

    /// The run folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Each service's name and what was recorded of it.
    pub fn services(&self) -> impl Iterator<Item = (&str, &ServiceStats)> {
        self.services.iter().map(|s| (s.name.as_str(), &s.stats))
    }

    /// The progress to publish: `stamp.tick` = the plant ticks recorded whole.
    pub fn progress(&self, now_ns: u64) -> RecorderProgress {
        RecorderProgress {
            stamp: Stamp {
                tick: self.ticks,
                tick_ns: 0,
                sent_ns: now_ns,
            },
            samples: self.services.iter().map(|s| s.stats.samples).sum(),
            lost: self.services.iter().map(|s| s.stats.gaps).sum(),
            bytes: self.bytes,
            flushed_ns: self.flushed_ns,
        }
    }

    /// Writes `sample` of service `i` to `run.mcap` and counts it.
    fn log<T: Serialize>(
        &mut self,
        i: usize,
        sample: &T,
        stamp: Stamp,
        tick: Option<u64>,
        now_ns: u64,
    ) -> Result<(), RecordError> {
        let s = &mut self.services[i];
        let ch = s.channel;
        let st = &mut s.stats;
        st.samples += 1;
        if let Some(t) = tick {
            match st.last_tick {
                Some(l) if t <= l => st.repeated += 1,
                Some(l) if s.per_tick => st.gaps += t - l - 1,
                _ => {}
            }
            st.first_tick.get_or_insert(t);
            st.last_tick = Some(st.last_tick.map_or(t, |l| l.max(t)));
        }
        self.bytes += self.mcap.write(ch, sample, stamp.sent_ns, now_ns)? as u64;
        Ok(())
    }

    /// A raw PSD frame (the boundary; in `boundary.bin` once its tick is integrated).
    pub fn psd(&mut self, f: &PsdFrame, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::PSD, f, f.stamp, Some(f.stamp.tick), now_ns)?;
        self.pending.entry(f.stamp.tick).or_default().1 = Some(*f);
        Ok(())
    }

    /// An encoder frame (the boundary; in `boundary.bin` once its tick is integrated).
    pub fn encoders(&mut self, f: &EncoderFrame, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::ENC, f, f.stamp, Some(f.stamp.tick), now_ns)?;
        self.pending.entry(f.stamp.tick).or_default().0 = Some(*f);
        Ok(())
    }

    /// The actuator's valve command.
    pub fn valves(&mut self, c: &ValveCommand, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::VALVES, c, c.stamp, Some(c.stamp.tick), now_ns)
    }

    /// The actuator's servo command.
    pub fn servos(&mut self, c: &ServoCommand, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::SERVOS, c, c.stamp, Some(c.stamp.tick), now_ns)
    }

    /// The PSD acquisition's bulbs.
    pub fn bulbs(&mut self, b: &Bulbs, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::BULBS, b, b.stamp, Some(b.stamp.tick), now_ns)
    }

    /// An estimate: `estimates.csv`.
    pub fn estimate(&mut self, e: &Estimate, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::STATE, e, e.stamp, Some(e.stamp.tick), now_ns)?;
        Ok(self.estimates.write(&rows::estimate(e))?)
    }

    /// The supervisor's command.
    pub fn command(&mut self, c: &SupervisorCommand, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::COMMAND, c, c.stamp, Some(c.stamp.tick), now_ns)
    }

    /// The supervisor's status.
    pub fn status(&mut self, s: &SupervisorStatus, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::STATUS, s, s.stamp, Some(s.stamp.tick), now_ns)
    }

    /// The supervisor's membership.
    pub fn membership(&mut self, m: &Membership, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::MEMBERSHIP, m, m.stamp, Some(m.stamp.tick), now_ns)
    }

    /// The ground truth at a tick: `bodies.csv`, `systems.csv`.
    pub fn truth(&mut self, t: &Truth, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::TRUTH, t, t.stamp, Some(t.stamp.tick), now_ns)?;
        for r in rows::bodies(t, &self.names) {
            self.bodies.write(&r)?;
        }
        for r in rows::systems(t) {
            self.systems.write(&r)?;
        }
        Ok(())
    }

    /// What the plant applied and integrated over a tick: `thrust.csv`, `nozzles.csv`,
    /// `actuation.csv`, the actuation in `boundary.bin`. The tick is then recorded whole
    /// (the plant publishes this last).
    pub fn plant_tick(&mut self, p: &PlantTick, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::PLANT_TICK, p, p.stamp, Some(p.stamp.tick), now_ns)?;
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
        self.boundary_record(&Record::Valves(p.valves))?;
        self.ticks = self.ticks.max(p.stamp.tick + 1);
        Ok(())
    }

    /// A plant event: `plant_events.csv`.
    pub fn plant_event(&mut self, e: &PlantEventMsg, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::PLANT_EVENTS, e, e.stamp, Some(e.stamp.tick), now_ns)?;
        let row = rows::plant_event(e, &self.model).map_err(|source| RecordError::Code {
            service: services::PLANT_EVENTS,
            source,
        })?;
        Ok(self.plant_events.write(&row)?)
    }

    /// A line of the supervisor's step log: `events.csv`.
    pub fn step_log(&mut self, l: &StepLog, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::STEP_LOG, l, l.stamp, Some(l.stamp.tick), now_ns)?;
        let row = rows::event(l).map_err(|source| RecordError::Code {
            service: services::STEP_LOG,
            source,
        })?;
        Ok(self.events.write(&row)?)
    }

    /// The health of process `p` (an index into [`PIPELINE`]).
    pub fn health(&mut self, p: usize, h: &Health, now_ns: u64) -> Result<(), RecordError> {
        self.log(FIXED.len() + p, h, h.stamp, None, now_ns)
    }

    /// A timing record of process `p` (an index into [`PIPELINE`]):
    /// `timing_<process>.bin`.
    pub fn timing(&mut self, p: usize, r: &TickRecord, now_ns: u64) -> Result<(), RecordError> {
        let stamp = Stamp {
            tick: r.tick,
            tick_ns: 0,
            sent_ns: r.sent_ns,
        };
        self.log(
            FIXED.len() + PIPELINE.len() + p,
            r,
            stamp,
            Some(r.tick),
            now_ns,
        )?;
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

    /// Flushes if the last flush is [`FLUSH_EVERY`] old; returns whether it did.
    pub fn flush_if_due(&mut self) -> Result<bool, RecordError> {
        if self.last_flush.elapsed() < FLUSH_EVERY {
            return Ok(false);
        }
        self.flush()?;
        Ok(true)
    }

    /// Writes everything out: the open MCAP chunk is closed, every CSV and binary file
    /// flushed.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.mcap.flush()?;
        self.bodies.flush()?;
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
        self.last_flush = Instant::now();
        self.flushed_ns = float_shared::rig::sys::now_ns();
        Ok(())
    }

    /// Completes the records: flushes, finishes `run.mcap` (its summary and footer) and
    /// writes (or, restarted, appends to) `recording.toml`.
    pub fn finish(&mut self) -> Result<(), RecordError> {
        self.flush()?;
        self.mcap.finish()?;
        let path = self.dir.join("recording.toml");
        let text = self.recording_toml();
        let mut f = File::options()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|source| RecordError::Io {
                path: path.clone(),
                source,
            })?;
        use std::io::Write;
        f.write_all(text.as_bytes())
            .and_then(|()| f.sync_all())
            .map_err(|source| RecordError::Io { path, source })
    }

    /// `recording.toml`'s table of this recorder: per service the samples and gaps.
    fn recording_toml(&self) -> String {
        #[derive(Serialize)]
        struct File<'a> {
            recording: Vec<Part<'a>>,
        }
        #[derive(Serialize)]
        struct Part<'a> {
            file: String,
            restarted: bool,
            ticks: u64,
            bytes: u64,
            services: BTreeMap<&'a str, &'a ServiceStats>,
        }
        let f = File {
            recording: vec![Part {
                file: self
                    .mcap
                    .path()
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                restarted: self.restarted,
                ticks: self.ticks,
                bytes: self.bytes,
                services: self.services().collect(),
            }],
        };
        toml::to_string(&f).unwrap_or_default()
    }
}
