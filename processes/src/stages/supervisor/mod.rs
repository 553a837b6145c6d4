//! The assembly supervisor: runs a scenario closed loop on the estimates.
//!
//! Each step is planned with the FLOAT core (`plan::run_from`) from the estimated state
//! at its start; propulsions are re-planned every `replan_period_s` while more than
//! `replan_until_s` remains, so the docking pose follows the estimated drift of the
//! target table. The process runs these plans on a worker thread, each used
//! `plan_lead_s` after its estimate whatever the worker's speed (`replan`). The plan is
//! tracked with feedforward (the cubic's acceleration) plus PD feedback on the estimated
//! `X_RS`, allocated to the nozzles; self motions send the
//! joint path as setpoints. Docking is done by lowering the prismatic joint at the
//! planned docking time: the plant's latch captures when the gripper (or held part) is
//! within its tolerance; docked, the swing is damped, and the pickup or release waits past
//! the dwell until the joints have settled and the table's rates have been measured and
//! corrected (`docked`). The end of each phase is detected from the estimates and the
//! switches (latch, gripper, prismatic); pickup, release and join are announced on the
//! status so the estimator changes its systems at the same instant.
//!
//! # Where it is
//!
//! This file holds the [`Supervisor`] with its inputs and outputs, its constructor and
//! accessors, and the cycle ([`Supervisor::step`], [`Supervisor::update`]); the rest is
//! split by concern: `phase` (the phases of a step and what ends each), `planning`
//! (planning a step from the estimate, and the re-plans of a propulsion), `replan` (where
//! the plans run: inline or on the worker), `docked` (the docked table's rates measured
//! and corrected), `settle` (the fits it relies on: the
//! joints' rates, the table's twist), `tracking` (feedforward plus PD on the plan,
//! allocated to the nozzles), `hold` (holding on a bad
//! or missing estimate, and resuming the step after it), `events` (the log lines, the
//! announced events and the membership).

use float_shared::kinematics::NJ;
use float_shared::model::{ArmId, Model};
use float_shared::plan::Plan;
use float_shared::rig::SupervisorConfig;
use float_shared::scenario::{Scenario, Step};
use float_shared::wire::{
    EncoderFrame, Estimate, HealthState, Membership, Primitive, RunState, SupervisorCommand,
    SupervisorStatus,
};
use float_shared::world::World;

mod docked;
mod events;
mod hold;
mod phase;
mod planning;
mod replan;
mod settle;
mod tracking;

pub use events::LogLine;
use phase::{DockPlan, Fix, Phase};
use planning::Pending;
use replan::Replanner;
use settle::{JointRates, TwistFit};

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
    /// The time of the estimate the plan in use was made from (s).
    plan_from: Option<f64>,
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
    /// A re-plan asked for in this cycle, started by [`Supervisor::after_command`] once
    /// the command is out: `(t, estimate, t1, dock)`.
    deferred: Option<(f64, Estimate, f64, Option<DockPlan>)>,
    /// Where the plans run (a step's, and the re-plans).
    replanner: Replanner,
    /// The plan started and not yet adopted.
    pending: Option<Pending>,
    /// Plans given to the replanner (each one's number).
    jobs: u64,
    /// Propulsion re-plans started (each one's number).
    replans: u64,
    /// The last tracking error of `X_RS` (plan minus estimate), for studies.
    pub tracking_error: [f64; 3],
    /// Integral of the tracking error (m s, rad s), reset at each step.
    integral: [f64; 3],
    /// Time of the last tracking update.
    last_track: Option<f64>,
    /// The joint rates fitted while docked, to pick up or release once settled.
    settle: JointRates,
    /// The docked table's twist fitted while coasting, to correct it before letting go.
    twist: TwistFit,
    /// The newest encoder frame (the switches).
    switches: EncoderFrame,
}

/// The docked damping acts while a fitted joint rate of the docked arm is above this
/// (rad/s; 0.1 deg/s, 11 encoder counts per second at 40 000 per revolution).
const DAMP_ABOVE: f64 = 0.1 * std::f64::consts::PI / 180.0;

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

impl SupervisorOutputs {
    /// Stamps the status and the command as sent at `now_ns` (just before publishing).
    pub fn stamp_sent(&mut self, now_ns: u64) {
        self.status.stamp.sent_ns = now_ns;
        self.command.stamp.sent_ns = now_ns;
    }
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
            plan_from: None,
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
            replanner: Replanner::Inline(None),
            pending: None,
            jobs: 0,
            replans: 0,
            tracking_error: [0.0; 3],
            integral: [0.0; 3],
            last_track: None,
            settle: JointRates::default(),
            twist: TwistFit::default(),
            switches: EncoderFrame::default(),
        }
    }

    /// One cycle, with its input-selection rule: the switches are those of the newest
    /// encoder frame that came (of the estimate's tick, when the hardware keeps the tick
    /// contract). Call [`Supervisor::after_command`] once the command is published: the
    /// re-plan a cycle asks for starts there, off the latency path.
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

    /// How the scenario ended, as the process reports it on its health: failed with the
    /// error, or stopped when done; none while it runs.
    pub fn outcome(&self) -> Option<(HealthState, String)> {
        match &self.phase {
            Phase::Failed(m) => Some((HealthState::Failed, format!("failed: {m}"))),
            Phase::Done => Some((HealthState::Stopped, "scenario done".into())),
            _ => None,
        }
    }

    /// Takes the log lines written since the last call.
    pub fn take_log(&mut self) -> Vec<LogLine> {
        std::mem::take(&mut self.log)
    }

    /// The time of the estimate the plan in use was made from (s): a step's start, or its
    /// last re-plan used. None between steps.
    pub fn plan_from(&self) -> Option<f64> {
        self.plan_from
    }

    /// Propulsion re-plans started so far (by [`Supervisor::after_command`]).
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

    /// The arm docked with a table (from the latch until the lift lets go).
    fn docked_arm(&self) -> Option<ArmId> {
        match &self.phase {
            Phase::Dwell { dock, .. } | Phase::Grip { dock, .. } | Phase::Lift { dock, .. } => {
                Some(dock.arm)
            }
            _ => None,
        }
    }

    /// The joint setpoint to send: the held posture, and while docked (not holding) the
    /// docked arm's offset by `-dock_damping_s` times its fitted joint rates: damping of
    /// the swing the docking impact set off, the servo's stiffness times that gain. The
    /// servo torques are internal to the docked robot and table: their momentum, hence the
    /// rates they settle to, is unchanged.
    fn joint_setpoint(&self) -> [f64; NJ] {
        let mut q = self.q_set;
        if let (Some(arm), Some(qd), false) = (self.docked_arm(), self.settle.rates(), self.holding)
        {
            let joints = arm.index() * 3..arm.index() * 3 + 3;
            // Off near rest: within a few counts per second the fitted rates are mostly
            // the encoders' quantization, and feeding that back keeps a swing going.
            let swinging = joints.clone().any(|j| qd[j].abs() > DAMP_ABOVE);
            for j in joints.filter(|_| swinging) {
                q[j] -= self.cfg.dock_damping_s * qd[j];
            }
        }
        q
    }

    /// The scenario's steps.
    pub(super) fn steps(&self) -> &[Step] {
        &self.sc.steps
    }

    /// The current step's name (`end` after the last).
    pub(super) fn name(&self) -> &'static str {
        self.steps().get(self.step).map(Step::name).unwrap_or("end")
    }

    /// One control cycle: the estimate and the switches in, the command out.
    pub fn update(&mut self, est: &Estimate, enc: &EncoderFrame) -> SupervisorCommand {
        let t = est.stamp.tick_ns as f64 * 1e-9;
        let tick = est.stamp.tick;
        self.nozzles = [0.0; 8];
        self.hold_or_resume(t, tick, est);
        if !self.holding {
            // The docked fits take only estimates good enough to act on.
            if self.docked_arm().is_some() {
                self.settle.push(t, est.q);
            }
            if let Phase::Dwell {
                dock,
                fix: Fix::Measure,
                ..
            } = &self.phase
            {
                self.twist.push(t, est.x[1 + dock.table.index()]);
            }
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
            q_set: self.joint_setpoint(),
            qd_ff: if self.holding { [0.0; NJ] } else { self.qd_ff },
            active: u8::from(!self.holding && !matches!(self.phase, Phase::Failed(_))),
            prismatic: self.prismatic,
            gripper: self.gripper,
            end: 0,
            _pad: [0; 2],
        }
    }
}
