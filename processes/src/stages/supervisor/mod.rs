//! The assembly supervisor: runs a scenario closed loop on the estimates.
//!
//! Each step is planned with the FLOAT core (`plan::run_from`) from the estimated state
//! at its start; propulsions are re-planned every second while more than a few seconds
//! remain, so the docking pose follows the estimated drift of the target table. The plan
//! is tracked with feedforward (the cubic's acceleration) plus PD feedback on the
//! estimated `X_RS`, allocated to the nozzles; self motions send the joint path as
//! setpoints. Docking is done by lowering the prismatic joint at the planned docking
//! time: the plant's latch captures when the gripper (or held part) is within its
//! tolerance. The end of each phase is detected from the estimates and the switches
//! (latch, gripper, prismatic); pickup, release and join are announced on the status so
//! the estimator changes its systems at the same instant.

use float_shared::alloc::allocate;
use float_shared::geom::{rotate, wrap_angle, Pose, Twist};
use float_shared::kinematics::{self, NJ};
use float_shared::model::{ArmId, Model, TableId};
use float_shared::plan::{self, Motion, Plan, Propulsion, Segment};
use float_shared::rig::SupervisorConfig;
use float_shared::scenario::{Scenario, Step};
use float_shared::wire::{
    set_msg, valid, EncoderFrame, Estimate, EventKind, Membership, Primitive, RunState, Stamp,
    StepLog, SupervisorCommand, SupervisorStatus, NO_PRIMITIVE,
};
use float_shared::world::{Dock, Owner, World};
use glam::DVec2;

/// A line of the supervisor's step log (`events.csv` of a run).
#[derive(Debug, Clone, PartialEq)]
pub struct LogLine {
    /// Time (s).
    pub t: f64,
    /// Step index.
    pub step: usize,
    /// Step command.
    pub primitive: &'static str,
    /// What happened.
    pub event: String,
    /// RS, MS, AS rates estimated at that moment.
    pub rates: [[f64; 3]; 3],
}

impl LogLine {
    /// The line as published on `float/sup/log`, stamped with the estimate's `stamp`.
    pub fn to_msg(&self, stamp: Stamp) -> StepLog {
        let mut m = StepLog {
            stamp,
            t_s: self.t,
            rates: self.rates,
            step: self.step as u32,
            primitive: Primitive::from_name(self.primitive).map_or(NO_PRIMITIVE, u8::from),
            ..StepLog::default()
        };
        set_msg(&mut m.event, &self.event);
        m
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    /// Plan the step at the next estimate.
    Start,
    /// Joint path tracking; `join` = (arm that lets go, part, joined-to part).
    SelfMotion {
        t0: f64,
        t1: f64,
        join: Option<(ArmId, usize, usize)>,
    },
    /// Letting go of a joined part.
    Join {
        until: f64,
        arm: ArmId,
        part: usize,
        to: usize,
    },
    /// Propulsion tracking, with the docking to come (PDK/PDR) if any.
    Propel {
        t1: f64,
        next_replan: f64,
        dock: Option<DockPlan>,
    },
    /// Lowered, waiting for the latch.
    AwaitLatch { deadline: f64, dock: DockPlan },
    /// Docked, waiting before pickup/release.
    Dwell { until: f64, dock: DockPlan },
    /// Closing (pickup) or opening (release) the gripper.
    Grip { until: f64, dock: DockPlan },
    /// Lifting; the transfer happens when the latch lets go.
    Lift { deadline: f64, dock: DockPlan },
    /// Waiting.
    Wait { until: f64 },
    /// The scenario is done.
    Done,
    /// Stopped on an error.
    Failed(String),
}

#[derive(Debug, Clone, PartialEq)]
struct DockPlan {
    arm: ArmId,
    table: TableId,
    part: usize,
    slot: Option<usize>,
    dwell: f64,
    /// The membership after the pickup/release, from the plan.
    after: World,
}

/// The supervisor.
pub struct Supervisor {
    sc: Scenario,
    cfg: SupervisorConfig,
    prismatic_s: f64,
    step: usize,
    phase: Phase,
    /// Membership (holders, dock) as the supervisor has announced it.
    members: World,
    plan: Option<Plan>,
    q_set: [f64; NJ],
    qd_ff: [f64; NJ],
    prismatic: [u8; 2],
    gripper: [u8; 2],
    nozzles: [f64; 8],
    status: SupervisorStatus,
    log: Vec<LogLine>,
    progress: f64,
    holding: bool,
    /// When the current hold began.
    hold_since: Option<f64>,
    /// Time and tick of the last cycle.
    last_cycle: Option<(f64, u64)>,
    /// Estimates rejected for a non-finite number.
    rejected: u64,
    /// A re-plan asked for in this cycle, done by [`Supervisor::after_command`] once the
    /// command is out: `(t, estimate, t1, dock)`.
    deferred: Option<(f64, Estimate, f64, Option<DockPlan>)>,
    /// Propulsion re-plans done.
    replans: u64,
    /// The last tracking error of `X_RS` (plan minus estimate), for studies.
    pub tracking_error: [f64; 3],
    /// Integral of the tracking error (m s, rad s), reset at each step.
    integral: [f64; 3],
    /// Time of the last tracking update.
    last_track: Option<f64>,
    /// The newest encoder frame (the switches).
    switches: EncoderFrame,
}

fn primitive_of(s: &Step) -> Primitive {
    match s {
        Step::S { .. } => Primitive::S,
        Step::P { .. } => Primitive::P,
        Step::D { .. } => Primitive::D,
        Step::K {} => Primitive::K,
        Step::R {} => Primitive::R,
        Step::PDK { .. } => Primitive::Pdk,
        Step::PDR { .. } => Primitive::Pdr,
        Step::Wait { .. } => Primitive::Wait,
    }
}

/// Everything that came for one supervisor cycle (the cycle of estimate `estimate`).
#[derive(Debug, Clone, Copy)]
pub struct SupervisorInputs<'a> {
    /// The estimate of tick k.
    pub estimate: &'a Estimate,
    /// The encoder frames that came since the last cycle, oldest first: the newest holds
    /// the switches (latch, gripper, prismatic) the cycle acts on.
    pub encoders: &'a [EncoderFrame],
}

/// What one supervisor cycle produced, to be published in this order: the status (the
/// estimator applies announced events on the next tick), the command, the membership.
#[derive(Debug, Clone, Copy)]
pub struct SupervisorOutputs {
    /// The status after the cycle.
    pub status: SupervisorStatus,
    /// The command for the actuator.
    pub command: SupervisorCommand,
    /// The membership as announced (what a restarted estimator starts from).
    pub membership: Option<Membership>,
    /// The switches used were not of the estimate's tick: the tick they were of (the
    /// hardware publishes the encoder frame of tick k before its PSD frame, so in order
    /// they are; counted as stale by the process).
    pub stale_switches: Option<u64>,
}

impl Supervisor {
    /// A supervisor for `scenario`; `prismatic_s` is how long a prismatic joint takes.
    pub fn new(scenario: &Scenario, cfg: &SupervisorConfig, prismatic_s: f64) -> Self {
        let members = World::initial(scenario);
        let mut gripper = [0u8; 2];
        for arm in ArmId::BOTH {
            if members.holders.iter().any(
                |h| matches!(h, float_shared::world::Holder::Gripper { arm: a, .. } if *a == arm),
            ) {
                gripper[arm.index()] = 1;
            }
        }
        let status = SupervisorStatus {
            n_steps: scenario.steps.len() as u32,
            ..SupervisorStatus::default()
        };
        Self {
            sc: scenario.clone(),
            cfg: cfg.clone(),
            prismatic_s,
            step: 0,
            phase: Phase::Start,
            q_set: members.robot.q,
            members,
            plan: None,
            qd_ff: [0.0; NJ],
            prismatic: [0; 2],
            gripper,
            nozzles: [0.0; 8],
            status,
            log: Vec::new(),
            progress: 0.0,
            holding: false,
            hold_since: None,
            last_cycle: None,
            rejected: 0,
            deferred: None,
            replans: 0,
            tracking_error: [0.0; 3],
            integral: [0.0; 3],
            last_track: None,
            switches: EncoderFrame::default(),
        }
    }

    /// One cycle, with its input-selection rule: the switches are those of the newest
    /// encoder frame that came (of the estimate's tick, when the hardware keeps the tick
    /// contract). Call [`Supervisor::after_command`] once the command is published: the
    /// re-plan a cycle asks for runs there, off the latency path.
    pub fn step(&mut self, inputs: SupervisorInputs<'_>) -> SupervisorOutputs {
        if let Some(e) = inputs.encoders.last() {
            self.switches = *e;
        }
        let est = inputs.estimate;
        let stale_switches =
            (self.switches.stamp.tick != est.stamp.tick).then_some(self.switches.stamp.tick);
        let switches = self.switches;
        let command = self.update(est, &switches);
        SupervisorOutputs {
            status: self.status(),
            command,
            membership: self.membership(),
            stale_switches,
        }
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.sc.model
    }

    /// Whether the scenario has ended (done or failed).
    pub fn finished(&self) -> bool {
        matches!(self.phase, Phase::Done | Phase::Failed(_))
    }

    /// The error that stopped the run, if any.
    pub fn failure(&self) -> Option<&str> {
        match &self.phase {
            Phase::Failed(m) => Some(m),
            _ => None,
        }
    }

    /// Takes the log lines written since the last call.
    pub fn take_log(&mut self) -> Vec<LogLine> {
        std::mem::take(&mut self.log)
    }

    /// Propulsion re-plans run so far (by [`Supervisor::after_command`]).
    pub fn replans(&self) -> u64 {
        self.replans
    }

    /// Estimates rejected so far for a non-finite number (each made it hold).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// The current status.
    pub fn status(&self) -> SupervisorStatus {
        self.status
    }

    /// The membership as announced so far (where each workpiece is, the docking), on the
    /// wire: what a restarted estimator starts from.
    pub fn membership(&self) -> Option<Membership> {
        let mut m = Membership::from_world(&self.members.holders, self.members.dock)?;
        m.stamp = self.status.stamp;
        m.event_seq = self.status.event_seq;
        Some(m)
    }

    /// The command that ends the stream (the process stops): hold, no thrust, the
    /// prismatic and gripper states kept; the actuator goes safe at once.
    pub fn final_command(&self) -> SupervisorCommand {
        SupervisorCommand {
            stamp: self.status.stamp,
            nozzle_n: [0.0; 8],
            q_set: self.q_set,
            qd_ff: [0.0; NJ],
            active: 0,
            prismatic: self.prismatic,
            gripper: self.gripper,
            end: 1,
            _pad: [0; 2],
        }
    }

    fn steps(&self) -> &[Step] {
        &self.sc.steps
    }

    fn name(&self) -> &'static str {
        self.steps().get(self.step).map(Step::name).unwrap_or("end")
    }

    fn note(&mut self, t: f64, est: &Estimate, event: impl Into<String>) {
        self.log.push(LogLine {
            t,
            step: self.step,
            primitive: self.name(),
            event: event.into(),
            rates: est.xd,
        });
    }

    fn announce(
        &mut self,
        tick: u64,
        kind: EventKind,
        part: usize,
        arm: ArmId,
        table: u8,
        slot: u8,
    ) {
        let s = &mut self.status;
        s.event_seq += 1;
        s.event_kind = kind.into();
        s.event_part = part as u8;
        s.event_arm = arm.index() as u8;
        s.event_table = table;
        s.event_slot = slot;
        s.event_tick = tick;
    }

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

    fn plan_step(&self, est: &Estimate, t: f64, step: &Step) -> Result<Plan, String> {
        let w = self.world_from(est);
        plan::run_from(
            &self.sc.model,
            &self.sc.settings,
            w,
            t,
            std::slice::from_ref(step),
            self.step,
            &mut |_| {},
        )
        .map_err(|e| e.to_string())
    }

    fn fail(&mut self, t: f64, est: &Estimate, msg: String) {
        self.note(t, est, format!("failed: {msg}"));
        set_msg(&mut self.status.msg, &msg);
        self.status.state = RunState::Failed.into();
        self.phase = Phase::Failed(msg);
    }

    fn next_step(&mut self, t: f64, est: &Estimate) {
        self.note(t, est, "end");
        self.step += 1;
        self.plan = None;
        self.nozzles = [0.0; 8];
        self.qd_ff = [0.0; NJ];
        self.phase = if self.step >= self.steps().len() {
            self.status.state = RunState::Done.into();
            set_msg(&mut self.status.msg, "scenario done");
            Phase::Done
        } else {
            Phase::Start
        };
    }

    /// One control cycle: the estimate and the switches in, the command out.
    pub fn update(&mut self, est: &Estimate, enc: &EncoderFrame) -> SupervisorCommand {
        let t = est.stamp.tick_ns as f64 * 1e-9;
        let tick = est.stamp.tick;
        self.nozzles = [0.0; 8];
        // A sample with a non-finite number is rejected (counted): hold as if stale.
        let finite = est
            .x
            .iter()
            .chain(est.xd.iter())
            .flatten()
            .chain(est.var.iter().flatten())
            .chain(est.q.iter())
            .chain(est.qd.iter())
            .all(|v| v.is_finite());
        // A negative variance is as broken as a non-finite one.
        let finite = finite && est.var.iter().flatten().all(|v| *v >= 0.0);
        if !finite {
            self.rejected += 1;
        }
        // Estimates that did not come (a dead or frozen estimator or PSD acquisition, or
        // this process frozen): the actuator's watchdog held the hardware safe meanwhile,
        // so the step resumes as after a hold of the missing time. One missing tick is
        // within the watchdog and changes nothing.
        if let Some((t_last, tick_last)) = self.last_cycle {
            let gap = tick.saturating_sub(tick_last);
            if gap > 2 && !self.holding && !self.finished() {
                let period = (t - t_last) / gap as f64;
                let missing = t - t_last - period;
                self.resume(t, est, missing);
                self.note(
                    t,
                    est,
                    format!(
                        "resume after {missing:.2} s without estimates ({} ticks)",
                        gap - 1
                    ),
                );
            }
        }
        self.last_cycle = Some((t, tick));
        let stale = est.valid & valid::ALL != valid::ALL || !finite;
        let sigma = (0..3)
            .map(|i| est.var[i][0].max(est.var[i][1]).sqrt())
            .fold(0.0, f64::max);
        let rate_sigma = (0..3)
            .map(|i| est.var[i][3].max(est.var[i][4]).sqrt())
            .fold(0.0, f64::max);
        let uncertain = !sigma.is_finite()
            || sigma > self.cfg.max_sigma
            || !rate_sigma.is_finite()
            || rate_sigma > self.cfg.max_rate_sigma;
        let was_holding = self.holding;
        self.holding = (stale || uncertain) && !self.finished();
        if self.holding != was_holding {
            let why = if self.holding {
                self.hold_since = Some(t);
                format!(
                    "hold: estimate {}",
                    if stale {
                        "stale or invalid"
                    } else {
                        "too uncertain"
                    }
                )
            } else {
                let held = self.hold_since.take().map_or(0.0, |t0| t - t0);
                self.resume(t, est, held);
                format!("resume after {held:.2} s")
            };
            self.note(t, est, why);
        }
        if !self.holding {
            self.advance(t, tick, est, enc);
        }
        self.status.stamp = est.stamp;
        self.status.step = self.step.min(self.steps().len().saturating_sub(1)) as u32;
        self.status.primitive = self
            .steps()
            .get(self.step)
            .map_or(Primitive::Wait, primitive_of)
            .into();
        self.status.progress = self.progress;
        if !self.finished() {
            self.status.state = if self.holding {
                RunState::Holding
            } else {
                RunState::Running
            }
            .into();
        }
        SupervisorCommand {
            stamp: est.stamp,
            nozzle_n: if self.holding { [0.0; 8] } else { self.nozzles },
            q_set: self.q_set,
            qd_ff: if self.holding { [0.0; NJ] } else { self.qd_ff },
            active: u8::from(!self.holding && !matches!(self.phase, Phase::Failed(_))),
            prismatic: self.prismatic,
            gripper: self.gripper,
            end: 0,
            _pad: [0; 2],
        }
    }

    /// Picks the step up again after a hold of `held` seconds: every deadline of the
    /// phase moves on by the hold (the joints were held, nothing of the step was done);
    /// a propulsion is re-planned from the estimate for the time it had left, since the
    /// robot coasted while its thrusters were off.
    fn resume(&mut self, t: f64, est: &Estimate, held: f64) {
        if held <= 0.0 {
            return;
        }
        if let Some(p) = self.plan.as_mut() {
            for s in p.segments.iter_mut() {
                s.t0 += held;
                s.t1 += held;
            }
        }
        match &mut self.phase {
            Phase::SelfMotion { t0, t1, .. } => {
                *t0 += held;
                *t1 += held;
            }
            Phase::Join { until, .. }
            | Phase::Dwell { until, .. }
            | Phase::Grip { until, .. }
            | Phase::Wait { until } => *until += held,
            Phase::AwaitLatch { deadline, .. } | Phase::Lift { deadline, .. } => *deadline += held,
            Phase::Propel {
                t1, next_replan, ..
            } => {
                *t1 += held;
                *next_replan = t;
            }
            Phase::Start | Phase::Done | Phase::Failed(_) => {}
        }
        if let Phase::Propel { t1, dock, .. } = self.phase.clone() {
            if t1 - t > 1.0 {
                self.deferred = Some((t, *est, t1, dock));
            }
        }
    }

    /// The work of this cycle that can wait until its command is out: a propulsion's
    /// re-plan (about 1 ms, once a second) runs here, off the latency path; its plan is
    /// tracked from the next cycle on. Call it after publishing the command of
    /// [`Supervisor::update`].
    pub fn after_command(&mut self) {
        if let Some((t, est, t1, dock)) = self.deferred.take() {
            if matches!(self.phase, Phase::Propel { .. }) {
                self.replan_propulsion(t, &est, t1, dock);
            }
        }
    }

    /// Re-plans the rest of the propulsion (to end at `t1`) from the estimate; keeps the
    /// plan when that fails.
    fn replan_propulsion(&mut self, t: f64, est: &Estimate, t1: f64, dock: Option<DockPlan>) {
        let mut step = self.steps()[self.step].clone();
        match &mut step {
            Step::PDK { duration, .. } | Step::PDR { duration, .. } | Step::P { duration, .. } => {
                *duration = t1 - t
            }
            _ => {}
        }
        self.replans += 1;
        match self.plan_step(est, t, &step) {
            Ok(p) => {
                if let Some(d) = &dock {
                    let mut d = d.clone();
                    d.after = p.end.clone();
                    self.phase = Phase::Propel {
                        t1,
                        next_replan: t + 1.0,
                        dock: Some(d),
                    };
                }
                self.plan = Some(p);
            }
            Err(e) => self.note(t, est, format!("re-plan failed, keeping the plan: {e}")),
        }
    }

    fn advance(&mut self, t: f64, tick: u64, est: &Estimate, enc: &EncoderFrame) {
        let phase = self.phase.clone();
        match phase {
            Phase::Done | Phase::Failed(_) => {}
            Phase::Start => self.start_step(t, est),
            Phase::SelfMotion { t0, t1, join } => {
                let Some(path) = self.plan.as_ref().and_then(|p| {
                    p.segments.iter().find_map(|s| match &s.motion {
                        Motion::SelfMotion(m) => Some(m.path.clone()),
                        _ => None,
                    })
                }) else {
                    return self.fail(t, est, "no self-motion segment in the plan".into());
                };
                let (q, qd) = path.eval((t - t0).min(t1 - t0));
                self.q_set = q;
                self.qd_ff = if t < t1 { qd } else { [0.0; NJ] };
                self.progress = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
                let err = est
                    .q
                    .iter()
                    .zip(q.iter())
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                if t >= t1 && (err < 0.005 || t > t1 + 3.0) {
                    if let Some((arm, part, to)) = join {
                        self.gripper[arm.index()] = 0;
                        self.note(
                            t,
                            est,
                            format!("let go of {} to join", self.sc.model.workpieces[part].name),
                        );
                        self.phase = Phase::Join {
                            until: t + 0.5,
                            arm,
                            part,
                            to,
                        };
                    } else {
                        self.next_step(t, est);
                    }
                }
            }
            Phase::Join {
                until,
                arm,
                part,
                to,
            } => {
                if t >= until {
                    if let Some(p) = &self.plan {
                        self.members.holders = p.end.holders.clone();
                    }
                    self.announce(tick, EventKind::Join, part, arm, 0, to as u8);
                    self.note(
                        t,
                        est,
                        format!(
                            "join {} to {}",
                            self.sc.model.workpieces[part].name, self.sc.model.workpieces[to].name
                        ),
                    );
                    self.next_step(t, est);
                }
            }
            Phase::Propel {
                t1,
                next_replan,
                dock,
            } => self.propel(t, est, enc, t1, next_replan, dock),
            Phase::AwaitLatch { deadline, dock } => {
                self.track_last(t, est);
                if enc.latched & (1 << dock.arm.index()) != 0 {
                    self.nozzles = [0.0; 8];
                    self.members.dock = Some(Dock {
                        table: dock.table,
                        arm: dock.arm,
                        part: dock.part,
                        slot: dock.slot,
                    });
                    self.announce(
                        tick,
                        EventKind::Dock,
                        dock.part,
                        dock.arm,
                        dock.table.index() as u8,
                        dock.slot.unwrap_or(0) as u8,
                    );
                    self.note(t, est, format!("dock with {}", dock.table.system_name()));
                    self.phase = Phase::Dwell {
                        until: t + dock.dwell,
                        dock,
                    };
                } else if t > deadline {
                    self.fail(
                        t,
                        est,
                        format!("docking with {} missed: no latch", dock.table.system_name()),
                    );
                }
            }
            Phase::Dwell { until, dock } => {
                if t >= until {
                    self.gripper[dock.arm.index()] = u8::from(dock.slot.is_none());
                    self.phase = Phase::Grip {
                        until: t + 0.3,
                        dock,
                    };
                }
            }
            Phase::Grip { until, dock } => {
                if t >= until && enc.gripper[dock.arm.index()] == self.gripper[dock.arm.index()] {
                    self.prismatic[dock.arm.index()] = 0;
                    self.phase = Phase::Lift {
                        deadline: t + 2.0 + self.prismatic_s,
                        dock,
                    };
                } else if t > until + 2.0 {
                    self.fail(
                        t,
                        est,
                        "the gripper does not report its commanded state".into(),
                    );
                }
            }
            Phase::Lift { deadline, dock } => {
                if enc.latched & (1 << dock.arm.index()) == 0 {
                    self.members.holders = dock.after.holders.clone();
                    self.members.dock = None;
                    let (kind, what) = if dock.slot.is_none() {
                        (EventKind::Pickup, "pickup")
                    } else {
                        (EventKind::Release, "release")
                    };
                    self.announce(
                        tick,
                        kind,
                        dock.part,
                        dock.arm,
                        dock.table.index() as u8,
                        dock.slot.unwrap_or(0) as u8,
                    );
                    self.note(
                        t,
                        est,
                        format!("{what} {}", self.sc.model.workpieces[dock.part].name),
                    );
                    self.next_step(t, est);
                } else if t > deadline {
                    self.fail(t, est, "the latch does not let go after lifting".into());
                }
            }
            Phase::Wait { until } => {
                self.progress = 1.0 - ((until - t).max(0.0) / 1.0).min(1.0);
                if t >= until {
                    self.next_step(t, est);
                }
            }
        }
    }

    fn start_step(&mut self, t: f64, est: &Estimate) {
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
            Step::S { join, .. } => {
                let plan = match self.plan_step(est, t, &step) {
                    Ok(p) => p,
                    Err(e) => return self.fail(t, est, e),
                };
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
            Step::P { .. } | Step::PDK { .. } | Step::PDR { .. } => {
                self.start_propulsion(t, est, &step)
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

    fn start_propulsion(&mut self, t: f64, est: &Estimate, step: &Step) {
        let plan = match self.plan_step(est, t, step) {
            Ok(p) => p,
            Err(e) => return self.fail(t, est, e),
        };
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
                part, arm, dwell, ..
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
                })
            }
            Step::PDR {
                part, slot, dwell, ..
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
            next_replan: t + 1.0,
            dock,
        };
    }

    fn propulsion(&self) -> Option<&Segment> {
        self.plan
            .as_ref()?
            .segments
            .iter()
            .find(|s| matches!(s.motion, Motion::Propel(_)))
    }

    fn propel(
        &mut self,
        t: f64,
        est: &Estimate,
        _enc: &EncoderFrame,
        t1: f64,
        next_replan: f64,
        dock: Option<DockPlan>,
    ) {
        // Re-plan the rest of the propulsion from the estimate while there is time.
        let mut next = next_replan;
        if t >= next_replan && t1 - t > 4.0 {
            self.deferred = Some((t, *est, t1, dock.clone()));
            next = t + 1.0;
        }
        if let Phase::Propel { next_replan, .. } = &mut self.phase {
            *next_replan = next;
        }
        let Some(seg) = self.propulsion().cloned() else {
            return self.fail(t, est, "no propulsion segment".into());
        };
        self.progress = ((t - seg.t0) / (seg.t1 - seg.t0).max(1e-9)).clamp(0.0, 1.0);
        self.track(t.min(seg.t1), &seg, est, (t - seg.t1).max(0.0));
        if let Some(d) = &dock {
            if t >= t1 - self.prismatic_s - 0.02 {
                self.prismatic[d.arm.index()] = 1;
            }
        }
        if t >= t1 {
            match dock {
                Some(d) => {
                    self.phase = Phase::AwaitLatch {
                        deadline: t + 2.0 + self.prismatic_s,
                        dock: d,
                    };
                }
                None => self.next_step(t, est),
            }
        }
    }

    /// Keeps tracking the end of the propulsion (its final velocity) while waiting.
    fn track_last(&mut self, t: f64, est: &Estimate) {
        if let Some(seg) = self.propulsion().cloned() {
            self.track(seg.t1, &seg, est, (t - seg.t1).max(0.0));
        }
    }

    /// Feedforward plus PD on `X_RS` at plan time `tp`, extrapolated `extra` seconds at the
    /// final velocity past the end.
    fn track(&mut self, tp: f64, seg: &Segment, est: &Estimate, extra: f64) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use float_shared::wire::Stamp;

    fn scenario() -> Scenario {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/l_assembly.toml");
        Scenario::from_file(&p).unwrap()
    }

    /// The estimate of the scenario's initial state at tick `tick` (the robot at rest, as
    /// it is while the joints are held), with position and rate sigmas `s`, `sv`.
    fn estimate(sc: &Scenario, tick: u64, s: f64, sv: f64) -> Estimate {
        let w = World::initial(sc);
        let sys = w.systems(&sc.model);
        let mut e = Estimate {
            stamp: Stamp {
                tick,
                tick_ns: tick * 10_000_000,
                sent_ns: 0,
            },
            valid: 7,
            q: w.robot.q,
            ..Estimate::default()
        };
        for (i, st) in [sys.rs, sys.ms, sys.as_].iter().enumerate() {
            e.x[i] = [st.com.x, st.com.y, st.theta];
            e.xd[i] = [st.v.x, st.v.y, st.omega];
            e.var[i] = [s * s, s * s, 1e-8, sv * sv, sv * sv, 1e-8];
        }
        e
    }

    #[test]
    fn a_hold_pauses_the_self_motion_and_it_resumes_where_it_stopped() {
        let sc = scenario();
        let mut sup = Supervisor::new(&sc, &SupervisorConfig::default(), 0.3);
        let enc = EncoderFrame::default();
        let mut path = Vec::new();
        // 1 s of motion, a hold of 2 s (position sigma 5 cm), then 1 s more.
        for tick in 0..400u64 {
            let held = (100..300).contains(&tick);
            let est = estimate(&sc, tick, if held { 0.05 } else { 1e-4 }, 1e-4);
            let c = sup.update(&est, &enc);
            if held {
                assert_eq!(c.active, 0, "tick {tick}: active while holding");
                assert!(c.nozzle_n.iter().all(|&n| n == 0.0));
                assert_eq!(sup.status().state, 1);
            } else {
                path.push(c.q_set);
            }
        }
        // The setpoints after the hold continue from the last before it: no jump of the
        // 2 s that passed (one tick's step at most).
        let (before, after) = (path[99], path[100]);
        let step = before
            .iter()
            .zip(path[98].iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let jump = before
            .iter()
            .zip(after.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(step > 0.0, "the joints moved before the hold");
        assert!(
            jump <= 1.5 * step,
            "jump {jump} after the hold, step {step}"
        );
        let log: Vec<String> = sup.take_log().into_iter().map(|l| l.event).collect();
        assert!(log.iter().any(|e| e == "resume after 2.00 s"), "{log:?}");
    }

    #[test]
    fn missing_estimates_count_as_a_hold() {
        let sc = scenario();
        let mut sup = Supervisor::new(&sc, &SupervisorConfig::default(), 0.3);
        let enc = EncoderFrame::default();
        let mut path = Vec::new();
        // 1 s of motion, 2 s without any estimate, 1 s more.
        for tick in (0..100u64).chain(300..400) {
            let c = sup.update(&estimate(&sc, tick, 1e-4, 1e-4), &enc);
            path.push(c.q_set);
        }
        let d = |a: &[f64; 6], b: &[f64; 6]| {
            a.iter()
                .zip(b.iter())
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max)
        };
        let (step, jump) = (d(&path[99], &path[98]), d(&path[100], &path[99]));
        assert!(step > 0.0);
        assert!(jump <= 1.5 * step, "jump {jump} after the gap, step {step}");
        let log: Vec<String> = sup.take_log().into_iter().map(|l| l.event).collect();
        assert!(
            log.iter()
                .any(|e| e == "resume after 2.00 s without estimates (200 ticks)"),
            "{log:?}"
        );
    }

    #[test]
    fn non_finite_or_uncertain_rates_make_it_hold_and_are_counted() {
        let sc = scenario();
        let mut sup = Supervisor::new(&sc, &SupervisorConfig::default(), 0.3);
        let enc = EncoderFrame::default();
        let mut est = estimate(&sc, 0, 1e-4, 1e-4);
        est.xd[1][0] = f64::NAN;
        assert_eq!(sup.update(&est, &enc).active, 0);
        assert_eq!(sup.rejected(), 1);
        let mut est = estimate(&sc, 1, 1e-4, 1e-4);
        est.var[2][4] = -1e-6;
        assert_eq!(sup.update(&est, &enc).active, 0, "negative variance");
        assert_eq!(sup.rejected(), 2);
        // Rates known only to 1 cm/s: too uncertain.
        let est = estimate(&sc, 2, 1e-4, 0.01);
        assert_eq!(sup.update(&est, &enc).active, 0);
        let est = estimate(&sc, 3, 1e-4, 1e-4);
        assert_eq!(sup.update(&est, &enc).active, 1);
        assert_eq!(sup.rejected(), 2);
        // The last command ends the stream.
        let last = sup.final_command();
        assert_eq!((last.active, last.end), (0, 1));
    }
}
