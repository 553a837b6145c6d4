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

pub mod csv_out;
pub mod inputs;
pub mod mcap_out;
pub mod rows;

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use csv_out::CsvOut;
use float_shared::records::{TableError, ACTUATION};
use float_shared::rig::transport::type_name;
use float_shared::rig::{RigConfig, TruthRate, PIPELINE};
use float_shared::scenario::Scenario;
use float_shared::wire::{
    services, Bulbs, EncoderFrame, Estimate, Health, Membership, PlantEventMsg, PlantTick,
    PsdFrame, RecorderProgress, ServoCommand, Stamp, StepLog, SupervisorCommand, SupervisorStatus,
    TickRecord, Truth, UnknownCode, ValveCommand,
};
use mcap_out::{Channel, McapError, McapOut};
use serde::Serialize;

/// The longest the recorder keeps records unwritten.
pub const FLUSH_EVERY: Duration = Duration::from_millis(100);

/// The metadata key of `run.mcap` under which the scenario file's text is kept (so
/// `float export` can name the bodies and draw their shapes).
pub const SCENARIO_KEY: &str = "scenario.toml";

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
    mcap: McapOut,
    csv: CsvOut,
    services: Vec<Service>,
    /// The plant ticks recorded whole (the next tick's number).
    ticks: u64,
    bytes: u64,
    last_flush: Instant,
    flushed_ns: u64,
    /// Whether this recorder was started again after one died (it appends).
    restarted: bool,
    /// Restarted: the last tick the files held (tick, t) and, once the first tick comes,
    /// the gap.
    resumed_after: Option<(u64, f64)>,
    gap: Option<Gap>,
    /// The index of `float/plant/truth_physics` in `services`, when recorded.
    physics: Option<usize>,
}

/// The ticks a restarted recorder found missing between the files it continued and the
/// first tick it recorded: what the recorder that died had not written out.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Gap {
    /// The last tick in the files before the restart (none: the files had no tick).
    pub after_tick: Option<u64>,
    /// Its time (s).
    pub after_t: Option<f64>,
    /// The first tick recorded after the restart.
    pub resumed_tick: u64,
    /// Its time (s).
    pub resumed_t: f64,
    /// Ticks missing in between.
    pub missing_ticks: u64,
}

impl std::fmt::Display for Gap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ticks missing from tick ", self.missing_ticks)?;
        match (self.after_tick, self.after_t) {
            (Some(k), Some(t)) => write!(f, "{k} (t = {t:.3} s)")?,
            _ => write!(f, "(none recorded)")?,
        }
        write!(
            f,
            " to tick {} (t = {:.3} s)",
            self.resumed_tick, self.resumed_t
        )
    }
}

impl Recorder {
    /// Opens the records of a run in `dir`: `run.mcap` (a restarted recorder: the next
    /// free `run.<n>.mcap`) and the CSV files (a restarted recorder appends to them).
    /// `scenario_text` (the scenario file) is kept in the MCAP's metadata.
    pub fn create(
        dir: &Path,
        sc: &Scenario,
        scenario_text: &str,
        rig: &RigConfig,
        restarted: bool,
    ) -> Result<Self, RecordError> {
        let meta = BTreeMap::from([
            ("scenario".to_string(), sc.name.clone()),
            (SCENARIO_KEY.to_string(), scenario_text.to_string()),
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
        let physics = rig.plant.truth == TruthRate::Physics;
        if physics {
            let name = services::TRUTH_PHYSICS;
            add(
                name,
                mcap.channel::<Truth>(name, type_name::<Truth>())?,
                false,
            );
        }
        let physics = physics.then_some(services.len() - 1);
        let resumed_after = match restarted && ACTUATION.path(dir).exists() {
            true => ACTUATION.last_row(dir)?.map(|r| (r.tick, r.t)),
            false => None,
        };
        let csv = CsvOut::create(dir, &sc.model, &rig.timing, restarted)?;
        let mut r = Self {
            dir: dir.to_path_buf(),
            mcap,
            csv,
            services,
            ticks: 0,
            bytes: 0,
            last_flush: Instant::now(),
            flushed_ns: 0,
            restarted,
            resumed_after,
            gap: None,
            physics,
        };
        r.flush()?;
        Ok(r)
    }

    /// A restarted recorder: the plant's tick now (from its health), so the lockstep
    /// plant does not wait for ticks no recorder will ever record.
    pub fn resume_at(&mut self, tick: u64) {
        self.ticks = self.ticks.max(tick);
    }

    /// The gap a restarted recorder found (after its first tick).
    pub fn gap(&self) -> Option<Gap> {
        self.gap
    }

    /// What the recorder took, for its last health message.
    pub fn stop_line(&self) -> String {
        let p = self.progress(0);
        format!("recorded {} samples ({} missing ticks)", p.samples, p.lost)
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

    /// A raw PSD frame (the boundary).
    pub fn psd(&mut self, f: &PsdFrame, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::PSD, f, f.stamp, Some(f.stamp.tick), now_ns)?;
        self.csv.psd(f);
        Ok(())
    }

    /// An encoder frame (the boundary).
    pub fn encoders(&mut self, f: &EncoderFrame, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::ENC, f, f.stamp, Some(f.stamp.tick), now_ns)?;
        self.csv.encoders(f);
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
        self.csv.estimate(e)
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
        self.csv.truth(t)
    }

    /// The ground truth after one physics step (`[plant] truth = "physics"`):
    /// `bodies_physics.csv`.
    pub fn truth_physics(&mut self, t: &Truth, now_ns: u64) -> Result<(), RecordError> {
        if let Some(i) = self.physics {
            self.log(i, t, t.stamp, None, now_ns)?;
        }
        self.csv.truth_physics(t)
    }

    /// What the plant applied and integrated over a tick (`thrust.csv`, `nozzles.csv`,
    /// `actuation.csv`, the tick in `boundary.bin`). The tick is then recorded whole (the
    /// plant publishes this last).
    pub fn plant_tick(&mut self, p: &PlantTick, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::PLANT_TICK, p, p.stamp, Some(p.stamp.tick), now_ns)?;
        self.csv.plant_tick(p)?;
        if self.restarted && self.gap.is_none() {
            let k = p.stamp.tick;
            let after = self.resumed_after;
            self.gap = Some(Gap {
                after_tick: after.map(|a| a.0),
                after_t: after.map(|a| a.1),
                resumed_tick: k,
                resumed_t: p.t_s,
                missing_ticks: after.map_or(k, |(a, _)| k.saturating_sub(a + 1)),
            });
        }
        self.ticks = self.ticks.max(p.stamp.tick + 1);
        Ok(())
    }

    /// A plant event: `plant_events.csv`.
    pub fn plant_event(&mut self, e: &PlantEventMsg, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::PLANT_EVENTS, e, e.stamp, Some(e.stamp.tick), now_ns)?;
        self.csv.plant_event(e)
    }

    /// A line of the supervisor's step log: `events.csv`.
    pub fn step_log(&mut self, l: &StepLog, now_ns: u64) -> Result<(), RecordError> {
        self.log(svc::STEP_LOG, l, l.stamp, Some(l.stamp.tick), now_ns)?;
        self.csv.step_log(l)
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
        self.csv.timing(p, r)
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
        self.csv.flush()?;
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
        struct Recording<'a> {
            recording: Vec<Part<'a>>,
        }
        #[derive(Serialize)]
        struct Part<'a> {
            file: String,
            restarted: bool,
            ticks: u64,
            bytes: u64,
            #[serde(skip_serializing_if = "Option::is_none")]
            gap: Option<Gap>,
            services: BTreeMap<&'a str, &'a ServiceStats>,
        }
        let f = Recording {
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
                gap: self.gap,
                services: self.services().collect(),
            }],
        };
        toml::to_string(&f).unwrap_or_default()
    }
}
