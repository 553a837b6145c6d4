//! The replay source's logic (no IPC): a recorded boundary log, the frames of each tick
//! to play, and the comparison of the live actuation with the recorded one.
//!
//! Writes `replay.csv` (per tick: whether valves and servos matched) as it goes and
//! `replay_summary.toml` at the end, into the run folder if there is one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use float_shared::boundary::{self, Record};
use float_shared::records::summary::ReplaySummaryFile;
use float_shared::records::{ReplayRow, TableError, TableWriter, REPLAY};
use float_shared::rig::{Boundary, RigConfig};
use float_shared::wire::{EncoderFrame, PsdFrame, ServoCommand, ValveCommand};

/// The recorded samples of one tick.
#[derive(Debug, Default, Clone, Copy)]
struct TickRecs {
    psd: Option<PsdFrame>,
    enc: Option<EncoderFrame>,
    valves: Option<ValveCommand>,
    servos: Option<ServoCommand>,
}

/// Whether two valve commands decide the same (send times aside).
pub fn same_valves(a: &ValveCommand, b: &ValveCommand) -> bool {
    a.on_ns == b.on_ns && a.safe == b.safe && a.stamp.tick == b.stamp.tick
}

/// Whether two servo commands decide the same (send times aside).
pub fn same_servos(a: &ServoCommand, b: &ServoCommand) -> bool {
    a.q_set == b.q_set
        && a.qd_ff == b.qd_ff
        && a.hold == b.hold
        && a.prismatic == b.prismatic
        && a.gripper == b.gripper
}

/// What a replay found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplaySummary {
    /// Ticks played.
    pub ticks: u64,
    /// Ticks whose valve command differed from the recorded one (or did not come).
    pub valves_mismatch: u64,
    /// Ticks whose servo command differed (or did not come).
    pub servos_mismatch: u64,
    /// Ticks whose actuation did not come in time.
    pub missing: u64,
    /// The first tick that differed.
    pub first_mismatch: Option<u64>,
}

impl std::fmt::Display for ReplaySummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} ticks, {} valve and {} servo mismatches, {} missing",
            self.ticks, self.valves_mismatch, self.servos_mismatch, self.missing
        )
    }
}

/// A boundary log being played.
pub struct Replay {
    log: PathBuf,
    ticks: BTreeMap<u64, TickRecs>,
    run_dir: Option<PathBuf>,
    out: Option<TableWriter<ReplayRow>>,
    summary: ReplaySummary,
}

impl Replay {
    /// The boundary log to play: `given` (the `--log` flag), else the rig's
    /// `[boundary] source = "replay"` log.
    pub fn log_of(rig: &RigConfig, given: Option<&Path>) -> anyhow::Result<PathBuf> {
        match (&rig.boundary, given) {
            (_, Some(l)) => Ok(l.to_path_buf()),
            (Boundary::Replay { log }, None) => Ok(rig.resolve(log)),
            _ => anyhow::bail!(
                "no log: set boundary.source = \"replay\" with log = ..., or pass --log"
            ),
        }
    }

    /// Reads the log `log`; the records go to `run_dir` if given.
    pub fn open(log: &Path, run_dir: Option<&Path>) -> anyhow::Result<Self> {
        let recs = boundary::read(log).map_err(|e| anyhow::anyhow!("{}: {e}", log.display()))?;
        let mut ticks: BTreeMap<u64, TickRecs> = BTreeMap::new();
        for r in recs {
            let e = ticks.entry(r.tick()).or_default();
            match r {
                Record::Psd(x) => e.psd = Some(x),
                Record::Encoders(x) => e.enc = Some(x),
                Record::Valves(x) => e.valves = Some(x),
                Record::Servos(x) => e.servos = Some(x),
            }
        }
        let out = run_dir.map(|d| REPLAY.create(d)).transpose()?;
        Ok(Self {
            log: log.to_path_buf(),
            ticks,
            run_dir: run_dir.map(Path::to_path_buf),
            out,
            summary: ReplaySummary::default(),
        })
    }

    /// Ticks in the log.
    pub fn len(&self) -> usize {
        self.ticks.len()
    }

    /// Whether the log has no tick.
    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }

    /// The frames to play, in tick order: the ticks that have both an encoder and a PSD
    /// frame.
    pub fn frames(&self) -> Vec<(u64, EncoderFrame, PsdFrame)> {
        self.ticks
            .iter()
            .filter_map(|(&t, r)| Some((t, r.enc?, r.psd?)))
            .collect()
    }

    /// Compares the live actuation of `tick` (what came in time) with the recorded one.
    pub fn compare(
        &mut self,
        tick: u64,
        valves: Option<ValveCommand>,
        servos: Option<ServoCommand>,
    ) -> Result<(), TableError> {
        let rec = self.ticks.get(&tick).copied().unwrap_or_default();
        let vm = matches!((&valves, &rec.valves), (Some(a), Some(b)) if same_valves(a, b));
        let sm = matches!((&servos, &rec.servos), (Some(a), Some(b)) if same_servos(a, b));
        let s = &mut self.summary;
        s.ticks += 1;
        s.missing += u64::from(valves.is_none() || servos.is_none());
        s.valves_mismatch += u64::from(!vm);
        s.servos_mismatch += u64::from(!sm);
        if (!vm || !sm) && s.first_mismatch.is_none() {
            s.first_mismatch = Some(tick);
        }
        if let Some(w) = self.out.as_mut() {
            w.write(&ReplayRow {
                tick,
                valves_match: u8::from(vm),
                servos_match: u8::from(sm),
            })?;
        }
        Ok(())
    }

    /// Ticks whose actuation did not come, so far.
    pub fn missing(&self) -> u64 {
        self.summary.missing
    }

    /// Ends the replay: flushes `replay.csv`, writes `replay_summary.toml`.
    pub fn finish(mut self) -> anyhow::Result<ReplaySummary> {
        if let Some(w) = self.out.as_mut() {
            w.flush()?;
        }
        let s = self.summary;
        if let Some(d) = &self.run_dir {
            let file = ReplaySummaryFile {
                log: self.log.display().to_string(),
                ticks: s.ticks,
                valves_mismatch: s.valves_mismatch,
                servos_mismatch: s.servos_mismatch,
                missing_actuation: s.missing,
                first_mismatch_tick: s.first_mismatch,
            };
            std::fs::write(d.join("replay_summary.toml"), toml::to_string(&file)?)?;
        }
        Ok(s)
    }
}
