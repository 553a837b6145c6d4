//! The actuator's parameters: its constructors ([`Actuator::try_new`],
//! [`Actuator::for_model`]) and what they refuse ([`ParamError`]).

use float_shared::rig::ActuatorConfig;
use float_shared::wire::{ServoCommand, ValveCommand, JOINTS, NOZZLES};

use super::{Actuator, Counters, Reason, State};

/// Actuator parameters that cannot work (the message names the parameter).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ParamError(pub String);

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
}

#[cfg(test)]
mod tests {
    use float_shared::rig::Modulation;

    use super::super::tests::cfg;
    use super::Actuator;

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
}
