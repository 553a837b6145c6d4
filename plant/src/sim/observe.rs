//! The ground truth at the physics rate: what [`PlantSim::step_observed`] shows its
//! observer after every physics step.

use float_shared::wire::{Stamp, Truth, TruthBody, MAX_BODIES};
use glam::DVec2;

use super::PlantSim;
use crate::dynamics::Momentum;

/// The simulation after one physics step of [`PlantSim::step_observed`] (its events
/// included), read-only, and what the thrusters did over that step.
///
/// Nothing is computed until asked: [`truth`](Self::truth) and
/// [`bodies_into`](Self::bodies_into) sum the bodies then. The tick counter is still the
/// one of the period being integrated ([`PlantSim::tick`]); the time is
/// [`t`](Self::t), not [`PlantSim::time`].
#[derive(Debug, Clone, Copy)]
pub struct PhysicsStep<'a> {
    sim: &'a PlantSim,
    /// Index of the physics step in its control period, `0..rig.substeps()`.
    pub index: usize,
    /// Simulated time at the end of the step (s).
    pub t: f64,
    /// The step's length (s).
    pub h: f64,
    /// Each thruster's impulse over the step: its force integrated in F (N s) and the
    /// moment of it about the origin of F (N m s). It is exactly what the thrust added
    /// to the robot's momentum over the step (the integrator's own sums).
    pub thrust_impulse: [Momentum; 2],
}

impl<'a> PhysicsStep<'a> {
    pub(super) fn new(
        sim: &'a PlantSim,
        index: usize,
        t: f64,
        h: f64,
        thrust_impulse: [Momentum; 2],
    ) -> Self {
        Self {
            sim,
            index,
            t,
            h,
            thrust_impulse,
        }
    }

    /// The simulation at the end of the step (robot state, world, events so far...).
    pub fn sim(&self) -> &'a PlantSim {
        self.sim
    }

    /// Each thruster's average force over the step, in F (N), as in [`Truth::thrust`].
    pub fn thrust_force(&self) -> [DVec2; 2] {
        self.thrust_impulse.map(|i| i.linear / self.h)
    }

    /// Each thruster's average moment about the origin of F over the step (N m).
    pub fn thrust_moment(&self) -> [f64; 2] {
        self.thrust_impulse.map(|i| i.angular / self.h)
    }

    /// Every body as in [`Truth::bodies`]; returns the count.
    pub fn bodies_into(&self, out: &mut [TruthBody; MAX_BODIES]) -> usize {
        self.sim.bodies_into(out)
    }

    /// The ground truth at the end of the step: the bodies and latch bits as
    /// [`PlantSim::truth`] gives them, `thrust` the average over this step; the stamp
    /// has the tick of the period being integrated and `tick_ns` the time of the step's
    /// end (ns, rounded), `sent_ns` 0.
    pub fn truth(&self) -> Truth {
        let mut t = Truth {
            stamp: Stamp {
                tick: self.sim.tick(),
                tick_ns: (self.t * 1e9).round() as u64,
                sent_ns: 0,
            },
            t_s: self.t,
            latched: self.sim.latched_bits(),
            thrust: self.thrust_force().map(|f| [f.x, f.y]),
            systems: super::frames::system_values(self.sim.model(), &self.sim.world()),
            ..Truth::default()
        };
        t.n = self.bodies_into(&mut t.bodies) as u32;
        t
    }
}
