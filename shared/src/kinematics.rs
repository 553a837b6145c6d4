//! Kinematics of the free-floating dual-arm robot (paper Section 2.3 and Appendix 8).
//!
//! The robot has seven bodies, indexed `0` = base, `1..=3` = links 1-3 of arm A,
//! `4..=6` = links 1-3 of arm B. Joint `k` (0-based, `0..6`) drives body `k + 1`; the joint
//! angles are relative (`q = [q1A, q2A, q3A, q1B, q2B, q3B]`).
//!
//! Everything here is computed in the base frame F0 first (the geometry relative to the
//! base does not depend on the base pose) and rotated into F where needed. Held
//! workpieces are lumped into the link-3 bodies by the caller ([`RobotInertia`]).

use glam::DVec2;

use crate::geom::{cross, perp, rotate, Pose, Twist};
use crate::model::{ArmId, MassProps, RobotModel};

/// Number of revolute joints.
pub const NJ: usize = 6;
/// Number of rigid bodies of the robot.
pub const NB: usize = 7;
/// Output names of the robot's bodies, in body order.
pub const BODY_NAMES: [&str; NB] = ["base", "A1", "A2", "A3", "B1", "B2", "B3"];

/// Mass properties of the seven robot bodies, each in its own frame (the base in F0, each
/// link in its link frame). Link 3 of an arm includes the parts its gripper holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotInertia {
    /// Per body, in body order.
    pub bodies: [MassProps; NB],
}

impl RobotInertia {
    /// The bare robot (nothing held).
    pub fn bare(robot: &RobotModel) -> Self {
        let mut bodies = [MassProps::default(); NB];
        bodies[0] = MassProps {
            mass: robot.base.mass,
            com: robot.base.com,
            inertia: robot.base.inertia,
        };
        for arm in ArmId::BOTH {
            for (i, l) in robot.arm(arm).links.iter().enumerate() {
                bodies[1 + 3 * arm.index() + i] = MassProps {
                    mass: l.mass,
                    com: l.com,
                    inertia: l.inertia,
                };
            }
        }
        Self { bodies }
    }

    /// Total mass (kg).
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.mass).sum()
    }
}

/// The robot's geometry at one posture, in F0.
#[derive(Debug, Clone, Copy)]
pub struct Posture {
    /// Link frames in F0 (index = joint index: joint k's frame is link k+1's frame).
    pub links: [Pose; NJ],
    /// Centres of mass of the seven bodies in F0.
    pub com: [DVec2; NB],
    /// Centre of mass of the whole robot system in F0.
    pub rs_com: DVec2,
    /// Total mass (kg).
    pub mass: f64,
    /// Centroidal inertia of the robot system with these joint angles (kg m^2).
    pub inertia: f64,
}

/// Link frames in F0 for joint angles `q`.
#[inline]
pub fn link_frames(robot: &RobotModel, q: &[f64; NJ]) -> [Pose; NJ] {
    let mut out = [Pose::IDENTITY; NJ];
    for arm in ArmId::BOTH {
        let m = robot.arm(arm);
        let j0 = 3 * arm.index();
        let mut p = m.shoulder;
        let mut a = m.zero_angle;
        for i in 0..3 {
            a += q[j0 + i];
            out[j0 + i] = Pose { p, theta: a };
            let (s, c) = a.sin_cos();
            p += DVec2::new(c, s) * m.links[i].length;
        }
    }
    out
}

/// The posture's geometry: link frames, centres of mass and the system's inertia.
pub fn posture(robot: &RobotModel, inertia: &RobotInertia, q: &[f64; NJ]) -> Posture {
    let links = link_frames(robot, q);
    let mut com = [DVec2::ZERO; NB];
    com[0] = inertia.bodies[0].com;
    for k in 0..NJ {
        com[k + 1] = links[k].transform(inertia.bodies[k + 1].com);
    }
    let mass = inertia.total_mass();
    let rs_com = com
        .iter()
        .zip(inertia.bodies.iter())
        .map(|(c, b)| *c * b.mass)
        .sum::<DVec2>()
        / mass;
    let inertia_c = com
        .iter()
        .zip(inertia.bodies.iter())
        .map(|(c, b)| b.inertia + b.mass * (*c - rs_com).length_squared())
        .sum();
    Posture {
        links,
        com,
        rs_com,
        mass,
        inertia: inertia_c,
    }
}

/// Whether joint `k` moves body `b` (the body is in joint k's arm, at or beyond it).
#[inline]
pub fn joint_moves(k: usize, b: usize) -> bool {
    b >= 1 && (b - 1) / 3 == k / 3 && (b - 1) % 3 >= k % 3
}

/// Rates of the free-floating base during self motion, in F0 axes (Eqs. 1-6).
#[derive(Debug, Clone, Copy)]
pub struct FreeBaseRates {
    /// Base angular rate (rad/s): Eq. (6) solved for `theta0_dot`.
    pub omega0: f64,
    /// Velocity of the base origin minus the velocity of the system's centre of mass, in
    /// F0 axes (m/s): Eqs. (2)-(3).
    pub v_rel: DVec2,
    /// The geometry at this posture.
    pub posture: Posture,
}

/// Solves the momentum equations of the free-floating robot for the base rates.
///
/// `l_c` is the angular momentum about the system's centre of mass (constant during free
/// motion). Linear momentum fixes the centre-of-mass velocity; the base velocity follows
/// from the centre-of-mass constraint.
pub fn free_base_rates(
    robot: &RobotModel,
    inertia: &RobotInertia,
    q: &[f64; NJ],
    qd: &[f64; NJ],
    l_c: f64,
) -> FreeBaseRates {
    let posture = posture(robot, inertia, q);
    // u_b: velocity of body b's COM due to the joint rates alone (base at rest), F0 axes.
    let mut u = [DVec2::ZERO; NB];
    let mut s = [0.0; NB];
    for arm in 0..2 {
        for i in 0..3 {
            let b = 1 + 3 * arm + i;
            let mut ub = DVec2::ZERO;
            let mut sb = 0.0;
            for k in 0..=i {
                let j = 3 * arm + k;
                ub += qd[j] * perp(posture.com[b] - posture.links[j].p);
                sb += qd[j];
            }
            u[b] = ub;
            s[b] = sb;
        }
    }
    let mut h = 0.0;
    let mut coupling = 0.0;
    let mut ubar = DVec2::ZERO;
    for b in 0..NB {
        let mp = &inertia.bodies[b];
        let d = posture.com[b] - posture.rs_com;
        h += mp.inertia + mp.mass * d.length_squared();
        coupling += mp.mass * cross(d, u[b]) + mp.inertia * s[b];
        ubar += u[b] * mp.mass;
    }
    ubar /= posture.mass;
    let omega0 = (l_c - coupling) / h;
    let v_rel = -omega0 * perp(posture.rs_com) - ubar;
    FreeBaseRates {
        omega0,
        v_rel,
        posture,
    }
}

/// Pose of the gripper frame of `arm` in F0.
pub fn gripper_in_base(robot: &RobotModel, links: &[Pose; NJ], arm: ArmId) -> Pose {
    links[3 * arm.index() + 2].compose(&robot.arm(arm).gripper)
}

/// Velocity Jacobian map of a point (paper Eq. 31, counter-clockwise convention): the
/// rates `(v_B1, omega)` of the point at offset `r` from the reference point, as a
/// function of the reference rates `(v, omega)`: `[[1, 0, -r_y], [0, 1, r_x], [0, 0, 1]]`.
pub fn point_jacobian(r: DVec2) -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::new(1.0, 0.0, -r.y, 0.0, 1.0, r.x, 0.0, 0.0, 1.0)
}

/// Inertia matrix of a rigid body (Eq. 32) for coordinates `(x*, y*, theta)`.
pub fn inertia_matrix(mass: f64, inertia: f64) -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(mass, mass, inertia))
}

/// Which of the two solutions of an arm's inverse kinematics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Elbow {
    /// Positive elbow angle q2 (the elbow bends counter-clockwise).
    Left,
    /// Negative elbow angle q2.
    Right,
}

/// Why an inverse-kinematics request has no solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The wrist point is farther than the arm reaches, or closer than it folds.
    #[error("the target is out of reach of arm {arm}: wrist distance {dist:.4} m, reach [{min:.4}, {max:.4}] m")]
    OutOfReach {
        /// Arm name.
        arm: &'static str,
        /// Distance from the shoulder to the required wrist point (m).
        dist: f64,
        /// Smallest reachable distance (m).
        min: f64,
        /// Largest reachable distance (m).
        max: f64,
    },
    /// Every solution violates a joint limit.
    #[error("arm {arm}: the solutions violate the joint limits (q = {q:?} deg)")]
    JointLimits {
        /// Arm name.
        arm: &'static str,
        /// The nearest solution found, degrees.
        q: [f64; 3],
    },
}

/// Inverse kinematics of one arm: joint angles that put the gripper frame of `arm` at
/// `target` (a pose in F0). With `elbow = None` the solution closest to `current` is
/// chosen. Joint angles are wrapped to `(-pi, pi]` and checked against the limits.
pub fn arm_ik(
    robot: &RobotModel,
    arm: ArmId,
    target: &Pose,
    elbow: Option<Elbow>,
    current: [f64; 3],
) -> Result<[f64; 3], IkError> {
    let m = robot.arm(arm);
    let (l1, l2) = (m.links[0].length, m.links[1].length);
    // Link-3 frame from the gripper frame.
    let link3 = target.compose(&m.gripper.inverse());
    let w = link3.p - m.shoulder;
    let dist = w.length();
    let (min, max) = ((l1 - l2).abs(), l1 + l2);
    if dist > max + 1e-12 || dist < min - 1e-12 {
        return Err(IkError::OutOfReach {
            arm: arm.name(),
            dist,
            min,
            max,
        });
    }
    let c2 = ((dist * dist - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
    let mut best: Option<([f64; 3], f64)> = None;
    let mut nearest: Option<([f64; 3], f64)> = None;
    for sign in [1.0, -1.0] {
        let want = match elbow {
            Some(Elbow::Left) => 1.0,
            Some(Elbow::Right) => -1.0,
            None => sign,
        };
        if want != sign {
            continue;
        }
        let q2 = sign * c2.acos();
        let q1 = w.y.atan2(w.x) - (l2 * q2.sin()).atan2(l1 + l2 * q2.cos()) - m.zero_angle;
        let q3 = link3.theta - m.zero_angle - q1 - q2;
        let q = [
            crate::geom::wrap_angle(q1),
            crate::geom::wrap_angle(q2),
            crate::geom::wrap_angle(q3),
        ];
        let dist_cur: f64 = q
            .iter()
            .zip(current.iter())
            .map(|(a, b)| crate::geom::wrap_angle(a - b).abs())
            .sum();
        let ok = q
            .iter()
            .zip(m.joint_limits.iter())
            .all(|(qi, [lo, hi])| *qi >= *lo - 1e-12 && *qi <= *hi + 1e-12);
        if nearest.is_none_or(|(_, d)| dist_cur < d) {
            nearest = Some((q, dist_cur));
        }
        if ok && best.is_none_or(|(_, d)| dist_cur < d) {
            best = Some((q, dist_cur));
        }
    }
    match best {
        Some((q, _)) => {
            // Unwrap towards the current posture so trajectories take the short way.
            let mut out = q;
            for i in 0..3 {
                out[i] = current[i] + crate::geom::wrap_angle(q[i] - current[i]);
                let [lo, hi] = m.joint_limits[i];
                if out[i] < lo || out[i] > hi {
                    out[i] = q[i];
                }
            }
            Ok(out)
        }
        None => Err(IkError::JointLimits {
            arm: arm.name(),
            q: nearest
                .map(|(q, _)| q)
                .unwrap_or([0.0; 3])
                .map(f64::to_degrees),
        }),
    }
}

/// Velocities of the robot's bodies in F: each body's frame pose in F and the twist at
/// its frame origin, for base pose `base`, base twist `base_twist` (at the base origin) and
/// joint rates `qd`.
pub fn body_frames(
    robot: &RobotModel,
    base: &Pose,
    base_twist: &Twist,
    q: &[f64; NJ],
    qd: &[f64; NJ],
) -> [(Pose, Twist); NB] {
    let links = link_frames(robot, q);
    let mut out = [(Pose::IDENTITY, Twist::default()); NB];
    out[0] = (*base, *base_twist);
    for arm in 0..2 {
        for i in 0..3 {
            let k = 3 * arm + i;
            let frame = base.compose(&links[k]);
            let mut v = base_twist.velocity_at(frame.p - base.p);
            let mut omega = base_twist.omega;
            for kk in 0..=i {
                let j = 3 * arm + kk;
                let jp = base.transform(links[j].p);
                v += qd[j] * perp(frame.p - jp);
                omega += qd[j];
            }
            out[k + 1] = (frame, Twist { v, omega });
        }
    }
    out
}

/// The robot's bodies in motion: each centre of mass and its velocity in F, and the
/// system's mass, centre of mass, velocity and angular momentum about it.
#[derive(Debug, Clone, Copy)]
pub struct RobotMotion {
    /// Centre of mass of each body (m).
    pub coms: [DVec2; NB],
    /// Velocity of each body's centre of mass (m/s).
    pub vels: [DVec2; NB],
    /// Total mass (kg).
    pub mass: f64,
    /// System centre of mass (m).
    pub com: DVec2,
    /// Velocity of the system centre of mass (m/s).
    pub v: DVec2,
    /// Centroidal inertia at this posture (kg m^2).
    pub inertia: f64,
    /// Angular momentum about the system centre of mass (kg m^2/s).
    pub l_c: f64,
}

/// The motion of the robot's bodies from their frames and twists ([`body_frames`]).
pub fn robot_motion(frames: &[(Pose, Twist); NB], ri: &RobotInertia) -> RobotMotion {
    let mut coms = [DVec2::ZERO; NB];
    let mut vels = [DVec2::ZERO; NB];
    let (mut mass, mut c, mut p) = (0.0, DVec2::ZERO, DVec2::ZERO);
    for b in 0..NB {
        let (pose, tw) = frames[b];
        let mp = &ri.bodies[b];
        coms[b] = pose.transform(mp.com);
        vels[b] = tw.velocity_at(coms[b] - pose.p);
        mass += mp.mass;
        c += coms[b] * mp.mass;
        p += vels[b] * mp.mass;
    }
    let com = c / mass;
    let v = p / mass;
    let (mut inertia, mut l_c) = (0.0, 0.0);
    for b in 0..NB {
        let mp = &ri.bodies[b];
        let d = coms[b] - com;
        inertia += mp.inertia + mp.mass * d.length_squared();
        l_c += mp.mass * cross(d, vels[b] - v) + mp.inertia * frames[b].1.omega;
    }
    RobotMotion {
        coms,
        vels,
        mass,
        com,
        v,
        inertia,
        l_c,
    }
}

/// Rotates a vector from F0 axes to F axes for base angle `theta0`.
#[inline]
pub fn to_f(theta0: f64, v: DVec2) -> DVec2 {
    rotate(theta0, v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use approx::assert_relative_eq;

    fn robot() -> RobotModel {
        Scenario::default_l_assembly().unwrap().model.robot
    }

    #[test]
    fn ik_round_trips_through_forward_kinematics() {
        let r = robot();
        for (arm, q) in [
            (ArmId::A, [0.3, 0.9, -0.4]),
            (ArmId::B, [-0.5, -1.1, 0.8]),
            (ArmId::A, [1.2, -0.7, 0.2]),
        ] {
            let mut qq = [0.0; NJ];
            qq[3 * arm.index()..3 * arm.index() + 3].copy_from_slice(&q);
            let g = gripper_in_base(&r, &link_frames(&r, &qq), arm);
            let sol = arm_ik(&r, arm, &g, None, q).unwrap();
            for i in 0..3 {
                assert_relative_eq!(sol[i], q[i], epsilon = 1e-9);
            }
        }
    }

    #[test]
    fn ik_out_of_reach_is_an_error() {
        let r = robot();
        let err = arm_ik(&r, ArmId::A, &Pose::new(5.0, 0.0, 0.0), None, [0.0; 3]);
        assert!(matches!(err, Err(IkError::OutOfReach { .. })));
    }

    #[test]
    fn free_base_rates_conserve_momentum() {
        // The base rates from Eqs. (2)-(6) must give the bodies' velocities a total linear
        // momentum equal to m v_c and an angular momentum about the COM equal to l_c.
        let r = robot();
        let inertia = RobotInertia::bare(&r);
        let q = [0.4, 0.8, -0.3, -0.6, -0.9, 0.5];
        let qd = [0.2, -0.3, 0.5, 0.1, 0.7, -0.4];
        let l_c = 0.37;
        let fr = free_base_rates(&r, &inertia, &q, &qd, l_c);
        let theta0 = 0.9;
        let v_c = DVec2::new(0.01, -0.02);
        let base = Pose {
            p: DVec2::new(1.0, 0.5),
            theta: theta0,
        };
        let tw = Twist {
            v: v_c + rotate(theta0, fr.v_rel),
            omega: fr.omega0,
        };
        let frames = body_frames(&r, &base, &tw, &q, &qd);
        let c = base.transform(fr.posture.rs_com);
        let mut p = DVec2::ZERO;
        let mut l = 0.0;
        for (b, (f, t)) in frames.iter().enumerate() {
            let mp = inertia.bodies[b];
            let com = f.transform(mp.com);
            let v = t.velocity_at(com - f.p);
            p += v * mp.mass;
            l += mp.mass * cross(com - c, v - v_c) + mp.inertia * t.omega;
        }
        assert_relative_eq!(p.x, fr.posture.mass * v_c.x, epsilon = 1e-12);
        assert_relative_eq!(p.y, fr.posture.mass * v_c.y, epsilon = 1e-12);
        assert_relative_eq!(l, l_c, epsilon = 1e-12);
    }

    #[test]
    fn point_jacobian_matches_finite_difference() {
        let r = DVec2::new(0.2, -0.35);
        let (v, w) = (DVec2::new(0.03, 0.01), 0.4);
        let j = point_jacobian(r);
        let out = j * nalgebra::Vector3::new(v.x, v.y, w);
        let h = 1e-6;
        let pos = |t: f64| v * t + rotate(w * t, r);
        let fd = (pos(h) - pos(-h)) / (2.0 * h);
        assert_relative_eq!(out[0], fd.x, epsilon = 1e-9);
        assert_relative_eq!(out[1], fd.y, epsilon = 1e-9);
        assert_relative_eq!(out[2], w);
    }
}
