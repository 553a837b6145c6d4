//! `float export RUN.mcap [--out DIR]`: the run's CSV files (and `boundary.bin`, the
//! timing logs, `shapes.csv`) written from its `run.mcap`, through the same writer the
//! recorder uses ([`CsvOut`]), so the MCAP is the one source of truth.
//!
//! The file is read as a stream (bounded memory whatever its size). A file torn by a
//! kill -9 (its last chunk cut short, no summary) gives every complete record before the
//! damage and says where the damage starts; a file that is not MCAP is refused.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::mcap_in::{Item, ReadError, RunReader};
use crate::stages::recorder::csv_out::CsvOut;
use crate::stages::recorder::RecordError;
use float_shared::records::folder::{self, FolderError, Kind};
use float_shared::rig::{TimingConfig, PIPELINE};
use float_shared::wire::{
    services, EncoderFrame, Estimate, PlantEventMsg, PlantTick, PsdFrame, StepLog, TickRecord,
    Truth,
};

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The MCAP file cannot be read (not MCAP, no scenario, an I/O error).
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The output folder is refused (exit 2) or cannot be made.
    #[error(transparent)]
    Folder(#[from] FolderError),
    /// Writing the records failed.
    #[error(transparent)]
    Record(#[from] RecordError),
}

impl ExportError {
    /// Whether it is bad input (exit 2) rather than a failure (exit 1).
    pub fn is_bad_input(&self) -> bool {
        match self {
            ExportError::Read(r) => r.is_bad_input(),
            ExportError::Folder(f) => f.is_refusal(),
            ExportError::Record(_) => false,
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
    let mut reader = RunReader::open(mcap)?;
    let staged = folder::Staged::new(out, Kind::Run)?;
    let mut csv: Option<CsvOut> = None;
    let mut found = Exported::default();
    let timing: Vec<String> = PIPELINE.iter().map(|p| services::timing(p)).collect();
    let timing_on = TimingConfig {
        record: true,
        ..TimingConfig::default()
    };
    while let Some(item) = reader.next_item()? {
        match item {
            Item::Scenario(sc) => {
                // Every timing log (empty ones are removed at the end).
                csv = Some(CsvOut::create(staged.dir(), &sc.model, &timing_on, false)?);
            }
            Item::Message { topic, data, .. } => {
                let out = csv.as_mut().expect("the reader gives the scenario first");
                *found.messages.entry(topic.clone()).or_default() += 1;
                if let Err(e) = dispatch(out, &topic, &timing, &data) {
                    found.damage = Some((format!("{topic}: {e}"), reader.offset()));
                    break;
                }
            }
            Item::Damage(why, at) => found.damage = Some((why, at)),
        }
    }
    let mut out = csv.expect("the reader gives the scenario first");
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
