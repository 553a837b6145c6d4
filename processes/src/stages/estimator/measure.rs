//! The measurement: the bulbs of a frame checked and gated, fused into the free units and
//! the docked pair (or fixing them when they are not known, or lost), and
//! [`Estimator::update`], which runs one frame: propagation, due events, latch, bulbs.

use float_shared::geom::{rotate, Pose};
use float_shared::model::{ArmId, TableId};
use float_shared::wire::{Bulbs, Estimate, MAX_BULBS};
use glam::DVec2;

use super::filter::{all_finite, all_finite_m, fuse_bulbs};
use super::geometry::{jac2, jac_free, unit_bulbs, unit_of_table, PairGeo};
use super::{Estimator, Free, Pair, AS, M6, M9, MS, RS, V6, V9};

impl Estimator {
    /// The bulbs of the frame that are usable: finite, plausible.
    fn usable(&mut self, b: &Bulbs) -> [Option<(DVec2, f64)>; MAX_BULBS] {
        let mut out = [None; MAX_BULBS];
        for (i, o) in out.iter_mut().enumerate() {
            if b.valid & (1 << i) == 0 {
                self.counters.bulbs_lost += 1;
                continue;
            }
            let [x, y] = b.pos[i];
            let s = b.sigma[i];
            let ok = x.is_finite()
                && y.is_finite()
                && x.abs() < 1e3
                && y.abs() < 1e3
                && s.is_finite()
                && s > 0.0
                && s < 1.0;
            if ok {
                *o = Some((DVec2::new(x, y), s));
            } else {
                self.counters.rejected += 1;
            }
        }
        out
    }

    /// A 2-bulb fix of a unit's frame: its pose in F, or `None` when the two readings do
    /// not look like the unit (distance between them off by more than `tol`).
    fn fix(&self, u: usize, z: [(DVec2, f64); 2], tol: f64) -> Option<Pose> {
        let [b0, b1] = self.model_bulbs(u);
        let (dm, dz) = (b1 - b0, z[1].0 - z[0].0);
        if dm.length() < 1e-6 || (dz.length() - dm.length()).abs() > tol {
            return None;
        }
        let theta = dz.y.atan2(dz.x) - dm.y.atan2(dm.x);
        let o = 0.5 * ((z[0].0 - rotate(theta, b0)) + (z[1].0 - rotate(theta, b1)));
        Some(Pose { p: o, theta })
    }

    /// A new free filter of unit `u` from a fix; the rates are the scenario's initial
    /// ones the first time, else `keep` (whose rate covariance is inflated).
    fn init_free(&mut self, u: usize, pose: Pose, sigma: f64, keep: Option<&Free>) {
        let q = self.q_meas;
        let (rho, _, inertia) = self.unit_geo(u, &q);
        let [b0, b1] = self.model_bulbs(u);
        let d = (b1 - b0).length().max(0.05);
        // Continue the unwrapped angle of the filter, or the scenario's initial one.
        let reference = match keep {
            Some(k) => k.x[2],
            None => self.initial_angles[u],
        };
        let theta = reference + float_shared::geom::wrap_angle(pose.theta - reference);
        let c = pose.p + rotate(theta, rho);
        let (sv, sw) = self.opts.initial_rate_sigma;
        let mut x = V6::zeros();
        x[0] = c.x;
        x[1] = c.y;
        x[2] = theta;
        let mut p = M6::zeros();
        p[(0, 0)] = 4.0 * sigma * sigma;
        p[(1, 1)] = 4.0 * sigma * sigma;
        p[(2, 2)] = 8.0 * sigma * sigma / (d * d);
        match keep {
            Some(k) => {
                x[3] = k.x[3];
                x[4] = k.x[4];
                x[5] = k.x[5];
                p[(3, 3)] = k.p[(3, 3)] + sv * sv;
                p[(4, 4)] = k.p[(4, 4)] + sv * sv;
                p[(5, 5)] = k.p[(5, 5)] + (sw * inertia).powi(2);
            }
            None => {
                // The scenario's initial rates the first time; at rest after a loss.
                let [vx, vy, w] = if self.fixed_once[u] {
                    [0.0; 3]
                } else {
                    self.initial_rates[u]
                };
                x[3] = vx;
                x[4] = vy;
                x[5] = w * inertia;
                p[(3, 3)] = sv * sv;
                p[(4, 4)] = sv * sv;
                p[(5, 5)] = (sw * inertia).powi(2);
            }
        }
        if all_finite(&x) && all_finite_m(&p) {
            self.free[u] = Some(Free { x, p });
            self.fixed_once[u] = true;
        }
    }

    /// Fuses the bulbs `z` of time `t` into free unit `u`: each gated against the
    /// prediction, then the accepted ones; the unit is fixed from its bulbs if it is not
    /// known, and re-fixed after `reset_after` ticks of rejection.
    fn measure_free(&mut self, u: usize, z: &[Option<(DVec2, f64)>; MAX_BULBS], t: u64) {
        let idx = unit_bulbs(u);
        let zs = [z[idx[0]], z[idx[1]]];
        let n_valid = zs.iter().flatten().count();
        let Some(f) = self.free[u].clone() else {
            if let [Some(a), Some(b)] = zs {
                let tol = 10.0 * a.1.max(b.1) + 0.005;
                if let Some(pose) = self.fix(u, [a, b], tol) {
                    self.init_free(u, pose, a.1.max(b.1), None);
                    self.last_seen[u] = Some(t);
                    self.counters.bulbs_used += 2;
                }
            }
            return;
        };
        let q = self.q_meas;
        let (rho, _, _) = self.unit_geo(u, &q);
        let bulbs = self.model_bulbs(u);
        let h = |x: &V6, b: DVec2| -> DVec2 { DVec2::new(x[0], x[1]) + rotate(x[2], b - rho) };
        let (mut x, mut p) = (f.x, f.p);
        // Gate every bulb against the prediction first.
        let gate = self.cfg.outlier_sigma * self.cfg.outlier_sigma;
        let (used, outliers) = fuse_bulbs(&mut x, &mut p, &zs, gate, |x, k| {
            (h(x, bulbs[k]), jac_free(x, bulbs[k] - rho))
        });
        self.counters.outliers += outliers;
        self.counters.bulbs_used += used;
        if used > 0 {
            self.last_seen[u] = Some(t);
            self.reject_run[u] = 0;
        } else if n_valid > 0 {
            self.reject_run[u] += 1;
        }
        if all_finite(&x) && all_finite_m(&p) {
            self.free[u] = Some(Free { x, p });
        } else {
            self.free[u] = None;
            self.counters.resets += 1;
        }
        // Persistent rejection of readings that look like the unit: the model lost it.
        if self.reject_run[u] >= self.opts.reset_after {
            if let [Some(a), Some(b)] = zs {
                let tol = 6.0 * a.1.max(b.1) + 0.002;
                if let Some(pose) = self.fix(u, [a, b], tol) {
                    let keep = self.free[u].clone();
                    self.init_free(u, pose, a.1.max(b.1), keep.as_ref());
                    self.counters.resets += 1;
                    self.reject_run[u] = 0;
                    self.last_seen[u] = Some(t);
                }
            }
        }
    }

    /// Fuses the bulbs `z` of time `t` into the docked pair, as
    /// [`Estimator::measure_free`] does for a free unit, with all four of its bulbs.
    fn measure_pair(&mut self, z: &[Option<(DVec2, f64)>; MAX_BULBS], t: u64) {
        let Some((table, arm)) = self.members.dock.map(|d| (d.table, d.arm)) else {
            return;
        };
        let u = unit_of_table(table);
        let q = self.q_meas;
        let geo = self.pair_geo(table, arm, &q);
        let rb = self.model_bulbs(RS);
        let tb = self.model_bulbs(u);
        let ids = [
            unit_bulbs(RS)[0],
            unit_bulbs(RS)[1],
            unit_bulbs(u)[0],
            unit_bulbs(u)[1],
        ];
        let zs = ids.map(|i| z[i]);
        let Some(pair) = self.pair.clone() else {
            self.fix_pair(table, arm, &geo, zs, t);
            return;
        };
        let h = |x: &V9, k: usize| -> DVec2 {
            let r = geo.rel(x);
            let rho = geo.rho(&r);
            let local = if k < 2 { rb[k] } else { r.transform(tb[k - 2]) };
            DVec2::new(x[0], x[1]) + rotate(x[2], local - rho)
        };
        let (mut x, mut p) = (pair.x, pair.p);
        let gate = self.cfg.outlier_sigma * self.cfg.outlier_sigma;
        let n_valid = zs.iter().flatten().count();
        let (used, outliers) = fuse_bulbs(&mut x, &mut p, &zs, gate, |x, k| {
            (h(x, k), jac2(x, |x| h(x, k)))
        });
        self.counters.outliers += outliers;
        self.counters.bulbs_used += used;
        if used > 0 {
            self.last_seen[RS] = Some(t);
            self.last_seen[u] = Some(t);
            self.reject_run[RS] = 0;
        } else if n_valid > 0 {
            self.reject_run[RS] += 1;
        }
        if all_finite(&x) && all_finite_m(&p) {
            self.pair = Some(Pair { table, arm, x, p });
        } else {
            self.pair = None;
            self.counters.resets += 1;
        }
        if self.reject_run[RS] >= self.opts.reset_after {
            if let [Some(_), Some(_), Some(_), Some(_)] = zs {
                // Re-fix from the bulbs, keeping the rates with their uncertainty grown.
                let old = self.pair.take();
                self.measure_pair(z, t);
                if let (Some(new), Some(old)) = (self.pair.as_mut(), old) {
                    let (sv, sw) = self.opts.initial_rate_sigma;
                    new.x[3] = old.x[3];
                    new.x[4] = old.x[4];
                    new.x[5] = old.x[5];
                    new.p[(3, 3)] = old.p[(3, 3)] + sv * sv;
                    new.p[(4, 4)] = old.p[(4, 4)] + sv * sv;
                    new.p[(5, 5)] = old.p[(5, 5)] + (sw * geo.inertia(&geo.rel(&old.x))).powi(2);
                }
                self.counters.resets += 1;
                self.reject_run[RS] = 0;
            }
        }
    }

    /// A new filter of the docked pair (`table` on `arm`) from all four of its bulbs `zs`
    /// (the robot's, then the table's), with its rates at rest (`initial_rate_sigma`).
    fn fix_pair(
        &mut self,
        table: TableId,
        arm: ArmId,
        geo: &PairGeo,
        zs: [Option<(DVec2, f64)>; 4],
        t: u64,
    ) {
        let u = unit_of_table(table);
        if let [Some(a), Some(b), Some(c), Some(d)] = zs {
            let tol = 10.0 * a.1.max(b.1).max(c.1).max(d.1) + 0.005;
            if let (Some(base), Some(tp)) = (self.fix(RS, [a, b], tol), self.fix(u, [c, d], tol)) {
                let r = base.inverse().compose(&tp);
                let rho = geo.rho(&r);
                let cm = base.transform(rho);
                let in_link3 = geo.link3.inverse().compose(&r);
                let mut x = V9::zeros();
                x[0] = cm.x;
                x[1] = cm.y;
                x[2] = base.theta;
                x[6] = in_link3.p.x;
                x[7] = in_link3.p.y;
                x[8] = in_link3.theta;
                let s = a.1.max(b.1).max(c.1).max(d.1);
                let (sv, sw) = self.opts.initial_rate_sigma;
                let mut p = M9::zeros();
                for i in [0, 1, 6, 7] {
                    p[(i, i)] = 4.0 * s * s;
                }
                p[(2, 2)] = 8.0 * s * s / 0.04;
                p[(8, 8)] = 16.0 * s * s / 0.04;
                p[(3, 3)] = sv * sv;
                p[(4, 4)] = sv * sv;
                p[(5, 5)] = (sw * geo.inertia(&r)).powi(2);
                if all_finite(&x) {
                    self.pair = Some(Pair { table, arm, x, p });
                    self.last_seen[RS] = Some(t);
                    self.last_seen[u] = Some(t);
                    self.counters.bulbs_used += 4;
                }
            }
        }
    }

    /// Advances the estimate to the frame's time and fuses its bulbs.
    pub fn update(&mut self, bulbs: &Bulbs) -> Estimate {
        let t = bulbs.stamp.tick_ns;
        if self.await_members {
            // Nothing is estimated without the membership: invalid, the supervisor holds.
            self.counters.updates += 1;
            self.stamp = bulbs.stamp;
            let mut e = self.estimate_now(t);
            e.valid = 0;
            self.last = e;
            return e;
        }
        if let Some(t0) = self.t_ns {
            if t <= t0 {
                self.counters.out_of_order += 1;
                return self.last;
            }
        }
        self.counters.updates += 1;
        let q_now = self.q_meas;
        if let Some(t0) = self.t_ns {
            let q_prev = self.q_used;
            self.propagate(t0, t, q_prev, q_now);
        }
        self.q_used = q_now;
        self.t_ns = Some(t);
        self.stamp = bulbs.stamp;
        self.apply_due(bulbs.stamp.tick);
        if let Some((arm, tick)) = self.latch_rise {
            if tick <= bulbs.stamp.tick {
                self.latch_rise = None;
                if self.members.dock.is_none() {
                    if let Some(st) = self.infer_dock(arm) {
                        if self.on_dock(&st) {
                            self.counters.latch_docks += 1;
                        }
                    }
                }
            }
        }
        let z = self.usable(bulbs);
        if self.members.dock.is_some() {
            self.measure_pair(&z, t);
            let other = match self.members.dock.map(|d| d.table) {
                Some(TableId::Material) => AS,
                _ => MS,
            };
            self.measure_free(other, &z, t);
        } else {
            for u in 0..3 {
                self.measure_free(u, &z, t);
            }
        }
        self.last = self.estimate_now(t);
        self.last
    }
}
