//! The rig configuration (`config/rig.toml`): what stands behind the hardware boundary,
//! the clock, the rates, each process's parameters, and how the processes wait and where
//! they run (`[timing]`).
//!
//! Every field has a default; unknown keys are errors; [`RigConfig::validate`] collects
//! every problem with its path.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::psd::PsdOptics;
use crate::rig::domain::{rig_defaults, Domain};
use crate::rig::processes::{self, ProcessEntry, Role};
use crate::rig::sys::cpu_list_text;

/// Why a rig file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("{file}: cannot read: {source}")]
    Read {
        /// The file.
        file: String,
        /// The error.
        source: std::io::Error,
    },
    /// The TOML does not parse or does not match the format (the message names the field).
    #[error("{file}: {msg}")]
    Parse {
        /// The file.
        file: String,
        /// What is wrong, with the field's path.
        msg: String,
    },
    /// The values are invalid: every problem, as `path: message`.
    #[error("{}", .problems.iter().map(|p| format!("{file}: {p}")).collect::<Vec<_>>().join("\n"))]
    Invalid {
        /// The file.
        file: String,
        /// Every problem found.
        problems: Vec<String>,
    },
}

/// A CPU placement that this host cannot give.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct PlacementError(pub String);

/// How the plant's ticks are timed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// Tick k+1 only when the actuation for tick k has arrived (or a timeout passed):
    /// deterministic, as fast as the pipeline allows. For tests.
    #[default]
    Lockstep,
    /// Tick on the monotonic clock at the control rate. For the testbed and latency work.
    Realtime,
}

/// What serves the hardware boundary.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase", tag = "source", deny_unknown_fields)]
pub enum Boundary {
    /// The plant emulator.
    #[default]
    Plant,
    /// Play a recorded boundary log back.
    Replay {
        /// The log (`boundary.bin` of a run folder).
        log: PathBuf,
    },
    /// Real drivers: the `boundary` entries of the `[[process]]` list, started and
    /// supervised like the rest (none in the default set: drivers started by hand).
    External,
}

fn d_control() -> f64 {
    100.0
}
fn d_physics() -> f64 {
    1000.0
}
fn d_timeout() -> f64 {
    10000.0
}
fn d_scenario() -> PathBuf {
    PathBuf::from("l_assembly.toml")
}
fn d_seed() -> u64 {
    1
}

/// A joint servo of the motion board: PD with limits.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Servo {
    /// Proportional gain (N m / rad). Default 20.
    pub kp: f64,
    /// Derivative gain (N m s / rad). Default 4.
    pub kd: f64,
    /// Torque limit (N m). Default 5.
    pub max_torque: f64,
    /// Rate limit (rad/s). Default 1.5.
    pub max_rate: f64,
}

impl Default for Servo {
    fn default() -> Self {
        Self {
            kp: 20.0,
            kd: 4.0,
            max_torque: 5.0,
            max_rate: 1.5,
        }
    }
}

/// The facility's facts, which the plant emulates and the controllers rely on alike: a
/// real driver's hardware has them, so the control path reads them here, never from
/// `[plant]`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HardwareConfig {
    /// Encoder counts per joint revolution. Default 40000.
    pub encoder_counts: f64,
    /// Valve opening delay: thrust starts this long after the open command (ms).
    /// Default 3.
    pub valve_open_ms: f64,
    /// Valve closing delay: thrust stops this long after the close command (ms).
    /// Default 2.
    pub valve_close_ms: f64,
    /// Time for a prismatic joint to lower or lift (s). Default 0.3.
    pub prismatic_s: f64,
    /// The PSD's electrode noise the acquisition assumes (standard deviation, as a
    /// fraction of the electrodes' sum). Default 0.0005 (what the plant injects by
    /// default, `[plant.psd] noise`).
    pub psd_noise: f64,
}

impl Default for HardwareConfig {
    fn default() -> Self {
        Self {
            encoder_counts: 40000.0,
            valve_open_ms: 3.0,
            valve_close_ms: 2.0,
            prismatic_s: 0.3,
            psd_noise: crate::psd::PsdOptics::default().noise,
        }
    }
}

/// Plant emulator parameters: what the emulator alone needs (the facility's facts it
/// emulates are in [`HardwareConfig`]).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Air-bearing drag: linear damping of every unit's velocity (1/s). Default 0.
    pub drag: f64,
    /// Tilt of the granite surface `[about x, about y]` (`tilt_deg`). Default 0.
    pub tilt_deg: [f64; 2],
    /// Latch capture distance (m). Default 0.004.
    pub latch_tolerance: f64,
    /// Latch capture angle (`latch_angle_deg`). Default 3.
    pub latch_angle_deg: f64,
    /// Joint servos.
    pub servo: Servo,
    /// PSD optics and electronics as emulated (the noise it injects among them).
    pub psd: PsdOptics,
    /// The driver's own dead-man: with no valve and servo command for this many ticks in
    /// `realtime`, every valve closes and the joints hold (as a valve driver with a
    /// hardware watchdog does). Default 2.
    pub command_timeout_periods: u32,
    /// How the emulated facility differs from the model the controllers use
    /// (`[plant.deviation]`): mass and inertia errors, thrust spread, valve delays.
    /// Default: none.
    pub deviation: Deviation,
    /// How often the ground truth is published: `"tick"` (every control period, for
    /// `bodies.csv` and `systems.csv`) or `"physics"` (besides that, after every physics
    /// step on `float/plant/truth_physics`, recorded as `bodies_physics.csv`: to check
    /// the plant against references without the control period's sampling). Default
    /// `"tick"`.
    pub truth: TruthRate,
}

/// The most physics steps per control period `[plant] truth = "physics"` takes: the
/// subscriber buffer of `float/plant/truth_physics` (`transport::qos`) holds them for the
/// ticks a lockstep plant may run ahead of the recorder.
pub const MAX_PHYSICS_TRUTH_STEPS: usize = 200;

/// How often the plant publishes its ground truth (`[plant] truth`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum TruthRate {
    /// Every control period.
    #[default]
    Tick,
    /// Every control period, and after every physics step.
    Physics,
}

/// Scale factors of each unit's mass or inertia (`{ robot = 1.0, MS = 1.0, AS = 1.0,
/// workpieces = 1.0 }`); the robot's scales its base and all its links.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct UnitScales {
    /// The robot (base and links). Default 1.
    pub robot: f64,
    /// The material table. Default 1.
    #[serde(rename = "MS")]
    pub ms: f64,
    /// The assembly table. Default 1.
    #[serde(rename = "AS")]
    pub as_: f64,
    /// Every workpiece. Default 1.
    pub workpieces: f64,
}

impl Default for UnitScales {
    fn default() -> Self {
        Self {
            robot: 1.0,
            ms: 1.0,
            as_: 1.0,
            workpieces: 1.0,
        }
    }
}

impl UnitScales {
    /// The scales with their keys, in the order above.
    pub fn named(&self) -> [(&'static str, f64); 4] {
        [
            ("robot", self.robot),
            ("MS", self.ms),
            ("AS", self.as_),
            ("workpieces", self.workpieces),
        ]
    }
}

/// What the emulated facility has that the scenario's model, which every controller
/// uses, does not: the plant simulates the scaled masses and inertias, each nozzle's
/// thrust times its scale, and valve delays of `[hardware]` plus the extra given here. The
/// default deviates in nothing. A Monte-Carlo campaign (`float campaign`) draws these.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Deviation {
    /// Mass of each unit, as a factor of the scenario's. Default 1.
    pub mass_scale: UnitScales,
    /// Inertia of each unit about its centre of mass, as a factor of the scenario's.
    /// Default 1.
    pub inertia_scale: UnitScales,
    /// Thrust of each nozzle `n1..n8` as a factor of its thruster's `max_thrust`
    /// (0: a nozzle that gives nothing). Default 1.
    pub thrust_scale: [f64; 8],
    /// Extra valve opening delay over `[hardware] valve_open_ms` (ms, may be negative;
    /// the sum stays >= 0). Default 0.
    pub valve_open_ms: f64,
    /// Extra valve closing delay over `[hardware] valve_close_ms` (ms, likewise).
    /// Default 0.
    pub valve_close_ms: f64,
}

impl Default for Deviation {
    fn default() -> Self {
        Self {
            mass_scale: UnitScales::default(),
            inertia_scale: UnitScales::default(),
            thrust_scale: [1.0; 8],
            valve_open_ms: 0.0,
            valve_close_ms: 0.0,
        }
    }
}

impl Deviation {
    /// The problems of these deviations on the facility `hw`, as `path: message`.
    pub fn validate(&self, hw: &HardwareConfig, out: &mut Vec<String>) {
        for (what, scales) in [
            ("mass_scale", &self.mass_scale),
            ("inertia_scale", &self.inertia_scale),
        ] {
            for (k, v) in scales.named() {
                if !v.is_finite() || !(0.5..=2.0).contains(&v) {
                    out.push(format!(
                        "plant.deviation.{what}.{k}: must be within 0.5 to 2 (got {v})"
                    ));
                }
            }
        }
        for (i, v) in self.thrust_scale.iter().enumerate() {
            if !v.is_finite() || !(0.0..=2.0).contains(v) {
                out.push(format!(
                    "plant.deviation.thrust_scale[{i}]: must be within 0 to 2 (got {v})"
                ));
            }
        }
        for (key, extra, base) in [
            ("valve_open_ms", self.valve_open_ms, hw.valve_open_ms),
            ("valve_close_ms", self.valve_close_ms, hw.valve_close_ms),
        ] {
            if !extra.is_finite() || base + extra < 0.0 {
                out.push(format!(
                    "plant.deviation.{key}: hardware.{key} + this must be >= 0 (got {base} + {extra})"
                ));
            }
        }
    }
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            drag: 0.0,
            tilt_deg: [0.0, 0.0],
            latch_tolerance: 0.004,
            latch_angle_deg: 3.0,
            servo: Servo::default(),
            psd: PsdOptics::default(),
            command_timeout_periods: 2,
            deviation: Deviation::default(),
            truth: TruthRate::Tick,
        }
    }
}

/// PSD acquisition parameters.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PsdConfig {
    /// Calibration file, relative to the rig file. Default `psd_calibration.toml`.
    pub calibration: PathBuf,
}

impl Default for PsdConfig {
    fn default() -> Self {
        Self {
            calibration: PathBuf::from("psd_calibration.toml"),
        }
    }
}

/// Estimator parameters.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Process noise of accelerations not explained by the known thrust (m/s^2 / sqrt(Hz)).
    pub accel_noise: f64,
    /// Process noise of angular accelerations (rad/s^2 / sqrt(Hz)).
    pub angular_noise: f64,
    /// A bulb farther than this many standard deviations from its prediction is an
    /// outlier. Default 6.
    pub outlier_sigma: f64,
    /// Bulb data older than this is stale (ms). Default 100.
    pub max_age_ms: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            accel_noise: 0.002,
            angular_noise: 0.01,
            outlier_sigma: 6.0,
            max_age_ms: 100.0,
        }
    }
}

/// Supervisor parameters.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Position feedback natural frequency of the propulsion tracking (rad/s). Default 0.8.
    pub wn: f64,
    /// Damping ratio of the tracking. Default 1.
    pub zeta: f64,
    /// An estimate with a position standard deviation above this is too uncertain (m).
    pub max_sigma: f64,
    /// An estimate with a velocity standard deviation above this is too uncertain (m/s):
    /// e.g. just after a restarted estimator fixed the units again. Default 0.003.
    pub max_rate_sigma: f64,
    /// A propulsion is re-planned from the estimate every `replan_period_s` while more
    /// than `replan_until_s` remains before its end (s): the last re-plans correct what
    /// the estimate has learnt of the drift close to the docking, and what thrust and
    /// valve errors did to the approach (the shipped scenarios' capture offsets: at most
    /// 1.2 mm with 0.5 s and 1.5 s, up to 2.5 mm re-planning once a second; with 5 %
    /// thrust errors, 9 of 10 runs under 2 mm stopping 0.75 s before, 4 of 10 at 1.5 s).
    /// Defaults 0.5 and 0.75.
    pub replan_period_s: f64,
    /// See `replan_period_s`.
    pub replan_until_s: f64,
    /// A plan started from the estimate of `t` (a step's, or a propulsion's re-plan) is
    /// used from the first cycle at or past `t + plan_lead_s` (s): the process runs it on a
    /// worker thread below the chain's priority, which has this long to finish before a
    /// cycle waits for it. A step waits for its plan (no thrust, the joints held) and then
    /// runs it with its times moved on by the wait, as after a hold. The time a plan is
    /// used depends on the estimates only, so a lockstep run is the same however fast the
    /// worker is. 0: a step plans and starts on one cycle, a re-plan is used from the next
    /// (a tick waits for every plan). At most `replan_period_s` (a re-plan is used before
    /// the next one starts). Default 0.05.
    pub plan_lead_s: f64,
    /// Damping the supervisor adds to the docked arm's joints (s): their setpoints are
    /// offset by `-dock_damping_s` times the joint rates (fitted over 0.2 s of encoder
    /// angles), i.e. the servo's stiffness times this in extra damping, so the swing the
    /// docking impact sets off (the table on link 3 against the servos) dies out before
    /// the pickup or release. 0 = none. Default 0.3.
    pub dock_damping_s: f64,
    /// Docked, the supervisor measures the table's rates (fitted over 3 s of coasting)
    /// and corrects them with the robot's thrusters, up to this many times, until they are
    /// the strategy's (within the larger of 2.5 % and 0.1 mm/s, 0.01 deg/s) before the
    /// pickup or release. 0 = none (the table keeps what the docking gave it). Default 2.
    pub dock_corrections: u32,
    /// After the dwell, the pickup or release waits until every joint turns slower than
    /// this (deg/s, the least-squares slope of the estimated angles over 0.5 s): the robot
    /// and the table then move as one body, as the plan's docking assumes. Default 0.05
    /// (the encoders cannot see a swing much below 0.02 deg/s).
    pub settle_degps: f64,
    /// The longest wait for that past the dwell (s); then the pickup or release goes on,
    /// noted in the log. Default 10.
    pub settle_max_s: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            wn: 0.8,
            zeta: 1.0,
            max_sigma: 0.01,
            max_rate_sigma: 0.003,
            replan_period_s: 0.5,
            replan_until_s: 0.75,
            plan_lead_s: 0.05,
            dock_damping_s: 0.3,
            dock_corrections: 2,
            settle_degps: 0.05,
            settle_max_s: 10.0,
        }
    }
}

/// Valve modulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Modulation {
    /// Pulse-width modulation with a minimum on-time, error carried to the next period.
    #[default]
    Pwm,
    /// Pulse-width pulse-frequency (Schmitt trigger on the filtered demand).
    Pwpf,
}

/// Actuator parameters.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorConfig {
    /// Modulation scheme. Default `pwm`.
    pub modulation: Modulation,
    /// Shortest valve opening (ms). Default 2.
    pub min_on_ms: f64,
    /// No fresh command within this many control periods: all valves closed, joints held.
    /// Default 2.
    pub watchdog_periods: u32,
    /// The valves' opening delay, compensated: a pulse from closed is lengthened by
    /// `valve_open_ms - valve_close_ms` (ms). Default 3 (as the emulated valves).
    pub valve_open_ms: f64,
    /// The valves' closing delay, compensated: a valve open from the previous period
    /// closes this much earlier (ms). Default 2.
    pub valve_close_ms: f64,
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        Self {
            modulation: Modulation::Pwm,
            min_on_ms: 2.0,
            watchdog_periods: 2,
            valve_open_ms: 3.0,
            valve_close_ms: 2.0,
        }
    }
}

/// What `float up` does when a process dies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Policy {
    /// Start it again.
    Restart,
    /// Stop the run safely (valves closed first).
    Stop,
    /// Report its death and go on without it: only for an observer (a viewer, a logger),
    /// which nothing on the control path depends on.
    Ignore,
}

/// Per-process launch settings.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProcessConfig {
    /// What to do when it dies.
    pub policy: Policy,
}

/// Launch settings of the process set.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Processes {
    /// The plant (or replay source).
    pub plant: ProcessConfig,
    /// PSD acquisition.
    pub psd: ProcessConfig,
    /// Estimator.
    pub estimator: ProcessConfig,
    /// Supervisor.
    pub supervisor: ProcessConfig,
    /// Actuator.
    pub actuator: ProcessConfig,
    /// Recorder. Default `restart`: a restarted recorder writes the next `run.<n>.mcap`
    /// and appends to the CSV files; what it missed is a gap in `recording.toml`.
    pub recorder: ProcessConfig,
}

impl Default for Processes {
    fn default() -> Self {
        let stop = ProcessConfig {
            policy: Policy::Stop,
        };
        let restart = ProcessConfig {
            policy: Policy::Restart,
        };
        Self {
            plant: stop.clone(),
            psd: restart.clone(),
            estimator: restart,
            supervisor: stop.clone(),
            actuator: stop,
            recorder: ProcessConfig {
                policy: Policy::Restart,
            },
        }
    }
}

/// The recorder's settings (`[recorder]`).
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RecorderConfig {
    /// The largest file the recorder may write (bytes; none: no limit but the disk's).
    /// A write past it fails as on a full disk: the recorder reports it and `float up`
    /// stops the run safely. A disk budget per file, and how the tests fill a disk.
    pub max_file_bytes: Option<u64>,
}

/// The processes of the set, in pipeline order: the order a CPU list of
/// [`TimingConfig::placement`] is applied in.
pub const PIPELINE: [&str; 5] = ["plant", "psd", "estimator", "supervisor", "actuator"];

/// The chain in its order of priority under SCHED_FIFO: the psd lowest, the boundary
/// highest (each stage above the one that feeds it).
const RISING: [&str; 5] = ["psd", "estimator", "supervisor", "actuator", "plant"];

/// How a process waits for its next input ([`crate::rig::transport::Sub::wait`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum WaitMode {
    /// Block until the publisher's notification wakes it: no CPU while idle, a kernel
    /// wake-up per sample.
    #[default]
    Event,
    /// Busy-poll for the sample until the timeout: the lowest latency, a whole CPU per
    /// waiting process, for hosts with cores to spare.
    Spin,
    /// Busy-poll for `hybrid_spin_us`, then block as `event`.
    Hybrid,
}

impl WaitMode {
    /// The name used in rig files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            WaitMode::Event => "event",
            WaitMode::Spin => "spin",
            WaitMode::Hybrid => "hybrid",
        }
    }

    /// Parses a name of [`WaitMode::name`].
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "event" => Some(WaitMode::Event),
            "spin" => Some(WaitMode::Spin),
            "hybrid" => Some(WaitMode::Hybrid),
            _ => None,
        }
    }
}

/// Where the processes run, as written in the rig file: `"none"` (no pinning),
/// `"one-core"` (all on the last CPU this process may use), `"spread"` (round-robin over
/// the CPUs it may use, in pipeline order), or a CPU list (`[0, 1]` or `"0,1"`), applied
/// round-robin in pipeline order: one entry pins every process to that CPU, five give
/// each process its own.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(untagged)]
pub enum Placement {
    /// A name, or a CPU list written as text.
    Named(String),
    /// A CPU list.
    Cpus(Vec<i64>),
}

impl Default for Placement {
    fn default() -> Self {
        Placement::Named("none".into())
    }
}

impl Placement {
    /// The CPU of each process of [`PIPELINE`] on a host whose usable CPUs are `allowed`
    /// (ascending); `None` when nothing is pinned.
    pub fn resolve(&self, allowed: &[usize]) -> Result<Option<[usize; 5]>, PlacementError> {
        let list: Vec<i64> = match self {
            Placement::Named(s) => match s.trim() {
                "none" => return Ok(None),
                "one-core" => match allowed.last() {
                    Some(c) => vec![*c as i64],
                    None => return Err(PlacementError("no usable CPU found".into())),
                },
                "spread" => allowed.iter().map(|c| *c as i64).collect(),
                t => t
                    .split(',')
                    .map(|x| x.trim().parse::<i64>())
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|_| {
                        PlacementError(format!(
                            "expected \"none\", \"one-core\", \"spread\" or a list of CPUs such as \"0,1\" (got {t:?})"
                        ))
                    })?,
            },
            Placement::Cpus(v) => v.clone(),
        };
        if list.is_empty() {
            return Err(PlacementError("the CPU list is empty".into()));
        }
        let mut out = [0usize; 5];
        for (i, o) in out.iter_mut().enumerate() {
            let c = list[i % list.len()];
            if c < 0 || !allowed.contains(&(c as usize)) {
                return Err(PlacementError(format!(
                    "CPU {c} (for {}) is not one this host lets the rig use ({})",
                    PIPELINE[i],
                    cpu_list_text(allowed)
                )));
            }
            *o = c as usize;
        }
        Ok(Some(out))
    }
}

fn d_hybrid_spin_us() -> f64 {
    50.0
}

fn d_hybrid_lead_us() -> f64 {
    150.0
}

/// What a [`Fault`] does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The PSD does not see the bulbs (their spots are off the detector or too dim).
    PsdDropout,
    /// The PSD sees the bulbs displaced by `offset_m` (a reflection, a stray light).
    PsdOutlier,
}

/// A sensor fault the plant injects over a time window (`[[fault]]`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// What happens.
    pub kind: FaultKind,
    /// Start, in simulated time (s).
    pub at_s: f64,
    /// Duration (s).
    pub for_s: f64,
    /// The bulbs affected (indices as in `bulbs.csv`: RS 0 1, MS 2 3, AS 4 5). Default all.
    #[serde(default)]
    pub bulbs: Option<Vec<usize>>,
    /// `psd_outlier`: the displacement of the bulbs on the table plane `[x, y]` (m).
    #[serde(default)]
    pub offset_m: [f64; 2],
}

impl Fault {
    /// Whether the fault acts at simulated time `t` on bulb `b`.
    pub fn acts(&self, t: f64, b: usize) -> bool {
        t >= self.at_s
            && t < self.at_s + self.for_s
            && self.bulbs.as_ref().is_none_or(|v| v.contains(&b))
    }
}

/// How the processes wait and where they run (`[timing]`). The defaults are what a shared
/// host wants: event waits, no pinning, no per-tick records.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TimingConfig {
    /// How every process waits for its input. Default `event`.
    #[serde(default)]
    pub wait: WaitMode,
    /// With `hybrid`: how long to poll past the expected arrival (or, before the arrival
    /// is learned and in lockstep, at all) before blocking (us). Default 50.
    #[serde(default = "d_hybrid_spin_us")]
    pub hybrid_spin_us: f64,
    /// With `hybrid` in realtime: how long before the learned arrival of its input a
    /// process stops sleeping and starts to poll (us): above the host's oversleep.
    /// Default 150.
    #[serde(default = "d_hybrid_lead_us")]
    pub hybrid_lead_us: f64,
    /// CPU placement of the processes. Default `"none"`.
    #[serde(default)]
    pub placement: Placement,
    /// Each process writes one record per tick (`timing_<process>.bin` in the run folder:
    /// receive, send and compute times) for `float bench`. Default false.
    #[serde(default)]
    pub record: bool,
    /// Real-time scheduling: `SCHED_FIFO` from this priority (1-94) up; 0 keeps the
    /// normal scheduler. Along the chain the priorities rise, the boundary highest: psd
    /// at `fifo_priority`, the estimator one above, the supervisor two, the actuator
    /// three, the plant (or driver) four; the recorder one below the lowest stage (at
    /// least 1), so it never preempts a stage. With `wait = "hybrid"` every process
    /// needs a CPU of its own. Needs root or `CAP_SYS_NICE`; a process that cannot get
    /// it fails to start. Not with `wait = "spin"` (a spinning FIFO process starves its
    /// core). Default 0.
    #[serde(default)]
    pub fifo_priority: u8,
    /// With `fifo_priority`: priorities (1-98) of single processes of [`PIPELINE`] or the
    /// recorder, in place of the derived ones (`priorities = { plant = 60 }`). A later
    /// stage below an earlier one, or a stage above the boundary, is refused (a priority
    /// inversion: the stage that must run next would wait for the one that fed it).
    #[serde(default)]
    pub priorities: BTreeMap<String, u8>,
    /// Lock every process's memory (`mlockall`), so no page fault stalls a cycle.
    /// Default false.
    #[serde(default)]
    pub lock_memory: bool,
}

impl Default for TimingConfig {
    fn default() -> Self {
        Self {
            wait: WaitMode::Event,
            hybrid_spin_us: d_hybrid_spin_us(),
            hybrid_lead_us: d_hybrid_lead_us(),
            placement: Placement::default(),
            record: false,
            fifo_priority: 0,
            priorities: BTreeMap::new(),
            lock_memory: false,
        }
    }
}

impl TimingConfig {
    /// The CPU `process` is pinned to on this host, if any.
    pub fn cpu_of(&self, process: &str) -> Result<Option<usize>, PlacementError> {
        let Some(cpus) = self.placement.resolve(&crate::rig::sys::allowed_cpus())? else {
            return Ok(None);
        };
        Ok(PIPELINE.iter().position(|p| *p == process).map(|i| cpus[i]))
    }

    /// The `SCHED_FIFO` priority of the process placed as `process` (0: the normal
    /// scheduler): its entry of `priorities`, else the chain derived from
    /// `fifo_priority` (see there). Processes outside the chain and the recorder run one
    /// below its lowest stage.
    pub fn priority_of(&self, process: &str) -> u8 {
        if self.fifo_priority == 0 {
            return 0;
        }
        if let Some(p) = self.priorities.get(process) {
            return *p;
        }
        match RISING.iter().position(|p| *p == process) {
            Some(i) => self.fifo_priority.saturating_add(i as u8).min(99),
            None => RISING
                .iter()
                .map(|p| self.priority_of(p))
                .min()
                .unwrap_or(1)
                .saturating_sub(1)
                .max(1),
        }
    }

    /// The highest priority of any process (0 without FIFO): the stall detector of
    /// `float bench` runs above it.
    pub fn highest_priority(&self) -> u8 {
        PIPELINE
            .iter()
            .map(|p| self.priority_of(p))
            .max()
            .unwrap_or(0)
    }

    /// The priority problems: values out of range, unknown processes, inversions along
    /// the chain (each named with both processes), and a `hybrid` wait that would poll
    /// over a producer below it on the same CPU.
    fn priority_problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.fifo_priority > 94 {
            out.push(format!(
                "timing.fifo_priority: must be within 0..94, the chain's five priorities \
                 rising from it below 99 (float bench's stall detector runs above them) \
                 (got {})",
                self.fifo_priority
            ));
        }
        for (name, p) in &self.priorities {
            if !PIPELINE.contains(&name.as_str()) && name != "recorder" {
                out.push(format!(
                    "timing.priorities.{name}: not a process of the chain ({}) or the recorder",
                    PIPELINE.join(", ")
                ));
            }
            if !(1..=98).contains(p) {
                out.push(format!(
                    "timing.priorities.{name}: must be within 1..98 (got {p}; 99 is float \
                     bench's stall detector's)"
                ));
            }
        }
        if !self.priorities.is_empty() && self.fifo_priority == 0 {
            out.push(
                "timing.priorities: given without timing.fifo_priority (SCHED_FIFO is off)".into(),
            );
        }
        // Along the chain psd -> estimator -> supervisor -> actuator, then the boundary
        // above every stage.
        let stages = ["psd", "estimator", "supervisor", "actuator"];
        for w in stages.windows(2) {
            let (a, b) = (self.priority_of(w[0]), self.priority_of(w[1]));
            if b < a {
                out.push(format!(
                    "timing.priorities: priority inversion, the {} ({b}) is below the {} \
                     ({a}) that feeds it",
                    w[1], w[0]
                ));
            }
        }
        let lowest = self.priority_of("psd");
        if self.priority_of("recorder") > lowest {
            out.push(format!(
                "timing.priorities: the recorder ({}) is above the psd ({lowest}): it would \
                 preempt the chain",
                self.priority_of("recorder")
            ));
        }
        let plant = self.priority_of("plant");
        for s in stages {
            if self.priority_of(s) > plant {
                out.push(format!(
                    "timing.priorities: priority inversion, the {s} ({}) is above the \
                     boundary, the plant ({plant})",
                    self.priority_of(s)
                ));
            }
        }
        out
    }

    /// The spin time of `hybrid`.
    pub fn hybrid_spin(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.hybrid_spin_us.max(0.0) * 1e-6)
    }

    /// The lead of a predictive `hybrid` wait.
    pub fn hybrid_lead(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.hybrid_lead_us.max(0.0) * 1e-6)
    }
}

/// Reads an iceoryx2 config file as the rig takes it: parsed as iceoryx2 does, and
/// refused (naming the field) where its limits are below the rig's own.
pub fn read_iceoryx2_file(path: &Path) -> Result<iceoryx2::config::Config, ConfigError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        file: file.clone(),
        source,
    })?;
    let cfg = Domain::parse_config(&text).map_err(|msg| ConfigError::Parse {
        file: file.clone(),
        msg,
    })?;
    let problems = crate::rig::domain::below_rig_limits(&cfg);
    if !problems.is_empty() {
        return Err(ConfigError::Invalid { file, problems });
    }
    Ok(cfg)
}

/// The rig configuration.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RigConfig {
    /// Scenario file, relative to the rig file. Default `l_assembly.toml`.
    #[serde(default = "d_scenario")]
    pub scenario: PathBuf,
    /// iceoryx2 config file, relative to the rig file: the domain's prefix and the
    /// services' limits, the file iceoryx2's own tools (`iox2`) read as
    /// `config/iceoryx2.toml`. Default: `iceoryx2.toml` beside the rig file when there is
    /// one, else the rig's own limits ([`rig_defaults`]) in the domain `float_`.
    /// After [`RigConfig::from_file`], the file used (`None`: none).
    #[serde(default)]
    pub iceoryx2: Option<PathBuf>,
    /// iceoryx2 domain: the prefix of every shared-memory resource, instead of the
    /// iceoryx2 config's (tests give each rig its own). Default: the iceoryx2 config's
    /// prefix. After [`RigConfig::from_file`], the domain's name.
    #[serde(default)]
    pub domain: String,
    /// The iceoryx2 domain every node of the rig is built in (set by [`RigConfig::from_file`];
    /// a rig parsed otherwise is in [`Domain::default`]).
    #[serde(skip)]
    pub ipc: Domain,
    /// Clock mode. Default `lockstep`.
    #[serde(default)]
    pub clock: Clock,
    /// Seed of every random number (sensor noise). Default 1.
    #[serde(default = "d_seed")]
    pub seed: u64,
    /// Hardware tick rate: PSD, encoders, control (Hz). Default 100.
    #[serde(default = "d_control")]
    pub control_rate_hz: f64,
    /// Plant integration rate (Hz), a multiple of the control rate. Default 1000.
    #[serde(default = "d_physics")]
    pub physics_rate_hz: f64,
    /// Lockstep: advance anyway when the actuation has not come after this (ms).
    #[serde(default = "d_timeout")]
    pub lockstep_timeout_ms: f64,
    /// What stands behind the hardware boundary.
    #[serde(default)]
    pub boundary: Boundary,
    /// Plant emulator.
    #[serde(default)]
    pub plant: PlantConfig,
    /// The facility's facts (`[hardware]`), shared by the plant and the controllers.
    #[serde(default)]
    pub hardware: HardwareConfig,
    /// PSD acquisition.
    #[serde(default)]
    pub psd: PsdConfig,
    /// Estimator.
    #[serde(default)]
    pub estimator: EstimatorConfig,
    /// Supervisor.
    #[serde(default)]
    pub supervisor: SupervisorConfig,
    /// Actuator.
    #[serde(default)]
    pub actuator: ActuatorConfig,
    /// Restart policies of the default process set (without a `[[process]]` list).
    #[serde(default)]
    pub processes: Processes,
    /// The process list (`[[process]]`), which replaces the default set whole; empty:
    /// the default set ([`RigConfig::process_list`]).
    #[serde(default)]
    pub process: Vec<ProcessEntry>,
    /// The recorder's settings.
    #[serde(default)]
    pub recorder: RecorderConfig,
    /// A rig split over hosts (`[bridge]`): the hosts, the services between them and
    /// their links. Default none: one host.
    #[serde(default)]
    pub bridge: Option<super::bridge::BridgeConfig>,
    /// The host of `[bridge.hosts]` this process runs on ([`RigConfig::on_host`]); `None`:
    /// the whole rig on one host (a split rig's bridges left out).
    #[serde(skip)]
    pub host: Option<String>,
    /// Wait strategy, CPU placement, per-tick timing records.
    #[serde(default)]
    pub timing: TimingConfig,
    /// Faults the plant injects into its sensor data (`[[fault]]`), for fault-injection
    /// runs. Default none.
    #[serde(default, rename = "fault")]
    pub faults: Vec<Fault>,
    /// A Monte-Carlo campaign over this rig (`[campaign]`, for `float campaign`; `float
    /// up` ignores it). Default none.
    #[serde(default)]
    pub campaign: Option<super::campaign::CampaignConfig>,
    /// The folder the rig file is in (set when loaded), to resolve relative paths.
    #[serde(skip)]
    pub base_dir: PathBuf,
}

impl RigConfig {
    /// Reads and validates a rig file. Errors are `file: path: message` lines.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: file.clone(),
            source,
        })?;
        Self::from_text(&text, &file, path.parent().unwrap_or(Path::new("")))
    }

    /// Reads and validates the text of a rig file named `file` (in messages) whose
    /// relative paths are relative to `base_dir`, as [`from_file`](Self::from_file).
    pub fn from_text(text: &str, file: &str, base_dir: &Path) -> Result<Self, ConfigError> {
        let file = file.to_string();
        let mut cfg: RigConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.clone(),
            msg: crate::tomlpath::describe(text, &e),
        })?;
        cfg.base_dir = base_dir.to_path_buf();
        let base = cfg.read_iceoryx2_config()?;
        if cfg.domain.is_empty() {
            cfg.domain = base.global.prefix.to_string();
        }
        let problems = cfg.validate();
        if !problems.is_empty() {
            return Err(ConfigError::Invalid { file, problems });
        }
        cfg.ipc = Domain::new(base, &cfg.domain).map_err(|e| ConfigError::Invalid {
            file,
            problems: vec![format!("domain: {e}")],
        })?;
        Ok(cfg)
    }

    /// Reads the iceoryx2 config file the rig names, or the one beside it (then recorded
    /// in `iceoryx2`), or gives the rig's own defaults.
    fn read_iceoryx2_config(&mut self) -> Result<iceoryx2::config::Config, ConfigError> {
        let path = match &self.iceoryx2 {
            Some(p) => self.resolve(p),
            None => {
                let beside = self.base_dir.join("iceoryx2.toml");
                if !beside.is_file() {
                    return Ok(rig_defaults());
                }
                beside
            }
        };
        let cfg = read_iceoryx2_file(&path)?;
        self.iceoryx2 = Some(path);
        Ok(cfg)
    }

    /// A path of the config, resolved against the rig file's folder.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }

    /// What `float up` starts: the `[[process]]` list, or the default set for the
    /// `[boundary]` source with the `[processes]` policies. Every host's: see
    /// [`RigConfig::processes_here`].
    pub fn process_list(&self) -> Vec<ProcessEntry> {
        if self.process.is_empty() {
            processes::default_list(&self.boundary, &self.processes)
        } else {
            self.process.clone()
        }
    }

    /// What `float up` starts on this host: the processes placed on [`RigConfig::host`],
    /// or, on one host, the whole list without the bridges.
    pub fn processes_here(&self) -> Vec<ProcessEntry> {
        let mut list = self.process_list();
        match &self.host {
            Some(h) => list.retain(|p| &p.host == h),
            None => list.retain(|p| p.role != Role::Bridge),
        }
        list
    }

    /// Makes this the rig as seen from `host` of `[bridge.hosts]`: its iceoryx2 domain
    /// (the host's `domain`, else the rig's) and [`RigConfig::host`].
    pub fn on_host(&mut self, host: &str) -> Result<(), String> {
        let Some(b) = &self.bridge else {
            return Err(format!(
                "host {host:?}: the rig has no [bridge] section (it runs on one host)"
            ));
        };
        let Some(h) = b.hosts.get(host) else {
            return Err(format!(
                "host {host:?} is not a host of [bridge.hosts] ({:?})",
                b.hosts.keys().collect::<Vec<_>>()
            ));
        };
        if let Some(d) = &h.domain {
            self.ipc = Domain::new(self.ipc.config().clone(), d)
                .map_err(|e| format!("bridge.hosts.{host}.domain: {e}"))?;
            self.domain = d.clone();
        }
        self.host = Some(host.to_string());
        Ok(())
    }

    /// The problems of an explicit `[[process]]` list, with the rig's other sections.
    fn validate_process_list(&self, out: &mut Vec<String>) {
        match &self.bridge {
            Some(_) if self.process.is_empty() => out.push(
                "bridge: a split rig needs a [[process]] list that places each process on a \
                 host"
                    .into(),
            ),
            Some(b) => b.validate(&self.process, &self.base_dir, out),
            None => {
                for (i, p) in self.process.iter().enumerate() {
                    if !p.host.is_empty() || p.role == Role::Bridge {
                        out.push(format!(
                            "process[{i}].{}: needs a [bridge] section (the rig runs on one host)",
                            if p.host.is_empty() { "role" } else { "host" }
                        ));
                    }
                }
            }
        }
        if self.process.is_empty() {
            return;
        }
        if self.processes != Processes::default() {
            out.push(
                "processes: the [[process]] list gives each process's policy; [processes] \
                 applies only without a list"
                    .into(),
            );
        }
        out.extend(processes::validate(&self.process));
        let runs = |bin: &str| {
            self.process
                .iter()
                .any(|p| p.role == Role::Boundary && p.command == bin)
        };
        let (source, bin) = match self.boundary {
            Boundary::Plant => ("plant", "plant"),
            Boundary::Replay { .. } => ("replay", "replay"),
            Boundary::External => return,
        };
        if !runs(bin) {
            out.push(format!(
                "process: [boundary] source = {source:?}, but no process of role \
                 \"boundary\" runs {bin:?} (for drivers of your own, source = \"external\")"
            ));
        }
    }

    /// Physics steps per control tick.
    pub fn substeps(&self) -> usize {
        (self.physics_rate_hz / self.control_rate_hz)
            .round()
            .max(1.0) as usize
    }

    /// Control period (ns).
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.control_rate_hz).round() as u64
    }

    /// Every problem, as `path: message`.
    ///
    /// Long: one range check per key of the rig file, in the file's order, so a key and
    /// its rule are found together.
    pub fn validate(&self) -> Vec<String> {
        let mut out = Vec::new();
        let pos = |v: f64, p: &str, out: &mut Vec<String>| {
            if !v.is_finite() || v <= 0.0 {
                out.push(format!("{p}: must be finite and > 0 (got {v})"));
            }
        };
        let nonneg = |v: f64, p: &str, out: &mut Vec<String>| {
            if !v.is_finite() || v < 0.0 {
                out.push(format!("{p}: must be finite and >= 0 (got {v})"));
            }
        };
        pos(self.control_rate_hz, "control_rate_hz", &mut out);
        pos(self.physics_rate_hz, "physics_rate_hz", &mut out);
        pos(self.lockstep_timeout_ms, "lockstep_timeout_ms", &mut out);
        if let Some(b) = self.recorder.max_file_bytes {
            if b < 65_536 {
                out.push(format!(
                    "recorder.max_file_bytes: must be at least 65536 (got {b}): the files' \
                     headers and first chunk need that much"
                ));
            }
        }
        if self.control_rate_hz.is_finite()
            && self.physics_rate_hz.is_finite()
            && self.control_rate_hz > 0.0
        {
            let r = self.physics_rate_hz / self.control_rate_hz;
            if r < 1.0 || (r - r.round()).abs() > 1e-9 {
                out.push(format!(
                    "physics_rate_hz: must be a whole multiple of control_rate_hz ({} / {} is not)",
                    self.physics_rate_hz, self.control_rate_hz
                ));
            }
            if self.plant.truth == TruthRate::Physics && r > MAX_PHYSICS_TRUTH_STEPS as f64 {
                out.push(format!(
                    "plant.truth: \"physics\" records at most {MAX_PHYSICS_TRUTH_STEPS} physics \
                     steps per control period (physics_rate_hz / control_rate_hz is {r}): the \
                     recorder's buffer holds {} ticks of them",
                    crate::wire::RECORDER_LAG + 4
                ));
            }
        }
        // Empty before `from_file`: the iceoryx2 file's prefix then, which iceoryx2 checks.
        let d = &self.domain;
        let bad_char = !d
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if d.len() > 32 || bad_char {
            out.push(format!(
                "domain: 1-32 characters of [A-Za-z0-9_-] (got {d:?})"
            ));
        }
        let p = &self.plant;
        nonneg(p.drag, "plant.drag", &mut out);
        for (i, t) in p.tilt_deg.iter().enumerate() {
            if !t.is_finite() || t.abs() > 1.0 {
                out.push(format!(
                    "plant.tilt_deg[{i}]: must be within +-1 degree (got {t})"
                ));
            }
        }
        pos(p.latch_tolerance, "plant.latch_tolerance", &mut out);
        pos(p.latch_angle_deg, "plant.latch_angle_deg", &mut out);
        let h = &self.hardware;
        pos(h.encoder_counts, "hardware.encoder_counts", &mut out);
        nonneg(h.valve_open_ms, "hardware.valve_open_ms", &mut out);
        nonneg(h.valve_close_ms, "hardware.valve_close_ms", &mut out);
        pos(h.prismatic_s, "hardware.prismatic_s", &mut out);
        nonneg(h.psd_noise, "hardware.psd_noise", &mut out);
        p.deviation.validate(h, &mut out);
        if p.command_timeout_periods == 0 {
            out.push("plant.command_timeout_periods: must be >= 1".into());
        }
        pos(p.servo.kp, "plant.servo.kp", &mut out);
        nonneg(p.servo.kd, "plant.servo.kd", &mut out);
        pos(p.servo.max_torque, "plant.servo.max_torque", &mut out);
        pos(p.servo.max_rate, "plant.servo.max_rate", &mut out);
        pos(p.psd.height, "plant.psd.height", &mut out);
        pos(p.psd.focal, "plant.psd.focal", &mut out);
        pos(p.psd.half_size, "plant.psd.half_size", &mut out);
        pos(p.psd.gain, "plant.psd.gain", &mut out);
        nonneg(p.psd.noise, "plant.psd.noise", &mut out);
        nonneg(p.psd.min_sum, "plant.psd.min_sum", &mut out);
        if !p.psd.k1.is_finite() || p.psd.k1.abs() > 0.5 {
            out.push(format!(
                "plant.psd.k1: must be within +-0.5 (got {})",
                p.psd.k1
            ));
        }
        let e = &self.estimator;
        pos(e.accel_noise, "estimator.accel_noise", &mut out);
        pos(e.angular_noise, "estimator.angular_noise", &mut out);
        pos(e.outlier_sigma, "estimator.outlier_sigma", &mut out);
        pos(e.max_age_ms, "estimator.max_age_ms", &mut out);
        let s = &self.supervisor;
        pos(s.wn, "supervisor.wn", &mut out);
        pos(s.zeta, "supervisor.zeta", &mut out);
        pos(s.max_sigma, "supervisor.max_sigma", &mut out);
        pos(s.max_rate_sigma, "supervisor.max_rate_sigma", &mut out);
        // The docked waits and the re-plans: bounded, so that no value keeps a step going
        // for hours or the supervisor re-planning every cycle.
        let within = |v: f64, (lo, hi): (f64, f64), p: &str, why: &str, out: &mut Vec<String>| {
            if !v.is_finite() || !(lo..=hi).contains(&v) {
                out.push(format!("{p}: must be within {lo}-{hi}{why} (got {v})"));
            }
        };
        within(
            s.replan_period_s,
            (0.05, 60.0),
            "supervisor.replan_period_s",
            " s: each re-plan takes about a millisecond of the supervisor's cycle",
            &mut out,
        );
        within(
            s.replan_until_s,
            (0.0, 60.0),
            "supervisor.replan_until_s",
            " s",
            &mut out,
        );
        within(
            s.plan_lead_s,
            (0.0, 1.0),
            "supervisor.plan_lead_s",
            " s",
            &mut out,
        );
        if s.plan_lead_s > s.replan_period_s {
            out.push(format!(
                "supervisor.plan_lead_s: must be at most supervisor.replan_period_s ({} s): \
                 each re-plan would be given up for the next before it is used (got {})",
                s.replan_period_s, s.plan_lead_s
            ));
        }
        within(
            s.dock_damping_s,
            (0.0, 5.0),
            "supervisor.dock_damping_s",
            " s: a setpoint that far off the posture is no longer damping",
            &mut out,
        );
        within(
            f64::from(s.dock_corrections),
            (0.0, 20.0),
            "supervisor.dock_corrections",
            "",
            &mut out,
        );
        pos(s.settle_degps, "supervisor.settle_degps", &mut out);
        within(
            s.settle_max_s,
            (0.0, 600.0),
            "supervisor.settle_max_s",
            " s: a docked swing that has not died out in ten minutes will not",
            &mut out,
        );
        let a = &self.actuator;
        nonneg(a.min_on_ms, "actuator.min_on_ms", &mut out);
        nonneg(a.valve_open_ms, "actuator.valve_open_ms", &mut out);
        nonneg(a.valve_close_ms, "actuator.valve_close_ms", &mut out);
        if a.watchdog_periods == 0 {
            out.push("actuator.watchdog_periods: must be >= 1".into());
        }
        if self.control_rate_hz.is_finite()
            && self.control_rate_hz > 0.0
            && a.min_on_ms * 1e-3 >= 1.0 / self.control_rate_hz
        {
            out.push(format!(
                "actuator.min_on_ms: {} ms does not fit in the control period of {:.3} ms",
                a.min_on_ms,
                1e3 / self.control_rate_hz
            ));
        }
        for (i, f) in self.faults.iter().enumerate() {
            nonneg(f.at_s, &format!("fault[{i}].at_s"), &mut out);
            pos(f.for_s, &format!("fault[{i}].for_s"), &mut out);
            if let Some(b) = f
                .bulbs
                .as_ref()
                .and_then(|v| v.iter().find(|&&b| b >= crate::wire::MAX_BULBS))
            {
                out.push(format!(
                    "fault[{i}].bulbs: bulb {b} does not exist (0..{})",
                    crate::wire::MAX_BULBS - 1
                ));
            }
            for (k, v) in f.offset_m.iter().enumerate() {
                if !v.is_finite() || v.abs() > 10.0 {
                    out.push(format!(
                        "fault[{i}].offset_m[{k}]: must be within +-10 m (got {v})"
                    ));
                }
            }
        }
        // Only these pick up mid-run after a restart (the estimator from the supervisor's
        // membership, the PSD acquisition has no state); the others would start over.
        for (name, p) in [
            ("plant", &self.processes.plant),
            ("supervisor", &self.processes.supervisor),
            ("actuator", &self.processes.actuator),
        ] {
            if p.policy == Policy::Restart {
                out.push(format!(
                    "processes.{name}.policy: \"restart\" is not supported for the {name} (it \
                     cannot resume a run); use \"stop\""
                ));
            }
        }
        let ps = &self.processes;
        for (name, p) in [
            ("plant", &ps.plant),
            ("psd", &ps.psd),
            ("estimator", &ps.estimator),
            ("supervisor", &ps.supervisor),
            ("actuator", &ps.actuator),
            ("recorder", &ps.recorder),
        ] {
            if p.policy == Policy::Ignore {
                out.push(format!(
                    "processes.{name}.policy: \"ignore\" is only for observers; the run \
                     cannot go on without the {name} (use \"stop\" or \"restart\")"
                ));
            }
        }
        self.validate_process_list(&mut out);
        let t = &self.timing;
        for (key, v) in [
            ("hybrid_spin_us", t.hybrid_spin_us),
            ("hybrid_lead_us", t.hybrid_lead_us),
        ] {
            if !v.is_finite() || !(0.0..=1e6).contains(&v) {
                out.push(format!("timing.{key}: must be within 0..1000000 (got {v})"));
            }
        }
        out.extend(t.priority_problems());
        if t.fifo_priority > 0 && t.wait == WaitMode::Hybrid {
            // sched_yield hands the CPU only to a thread of the same priority: a stage
            // polling for its input would keep its producer (below it) off a shared CPU.
            let own_cpus = t
                .placement
                .resolve(&crate::rig::sys::allowed_cpus())
                .ok()
                .flatten()
                .is_some_and(|c| (0..5).all(|i| (0..i).all(|j| c[i] != c[j])));
            if !own_cpus {
                out.push(
                    "timing.wait: \"hybrid\" under SCHED_FIFO needs a CPU of its own for every \
                     process (its polling yields only to its own priority, so a stage would \
                     keep its producer off a shared CPU); use wait = \"event\""
                        .into(),
                );
            }
        }
        if t.fifo_priority > 0 && t.wait == WaitMode::Spin {
            out.push(
                "timing.fifo_priority: a spinning process under SCHED_FIFO starves its core; \
                 use wait = \"event\" or \"hybrid\""
                    .into(),
            );
        }
        if let Err(e) = t.placement.resolve(&crate::rig::sys::allowed_cpus()) {
            out.push(format!("timing.placement: {e}"));
        }
        if let Some(c) = &self.campaign {
            out.extend(c.validate());
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_rig_file_is_valid() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rig.toml");
        let cfg = RigConfig::from_file(&p).unwrap();
        assert_eq!(cfg.substeps(), 10);
        assert!(cfg.resolve(&cfg.scenario).exists());
    }

    #[test]
    fn only_observers_may_be_ignored_when_they_die() {
        for name in [
            "plant",
            "psd",
            "estimator",
            "supervisor",
            "actuator",
            "recorder",
        ] {
            let cfg: RigConfig =
                toml::from_str(&format!("[processes]\n{name} = {{ policy = \"ignore\" }}"))
                    .unwrap();
            let want = format!("processes.{name}.policy: \"ignore\" is only for observers");
            let p = cfg.validate();
            assert!(p.iter().any(|m| m.starts_with(&want)), "{want}: {p:?}");
        }
    }

    #[test]
    fn inconsistent_rates_are_named() {
        let cfg: RigConfig =
            toml::from_str("control_rate_hz = 300.0\nphysics_rate_hz = 1000.0").unwrap();
        let p = cfg.validate();
        assert!(p.iter().any(|m| m.starts_with("physics_rate_hz")), "{p:?}");
    }

    #[test]
    fn timing_defaults_to_event_waits_and_no_pinning() {
        let cfg: RigConfig = toml::from_str("").unwrap();
        assert_eq!(cfg.timing.wait, WaitMode::Event);
        assert!(!cfg.timing.record);
        assert_eq!(cfg.timing.placement.resolve(&[0, 1]), Ok(None));
        assert_eq!(cfg.timing.cpu_of("plant"), Ok(None));
    }

    #[test]
    fn placements_resolve_in_pipeline_order() {
        let p = |s: &str| toml::from_str::<TimingConfig>(s).unwrap().placement;
        let allowed = [0, 1, 2];
        assert_eq!(
            p("placement = \"one-core\"").resolve(&allowed),
            Ok(Some([2; 5]))
        );
        assert_eq!(
            p("placement = \"spread\"").resolve(&allowed),
            Ok(Some([0, 1, 2, 0, 1]))
        );
        assert_eq!(
            p("placement = \"1, 0\"").resolve(&allowed),
            Ok(Some([1, 0, 1, 0, 1]))
        );
        assert_eq!(p("placement = [2]").resolve(&allowed), Ok(Some([2; 5])));
        let e = p("placement = [0, 7]").resolve(&allowed).unwrap_err().0;
        assert!(e.contains("CPU 7 (for psd)") && e.contains("0-2"), "{e}");
        assert!(p("placement = \"everywhere\"").resolve(&allowed).is_err());
        assert!(p("placement = []").resolve(&allowed).is_err());
    }

    #[test]
    fn bad_timing_is_named() {
        let cfg: RigConfig =
            toml::from_str("[timing]\nwait = \"spin\"\nhybrid_spin_us = -1\nplacement = [100000]")
                .unwrap();
        let p = cfg.validate();
        assert!(
            p.iter().any(|m| m.starts_with("timing.hybrid_spin_us")),
            "{p:?}"
        );
        assert!(p.iter().any(|m| m.starts_with("timing.placement")), "{p:?}");
        assert!(toml::from_str::<RigConfig>("[timing]\nwait = \"poll\"").is_err());
        assert!(toml::from_str::<RigConfig>("[timing]\npinning = 1").is_err());
    }

    #[test]
    fn fifo_priorities_rise_along_the_chain_and_an_inversion_is_refused() {
        let t = |s: &str| toml::from_str::<RigConfig>(s).unwrap();
        let on = t("[timing]\nfifo_priority = 10");
        let got: Vec<u8> = PIPELINE.iter().map(|p| on.timing.priority_of(p)).collect();
        // plant, psd, estimator, supervisor, actuator: the boundary highest.
        assert_eq!(got, vec![14, 10, 11, 12, 13]);
        assert_eq!(on.timing.priority_of("recorder"), 9);
        assert_eq!(on.timing.highest_priority(), 14);
        assert!(on.validate().is_empty(), "{:?}", on.validate());
        assert_eq!(t("").timing.priority_of("plant"), 0);
        let own = t("[timing]\nfifo_priority = 10\npriorities = { plant = 60, recorder = 2 }");
        assert_eq!(own.timing.priority_of("plant"), 60);
        assert_eq!(own.timing.priority_of("recorder"), 2);
        assert!(own.validate().is_empty(), "{:?}", own.validate());
        let p = t("[timing]\nfifo_priority = 10\npriorities = { estimator = 5 }").validate();
        assert!(
            p.iter()
                .any(|m| m.contains("inversion, the estimator (5) is below the psd (10)")),
            "{p:?}"
        );
        let p = t("[timing]\nfifo_priority = 10\npriorities = { actuator = 50 }").validate();
        assert!(
            p.iter()
                .any(|m| m.contains("the actuator (50) is above the boundary, the plant (14)")),
            "{p:?}"
        );
        let p = t("[timing]\nfifo_priority = 95").validate();
        assert!(
            p.iter().any(|m| m.starts_with("timing.fifo_priority")),
            "{p:?}"
        );
        let p = t("[timing]\nfifo_priority = 10\npriorities = { recorder = 12 }").validate();
        assert!(
            p.iter()
                .any(|m| m.contains("the recorder (12) is above the psd (10)")),
            "{p:?}"
        );
        // The recorder one below the lowest stage, whichever that is.
        let low = t("[timing]\nfifo_priority = 10\npriorities = { psd = 5 }");
        assert_eq!(low.timing.priority_of("recorder"), 4);
        let p = t("[timing]\nfifo_priority = 10\nwait = \"hybrid\"\nplacement = \"one-core\"")
            .validate();
        assert!(p.iter().any(|m| m.starts_with("timing.wait")), "{p:?}");
        let p = t("[timing]\npriorities = { viewer = 3, plant = 0 }").validate();
        for key in [
            "priorities.viewer",
            "priorities.plant",
            "without timing.fifo",
        ] {
            assert!(p.iter().any(|m| m.contains(key)), "{key}: {p:?}");
        }
    }

    #[test]
    fn bad_supervisor_keys_and_a_physics_truth_too_fine_are_named() {
        let cfg: RigConfig = toml::from_str(
            "[supervisor]\nreplan_period_s = 0.0\nreplan_until_s = -1.0\n\
             dock_damping_s = 50.0\nsettle_degps = 0.0\nsettle_max_s = 1e9\n\
             dock_corrections = 100",
        )
        .unwrap();
        let p = cfg.validate();
        for key in [
            "replan_period_s",
            "replan_until_s",
            "dock_damping_s",
            "settle_degps",
            "settle_max_s",
            "dock_corrections",
        ] {
            let field = format!("supervisor.{key}:");
            assert!(p.iter().any(|m| m.starts_with(&field)), "{key}: {p:?}");
        }
        // 1000 physics steps a tick: more than the physics-rate truth's buffer holds.
        let cfg: RigConfig = toml::from_str(
            "control_rate_hz = 10.0\nphysics_rate_hz = 10000.0\n[plant]\ntruth = \"physics\"",
        )
        .unwrap();
        let p = cfg.validate();
        assert!(p.iter().any(|m| m.starts_with("plant.truth:")), "{p:?}");
        let ok: RigConfig = toml::from_str("[plant]\ntruth = \"physics\"").unwrap();
        assert!(ok.validate().is_empty(), "{:?}", ok.validate());
        assert!(toml::from_str::<RigConfig>("[plant]\ntruth = \"always\"").is_err());
    }

    #[test]
    fn unknown_keys_are_rejected() {
        assert!(toml::from_str::<RigConfig>("[plant]\nfriction = 1").is_err());
    }
}
