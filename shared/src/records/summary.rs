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
    /// The rates of MS and AS at the end of the run against the strategy's.
    #[serde(default)]
    pub final_rates: BTreeMap<String, FinalRates>,
    /// The rates of MS and AS just after the robot let go of each for the last time (the
    /// first tick after MS's last pickup, after AS's last release) against the
    /// strategy's: what the closed loop gave the table. They differ from `final_rates` by
    /// what drag and tilt did to the drifting table since.
    #[serde(default)]
    pub delivered_rates: BTreeMap<String, FinalRates>,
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

/// What one process asked of the kernel per tick of the control rate (`float bench`, from
/// its `/proc` counters over the measured window).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PerTick {
    /// Read-family system calls (`/proc/PID/io` `syscr`).
    pub read_calls: f64,
    /// Write-family system calls (`syscw`).
    pub write_calls: f64,
    /// Bytes written (`wchar`).
    pub write_bytes: f64,
    /// Voluntary context switches (the process blocked).
    pub voluntary_switches: f64,
    /// Involuntary context switches (the process was preempted).
    pub involuntary_switches: f64,
}

/// `bench.toml` of `float bench`: the key figures of one bench run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchSummary {
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// Wait strategy.
    pub wait: String,
    /// CPU placement.
    pub placement: String,
    /// How the rig run ended.
    pub outcome: String,
    /// Cycles measured.
    pub cycles: usize,
    /// Cycles missed, and of them overlapped by a host stall.
    pub missed: usize,
    /// See `missed`.
    pub missed_in_stall: usize,
    /// Cycles late, and of them overlapped by a host stall.
    pub late: usize,
    /// See `late`.
    pub late_in_stall: usize,
    /// Host stalls seen.
    pub stalls: usize,
    /// Of the lockstep L assembly (-1: not run).
    pub lockstep_real_time_factor: f64,
    /// Every series' median (ns).
    pub p50_ns: BTreeMap<String, u64>,
    /// Every series' 99th percentile (ns).
    pub p99_ns: BTreeMap<String, u64>,
    /// Per process: what it asked of the kernel per tick.
    #[serde(default)]
    pub per_tick: BTreeMap<String, PerTick>,
    /// The rig's end to end over the bare five-stage chain's, at the median (-1: no
    /// samples).
    #[serde(default)]
    pub e2e_over_chain_p50: f64,
    /// Likewise at the 99th percentile.
    #[serde(default)]
    pub e2e_over_chain_p99: f64,
    /// Per process on this machine: every system call per tick (`strace -c` on a second,
    /// short run of the rig; empty without strace).
    #[serde(default)]
    pub syscalls_per_tick: BTreeMap<String, f64>,
    /// A split rig's bridge crossings of a tick over the bare zenoh round trip of the
    /// same link (scaled to as many hops), at the median (-1: not a split bench).
    #[serde(default = "not_measured")]
    pub bridge_over_zenoh_p50: f64,
    /// Likewise at the 99th percentile.
    #[serde(default = "not_measured")]
    pub bridge_over_zenoh_p99: f64,
}

/// -1: a figure this bench did not measure.
fn not_measured() -> f64 {
    -1.0
}

/// `replay_summary.toml` of the replay source: the log played and how the live pipeline
/// answered it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReplaySummaryFile {
    /// The boundary log played.
    pub log: String,
    /// Ticks played.
    pub ticks: u64,
    /// Ticks whose valve command differed from the recorded one (or did not come).
    pub valves_mismatch: u64,
    /// Ticks whose servo command differed (or did not come).
    pub servos_mismatch: u64,
    /// Ticks whose actuation did not come in time.
    pub missing_actuation: u64,
    /// The first tick that differed, if one did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_mismatch_tick: Option<u64>,
}
