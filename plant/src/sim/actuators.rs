//! The actuators of [`PlantSim`]: the solenoid valves with their opening and closing
//! delays (the thrust intervals still to come), the motion board's PD servos with their
//! rate-limited reference, the prismatic joints and the grippers' delayed state, and the
//! choice of RK4 steps per physics step for the stiffest servo mode.
//!
//! See "Actuators" in the [module documentation](super).

use float_shared::kinematics::NJ;
use float_shared::model::ArmId;
use float_shared::rig::Servo;
use float_shared::wire::{ServoCommand, ValveCommand, NOZZLES};
use glam::DVec2;
use nalgebra::{Cholesky, SMatrix};

use super::{PlantSim, MAX_INTEGRATION_SUBSTEPS};
use crate::dynamics::{mass_matrix, RobotDynState};

/// The largest `h |s|` of one RK4 step for the servos' fastest mode `s` (a real root:
/// the default servo is overdamped on every link).
///
/// RK4 multiplies a mode `exp(s t)` by `R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24` per step,
/// `z = h s`. At `|z| = 1.5` (the old rule, `|z| <= 2`, stable only) `R` is 23 % off
/// `exp(z)` per step; at `|z| = 1` it is 1.9 % off, and a transient of the mode (what a
/// servo reference that changes slope excites) is right to 0.7 % of its amplitude at
/// every step of its decay. The momentum does not depend on this (it is a state, see
/// [`crate::dynamics::MomentumForm`]); the joint path does.
pub const FAST_MODE_STEP: f64 = 1.0;

/// The largest `h |s|` of one RK4 step for the servos' fastest mode while it carries no
/// transient: the physics steps after the [`EXCITED_STEPS`] that follow a disturbance
/// (a kink of a servo reference, a change of thrust, an event). What is left of the
/// transient by then is `exp(-EXCITED_STEPS h |s|)` of it (below 1e-3 at the default
/// gains) and the mode only follows the slow motion, which RK4 does at any stable step.
pub const QUIET_MODE_STEP: f64 = 2.0;

/// Physics steps integrated with [`FAST_MODE_STEP`] after a disturbance of the fast
/// servo mode.
pub const EXCITED_STEPS: u32 = 2;

/// Pending thrust intervals kept per valve (the delays span at most a few periods).
const VALVE_INTERVALS: usize = 16;

/// One solenoid valve: the thrust intervals still to come, in time order.
#[derive(Debug, Clone, Copy)]
pub(super) struct Valve {
    /// `(start, end)` of each thrust interval (s); `end = inf` while the close has not
    /// been commanded. Starts and ends are both non-decreasing.
    iv: [(f64, f64); VALVE_INTERVALS],
    len: usize,
    /// The command at the end of the last period was "open".
    cmd_open: bool,
}

impl Valve {
    /// No thrust to come, commanded closed.
    pub(super) const CLOSED: Valve = Valve {
        iv: [(0.0, 0.0); VALVE_INTERVALS],
        len: 0,
        cmd_open: false,
    };

    /// Applies one period's command: open from `t0` for `on` (s, `0..=period`).
    fn command(&mut self, t0: f64, on: f64, period: f64, d_open: f64, d_close: f64) {
        // Intervals that ended cannot act any more (ends are sorted).
        let dead = self.iv[..self.len].iter().take_while(|i| i.1 <= t0).count();
        if dead > 0 {
            self.iv.copy_within(dead..self.len, 0);
            self.len -= dead;
        }
        if on > 0.0 {
            if !self.cmd_open {
                if self.len == VALVE_INTERVALS {
                    // Absurd delays: merge the two oldest (may overstate their gap).
                    self.iv[1].0 = self.iv[0].0;
                    self.iv.copy_within(1..self.len, 0);
                    self.len -= 1;
                }
                self.iv[self.len] = (t0 + d_open, f64::INFINITY);
                self.len += 1;
            }
            if on < period {
                self.close(t0 + on + d_close);
            } else {
                self.cmd_open = true;
            }
        } else if self.cmd_open {
            self.close(t0 + d_close);
        }
    }

    fn close(&mut self, end: f64) {
        if self.len > 0 && self.iv[self.len - 1].1 == f64::INFINITY {
            self.iv[self.len - 1].1 = end;
        }
        self.cmd_open = false;
    }

    /// Time the valve is open within `[a, b]` (s): the measure of the union of the
    /// intervals (sorted starts and ends: a sweep).
    pub(super) fn open_time(&self, a: f64, b: f64) -> f64 {
        let mut cursor = a;
        let mut total = 0.0;
        for &(s, e) in &self.iv[..self.len] {
            if s >= b {
                break;
            }
            let lo = s.max(cursor);
            let hi = e.min(b);
            if hi > lo {
                total += hi - lo;
                cursor = hi;
            }
        }
        total
    }
}

/// The motion board's joint servos.
#[derive(Debug, Clone, Copy)]
pub(super) struct Servos {
    kp: f64,
    kd: f64,
    max_torque: f64,
    max_rate: f64,
    /// The target: `q_target(t) = target + rate (t - t_cmd)`.
    target: [f64; NJ],
    rate: [f64; NJ],
    t_cmd: f64,
    /// Holding at `target` (rate 0) since the hold began.
    holding: bool,
    /// The reference at the end of the current physics step.
    q_ref: [f64; NJ],
    /// The reference at the start of the current physics step, and its rate in it.
    q_ref0: [f64; NJ],
    qd_ref: [f64; NJ],
}

impl Servos {
    /// The servos of `cfg` holding the posture `q` until the first command.
    pub(super) fn new(cfg: &Servo, q: [f64; NJ]) -> Self {
        Servos {
            kp: cfg.kp,
            kd: cfg.kd,
            max_torque: cfg.max_torque,
            max_rate: cfg.max_rate,
            target: q,
            rate: [0.0; NJ],
            t_cmd: 0.0,
            holding: false,
            q_ref: q,
            q_ref0: q,
            qd_ref: [0.0; NJ],
        }
    }

    /// The torque at `tau` seconds into the current physics step.
    #[inline]
    pub(super) fn torque(&self, tau: f64, s: &RobotDynState) -> [f64; NJ] {
        std::array::from_fn(|j| {
            let qr = self.q_ref0[j] + self.qd_ref[j] * tau;
            let t = self.kp * (qr - s.q[j]) + self.kd * (self.qd_ref[j] - s.qd[j]);
            t.clamp(-self.max_torque, self.max_torque)
        })
    }

    /// Moves the reference on to time `tb`, a physics step `h` after the last. Returns
    /// whether its rate changed from the last step's (beyond 1e-9 of `max_rate`): a kink
    /// of the reference, which starts a transient of the fast servo mode.
    pub(super) fn advance(&mut self, tb: f64, h: f64) -> bool {
        let lim = self.max_rate * h;
        let mut kink = false;
        for j in 0..NJ {
            let goal = self.target[j] + self.rate[j] * (tb - self.t_cmd);
            let d = (goal - self.q_ref[j]).clamp(-lim, lim);
            self.q_ref0[j] = self.q_ref[j];
            let rate = d / h;
            kink |= (rate - self.qd_ref[j]).abs() > 1e-9 * self.max_rate;
            self.qd_ref[j] = rate;
            self.q_ref[j] += d;
        }
        kink
    }
}

impl PlantSim {
    /// Takes this period's prismatic and gripper commands; a gripper commanded open
    /// starts the join or fault logic at `t0`.
    pub(super) fn apply_tool_commands(&mut self, servos: &ServoCommand, t0: f64) {
        for arm in ArmId::BOTH {
            let a = arm.index();
            self.prismatic_cmd[a] = servos.prismatic[a] != 0;
            let closed = servos.gripper[a] != 0;
            if closed != self.grip_cmd[a] {
                self.grip_cmd[a] = closed;
                self.grip_pending[a] = self.grip_steps;
                if !closed {
                    self.gripper_opened(arm, t0);
                }
            }
        }
    }

    /// Applies this period's valve timings from `t0`.
    pub(super) fn apply_valve_command(&mut self, valves: &ValveCommand, t0: f64, period: f64) {
        // The facility's delays, plus how the emulated valves deviate from them (>= 0:
        // the rig's validation, which `PlantSim::new` runs, refuses less).
        let dev = &self.cfg.deviation;
        let d_open = (self.hw.valve_open_ms + dev.valve_open_ms) * 1e-3;
        let d_close = (self.hw.valve_close_ms + dev.valve_close_ms) * 1e-3;
        for (v, &on_ns) in self.valves.iter_mut().zip(valves.on_ns.iter()) {
            let on = (on_ns as f64 * 1e-9).min(period);
            v.command(t0, on, period, d_open, d_close);
        }
    }

    /// Each thruster's force in F0 over `[ta, tb]`: the time average of its open nozzles.
    pub(super) fn thruster_forces(&self, ta: f64, tb: f64) -> [DVec2; 2] {
        let h = tb - ta;
        let mut f0 = [DVec2::ZERO; 2];
        for (k, th) in self.model.robot.thrusters().iter().enumerate() {
            let dirs = th.nozzle_directions();
            for (i, d) in dirs.iter().enumerate() {
                let frac = self.valves[4 * k + i].open_time(ta, tb) / h;
                let thrust = th.max_thrust * self.cfg.deviation.thrust_scale[4 * k + i];
                f0[k] += *d * (thrust * frac);
            }
        }
        f0
    }

    /// Moves the prismatic joints on by a physics step `h` and lets the reported gripper
    /// states follow their commands.
    pub(super) fn advance_tools(&mut self, h: f64) {
        for a in 0..2 {
            let dz = h / self.hw.prismatic_s;
            // Travel in whole physics steps: `prismatic_s / h` steps (to 1e-9) reach the end.
            let z = self.prismatic_pos[a] + if self.prismatic_cmd[a] { dz } else { -dz };
            self.prismatic_pos[a] = if z >= 1.0 - 1e-9 {
                1.0
            } else if z <= 1e-9 {
                0.0
            } else {
                z
            };
            if self.grip_pending[a] > 0 {
                self.grip_pending[a] -= 1;
                if self.grip_pending[a] == 0 {
                    self.grip_state[a] = self.grip_cmd[a];
                }
            }
        }
    }

    /// Takes this period's joint command at `t0` (see "Actuators" in the module
    /// documentation): a hold, a new target, or a rejection of non-finite values.
    pub(super) fn apply_servo_command(&mut self, cmd: &ServoCommand, t0: f64) {
        let sv = &mut self.servo;
        if cmd.hold != 0 {
            if !sv.holding {
                sv.holding = true;
                sv.target = self.robot.q;
                sv.q_ref = self.robot.q;
            }
            sv.rate = [0.0; NJ];
            sv.t_cmd = t0;
            return;
        }
        sv.holding = false;
        if cmd
            .q_set
            .iter()
            .chain(cmd.qd_ff.iter())
            .all(|v| v.is_finite())
        {
            sv.target = cmd.q_set;
            for j in 0..NJ {
                sv.rate[j] = cmd.qd_ff[j].clamp(-sv.max_rate, sv.max_rate);
            }
            sv.t_cmd = t0;
        } else {
            self.rejected += 1;
        }
    }

    /// RK4 steps per physics step for the stiffest servo mode at the current posture:
    /// `(accurate, quiet)`.
    ///
    /// With the base free, the joints' effective inertia is `(M^-1)_qq^-1` (the Schur
    /// complement); the servo's stiffness and damping are `kp I` and `kd I`, so each mode
    /// with eigenvalue `mu` of `(M^-1)_qq` has `s^2 + kd mu s + kp mu = 0`. The largest
    /// `mu` (power iteration, 5 % margin) gives the fastest root `s`. While the mode
    /// carries a transient, `n = ceil(h |s| / FAST_MODE_STEP)` keeps it accurate (see
    /// [`FAST_MODE_STEP`]); while it is quiet, `ceil(h |s| / QUIET_MODE_STEP)` keeps it
    /// stable.
    pub(super) fn servo_substeps(&self) -> (usize, usize) {
        let m = mass_matrix(&self.model.robot, &self.ri, &self.robot);
        let Some(ch) = Cholesky::new(m) else {
            return (1, 1);
        };
        let inv = ch.inverse();
        let b: SMatrix<f64, NJ, NJ> = inv.fixed_view::<NJ, NJ>(3, 3).into_owned();
        let mut v = SMatrix::<f64, NJ, 1>::from_element(1.0);
        let mut mu = 0.0;
        for _ in 0..40 {
            let w = b * v;
            let n = w.norm();
            if n <= 0.0 || !n.is_finite() {
                return (1, 1);
            }
            mu = v.dot(&w) / v.dot(&v);
            v = w / n;
        }
        let mu = 1.05 * mu;
        let (a, c) = (self.servo.kd * mu, self.servo.kp * mu);
        let s = if a * a >= 4.0 * c {
            0.5 * (a + (a * a - 4.0 * c).sqrt())
        } else {
            c.sqrt()
        };
        let n = |z: f64| {
            ((self.h * s / z).ceil() as usize).clamp(self.n_int_min, MAX_INTEGRATION_SUBSTEPS)
        };
        (n(FAST_MODE_STEP), n(QUIET_MODE_STEP))
    }

    /// Valve-seconds open over the last tick, summed over the eight nozzles (0: every
    /// valve was closed for the whole tick).
    pub fn valves_open_s(&self) -> f64 {
        self.nozzle_open_s.iter().sum()
    }

    /// Mean force of each thruster over the last tick, in F (N): what
    /// [`Truth::thrust`](float_shared::wire::Truth::thrust) carries.
    pub fn thrust(&self) -> [[f64; 2]; 2] {
        self.thrust
    }

    /// Mean thrust of each nozzle over the last tick (N), `n1..n8`: the valve's open time
    /// over the period times the nozzle's thrust (its thruster's, times its
    /// `[plant.deviation] thrust_scale`).
    pub fn nozzle_thrust(&self) -> [f64; NOZZLES] {
        let period = self.period_s();
        let th = self.model.robot.thrusters();
        let scale = &self.cfg.deviation.thrust_scale;
        std::array::from_fn(|i| self.nozzle_open_s[i] / period * th[i / 4].max_thrust * scale[i])
    }

    /// Whether the servos hold the joints (the safe state of the motion board).
    pub fn joints_held(&self) -> bool {
        self.servo.holding
    }

    /// The joint torques the servos apply at the current state (N m).
    pub fn joint_torques(&self) -> [f64; NJ] {
        self.servo.torque(self.h, &self.robot)
    }

    /// The servos' current reference (rad): where the rate-limited setpoint is.
    pub fn servo_reference(&self) -> [f64; NJ] {
        self.servo.q_ref
    }

    /// Prismatic positions per arm: 0 up .. 1 fully down.
    pub fn prismatic_positions(&self) -> [f64; 2] {
        self.prismatic_pos
    }

    /// RK4 steps per physics step while the fast servo mode carries a transient (1
    /// unless the servo gains are stiff for the current inertia; see "State and
    /// integration" in the module documentation).
    pub fn integration_substeps(&self) -> usize {
        self.n_int
    }

    /// RK4 steps per physics step while the fast servo mode is quiet (no transient).
    pub fn quiet_integration_substeps(&self) -> usize {
        self.n_quiet
    }

    /// Sets the fewest RK4 steps per physics step (default 1; more for accuracy studies).
    pub fn set_min_integration_substeps(&mut self, n: usize) {
        self.n_int_min = n.clamp(1, MAX_INTEGRATION_SUBSTEPS);
        (self.n_int, self.n_quiet) = self.servo_substeps();
    }

    /// Servo commands ignored for non-finite values.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn valve_intervals_merge_and_measure() {
        let mut v = Valve::CLOSED;
        let p = 0.01;
        let (o, c) = (0.003, 0.002);
        // A 5 ms pulse: thrust on [3, 7] ms.
        v.command(0.0, 0.005, p, o, c);
        assert!((v.open_time(0.0, p) - 0.004).abs() < 1e-15);
        assert!((v.open_time(0.0035, 0.0045) - 0.001).abs() < 1e-15);
        // Full periods: no gap between them; the close comes 2 ms after the last.
        let mut v = Valve::CLOSED;
        v.command(0.0, p, p, o, c);
        v.command(p, p, p, o, c);
        v.command(2.0 * p, 0.0, p, o, c);
        assert!((v.open_time(0.0, 3.0 * p) - (0.02 + c - o)).abs() < 1e-15);
        // A pulse shorter than the delay difference gives nothing.
        let mut v = Valve::CLOSED;
        v.command(0.0, 0.0005, p, o, c);
        assert_eq!(v.open_time(0.0, p), 0.0);
        // A close delay longer than the open delay merges back-to-back pulses.
        let mut v = Valve::CLOSED;
        v.command(0.0, 0.009, p, 0.001, 0.004);
        v.command(p, 0.009, p, 0.001, 0.004);
        // [1, 13] and [11, 23] ms: union [1, 23] ms.
        assert!((v.open_time(0.0, 0.05) - 0.022).abs() < 1e-15);
    }
}
