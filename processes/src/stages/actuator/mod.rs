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
//!
//! # Where it is
//!
//! This file holds the [`Actuator`] with its counters and accessors, and the process's
//! cycle around it ([`ActuatorStage`]); the rest is split by concern: `params` (the
//! constructors and the checks of their parameters), `verdict` (the checks of a command
//! as it arrives and what is done with it), `watchdog` (the cycle of a tick, the
//! dead-man and the safe state), `modulation` (PWM and PWPF with the minimum on-time and
//! the carried error, and the valve-delay compensation).

use float_shared::rig::Modulation;
use float_shared::wire::{
    self, Health, HealthState, ServoCommand, Stamp, SupervisorCommand, ValveCommand, JOINTS,
    NOZZLES,
};

mod modulation;
mod params;
mod verdict;
mod watchdog;

pub use modulation::PWPF_THRESHOLD;
pub use params::ParamError;
pub use verdict::{Field, Reject, Verdict, JOINT_TOLERANCE, THRUST_TOLERANCE};
pub use watchdog::{Reason, State, RESUME_COMMANDS};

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
    /// The hardware tick of the last cycle run, if any.
    pub fn last_cycle(&self) -> Option<Stamp> {
        self.last_cycle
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

impl ActuatorOutputs {
    /// Stamps both commands as sent at `now_ns` (just before they are published).
    pub fn stamp_sent(&mut self, now_ns: u64) {
        self.servos.stamp.sent_ns = now_ns;
        self.valves.stamp.sent_ns = now_ns;
    }

    /// The actuator's health state these outputs put it in: safe (valves closed, joints
    /// held) or running.
    pub fn health_state(&self) -> HealthState {
        match self.valves.safe {
            1 => HealthState::Safe,
            _ => HealthState::Running,
        }
    }
}

/// The actuator process's cycle: its input-selection rule (how long the command of a
/// tick is awaited, when the wait is over, when to look for the next tick) around
/// [`Actuator`].
///
/// The hardware tick drives it, but the process does not wake on each encoder frame:
/// it reads them without a listener (the plant makes no system call for it) and sleeps on
/// the supervisor's commands, since the command of tick k comes after frame k. Every
/// frame it finds ([`ActuatorStage::frame_seen`]) is a tick to answer: it offers the
/// commands that come ([`ActuatorStage::offer`]) until the command of that tick is there,
/// the stream has ended, or [`ActuatorStage::command_deadline`] has passed; then
/// [`ActuatorStage::step`] gives the tick's outputs.
///
/// While commands come in time ([`ActuatorStage::expects_command`]) it sleeps on them,
/// and looks for the next frame without its command only when that command is overdue
/// ([`ActuatorStage::look_by`]: realtime, a period after the last frame was seen plus
/// the command wait; lockstep, the command wait): a frame found by that look has waited
/// for its command already, and is answered at once. After a miss, before the first
/// command and after the last, and while a command waits for its frame, it sleeps on the
/// frames instead (their listener is kept for this; while it is not waited on, iceoryx2
/// sends it nothing past the first notification), so a tick without a command is
/// answered the command wait after its frame, as when every frame woke it.
#[derive(Debug, Clone)]
pub struct ActuatorStage {
    /// The actuator.
    pub actuator: Actuator,
    wait: std::time::Duration,
    /// The control period, for the next look in realtime (none in lockstep: the pipeline
    /// sets the pace).
    period: Option<std::time::Duration>,
    /// The supervisor ended its stream (it stopped): no command is awaited until one
    /// comes again.
    ended: bool,
    /// The last tick's command came in time: the next is expected.
    live: bool,
    /// When the frame being answered (or last answered) was seen, as far as its command's
    /// deadline goes.
    seen: Option<std::time::Instant>,
    /// The newest tick awaited when a command (not an end of stream) of that tick or a
    /// later one was offered, whatever its verdict: such a command, even one rejected,
    /// ends the wait for that tick (and only for it).
    offered: Option<u64>,
    /// The tick last awaited (a lower one: the hardware's clock went back).
    awaiting: Option<u64>,
    /// A command was taken before its tick's frame was seen: the frames are waited on.
    early: bool,
    /// When the last look asked for was due.
    due: Option<std::time::Instant>,
    was_safe: bool,
}

impl ActuatorStage {
    /// The stage of `actuator` on a rig with `clock`: in lockstep the pipeline sets the
    /// pace and a command is awaited up to a quarter of the lockstep timeout; in realtime
    /// a command more than half a period after its frame was seen is late.
    pub fn new(
        actuator: Actuator,
        clock: float_shared::rig::Clock,
        lockstep_timeout_ms: f64,
    ) -> Self {
        let period = std::time::Duration::from_nanos(u64::from(actuator.period_ns()));
        let (wait, period) = match clock {
            float_shared::rig::Clock::Lockstep => (
                std::time::Duration::from_millis(lockstep_timeout_ms as u64 / 4),
                None,
            ),
            float_shared::rig::Clock::Realtime => (period / 2, Some(period)),
        };
        Self {
            actuator,
            wait,
            period,
            ended: false,
            live: false,
            seen: None,
            offered: None,
            awaiting: None,
            early: false,
            due: None,
            was_safe: true,
        }
    }

    /// How long the command of a tick is awaited after its frame was seen.
    pub fn command_wait(&self) -> std::time::Duration {
        self.wait
    }

    /// Whether the next command is expected (the last came in time, none is waiting for
    /// its frame): then the process sleeps on the commands, else on the frames.
    pub fn expects_command(&self) -> bool {
        self.live && !self.early
    }

    /// A frame (a tick to answer) was found at `now`. Found by a look that was due (its
    /// command overdue), it counts as seen a command wait before the look, so it is
    /// answered at once.
    pub fn frame_seen(&mut self, now: std::time::Instant) {
        self.seen = Some(match self.due {
            Some(due) if self.live && now >= due => due.checked_sub(self.wait).unwrap_or(now),
            _ => now,
        });
        self.due = None;
        self.early = false;
    }

    /// Until when the command of the frame being answered is awaited.
    pub fn command_deadline(&self, now: std::time::Instant) -> std::time::Instant {
        self.seen.map_or(now, |s| s + self.wait)
    }

    /// While a command is expected, when the frames are to be looked at for a tick
    /// whose command is overdue (`now`: the time of asking), kept as the look's due time;
    /// `None` when none is expected (the frames wake the process).
    pub fn look_by(&mut self, now: std::time::Instant) -> Option<std::time::Instant> {
        let due = match (self.expects_command(), self.period, self.seen) {
            // The next frame a period after the last, its command within the wait; past
            // that with no frame (the hardware stopped), no look is due any more.
            (true, Some(period), Some(seen)) => {
                Some(seen + period + self.wait).filter(|t| *t > now)
            }
            (true, None, _) => Some(now + self.wait),
            _ => None,
        };
        if due.is_none() {
            self.live = false;
        }
        self.due = due;
        due
    }

    /// Takes the commands that came while tick `tick`'s is awaited (oldest first):
    /// whether that command is there (it may have come before its frame was seen).
    pub fn offer(&mut self, commands: &[SupervisorCommand], tick: u64) -> Awaited {
        if self.awaiting.is_some_and(|a| tick < a) {
            // The hardware's clock went back: what was offered is of the old count.
            self.offered = None;
        }
        self.awaiting = Some(tick);
        for c in commands {
            self.actuator.on_command(c, tick);
            self.ended = c.end == 1;
            if !self.ended {
                self.offered = self.offered.max(Some(c.stamp.tick.min(tick)));
            }
        }
        if self.offered.is_some_and(|t| t >= tick) {
            Awaited::Command
        } else if self.ended {
            Awaited::Ended
        } else {
            Awaited::Pending
        }
    }

    /// Takes commands that came before the frame of the tick they are for (`tick`, the one
    /// after the last answered): offered for it, and the frames waited on until it shows.
    pub fn take_early(&mut self, commands: &[SupervisorCommand], tick: u64) {
        self.offer(commands, tick);
        self.early = true;
    }

    /// The wait for a tick's command ended so: while commands come in time the next is
    /// expected; after a miss, an end or before the first, the frames are polled.
    pub fn waited(&mut self, a: Awaited) {
        self.live = a == Awaited::Command;
    }

    /// What the hardware gets when the actuator stops: closed valves and held joints for
    /// the tick after the last one it served (none if it served none).
    pub fn stop_outputs(&self) -> Option<ActuatorOutputs> {
        let mut next = self.actuator.last_cycle()?;
        next.tick += 1;
        let (valves, servos) = self.actuator.safe_output(next);
        Some(ActuatorOutputs {
            servos,
            valves,
            safe_changed: None,
        })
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
    use float_shared::rig::{ActuatorConfig, Modulation};
    use float_shared::wire::{self, Stamp, SupervisorCommand};

    use super::{Actuator, Reason, Reject};

    // The helpers are shared with the tests of the other files of the module.

    pub(super) fn cfg(modulation: Modulation) -> ActuatorConfig {
        ActuatorConfig {
            modulation,
            min_on_ms: 2.0,
            watchdog_periods: 2,
            valve_open_ms: 0.0,
            valve_close_ms: 0.0,
        }
    }

    pub(super) fn act(modulation: Modulation) -> Actuator {
        Actuator::new(&cfg(modulation), 10_000_000, [1.0; 8], [[-2.0, 2.0]; 6])
    }

    pub(super) fn cmd(tick: u64, n: f64) -> SupervisorCommand {
        SupervisorCommand {
            stamp: Stamp::of_tick(tick, 10_000_000),
            nozzle_n: [n; 8],
            active: 1,
            ..SupervisorCommand::default()
        }
    }

    pub(super) fn stamp(tick: u64) -> Stamp {
        Stamp::of_tick(tick, 10_000_000)
    }

    #[test]
    fn a_command_ends_the_wait_of_its_tick_only_even_if_it_came_before_its_frame() {
        use super::{ActuatorStage, Awaited};
        use float_shared::rig::Clock;
        let mut st = ActuatorStage::new(act(Modulation::Pwm), Clock::Realtime, 1000.0);
        // Taken while tick 5 is awaited next, before its frame was seen.
        assert_eq!(st.offer(&[cmd(5, 0.5)], 5), Awaited::Command);
        assert_eq!(
            st.offer(&[], 5),
            Awaited::Command,
            "it is still there for tick 5"
        );
        assert_eq!(st.offer(&[], 6), Awaited::Pending, "not for tick 6");
        // A command far in the future is rejected and ends only the wait it came in.
        let far = cmd(50, 0.5);
        assert_eq!(st.offer(&[far], 6), Awaited::Command);
        assert_eq!(st.offer(&[], 7), Awaited::Pending);
        // An older command does not end the wait; the end of the stream does.
        assert_eq!(st.offer(&[cmd(6, 0.5)], 7), Awaited::Pending);
        let end = SupervisorCommand {
            end: 1,
            ..cmd(7, 0.0)
        };
        assert_eq!(st.offer(&[end], 7), Awaited::Ended);
    }

    #[test]
    fn the_next_look_is_due_when_the_next_command_is_overdue_and_frames_wake_it_otherwise() {
        use super::{ActuatorStage, Awaited};
        use float_shared::rig::Clock;
        use std::time::{Duration, Instant};
        let mut st = ActuatorStage::new(act(Modulation::Pwm), Clock::Realtime, 1000.0);
        let (t0, ms) = (Instant::now(), Duration::from_millis(1));
        // Before the first command: no command expected, the frames wake it.
        assert!(!st.expects_command());
        assert_eq!(st.look_by(t0), None);
        st.frame_seen(t0);
        assert_eq!(st.command_deadline(t0), t0 + 5 * ms);
        st.waited(Awaited::Command);
        // In time: the next frame is due a period after this one, its command within the
        // wait; no look before.
        assert!(st.expects_command());
        assert_eq!(st.look_by(t0 + 2 * ms), Some(t0 + 15 * ms));
        // A frame found (by a command's wake-up) before that: its own wait.
        st.frame_seen(t0 + 11 * ms);
        assert_eq!(st.command_deadline(t0 + 11 * ms), t0 + 16 * ms);
        st.waited(Awaited::Command);
        // Found by the due look, its command overdue: answered at once.
        let due = st.look_by(t0 + 12 * ms).unwrap();
        assert_eq!(due, t0 + 26 * ms);
        st.frame_seen(due);
        assert_eq!(st.command_deadline(due), due);
        // Overdue with no frame (the hardware stopped): the frames wake it from then on.
        assert_eq!(st.look_by(t0 + 40 * ms), None);
        assert!(!st.expects_command());
        // A miss, or a command before its frame: the frames wake it.
        st.waited(Awaited::Command);
        st.waited(Awaited::Pending);
        assert!(!st.expects_command());
        st.waited(Awaited::Command);
        st.take_early(&[cmd(7, 0.5)], 7);
        assert!(!st.expects_command());
        st.frame_seen(t0 + 50 * ms);
        assert!(st.expects_command());
        // Lockstep: the pipeline sets the pace; the wait is a quarter of the timeout.
        let mut ls = ActuatorStage::new(act(Modulation::Pwm), Clock::Lockstep, 1000.0);
        assert_eq!(ls.command_wait(), 250 * ms);
        ls.waited(Awaited::Command);
        assert_eq!(ls.look_by(t0), Some(t0 + 250 * ms));
        ls.waited(Awaited::Ended);
        assert_eq!(ls.look_by(t0), None);
    }

    #[test]
    fn a_clock_that_goes_back_forgets_the_commands_of_the_old_count() {
        use super::{ActuatorStage, Awaited};
        use float_shared::rig::Clock;
        let mut st = ActuatorStage::new(act(Modulation::Pwm), Clock::Lockstep, 1000.0);
        assert_eq!(st.offer(&[cmd(100, 0.5)], 100), Awaited::Command);
        // The driver restarted, counting from 0: tick 3 has no command yet.
        assert_eq!(st.offer(&[], 3), Awaited::Pending);
        assert_eq!(st.offer(&[cmd(3, 0.5)], 3), Awaited::Command);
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
