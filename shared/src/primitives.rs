//! The assembly primitives' analytical maps (paper Section 3), in the corrected,
//! counter-clockwise form, and the trajectories the primitives follow.
//!
//! Rate vectors are the paper's `X_dot = (vx, vy, theta_dot)` of a system's centre of mass.
//! All Jacobians are [`point_jacobian`] (Eq. 31 with the counter-clockwise sign).

use glam::DVec2;
use nalgebra::{Matrix3, Vector3};

use crate::kinematics::{inertia_matrix, point_jacobian};

/// A system as the impact maps see it: mass, centroidal inertia, centre of mass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertial {
    /// Mass (kg).
    pub mass: f64,
    /// Centroidal inertia (kg m^2).
    pub inertia: f64,
    /// Centre of mass in F (m).
    pub com: DVec2,
}

/// The docking matrices of Eq. (13) (with Eq. (9) corrected to `J_P'^T`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DockMaps {
    /// `A_1d`: table rates before -> table rates after.
    pub a1: Matrix3<f64>,
    /// `A_2d`: robot rates before -> table rates after.
    pub a2: Matrix3<f64>,
    /// `A_3d`: table rates after -> robot rates after.
    pub a3: Matrix3<f64>,
}

/// Why an impact map cannot be formed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum MapError {
    /// A matrix of the map is singular (or nearly so).
    #[error("singular matrix in the {0} map")]
    Singular(&'static str),
    /// A mass would become zero or negative.
    #[error("a system would be left with no mass")]
    NoMass,
}

/// Forms the docking maps for RS `rs` docking at the point `p` (in F) with the table
/// system `ts`: a perfectly plastic impact after which the point P of RS and P' of the
/// table have the same velocity and the two systems the same angular rate (Eqs. 8-14).
pub fn dock_maps(rs: &Inertial, ts: &Inertial, p: DVec2) -> Result<DockMaps, MapError> {
    let m_rs = inertia_matrix(rs.mass, rs.inertia);
    let m_ts = inertia_matrix(ts.mass, ts.inertia);
    let jp = point_jacobian(p - rs.com);
    let jpp = point_jacobian(p - ts.com);
    let jp_inv = jp.try_inverse().ok_or(MapError::Singular("docking"))?;
    let k = jpp.transpose() * jp_inv.transpose() * m_rs;
    let s = m_ts + k * jp_inv * jpp;
    let s_inv = s.try_inverse().ok_or(MapError::Singular("docking"))?;
    Ok(DockMaps {
        a1: s_inv * m_ts,
        a2: s_inv * k,
        a3: jp_inv * jpp,
    })
}

impl DockMaps {
    /// Eq. (14): rates after docking from rates before, `(table, robot)`.
    pub fn apply(
        &self,
        ts_before: Vector3<f64>,
        rs_before: Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let ts_after = self.a1 * ts_before + self.a2 * rs_before;
        (ts_after, self.a3 * ts_after)
    }

    /// The inverse the PDK/PDR construction needs (node 3 -> node 2): the robot rates
    /// before docking that give the table rates `ts_after`, for given table rates before.
    pub fn robot_rates_for(
        &self,
        ts_before: Vector3<f64>,
        ts_after: Vector3<f64>,
    ) -> Result<Vector3<f64>, MapError> {
        let a2_inv = self
            .a2
            .try_inverse()
            .ok_or(MapError::Singular("inverse docking"))?;
        Ok(a2_inv * (ts_after - self.a1 * ts_before))
    }
}

/// Three 3x3 rate maps, in the order the paper numbers them.
pub type RateMaps = (Matrix3<f64>, Matrix3<f64>, Matrix3<f64>);

/// Pickup maps (Eqs. 17 and 21, corrected): `rs_after = A1p rs_before + A2p ts_before` and
/// `ts_after = A3p ts_before`, for workpiece `w` moving from the table system `ts` to `rs`
/// while the two are docked. `A2p` uses the vector from the table's centre of mass to the
/// workpiece's (the velocity Jacobian of `C_Wi` on the table, whose rates it multiplies).
pub fn pickup_maps(rs: &Inertial, ts: &Inertial, w: &Inertial) -> Result<RateMaps, MapError> {
    if ts.mass - w.mass <= 0.0 {
        return Err(MapError::NoMass);
    }
    let k = w.mass / (rs.mass + w.mass);
    let a1 = Matrix3::from_diagonal(&Vector3::new(1.0 - k, 1.0 - k, 1.0));
    let r = w.com - ts.com;
    let a2 = k * Matrix3::new(1.0, 0.0, -r.y, 0.0, 1.0, r.x, 0.0, 0.0, 0.0);
    let k2 = w.mass / (ts.mass - w.mass);
    let a3 = Matrix3::new(1.0, 0.0, k2 * r.y, 0.0, 1.0, -k2 * r.x, 0.0, 0.0, 1.0);
    Ok((a1, a2, a3))
}

/// Release maps (Eqs. 25 and 29, corrected): `rs_after = A1r rs_before` and
/// `ts_after = A2r ts_before + A3r rs_before`, for workpiece `w` moving from `rs` to the
/// table system `ts` while the two are docked. `A3r` uses the vector from RS's centre of
/// mass to the workpiece's (it multiplies the RS rates).
pub fn release_maps(rs: &Inertial, ts: &Inertial, w: &Inertial) -> Result<RateMaps, MapError> {
    if rs.mass - w.mass <= 0.0 {
        return Err(MapError::NoMass);
    }
    let r = w.com - rs.com;
    let k4 = w.mass / (rs.mass - w.mass);
    let a1 = Matrix3::new(1.0, 0.0, k4 * r.y, 0.0, 1.0, -k4 * r.x, 0.0, 0.0, 1.0);
    let k = w.mass / (ts.mass + w.mass);
    let a2 = Matrix3::from_diagonal(&Vector3::new(1.0 - k, 1.0 - k, 1.0));
    let a3 = k * Matrix3::new(1.0, 0.0, -r.y, 0.0, 1.0, r.x, 0.0, 0.0, 0.0);
    Ok((a1, a2, a3))
}

/// A cubic `x(tau)` on `[0, T]` meeting positions and velocities at both ends (Section 3.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cubic {
    /// Coefficients `c0 + c1 t + c2 t^2 + c3 t^3`.
    pub c: [f64; 4],
}

impl Cubic {
    /// The Hermite cubic from `(x0, v0)` to `(x1, v1)` over `t`.
    pub fn hermite(x0: f64, v0: f64, x1: f64, v1: f64, t: f64) -> Self {
        let d = x1 - x0;
        let c2 = (3.0 * d - (2.0 * v0 + v1) * t) / (t * t);
        let c3 = (-2.0 * d + (v0 + v1) * t) / (t * t * t);
        Self {
            c: [x0, v0, c2, c3],
        }
    }
    /// Position, velocity and acceleration at `t`.
    #[inline]
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        let [c0, c1, c2, c3] = self.c;
        (
            c0 + t * (c1 + t * (c2 + t * c3)),
            c1 + t * (2.0 * c2 + 3.0 * t * c3),
            2.0 * c2 + 6.0 * c3 * t,
        )
    }
}

/// Smooth rest-to-rest joint trajectories through waypoints: each leg is a quintic
/// blend `s(u) = 10u^3 - 15u^4 + 6u^5` (zero rate and acceleration at both ends).
#[derive(Debug, Clone, PartialEq)]
pub struct JointPath {
    /// Waypoints, the start first.
    pub points: Vec<[f64; 6]>,
    /// Duration of each leg (s).
    pub leg: f64,
}

impl JointPath {
    /// Total duration (s).
    pub fn duration(&self) -> f64 {
        self.leg * (self.points.len().saturating_sub(1)) as f64
    }

    /// Joint angles and rates at time `t` from the start.
    #[inline]
    pub fn eval(&self, t: f64) -> ([f64; 6], [f64; 6]) {
        let legs = self.points.len() - 1;
        if legs == 0 {
            return (self.points[0], [0.0; 6]);
        }
        let k = ((t / self.leg).floor().max(0.0) as usize).min(legs - 1);
        let u = ((t - k as f64 * self.leg) / self.leg).clamp(0.0, 1.0);
        let s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u));
        let ds = 30.0 * u * u * (1.0 - u) * (1.0 - u) / self.leg;
        let (a, b) = (&self.points[k], &self.points[k + 1]);
        let mut q = [0.0; 6];
        let mut qd = [0.0; 6];
        for j in 0..6 {
            q[j] = a[j] + (b[j] - a[j]) * s;
            qd[j] = (b[j] - a[j]) * ds;
        }
        (q, qd)
    }
}

/// Three-point Gauss-Legendre quadrature of `f` over `[a, b]` (exact for polynomials of
/// degree 5; error O(h^7) per step for smooth `f`).
#[inline]
pub fn gauss3(a: f64, b: f64, mut f: impl FnMut(f64) -> f64) -> f64 {
    const X: f64 = 0.774_596_669_241_483_4; // sqrt(3/5)
    let m = 0.5 * (a + b);
    let h = 0.5 * (b - a);
    h * (5.0 * f(m - h * X) + 8.0 * f(m) + 5.0 * f(m + h * X)) / 9.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    #[test]
    fn cubic_meets_its_end_conditions() {
        let c = Cubic::hermite(1.0, -0.2, 3.0, 0.5, 7.0);
        let (x0, v0, _) = c.eval(0.0);
        let (x1, v1, _) = c.eval(7.0);
        assert_relative_eq!(x0, 1.0);
        assert_relative_eq!(v0, -0.2);
        assert_relative_eq!(x1, 3.0, epsilon = 1e-12);
        assert_relative_eq!(v1, 0.5, epsilon = 1e-12);
    }

    #[test]
    fn gauss3_is_exact_for_quintics() {
        let f = |x: f64| 1.0 + x - 2.0 * x.powi(3) + 0.5 * x.powi(5);
        let exact = |x: f64| x + x * x / 2.0 - x.powi(4) / 2.0 + x.powi(6) / 12.0;
        assert_relative_eq!(
            gauss3(-0.3, 1.7, f),
            exact(1.7) - exact(-0.3),
            epsilon = 1e-12
        );
    }

    fn inertial() -> impl Strategy<Value = Inertial> {
        (0.5f64..40.0, 0.01f64..2.0, -2.0f64..2.0, -2.0f64..2.0).prop_map(|(m, i, x, y)| Inertial {
            mass: m,
            inertia: i,
            com: DVec2::new(x, y),
        })
    }
    fn rates() -> impl Strategy<Value = Vector3<f64>> {
        (-0.5f64..0.5, -0.5f64..0.5, -1.0f64..1.0).prop_map(|(a, b, c)| Vector3::new(a, b, c))
    }

    /// Linear momentum and angular momentum about the origin of a rigid system.
    fn momentum(s: &Inertial, x: &Vector3<f64>) -> (DVec2, f64) {
        let v = DVec2::new(x[0], x[1]);
        (
            v * s.mass,
            s.mass * crate::geom::cross(s.com, v) + s.inertia * x[2],
        )
    }
    fn energy(s: &Inertial, x: &Vector3<f64>) -> f64 {
        0.5 * s.mass * (x[0] * x[0] + x[1] * x[1]) + 0.5 * s.inertia * x[2] * x[2]
    }

    proptest! {
        #[test]
        fn docking_conserves_momentum_and_loses_energy(rs in inertial(), ts in inertial(),
            px in -2.0f64..2.0, py in -2.0f64..2.0, xr in rates(), xt in rates()) {
            let p = DVec2::new(px, py);
            let maps = dock_maps(&rs, &ts, p).unwrap();
            let (xt1, xr1) = maps.apply(xt, xr);
            let (p0r, l0r) = momentum(&rs, &xr);
            let (p0t, l0t) = momentum(&ts, &xt);
            let (p1r, l1r) = momentum(&rs, &xr1);
            let (p1t, l1t) = momentum(&ts, &xt1);
            let scale = 1.0 + (p0r + p0t).length() + l0r.abs() + l0t.abs();
            prop_assert!(((p0r + p0t) - (p1r + p1t)).length() < 1e-9 * scale);
            prop_assert!(((l0r + l0t) - (l1r + l1t)).abs() < 1e-9 * scale);
            let e0 = energy(&rs, &xr) + energy(&ts, &xt);
            let e1 = energy(&rs, &xr1) + energy(&ts, &xt1);
            prop_assert!(e1 <= e0 * (1.0 + 1e-12) + 1e-15);
            // After docking, P moves the same on both, and the rates are equal.
            let vp_r = point_jacobian(p - rs.com) * xr1;
            let vp_t = point_jacobian(p - ts.com) * xt1;
            prop_assert!((vp_r - vp_t).norm() < 1e-9 * (1.0 + vp_r.norm()));
            // The PDK inversion recovers the robot rates.
            let back = maps.robot_rates_for(xt, xt1).unwrap();
            prop_assert!((back - xr).norm() < 1e-7 * (1.0 + xr.norm()));
        }

        #[test]
        fn pickup_and_release_change_no_velocity(rs in inertial(), ts in inertial(),
            wx in -2.0f64..2.0, wy in -2.0f64..2.0, wm in 0.01f64..0.4, x in rates()) {
            // Docked: one rigid field. Express it at each system's COM.
            let field_at = |c: DVec2, base: &Inertial| {
                let v = DVec2::new(x[0], x[1]) + x[2] * crate::geom::perp(c - base.com);
                Vector3::new(v.x, v.y, x[2])
            };
            let w = Inertial { mass: wm, inertia: 1e-4, com: DVec2::new(wx, wy) };
            let ts_big = Inertial { mass: ts.mass + wm, ..ts };
            // Pickup: the workpiece leaves ts_big for rs.
            let (a1, a2, a3) = pickup_maps(&rs, &ts_big, &w).unwrap();
            let xr = field_at(rs.com, &rs);
            let xt = field_at(ts_big.com, &rs);
            let rs_after = a1 * xr + a2 * xt;
            let ts_after = a3 * xt;
            let c_rs = (rs.com * rs.mass + w.com * wm) / (rs.mass + wm);
            let c_ts = (ts_big.com * ts_big.mass - w.com * wm) / (ts_big.mass - wm);
            prop_assert!((rs_after - field_at(c_rs, &rs)).norm() < 1e-9);
            prop_assert!((ts_after - field_at(c_ts, &rs)).norm() < 1e-9);
            // Release: the workpiece leaves rs_big for ts.
            let rs_big = Inertial { mass: rs.mass + wm, ..rs };
            let (r1, r2, r3) = release_maps(&rs_big, &ts, &w).unwrap();
            let xr = field_at(rs_big.com, &rs);
            let xt = field_at(ts.com, &rs);
            let rs_after = r1 * xr;
            let ts_after = r2 * xt + r3 * xr;
            let c_rs = (rs_big.com * rs_big.mass - w.com * wm) / (rs_big.mass - wm);
            let c_ts = (ts.com * ts.mass + w.com * wm) / (ts.mass + wm);
            prop_assert!((rs_after - field_at(c_rs, &rs)).norm() < 1e-9);
            prop_assert!((ts_after - field_at(c_ts, &rs)).norm() < 1e-9);
        }
    }
}
