//! The motion between impulsive events: a [`Segment`] is a drift, a propulsion along
//! cubics of `X_RS`, or a self motion whose base angle is integrated from momentum
//! conservation; each can be sampled at any instant for the state and the thrust.

use glam::DVec2;

use crate::alloc::{allocate, AllocError, Allocation};
use crate::geom::{rotate, Pose, Twist};
use crate::kinematics::{self, RobotInertia, NJ};
use crate::model::Model;
use crate::primitives::{gauss3, Cubic, JointPath};
use crate::world::World;

/// A motion between impulsive events.
#[derive(Debug, Clone)]
pub enum Motion {
    /// No thrust, joints locked: every rigid cluster drifts.
    Drift,
    /// Propulsion along cubics of `X_RS`.
    Propel(Propulsion),
    /// Self motion: prescribed joints, base from momentum conservation.
    SelfMotion(SelfMotion),
}

/// A propulsion: cubic trajectories of `X_RS = (x, y, theta0)` and the data to recover the
/// base pose and the thrust.
#[derive(Debug, Clone)]
pub struct Propulsion {
    /// Cubics of x, y, theta0 in time since the start.
    pub cubic: [Cubic; 3],
    /// Centre of mass of RS in F0 (joints locked).
    pub rho_c: DVec2,
    /// Mass of RS (kg).
    pub mass: f64,
    /// Centroidal inertia of RS (kg m^2).
    pub inertia: f64,
    /// The duration first asked for (s); the segment's may be longer if stretched.
    pub requested: f64,
}

/// A self motion: the joint path and the integrated base angle.
#[derive(Debug, Clone)]
pub struct SelfMotion {
    /// The joint path.
    pub path: JointPath,
    /// Robot inertia (held parts in link 3).
    pub inertia: RobotInertia,
    /// Angular momentum about the RS centre of mass (constant).
    pub l_c: f64,
    /// RS centre of mass at the start (m).
    pub c0: DVec2,
    /// RS centre-of-mass velocity (constant).
    pub v_c: DVec2,
    /// Integration step (s).
    pub h: f64,
    /// Base angle at `t0 + k h`.
    pub theta: Vec<f64>,
}

/// A piece of motion on `[t0, t1]` starting from `start` (the state just after any event
/// at `t0`).
#[derive(Debug, Clone)]
pub struct Segment {
    /// Step index.
    pub step: usize,
    /// Step command.
    pub primitive: &'static str,
    /// Start time (s).
    pub t0: f64,
    /// End time (s).
    pub t1: f64,
    /// State at `t0`.
    pub start: World,
    /// The motion.
    pub motion: Motion,
}

/// Thrust at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Thrust {
    /// Force of each quad-thruster in F (N).
    pub force: [DVec2; 2],
    /// Point of action of each in F (m).
    pub point: [DVec2; 2],
    /// Nozzle thrusts (N).
    pub nozzles: [[f64; 4]; 2],
}

impl Segment {
    /// The state at time `t` (`t0 <= t <= t1`).
    pub fn state_at(&self, model: &Model, t: f64) -> World {
        let tau = (t - self.t0).max(0.0);
        let mut w = self.start.clone();
        match &self.motion {
            Motion::Drift => w.drift(model, tau),
            Motion::Propel(p) => {
                w.drift(model, tau);
                let (x, vx, _) = p.cubic[0].eval(tau);
                let (y, vy, _) = p.cubic[1].eval(tau);
                let (th, om, _) = p.cubic[2].eval(tau);
                let c = DVec2::new(x, y);
                let o = c - rotate(th, p.rho_c);
                w.robot.base = Pose { p: o, theta: th };
                w.robot.twist = Twist::new(vx, vy, om).shifted(o - c);
            }
            Motion::SelfMotion(s) => {
                w.drift(model, tau);
                let (theta, q, qd, fr) = s.sample(model, tau);
                let c = s.c0 + s.v_c * tau;
                let o = c - rotate(theta, fr.posture.rs_com);
                w.robot.base = Pose { p: o, theta };
                w.robot.twist = Twist {
                    v: s.v_c + rotate(theta, fr.v_rel),
                    omega: fr.omega0,
                };
                w.robot.q = q;
                w.robot.qd = qd;
            }
        }
        w
    }

    /// The thrust at time `t` (zero outside propulsion).
    pub fn thrust_at(&self, model: &Model, t: f64) -> Thrust {
        let w = self.state_at(model, t);
        let base = w.robot.base;
        let th = model.robot.thrusters();
        let point = [
            base.transform(th[0].position),
            base.transform(th[1].position),
        ];
        match &self.motion {
            Motion::Propel(p) => {
                let al = p.allocation(model, t - self.t0).unwrap_or(Allocation {
                    force: [DVec2::ZERO; 2],
                    nozzles: [[0.0; 4]; 2],
                    total: 0.0,
                });
                Thrust {
                    force: [
                        rotate(base.theta, al.force[0]),
                        rotate(base.theta, al.force[1]),
                    ],
                    point,
                    nozzles: al.nozzles,
                }
            }
            _ => Thrust {
                point,
                ..Thrust::default()
            },
        }
    }
}

impl Propulsion {
    /// The nozzle allocation at `tau` seconds into the propulsion (forces in F0 axes).
    pub fn allocation(&self, model: &Model, tau: f64) -> Result<Allocation, AllocError> {
        let (_, _, ax) = self.cubic[0].eval(tau);
        let (_, _, ay) = self.cubic[1].eval(tau);
        let (th, _, al) = self.cubic[2].eval(tau);
        let f = rotate(-th, DVec2::new(ax, ay) * self.mass);
        allocate(model.robot.thrusters(), self.rho_c, f, self.inertia * al)
    }
}

impl SelfMotion {
    fn omega0(&self, model: &Model, tau: f64) -> f64 {
        let (q, qd) = self.path.eval(tau);
        kinematics::free_base_rates(&model.robot, &self.inertia, &q, &qd, self.l_c).omega0
    }

    /// Integrates the base angle on the grid (Gauss-Legendre, 3 points per step).
    pub(super) fn integrate(&mut self, model: &Model, theta0: f64) {
        let n = (self.path.duration() / self.h).ceil().max(1.0) as usize;
        self.h = self.path.duration() / n as f64;
        self.theta.clear();
        self.theta.reserve(n + 1);
        let mut th = theta0;
        self.theta.push(th);
        for k in 0..n {
            let (a, b) = (k as f64 * self.h, (k + 1) as f64 * self.h);
            th += gauss3(a, b, |t| self.omega0(model, t));
            self.theta.push(th);
        }
    }

    /// Base angle, joints and base rates at `tau` into the motion.
    fn sample(
        &self,
        model: &Model,
        tau: f64,
    ) -> (f64, [f64; NJ], [f64; NJ], kinematics::FreeBaseRates) {
        let k = ((tau / self.h).floor() as usize).min(self.theta.len() - 1);
        let tk = k as f64 * self.h;
        let mut theta = self.theta[k];
        if tau > tk + 1e-15 {
            theta += gauss3(tk, tau, |t| self.omega0(model, t));
        }
        let (q, qd) = self.path.eval(tau);
        let fr = kinematics::free_base_rates(&model.robot, &self.inertia, &q, &qd, self.l_c);
        (theta, q, qd, fr)
    }

    /// One integration step of the base angle from `tau` (for benchmarks).
    pub fn step(&self, model: &Model, tau: f64) -> f64 {
        gauss3(tau, tau + self.h, |t| self.omega0(model, t))
    }
}
