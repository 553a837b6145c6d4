//! The actuator's logic, as a pure library (no IPC): supervisor commands in, valve
//! timings and servo commands out, once per hardware tick.
//!
//! # Inputs
//!
//! [`Actuator::on_command`] takes each [`SupervisorCommand`] as it arrives. A command is
//! **rejected** (counted, never applied, never passed on) if its `active` flag is not
//! 0 or 1, its tick lies more than `watchdog_periods` ahead of the caller's clock, or,
//! when `active = 1`, any value is non-finite or out of range: a negative thrust, a
//! thrust above the nozzle's maximum (by more than [`THRUST_TOLERANCE`], relative), a
//! joint setpoint outside its limits (by more than [`JOINT_TOLERANCE`]), a prismatic or
//! gripper flag other than 0/1. The payload of an `active = 0` command is not looked at:
//! it means "hold safe", whatever the rest says. A command whose tick is not newer than
//! the last applied one is a **duplicate** or **out of order** and is ignored; one older
//! than the caller's clock by more than `watchdog_periods` ticks is **stale** and is
//! ignored. Ticks skipped between two applied commands are counted as **gaps**.
//!
//! # The watchdog (dead-man)
//!
//! [`Actuator::cycle`] runs once per hardware tick. The latest applied command drives it
//! only while it is fresh: a command answering tick `k` drives the cycles of ticks
//! `k ..= k + watchdog_periods`, and at most `watchdog_periods` cycles may run without a
//! newly applied command. Otherwise, or when the latest command has `active = 0`, the
//! actuator is **safe**: every valve closed (`on_ns = 0`, `ValveCommand.safe = 1`), the
//! joints held (`ServoCommand.hold = 1`, rates zero), prismatic joints and grippers kept
//! as last commanded by an active command (a safe state never drops a part). It stays
//! safe until the stream **resumes**: [`RESUME_COMMANDS`] commands applied back to back
//! (consecutive ticks, active, valid, fresh, with no rejected, stale, duplicate or
//! out-of-order input between them). The actuator starts [`State::Idle`] (safe outputs,
//! no stream yet) and leaves it by the same rule. Entering safe from running resets the
//! modulators: an impulse not delivered while safe is not owed afterwards.
//!
//! # Modulation
//!
//! Each valve opens at the start of the period for its on-time, so one pulse per period,
//! of length 0 or within `[min_on, period]` (integer ns). The demand of nozzle `i` is the
//! on-time `d = min(F_i / F_max_i, 1) * period`. Both schemes carry the owed on-time `e`
//! (demanded minus delivered, ns at full thrust, rounding included) from period to period,
//! so the delivered impulse `sum(on_ns) * F_max` differs from the demanded one by
//! `e * F_max` at every period boundary:
//!
//! - **PWM** (sigma-delta): `x = e + d`; `on = x` within `[min_on, period]`, `period`
//!   above; below `min_on`, `x` is rounded to the nearer of the two levels `0` and
//!   `min_on`. Then `|e| <= min_on / 2`.
//! - **PWPF** (integral form): the first-order filter is the integrator of demand minus
//!   delivered thrust (`e` itself: the classic lag `Km / (Tm s + 1)` in the limit of large
//!   `Tm`; a leak would give a dead zone and a static duty-cycle error, and the delivered
//!   impulse would drift away from the demanded one), into a Schmitt trigger with the
//!   thresholds `+-0.75 min_on` (hysteresis `1.5 min_on`). Off, the valve fires when
//!   `x >= 0.75 min_on` and stays open until `e` is down to `-0.75 min_on` (at most the
//!   period; a pulse that fills the period continues into the next while owed on-time
//!   is left above the lower threshold and at least `min_on` of it). Fewer, longer pulses
//!   than PWM for small demands (each at least `1.5 min_on`), pulse frequency and width
//!   both growing with the demand; `-0.75 min_on <= e < 0.75 min_on`.
//!
//! `cycle` does not allocate; [`Actuator::health`] (which formats a message) does.

use std::fmt;

use float_shared::rig::{ActuatorConfig, Modulation};
use float_shared::wire::{
    self, Health, ServoCommand, Stamp, SupervisorCommand, ValveCommand, JOINTS, NOZZLES,
};

/// Commands applied back to back that end a safe (or idle) state.
pub const RESUME_COMMANDS: u32 = 2;
/// A thrust demand up to `max_thrust * (1 + THRUST_TOLERANCE)` is accepted and clamped to
/// the maximum (rounding in the allocation); above, the command is rejected.
pub const THRUST_TOLERANCE: f64 = 1e-6;
/// A joint setpoint up to this far outside its limits (rad) is accepted and clamped.
pub const JOINT_TOLERANCE: f64 = 1e-9;
/// PWPF trigger thresholds, in units of the minimum on-time: on at `+`, off at `-`.
pub const PWPF_THRESHOLD: f64 = 0.75;

/// The actuator's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// No command stream yet (or since the clock went back): outputs are safe.
    Idle,
    /// Driven by a fresh, active command.
    Running,
    /// Safe state: valves closed, joints held, until the stream resumes.
    Safe,
}

impl State {
    /// The [`Health::state`] code: idle 1 (ready), running 2, safe 3.
    pub fn health_code(self) -> u8 {
        match self {
            State::Idle => 1,
            State::Running => 2,
            State::Safe => 3,
        }
    }
}

/// Why the actuator is in its current state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    /// Running on a fresh active command.
    Running,
    /// No valid command applied yet (or since the clock went back).
    NoCommand,
    /// The latest command, for `tick`, has `active = 0`.
    Inactive {
        /// Tick of that command.
        tick: u64,
    },
    /// No valid command applied for `cycles` cycles; the last one was for `last_tick`.
    Timeout {
        /// Tick of the last applied command.
        last_tick: u64,
        /// Cycles run since it was applied.
        cycles: u64,
    },
    /// The newest command (for `tick`) is `age` ticks old: more than the watchdog allows.
    Stale {
        /// Tick the command answers.
        tick: u64,
        /// Its age in ticks.
        age: u64,
    },
    /// The hardware tick went back (a restart of the clock): every command forgotten.
    ClockBack {
        /// Tick of the previous cycle.
        from: u64,
        /// Tick of this cycle.
        to: u64,
    },
    /// Safe or idle, a fresh stream has begun: `have` of [`RESUME_COMMANDS`] commands.
    Resuming {
        /// Commands applied back to back so far.
        have: u32,
    },
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Reason::Running => write!(f, "running"),
            Reason::NoCommand => write!(f, "no valid command yet"),
            Reason::Inactive { tick } => write!(f, "command of tick {tick} has active = 0"),
            Reason::Timeout { last_tick, cycles } => write!(
                f,
                "watchdog: no valid command for {cycles} cycles (last for tick {last_tick})"
            ),
            Reason::Stale { tick, age } => {
                write!(
                    f,
                    "watchdog: command of tick {tick} is stale ({age} ticks old)"
                )
            }
            Reason::ClockBack { from, to } => {
                write!(f, "hardware tick went back from {from} to {to}")
            }
            Reason::Resuming { have } => {
                write!(f, "resuming: {have} of {RESUME_COMMANDS} fresh commands")
            }
        }
    }
}

/// A field of [`SupervisorCommand`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    /// `nozzle_n`.
    NozzleN,
    /// `q_set`.
    QSet,
    /// `qd_ff`.
    QdFf,
    /// `active`.
    Active,
    /// `prismatic`.
    Prismatic,
    /// `gripper`.
    Gripper,
}

impl Field {
    /// The field's name in the wire type.
    pub fn as_str(self) -> &'static str {
        match self {
            Field::NozzleN => "nozzle_n",
            Field::QSet => "q_set",
            Field::QdFf => "qd_ff",
            Field::Active => "active",
            Field::Prismatic => "prismatic",
            Field::Gripper => "gripper",
        }
    }
}

/// Why a command was rejected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reject {
    /// A NaN or infinite value.
    NotFinite {
        /// The field.
        field: Field,
        /// Element index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A thrust below zero (nozzles push only).
    NegativeThrust {
        /// Nozzle index.
        index: usize,
        /// The value (N).
        value: f64,
    },
    /// A thrust above the nozzle's maximum.
    ThrustAboveMax {
        /// Nozzle index.
        index: usize,
        /// The value (N).
        value: f64,
        /// The maximum (N).
        max: f64,
    },
    /// A joint setpoint outside the joint's limits.
    JointOutOfLimits {
        /// Joint index.
        index: usize,
        /// The value (rad).
        value: f64,
        /// The limits (rad).
        limits: [f64; 2],
    },
    /// A flag other than 0 or 1.
    BadFlag {
        /// The field.
        field: Field,
        /// Element index (0 for `active`).
        index: usize,
        /// The value.
        value: u8,
    },
    /// The command's tick is ahead of the clock by more than the watchdog allows.
    TickAhead {
        /// The command's tick.
        tick: u64,
        /// The caller's clock.
        now: u64,
    },
}

impl fmt::Display for Reject {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Reject::NotFinite {
                field,
                index,
                value,
            } => write!(f, "{}[{index}] = {value}: not finite", field.as_str()),
            Reject::NegativeThrust { index, value } => {
                write!(f, "nozzle_n[{index}] = {value} N: negative")
            }
            Reject::ThrustAboveMax { index, value, max } => {
                write!(
                    f,
                    "nozzle_n[{index}] = {value} N: above the maximum {max} N"
                )
            }
            Reject::JointOutOfLimits {
                index,
                value,
                limits,
            } => write!(
                f,
                "q_set[{index}] = {value} rad: outside [{}, {}]",
                limits[0], limits[1]
            ),
            Reject::BadFlag {
                field,
                index,
                value,
            } => write!(f, "{}[{index}] = {value}: not 0 or 1", field.as_str()),
            Reject::TickAhead { tick, now } => {
                write!(f, "tick {tick} is ahead of the clock ({now})")
            }
        }
    }
}

/// What [`Actuator::on_command`] did with a command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Applied: the latest command from now on.
    Applied,
    /// Rejected (counted in `rejected`), not applied.
    Rejected(Reject),
    /// Same tick as the last applied command: ignored.
    Duplicate,
    /// Older than the last applied command: ignored.
    OutOfOrder,
    /// Older than the caller's clock by more than the watchdog allows: ignored.
    Stale {
        /// Its age in ticks.
        age: u64,
    },
}

/// Counters of the actuator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Calls of `cycle`.
    pub cycles: u64,
    /// Commands applied.
    pub applied: u64,
    /// Commands rejected (invalid values).
    pub rejected: u64,
    /// Ticks missing between two applied commands.
    pub gaps: u64,
    /// Commands with the tick of the last applied one.
    pub duplicates: u64,
    /// Commands older than the last applied one.
    pub out_of_order: u64,
    /// Commands too old on arrival.
    pub stale: u64,
    /// Entries into the safe state from running (for any reason).
    pub safe_entries: u64,
    /// Of those, the watchdog's (timeout or stale data).
    pub watchdog_trips: u64,
    /// Ticks skipped between two cycles.
    pub missed_cycles: u64,
    /// Cycles called again for the same tick (answered with the same outputs).
    pub repeated_cycles: u64,
    /// Times the hardware tick went back.
    pub clock_resets: u64,
}

/// Actuator parameters that cannot work (the message names the parameter).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ParamError(pub String);

/// The actuator: validation, watchdog and valve modulation.
#[derive(Debug, Clone)]
pub struct Actuator {
    modulation: Modulation,
    period: f64,
    period_ns: u32,
    min_on: f64,
    watchdog: u64,
    max_thrust: [f64; NOZZLES],
    limits: [[f64; 2]; JOINTS],

    /// Tick of the last applied command, and whether it was active.
    cmd: Option<(u64, bool)>,
    /// Demanded on-time per period of each nozzle (ns), from the last active command.
    demand: [f64; NOZZLES],
    q_set: [f64; JOINTS],
    qd_ff: [f64; JOINTS],
    prismatic: [u8; 2],
    gripper: [u8; 2],
    /// Commands applied back to back (see [`RESUME_COMMANDS`]).
    streak: u32,
    /// Cycles run since the last command was applied.
    since_applied: u64,
    /// The newest stale arrival since the last applied command: (tick, age).
    stale_arrival: Option<(u64, u64)>,

    /// Owed on-time of each nozzle (ns): demanded minus delivered.
    owed: [f64; NOZZLES],
    /// PWPF: the pulse of each nozzle continues into the next period.
    pulsing: [bool; NOZZLES],
    /// Each valve was commanded open to the end of the last period.
    open_at_end: [bool; NOZZLES],
    /// Valve lag still owed to the current run of each valve (ns).
    lag_owed: [i64; NOZZLES],
    /// Valve opening and closing delays compensated (ns).
    open_ns: i64,
    close_ns: i64,

    state: State,
    reason: Reason,
    last_trip: Option<Reason>,
    last_reject: Option<Reject>,
    last_cycle: Option<Stamp>,
    last_out: (ValveCommand, ServoCommand),
    counters: Counters,
}

impl Actuator {
    /// A new actuator, idle (safe outputs) until a command stream begins.
    ///
    /// `period_ns` is the control period ([`float_shared::rig::RigConfig::period_ns`]),
    /// `max_thrust` the maximum of each nozzle (N; `n1..n4` thruster 1, `n5..n8`
    /// thruster 2), `joint_limits` `[min, max]` of each joint (rad, `q1A..q3B`).
    ///
    /// # Panics
    ///
    /// On parameters [`Actuator::try_new`] refuses.
    pub fn new(
        cfg: &ActuatorConfig,
        period_ns: u64,
        max_thrust: [f64; NOZZLES],
        joint_limits: [[f64; 2]; JOINTS],
    ) -> Self {
        match Self::try_new(cfg, period_ns, max_thrust, joint_limits) {
            Ok(a) => a,
            Err(e) => panic!("actuator: {e}"),
        }
    }

    /// The actuator of a facility: each nozzle's maximum thrust and each joint's limits
    /// from the model, or why the parameters are unusable.
    pub fn for_model(
        cfg: &ActuatorConfig,
        period_ns: u64,
        model: &float_shared::model::Model,
    ) -> Result<Self, ParamError> {
        let r = &model.robot;
        let mut max_thrust = [0.0; NOZZLES];
        for (i, t) in r.thrusters().iter().enumerate() {
            max_thrust[4 * i..4 * i + 4].fill(t.max_thrust);
        }
        let mut limits = [[0.0; 2]; JOINTS];
        for (a, arm) in [&r.arm_a, &r.arm_b].iter().enumerate() {
            limits[3 * a..3 * a + 3].copy_from_slice(&arm.joint_limits);
        }
        Self::try_new(cfg, period_ns, max_thrust, limits)
    }

    /// As [`Actuator::new`], or why the parameters are unusable: a period of 0 or above
    /// `u32::MAX` ns, a minimum on-time that is not finite, negative or not shorter than
    /// the period, `watchdog_periods = 0`, a maximum thrust that is not finite and > 0,
    /// joint limits that are not finite or reversed.
    pub fn try_new(
        cfg: &ActuatorConfig,
        period_ns: u64,
        max_thrust: [f64; NOZZLES],
        joint_limits: [[f64; 2]; JOINTS],
    ) -> Result<Self, ParamError> {
        if period_ns == 0 || period_ns > u32::MAX as u64 {
            return Err(ParamError(format!(
                "period_ns: must be within 1..={} (got {period_ns})",
                u32::MAX
            )));
        }
        let min_on = (cfg.min_on_ms * 1e6).round();
        if !min_on.is_finite() || min_on < 0.0 || min_on >= period_ns as f64 {
            return Err(ParamError(format!(
                "min_on_ms: must be finite, >= 0 and shorter than the period of {} ms (got {})",
                period_ns as f64 * 1e-6,
                cfg.min_on_ms
            )));
        }
        if cfg.watchdog_periods == 0 {
            return Err(ParamError("watchdog_periods: must be >= 1".into()));
        }
        for (i, m) in max_thrust.iter().enumerate() {
            if !m.is_finite() || *m <= 0.0 {
                return Err(ParamError(format!(
                    "max_thrust[{i}]: must be finite and > 0 (got {m})"
                )));
            }
        }
        for (i, [lo, hi]) in joint_limits.iter().enumerate() {
            if !lo.is_finite() || !hi.is_finite() || lo > hi {
                return Err(ParamError(format!(
                    "joint_limits[{i}]: must be finite with min <= max (got [{lo}, {hi}])"
                )));
            }
        }
        let q0 = joint_limits.map(|[lo, hi]| 0.0f64.clamp(lo, hi));
        let servo = ServoCommand {
            q_set: q0,
            hold: 1,
            ..ServoCommand::default()
        };
        let valves = ValveCommand {
            period_ns: period_ns as u32,
            safe: 1,
            ..ValveCommand::default()
        };
        Ok(Self {
            modulation: cfg.modulation,
            period: period_ns as f64,
            period_ns: period_ns as u32,
            min_on,
            watchdog: cfg.watchdog_periods as u64,
            max_thrust,
            limits: joint_limits,
            cmd: None,
            demand: [0.0; NOZZLES],
            q_set: q0,
            qd_ff: [0.0; JOINTS],
            prismatic: [0; 2],
            gripper: [0; 2],
            streak: 0,
            since_applied: 0,
            stale_arrival: None,
            owed: [0.0; NOZZLES],
            pulsing: [false; NOZZLES],
            open_at_end: [false; NOZZLES],
            lag_owed: [0; NOZZLES],
            open_ns: (cfg.valve_open_ms * 1e6).round() as i64,
            close_ns: (cfg.valve_close_ms * 1e6).round() as i64,
            state: State::Idle,
            reason: Reason::NoCommand,
            last_trip: None,
            last_reject: None,
            last_cycle: None,
            last_out: (valves, servo),
            counters: Counters::default(),
        })
    }

    /// Checks a command's values (not its tick). `Ok` for an `active = 0` command with a
    /// valid `active` flag, whatever its payload.
    pub fn validate(&self, cmd: &SupervisorCommand) -> Result<(), Reject> {
        let flag = |field: Field, index: usize, value: u8| {
            if value > 1 {
                Err(Reject::BadFlag {
                    field,
                    index,
                    value,
                })
            } else {
                Ok(())
            }
        };
        flag(Field::Active, 0, cmd.active)?;
        if cmd.active == 0 {
            return Ok(());
        }
        for (index, (&value, &max)) in cmd.nozzle_n.iter().zip(&self.max_thrust).enumerate() {
            if !value.is_finite() {
                return Err(Reject::NotFinite {
                    field: Field::NozzleN,
                    index,
                    value,
                });
            }
            if value < 0.0 {
                return Err(Reject::NegativeThrust { index, value });
            }
            if value > max * (1.0 + THRUST_TOLERANCE) {
                return Err(Reject::ThrustAboveMax { index, value, max });
            }
        }
        for (index, (&value, &limits)) in cmd.q_set.iter().zip(&self.limits).enumerate() {
            if !value.is_finite() {
                return Err(Reject::NotFinite {
                    field: Field::QSet,
                    index,
                    value,
                });
            }
            if value < limits[0] - JOINT_TOLERANCE || value > limits[1] + JOINT_TOLERANCE {
                return Err(Reject::JointOutOfLimits {
                    index,
                    value,
                    limits,
                });
            }
        }
        for (index, &value) in cmd.qd_ff.iter().enumerate() {
            if !value.is_finite() {
                return Err(Reject::NotFinite {
                    field: Field::QdFf,
                    index,
                    value,
                });
            }
        }
        for (index, &value) in cmd.prismatic.iter().enumerate() {
            flag(Field::Prismatic, index, value)?;
        }
        for (index, &value) in cmd.gripper.iter().enumerate() {
            flag(Field::Gripper, index, value)?;
        }
        Ok(())
    }

    /// Takes a command as it arrives; `now_tick` is the newest hardware tick the caller
    /// knows. See the module documentation for what is applied, rejected or ignored.
    pub fn on_command(&mut self, cmd: &SupervisorCommand, now_tick: u64) -> Verdict {
        let tick = cmd.stamp.tick;
        if cmd.end == 1 {
            // The end of the stream (the supervisor stops): a request to hold, honoured
            // whatever its stamp; the next cycle is safe.
            let last = self.cmd.map_or(tick, |(t, _)| t.max(tick));
            self.cmd = Some((last, false));
            self.streak = 0;
            self.since_applied = 0;
            return Verdict::Applied;
        }
        let verdict = self.judge(cmd, now_tick);
        match verdict {
            Verdict::Applied => {}
            Verdict::Rejected(r) => {
                self.counters.rejected += 1;
                self.last_reject = Some(r);
                self.streak = 0;
                return verdict;
            }
            Verdict::Duplicate => {
                self.counters.duplicates += 1;
                self.streak = 0;
                return verdict;
            }
            Verdict::OutOfOrder => {
                self.counters.out_of_order += 1;
                self.streak = 0;
                return verdict;
            }
            Verdict::Stale { age } => {
                self.counters.stale += 1;
                self.stale_arrival = Some((tick, age));
                self.streak = 0;
                return verdict;
            }
        }
        let active = cmd.active == 1;
        let follows = match self.cmd {
            Some((last, _)) => {
                if tick > last + 1 {
                    self.counters.gaps += tick - last - 1;
                }
                tick == last + 1
            }
            None => false,
        };
        self.streak = match (active, follows) {
            (false, _) => 0,
            (true, true) if self.streak > 0 => self.streak.saturating_add(1),
            (true, _) => 1,
        };
        if active {
            for i in 0..NOZZLES {
                self.demand[i] = (cmd.nozzle_n[i] / self.max_thrust[i]).min(1.0) * self.period;
            }
            for j in 0..JOINTS {
                self.q_set[j] = cmd.q_set[j].clamp(self.limits[j][0], self.limits[j][1]);
            }
            self.qd_ff = cmd.qd_ff;
            self.prismatic = cmd.prismatic;
            self.gripper = cmd.gripper;
        }
        self.cmd = Some((tick, active));
        self.since_applied = 0;
        self.stale_arrival = None;
        self.counters.applied += 1;
        verdict
    }

    fn judge(&self, cmd: &SupervisorCommand, now_tick: u64) -> Verdict {
        let tick = cmd.stamp.tick;
        if let Err(r) = self.validate(cmd) {
            return Verdict::Rejected(r);
        }
        if tick > now_tick.saturating_add(self.watchdog) {
            return Verdict::Rejected(Reject::TickAhead {
                tick,
                now: now_tick,
            });
        }
        if let Some((last, _)) = self.cmd {
            if tick == last {
                return Verdict::Duplicate;
            }
            if tick < last {
                return Verdict::OutOfOrder;
            }
        }
        let age = now_tick.saturating_sub(tick);
        if age > self.watchdog {
            return Verdict::Stale { age };
        }
        Verdict::Applied
    }

    /// Runs one period: the actuation for hardware tick `tick`. Allocation-free.
    ///
    /// The outputs carry `tick`'s `tick` and `tick_ns`; `sent_ns` is 0, for the caller to
    /// set when it publishes. A second call for the same tick returns the same outputs
    /// (counted in `repeated_cycles`); a tick lower than the previous one is a restart of
    /// the clock: every command is forgotten and the actuator is safe until a new stream.
    pub fn cycle(&mut self, tick: Stamp) -> (ValveCommand, ServoCommand) {
        self.counters.cycles += 1;
        let mut clock_back = None;
        if let Some(prev) = self.last_cycle {
            if tick.tick == prev.tick {
                self.counters.repeated_cycles += 1;
                return self.last_out;
            }
            if tick.tick < prev.tick {
                self.counters.clock_resets += 1;
                self.cmd = None;
                self.streak = 0;
                self.stale_arrival = None;
                clock_back = Some(Reason::ClockBack {
                    from: prev.tick,
                    to: tick.tick,
                });
            } else if tick.tick > prev.tick + 1 {
                self.counters.missed_cycles += tick.tick - prev.tick - 1;
            }
        }
        self.last_cycle = Some(tick);
        let since = self.since_applied;
        self.since_applied = since.saturating_add(1);

        match clock_back.or_else(|| self.blocker(tick.tick, since)) {
            Some(r) => {
                if self.state == State::Running {
                    self.trip(r);
                } else {
                    self.reason = r;
                    self.streak = 0;
                }
            }
            None => {
                if self.state != State::Running {
                    if self.streak >= RESUME_COMMANDS {
                        self.state = State::Running;
                        self.reason = Reason::Running;
                        self.reset_modulators();
                    } else {
                        self.reason = Reason::Resuming { have: self.streak };
                    }
                }
            }
        }

        let stamp = Stamp {
            tick: tick.tick,
            tick_ns: tick.tick_ns,
            sent_ns: 0,
        };
        let (mut valves, mut servo) = self.safe_output(stamp);
        if self.state == State::Running {
            self.modulate(&mut valves.on_ns);
            self.compensate(&mut valves.on_ns);
            valves.safe = 0;
            servo.qd_ff = self.qd_ff;
            servo.hold = 0;
        }
        self.last_out = (valves, servo);
        (valves, servo)
    }

    /// The safe outputs for `stamp`: every valve closed, the joints held where they are
    /// commanded, the prismatic joints and grippers as they are.
    pub fn safe_output(&self, stamp: Stamp) -> (ValveCommand, ServoCommand) {
        let valves = ValveCommand {
            stamp,
            on_ns: [0; NOZZLES],
            period_ns: self.period_ns,
            safe: 1,
            _pad: [0; 3],
        };
        let servo = ServoCommand {
            stamp,
            q_set: self.q_set,
            qd_ff: [0.0; JOINTS],
            hold: 1,
            prismatic: self.prismatic,
            gripper: self.gripper,
            _pad: [0; 3],
        };
        (valves, servo)
    }

    /// The hardware tick of the last cycle run, if any.
    pub fn last_cycle(&self) -> Option<Stamp> {
        self.last_cycle
    }

    /// Why the latest command cannot drive this cycle, if it cannot.
    fn blocker(&self, now: u64, since: u64) -> Option<Reason> {
        let Some((tick, active)) = self.cmd else {
            return Some(Reason::NoCommand);
        };
        if !active {
            return Some(Reason::Inactive { tick });
        }
        if since > self.watchdog {
            return Some(match self.stale_arrival {
                Some((tick, age)) => Reason::Stale { tick, age },
                None => Reason::Timeout {
                    last_tick: tick,
                    cycles: since,
                },
            });
        }
        let age = now.saturating_sub(tick);
        if age > self.watchdog {
            return Some(Reason::Stale { tick, age });
        }
        None
    }

    fn trip(&mut self, r: Reason) {
        self.state = State::Safe;
        self.reason = r;
        self.last_trip = Some(r);
        self.streak = 0;
        self.counters.safe_entries += 1;
        if matches!(r, Reason::Timeout { .. } | Reason::Stale { .. }) {
            self.counters.watchdog_trips += 1;
        }
        self.reset_modulators();
    }

    fn reset_modulators(&mut self) {
        self.owed = [0.0; NOZZLES];
        self.pulsing = [false; NOZZLES];
        self.open_at_end = [false; NOZZLES];
        self.lag_owed = [0; NOZZLES];
    }

    /// Turns the modulated (delivered) on-times into commanded ones for valves with an
    /// opening delay `open` and a closing delay `close`. A run of open periods (a valve
    /// open across a period boundary is not closed in between) delivers its commanded
    /// length plus `close - open`, so each run is lengthened by `open - close`: at its
    /// start, or, when the run fills the period, at its end (carried in `lag_owed`).
    fn compensate(&mut self, on_ns: &mut [u32; NOZZLES]) {
        let p = self.period_ns as i64;
        let lag = self.open_ns - self.close_ns;
        if lag == 0 {
            return;
        }
        for (k, slot) in on_ns.iter_mut().enumerate() {
            let on = *slot as i64;
            let mut cmd = if on == 0 {
                // The run (if any) ends at the period start: extend it by what it is owed.
                if self.open_at_end[k] {
                    self.lag_owed[k]
                } else {
                    0
                }
            } else if self.open_at_end[k] {
                on + self.lag_owed[k]
            } else {
                on + lag
            };
            self.lag_owed[k] = (cmd - p).max(0);
            if on == 0 && !self.open_at_end[k] {
                self.lag_owed[k] = 0;
            }
            cmd = cmd.clamp(0, p);
            *slot = cmd as u32;
            self.open_at_end[k] = cmd >= p;
        }
    }

    /// The on-times of this period from the demands, carrying the owed on-time.
    #[inline]
    fn modulate(&mut self, on_ns: &mut [u32; NOZZLES]) {
        let p = self.period;
        let m = self.min_on;
        let nozzles = on_ns.iter_mut().zip(&mut self.owed).zip(&self.demand);
        match self.modulation {
            Modulation::Pwm => {
                for ((on, owed), &d) in nozzles {
                    let x = *owed + d;
                    let u = if x >= m {
                        x.min(p)
                    } else if x >= 0.5 * m && m > 0.0 {
                        m
                    } else {
                        0.0
                    };
                    let u = u.round();
                    *owed = x - u;
                    *on = u as u32;
                }
            }
            Modulation::Pwpf => {
                let u_on = PWPF_THRESHOLD * m;
                let u_off = -PWPF_THRESHOLD * m;
                for (((on, owed), &d), pulsing) in nozzles.zip(&mut self.pulsing) {
                    let x = *owed + d;
                    let want = x - u_off;
                    let fire = if *pulsing { want >= m } else { x >= u_on };
                    let u = if fire {
                        want.min(p).max(m).round()
                    } else {
                        0.0
                    };
                    *owed = x - u;
                    *pulsing = u >= p && *owed > u_off;
                    *on = u as u32;
                }
            }
        }
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// Why the actuator is in its current state (for safe and idle: what keeps it there).
    pub fn reason(&self) -> Reason {
        self.reason
    }

    /// The reason of the last entry into the safe state, if any.
    pub fn last_trip(&self) -> Option<Reason> {
        self.last_trip
    }

    /// Why the last rejected command was rejected, if any.
    pub fn last_reject(&self) -> Option<Reject> {
        self.last_reject
    }

    /// The counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Entries into the safe state from running.
    pub fn safe_entries(&self) -> u64 {
        self.counters.safe_entries
    }

    /// The owed on-time of each nozzle (ns at full thrust): demanded minus delivered
    /// since the modulators were last reset (entering or leaving the safe state).
    pub fn owed_ns(&self) -> [f64; NOZZLES] {
        self.owed
    }

    /// The minimum on-time (ns).
    pub fn min_on_ns(&self) -> u32 {
        self.min_on as u32
    }

    /// The control period (ns).
    pub fn period_ns(&self) -> u32 {
        self.period_ns
    }

    /// Tick of the last applied command.
    pub fn last_command_tick(&self) -> Option<u64> {
        self.cmd.map(|(t, _)| t)
    }

    /// One line: state, reason, last trip.
    pub fn status_line(&self) -> String {
        let state = match self.state {
            State::Idle => "idle",
            State::Running => "running",
            State::Safe => "safe",
        };
        let mut s = if self.state == State::Running {
            state.to_string()
        } else {
            format!("{state}: {}", self.reason)
        };
        if let Some(t) = self.last_trip {
            if self.state == State::Running || Some(self.reason) != self.last_trip {
                s.push_str(&format!("; last trip: {t}"));
            }
        }
        s
    }

    /// The counters as a [`Health`] sample (`stale` counts stale, duplicate and
    /// out-of-order commands; `missed_deadlines` and `compute_ns` are the caller's).
    pub fn health(&self) -> Health {
        let c = &self.counters;
        let mut h = Health {
            stamp: self.last_cycle.unwrap_or_default(),
            cycles: c.cycles,
            gaps: c.gaps,
            stale: c.stale + c.duplicates + c.out_of_order,
            rejected: c.rejected,
            state: self.state.health_code(),
            ..Health::default()
        };
        wire::set_msg(&mut h.msg, &self.status_line());
        h
    }
}

/// How an actuator cycle's wait for its command stands ([`ActuatorStage::offer`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Awaited {
    /// The command of the tick (or a later one) came.
    Command,
    /// The supervisor ended its stream: there is nothing to wait for.
    Ended,
    /// Still waiting.
    Pending,
}

/// What one actuator cycle produced, to be published in this order: the servo command,
/// then the valve command (the hardware applies the tick once both came).
#[derive(Debug, Clone)]
pub struct ActuatorOutputs {
    /// Servo, prismatic and gripper commands for the tick.
    pub servos: ServoCommand,
    /// Valve timings for the tick.
    pub valves: ValveCommand,
    /// The actuator entered or left its safe state in this cycle: its status line.
    pub safe_changed: Option<String>,
}

/// The actuator process's cycle: its input-selection rule (how long the command of a
/// tick is awaited, when the wait is over) around [`Actuator`].
///
/// The hardware tick drives it: for each encoder frame (tick k) the process offers the
/// supervisor commands that come ([`ActuatorStage::offer`]) until the command of tick k
/// is there, the stream has ended, or [`ActuatorStage::command_wait`] has passed; then
/// [`ActuatorStage::step`] gives the tick's outputs.
#[derive(Debug, Clone)]
pub struct ActuatorStage {
    /// The actuator.
    pub actuator: Actuator,
    wait: std::time::Duration,
    /// The supervisor ended its stream (it stopped): no command is awaited until one
    /// comes again.
    ended: bool,
    was_safe: bool,
}

impl ActuatorStage {
    /// The stage of `actuator` on a rig with `clock`: in lockstep the pipeline sets the
    /// pace and a command is awaited up to a quarter of the lockstep timeout; in realtime
    /// a command later than half a period is late.
    pub fn new(
        actuator: Actuator,
        clock: float_shared::rig::Clock,
        lockstep_timeout_ms: f64,
    ) -> Self {
        let wait = match clock {
            float_shared::rig::Clock::Lockstep => {
                std::time::Duration::from_millis(lockstep_timeout_ms as u64 / 4)
            }
            float_shared::rig::Clock::Realtime => {
                std::time::Duration::from_nanos(u64::from(actuator.period_ns()) / 2)
            }
        };
        Self {
            actuator,
            wait,
            ended: false,
            was_safe: true,
        }
    }

    /// How long the command of a tick is awaited.
    pub fn command_wait(&self) -> std::time::Duration {
        self.wait
    }

    /// Takes the commands that came while tick `tick`'s is awaited (oldest first).
    pub fn offer(&mut self, commands: &[SupervisorCommand], tick: u64) -> Awaited {
        let mut got = false;
        for c in commands {
            self.actuator.on_command(c, tick);
            self.ended = c.end == 1;
            got |= c.stamp.tick >= tick && !self.ended;
        }
        if got {
            Awaited::Command
        } else if self.ended {
            Awaited::Ended
        } else {
            Awaited::Pending
        }
    }

    /// The outputs for hardware tick `tick` ([`Actuator::cycle`]).
    pub fn step(&mut self, tick: Stamp) -> ActuatorOutputs {
        let (valves, servos) = self.actuator.cycle(tick);
        let safe = valves.safe == 1;
        let safe_changed = (safe != self.was_safe).then(|| self.actuator.status_line());
        self.was_safe = safe;
        ActuatorOutputs {
            servos,
            valves,
            safe_changed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(modulation: Modulation) -> ActuatorConfig {
        ActuatorConfig {
            modulation,
            min_on_ms: 2.0,
            watchdog_periods: 2,
            valve_open_ms: 0.0,
            valve_close_ms: 0.0,
        }
    }

    fn act(modulation: Modulation) -> Actuator {
        Actuator::new(&cfg(modulation), 10_000_000, [1.0; 8], [[-2.0, 2.0]; 6])
    }

    fn cmd(tick: u64, n: f64) -> SupervisorCommand {
        SupervisorCommand {
            stamp: Stamp {
                tick,
                tick_ns: tick * 10_000_000,
                sent_ns: 0,
            },
            nozzle_n: [n; 8],
            active: 1,
            ..SupervisorCommand::default()
        }
    }

    fn stamp(tick: u64) -> Stamp {
        Stamp {
            tick,
            tick_ns: tick * 10_000_000,
            sent_ns: 0,
        }
    }

    #[test]
    fn bad_parameters_are_refused() {
        let ok = cfg(Modulation::Pwm);
        assert!(Actuator::try_new(&ok, 0, [1.0; 8], [[-1.0, 1.0]; 6]).is_err());
        assert!(Actuator::try_new(&ok, 1 << 33, [1.0; 8], [[-1.0, 1.0]; 6]).is_err());
        assert!(Actuator::try_new(&ok, 2_000_000, [1.0; 8], [[-1.0, 1.0]; 6]).is_err());
        let mut m = [1.0; 8];
        m[5] = 0.0;
        assert!(Actuator::try_new(&ok, 10_000_000, m, [[-1.0, 1.0]; 6]).is_err());
        let mut l = [[-1.0, 1.0]; 6];
        l[2] = [1.0, -1.0];
        assert!(Actuator::try_new(&ok, 10_000_000, [1.0; 8], l).is_err());
        let mut w = ok.clone();
        w.watchdog_periods = 0;
        assert!(Actuator::try_new(&w, 10_000_000, [1.0; 8], [[-1.0, 1.0]; 6]).is_err());
        assert!(Actuator::try_new(&ok, 10_000_000, [1.0; 8], [[-1.0, 1.0]; 6]).is_ok());
    }

    #[test]
    fn pwm_levels_below_min_on_round_to_the_nearer_level() {
        let mut a = act(Modulation::Pwm);
        // 0.09 N of 1 N over 10 ms: 0.9 ms demanded, below half of min_on (1 ms): dropped.
        a.demand = [0.9e6; 8];
        let mut on = [0; 8];
        a.modulate(&mut on);
        assert_eq!(on, [0; 8]);
        assert_eq!(a.owed[0], 0.9e6);
        // Next period: 1.8 ms owed: raised to 2 ms, 0.2 ms over-delivered.
        a.modulate(&mut on);
        assert_eq!(on, [2_000_000; 8]);
        assert!((a.owed[0] + 0.2e6).abs() < 1e-6);
        // Full demand: the 0.2 ms over-delivered is taken back, then the whole period.
        a.demand = [1e7; 8];
        a.modulate(&mut on);
        assert_eq!(on, [9_800_000; 8]);
        a.modulate(&mut on);
        assert_eq!(on, [10_000_000; 8]);
        assert_eq!(a.owed[0], 0.0);
    }

    #[test]
    fn pwpf_fires_at_the_upper_threshold_and_empties_to_the_lower() {
        let mut a = act(Modulation::Pwpf);
        a.demand = [1.0e6; 8];
        let mut on = [0; 8];
        a.modulate(&mut on); // owed 1.0 ms < 1.5 ms: off
        assert_eq!(on[0], 0);
        a.modulate(&mut on); // owed 2.0 ms >= 1.5 ms: pulse down to -1.5 ms: 3.5 ms
        assert_eq!(on[0], 3_500_000);
        assert!((a.owed[0] + 1.5e6).abs() < 1e-6);
        assert!(!a.pulsing[0]);
    }

    #[test]
    fn pwpf_pulse_spans_periods_when_saturated() {
        let mut a = act(Modulation::Pwpf);
        a.owed = [12e6; 8];
        a.demand = [0.0; 8];
        let mut on = [0; 8];
        a.modulate(&mut on);
        assert_eq!(on[0], 10_000_000);
        assert!(a.pulsing[0]);
        // 2 ms owed, 3.5 ms to the lower threshold: continues for 3.5 ms.
        a.modulate(&mut on);
        assert_eq!(on[0], 3_500_000);
        assert!(!a.pulsing[0]);
    }

    #[test]
    fn active_zero_is_honoured_whatever_the_payload() {
        let mut a = act(Modulation::Pwm);
        for t in 0..3 {
            assert_eq!(a.on_command(&cmd(t, 0.5), t), Verdict::Applied);
            a.cycle(stamp(t));
        }
        assert_eq!(a.state(), State::Running);
        let mut c = cmd(3, f64::NAN);
        c.active = 0;
        assert_eq!(a.on_command(&c, 3), Verdict::Applied);
        let (v, s) = a.cycle(stamp(3));
        assert_eq!(a.state(), State::Safe);
        assert_eq!(a.reason(), Reason::Inactive { tick: 3 });
        assert_eq!((v.safe, v.on_ns, s.hold), (1, [0; 8], 1));
        assert_eq!(a.counters().rejected, 0);
    }

    #[test]
    fn reasons_and_rejects_read_well() {
        let r = Reason::Timeout {
            last_tick: 10,
            cycles: 3,
        };
        assert_eq!(
            r.to_string(),
            "watchdog: no valid command for 3 cycles (last for tick 10)"
        );
        let j = Reject::JointOutOfLimits {
            index: 4,
            value: 2.5,
            limits: [-2.0, 2.0],
        };
        assert_eq!(j.to_string(), "q_set[4] = 2.5 rad: outside [-2, 2]");
        let a = act(Modulation::Pwm);
        let h = a.health();
        assert_eq!(h.state, 1);
        assert_eq!(wire::msg(&h.msg), "idle: no valid command yet");
    }
}
