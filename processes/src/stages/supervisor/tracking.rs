//! Tracking the plan of a propulsion: feedforward (the cubic's acceleration) plus PD
//! feedback on the estimated `X_RS`, allocated to the nozzles, the feedback scaled down
//! when the nozzles cannot give it.

use float_shared::alloc::allocate;
use float_shared::geom::{rotate, wrap_angle};
use float_shared::kinematics::NJ;
use float_shared::plan::{Motion, Propulsion, Segment};
use float_shared::wire::Estimate;
use glam::DVec2;

use super::Supervisor;

impl Supervisor {
    /// The propulsion segment of the current plan.
    pub(super) fn propulsion(&self) -> Option<&Segment> {
        self.plan
            .as_ref()?
            .segments
            .iter()
            .find(|s| matches!(s.motion, Motion::Propel(_)))
    }

    /// Keeps tracking the end of the propulsion (its final velocity) while waiting.
    pub(super) fn track_last(&mut self, t: f64, est: &Estimate) {
        if let Some(seg) = self.propulsion().cloned() {
            self.track(seg.t1, &seg, est, (t - seg.t1).max(0.0));
        }
    }

    /// Feedforward plus PD on `X_RS` at plan time `tp`, extrapolated `extra` seconds at the
    /// final velocity past the end.
    pub(super) fn track(&mut self, tp: f64, seg: &Segment, est: &Estimate, extra: f64) {
        let Motion::Propel(p) = &seg.motion else {
            return;
        };
        let tau = tp - seg.t0;
        let mut des = [0.0; 3];
        let mut vel = [0.0; 3];
        let mut acc = [0.0; 3];
        for i in 0..3 {
            let (x, v, a) = p.cubic[i].eval(tau);
            des[i] = x + v * extra;
            vel[i] = v;
            acc[i] = if extra > 0.0 { 0.0 } else { a };
        }
        let kp = self.cfg.wn * self.cfg.wn;
        let kd = 2.0 * self.cfg.zeta * self.cfg.wn;
        let x = est.x[0];
        let xd = est.xd[0];
        let e = [des[0] - x[0], des[1] - x[1], wrap_angle(des[2] - x[2])];
        self.tracking_error = e;
        let ed = [vel[0] - xd[0], vel[1] - xd[1], vel[2] - xd[2]];
        let ff = [acc[0], acc[1], acc[2]];
        let fb = [
            kp * e[0] + kd * ed[0],
            kp * e[1] + kd * ed[1],
            kp * e[2] + kd * ed[2],
        ];
        self.nozzles = self.allocate_scaled(p, x[2], ff, fb);
        self.qd_ff = [0.0; NJ];
    }

    /// Allocates `ff + fb` (accelerations); when the nozzles cannot give it, the feedback
    /// part is scaled down until they can.
    fn allocate_scaled(&self, p: &Propulsion, theta: f64, ff: [f64; 3], fb: [f64; 3]) -> [f64; 8] {
        let th = self.sc.model.robot.thrusters();
        let try_alloc = |s: f64| {
            let a = DVec2::new(ff[0] + s * fb[0], ff[1] + s * fb[1]) * p.mass;
            let f0 = rotate(-theta, a);
            allocate(th, p.rho_c, f0, p.inertia * (ff[2] + s * fb[2]))
        };
        let mut best = try_alloc(1.0).ok();
        if best.is_none() {
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..20 {
                let mid = 0.5 * (lo + hi);
                if try_alloc(mid).is_ok() {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            best = try_alloc(lo).ok();
        }
        match best {
            Some(al) => {
                let mut n = [0.0; 8];
                n[..4].copy_from_slice(&al.nozzles[0]);
                n[4..].copy_from_slice(&al.nozzles[1]);
                n
            }
            None => [0.0; 8],
        }
    }
}
