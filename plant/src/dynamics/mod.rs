//! Forward dynamics of the free-floating planar dual-arm robot, 9 degrees of freedom.
//!
//! # Coordinates
//!
//! The generalized coordinates are `g = (x0, y0, theta0, q1A, q2A, q3A, q1B, q2B, q3B)`:
//! the position of the ORIGIN of the base frame F0 in F, the base angle, and the six
//! relative joint angles (the order of [`float_shared::kinematics`]). Their rates are
//! `(x0_dot, y0_dot, theta0_dot, qd)`; note that `(x0_dot, y0_dot)` is the velocity of the
//! base origin, not of the base's centre of mass. Bodies are indexed as in
//! `float_shared::kinematics`: 0 = base, 1..=3 = links of arm A, 4..=6 = links of arm B;
//! joint `k` drives body `k + 1`. Angles are counter-clockwise, unwrapped.
//!
//! # Method
//!
//! The equations of motion are Kane's (equivalently Lagrange's) in matrix form,
//!
//! `M(g) g_ddot + h(g, g_dot) = Q`,
//!
//! with, for the centre of mass `c_b` of body `b` and its velocity Jacobian `J_b`
//! (`c_b_dot = J_b g_dot`, `phi_b_dot = w_b . g_dot` for the absolute body angle):
//!
//! - `M = sum_b m_b J_b^T J_b + I_b w_b w_b^T`, assembled directly from the columns of
//!   `J_b` (`e_x`, `e_y`, `perp(c_b - p0)`, `perp(c_b - p_j)` for every joint `j` that
//!   moves `b`), which only touch the base and the joints of `b`'s own arm;
//! - `h = sum_b m_b J_b^T beta_b`, where `beta_b = J_b_dot g_dot` is the velocity-product
//!   (centripetal) acceleration of `c_b`. In the plane the angular rates are linear in
//!   `g_dot` with constant coefficients, so the rotational part of the bias vanishes and
//!   `beta` follows from one outward pass along each arm: every segment `r` of the chain
//!   (base origin to shoulder, joint to joint, joint to centre of mass) rotating at its
//!   absolute rate `w` contributes `-w^2 r`. This is the recursive Newton-Euler pass with
//!   zero accelerations, projected onto the Jacobian columns;
//! - `Q` holds the joint torques and the generalized forces `J^T F` of external forces
//!   and moments.
//!
//! `M` (9x9, symmetric positive definite for positive masses) is assembled and solved in
//! its arrow structure (the arms couple only through the base: block elimination with
//! explicit 3x3 inverses, `dynamics/arrow.rs`), on the stack; nothing allocates. A
//! matrix that is not positive definite is
//! reported as [`DynError::NotPositiveDefinite`], non-finite input or output as
//! [`DynError::NonFinite`].
//!
//! [`MomentumForm`] integrates the same equations with the total momentum as a state
//! variable instead of the base rates, which conserves momentum exactly between
//! impulses (see [`momentum`]); the plant uses it.
//!
//! The energy and momenta of [`momenta`] are computed independently, from the body
//! velocities of [`float_shared::kinematics::body_frames`], so the tests can use them to
//! check the equations of motion.

mod arrow;
pub mod momentum;

pub use momentum::{
    base_rates_from_momentum, robot_momentum, Momentum, MomentumForm, MomentumState, MAX_TRACKED,
};

use float_shared::geom::{cross, Pose, Twist};
use float_shared::kinematics::{body_frames, RobotInertia, NB, NJ};
use float_shared::model::{ArmId, RobotModel};
use glam::DVec2;
use nalgebra::{Cholesky, SMatrix, SVector};

#[cfg(test)]
use arrow::Arrow;

/// Number of degrees of freedom: base `(x0, y0, theta0)` and six joints.
pub const NDOF: usize = 3 + NJ;

/// The 9x9 mass matrix type.
pub type MassMatrix = SMatrix<f64, NDOF, NDOF>;
/// A vector of generalized forces or accelerations.
pub type GenVector = SVector<f64, NDOF>;

/// The mechanical state of the robot.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotDynState {
    /// Pose of the base frame F0 in F (origin at the shoulders' midpoint). The angle is
    /// unwrapped.
    pub base: Pose,
    /// `[x0_dot, y0_dot, theta0_dot]`: velocity of the BASE ORIGIN in F (m/s) and the base
    /// angular rate (rad/s).
    pub base_vel: [f64; 3],
    /// Joint angles `[q1A, q2A, q3A, q1B, q2B, q3B]` (rad, unwrapped).
    pub q: [f64; NJ],
    /// Joint rates (rad/s).
    pub qd: [f64; NJ],
}

impl RobotDynState {
    /// The robot at rest.
    pub fn at_rest(base: Pose, q: [f64; NJ]) -> Self {
        Self {
            base,
            base_vel: [0.0; 3],
            q,
            qd: [0.0; NJ],
        }
    }

    /// The base twist, referred to the base origin.
    pub fn base_twist(&self) -> Twist {
        Twist::new(self.base_vel[0], self.base_vel[1], self.base_vel[2])
    }

    /// The generalized coordinates `(x0, y0, theta0, q)`.
    pub fn coords(&self) -> [f64; NDOF] {
        let mut g = [0.0; NDOF];
        g[0] = self.base.p.x;
        g[1] = self.base.p.y;
        g[2] = self.base.theta;
        g[3..].copy_from_slice(&self.q);
        g
    }

    /// The generalized rates `(x0_dot, y0_dot, theta0_dot, qd)`.
    pub fn rates(&self) -> [f64; NDOF] {
        let mut g = [0.0; NDOF];
        g[..3].copy_from_slice(&self.base_vel);
        g[3..].copy_from_slice(&self.qd);
        g
    }

    /// The state with the given generalized coordinates and rates.
    pub fn from_coords(g: &[f64; NDOF], gd: &[f64; NDOF]) -> Self {
        let mut q = [0.0; NJ];
        let mut qd = [0.0; NJ];
        q.copy_from_slice(&g[3..]);
        qd.copy_from_slice(&gd[3..]);
        Self {
            base: Pose::new(g[0], g[1], g[2]),
            base_vel: [gd[0], gd[1], gd[2]],
            q,
            qd,
        }
    }

    /// Whether every number of the state is finite.
    pub fn is_finite(&self) -> bool {
        self.coords()
            .iter()
            .chain(self.rates().iter())
            .all(|v| v.is_finite())
    }
}

/// In which axes the components of an [`ExternalForce`] are given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Axes {
    /// The inertial frame F.
    #[default]
    World,
    /// The frame of the body the force acts on (F0 for the base, the link frame for a
    /// link): the force turns with the body, as a thruster's does.
    Body,
}

/// A force and a moment applied to one body of the robot.
///
/// The point of application is fixed on the body and given in the body's frame (F0 for
/// the base: the thrusters are fixed on it; the link frame, origin at the joint, for a
/// link). Integrators hold the force constant over a step in the axes it is given in.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ExternalForce {
    /// Body index (0 = base, 1..=3 arm A, 4..=6 arm B).
    pub body: usize,
    /// Point of application in the body's frame (m).
    pub point: DVec2,
    /// Force (N), in `axes`.
    pub force: DVec2,
    /// Axes of `force`.
    pub axes: Axes,
    /// A pure moment about +Z on the body (N m), in addition to the force.
    pub moment: f64,
}

impl ExternalForce {
    /// A force with components in F, applied at a point of the base given in F0.
    pub fn at_base(point_f0: DVec2, force_f: DVec2) -> Self {
        Self {
            body: 0,
            point: point_f0,
            force: force_f,
            axes: Axes::World,
            moment: 0.0,
        }
    }

    /// A force fixed in the base frame (a thruster): point and force both in F0.
    pub fn base_fixed(point_f0: DVec2, force_f0: DVec2) -> Self {
        Self {
            body: 0,
            point: point_f0,
            force: force_f0,
            axes: Axes::Body,
            moment: 0.0,
        }
    }

    /// A force on any body at a point given in that body's frame.
    pub fn on_body(body: usize, point: DVec2, force: DVec2, axes: Axes) -> Self {
        Self {
            body,
            point,
            force,
            axes,
            moment: 0.0,
        }
    }

    /// A pure moment (N m, CCW) on a body.
    pub fn moment(body: usize, moment: f64) -> Self {
        Self {
            body,
            moment,
            ..Self::default()
        }
    }
}

/// Why the dynamics could not be evaluated.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DynError {
    /// The mass matrix is not (numerically) positive definite: a body with zero or
    /// negative mass or inertia.
    #[error("the mass matrix is not positive definite (check the masses and inertias)")]
    NotPositiveDefinite,
    /// A state component, torque, force or the result is NaN or infinite.
    #[error("non-finite {0}")]
    NonFinite(&'static str),
    /// An external force names a body that does not exist.
    #[error("external force on body {0}: the robot has bodies 0..=6")]
    BadBody(usize),
}

/// Kinematic quantities of one state, all relative to the base origin, in F axes.
#[derive(Debug, Clone, Copy)]
struct Kin {
    /// Body centres of mass relative to the base origin.
    c: [DVec2; NB],
    /// Joint positions relative to the base origin (joint k is link k+1's frame origin).
    joint: [DVec2; NJ],
    /// Velocity-product accelerations of the centres of mass ([`Kin::set_rates`]).
    beta: [DVec2; NB],
    /// `(cos, sin)` of each body frame's absolute angle.
    rot: [DVec2; NB],
    /// Each body frame's absolute angle (rad, unwrapped).
    phi: [f64; NB],
    /// Base origin to each arm's shoulder.
    shoulder: [DVec2; 2],
    /// Joint `j` to joint `j + 1` (the length of link `j + 1` along its frame's X).
    seg: [DVec2; NJ],
    /// Each link's frame origin (its joint) to its centre of mass (unused for the base).
    rc: [DVec2; NB],
}

/// Body angles and their `(cos, sin)` that [`Kin::positions_near`] turns from.
#[derive(Debug, Clone, Copy)]
struct Angles {
    phi: [f64; NB],
    rot: [DVec2; NB],
}

/// The largest angle [`small_rotation`] turns by (rad).
const NEAR: f64 = 0.1;

/// `(cos d, sin d)` for `|d| <= NEAR` by their Taylor polynomials to `d^8` and `d^9`: the
/// first terms left out are below 3e-17 there (under half an ulp of 1).
#[inline]
fn small_rotation(d: f64) -> DVec2 {
    let d2 = d * d;
    let c = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 / 40_320.0)));
    let s =
        d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0 - d2 / 362_880.0))));
    DVec2::new(c, s)
}

#[inline]
fn rot_cs(cs: DVec2, v: DVec2) -> DVec2 {
    DVec2::new(cs.x * v.x - cs.y * v.y, cs.y * v.x + cs.x * v.y)
}

impl Kin {
    fn new(robot: &RobotModel, inertia: &RobotInertia, s: &RobotDynState) -> Self {
        let mut k = Kin::positions(robot, inertia, s.base.theta, &s.q);
        k.set_rates(s.base_vel[2], &s.qd);
        k
    }

    /// The geometry at base angle `th` and joint angles `q` (what the mass matrix and the
    /// external forces need); `beta` is zero until [`Kin::set_rates`].
    fn positions(robot: &RobotModel, inertia: &RobotInertia, th: f64, q: &[f64; NJ]) -> Self {
        Self::positions_near(robot, inertia, th, q, None)
    }

    /// [`Kin::positions`]; with `near`, every body angle within [`NEAR`] of its angle in
    /// `near` is turned from there by a Taylor polynomial of the difference (exact to
    /// rounding at that size) instead of a `sin_cos`: the stages of an RK4 step are that
    /// close to its start, and the seven `sin_cos` of a stage are a quarter of its cost.
    fn positions_near(
        robot: &RobotModel,
        inertia: &RobotInertia,
        th: f64,
        q: &[f64; NJ],
        near: Option<&Angles>,
    ) -> Self {
        let unit = |b: usize, phi: f64| -> DVec2 {
            if let Some(a) = near {
                let d = phi - a.phi[b];
                if d.abs() <= NEAR {
                    return rot_cs(a.rot[b], small_rotation(d));
                }
            }
            let (sn, cs) = phi.sin_cos();
            DVec2::new(cs, sn)
        };
        let mut k = Kin {
            c: [DVec2::ZERO; NB],
            joint: [DVec2::ZERO; NJ],
            beta: [DVec2::ZERO; NB],
            rot: [DVec2::ZERO; NB],
            phi: [0.0; NB],
            shoulder: [DVec2::ZERO; 2],
            seg: [DVec2::ZERO; NJ],
            rc: [DVec2::ZERO; NB],
        };
        k.phi[0] = th;
        k.rot[0] = unit(0, th);
        k.c[0] = rot_cs(k.rot[0], inertia.bodies[0].com);
        for arm in ArmId::BOTH {
            let m = robot.arm(arm);
            let j0 = 3 * arm.index();
            let mut p = rot_cs(k.rot[0], m.shoulder);
            k.shoulder[arm.index()] = p;
            let mut phi = th + m.zero_angle;
            for i in 0..3 {
                let j = j0 + i;
                let b = j + 1;
                phi += q[j];
                let u = unit(b, phi);
                k.phi[b] = phi;
                k.rot[b] = u;
                k.joint[j] = p;
                let rc = rot_cs(u, inertia.bodies[b].com);
                k.rc[b] = rc;
                k.c[b] = p + rc;
                let seg = u * m.links[i].length;
                k.seg[j] = seg;
                p += seg;
            }
        }
        k
    }

    /// The body angles and their `(cos, sin)`, for [`Kin::positions_near`].
    fn angles(&self) -> Angles {
        Angles {
            phi: self.phi,
            rot: self.rot,
        }
    }

    /// The velocity-product accelerations for base rate `w0` and joint rates `qd`: every
    /// segment of the chain rotating at its absolute rate `w` contributes `-w^2 r`.
    fn set_rates(&mut self, w0: f64, qd: &[f64; NJ]) {
        self.beta[0] = -w0 * w0 * self.c[0];
        for arm in 0..2 {
            let j0 = 3 * arm;
            let mut bp = -w0 * w0 * self.shoulder[arm];
            let mut w = w0;
            for i in 0..3 {
                let j = j0 + i;
                let b = j + 1;
                w += qd[j];
                let w2 = w * w;
                self.beta[b] = bp - w2 * self.rc[b];
                bp -= w2 * self.seg[j];
            }
        }
    }

    /// The joints that move body `b`: joints `j0..b` of its arm (none for the base).
    #[inline]
    fn joints_of(b: usize) -> std::ops::Range<usize> {
        if b == 0 {
            return 0..0;
        }
        let j0 = 3 * ((b - 1) / 3);
        j0..b
    }

    fn mass_matrix(&self, inertia: &RobotInertia) -> MassMatrix {
        self.arrow(inertia).to_matrix()
    }

    fn bias(&self, inertia: &RobotInertia) -> [f64; NDOF] {
        let mut h = [0.0; NDOF];
        for b in 0..NB {
            let f = inertia.bodies[b].mass * self.beta[b];
            let cb = self.c[b];
            h[0] += f.x;
            h[1] += f.y;
            h[2] += cross(cb, f);
            for j in Self::joints_of(b) {
                h[3 + j] += cross(cb - self.joint[j], f);
            }
        }
        h
    }

    /// Generalized forces of the external forces (joint torques not included).
    fn external(&self, ext: &[ExternalForce]) -> Result<[f64; NDOF], DynError> {
        let mut q = [0.0; NDOF];
        for e in ext {
            let b = e.body;
            if b >= NB {
                return Err(DynError::BadBody(b));
            }
            let u = self.rot[b];
            let origin = if b == 0 {
                DVec2::ZERO
            } else {
                self.joint[b - 1]
            };
            let r = origin + rot_cs(u, e.point);
            let f = match e.axes {
                Axes::World => e.force,
                Axes::Body => rot_cs(u, e.force),
            };
            q[0] += f.x;
            q[1] += f.y;
            q[2] += cross(r, f) + e.moment;
            for j in Self::joints_of(b) {
                q[3 + j] += cross(r - self.joint[j], f) + e.moment;
            }
        }
        Ok(q)
    }
}

fn check_inputs(
    s: &RobotDynState,
    joint: &[f64; NJ],
    joint_what: &'static str,
    ext: &[ExternalForce],
) -> Result<(), DynError> {
    if !s.is_finite() {
        return Err(DynError::NonFinite("state"));
    }
    if !joint.iter().all(|t| t.is_finite()) {
        return Err(DynError::NonFinite(joint_what));
    }
    if !ext
        .iter()
        .all(|e| e.point.is_finite() && e.force.is_finite() && e.moment.is_finite())
    {
        return Err(DynError::NonFinite("external force"));
    }
    Ok(())
}

/// Solves `M x = r` for the robot's mass matrix by the block elimination of its arrow
/// structure ([`Arrow::solve`]); `None` when `M` is not positive definite.
#[cfg(test)]
fn solve_arrow(m: &MassMatrix, r: &GenVector) -> Option<GenVector> {
    let mut rr = [0.0; NDOF];
    rr.copy_from_slice(r.as_slice());
    Arrow::from_matrix(m)
        .solve(&rr)
        .map(|x| GenVector::from_column_slice(&x))
}

/// The mass matrix `M(g)` for the coordinates `(x0, y0, theta0, q)` (depends on the base
/// angle and the joint angles only).
pub fn mass_matrix(robot: &RobotModel, inertia: &RobotInertia, s: &RobotDynState) -> MassMatrix {
    Kin::new(robot, inertia, s).mass_matrix(inertia)
}

/// The velocity-product (Coriolis and centrifugal) generalized forces `h(g, g_dot)`: the
/// generalized forces that would have to act for `g_ddot = 0`.
pub fn bias_forces(robot: &RobotModel, inertia: &RobotInertia, s: &RobotDynState) -> GenVector {
    GenVector::from_column_slice(&Kin::new(robot, inertia, s).bias(inertia))
}

/// The generalized forces `J^T F` of external forces and moments (torques not included).
pub fn external_gen_forces(
    robot: &RobotModel,
    inertia: &RobotInertia,
    s: &RobotDynState,
    ext: &[ExternalForce],
) -> Result<GenVector, DynError> {
    Ok(GenVector::from_column_slice(
        &Kin::new(robot, inertia, s).external(ext)?,
    ))
}

/// Forward dynamics: the base acceleration `[x0_ddot, y0_ddot, theta0_ddot]` (of the base
/// ORIGIN, in F) and the joint accelerations, for joint torques `tau` (N m, joint `k`
/// acting on body `k + 1` and, in reaction, on its parent) and external forces `ext`.
pub fn forward_dynamics(
    robot: &RobotModel,
    inertia: &RobotInertia,
    s: &RobotDynState,
    tau: &[f64; NJ],
    ext: &[ExternalForce],
) -> Result<([f64; 3], [f64; NJ]), DynError> {
    check_inputs(s, tau, "joint torque", ext)?;
    let k = Kin::new(robot, inertia, s);
    let mut rhs = k.external(ext)?;
    let h = k.bias(inertia);
    for i in 0..NDOF {
        rhs[i] -= h[i];
    }
    for j in 0..NJ {
        rhs[3 + j] += tau[j];
    }
    let a = k
        .arrow(inertia)
        .solve(&rhs)
        .ok_or(DynError::NotPositiveDefinite)?;
    let base = [a[0], a[1], a[2]];
    let qdd: [f64; NJ] = std::array::from_fn(|j| a[3 + j]);
    if !a.iter().all(|v| v.is_finite()) {
        return Err(DynError::NonFinite("acceleration"));
    }
    Ok((base, qdd))
}

/// Computed torque for the free-floating robot: the joint torques that give the joint
/// accelerations `qdd` under the external forces `ext`, and the base acceleration that
/// results (`[x0_ddot, y0_ddot, theta0_ddot]`). Solves the base rows of the equations of
/// motion (no actuator acts on the base) for the base acceleration, then the joint rows
/// for the torques. `forward_dynamics` with these torques returns `qdd`.
pub fn computed_torque(
    robot: &RobotModel,
    inertia: &RobotInertia,
    s: &RobotDynState,
    qdd: &[f64; NJ],
    ext: &[ExternalForce],
) -> Result<([f64; 3], [f64; NJ]), DynError> {
    check_inputs(s, qdd, "joint acceleration", ext)?;
    let k = Kin::new(robot, inertia, s);
    let m = k.mass_matrix(inertia);
    let rhs = GenVector::from_column_slice(&k.external(ext)?)
        - GenVector::from_column_slice(&k.bias(inertia));
    let qv = SVector::<f64, NJ>::from_column_slice(qdd);
    let mbb = m.fixed_view::<3, 3>(0, 0).into_owned();
    let mbq = m.fixed_view::<3, NJ>(0, 3);
    let rb = rhs.fixed_rows::<3>(0) - mbq * qv;
    let ab = Cholesky::new(mbb)
        .ok_or(DynError::NotPositiveDefinite)?
        .solve(&rb);
    let tq = m.fixed_view::<NJ, 3>(3, 0) * ab + m.fixed_view::<NJ, NJ>(3, 3) * qv
        - rhs.fixed_rows::<NJ>(3);
    let base = [ab[0], ab[1], ab[2]];
    let mut tau = [0.0; NJ];
    for j in 0..NJ {
        tau[j] = tq[j];
    }
    if !base.iter().chain(tau.iter()).all(|v| v.is_finite()) {
        return Err(DynError::NonFinite("torque"));
    }
    Ok((base, tau))
}

fn derivative(
    robot: &RobotModel,
    inertia: &RobotInertia,
    s: &RobotDynState,
    tau: &[f64; NJ],
    ext: &[ExternalForce],
    damping: f64,
) -> Result<([f64; NDOF], [f64; NDOF]), DynError> {
    let (ab, qdd) = forward_dynamics(robot, inertia, s, tau, ext)?;
    let mut acc = [0.0; NDOF];
    acc[..3].copy_from_slice(&ab);
    acc[3..].copy_from_slice(&qdd);
    let rates = s.rates();
    if damping != 0.0 {
        for i in 0..NDOF {
            acc[i] -= damping * rates[i];
        }
    }
    Ok((rates, acc))
}

fn advance(s: &RobotDynState, dg: &[f64; NDOF], dgd: &[f64; NDOF], h: f64) -> RobotDynState {
    let mut g = s.coords();
    let mut gd = s.rates();
    for i in 0..NDOF {
        g[i] += h * dg[i];
        gd[i] += h * dgd[i];
    }
    RobotDynState::from_coords(&g, &gd)
}

/// One classical Runge-Kutta (RK4) step of length `h` (s) with joint torques `tau` and
/// external forces `ext` held constant over the step (an external force in
/// [`Axes::Body`] turns with its body). Angles are not wrapped.
pub fn rk4_step(
    robot: &RobotModel,
    inertia: &RobotInertia,
    s: &RobotDynState,
    tau: &[f64; NJ],
    ext: &[ExternalForce],
    h: f64,
) -> Result<RobotDynState, DynError> {
    rk4_step_with(robot, inertia, s, 0.0, h, ext, |_, _| *tau)
}

/// One RK4 step from time `t` with joint torques given by a control law `tau_of(t, state)`,
/// evaluated at each of the four stages (a servo loop or computed torque that acts
/// continuously); `ext` is held constant over the step.
pub fn rk4_step_with<F>(
    robot: &RobotModel,
    inertia: &RobotInertia,
    s: &RobotDynState,
    t: f64,
    h: f64,
    ext: &[ExternalForce],
    tau_of: F,
) -> Result<RobotDynState, DynError>
where
    F: FnMut(f64, &RobotDynState) -> [f64; NJ],
{
    rk4_step_damped(robot, inertia, s, t, h, ext, 0.0, tau_of)
}

/// [`rk4_step_with`] with a uniform linear damping of every body's motion: each body `b`
/// also feels the force `-damping m_b v_b` at its centre of mass and the moment
/// `-damping I_b omega_b` (an air-bearing drag that makes a free body's velocity field
/// decay as `exp(-damping t)`). Summed over the bodies its generalized force is exactly
/// `-damping M(g) g_dot`, so it adds `-damping g_dot` to the accelerations, evaluated at
/// every stage. `damping` is in 1/s; 0 gives [`rk4_step_with`] bit for bit.
#[allow(clippy::too_many_arguments)]
pub fn rk4_step_damped<F>(
    robot: &RobotModel,
    inertia: &RobotInertia,
    s: &RobotDynState,
    t: f64,
    h: f64,
    ext: &[ExternalForce],
    damping: f64,
    mut tau_of: F,
) -> Result<RobotDynState, DynError>
where
    F: FnMut(f64, &RobotDynState) -> [f64; NJ],
{
    if !damping.is_finite() {
        return Err(DynError::NonFinite("damping"));
    }
    let d = damping;
    let (v1, a1) = derivative(robot, inertia, s, &tau_of(t, s), ext, d)?;
    let s2 = advance(s, &v1, &a1, 0.5 * h);
    let (v2, a2) = derivative(robot, inertia, &s2, &tau_of(t + 0.5 * h, &s2), ext, d)?;
    let s3 = advance(s, &v2, &a2, 0.5 * h);
    let (v3, a3) = derivative(robot, inertia, &s3, &tau_of(t + 0.5 * h, &s3), ext, d)?;
    let s4 = advance(s, &v3, &a3, h);
    let (v4, a4) = derivative(robot, inertia, &s4, &tau_of(t + h, &s4), ext, d)?;
    let mut dv = [0.0; NDOF];
    let mut da = [0.0; NDOF];
    for i in 0..NDOF {
        dv[i] = (v1[i] + 2.0 * (v2[i] + v3[i]) + v4[i]) / 6.0;
        da[i] = (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i]) / 6.0;
    }
    Ok(advance(s, &dv, &da, h))
}

/// Kinetic energy, momenta and centre of mass of the robot, from the body velocities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Momenta {
    /// Total kinetic energy (J).
    pub kinetic_energy: f64,
    /// Total linear momentum in F (kg m/s).
    pub linear: DVec2,
    /// Total angular momentum about the origin of F (kg m^2/s).
    pub angular: f64,
    /// Centre of mass of the robot system in F (m).
    pub com: DVec2,
    /// Total mass (kg).
    pub mass: f64,
}

impl Momenta {
    /// Velocity of the system's centre of mass (m/s).
    pub fn com_velocity(&self) -> DVec2 {
        self.linear / self.mass
    }

    /// Angular momentum about the system's centre of mass (kg m^2/s), the `l_c` of
    /// `float_shared::kinematics::free_base_rates`.
    pub fn angular_about_com(&self) -> f64 {
        self.angular - cross(self.com, self.linear)
    }
}

/// Kinetic energy and linear and angular momentum (about the origin of F), summed over
/// the bodies from their velocities as given by `body_frames` (independent of the mass
/// matrix).
pub fn momenta(robot: &RobotModel, inertia: &RobotInertia, s: &RobotDynState) -> Momenta {
    let frames = body_frames(robot, &s.base, &s.base_twist(), &s.q, &s.qd);
    let mut ke = 0.0;
    let mut p = DVec2::ZERO;
    let mut l = 0.0;
    let mut mc = DVec2::ZERO;
    let mut mass = 0.0;
    for (b, (f, t)) in frames.iter().enumerate() {
        let mp = &inertia.bodies[b];
        let c = f.transform(mp.com);
        let v = t.velocity_at(c - f.p);
        ke += 0.5 * (mp.mass * v.length_squared() + mp.inertia * t.omega * t.omega);
        p += mp.mass * v;
        l += mp.mass * cross(c, v) + mp.inertia * t.omega;
        mc += mp.mass * c;
        mass += mp.mass;
    }
    Momenta {
        kinetic_energy: ke,
        linear: p,
        angular: l,
        com: mc / mass,
        mass,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use float_shared::scenario::Scenario;

    /// The block solve against a dense Cholesky, on the robot's mass matrix at several
    /// postures; and an indefinite matrix is refused.
    #[test]
    fn the_arrow_solve_matches_a_dense_cholesky() {
        let sc = Scenario::default_l_assembly().unwrap();
        let r = &sc.model.robot;
        let ri = RobotInertia::bare(r);
        let mut worst: f64 = 0.0;
        for k in 0..20 {
            let x = k as f64;
            let s = RobotDynState {
                base: Pose::new(0.1 * x, -0.2 * x, 0.37 * x),
                base_vel: [0.0; 3],
                q: [0.3 * x, -0.5 + 0.1 * x, 0.2, -0.4 * x, 0.9, -0.1 * x],
                qd: [0.0; NJ],
            };
            let m = mass_matrix(r, &ri, &s);
            for i in 0..3 {
                for j in 0..3 {
                    assert_eq!(m[(3 + i, 6 + j)], 0.0, "the arms couple");
                }
            }
            let rhs = GenVector::from_fn(|i, _| (1.0 + i as f64 * x).sin());
            let a = solve_arrow(&m, &rhs).unwrap();
            let b = Cholesky::new(m).unwrap().solve(&rhs);
            worst = worst.max((a - b).norm() / b.norm());
        }
        assert!(worst < 1e-13, "relative difference {worst:e}");
        let mut bad = MassMatrix::identity();
        bad[(7, 7)] = -1.0;
        assert!(solve_arrow(&bad, &GenVector::zeros()).is_none());
        bad[(7, 7)] = f64::NAN;
        assert!(solve_arrow(&bad, &GenVector::zeros()).is_none());
    }
}
