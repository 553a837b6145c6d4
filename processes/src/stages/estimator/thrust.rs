//! The input model: the valve commands kept ([`Estimator::set_valves`]), the thrust
//! pulses they give over a propagation step, and their impulse on a rigid body.

use float_shared::geom::{cross, rotate};
use float_shared::wire::{ValveCommand, NOZZLES};
use glam::DVec2;

use super::Estimator;

/// The effect of thrust over a propagation step on a rigid unit.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Push {
    /// Change of the centre-of-mass velocity (F, m/s).
    pub(super) dv: DVec2,
    /// Change of the centre-of-mass position at the step's end (m).
    pub(super) dc: DVec2,
    /// Change of the angular momentum (N m s).
    pub(super) dl: f64,
    /// Change of the angle at the step's end (rad).
    pub(super) dth: f64,
    /// Variance of the velocity change (per axis) and of the momentum change.
    pub(super) var_v: f64,
    pub(super) var_l: f64,
}

impl Estimator {
    /// The valve command of the previous period (its stamp is the period's start).
    pub fn set_valves(&mut self, cmd: &ValveCommand) {
        let mut c = *cmd;
        if c.safe != 0 {
            c.on_ns = [0; NOZZLES];
        }
        if c.period_ns > 0 && c.on_ns.iter().any(|&o| o > c.period_ns) {
            self.counters.valves_clamped += 1;
            for o in c.on_ns.iter_mut() {
                *o = (*o).min(c.period_ns);
            }
        }
        if let Some(slot) = self
            .valves
            .iter_mut()
            .find(|v| v.is_some_and(|v| v.stamp.tick == c.stamp.tick))
        {
            *slot = Some(c);
            return;
        }
        // Replace the oldest.
        let k = (0..self.valves.len())
            .min_by_key(|&i| self.valves[i].map_or(0, |v| v.stamp.tick_ns.saturating_add(1)))
            .unwrap_or(0);
        self.valves[k] = Some(c);
    }

    /// The thrust pulses over `[ta, tb]` (ns): per nozzle, the overlap's duration and
    /// its mid time, as seconds before `tb`.
    pub(super) fn pulses(&self, ta: u64, tb: u64, mut out: impl FnMut(usize, f64, f64)) {
        let open = (self.opts.valve_open_ms * 1e6).max(0.0) as u64;
        let close = (self.opts.valve_close_ms * 1e6).max(0.0) as u64;
        for c in self.valves.iter().flatten() {
            for (n, &on) in c.on_ns.iter().enumerate() {
                if on == 0 {
                    continue;
                }
                let s = c.stamp.tick_ns.saturating_add(open);
                // A valve open to the end of its period and from the start of the next is
                // not closed in between: the pulse runs on into the next one.
                let runs_on = c.period_ns > 0
                    && on >= c.period_ns
                    && self
                        .valves
                        .iter()
                        .flatten()
                        .any(|d| d.stamp.tick == c.stamp.tick + 1 && d.on_ns[n] > 0);
                let e = if runs_on {
                    c.stamp
                        .tick_ns
                        .saturating_add(u64::from(c.period_ns))
                        .saturating_add(open)
                } else {
                    c.stamp
                        .tick_ns
                        .saturating_add(u64::from(on))
                        .saturating_add(close)
                };
                let (a, b) = (s.max(ta), e.min(tb));
                if b > a {
                    let d = (b - a) as f64 * 1e-9;
                    let before_end = (tb as f64 - 0.5 * (a as f64 + b as f64)) * 1e-9;
                    out(n, d, before_end);
                }
            }
        }
    }

    /// The thrust's effect on a rigid body of mass `m`, inertia `inertia`, centre of mass
    /// at `rho` in the base frame, base angle `theta`.
    pub(super) fn push(
        &self,
        ta: u64,
        tb: u64,
        theta: f64,
        rho: DVec2,
        m: f64,
        inertia: f64,
    ) -> Push {
        let mut p = Push::default();
        let th = self.model.robot.thrusters();
        self.pulses(ta, tb, |n, d, before_end| {
            let t = th[n / 4];
            let f0 = t.nozzle_directions()[n % 4] * t.max_thrust;
            let f = rotate(theta, f0);
            let moment = cross(t.position - rho, f0);
            p.dv += f * d / m;
            p.dc += f * d * before_end / m;
            p.dl += moment * d;
            p.dth += moment * d * before_end / inertia;
            let s = self.opts.thrust_sigma;
            p.var_v += (s * t.max_thrust * d / m).powi(2);
            p.var_l += (s * moment * d).powi(2);
        });
        p
    }
}
