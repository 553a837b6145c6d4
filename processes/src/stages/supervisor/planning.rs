//! Planning a step with the FLOAT core from the estimated state at its start
//! ([`Supervisor::world_from`]), and re-planning the rest of a propulsion from the
//! estimate every `replan_period_s`, off the latency path ([`Supervisor::after_command`],
//! `replan`).

use float_shared::geom::{rotate, Pose, Twist};
use float_shared::kinematics::{self, NJ};
use float_shared::model::{ArmId, TableId};
use float_shared::plan::{Motion, Plan};
use float_shared::scenario::Step;
use float_shared::wire::{set_msg, Estimate};
use float_shared::world::{Owner, World};
use glam::DVec2;

use super::phase::{DockPlan, Phase};
use super::replan::{Job, Replanner};
use super::Supervisor;

/// A plan started and not yet adopted.
#[derive(Debug, Clone)]
pub(super) struct Pending {
    /// Its number.
    pub id: u64,
    /// When it started: the time of the estimate it plans from (s).
    pub t: f64,
    /// The first cycle at or past this time adopts it (s).
    pub due: f64,
    /// The step it is for.
    pub step: usize,
    /// What it is.
    pub kind: Kind,
}

/// What a pending plan is for.
#[derive(Debug, Clone)]
pub(super) enum Kind {
    /// The plan of the step starting (the step waits in `Phase::Planning`).
    Start,
    /// A re-plan of the propulsion ending at `t1`, with the docking to come.
    Replan {
        t1: f64,
        dock: Option<Box<DockPlan>>,
    },
}

impl Supervisor {
    /// The world the estimate describes, with the announced membership.
    pub fn world_from(&self, est: &Estimate) -> World {
        let m = &self.sc.model;
        let mut w = self.members.clone();
        w.robot.q = est.q;
        w.robot.qd = [0.0; NJ];
        let ri = w.robot_inertia(m);
        let post = kinematics::posture(&m.robot, &ri, &est.q);
        let th0 = est.x[0][2];
        let c = DVec2::new(est.x[0][0], est.x[0][1]);
        w.robot.base = Pose {
            p: c - rotate(th0, post.rs_com),
            theta: th0,
        };
        w.set_rs_rates(m, Twist::new(est.xd[0][0], est.xd[0][1], est.xd[0][2]));
        for t in TableId::BOTH {
            let i = 1 + t.index();
            let mp = w.table_mass_props(m, t);
            let c = DVec2::new(est.x[i][0], est.x[i][1]);
            w.tables[t.index()].pose = Pose {
                p: c - rotate(est.x[i][2], mp.com),
                theta: est.x[i][2],
            };
            w.set_table_rates(m, t, Twist::new(est.xd[i][0], est.xd[i][1], est.xd[i][2]));
        }
        w
    }

    /// Runs the plans of steps and the re-plans from now on on a worker thread under the
    /// normal scheduler (below the chain's `SCHED_FIFO` stages) instead of inline: what the
    /// supervisor does is the same either way (see `replan`), only a real-time tick no
    /// longer waits for a plan. The process does this; in-process loops keep them inline.
    pub fn plan_on_worker(&mut self) -> std::io::Result<()> {
        self.replanner = Replanner::worker(self.sc.model.clone(), self.sc.settings.clone())?;
        Ok(())
    }

    /// The work of this cycle that can wait until its command is out: a propulsion's
    /// re-plan (about 1 ms, every `replan_period_s`) starts here, off the latency path,
    /// inline or on the worker; the first cycle at or past `plan_lead_s` after it adopts
    /// its plan. Call it after publishing the command of [`Supervisor::update`].
    pub fn after_command(&mut self) {
        if let Some((t, est, t1, dock)) = self.deferred.take() {
            if matches!(self.phase, Phase::Propel { .. }) {
                self.start_replan(t, &est, t1, dock);
            }
        }
    }

    /// Starts planning `step` from the estimate of `t` (inline or on the worker), to be
    /// used `plan_lead_s` later for `kind`; a plan not yet used is given up.
    fn start_plan(&mut self, t: f64, est: &Estimate, step: Step, kind: Kind) {
        self.jobs += 1;
        let job = Job {
            world: self.world_from(est),
            t,
            step,
            index: self.step,
        };
        self.replanner
            .give(self.jobs, job, &self.sc.model, &self.sc.settings);
        self.pending = Some(Pending {
            id: self.jobs,
            t,
            due: t + self.cfg.plan_lead_s,
            step: self.step,
            kind,
        });
    }

    /// Starts re-planning the rest of the propulsion (to end at `t1`) from the estimate;
    /// a plan not yet adopted is given up.
    fn start_replan(&mut self, t: f64, est: &Estimate, t1: f64, dock: Option<DockPlan>) {
        let mut step = self.steps()[self.step].clone();
        match &mut step {
            Step::PDK { duration, .. } | Step::PDR { duration, .. } | Step::P { duration, .. } => {
                *duration = t1 - t
            }
            _ => {}
        }
        self.replans += 1;
        let dock = dock.map(Box::new);
        self.start_plan(t, est, step, Kind::Replan { t1, dock });
    }

    /// On a cycle of `t` that acts (not holding, after any resume): adopts the plan whose
    /// lead has passed, waiting for it if it is still running. A step's plan starts the
    /// step's first phase, its times moved on by the time since it started (the step
    /// waited for it, as after a hold); a failed one fails the run. A re-plan is tracked from this cycle on; a failed
    /// one keeps the plan. A plan for a step or a propulsion that has ended or moved
    /// meanwhile (a hold) is dropped.
    pub(super) fn adopt_plan(&mut self, t: f64, est: &Estimate) {
        // Within a microsecond: `t` and `due` are sums of a tick period in floating point.
        if !self.pending.as_ref().is_some_and(|p| t + 1e-6 >= p.due) {
            return;
        }
        let Some(p) = self.pending.take() else {
            return;
        };
        let result = self.replanner.take(p.id);
        if self.step != p.step {
            return;
        }
        match p.kind {
            Kind::Start if matches!(self.phase, Phase::Planning) => match result {
                Ok(mut plan) => {
                    let waited = t - p.t;
                    for s in plan.segments.iter_mut() {
                        s.t0 += waited;
                        s.t1 += waited;
                    }
                    self.plan_from = Some(p.t);
                    self.begin_step(t, est, plan);
                }
                Err(e) => self.fail(t, est, e),
            },
            Kind::Replan { t1, dock } if matches!(self.phase, Phase::Propel { t1: now, .. } if now == t1) => {
                match result {
                    Ok(plan) => {
                        if let (Some(d), Phase::Propel { dock: now, .. }) = (dock, &mut self.phase)
                        {
                            let mut d = *d;
                            d.after = plan.end.clone();
                            *now = Some(d);
                        }
                        self.plan = Some(plan);
                        self.plan_from = Some(p.t);
                    }
                    Err(e) => self.note(t, est, format!("re-plan failed, keeping the plan: {e}")),
                }
            }
            Kind::Start | Kind::Replan { .. } => {}
        }
    }

    /// Starts the current step: its plan from the estimate (see [`Supervisor::adopt_plan`]),
    /// or its wait.
    pub(super) fn start_step(&mut self, t: f64, est: &Estimate) {
        let step = self.steps()[self.step].clone();
        self.note(t, est, "start");
        self.progress = 0.0;
        self.integral = [0.0; 3];
        self.last_track = None;
        let msg = format!(
            "step {} of {}: {}",
            self.step + 1,
            self.steps().len(),
            step.name()
        );
        set_msg(&mut self.status.msg, &msg);
        match &step {
            Step::S { .. } | Step::P { .. } | Step::PDK { .. } | Step::PDR { .. } => {
                self.start_plan(t, est, step, Kind::Start);
                self.phase = Phase::Planning;
                if self.cfg.plan_lead_s == 0.0 {
                    // No lead: the step starts on this cycle, as it did inline.
                    self.adopt_plan(t, est);
                }
            }
            Step::Wait { duration } => {
                self.phase = Phase::Wait {
                    until: t + duration,
                }
            }
            Step::D { .. } | Step::K {} | Step::R {} => self.fail(
                t,
                est,
                format!(
                    "{} steps are planned offline only; use PDK/PDR closed loop",
                    step.name()
                ),
            ),
        }
    }

    /// Enters the first phase of the current step with its plan.
    fn begin_step(&mut self, t: f64, est: &Estimate, plan: Plan) {
        let step = self.steps()[self.step].clone();
        match &step {
            Step::S { join, .. } => {
                let (t0, t1) = plan
                    .segments
                    .iter()
                    .find(|s| matches!(s.motion, Motion::SelfMotion(_)))
                    .map(|s| (s.t0, s.t1))
                    .unwrap_or((t, t));
                let join = join.as_ref().and_then(|[x, y]| {
                    let m = &self.sc.model;
                    let xi = m.workpiece_index(x.split('.').next()?)?;
                    let yi = m.workpiece_index(y.split('.').next()?)?;
                    match self.members.owner(xi) {
                        Owner::Robot(arm) => Some((arm, xi, yi)),
                        Owner::Table(_) => None,
                    }
                });
                self.plan = Some(plan);
                self.phase = Phase::SelfMotion { t0, t1, join };
            }
            _ => self.begin_propulsion(t, est, &step, plan),
        }
    }

    fn begin_propulsion(&mut self, t: f64, est: &Estimate, step: &Step, plan: Plan) {
        let Some(seg) = plan
            .segments
            .iter()
            .find(|s| matches!(s.motion, Motion::Propel(_)))
        else {
            return self.fail(t, est, "no propulsion in the plan".into());
        };
        let t1 = seg.t1;
        let dock = match step {
            Step::PDK {
                part,
                arm,
                dwell,
                ms_rates,
                ..
            } => {
                let part = self.sc.model.workpiece_index(part).unwrap_or(0);
                let table = match self.members.owner(part) {
                    Owner::Table(tb) => tb,
                    Owner::Robot(_) => TableId::Material,
                };
                Some(DockPlan {
                    arm: *arm,
                    table,
                    part,
                    slot: None,
                    dwell: *dwell,
                    after: plan.end.clone(),
                    want: *ms_rates,
                })
            }
            Step::PDR {
                part,
                slot,
                dwell,
                as_rates,
                ..
            } => {
                let part = self.sc.model.workpiece_index(part).unwrap_or(0);
                let arm = match self.members.owner(part) {
                    Owner::Robot(a) => a,
                    Owner::Table(_) => ArmId::A,
                };
                let name = slot.strip_prefix("AS:").unwrap_or(slot);
                Some(DockPlan {
                    arm,
                    table: TableId::Assembly,
                    part,
                    slot: self.sc.model.table(TableId::Assembly).slot_index(name),
                    dwell: *dwell,
                    after: plan.end.clone(),
                    want: *as_rates,
                })
            }
            _ => None,
        };
        // Both arms up while flying; the docking arm's gripper open to pick, closed if it holds.
        self.prismatic = [0, 0];
        if let Some(d) = &dock {
            if d.slot.is_none() {
                self.gripper[d.arm.index()] = 0;
            }
        }
        self.plan = Some(plan);
        self.phase = Phase::Propel {
            t1,
            next_replan: t + self.cfg.replan_period_s,
            dock,
        };
    }
}
