//! The runner: walks the steps of a scenario (or of a re-plan from an estimate), holding
//! the current world and time, and hands each step to its primitive. The planner's state
//! and bookkeeping live here: its errors and events, the impulses it records, the
//! segments it appends (each checked on the granite), and the budgets of simulated time
//! and integration steps that bound a run.

use crate::kinematics::NJ;
use crate::model::{Model, TableId};
use crate::scenario::limits::{MAX_INTEGRATION_STEPS, MAX_SIMULATED_TIME};
use crate::scenario::{Scenario, Settings, Step};
use crate::world::World;

use super::{Event, Impulse, Motion, NodeReport, Plan, PlanError, Segment, StepReport};

/// The state of a run: the world and time reached, and what has been recorded so far.
pub(super) struct Planner<'a> {
    pub(super) model: &'a Model,
    pub(super) settings: &'a Settings,
    pub(super) world: World,
    pub(super) t: f64,
    /// Start time of the run: the plan may last [`MAX_SIMULATED_TIME`] from it.
    pub(super) t_start: f64,
    /// Duration of the self motions and propulsions so far (s): at most
    /// [`MAX_INTEGRATION_STEPS`] integration steps.
    pub(super) integrated: f64,
    pub(super) step: usize,
    pub(super) primitive: &'static str,
    pub(super) segments: Vec<Segment>,
    pub(super) events: Vec<Event>,
    pub(super) nodes: Vec<NodeReport>,
    pub(super) impulses: Vec<Impulse>,
}

/// Runs a scenario. `progress` is called once per step.
pub fn run(scenario: &Scenario, progress: &mut dyn FnMut(&StepReport)) -> Result<Plan, PlanError> {
    run_from(
        &scenario.model,
        &scenario.settings,
        World::initial(scenario),
        0.0,
        &scenario.steps,
        0,
        progress,
    )
}

/// Runs `steps` from the state `world` at time `t0`; step indices in messages and
/// records start at `first`. The supervisor plans each step this way from its estimate.
///
/// The run is bounded as a scenario is ([`crate::scenario::limits`]): it stops with an
/// error past [`MAX_SIMULATED_TIME`] of simulated time or [`MAX_INTEGRATION_STEPS`]
/// integration steps of self motion and propulsion (stretched propulsions included; the
/// stretch search never looks beyond what is left), so its work and memory are bounded.
pub fn run_from(
    model: &Model,
    settings: &Settings,
    world: World,
    t0: f64,
    steps: &[Step],
    first: usize,
    progress: &mut dyn FnMut(&StepReport),
) -> Result<Plan, PlanError> {
    let mut p = Planner {
        model,
        settings,
        world,
        t: t0,
        t_start: t0,
        integrated: 0.0,
        step: first,
        primitive: "init",
        segments: Vec::new(),
        events: Vec::new(),
        nodes: Vec::new(),
        impulses: Vec::new(),
    };
    p.check_on_granite(&p.world.clone(), t0)?;
    let mut reports = Vec::new();
    let n = first + steps.len();
    for (i, st) in steps.iter().enumerate() {
        let k = first + i;
        p.step = k;
        p.primitive = st.name();
        let ts = p.t;
        p.event("start", None);
        let summary = p.run_step(st)?;
        p.event("end", None);
        let r = StepReport {
            step: k,
            of: n,
            primitive: st.name(),
            t: (ts, p.t),
            summary,
        };
        progress(&r);
        reports.push(r);
    }
    Ok(Plan {
        model: model.clone(),
        segments: p.segments,
        events: p.events,
        nodes: p.nodes,
        reports,
        impulses: p.impulses,
        end: p.world,
        t_end: p.t,
    })
}

impl<'a> Planner<'a> {
    pub(super) fn err(&self, msg: impl Into<String>) -> PlanError {
        PlanError {
            step: self.step,
            primitive: self.primitive,
            msg: msg.into(),
        }
    }

    pub(super) fn wp_name(&self, w: usize) -> &str {
        &self.model.workpieces[w].name
    }

    pub(super) fn part(&self, name: &str) -> Result<usize, PlanError> {
        self.model
            .workpiece_index(name)
            .ok_or_else(|| self.err(format!("unknown workpiece \"{name}\"")))
    }

    pub(super) fn event(&mut self, event: &'static str, node: Option<u8>) {
        let s = self.world.systems(self.model);
        self.events.push(Event {
            t: self.t,
            step: self.step,
            primitive: self.primitive,
            event,
            node,
            rates: [s.rs.rates(), s.ms.rates(), s.as_.rates()],
        });
    }

    /// Records the bodies around an impulsive change made by `f`.
    pub(super) fn impulse(&mut self, kind: &'static str, f: impl FnOnce(&mut Self)) {
        let before = self.world.bodies(self.model);
        f(self);
        let after = self.world.bodies(self.model);
        self.impulses.push(Impulse {
            t: self.t,
            step: self.step,
            kind,
            before,
            after,
        });
    }

    pub(super) fn require_free(&self, what: &str) -> Result<(), PlanError> {
        if let Some(d) = self.world.dock {
            return Err(self.err(format!(
                "{what} while docked with {} (pick up or release first)",
                d.table.system_name()
            )));
        }
        Ok(())
    }

    /// Simulated time left before [`MAX_SIMULATED_TIME`] (s).
    pub(super) fn time_left(&self) -> f64 {
        self.t_start + MAX_SIMULATED_TIME - self.t
    }

    /// Self motion and propulsion time left before [`MAX_INTEGRATION_STEPS`] (s).
    pub(super) fn integration_left(&self) -> f64 {
        MAX_INTEGRATION_STEPS * self.settings.integration_step - self.integrated
    }

    /// Counts `duration` seconds of integrated motion against the budget.
    pub(super) fn integrate_for(&mut self, duration: f64) -> Result<(), PlanError> {
        if duration
            > self.integration_left()
                + 1e-9 * MAX_INTEGRATION_STEPS * self.settings.integration_step
        {
            return Err(self.err(format!(
                "the self motions and propulsions would pass {MAX_INTEGRATION_STEPS:e} integration steps of {} s ({:.2} s), the most a scenario may take",
                self.settings.integration_step,
                MAX_INTEGRATION_STEPS * self.settings.integration_step
            )));
        }
        self.integrated += duration;
        Ok(())
    }

    /// Appends a segment and advances the world to its end; checks the granite and the
    /// simulated time.
    pub(super) fn push(&mut self, motion: Motion, duration: f64) -> Result<(), PlanError> {
        if !duration.is_finite() || duration > self.time_left() + 1e-9 {
            return Err(self.err(format!(
                "the plan would run past {MAX_SIMULATED_TIME} s of simulated time, the most a scenario may take (the step would end at t = {:.2} s)",
                self.t + duration
            )));
        }
        let seg = Segment {
            step: self.step,
            primitive: self.primitive,
            t0: self.t,
            t1: self.t + duration,
            start: self.world.clone(),
            motion,
        };
        let n = (duration / 0.1).ceil().max(1.0) as usize;
        for i in 1..=n {
            let t = seg.t0 + duration * i as f64 / n as f64;
            let w = seg.state_at(self.model, t);
            self.check_on_granite(&w, t)?;
        }
        let mut end = seg.state_at(self.model, seg.t1);
        end.robot.qd = [0.0; NJ];
        self.world = end;
        self.t = seg.t1;
        self.segments.push(seg);
        Ok(())
    }

    fn check_on_granite(&self, w: &World, t: f64) -> Result<(), PlanError> {
        let g = &self.model.granite;
        for v in &self.model.robot.base.outline {
            if !g.contains(w.robot.base.transform(*v)) {
                return Err(self.err(format!(
                    "the robot leaves the granite surface at t = {t:.3} s"
                )));
            }
        }
        for tid in TableId::BOTH {
            let pose = w.tables[tid.index()].pose;
            for v in &self.model.table(tid).outline {
                if !g.contains(pose.transform(*v)) {
                    return Err(self.err(format!(
                        "the {} table ({}) leaves the granite surface at t = {t:.3} s",
                        if tid == TableId::Material {
                            "material"
                        } else {
                            "assembly"
                        },
                        tid.system_name()
                    )));
                }
            }
        }
        Ok(())
    }

    fn run_step(&mut self, st: &Step) -> Result<String, PlanError> {
        match st {
            Step::S {
                duration,
                a,
                b,
                via,
                join,
            } => self.self_motion_step(*duration, a, b, via, join),
            Step::P {
                to,
                rates,
                duration,
            } => self.propulsion_step(to, rates, *duration),
            Step::D { part, arm, slot } => self.docking_step(part, *arm, slot.as_deref()),
            Step::K {} => {
                self.pickup(None)?;
                Ok("picked up".into())
            }
            Step::R {} => {
                self.release(None)?;
                Ok("released".into())
            }
            Step::PDK {
                part,
                arm,
                duration,
                dwell,
                ms_rates,
            } => {
                let w = self.part(part)?;
                self.pd_sequence(w, Some(*arm), None, *duration, *dwell, *ms_rates)
            }
            Step::PDR {
                part,
                slot,
                duration,
                dwell,
                as_rates,
            } => {
                let w = self.part(part)?;
                self.pd_sequence(w, None, Some(slot.as_str()), *duration, *dwell, *as_rates)
            }
            Step::Wait { duration } => {
                self.push(Motion::Drift, *duration)?;
                Ok(format!("drift {duration:.2} s"))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_l_assembly_plans() {
        let sc = Scenario::default_l_assembly().unwrap();
        let plan = run(&sc, &mut |r| {
            println!("{} {} {:?} {}", r.step, r.primitive, r.t, r.summary)
        })
        .unwrap();
        assert_eq!(plan.nodes.len(), 3);
    }
}
