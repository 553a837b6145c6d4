//! `summary.toml` of a run: how it ended, the placement of each released part, the final
//! table rates against the strategy, and how each process ended. Written and read through
//! serde, so the writer and every reader share this one schema.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The summary of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// `done`, `failed`, `died`, `interrupted` or `timed_out`.
    pub outcome: String,
    /// What failed or died, and how.
    pub detail: String,
    /// The scenario's name.
    pub scenario: String,
    /// `lockstep` or `realtime`.
    pub clock: String,
    /// Wall time of the run (s).
    pub wall_s: f64,
    /// Simulated time at the end of the ground truth (s), if there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim_s: Option<f64>,
    /// `sim_s / wall_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub real_time_factor: Option<f64>,
    /// Each released part against its slot on the assembly table, at the end.
    #[serde(default)]
    pub placement: BTreeMap<String, Placement>,
    /// The final rates of MS and AS against the strategy's.
    #[serde(default)]
    pub final_rates: BTreeMap<String, FinalRates>,
    /// How each process ended, in stop order.
    pub processes: Processes,
    /// Processes restarted during the run.
    pub restarts: Restarts,
}

/// A released part against its slot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    /// The slot.
    pub slot: String,
    /// Distance of the part's frame from the slot's (m).
    pub error_m: f64,
    /// Angle between them (deg).
    pub error_deg: f64,
}

/// A table's final rates against the strategy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FinalRates {
    /// Velocity x (m/s).
    pub vx: f64,
    /// Velocity y (m/s).
    pub vy: f64,
    /// Angular rate (deg/s).
    pub omega_deg: f64,
    /// The strategy's `[vx, vy, omega]` (m/s, m/s, deg/s).
    pub want: [f64; 3],
    /// Speed error (m/s).
    pub error_mps: f64,
    /// Angular rate error (deg/s).
    pub error_degps: f64,
}

/// How the processes ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Processes {
    /// The order they were stopped in (the supervisor first, the hardware last).
    pub stop_order: Vec<String>,
    /// Each process by name.
    #[serde(flatten)]
    pub each: BTreeMap<String, ProcessEnd>,
}

/// How one process ended, with its health counters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessEnd {
    /// `exit code 0`, `killed by signal 9`, ...
    pub exit: String,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that ended after their deadline.
    pub missed_deadlines: u64,
    /// Ticks missing in its input sequence.
    pub gaps: u64,
    /// Inputs stale or out of order.
    pub stale: u64,
    /// Inputs rejected.
    pub rejected: u64,
    /// Compute time of its last cycle (ns).
    pub last_compute_ns: u64,
}

/// Restarts of the run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Restarts {
    /// How many.
    pub count: usize,
    /// Each restart, `r0`, `r1`, ...
    #[serde(flatten)]
    pub each: BTreeMap<String, Restart>,
}

/// One restart.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Restart {
    /// The process.
    pub process: String,
    /// How it had died.
    pub died: String,
}

impl Summary {
    /// Reads `summary.toml` of the run folder `dir`.
    pub fn read(dir: &std::path::Path) -> Result<Self, String> {
        let p = dir.join("summary.toml");
        let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        toml::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))
    }

    /// The summary as TOML text.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot write the summary: {e}\n"))
    }
}
