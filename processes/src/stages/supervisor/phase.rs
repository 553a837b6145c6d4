//! The phases of a step ([`Phase`]) and what ends each: the joint path of a self motion
//! followed to its end, the letting go of a join, the propulsion flown to the docking
//! time, the latch awaited, the dwell, the gripper and the lift; each end detected from
//! the estimates and the switches, each transfer announced.

use float_shared::kinematics::NJ;
use float_shared::model::{ArmId, TableId};
use float_shared::plan::Motion;
use float_shared::wire::{set_msg, EncoderFrame, Estimate, EventKind, RunState};
use float_shared::world::{Dock, World};

use super::docked::within_tolerance;
use super::Supervisor;

/// Where the current step stands.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Phase {
    /// Plan the step at the next estimate.
    Start,
    /// The step's plan is running (on the worker, or kept for the lead): no thrust, the
    /// joints held, until [`Supervisor::adopt_plan`] starts the step.
    Planning,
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
    /// Docked: the dwell, then until the joints have settled and the table's rates are
    /// the strategy's (`fixes` corrections so far), before pickup/release.
    Dwell {
        until: f64,
        dock: DockPlan,
        fix: Fix,
        fixes: u32,
    },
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

/// What a docked supervisor does in its dwell (see `docked`).
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Fix {
    /// Coasting: the table's twist is fitted.
    Measure,
    /// A correcting push with these nozzle forces, until `until`.
    Push { until: f64, nozzles: [f64; 8] },
}

/// The docking a propulsion ends in (PDK/PDR), and the pickup or release after it.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct DockPlan {
    pub(super) arm: ArmId,
    pub(super) table: TableId,
    pub(super) part: usize,
    pub(super) slot: Option<usize>,
    pub(super) dwell: f64,
    /// The membership after the pickup/release, from the plan.
    pub(super) after: World,
    /// The table's rates the strategy wants after the pickup/release `[vx, vy, omega]`
    /// (m/s, rad/s), at its system's centre of mass.
    pub(super) want: [f64; 3],
}

impl Supervisor {
    /// Stops the run on an error.
    pub(super) fn fail(&mut self, t: f64, est: &Estimate, msg: String) {
        self.note(t, est, format!("failed: {msg}"));
        set_msg(&mut self.status.msg, &msg);
        self.status.state = RunState::Failed.into();
        self.phase = Phase::Failed(msg);
    }

    /// Ends the step: on to the next, or done after the last.
    pub(super) fn next_step(&mut self, t: f64, est: &Estimate) {
        self.note(t, est, "end");
        self.step += 1;
        self.plan = None;
        self.plan_from = None;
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

    /// Carries the current phase on by one cycle (not holding).
    ///
    /// Long: the supervisor's state machine, one match arm per phase (start, self motion,
    /// propulsion, docking, pickup, release, wait), each arm short; split by phase the
    /// transitions would no longer be seen side by side.
    pub(super) fn advance(&mut self, t: f64, tick: u64, est: &Estimate, enc: &EncoderFrame) {
        // A plan whose lead has passed, on a cycle that acts (after any resume: the wait
        // it moves a step's plan on by is then counted once).
        self.adopt_plan(t, est);
        let phase = self.phase.clone();
        match phase {
            Phase::Done | Phase::Failed(_) => {}
            Phase::Start => self.start_step(t, est),
            Phase::Planning => {}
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
                    self.settle.clear();
                    self.twist.clear();
                    self.phase = Phase::Dwell {
                        until: t + dock.dwell,
                        dock,
                        fix: Fix::Measure,
                        fixes: 0,
                    };
                } else if t > deadline {
                    self.fail(
                        t,
                        est,
                        format!("docking with {} missed: no latch", dock.table.system_name()),
                    );
                }
            }
            Phase::Dwell {
                until,
                dock,
                fix,
                fixes,
            } => self.dwell(t, est, until, dock, fix, fixes),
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

    /// Docked: the dwell, the settling, the measure and correction of the table's rates
    /// (see `docked`), then the gripper.
    fn dwell(&mut self, t: f64, est: &Estimate, until: f64, dock: DockPlan, fix: Fix, fixes: u32) {
        if let Fix::Push {
            until: end,
            nozzles,
        } = fix
        {
            if t < end {
                self.nozzles = nozzles;
            } else {
                // Measure again from here (the push may have stirred the joints), with a
                // new allowance for the settling.
                self.settle.clear();
                self.twist.clear();
                self.phase = Phase::Dwell {
                    until: until.max(t),
                    dock,
                    fix: Fix::Measure,
                    fixes,
                };
            }
            return;
        }
        // The plan's docking makes the robot and the table one body: pick up or release
        // once the swing the impact set off has died out, and the table's rates are right.
        let rate = self.settle.max_rate();
        let settled = rate.is_some_and(|r| r < self.cfg.settle_degps.to_radians());
        let late = t >= until + self.cfg.settle_max_s;
        if t < until || !(settled || late) {
            return;
        }
        let err = if settled {
            self.docked_error(t, est, &dock)
        } else {
            None
        };
        if err.is_none() && !late {
            return; // the twist's window is not full yet
        }
        if let Some(e) = err {
            if fixes < self.cfg.dock_corrections && !within_tolerance(&dock.want, e) {
                if let Some(push) = self.push_for(est, &dock, e) {
                    self.note(
                        t,
                        est,
                        format!(
                            "correct {} by {:.3} mm/s, {:.4} deg/s",
                            dock.table.system_name(),
                            e.0.length() * 1e3,
                            e.1.to_degrees()
                        ),
                    );
                    self.phase = Phase::Dwell {
                        until,
                        dock,
                        fix: push,
                        fixes: fixes + 1,
                    };
                    return;
                }
            }
        }
        if !settled {
            self.note(
                t,
                est,
                format!(
                    "joints still turning at {:.3} deg/s {:.1} s after the dwell; going on",
                    rate.unwrap_or(f64::NAN).to_degrees(),
                    self.cfg.settle_max_s
                ),
            );
        }
        self.gripper[dock.arm.index()] = u8::from(dock.slot.is_none());
        self.phase = Phase::Grip {
            until: t + 0.3,
            dock,
        };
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
        if t >= next_replan && t1 - t > self.cfg.replan_until_s {
            self.deferred = Some((t, *est, t1, dock.clone()));
            next = t + self.cfg.replan_period_s;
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
}
