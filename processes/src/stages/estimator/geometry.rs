//! Geometry of the units: the bulbs of each unit, the centre of mass, mass and inertia of
//! each system with the current membership, the docked pair's mass properties and model,
//! the merge of two free units at a docking and the bodies' motion from the pair's state,
//! and the measurement Jacobians of a bulb.

use float_shared::geom::{cross, perp, rotate, Pose, Twist};
use float_shared::kinematics::{self, RobotInertia, NB, NJ};
use float_shared::model::{ArmId, MassProps, RobotModel, TableId};
use glam::DVec2;
use nalgebra::{SMatrix, SVector, Vector2};

use super::filter::{all_finite, all_finite_m, jacobian, symmetrize};
use super::{Estimator, Free, MS, RS, V6, V9};

/// Mass properties of the docked pair's parts, in the base frame (robot) and the table
/// frame (table).
#[derive(Debug, Clone, Copy)]
pub(super) struct PairGeo {
    m_r: f64,
    rho_r: DVec2,
    h_r: f64,
    m_t: f64,
    com_t: DVec2,
    i_t: f64,
    /// The link-3 frame of the docked arm in the base frame.
    pub(super) link3: Pose,
}

impl PairGeo {
    fn mass(&self) -> f64 {
        self.m_r + self.m_t
    }
    /// The combined centre of mass in the base frame for the relative pose `r`.
    pub(super) fn rho(&self, r: &Pose) -> DVec2 {
        (self.rho_r * self.m_r + r.transform(self.com_t) * self.m_t) / self.mass()
    }
    /// The table frame in the base frame for the pair's state.
    pub(super) fn rel(&self, x: &V9) -> Pose {
        self.link3.compose(&rel_pose(x))
    }
    pub(super) fn inertia(&self, r: &Pose) -> f64 {
        let c = self.rho(r);
        self.h_r
            + self.m_r * (self.rho_r - c).length_squared()
            + self.i_t
            + self.m_t * (r.transform(self.com_t) - c).length_squared()
    }
}

/// The table frame in the link-3 frame of the docked arm, from the pair's state.
pub(super) fn rel_pose(x: &V9) -> Pose {
    Pose::new(x[6], x[7], x[8])
}

/// Bulb indices of each unit.
pub(super) fn unit_bulbs(u: usize) -> [usize; 2] {
    [2 * u, 2 * u + 1]
}

pub(super) fn unit_of_table(t: TableId) -> usize {
    1 + t.index()
}

pub(super) fn table_of_unit(u: usize) -> TableId {
    if u == MS {
        TableId::Material
    } else {
        TableId::Assembly
    }
}

impl Estimator {
    /// RS centre of mass in F0, mass, centroidal inertia, at joint angles `q`.
    pub(super) fn robot_geo(&self, q: &[f64; NJ]) -> (DVec2, f64, f64) {
        let ri = self.members.robot_inertia(&self.model);
        let p = kinematics::posture(&self.model.robot, &ri, q);
        (p.rs_com, p.mass, p.inertia)
    }

    pub(super) fn table_geo(&self, t: TableId) -> MassProps {
        self.members.table_mass_props(&self.model, t)
    }

    /// Centre of mass in the unit's frame, mass and inertia of a unit's system.
    pub(super) fn unit_geo(&self, u: usize, q: &[f64; NJ]) -> (DVec2, f64, f64) {
        if u == RS {
            self.robot_geo(q)
        } else {
            let mp = self.table_geo(table_of_unit(u));
            (mp.com, mp.mass, mp.inertia)
        }
    }

    pub(super) fn pair_geo(&self, t: TableId, arm: ArmId, q: &[f64; NJ]) -> PairGeo {
        let (rho_r, m_r, h_r) = self.robot_geo(q);
        let mp = self.table_geo(t);
        PairGeo {
            m_r,
            rho_r,
            h_r,
            m_t: mp.mass,
            com_t: mp.com,
            i_t: mp.inertia,
            link3: kinematics::link_frames(&self.model.robot, q)[3 * arm.index() + 2],
        }
    }

    /// The docked pair's model with the current membership.
    pub(super) fn pair_model(&self, t: TableId, arm: ArmId) -> PairModel<'_> {
        PairModel {
            robot: &self.model.robot,
            arm,
            ri: self.members.robot_inertia(&self.model),
            mp_t: self.table_geo(t),
        }
    }

    /// Model bulb positions of a unit in its frame.
    pub(super) fn model_bulbs(&self, u: usize) -> [DVec2; 2] {
        let b = if u == RS {
            &self.model.robot.bulbs
        } else {
            &self.model.table(table_of_unit(u)).bulbs
        };
        [
            b.first().copied().unwrap_or_default(),
            b.get(1).copied().unwrap_or_default(),
        ]
    }
}

/// Jacobian of a free unit's bulb `c + R(theta) l` over the state (`l` = bulb - rho).
pub(super) fn jac_free(x: &V6, l: DVec2) -> SMatrix<f64, 2, 6> {
    let d = perp(rotate(x[2], l));
    let mut j = SMatrix::<f64, 2, 6>::zeros();
    j[(0, 0)] = 1.0;
    j[(1, 1)] = 1.0;
    j[(0, 2)] = d.x;
    j[(1, 2)] = d.y;
    j
}

/// Numerical Jacobian of a 2-D measurement.
pub(super) fn jac2<const N: usize>(
    x: &SVector<f64, N>,
    h: impl Fn(&SVector<f64, N>) -> DVec2,
) -> SMatrix<f64, 2, N> {
    jacobian(x, |x| {
        let p = h(x);
        Vector2::new(p.x, p.y)
    })
}

/// The docked pair from the two free units `[robot 6, table 6]`: `[c, theta0, v, L, r]`.
/// `rel` is the table frame in the base frame the latch sets (the table is moved onto it,
/// the robot stays); `None`: where the estimates put it. Linear momentum and angular
/// momentum about a fixed point are conserved (the plastic impact and the centering).
pub(super) fn merge(geo: &PairGeo, x: &SVector<f64, 12>, rel: Option<Pose>) -> V9 {
    let (cr, vr) = (DVec2::new(x[0], x[1]), DVec2::new(x[3], x[4]));
    let (ct, vt) = (DVec2::new(x[6], x[7]), DVec2::new(x[9], x[10]));
    let (th0, tht) = (x[2], x[8]);
    let base = Pose {
        p: cr - rotate(th0, geo.rho_r),
        theta: th0,
    };
    let table = Pose {
        p: ct - rotate(tht, geo.com_t),
        theta: tht,
    };
    let r = rel.unwrap_or_else(|| base.inverse().compose(&table));
    let ct_after = base.compose(&r).transform(geo.com_t);
    let m = geo.mass();
    let c = (cr * geo.m_r + ct_after * geo.m_t) / m;
    let v = (vr * geo.m_r + vt * geo.m_t) / m;
    let l_origin = x[5] + geo.m_r * cross(cr, vr) + x[11] + geo.m_t * cross(ct, vt);
    let l = l_origin - m * cross(c, v);
    V9::from_column_slice(&[c.x, c.y, th0, v.x, v.y, l, r.p.x, r.p.y, r.theta])
}

/// The docked pair's model: the robot with the table as part of link 3 of `arm`.
pub(super) struct PairModel<'a> {
    pub(super) robot: &'a RobotModel,
    pub(super) arm: ArmId,
    /// The robot's bodies (held parts in link 3), without the table.
    pub(super) ri: RobotInertia,
    /// The table system in its frame.
    pub(super) mp_t: MassProps,
}

impl PairModel<'_> {
    /// The bodies with the table (frame at `a` in link 3) lumped into link 3.
    pub(super) fn inertia(&self, a: &Pose) -> RobotInertia {
        let mut ri = self.ri;
        let b = 3 + 3 * self.arm.index();
        ri.bodies[b] = ri.bodies[b].combine(&self.mp_t.transformed(a));
        ri
    }
}

/// The robot's body frames and twists, and the table frame and its twist (at its
/// origin), from the pair's state and the joint angles and rates: the base rate from the
/// angular momentum by Eq. (6), the base velocity from the centre of mass's (Eqs. 2-3).
pub(super) fn pair_frames(
    pm: &PairModel,
    x: &V9,
    q: &[f64; NJ],
    qd: &[f64; NJ],
) -> ([(Pose, Twist); NB], Pose, Twist) {
    let a = rel_pose(x);
    let ri = pm.inertia(&a);
    let fr = kinematics::free_base_rates(pm.robot, &ri, q, qd, x[5]);
    let theta0 = x[2];
    let base = Pose {
        p: DVec2::new(x[0], x[1]) - rotate(theta0, fr.posture.rs_com),
        theta: theta0,
    };
    let twist = Twist {
        v: DVec2::new(x[3], x[4]) + rotate(theta0, fr.v_rel),
        omega: fr.omega0,
    };
    let frames = kinematics::body_frames(pm.robot, &base, &twist, q, qd);
    let (l3, tw3) = frames[3 + 3 * pm.arm.index()];
    let table = l3.compose(&a);
    let ttw = tw3.shifted(table.p - l3.p);
    (frames, table, ttw)
}

/// RS and a table system from the bodies' motion: `[c_rs, theta0, v_rs, L_rs, omega0,
/// c_t, theta_t, v_t, L_t, omega_t]`, the angular momenta about each centre of mass.
pub(super) fn systems_of(
    frames: &[(Pose, Twist); NB],
    table: &Pose,
    ttw: &Twist,
    ri: &RobotInertia,
    mp_t: &MassProps,
) -> SVector<f64, 14> {
    let rm = float_shared::kinematics::robot_motion(frames, ri);
    let (c, v, l) = (rm.com, rm.v, rm.l_c);
    let ct = table.transform(mp_t.com);
    let vt = ttw.velocity_at(ct - table.p);
    SVector::<f64, 14>::from_column_slice(&[
        c.x,
        c.y,
        frames[0].0.theta,
        v.x,
        v.y,
        l,
        frames[0].1.omega,
        ct.x,
        ct.y,
        table.theta,
        vt.x,
        vt.y,
        mp_t.inertia * ttw.omega,
        ttw.omega,
    ])
}

/// A free unit after a membership change without a docking: its frame keeps its pose
/// and motion; the centre of mass and the momentum follow the new members.
pub(super) fn refit_free(f: &mut Free, before: (DVec2, f64, f64), after: (DVec2, f64, f64)) {
    let g = |x: &V6| -> V6 {
        let th = x[2];
        let c = DVec2::new(x[0], x[1]);
        let omega = x[5] / before.2;
        let o = c - rotate(th, before.0);
        let c1 = o + rotate(th, after.0);
        let v1 = Twist {
            v: DVec2::new(x[3], x[4]),
            omega,
        }
        .velocity_at(c1 - c);
        V6::from_column_slice(&[c1.x, c1.y, th, v1.x, v1.y, after.2 * omega])
    };
    let j = jacobian(&f.x, g);
    let x = g(&f.x);
    let mut p = j * f.p * j.transpose();
    symmetrize(&mut p);
    if all_finite(&x) && all_finite_m(&p) {
        f.x = x;
        f.p = p;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use float_shared::rig::EstimatorConfig;
    use float_shared::scenario::Scenario;

    fn scenario() -> Scenario {
        Scenario::default_l_assembly().unwrap()
    }

    #[test]
    fn merge_then_split_conserves_momentum_and_the_poses() {
        let sc = scenario();
        let e = Estimator::new(&sc, &EstimatorConfig::default());
        let q = sc.initial.robot.q;
        let geo = e.pair_geo(TableId::Material, ArmId::A, &q);
        let pm = e.pair_model(TableId::Material, ArmId::A);
        let x12 = SVector::<f64, 12>::from_column_slice(&[
            1.0, 0.8, 0.3, 0.01, -0.02, 0.05, 1.6, 1.2, -0.2, -0.003, 0.004, -0.01,
        ]);
        let mut x9 = merge(&geo, &x12, None);
        let a = geo.link3.inverse().compose(&rel_pose(&x9));
        x9[6] = a.p.x;
        x9[7] = a.p.y;
        x9[8] = a.theta;
        // Linear momentum and angular momentum about the origin of F.
        let totals = |c1: DVec2, v1: DVec2, l1: f64, c2: DVec2, v2: DVec2, l2: f64| {
            let p = v1 * geo.m_r + v2 * geo.m_t;
            (
                p,
                l1 + geo.m_r * cross(c1, v1) + l2 + geo.m_t * cross(c2, v2),
            )
        };
        let (p0, l0) = totals(
            DVec2::new(x12[0], x12[1]),
            DVec2::new(x12[3], x12[4]),
            x12[5],
            DVec2::new(x12[6], x12[7]),
            DVec2::new(x12[9], x12[10]),
            x12[11],
        );
        // With the joints still and moving: the bodies' motion carries the same momenta,
        // and with the joints still the frames are where they were.
        for qd in [[0.0; NJ], [0.2, -0.1, 0.3, 0.05, 0.0, -0.2]] {
            let (frames, table, ttw) = pair_frames(&pm, &x9, &q, &qd);
            let y = systems_of(&frames, &table, &ttw, &pm.ri, &pm.mp_t);
            let (p1, l1) = totals(
                DVec2::new(y[0], y[1]),
                DVec2::new(y[3], y[4]),
                y[5],
                DVec2::new(y[7], y[8]),
                DVec2::new(y[10], y[11]),
                y[12],
            );
            assert!((p1 - p0).length() < 1e-12, "{p1} {p0}");
            assert!((l1 - l0).abs() < 1e-12, "{l1} {l0}");
            if qd[0] == 0.0 {
                for (k, j) in [(0, 0), (1, 1), (2, 2), (7, 6), (8, 7), (9, 8)] {
                    assert!((y[k] - x12[j]).abs() < 1e-12, "{k}: {} vs {}", y[k], x12[j]);
                }
            }
        }
    }
}
