//! `float export RUN.mcap [--out DIR]`: the run's CSV files (and `boundary.bin`, the
//! timing logs, `shapes.csv`) written from its `run.mcap`, through the same writer the
//! recorder uses ([`CsvOut`]), so the MCAP is the one source of truth.
//!
//! The file is read as a stream (bounded memory whatever its size). A file torn by a
//! kill -9 (its last chunk cut short, no summary) gives every complete record before the
//! damage and says where the damage starts; a file that is not MCAP is refused.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use float_shared::records::folder::{self, FolderError, Kind};
use float_shared::rig::{TimingConfig, PIPELINE};
use float_shared::scenario::Scenario;
use float_shared::wire::{
    services, EncoderFrame, Estimate, PlantEventMsg, PlantTick, PsdFrame, StepLog, TickRecord,
    Truth,
};
use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};

use crate::stages::recorder::csv_out::CsvOut;
use crate::stages::recorder::{RecordError, SCENARIO_KEY};

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Not an MCAP file (bad input: exit 2).
    #[error("{0}: not an MCAP file (no MCAP magic at its start)")]
    NotMcap(PathBuf),
    /// An MCAP file without the recorder's scenario (bad input: exit 2).
    #[error(
        "{0}: no `{SCENARIO_KEY}` metadata before the first message: not a run.mcap of float up"
    )]
    NoScenario(PathBuf),
    /// The scenario it carries does not load (bad input: exit 2).
    #[error("{file}: its scenario: {msg}")]
    Scenario {
        /// The MCAP file.
        file: PathBuf,
        /// Why.
        msg: String,
    },
    /// The output folder is refused (exit 2) or cannot be made.
    #[error(transparent)]
    Folder(#[from] FolderError),
    /// Reading the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Writing the records failed.
    #[error(transparent)]
    Record(#[from] RecordError),
}

impl ExportError {
    /// Whether it is bad input (exit 2) rather than a failure (exit 1).
    pub fn is_bad_input(&self) -> bool {
        match self {
            ExportError::NotMcap(_) | ExportError::NoScenario(_) | ExportError::Scenario { .. } => {
                true
            }
            ExportError::Folder(f) => f.is_refusal(),
            _ => false,
        }
    }
}

/// What an export found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Exported {
    /// The folder written.
    pub dir: PathBuf,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// Where the file is damaged, if it is: the reason and the byte offset it was found
    /// at (everything before was exported).
    pub damage: Option<(String, u64)>,
}

/// The default output folder of `float export RUN.mcap`: `RUN-csv` beside it.
pub fn default_out(mcap: &Path) -> PathBuf {
    let stem = mcap
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into());
    mcap.with_file_name(format!("{stem}-csv"))
}

/// Writes the CSV folder `out` from the run's MCAP file `mcap`.
pub fn export(mcap: &Path, out: &Path) -> Result<Exported, ExportError> {
    let io = |source| ExportError::Io {
        path: mcap.to_path_buf(),
        source,
    };
    let mut file = File::open(mcap).map_err(io)?;
    let mut magic = [0u8; 8];
    let n = read_full(&mut file, &mut magic).map_err(io)?;
    if n < magic.len() || magic != mcap::MAGIC {
        return Err(ExportError::NotMcap(mcap.to_path_buf()));
    }
    let staged = folder::Staged::new(out, Kind::Run)?;
    let mut file = File::open(mcap).map_err(io)?;
    let mut reader = LinearReader::new();
    let mut topics: BTreeMap<u16, String> = BTreeMap::new();
    let mut csv: Option<CsvOut> = None;
    let mut found = Exported::default();
    let mut offset = 0u64;
    let timing: Vec<String> = PIPELINE.iter().map(|p| services::timing(p)).collect();
    let timing_on = TimingConfig {
        record: true,
        ..TimingConfig::default()
    };
    loop {
        let event = match reader.next_event() {
            None => break,
            Some(Ok(e)) => e,
            Some(Err(e)) => {
                found.damage = Some((e.to_string(), offset));
                break;
            }
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let buf = reader.insert(need);
                let n = read_full(&mut file, buf).map_err(io)?;
                reader.notify_read(n);
                offset += n as u64;
            }
            LinearReadEvent::Record { data, opcode } => {
                let rec = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) => {
                        found.damage = Some((e.to_string(), offset));
                        break;
                    }
                };
                match rec {
                    Record::Metadata(m) if csv.is_none() => {
                        if let Some(text) = m.metadata.get(SCENARIO_KEY) {
                            let sc = Scenario::from_str(
                                text,
                                &format!("{}: {SCENARIO_KEY}", mcap.display()),
                                "run",
                            )
                            .map_err(|e| ExportError::Scenario {
                                file: mcap.to_path_buf(),
                                msg: e.to_string(),
                            })?;
                            // Every timing log (empty ones are removed at the end).
                            csv = Some(CsvOut::create(staged.dir(), &sc.model, &timing_on, false)?);
                        }
                    }
                    Record::Channel(c) => {
                        topics.insert(c.id, c.topic);
                    }
                    Record::Message { header, data } => {
                        let Some(topic) = topics.get(&header.channel_id) else {
                            continue;
                        };
                        let Some(out) = csv.as_mut() else {
                            return Err(ExportError::NoScenario(mcap.to_path_buf()));
                        };
                        *found.messages.entry(topic.clone()).or_default() += 1;
                        if let Err(e) = dispatch(out, topic, &timing, &data) {
                            found.damage = Some((format!("{topic}: {e}"), offset));
                            break;
                        }
                    }
                    _ => {}
                }
            }
        }
    }
    let Some(mut out) = csv else {
        return Err(ExportError::NoScenario(mcap.to_path_buf()));
    };
    out.flush()?;
    drop(out);
    // Timing logs of processes that published no timing are empty files: removed.
    for p in PIPELINE {
        let f = staged.dir().join(format!("timing_{p}.bin"));
        if std::fs::metadata(&f).is_ok_and(|m| m.len() <= 8) {
            let _ = std::fs::remove_file(f);
        }
    }
    found.dir = staged.commit()?;
    Ok(found)
}

/// Writes one message of `topic` into the CSV files.
fn dispatch(
    out: &mut CsvOut,
    topic: &str,
    timing: &[String],
    data: &[u8],
) -> Result<(), DispatchError> {
    use serde_json::from_slice as json;
    match topic {
        services::TRUTH => out.truth(&json::<Truth>(data)?)?,
        services::TRUTH_PHYSICS => out.truth_physics(&json::<Truth>(data)?)?,
        services::PLANT_TICK => out.plant_tick(&json::<PlantTick>(data)?)?,
        services::STATE => out.estimate(&json::<Estimate>(data)?)?,
        services::STEP_LOG => out.step_log(&json::<StepLog>(data)?)?,
        services::PLANT_EVENTS => out.plant_event(&json::<PlantEventMsg>(data)?)?,
        services::HW_PSD => out.psd(&json::<PsdFrame>(data)?),
        services::HW_ENCODERS => out.encoders(&json::<EncoderFrame>(data)?),
        t => {
            if let Some(p) = timing.iter().position(|s| s == t) {
                out.timing(p, &json::<TickRecord>(data)?)?;
            }
        }
    }
    Ok(())
}

/// A message that cannot be exported.
#[derive(Debug, thiserror::Error)]
enum DispatchError {
    #[error("cannot decode a message: {0}")]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// Reads until `buf` is full or the file ends; returns the bytes read.
fn read_full(f: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match f.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}
