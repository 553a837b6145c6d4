//! The hardware side of the boundary, as pure logic (no IPC): the tick clock of whatever
//! serves the boundary (the plant, the replay source, a driver), which actuation it
//! applies for a tick, and the driver's own dead-man.
//!
//! The tick contract: tick `k`'s frames go out (encoders, then PSD), the rig answers with
//! the servo and valve commands stamped with tick `k`, and the hardware applies them over
//! the interval from tick `k` to `k + 1`. In `lockstep` tick `k + 1` waits for that answer
//! (or [`TickClock`]'s timeout); in `realtime` it is due on the monotonic clock whatever
//! the rig does, and the newest command that came is applied as long as it is at most
//! `command_timeout_periods - 1` ticks old. Past that (or without any, or in lockstep on a
//! timeout) the dead-man closes every valve and holds the joints.

use std::time::{Duration, Instant};

use crate::rig::config::Clock;
use crate::wire::{ServoCommand, ValveCommand};

/// The boundary's clock.
#[derive(Debug, Clone)]
pub struct TickClock {
    clock: Clock,
    period: Duration,
    lockstep_timeout: Duration,
    start: Instant,
    start_ns: u64,
}

impl TickClock {
    /// A clock started now (`now_ns`: the monotonic time now, for the tick stamps).
    pub fn new(clock: Clock, period_ns: u64, lockstep_timeout_ms: f64, now_ns: u64) -> Self {
        Self {
            clock,
            period: Duration::from_nanos(period_ns),
            lockstep_timeout: Duration::from_secs_f64(lockstep_timeout_ms * 1e-3),
            start: Instant::now(),
            start_ns: now_ns,
        }
    }

    /// The clock mode.
    pub fn mode(&self) -> Clock {
        self.clock
    }

    /// When tick `tick` is due (realtime); `None` in lockstep (at once).
    pub fn due(&self, tick: u64) -> Option<Instant> {
        match self.clock {
            Clock::Lockstep => None,
            Clock::Realtime => Some(self.start + self.period * tick as u32),
        }
    }

    /// When tick `tick` is due on the monotonic clock (ns); 0 in lockstep.
    pub fn due_ns(&self, tick: u64) -> u64 {
        match self.clock {
            Clock::Lockstep => 0,
            Clock::Realtime => self.start_ns + self.period.as_nanos() as u64 * tick,
        }
    }

    /// The tick's time stamp: simulated time `sim_s` in lockstep, the monotonic time
    /// since the start (`now_ns`) in realtime.
    pub fn tick_ns(&self, sim_s: f64, now_ns: u64) -> u64 {
        match self.clock {
            Clock::Lockstep => (sim_s * 1e9).round() as u64,
            Clock::Realtime => now_ns - self.start_ns,
        }
    }

    /// Until when the actuation of `tick` is awaited: the lockstep timeout from now, or
    /// in realtime a tenth of a period before the next tick is due (the physics of the
    /// tick fits in the rest), so the hardware keeps its rate whatever the rig does.
    pub fn actuation_deadline(&self, tick: u64, now: Instant) -> Instant {
        match self.clock {
            Clock::Lockstep => now + self.lockstep_timeout,
            Clock::Realtime => {
                let next = self.start + self.period * (tick as u32 + 1);
                next.checked_sub(self.period / 10).unwrap_or(next).max(now)
            }
        }
    }
}

/// What the hardware applies over one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Applied {
    /// The valve timings (all closed and `safe = 1` when the dead-man acted).
    pub valves: ValveCommand,
    /// The servo command (`hold = 1` when the dead-man acted).
    pub servos: ServoCommand,
    /// Both commands of this tick came in time.
    pub fresh: bool,
    /// The dead-man acted: valves closed, joints held.
    pub dead: bool,
}

/// Picks the actuation of a tick among the commands that come, and applies the
/// driver's dead-man (module docs).
#[derive(Debug, Clone)]
pub struct ActuationLatch {
    clock: Clock,
    timeout_periods: u32,
    tick: u64,
    valves: ValveCommand,
    servos: ServoCommand,
    got_valves: bool,
    got_servos: bool,
}

impl ActuationLatch {
    /// A latch for `clock` whose realtime dead-man acts after `timeout_periods` ticks
    /// without a command; it starts with closed valves and held joints.
    pub fn new(clock: Clock, timeout_periods: u32) -> Self {
        Self {
            clock,
            timeout_periods,
            tick: 0,
            valves: ValveCommand::default(),
            servos: ServoCommand {
                hold: 1,
                ..ServoCommand::default()
            },
            got_valves: false,
            got_servos: false,
        }
    }

    /// Starts awaiting the actuation of `tick` (the last applied commands are kept).
    pub fn begin(&mut self, tick: u64) {
        self.tick = tick;
        self.got_valves = false;
        self.got_servos = false;
    }

    /// Offers a valve command; true if it is the one of this tick. In realtime an older
    /// one is kept too, as the newest that came (it is applied if nothing newer comes and
    /// it is recent enough).
    pub fn offer_valves(&mut self, v: &ValveCommand) -> bool {
        if v.stamp.tick == self.tick {
            self.valves = *v;
            self.got_valves = true;
            true
        } else {
            if self.clock == Clock::Realtime && v.stamp.tick < self.tick {
                self.valves = *v;
            }
            false
        }
    }

    /// Offers a servo command; true if it is the one of this tick (older ones as
    /// [`ActuationLatch::offer_valves`]).
    pub fn offer_servos(&mut self, s: &ServoCommand) -> bool {
        if s.stamp.tick == self.tick {
            self.servos = *s;
            self.got_servos = true;
            true
        } else {
            if self.clock == Clock::Realtime && s.stamp.tick < self.tick {
                self.servos = *s;
            }
            false
        }
    }

    /// Both commands of this tick came.
    pub fn complete(&self) -> bool {
        self.got_valves && self.got_servos
    }

    /// The valve command of this tick, if it came.
    pub fn valves_of_tick(&self) -> Option<ValveCommand> {
        self.got_valves.then_some(self.valves)
    }

    /// The servo command of this tick, if it came.
    pub fn servos_of_tick(&self) -> Option<ServoCommand> {
        self.got_servos.then_some(self.servos)
    }

    /// What is applied over this tick, the dead-man included: in lockstep a missing
    /// actuation, in realtime one older than the timeout (or none at tick 0), closes
    /// every valve and holds the joints.
    pub fn resolve(&mut self) -> Applied {
        let fresh = self.complete();
        let age = self
            .tick
            .saturating_sub(self.valves.stamp.tick.min(self.servos.stamp.tick));
        let dead = match self.clock {
            Clock::Lockstep => !fresh,
            Clock::Realtime => !fresh && (age >= u64::from(self.timeout_periods) || self.tick == 0),
        };
        if dead {
            self.valves = ValveCommand {
                stamp: self.valves.stamp,
                safe: 1,
                ..ValveCommand::default()
            };
            self.servos.hold = 1;
        }
        Applied {
            valves: self.valves,
            servos: self.servos,
            fresh,
            dead,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::Stamp;

    fn valves(tick: u64, on: u32) -> ValveCommand {
        ValveCommand {
            stamp: Stamp {
                tick,
                ..Stamp::default()
            },
            on_ns: [on; 8],
            period_ns: 10_000_000,
            ..ValveCommand::default()
        }
    }

    fn servos(tick: u64) -> ServoCommand {
        ServoCommand {
            stamp: Stamp {
                tick,
                ..Stamp::default()
            },
            q_set: [0.5; 6],
            ..ServoCommand::default()
        }
    }

    #[test]
    fn lockstep_applies_the_commands_of_the_tick_and_nothing_else() {
        let mut l = ActuationLatch::new(Clock::Lockstep, 2);
        l.begin(5);
        assert!(!l.offer_valves(&valves(4, 1000)));
        assert!(!l.offer_servos(&servos(4)));
        assert!(!l.complete());
        let a = l.resolve();
        assert!(a.dead && !a.fresh);
        assert_eq!(a.valves.on_ns, [0; 8]);
        assert_eq!((a.valves.safe, a.servos.hold), (1, 1));
        l.begin(6);
        assert!(l.offer_valves(&valves(6, 2000)));
        assert!(l.offer_servos(&servos(6)));
        let a = l.resolve();
        assert!(a.fresh && !a.dead);
        assert_eq!(a.valves.on_ns, [2000; 8]);
        assert_eq!(a.servos.hold, 0);
    }

    #[test]
    fn realtime_keeps_a_recent_command_and_the_dead_man_closes_an_old_one() {
        let mut l = ActuationLatch::new(Clock::Realtime, 2);
        // Nothing at tick 0: dead.
        l.begin(0);
        assert!(l.resolve().dead);
        l.begin(1);
        l.offer_valves(&valves(1, 3000));
        l.offer_servos(&servos(1));
        assert!(l.resolve().fresh);
        // Tick 2: the command of tick 1 is one period old: applied again.
        l.begin(2);
        let a = l.resolve();
        assert!(!a.fresh && !a.dead);
        assert_eq!(a.valves.on_ns, [3000; 8]);
        // Tick 3: two periods old: the dead-man acts.
        l.begin(3);
        let a = l.resolve();
        assert!(a.dead);
        assert_eq!(
            (a.valves.on_ns, a.valves.safe, a.servos.hold),
            ([0; 8], 1, 1)
        );
        // A late command of tick 2 arriving during tick 4 is older than the timeout too.
        l.begin(4);
        l.offer_valves(&valves(2, 500));
        l.offer_servos(&servos(2));
        assert!(l.resolve().dead);
    }

    #[test]
    fn the_realtime_deadline_leaves_a_tenth_of_the_period() {
        let c = TickClock::new(Clock::Realtime, 10_000_000, 1000.0, 0);
        let now = Instant::now();
        let d = c.actuation_deadline(0, now);
        let due1 = c.due(1).unwrap();
        assert_eq!(due1 - d, Duration::from_millis(1));
        assert_eq!(c.due_ns(3), 30_000_000);
        let l = TickClock::new(Clock::Lockstep, 10_000_000, 250.0, 0);
        assert!(l.due(1).is_none());
        assert_eq!(
            l.actuation_deadline(7, now) - now,
            Duration::from_millis(250)
        );
        assert_eq!(l.tick_ns(1.25, 999), 1_250_000_000);
    }
}
