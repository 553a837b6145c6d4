//! The prediction from one frame's time to the next: each free unit and the docked pair
//! coast, turn by Eq. (6) with the joints' motion and take the thrust's impulse; their
//! covariances grow by the process noise.

use float_shared::kinematics::{self, NJ};

use super::filter::{rigid_q, symmetrize};
use super::geometry::rel_pose;
use super::thrust::Push;
use super::{Estimator, Free, Pair, M6, RS};
use nalgebra::{SMatrix, SVector};

/// One propagation step: its ends (ns) and length (s), the joint angles at its end, their
/// midpoint and mean rates over it, and whether RS is actuated.
#[derive(Debug, Clone, Copy)]
struct Interval {
    ta: u64,
    tb: u64,
    dt: f64,
    q_now: [f64; NJ],
    q_mid: [f64; NJ],
    qd_avg: [f64; NJ],
    active: bool,
}

impl Estimator {
    /// Predicts every filter from `ta` to `tb` (ns), the joints moving from `q_prev` to
    /// `q_now` in between.
    pub(super) fn propagate(&mut self, ta: u64, tb: u64, q_prev: [f64; NJ], q_now: [f64; NJ]) {
        let dt = (tb - ta) as f64 * 1e-9;
        // RS is actuated (full process noise) while a valve is open or a joint moves.
        let res = std::f64::consts::TAU / self.opts.encoder_counts;
        let mut thrust = false;
        self.pulses(ta, tb, |_, _, _| thrust = true);
        let active = thrust
            || q_prev
                .iter()
                .zip(q_now.iter())
                .any(|(a, b)| (a - b).abs() > 2.5 * res);
        let mut q_mid = q_prev;
        let mut qd_avg = [0.0; NJ];
        for j in 0..NJ {
            q_mid[j] = 0.5 * (q_prev[j] + q_now[j]);
            qd_avg[j] = (q_now[j] - q_prev[j]) / dt;
        }
        let iv = Interval {
            ta,
            tb,
            dt,
            q_now,
            q_mid,
            qd_avg,
            active,
        };
        // Free units.
        for u in 0..3 {
            self.propagate_free(u, &iv);
        }
        // The docked pair.
        self.propagate_pair(&iv);
    }

    /// Free unit `u` over the step (if it is known).
    fn propagate_free(&mut self, u: usize, iv: &Interval) {
        let Interval {
            ta,
            tb,
            dt,
            q_now,
            q_mid,
            qd_avg,
            active,
        } = *iv;
        let qa = self.cfg.accel_noise;
        let qw = self.cfg.angular_noise;
        let Some(f) = self.free[u].as_ref() else {
            return;
        };
        let (mut x, mut p) = (f.x, f.p);
        let (rho, m, inertia, w_int) = if u == RS {
            let ri = self.members.robot_inertia(&self.model);
            let fr = kinematics::free_base_rates(&self.model.robot, &ri, &q_mid, &qd_avg, 0.0);
            (
                fr.posture.rs_com,
                fr.posture.mass,
                fr.posture.inertia,
                fr.omega0,
            )
        } else {
            let (c, m, i) = self.unit_geo(u, &q_now);
            (c, m, i, 0.0)
        };
        let push = if u == RS {
            let theta_mid = x[2] + 0.5 * dt * (x[5] / inertia + w_int);
            self.push(ta, tb, theta_mid, rho, m, inertia)
        } else {
            Push::default()
        };
        let scale = if u == RS && active {
            1.0
        } else {
            self.opts.coast_noise_scale
        };
        let q6 = rigid_q(dt, qa * scale, qw * scale, inertia);
        advance_rigid(&mut x, &mut p, dt, inertia, w_int, &push, &q6);
        self.free[u] = Some(Free { x, p });
    }

    /// The docked pair over the step (if it is known).
    fn propagate_pair(&mut self, iv: &Interval) {
        let Interval {
            ta,
            tb,
            dt,
            q_mid,
            qd_avg,
            active,
            ..
        } = *iv;
        let qa = self.cfg.accel_noise;
        let qw = self.cfg.angular_noise;
        let Some(pair) = self.pair.as_ref() else {
            return;
        };
        // The table is a heavier link 3: the base turns by Eq. (6) with the joints'
        // motion (the servos give way at the impact).
        let pm = self.pair_model(pair.table, pair.arm);
        let ri = pm.inertia(&rel_pose(&pair.x));
        let fr = kinematics::free_base_rates(&self.model.robot, &ri, &q_mid, &qd_avg, 0.0);
        let (rho, mass, inertia, w_int) = (
            fr.posture.rs_com,
            fr.posture.mass,
            fr.posture.inertia,
            fr.omega0,
        );
        let (mut x, mut p) = (pair.x, pair.p);
        let theta_mid = x[2] + 0.5 * dt * (x[5] / inertia + w_int);
        let push = self.push(ta, tb, theta_mid, rho, mass, inertia);
        let scale = if active {
            1.0
        } else {
            self.opts.coast_noise_scale
        };
        let q6 = rigid_q(dt, qa * scale, qw * scale, inertia);
        advance_rigid(&mut x, &mut p, dt, inertia, w_int, &push, &q6);
        // The latch holds: the relative pose only creeps.
        p[(6, 6)] += 1e-10 * dt;
        p[(7, 7)] += 1e-10 * dt;
        p[(8, 8)] += 1e-9 * dt;
        let (table, arm) = (pair.table, pair.arm);
        self.pair = Some(Pair { table, arm, x, p });
    }
}

/// Advances the rigid part of a filter's state (its first six: the centre of mass x, y,
/// the angle, the velocity vx, vy and the angular momentum L; a pair's relative pose
/// after them stays) over `dt`: it coasts, turns by `w_int` (Eq. (6), the joints' motion)
/// and takes the thrust's `push`; the covariance grows by the rigid process noise `q6` and
/// the push's own uncertainty.
fn advance_rigid<const N: usize>(
    x: &mut SVector<f64, N>,
    p: &mut SMatrix<f64, N, N>,
    dt: f64,
    inertia: f64,
    w_int: f64,
    push: &Push,
    q6: &M6,
) {
    let mut fm = SMatrix::<f64, N, N>::identity();
    fm[(0, 3)] = dt;
    fm[(1, 4)] = dt;
    fm[(2, 5)] = dt / inertia;
    *x = fm * *x;
    x[2] += w_int * dt;
    x[0] += push.dc.x;
    x[1] += push.dc.y;
    x[2] += push.dth;
    x[3] += push.dv.x;
    x[4] += push.dv.y;
    x[5] += push.dl;
    let mut qm = SMatrix::<f64, N, N>::zeros();
    qm.fixed_view_mut::<6, 6>(0, 0).copy_from(q6);
    qm[(3, 3)] += push.var_v;
    qm[(4, 4)] += push.var_v;
    qm[(5, 5)] += push.var_l;
    *p = fm * *p * fm.transpose() + qm;
    symmetrize(p);
}
