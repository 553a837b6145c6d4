//! What the estimator gives: each system's rates and variances from the free units and
//! the docked pair, the [`Estimate`] with its validity, and the estimate as a [`World`].

use float_shared::geom::{perp, rotate, Pose, Twist};
use float_shared::kinematics::{self, NJ};
use float_shared::model::TableId;
use float_shared::wire::Estimate;
use float_shared::world::{RobotState, TableState, World};
use glam::DVec2;
use nalgebra::SVector;

use super::filter::jacobian;
use super::geometry::{pair_frames, systems_of, unit_of_table};
use super::{Estimator, RS, UNKNOWN_VAR, V9};

impl Estimator {
    /// The estimate as a [`World`] (base and table poses and twists, joint angles and
    /// rates, membership), e.g. for planning from it. `None` until RS, MS and AS are all
    /// initialized.
    pub fn world(&self) -> Option<World> {
        let sys = self.systems_now()?;
        let mut w = self.members.clone();
        let q = self.q_meas;
        let qd = self.joints.map(|j| j.qd);
        let geo = self.robot_geo(&q);
        let rs = sys[RS];
        let theta0 = rs[2];
        let base = Pose {
            p: DVec2::new(rs[0], rs[1]) - rotate(theta0, geo.0),
            theta: theta0,
        };
        // The base twist from the centre of mass velocity, the base rate and the joint
        // rates (Eqs. 2-3): v_rel = -omega0 perp(rho) - u_bar.
        let fr = kinematics::free_base_rates(
            &self.model.robot,
            &self.members.robot_inertia(&self.model),
            &q,
            &qd,
            0.0,
        );
        let v_rel = fr.v_rel + (fr.omega0 - rs[5]) * perp(fr.posture.rs_com);
        w.robot = RobotState {
            base,
            twist: Twist {
                v: DVec2::new(rs[3], rs[4]) + rotate(theta0, v_rel),
                omega: rs[5],
            },
            q,
            qd,
        };
        for t in TableId::BOTH {
            let s = sys[unit_of_table(t)];
            let mp = self.members.table_mass_props(&self.model, t);
            let pose = Pose {
                p: DVec2::new(s[0], s[1]) - rotate(s[2], mp.com),
                theta: s[2],
            };
            w.tables[t.index()] = TableState {
                pose,
                twist: Twist::new(s[3], s[4], s[5]).shifted(pose.p - DVec2::new(s[0], s[1])),
            };
        }
        Some(w)
    }

    /// `[x, y, theta, vx, vy, omega]` per system, or `None` if one is not initialized.
    fn systems_now(&self) -> Option<[[f64; 6]; 3]> {
        let (s, _) = self.systems_and_var();
        let mut out = [[0.0; 6]; 3];
        for u in 0..3 {
            out[u] = s[u]?;
        }
        Some(out)
    }

    #[allow(clippy::type_complexity)]
    fn systems_and_var(&self) -> ([Option<[f64; 6]>; 3], [[f64; 6]; 3]) {
        let mut s = [None; 3];
        let mut var = [[UNKNOWN_VAR; 6]; 3];
        let q = self.q_meas;
        let qd = self.joints.map(|j| j.qd);
        for u in 0..3 {
            let Some(f) = self.free[u].as_ref() else {
                continue;
            };
            let (_, _, inertia) = self.unit_geo(u, &q);
            let w_int = if u == RS {
                let ri = self.members.robot_inertia(&self.model);
                kinematics::free_base_rates(&self.model.robot, &ri, &q, &qd, 0.0).omega0
            } else {
                0.0
            };
            let x = f.x;
            s[u] = Some([x[0], x[1], x[2], x[3], x[4], x[5] / inertia + w_int]);
            for (k, v) in var[u].iter_mut().enumerate().take(5) {
                *v = f.p[(k, k)];
            }
            var[u][5] = f.p[(5, 5)] / (inertia * inertia);
        }
        if let Some(pair) = self.pair.as_ref() {
            let pm = self.pair_model(pair.table, pair.arm);
            let u = unit_of_table(pair.table);
            let f = |x: &V9| {
                let (frames, table, ttw) = pair_frames(&pm, x, &q, &qd);
                let y = systems_of(&frames, &table, &ttw, &pm.ri, &pm.mp_t);
                SVector::<f64, 12>::from_column_slice(&[
                    y[0], y[1], y[2], y[3], y[4], y[6], y[7], y[8], y[9], y[10], y[11], y[13],
                ])
            };
            let y = f(&pair.x);
            let j = jacobian(&pair.x, f);
            let py = j * pair.p * j.transpose();
            let mut a = [0.0; 6];
            let mut b = [0.0; 6];
            for k in 0..6 {
                a[k] = y[k];
                b[k] = y[6 + k];
                var[RS][k] = py[(k, k)];
                var[u][k] = py[(6 + k, 6 + k)];
            }
            s[RS] = Some(a);
            s[u] = Some(b);
        }
        (s, var)
    }

    pub(super) fn estimate_now(&self, t: u64) -> Estimate {
        let (s, var) = self.systems_and_var();
        let mut e = Estimate {
            stamp: self.stamp,
            events_applied: self.counters.events_applied as u32,
            bulbs_lost: self.counters.bulbs_lost,
            outliers: self.counters.outliers,
            ..Estimate::default()
        };
        let max_age = (self.cfg.max_age_ms * 1e6) as u64;
        for u in 0..3 {
            e.age_ns[u] = match self.last_seen[u] {
                Some(ts) => t.saturating_sub(ts),
                None => u64::MAX,
            };
            let mut ok = e.age_ns[u] <= max_age;
            match s[u] {
                Some(v) if v.iter().all(|a| a.is_finite()) => {
                    e.x[u] = [v[0], v[1], v[2]];
                    e.xd[u] = [v[3], v[4], v[5]];
                }
                _ => ok = false,
            }
            for (k, &vk) in var[u].iter().enumerate() {
                e.var[u][k] = if vk.is_finite() && vk >= 0.0 {
                    vk
                } else {
                    ok = false;
                    UNKNOWN_VAR
                };
            }
            if ok {
                e.valid |= 1 << u;
            }
        }
        for j in 0..NJ {
            let (q, qd) = (self.q_meas[j], self.joints[j].qd);
            e.q[j] = if q.is_finite() { q } else { 0.0 };
            e.qd[j] = if qd.is_finite() { qd } else { 0.0 };
        }
        e
    }
}
