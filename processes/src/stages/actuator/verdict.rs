//! The checks of a command as it arrives ([`Actuator::on_command`]): its values
//! ([`Actuator::validate`], [`Reject`]) and its tick (duplicate, out of order, stale,
//! ahead of the clock), and what is done with it ([`Verdict`]).

use std::fmt;

use float_shared::wire::{SupervisorCommand, JOINTS, NOZZLES};

use super::Actuator;

/// A thrust demand up to `max_thrust * (1 + THRUST_TOLERANCE)` is accepted and clamped to
/// the maximum (rounding in the allocation); above, the command is rejected.
pub const THRUST_TOLERANCE: f64 = 1e-6;
/// A joint setpoint up to this far outside its limits (rad) is accepted and clamped.
pub const JOINT_TOLERANCE: f64 = 1e-9;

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

impl Actuator {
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
}

#[cfg(test)]
mod tests {
    use float_shared::rig::Modulation;

    use super::super::tests::{act, cmd, stamp};
    use super::super::{Reason, State};
    use super::Verdict;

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
}
