//! Docked: the robot and the table are one body until the pickup or release, and the
//! supervisor brings the table to the strategy's rates before it lets go.
//!
//! The plan's docking map predicts the table's rates after the pickup or release from the
//! rates before the docking; closed loop, the approach is off by the tracking and
//! estimation errors (a fraction of a mm/s of the robot's velocity becomes hundredths of a
//! degree per second of the table's turn), and the facility's masses and thrusts are not
//! the model's. Docked, the robot's thrusters move the table with it, so the supervisor
//! measures and corrects, up to [`SupervisorConfig::dock_corrections`] times:
//!
//! 1. **Measure**, coasting: once the joints have settled, the table's twist is fitted
//!    over `TWIST_WINDOW_S` (3 s) of estimated poses (`settle::TwistFit`), taken at the centre of
//!    mass its system has after the transfer (the point the strategy's rates are of), and
//!    carried forward to the moment it will be let go (its centre turns about the combined
//!    centre of mass meanwhile).
//! 2. Within [`RATE_TOL`] of the strategy (or out of corrections): pick up or release.
//! 3. Else **push**: the impulse that removes the error, through the combined body's mass
//!    and inertia, spread over [`PUSH_S`]; then measure again (the estimator is noisier
//!    while a valve is open, so nothing is measured during a push).
//!
//! [`SupervisorConfig::dock_corrections`]: float_shared::rig::SupervisorConfig::dock_corrections

use float_shared::alloc::allocate;
use float_shared::geom::rotate;
use float_shared::kinematics;
use float_shared::wire::Estimate;
use glam::DVec2;

use super::phase::{DockPlan, Fix};
use super::Supervisor;

/// How long a correcting push lasts (s).
pub(super) const PUSH_S: f64 = 1.0;

/// Close enough to the strategy: `(m/s, rad/s, fraction)`: the velocity within the larger
/// of 0.1 mm/s and 2.5 % of the wanted speed, the turn rate within the larger of
/// 0.01 deg/s and 2.5 % of the wanted one: half of what `float campaign` and the tests
/// count as met, and about what the fit resolves (the estimated poses drift against the
/// truth by ~0.1 mm/s and ~0.015 deg/s over a window): a tighter bound would chase the
/// estimate's error.
pub(super) const RATE_TOL: (f64, f64, f64) = (1e-4, 0.01 * std::f64::consts::PI / 180.0, 0.025);

/// From the end of the dwell to the moment the table is let go: the gripper's time and a
/// tick or two of the lift (s).
const TO_RELEASE_S: f64 = 0.35;

/// Whether an error `(e_v, e_w)` of the table's rates is within [`RATE_TOL`] of `want`.
pub(super) fn within_tolerance(want: &[f64; 3], (e_v, e_w): (DVec2, f64)) -> bool {
    let (tv, tw, frac) = RATE_TOL;
    let speed = DVec2::new(want[0], want[1]).length();
    e_v.length() <= tv.max(frac * speed) && e_w.abs() <= tw.max(frac * want[2].abs())
}

/// `omega x r` in the plane.
fn cross(omega: f64, r: DVec2) -> DVec2 {
    DVec2::new(-omega * r.y, omega * r.x)
}

/// The docked robot and table as one rigid body, from the estimate.
struct Combined {
    mass: f64,
    /// Centre of mass (granite frame).
    c: DVec2,
    inertia: f64,
    /// From the combined centre of mass to the table system's centre of mass after the
    /// transfer.
    r_after: DVec2,
    /// From the table system's centre of mass now to that after the transfer.
    to_after: DVec2,
    /// The base pose: where the thrusters are.
    base: DVec2,
    theta0: f64,
}

impl Supervisor {
    fn combined(&self, est: &Estimate, dock: &DockPlan) -> Combined {
        let m = &self.sc.model;
        let w = self.world_from(est);
        let i = 1 + dock.table.index();
        let table = w.table_mass_props(m, dock.table);
        let after = dock.after.table_mass_props(m, dock.table);
        let ri = w.robot_inertia(m);
        let post = kinematics::posture(&m.robot, &ri, &est.q);
        let c_rs = DVec2::new(est.x[0][0], est.x[0][1]);
        let c_t = DVec2::new(est.x[i][0], est.x[i][1]);
        let mass = post.mass + table.mass;
        let c = (c_rs * post.mass + c_t * table.mass) / mass;
        let to_after = rotate(est.x[i][2], after.com - table.com);
        Combined {
            mass,
            c,
            inertia: post.inertia
                + post.mass * (c_rs - c).length_squared()
                + table.inertia
                + table.mass * (c_t - c).length_squared(),
            r_after: c_t + to_after - c,
            to_after,
            base: c_rs - rotate(est.x[0][2], post.rs_com),
            theta0: est.x[0][2],
        }
    }

    /// The docked table's twist off the wanted one when it will be let go, from the
    /// fitted twist: `(velocity error (m/s), turn rate error (rad/s))`, wanted minus
    /// expected; none until the fit's window is full.
    pub(super) fn docked_error(
        &self,
        t: f64,
        est: &Estimate,
        dock: &DockPlan,
    ) -> Option<(DVec2, f64)> {
        let (tm, [vx, vy, omega]) = self.twist.twist()?;
        let b = self.combined(est, dock);
        // The after-transfer centre's velocity now, then turned on to the release.
        let v_after = DVec2::new(vx, vy) + cross(omega, b.to_after);
        let dt = (t - tm).max(0.0) + TO_RELEASE_S;
        let r_then = rotate(omega * dt, b.r_after);
        let v_then = v_after + cross(omega, r_then - b.r_after);
        Some((
            DVec2::new(dock.want[0], dock.want[1]) - v_then,
            dock.want[2] - omega,
        ))
    }

    /// The push that removes the error `(e_v, e_w)` over [`PUSH_S`]: the nozzle forces,
    /// none if they cannot be allocated even at a thousandth.
    pub(super) fn push_for(
        &self,
        est: &Estimate,
        dock: &DockPlan,
        (e_v, e_w): (DVec2, f64),
    ) -> Option<Fix> {
        let b = self.combined(est, dock);
        let alpha = e_w / PUSH_S;
        let a_c = (e_v - cross(e_w, b.r_after)) / PUSH_S;
        let rho = rotate(-b.theta0, b.c - b.base);
        let f0 = rotate(-b.theta0, a_c * b.mass);
        let th = self.sc.model.robot.thrusters();
        let t = est.stamp.tick_ns as f64 * 1e-9;
        let mut s = 1.0;
        for _ in 0..10 {
            if let Ok(al) = allocate(th, rho, f0 * s, b.inertia * alpha * s) {
                let mut nozzles = [0.0; 8];
                nozzles[..4].copy_from_slice(&al.nozzles[0]);
                nozzles[4..].copy_from_slice(&al.nozzles[1]);
                return Some(Fix::Push {
                    until: t + PUSH_S,
                    nozzles,
                });
            }
            s *= 0.5;
        }
        None
    }
}
