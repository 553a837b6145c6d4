//! The cycle of a hardware tick ([`Actuator::cycle`]) and its dead-man: when the latest
//! command may drive the tick, the safe state ([`State`], [`Reason`]) and the resume
//! after it.

use std::fmt;

use float_shared::wire::{ServoCommand, Stamp, ValveCommand, JOINTS, NOZZLES};

use super::Actuator;

/// Commands applied back to back that end a safe (or idle) state.
pub const RESUME_COMMANDS: u32 = 2;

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
    /// The [`Health::state`](float_shared::wire::Health::state) code: idle 1 (ready), running 2, safe 3.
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

impl Actuator {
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
}
