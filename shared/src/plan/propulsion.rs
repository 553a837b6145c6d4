//! Propulsion (`P`): cubics of `X_RS` from the current state to a target pose and rates,
//! with the nozzle allocation checked along the way; an infeasible thrust is refused or
//! the propulsion stretched, within the run's budgets.

use crate::alloc::AllocError;
use crate::geom::{wrap_angle, Pose};
use crate::kinematics;
use crate::primitives::Cubic;
use crate::scenario::limits::{MAX_INTEGRATION_STEPS, MAX_SIMULATED_TIME};
use crate::scenario::OnInfeasible;

use super::run::Planner;
use super::{Motion, PlanError, Propulsion};

/// The end state of a propulsion of a given duration: `X_RS` and its rates.
pub(super) type PropulsionTarget = Result<(Pose, [f64; 3]), PlanError>;

impl<'a> Planner<'a> {
    /// Plans a `P` step: a propulsion of requested `duration` to the pose `to` with the
    /// rates `rates`.
    pub(super) fn propulsion_step(
        &mut self,
        to: &Pose,
        rates: &[f64; 3],
        duration: f64,
    ) -> Result<String, PlanError> {
        self.require_free("propulsion")?;
        let target = (*to, *rates);
        let (t, req) = self.propel(duration, &mut |_, _| Ok(target))?;
        Ok(format!(
            "propulsion {t:.2} s{} to X_RS = ({:.3}, {:.3}, {:.2} deg)",
            stretched(t, req),
            to.p.x,
            to.p.y,
            to.theta.to_degrees()
        ))
    }

    /// Plans a propulsion of requested duration `req` to the state `target(T)` (pose and
    /// rates of `X_RS` for a propulsion of duration `T`); stretches or refuses it when the
    /// nozzles cannot give the thrust. Returns the planned and the requested duration.
    pub(super) fn propel(
        &mut self,
        req: f64,
        target: &mut dyn FnMut(&Self, f64) -> PropulsionTarget,
    ) -> Result<(f64, f64), PlanError> {
        let rs = self.world.rs(self.model);
        let ri = self.world.robot_inertia(self.model);
        let posture = kinematics::posture(&self.model.robot, &ri, &self.world.robot.q);
        let build = |pl: &Self,
                     t: f64,
                     target: &mut dyn FnMut(&Self, f64) -> PropulsionTarget|
         -> Result<Propulsion, PlanError> {
            let (to, rates) = target(pl, t)?;
            // Take the short way round to the target orientation.
            let th1 = rs.theta + wrap_angle(to.theta - rs.theta);
            Ok(Propulsion {
                cubic: [
                    Cubic::hermite(rs.com.x, rs.v.x, to.p.x, rates[0], t),
                    Cubic::hermite(rs.com.y, rs.v.y, to.p.y, rates[1], t),
                    Cubic::hermite(rs.theta, rs.omega, th1, rates[2], t),
                ],
                rho_c: posture.rs_com,
                mass: rs.mass,
                inertia: rs.inertia,
                requested: req,
            })
        };
        let feasible =
            |pl: &Self, p: &Propulsion, t: f64, dt: f64| -> Result<(), (f64, AllocError)> {
                let n = (t / dt).ceil().max(1.0) as usize;
                for i in 0..=n {
                    let tau = t * i as f64 / n as f64;
                    p.allocation(pl.model, tau).map_err(|e| (tau, e))?;
                }
                Ok(())
            };
        let fine = self.settings.integration_step;
        let coarse = (fine * 10.0).max(0.01);
        // The budgets bound the search: no candidate beyond what the scenario has left.
        let left = self.time_left().min(self.integration_left());
        if req > left {
            return Err(self.err(format!(
                "a propulsion of {req:.2} s is more than the {left:.2} s the scenario has left ({MAX_SIMULATED_TIME} s of simulated time, {MAX_INTEGRATION_STEPS:e} integration steps)"
            )));
        }
        let p = build(self, req, target)?;
        let (t, p) = match feasible(self, &p, req, fine) {
            Ok(()) => (req, p),
            Err((tau, e)) => {
                if self.settings.on_infeasible_thrust == OnInfeasible::Refuse {
                    return Err(self.err(format!(
                        "the cubic propulsion of {req:.2} s asks at t = {tau:.2} s for {e}; lengthen it or set on_infeasible_thrust = \"stretch\""
                    )));
                }
                let max_setting = self.settings.max_propulsion_duration;
                let max = max_setting.min(left);
                let mut lo = req;
                let mut hi = req;
                let ok = |pl: &Self,
                          t: f64,
                          target: &mut dyn FnMut(&Self, f64) -> PropulsionTarget|
                 -> Result<bool, PlanError> {
                    let p = build(pl, t, target)?;
                    Ok(feasible(pl, &p, t, coarse).is_ok() && feasible(pl, &p, t, fine).is_ok())
                };
                loop {
                    hi *= 1.25;
                    if hi > max && max < max_setting {
                        return Err(self.err(format!(
                            "no feasible propulsion within the {max:.2} s the scenario has left ({MAX_SIMULATED_TIME} s of simulated time, {MAX_INTEGRATION_STEPS:e} integration steps; requested {req:.2} s): {e}"
                        )));
                    }
                    if hi > max {
                        return Err(self.err(format!(
                            "no feasible propulsion up to max_propulsion_duration = {max} s (requested {req:.2} s): {e}"
                        )));
                    }
                    if ok(self, hi, target)? {
                        break;
                    }
                    lo = hi;
                }
                while hi - lo > 1e-3 {
                    let mid = 0.5 * (lo + hi);
                    if ok(self, mid, target)? {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                (hi, build(self, hi, target)?)
            }
        };
        self.integrate_for(t)?;
        self.push(Motion::Propel(p), t)?;
        Ok((t, req))
    }
}

/// The note of a stretched propulsion for a summary (empty if not stretched).
pub(super) fn stretched(t: f64, req: f64) -> String {
    if t > req {
        format!(" (stretched from {req:.2} s)")
    } else {
        String::new()
    }
}
