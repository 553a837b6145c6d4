//! Momentum-form integration: the robot's total momentum is a state variable, so it is
//! conserved exactly (to rounding) between impulses, whatever the step and the servo
//! stiffness.
//!
//! # Why
//!
//! Integrated in the coordinates `(g, g_dot)` ([`rk4_step_damped`](super::rk4_step_damped)),
//! the total momentum is a nonlinear function of the state, which RK4 keeps only to its
//! order. The servos' fast mode (`|s|` of a few thousand 1/s: a light link 3 on a stiff
//! damper) is integrated at `h |s|` of order one, where RK4 is stable but far from
//! exact, so momentum drifts by 1e-5..1e-4 relative over a self motion, and the base pose
//! with it.
//!
//! # Formulation
//!
//! The base rows of the equations of motion are the Newton-Euler laws of the whole
//! system. With `P` its linear momentum and `L` its angular momentum about the FIXED
//! origin O of F, and the external forces `F_e` at points `r_e` (in F) with moments
//! `M_e`, and the uniform drag `d` ([`rk4_step_damped`](super::rk4_step_damped)):
//!
//! `dP/dt = sum F_e - d P`,  `dL/dt = sum (r_e x F_e + M_e) - d L`.
//!
//! The joint torques are internal and do not appear. The state integrated is
//! `y = (x0, y0, theta0, q, qd, P, L)`: the base RATES are not state but a function of
//! it, the momentum map. Rows 0-2 of the generalized momentum `M(g) g_dot` are `P` and the
//! angular momentum about the base origin `p0`, `L - p0 x P`, so at every stage
//!
//! `M_bb(g) v_b = (P, L - p0 x P) - M_bq(g) qd`
//!
//! (a 3x3 symmetric positive definite solve) gives the base rates `v_b`, with which the
//! stage evaluates the bias forces, the servo law and the full equations of motion for
//! the joint accelerations (the free-base joint dynamics; the base accelerations they
//! also give are not needed). The base pose is integrated from `v_b`, the joints from
//! `(qd, qdd)`, and `(P, L)` from the sums above; all by the classical RK4 tableau.
//!
//! # Why it is exact
//!
//! - With no external force and no drag, the derivative of `(P, L)` is exactly `0.0` at
//!   every stage, so RK4 adds exactly zero: `(P, L)` keep their bits over any number of
//!   steps, whatever the truncation error of the joint motion. With forces, `(P, L)`
//!   change by exactly the impulse and angular impulse the integrator hands back for
//!   them (the same stage values with the same weights).
//! - The state handed out carries that momentum: its `base_vel` is the momentum map's
//!   solution at the final coordinates, so the bodies' momentum summed from their
//!   velocities ([`momenta`](super::momenta), the plant's truth) equals `(P, L)` up to
//!   the rounding of one 3x3 solve (about 1e-16 relative), not accumulated from step
//!   to step.
//! - Truncation error goes only into the joint motion and the base pose, and the base
//!   pose it gives is the one momentum conservation gives for the joint path the
//!   integrator took (to RK4's order in the slow motion).
//!
//! The step's cost is that of [`rk4_step_damped`](super::rk4_step_damped) plus a 3x3
//! solve per stage and one momentum map at the end of the step.

use float_shared::geom::{cross, Pose};
use float_shared::kinematics::{RobotInertia, NJ};
use float_shared::model::RobotModel;
use glam::DVec2;

use super::arrow::{inv3_spd, mulv3, Arrow};
use super::{rot_cs, Angles, Axes, DynError, ExternalForce, Kin, RobotDynState};

/// A linear momentum (kg m/s) and an angular momentum about the origin of F
/// (kg m^2/s); or an impulse (N s) and its moment about the origin of F (N m s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Momentum {
    /// Linear momentum (or impulse), in F.
    pub linear: DVec2,
    /// Angular momentum (or angular impulse) about the origin of F, counter-clockwise.
    pub angular: f64,
}

impl Momentum {
    /// No momentum.
    pub const ZERO: Momentum = Momentum {
        linear: DVec2::ZERO,
        angular: 0.0,
    };

    /// `self + k * other`.
    #[inline]
    pub fn add_scaled(self, other: Momentum, k: f64) -> Momentum {
        Momentum {
            linear: self.linear + other.linear * k,
            angular: self.angular + other.angular * k,
        }
    }

    /// Whether both components are finite.
    pub fn is_finite(&self) -> bool {
        self.linear.is_finite() && self.angular.is_finite()
    }
}

/// The robot's state in momentum form: coordinates, joint rates and momentum. The base
/// rates in `robot.base_vel` are those the momentum map gives (see the [module
/// documentation](self)).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MomentumState {
    /// Coordinates and rates of the robot.
    pub robot: RobotDynState,
    /// The robot's total linear momentum and angular momentum about the origin of F.
    pub momentum: Momentum,
}

/// The robot's linear momentum and angular momentum about the origin of F: rows 0-2 of
/// `M(g) g_dot` (linear momentum, angular momentum about the base origin), the latter
/// moved to the origin of F.
pub fn robot_momentum(robot: &RobotModel, inertia: &RobotInertia, s: &RobotDynState) -> Momentum {
    let m = Kin::positions(robot, inertia, s.base.theta, &s.q).arrow(inertia);
    let mq = m.base_rows_times(&s.qd);
    let row = |r: usize| (0..3).map(|c| m.bb[r][c] * s.base_vel[c]).sum::<f64>() + mq[r];
    let p = DVec2::new(row(0), row(1));
    Momentum {
        linear: p,
        angular: row(2) + cross(s.base.p, p),
    }
}

/// The base rates `[x0_dot, y0_dot, theta0_dot]` for which the robot with the
/// coordinates and joint rates of `s` has the momentum `mom` (the momentum map; `s.base_vel`
/// is not used).
pub fn base_rates_from_momentum(
    robot: &RobotModel,
    inertia: &RobotInertia,
    s: &RobotDynState,
    mom: &Momentum,
) -> Result<[f64; 3], DynError> {
    let m = Kin::positions(robot, inertia, s.base.theta, &s.q).arrow(inertia);
    map(&m, s.base.p, &s.qd, mom).ok_or(DynError::NotPositiveDefinite)
}

/// The momentum map: solves `M_bb v_b = (P, L - p0 x P) - M_bq qd` for `v_b`.
#[inline]
fn map(m: &Arrow, p0: DVec2, qd: &[f64; NJ], mom: &Momentum) -> Option<[f64; 3]> {
    let p = mom.linear;
    let mq = m.base_rows_times(qd);
    let r = [p.x - mq[0], p.y - mq[1], mom.angular - cross(p0, p) - mq[2]];
    Some(mulv3(&inv3_spd(&m.bb)?, r))
}

/// The integrated part of a [`MomentumState`] (the base rates are not state).
#[derive(Debug, Clone, Copy)]
struct Y {
    base: Pose,
    q: [f64; NJ],
    qd: [f64; NJ],
    mom: Momentum,
}

/// The derivative of `Y` at one stage, and the base rates found there.
#[derive(Debug, Clone, Copy)]
struct Dy {
    vb: [f64; 3],
    qd: [f64; NJ],
    qdd: [f64; NJ],
    dmom: Momentum,
}

impl Dy {
    /// The classical RK4 combination `(a + 2 b + 2 c + d) / 6`, component by component.
    fn rk4_mean(a: &Dy, b: &Dy, c: &Dy, d: &Dy) -> Dy {
        let m = |a: f64, b: f64, c: f64, d: f64| (a + 2.0 * (b + c) + d) / 6.0;
        Dy {
            vb: std::array::from_fn(|i| m(a.vb[i], b.vb[i], c.vb[i], d.vb[i])),
            qd: std::array::from_fn(|j| m(a.qd[j], b.qd[j], c.qd[j], d.qd[j])),
            qdd: std::array::from_fn(|j| m(a.qdd[j], b.qdd[j], c.qdd[j], d.qdd[j])),
            dmom: Momentum {
                linear: DVec2::new(
                    m(
                        a.dmom.linear.x,
                        b.dmom.linear.x,
                        c.dmom.linear.x,
                        d.dmom.linear.x,
                    ),
                    m(
                        a.dmom.linear.y,
                        b.dmom.linear.y,
                        c.dmom.linear.y,
                        d.dmom.linear.y,
                    ),
                ),
                angular: m(
                    a.dmom.angular,
                    b.dmom.angular,
                    c.dmom.angular,
                    d.dmom.angular,
                ),
            },
        }
    }
}

impl Y {
    fn plus(&self, d: &Dy, h: f64) -> Y {
        let mut y = *self;
        y.base.p.x += h * d.vb[0];
        y.base.p.y += h * d.vb[1];
        y.base.theta += h * d.vb[2];
        for j in 0..NJ {
            y.q[j] += h * d.qd[j];
            y.qd[j] += h * d.qdd[j];
        }
        y.mom = y.mom.add_scaled(d.dmom, h);
        y
    }
}

/// The robot, its loads and the drag, for momentum-form steps (see the [module
/// documentation](self)).
#[derive(Debug, Clone, Copy)]
pub struct MomentumForm<'a> {
    /// The robot's geometry.
    pub robot: &'a RobotModel,
    /// Its bodies' mass properties (held parts and latched tables lumped into link 3).
    pub inertia: &'a RobotInertia,
    /// External forces, held constant over a step in the axes they are given in (a force
    /// in [`Axes::Body`] turns with its body).
    pub ext: &'a [ExternalForce],
    /// Uniform linear drag of every body's motion (1/s), as in
    /// [`rk4_step_damped`](super::rk4_step_damped).
    pub damping: f64,
}

impl<'a> MomentumForm<'a> {
    /// The free robot: no external force, no drag.
    pub fn new(robot: &'a RobotModel, inertia: &'a RobotInertia) -> Self {
        Self {
            robot,
            inertia,
            ext: &[],
            damping: 0.0,
        }
    }

    /// The state in momentum form: `s` with its momentum, its base rates as they are.
    pub fn state(&self, s: &RobotDynState) -> MomentumState {
        MomentumState {
            robot: *s,
            momentum: robot_momentum(self.robot, self.inertia, s),
        }
    }

    /// One stage: the base rates from the momentum map, then the joint accelerations and
    /// the rate of change of the momentum; each external force's linear and angular rate
    /// (its force and its moment about the origin of F) goes to `wrench` if it is not
    /// empty. With `near`, the body angles are turned from there (the step's first
    /// stage's, which are returned).
    fn eval<F>(
        &self,
        y: &Y,
        t: f64,
        near: Option<&Angles>,
        tau_of: &mut F,
        wrench: &mut [Momentum],
    ) -> Result<(Dy, Angles), DynError>
    where
        F: FnMut(f64, &RobotDynState) -> [f64; NJ],
    {
        let mut k = Kin::positions_near(self.robot, self.inertia, y.base.theta, &y.q, near);
        let m = k.arrow(self.inertia);
        let vb = map(&m, y.base.p, &y.qd, &y.mom).ok_or(DynError::NotPositiveDefinite)?;
        k.set_rates(vb[2], &y.qd);
        let s = RobotDynState {
            base: y.base,
            base_vel: vb,
            q: y.q,
            qd: y.qd,
        };
        let tau = tau_of(t, &s);
        if !tau.iter().all(|v| v.is_finite()) {
            return Err(DynError::NonFinite("joint torque"));
        }
        let mut rhs = k.bias(self.inertia).map(|v| -v);
        let d = self.damping;
        let mut dmom = Momentum {
            linear: -d * y.mom.linear,
            angular: -d * y.mom.angular,
        };
        for (i, e) in self.ext.iter().enumerate() {
            let (f, r) = applied(&k, e)?;
            rhs[0] += f.x;
            rhs[1] += f.y;
            rhs[2] += cross(r, f) + e.moment;
            for j in Kin::joints_of(e.body) {
                rhs[3 + j] += cross(r - k.joint[j], f) + e.moment;
            }
            let w = Momentum {
                linear: f,
                angular: cross(y.base.p + r, f) + e.moment,
            };
            dmom = dmom.add_scaled(w, 1.0);
            if let Some(slot) = wrench.get_mut(i) {
                *slot = w;
            }
        }
        for j in 0..NJ {
            rhs[3 + j] += tau[j];
        }
        let a = m.solve(&rhs).ok_or(DynError::NotPositiveDefinite)?;
        let dy = Dy {
            vb,
            qd: y.qd,
            qdd: std::array::from_fn(|j| a[3 + j] - d * y.qd[j]),
            dmom,
        };
        Ok((dy, k.angles()))
    }

    /// `n` classical RK4 steps of `h / n` from time `t`, with joint torques from the
    /// control law `tau_of(t, state)` at every stage (the state has the base rates of the
    /// momentum map). The momentum changes only by the external forces' impulses and the
    /// drag; if `impulses` is not empty (it must then have one entry per external force),
    /// each force's impulse and angular impulse about the origin of F over the steps are
    /// ADDED to its entry. `s.robot.base_vel` is not used: the momentum `s.momentum`
    /// fixes the base rates. On success the state's `base_vel` is the momentum map's at
    /// the end.
    pub fn rk4<F>(
        &self,
        s: &MomentumState,
        t: f64,
        h: f64,
        n: usize,
        impulses: &mut [Momentum],
        mut tau_of: F,
    ) -> Result<MomentumState, DynError>
    where
        F: FnMut(f64, &RobotDynState) -> [f64; NJ],
    {
        self.check(s)?;
        let nw = impulses.len();
        assert!(
            nw == 0 || (nw == self.ext.len() && nw <= MAX_TRACKED),
            "one impulse per external force (at most {MAX_TRACKED}), or none"
        );
        let n = n.max(1);
        let hi = h / n as f64;
        let mut y = Y {
            base: s.robot.base,
            q: s.robot.q,
            qd: s.robot.qd,
            mom: s.momentum,
        };
        let mut buf = [Momentum::ZERO; MAX_TRACKED];
        // One stage of weight `wk`: its wrenches go straight into the impulses.
        let mut stage = |y: &Y, tt: f64, wk: f64, near: Option<&Angles>| {
            let d = self.eval(y, tt, near, &mut tau_of, &mut buf[..nw])?;
            for (imp, w) in impulses.iter_mut().zip(&buf[..nw]) {
                *imp = imp.add_scaled(*w, wk * hi);
            }
            Ok::<_, DynError>(d)
        };
        let mut start = None;
        for i in 0..n {
            let t0 = t + i as f64 * hi;
            let (d1, a) = stage(&y, t0, 1.0 / 6.0, None)?;
            let near = Some(&a);
            let (d2, _) = stage(&y.plus(&d1, 0.5 * hi), t0 + 0.5 * hi, 1.0 / 3.0, near)?;
            let (d3, _) = stage(&y.plus(&d2, 0.5 * hi), t0 + 0.5 * hi, 1.0 / 3.0, near)?;
            let (d4, _) = stage(&y.plus(&d3, hi), t0 + hi, 1.0 / 6.0, near)?;
            y = y.plus(&Dy::rk4_mean(&d1, &d2, &d3, &d4), hi);
            start = Some(a);
        }
        let k = Kin::positions_near(self.robot, self.inertia, y.base.theta, &y.q, start.as_ref());
        let vb = map(&k.arrow(self.inertia), y.base.p, &y.qd, &y.mom)
            .ok_or(DynError::NotPositiveDefinite)?;
        let out = MomentumState {
            robot: RobotDynState {
                base: y.base,
                base_vel: vb,
                q: y.q,
                qd: y.qd,
            },
            momentum: y.mom,
        };
        if !(out.robot.is_finite() && out.momentum.is_finite()) {
            return Err(DynError::NonFinite("state"));
        }
        Ok(out)
    }

    fn check(&self, s: &MomentumState) -> Result<(), DynError> {
        if !(s.robot.is_finite() && s.momentum.is_finite()) {
            return Err(DynError::NonFinite("state"));
        }
        if !self.damping.is_finite() {
            return Err(DynError::NonFinite("damping"));
        }
        if !self
            .ext
            .iter()
            .all(|e| e.point.is_finite() && e.force.is_finite() && e.moment.is_finite())
        {
            return Err(DynError::NonFinite("external force"));
        }
        Ok(())
    }
}

/// Most external forces whose impulses [`MomentumForm::rk4`] reports (the plant has two
/// thrusters and a tilt force per body).
pub const MAX_TRACKED: usize = 16;

/// An external force in F and its point relative to the base origin (F axes).
#[inline]
fn applied(k: &Kin, e: &ExternalForce) -> Result<(DVec2, DVec2), DynError> {
    let b = e.body;
    if b >= k.rot.len() {
        return Err(DynError::BadBody(b));
    }
    let u = k.rot[b];
    let origin = if b == 0 { DVec2::ZERO } else { k.joint[b - 1] };
    let r = origin + rot_cs(u, e.point);
    let f = match e.axes {
        Axes::World => e.force,
        Axes::Body => rot_cs(u, e.force),
    };
    Ok((f, r))
}
