//! The FLOAT program: runs an assembly sequence offline and records the whole motion.
//!
//! The planner walks the scenario's steps, holding the current [`World`] and time. Each
//! step appends motion [`Segment`]s (drift, propulsion, self motion) that can be sampled
//! at any instant, and impulsive [`Event`]s (docking, pickup, release, join) at which the
//! rates change. PDK and PDR are constructive (Section 4.2): from the table rates the
//! strategy wants after the sequence (node 4) it inverts the pickup or release map
//! (node 3) and the docking map (node 2) and plans the propulsion that reaches that state
//! at the docking pose predicted from the table's drift.

use glam::DVec2;
use nalgebra::Vector3;

use crate::alloc::{allocate, AllocError, Allocation};
use crate::geom::{rotate, wrap_angle, Pose, Twist};
use crate::kinematics::{self, RobotInertia, NJ};
use crate::model::{ArmId, Model, TableId};
use crate::primitives::{dock_maps, gauss3, Cubic, Inertial, JointPath};
use crate::scenario::limits::{MAX_INTEGRATION_STEPS, MAX_SIMULATED_TIME};
use crate::scenario::{OnInfeasible, Scenario, Settings, Step};
use crate::world::{BodyState, Dock, Holder, Owner, SystemState, World};

/// An error that stops the plan, naming the step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("step {step} ({primitive}): {msg}")]
pub struct PlanError {
    /// 0-based index of the step in the scenario.
    pub step: usize,
    /// The step's command.
    pub primitive: &'static str,
    /// What is impossible.
    pub msg: String,
}

/// A motion between impulsive events.
#[derive(Debug, Clone)]
pub enum Motion {
    /// No thrust, joints locked: every rigid cluster drifts.
    Drift,
    /// Propulsion along cubics of `X_RS`.
    Propel(Propulsion),
    /// Self motion: prescribed joints, base from momentum conservation.
    SelfMotion(SelfMotion),
}

/// A propulsion: cubic trajectories of `X_RS = (x, y, theta0)` and the data to recover the
/// base pose and the thrust.
#[derive(Debug, Clone)]
pub struct Propulsion {
    /// Cubics of x, y, theta0 in time since the start.
    pub cubic: [Cubic; 3],
    /// Centre of mass of RS in F0 (joints locked).
    pub rho_c: DVec2,
    /// Mass of RS (kg).
    pub mass: f64,
    /// Centroidal inertia of RS (kg m^2).
    pub inertia: f64,
    /// The duration first asked for (s); the segment's may be longer if stretched.
    pub requested: f64,
}

/// A self motion: the joint path and the integrated base angle.
#[derive(Debug, Clone)]
pub struct SelfMotion {
    /// The joint path.
    pub path: JointPath,
    /// Robot inertia (held parts in link 3).
    pub inertia: RobotInertia,
    /// Angular momentum about the RS centre of mass (constant).
    pub l_c: f64,
    /// RS centre of mass at the start (m).
    pub c0: DVec2,
    /// RS centre-of-mass velocity (constant).
    pub v_c: DVec2,
    /// Integration step (s).
    pub h: f64,
    /// Base angle at `t0 + k h`.
    pub theta: Vec<f64>,
}

/// A piece of motion on `[t0, t1]` starting from `start` (the state just after any event
/// at `t0`).
#[derive(Debug, Clone)]
pub struct Segment {
    /// Step index.
    pub step: usize,
    /// Step command.
    pub primitive: &'static str,
    /// Start time (s).
    pub t0: f64,
    /// End time (s).
    pub t1: f64,
    /// State at `t0`.
    pub start: World,
    /// The motion.
    pub motion: Motion,
}

/// Thrust at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Thrust {
    /// Force of each quad-thruster in F (N).
    pub force: [DVec2; 2],
    /// Point of action of each in F (m).
    pub point: [DVec2; 2],
    /// Nozzle thrusts (N).
    pub nozzles: [[f64; 4]; 2],
}

/// An event of the record: a primitive's start or end, or an impulsive event.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Time (s).
    pub t: f64,
    /// Step index.
    pub step: usize,
    /// Step command.
    pub primitive: &'static str,
    /// `start`, `end`, `dock-`, `dock+`, `pickup-`, `pickup+`, `release-`, `release+`,
    /// `join`.
    pub event: &'static str,
    /// Node of Fig. 8 (1-4) for PDK/PDR events.
    pub node: Option<u8>,
    /// Rates of RS, MS, AS at this event.
    pub rates: [[f64; 3]; 3],
}

/// The node rates of one PDK or PDR (Fig. 8): RS and the target table's rates at node 1
/// (start), 2 (just before docking), 3 (just before pickup/release), 4 (just after).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeReport {
    /// Step index.
    pub step: usize,
    /// `PDK` or `PDR`.
    pub primitive: &'static str,
    /// The table docked with.
    pub table: TableId,
    /// Per node: time, RS rates, table rates.
    pub nodes: [(f64, [f64; 3], [f64; 3]); 4],
    /// The strategy's table rates for node 4.
    pub desired: [f64; 3],
    /// Requested and planned propulsion durations (s).
    pub duration: (f64, f64),
}

/// The bodies just before and just after an impulsive event (for checks of the maps).
#[derive(Debug, Clone, PartialEq)]
pub struct Impulse {
    /// Time (s).
    pub t: f64,
    /// Step index.
    pub step: usize,
    /// `dock`, `pickup`, `release` or `join`.
    pub kind: &'static str,
    /// All bodies before, in the order of [`crate::world::body_names`].
    pub before: Vec<BodyState>,
    /// All bodies after.
    pub after: Vec<BodyState>,
}

/// One line of progress per step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// Step index.
    pub step: usize,
    /// Number of steps.
    pub of: usize,
    /// Step command.
    pub primitive: &'static str,
    /// Start and end time (s).
    pub t: (f64, f64),
    /// What happened, for a person.
    pub summary: String,
}

/// The whole computed assembly.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The scenario's facility.
    pub model: Model,
    /// The motion, in time order, covering `[0, t_end]`.
    pub segments: Vec<Segment>,
    /// Events in time order.
    pub events: Vec<Event>,
    /// Node rates of each PDK/PDR.
    pub nodes: Vec<NodeReport>,
    /// Progress lines.
    pub reports: Vec<StepReport>,
    /// Bodies before and after each impulsive event.
    pub impulses: Vec<Impulse>,
    /// The state at the end.
    pub end: World,
    /// End time (s).
    pub t_end: f64,
}

impl Segment {
    /// The state at time `t` (`t0 <= t <= t1`).
    pub fn state_at(&self, model: &Model, t: f64) -> World {
        let tau = (t - self.t0).max(0.0);
        let mut w = self.start.clone();
        match &self.motion {
            Motion::Drift => w.drift(model, tau),
            Motion::Propel(p) => {
                w.drift(model, tau);
                let (x, vx, _) = p.cubic[0].eval(tau);
                let (y, vy, _) = p.cubic[1].eval(tau);
                let (th, om, _) = p.cubic[2].eval(tau);
                let c = DVec2::new(x, y);
                let o = c - rotate(th, p.rho_c);
                w.robot.base = Pose { p: o, theta: th };
                w.robot.twist = Twist::new(vx, vy, om).shifted(o - c);
            }
            Motion::SelfMotion(s) => {
                w.drift(model, tau);
                let (theta, q, qd, fr) = s.sample(model, tau);
                let c = s.c0 + s.v_c * tau;
                let o = c - rotate(theta, fr.posture.rs_com);
                w.robot.base = Pose { p: o, theta };
                w.robot.twist = Twist {
                    v: s.v_c + rotate(theta, fr.v_rel),
                    omega: fr.omega0,
                };
                w.robot.q = q;
                w.robot.qd = qd;
            }
        }
        w
    }

    /// The thrust at time `t` (zero outside propulsion).
    pub fn thrust_at(&self, model: &Model, t: f64) -> Thrust {
        let w = self.state_at(model, t);
        let base = w.robot.base;
        let th = model.robot.thrusters();
        let point = [
            base.transform(th[0].position),
            base.transform(th[1].position),
        ];
        match &self.motion {
            Motion::Propel(p) => {
                let al = p.allocation(model, t - self.t0).unwrap_or(Allocation {
                    force: [DVec2::ZERO; 2],
                    nozzles: [[0.0; 4]; 2],
                    total: 0.0,
                });
                Thrust {
                    force: [
                        rotate(base.theta, al.force[0]),
                        rotate(base.theta, al.force[1]),
                    ],
                    point,
                    nozzles: al.nozzles,
                }
            }
            _ => Thrust {
                point,
                ..Thrust::default()
            },
        }
    }
}

impl Propulsion {
    /// The nozzle allocation at `tau` seconds into the propulsion (forces in F0 axes).
    pub fn allocation(&self, model: &Model, tau: f64) -> Result<Allocation, AllocError> {
        let (_, _, ax) = self.cubic[0].eval(tau);
        let (_, _, ay) = self.cubic[1].eval(tau);
        let (th, _, al) = self.cubic[2].eval(tau);
        let f = rotate(-th, DVec2::new(ax, ay) * self.mass);
        allocate(model.robot.thrusters(), self.rho_c, f, self.inertia * al)
    }
}

impl SelfMotion {
    fn omega0(&self, model: &Model, tau: f64) -> f64 {
        let (q, qd) = self.path.eval(tau);
        kinematics::free_base_rates(&model.robot, &self.inertia, &q, &qd, self.l_c).omega0
    }

    /// Integrates the base angle on the grid (Gauss-Legendre, 3 points per step).
    fn integrate(&mut self, model: &Model, theta0: f64) {
        let n = (self.path.duration() / self.h).ceil().max(1.0) as usize;
        self.h = self.path.duration() / n as f64;
        self.theta.clear();
        self.theta.reserve(n + 1);
        let mut th = theta0;
        self.theta.push(th);
        for k in 0..n {
            let (a, b) = (k as f64 * self.h, (k + 1) as f64 * self.h);
            th += gauss3(a, b, |t| self.omega0(model, t));
            self.theta.push(th);
        }
    }

    /// Base angle, joints and base rates at `tau` into the motion.
    fn sample(
        &self,
        model: &Model,
        tau: f64,
    ) -> (f64, [f64; NJ], [f64; NJ], kinematics::FreeBaseRates) {
        let k = ((tau / self.h).floor() as usize).min(self.theta.len() - 1);
        let tk = k as f64 * self.h;
        let mut theta = self.theta[k];
        if tau > tk + 1e-15 {
            theta += gauss3(tk, tau, |t| self.omega0(model, t));
        }
        let (q, qd) = self.path.eval(tau);
        let fr = kinematics::free_base_rates(&model.robot, &self.inertia, &q, &qd, self.l_c);
        (theta, q, qd, fr)
    }

    /// One integration step of the base angle from `tau` (for benchmarks).
    pub fn step(&self, model: &Model, tau: f64) -> f64 {
        gauss3(tau, tau + self.h, |t| self.omega0(model, t))
    }
}

fn inertial(s: &SystemState) -> Inertial {
    Inertial {
        mass: s.mass,
        inertia: s.inertia,
        com: s.com,
    }
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn tw(a: Vector3<f64>) -> Twist {
    Twist::new(a[0], a[1], a[2])
}

/// The end state of a propulsion of a given duration: `X_RS` and its rates.
type PropulsionTarget = Result<(Pose, [f64; 3]), PlanError>;

/// Where a docking must put the robot: the base pose, and the contact point.
struct DockPose {
    base: Pose,
    contact: DVec2,
}

struct Planner<'a> {
    model: &'a Model,
    settings: &'a Settings,
    world: World,
    t: f64,
    /// Start time of the run: the plan may last [`MAX_SIMULATED_TIME`] from it.
    t_start: f64,
    /// Duration of the self motions and propulsions so far (s): at most
    /// [`MAX_INTEGRATION_STEPS`] integration steps.
    integrated: f64,
    step: usize,
    primitive: &'static str,
    segments: Vec<Segment>,
    events: Vec<Event>,
    nodes: Vec<NodeReport>,
    impulses: Vec<Impulse>,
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
    fn err(&self, msg: impl Into<String>) -> PlanError {
        PlanError {
            step: self.step,
            primitive: self.primitive,
            msg: msg.into(),
        }
    }

    fn wp_name(&self, w: usize) -> &str {
        &self.model.workpieces[w].name
    }

    fn part(&self, name: &str) -> Result<usize, PlanError> {
        self.model
            .workpiece_index(name)
            .ok_or_else(|| self.err(format!("unknown workpiece \"{name}\"")))
    }

    fn event(&mut self, event: &'static str, node: Option<u8>) {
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
    fn impulse(&mut self, kind: &'static str, f: impl FnOnce(&mut Self)) {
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

    fn require_free(&self, what: &str) -> Result<(), PlanError> {
        if let Some(d) = self.world.dock {
            return Err(self.err(format!(
                "{what} while docked with {} (pick up or release first)",
                d.table.system_name()
            )));
        }
        Ok(())
    }

    /// Simulated time left before [`MAX_SIMULATED_TIME`] (s).
    fn time_left(&self) -> f64 {
        self.t_start + MAX_SIMULATED_TIME - self.t
    }

    /// Self motion and propulsion time left before [`MAX_INTEGRATION_STEPS`] (s).
    fn integration_left(&self) -> f64 {
        MAX_INTEGRATION_STEPS * self.settings.integration_step - self.integrated
    }

    /// Counts `duration` seconds of integrated motion against the budget.
    fn integrate_for(&mut self, duration: f64) -> Result<(), PlanError> {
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
    fn push(&mut self, motion: Motion, duration: f64) -> Result<(), PlanError> {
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
            } => {
                self.require_free("self motion")?;
                let q0 = self.world.robot.q;
                let mut points = vec![q0];
                let mut join_parts = None;
                if !via.is_empty() {
                    points.extend(via.iter().map(|v| v.map(f64::to_radians)));
                } else if let Some([x, y]) = join {
                    let (xw, xf) = x.split_once('.').unwrap_or((x, ""));
                    let (yw, yf) = y.split_once('.').unwrap_or((y, ""));
                    let (xi, yi) = (self.part(xw)?, self.part(yw)?);
                    let q1 = self.join_posture(xi, xf, yi, yf)?;
                    points.push(q1);
                    join_parts = Some((xi, yi));
                } else {
                    let mut q1 = q0;
                    for (arm, target) in [(ArmId::A, a), (ArmId::B, b)] {
                        if let Some(t) = target {
                            let j = 3 * arm.index();
                            let cur = [q0[j], q0[j + 1], q0[j + 2]];
                            let sol =
                                kinematics::arm_ik(&self.model.robot, arm, &t.pose, t.elbow, cur)
                                    .map_err(|e| self.err(e.to_string()))?;
                            q1[j..j + 3].copy_from_slice(&sol);
                        }
                    }
                    points.push(q1);
                }
                let path = JointPath {
                    points,
                    leg: *duration,
                };
                let rs = self.world.rs(self.model);
                let mut sm = SelfMotion {
                    inertia: self.world.robot_inertia(self.model),
                    l_c: rs.inertia * self.world.robot.twist.omega,
                    c0: rs.com,
                    v_c: rs.v,
                    h: self.settings.integration_step,
                    theta: Vec::new(),
                    path,
                };
                self.integrate_for(sm.path.duration())?;
                sm.integrate(self.model, self.world.robot.base.theta);
                let th0 = self.world.robot.base.theta;
                let total = sm.path.duration();
                self.push(Motion::SelfMotion(sm), total)?;
                let dth = (self.world.robot.base.theta - th0).to_degrees();
                let mut s = format!("self motion {total:.2} s, base turned {dth:+.3} deg");
                if let Some((xi, yi)) = join_parts {
                    self.join(xi, yi)?;
                    s += &format!(", joined {} to {}", self.wp_name(xi), self.wp_name(yi));
                }
                Ok(s)
            }
            Step::P {
                to,
                rates,
                duration,
            } => {
                self.require_free("propulsion")?;
                let target = (*to, *rates);
                let (t, req) = self.propel(*duration, &mut |_, _| Ok(target))?;
                Ok(format!(
                    "propulsion {t:.2} s{} to X_RS = ({:.3}, {:.3}, {:.2} deg)",
                    stretched(t, req),
                    to.p.x,
                    to.p.y,
                    to.theta.to_degrees()
                ))
            }
            Step::D { part, arm, slot } => {
                self.require_free("docking")?;
                let w = self.part(part)?;
                let (table, arm, slot, pose) =
                    self.dock_target(w, *arm, slot.as_deref(), self.t)?;
                let cur = self.world.robot.base;
                let dp = (cur.p - pose.base.p).length();
                let da = wrap_angle(cur.theta - pose.base.theta).abs();
                if dp > self.settings.dock_tolerance || da > self.settings.dock_angle_tolerance {
                    return Err(self.err(format!(
                        "nothing to dock with: the contact is {:.4} m and {:.3} deg off (tolerance {} m, {:.3} deg)",
                        dp,
                        da.to_degrees(),
                        self.settings.dock_tolerance,
                        self.settings.dock_angle_tolerance.to_degrees()
                    )));
                }
                self.dock(table, arm, w, slot, pose.contact, None)?;
                Ok(format!(
                    "docked with {} at {}",
                    table.system_name(),
                    self.wp_name(w)
                ))
            }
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

    /// The arm holding a workpiece (through joins), if any.
    fn holding_arm(&self, w: usize) -> Option<ArmId> {
        match self.world.owner(w) {
            Owner::Robot(a) => Some(a),
            Owner::Table(_) => None,
        }
    }

    fn gripper_busy(&self, arm: ArmId) -> Option<usize> {
        self.world
            .holders
            .iter()
            .position(|h| matches!(h, Holder::Gripper { arm: a, .. } if *a == arm))
    }

    /// Posture that puts feature `xf` of held part `x` on feature `yf` of held part `y`.
    fn join_posture(&self, x: usize, xf: &str, y: usize, yf: &str) -> Result<[f64; NJ], PlanError> {
        let m = self.model;
        let (Some(ax), Some(ay)) = (self.holding_arm(x), self.holding_arm(y)) else {
            return Err(self.err(format!(
                "a join needs both {} and {} held by the robot",
                self.wp_name(x),
                self.wp_name(y)
            )));
        };
        if ax == ay {
            return Err(self.err("a join needs the two parts in different grippers"));
        }
        if self.world.root(x) != x || !matches!(self.world.holders[x], Holder::Gripper { .. }) {
            return Err(self.err(format!(
                "{} must be held directly by a gripper",
                self.wp_name(x)
            )));
        }
        let fx = m.workpieces[x]
            .feature(xf)
            .ok_or_else(|| self.err(format!("no feature {xf}")))?;
        let fy = m.workpieces[y]
            .feature(yf)
            .ok_or_else(|| self.err(format!("no feature {yf}")))?;
        let links = kinematics::link_frames(&m.robot, &self.world.robot.q);
        let y_in_f0 = links[3 * ay.index() + 2].compose(&self.world.pose_in_owner(y));
        let x_in_f0 = y_in_f0.compose(&fy.pose).compose(&fx.pose.inverse());
        let link3 = x_in_f0.compose(&self.world.pose_in_owner(x).inverse());
        let grip = link3.compose(&m.robot.arm(ax).gripper);
        let j = 3 * ax.index();
        let q = self.world.robot.q;
        let sol = kinematics::arm_ik(&m.robot, ax, &grip, None, [q[j], q[j + 1], q[j + 2]])
            .map_err(|e| self.err(format!("join: {e}")))?;
        let mut q1 = q;
        q1[j..j + 3].copy_from_slice(&sol);
        Ok(q1)
    }

    fn join(&mut self, x: usize, y: usize) -> Result<(), PlanError> {
        let m = self.model;
        let frames = self.world.robot_frames(m);
        let (px, _) = self.world.workpiece_frame(x, &frames);
        let (py, _) = self.world.workpiece_frame(y, &frames);
        self.impulse("join", |p| {
            p.world.holders[x] = Holder::Joined {
                to: y,
                rel: py.inverse().compose(&px),
            }
        });
        self.event("join", None);
        Ok(())
    }

    /// The docking target for part `w`: a pickup docking (arm given: the gripper meets
    /// the part's grasp frame) or a release docking (slot given: the held part's frame
    /// meets the slot), with the tables where they will be at time `t`.
    fn dock_target(
        &self,
        w: usize,
        arm: Option<ArmId>,
        slot: Option<&str>,
        t: f64,
    ) -> Result<(TableId, ArmId, Option<usize>, DockPose), PlanError> {
        let m = self.model;
        let links = kinematics::link_frames(&m.robot, &self.world.robot.q);
        let tau = t - self.t;
        let table_pose_at = |tid: TableId| {
            let ts = self.world.table_system(m, tid);
            crate::world::drift_frame(
                self.world.tables[tid.index()].pose,
                ts.com,
                ts.v,
                ts.omega,
                tau,
            )
            .0
        };
        match (arm, slot) {
            (Some(arm), None) => {
                let table = match self.world.owner(w) {
                    Owner::Table(t) => t,
                    Owner::Robot(a) => {
                        return Err(self.err(format!(
                            "cannot pick {}: it is not on a table (held by arm {})",
                            self.wp_name(w),
                            a.name()
                        )))
                    }
                };
                if self.world.root(w) != w {
                    return Err(self.err(format!("{} is joined to another part", self.wp_name(w))));
                }
                if let Some(h) = self.gripper_busy(arm) {
                    return Err(self.err(format!(
                        "gripper {} already holds {}",
                        arm.name(),
                        self.wp_name(h)
                    )));
                }
                let grasp = table_pose_at(table)
                    .compose(&self.world.pose_in_owner(w))
                    .compose(&m.workpieces[w].grasp);
                let grip_in_f0 = kinematics::gripper_in_base(&m.robot, &links, arm);
                Ok((
                    table,
                    arm,
                    None,
                    DockPose {
                        base: grasp.compose(&grip_in_f0.inverse()),
                        contact: grasp.p,
                    },
                ))
            }
            (None, Some(slot)) => {
                let table = TableId::Assembly;
                let name = slot.strip_prefix("AS:").unwrap_or(slot);
                let k = m.table(table).slot_index(name).ok_or_else(|| {
                    self.err(format!("the assembly table has no slot \"{name}\""))
                })?;
                let Some(arm) = self.holding_arm(w) else {
                    return Err(self.err(format!(
                        "cannot release {}: the robot does not hold it",
                        self.wp_name(w)
                    )));
                };
                if let Some(o) = self
                    .world
                    .holders
                    .iter()
                    .position(|h| matches!(h, Holder::Slot { table: tt, slot, .. } if *tt == table && *slot == k))
                {
                    return Err(self.err(format!("slot {name} of AS is taken by {}", self.wp_name(o))));
                }
                let target = table_pose_at(table).compose(&m.table(table).slots[k].pose);
                let part_in_f0 = links[3 * arm.index() + 2].compose(&self.world.pose_in_owner(w));
                Ok((
                    table,
                    arm,
                    Some(k),
                    DockPose {
                        base: target.compose(&part_in_f0.inverse()),
                        contact: target.p,
                    },
                ))
            }
            _ => Err(self.err("a docking needs an arm (pickup) or a slot (release)")),
        }
    }

    /// The plastic impact of Eqs. (8)-(14) at `contact`. `node` marks the pre-dock event.
    fn dock(
        &mut self,
        table: TableId,
        arm: ArmId,
        part: usize,
        slot: Option<usize>,
        contact: DVec2,
        node: Option<u8>,
    ) -> Result<(), PlanError> {
        let s = self.world.systems(self.model);
        let ts = *s.table(table);
        let maps = dock_maps(&inertial(&s.rs), &inertial(&ts), contact)
            .map_err(|e| self.err(e.to_string()))?;
        self.event("dock-", node);
        let (ts1, rs1) = maps.apply(v3(ts.rates()), v3(s.rs.rates()));
        self.impulse("dock", |p| {
            p.world.set_rs_rates(p.model, tw(rs1));
            p.world.set_table_rates(p.model, table, tw(ts1));
            p.world.dock = Some(Dock {
                table,
                arm,
                part,
                slot,
            });
        });
        self.event("dock+", None);
        Ok(())
    }

    fn pickup(&mut self, nodes: Option<(u8, u8)>) -> Result<(), PlanError> {
        let m = self.model;
        let Some(d) = self.world.dock else {
            return Err(self.err("pickup needs a docking first"));
        };
        if d.slot.is_some() {
            return Err(self.err("the docking was made for a release, not a pickup"));
        }
        let w = d.part;
        if self.world.owner(w) != Owner::Table(d.table) {
            return Err(self.err(format!(
                "pickup from an empty slot: {} is not on {}",
                self.wp_name(w),
                d.table.system_name()
            )));
        }
        self.event("pickup-", nodes.map(|n| n.0));
        let frames = self.world.robot_frames(m);
        let (pw, _) = self.world.workpiece_frame(w, &frames);
        let link3 = frames[3 + 3 * d.arm.index()].0;
        self.impulse("pickup", |p| {
            p.world.holders[w] = Holder::Gripper {
                arm: d.arm,
                rel: link3.inverse().compose(&pw),
            };
            p.world.dock = None;
        });
        self.event("pickup+", nodes.map(|n| n.1));
        Ok(())
    }

    fn release(&mut self, nodes: Option<(u8, u8)>) -> Result<(), PlanError> {
        let m = self.model;
        let Some(d) = self.world.dock else {
            return Err(self.err("release needs a docking first"));
        };
        let Some(slot) = d.slot else {
            return Err(self.err("the docking was made for a pickup, not a release"));
        };
        let w = d.part;
        if self.holding_arm(w).is_none() {
            return Err(self.err(format!("release of a part not held: {}", self.wp_name(w))));
        }
        self.event("release-", nodes.map(|n| n.0));
        let frames = self.world.robot_frames(m);
        let root = self.world.root(w);
        let members: Vec<usize> = (0..m.workpieces.len())
            .filter(|&i| self.world.root(i) == root)
            .collect();
        let table_pose = self.world.tables[d.table.index()].pose;
        let poses: Vec<Pose> = members
            .iter()
            .map(|&i| self.world.workpiece_frame(i, &frames).0)
            .collect();
        let pw = poses[members.iter().position(|&i| i == w).unwrap_or(0)];
        self.impulse("release", |p| {
            for (&i, pose) in members.iter().zip(poses.iter()) {
                p.world.holders[i] = if i == w {
                    Holder::Slot {
                        table: d.table,
                        slot,
                        rel: table_pose.inverse().compose(pose),
                    }
                } else {
                    Holder::Joined {
                        to: w,
                        rel: pw.inverse().compose(pose),
                    }
                };
            }
            p.world.dock = None;
        });
        self.event("release+", nodes.map(|n| n.1));
        Ok(())
    }

    /// Plans a propulsion of requested duration `req` to the state `target(T)` (pose and
    /// rates of `X_RS` for a propulsion of duration `T`); stretches or refuses it when the
    /// nozzles cannot give the thrust. Returns the planned and the requested duration.
    fn propel(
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

    /// PDK (arm given) or PDR (slot given): propel, dock, then pick or release, so that
    /// the table ends with the rates the strategy wants.
    fn pd_sequence(
        &mut self,
        w: usize,
        arm: Option<ArmId>,
        slot: Option<&str>,
        req: f64,
        dwell: f64,
        desired: [f64; 3],
    ) -> Result<String, PlanError> {
        self.require_free("propulsion")?;
        let m = self.model;
        // Validate the geometry now, with the tables where they are, for a clear error.
        let (table, _, _, _) = self.dock_target(w, arm, slot, self.t)?;
        let s1 = self.world.systems(m);
        let node1 = (self.t, s1.rs.rates(), s1.table(table).rates());
        let ri_now = self.world.robot_inertia(m);
        let pick = arm.is_some();
        // The systems after the pickup/release, as mass partitions at the docking.
        let mut target = |pl: &Self, t: f64| -> Result<(Pose, [f64; 3]), PlanError> {
            let (table, _, _, dp) = pl.dock_target(w, arm, slot, pl.t + t)?;
            let mut at_dock = pl.world.clone();
            at_dock.drift(m, t);
            let posture = kinematics::posture(&m.robot, &ri_now, &at_dock.robot.q);
            let c_rs = dp.base.transform(posture.rs_com);
            let ts = at_dock.table_system(m, table);
            // The parts changing hands, and the table system after.
            let moving: Vec<usize> = if pick {
                vec![w]
            } else {
                let root = pl.world.root(w);
                (0..m.workpieces.len())
                    .filter(|&i| pl.world.root(i) == root)
                    .collect()
            };
            // Positions at docking of the moving parts: from the table (pickup) or the robot
            // at its docking pose (release).
            let mut rs_at = at_dock.clone();
            rs_at.robot.base = dp.base;
            let frames = rs_at.robot_frames(m);
            let mut mw = 0.0;
            let mut cw = DVec2::ZERO;
            for &i in &moving {
                let (pose, _) = rs_at.workpiece_frame(i, &frames);
                mw += m.workpieces[i].mass;
                cw += pose.p * m.workpieces[i].mass;
            }
            cw /= mw;
            let (m_after, c_after) = if pick {
                (ts.mass - mw, (ts.com * ts.mass - cw * mw) / (ts.mass - mw))
            } else {
                (ts.mass + mw, (ts.com * ts.mass + cw * mw) / (ts.mass + mw))
            };
            let _ = m_after;
            let m_tot = posture.mass + ts.mass;
            let c_tot = (c_rs * posture.mass + ts.com * ts.mass) / m_tot;
            let om = desired[2];
            // Node 4 -> node 3: the combined body's field at pickup time gives the table
            // the desired rates at its new centre of mass; rotate the geometry by the dwell.
            let g = rotate(om * dwell, c_after - c_tot);
            let v_tot = DVec2::new(desired[0], desired[1]) - om * crate::geom::perp(g);
            let field = Twist {
                v: v_tot,
                omega: om,
            };
            let ts_after_dock = field.shifted(ts.com - c_tot);
            // Node 3 -> node 2: invert the docking map.
            let rs_in = Inertial {
                mass: posture.mass,
                inertia: posture.inertia,
                com: c_rs,
            };
            let maps =
                dock_maps(&rs_in, &inertial(&ts), dp.contact).map_err(|e| pl.err(e.to_string()))?;
            let rs_before = maps
                .robot_rates_for(v3(ts.rates()), v3(ts_after_dock.to_array()))
                .map_err(|e| pl.err(e.to_string()))?;
            Ok((
                Pose {
                    p: c_rs,
                    theta: dp.base.theta,
                },
                [rs_before[0], rs_before[1], rs_before[2]],
            ))
        };
        let (t_p, _) = self.propel(req, &mut target)?;
        // Dock at the predicted pose: the propulsion ends exactly there.
        let (table, arm_used, slot_k, dp) = self.dock_target(w, arm, slot, self.t)?;
        let miss = (self.world.robot.base.p - dp.base.p).length();
        let miss_a = wrap_angle(self.world.robot.base.theta - dp.base.theta).abs();
        if miss > 1e-6 || miss_a > 1e-6 {
            return Err(self.err(format!(
                "internal: the propulsion ends {miss:.2e} m / {miss_a:.2e} rad from the docking pose"
            )));
        }
        let s2 = self.world.systems(m);
        let node2 = (self.t, s2.rs.rates(), s2.table(table).rates());
        self.dock(table, arm_used, w, slot_k, dp.contact, Some(2))?;
        if dwell > 0.0 {
            self.push(Motion::Drift, dwell)?;
        }
        let s3 = self.world.systems(m);
        let node3 = (self.t, s3.rs.rates(), s3.table(table).rates());
        if pick {
            self.pickup(Some((3, 4)))?;
        } else {
            self.release(Some((3, 4)))?;
        }
        let s4 = self.world.systems(m);
        let node4 = (self.t, s4.rs.rates(), s4.table(table).rates());
        let err = (0..3)
            .map(|i| (node4.2[i] - desired[i]).abs())
            .fold(0.0, f64::max);
        if err > 1e-6 {
            return Err(self.err(format!(
                "internal: the {} rates after the sequence miss the strategy by {err:.2e}",
                table.system_name()
            )));
        }
        self.nodes.push(NodeReport {
            step: self.step,
            primitive: self.primitive,
            table,
            nodes: [node1, node2, node3, node4],
            desired,
            duration: (req, t_p),
        });
        Ok(format!(
            "propulsion {t_p:.2} s{}, docked with {} at t = {:.2} s, {} {} at t = {:.2} s",
            stretched(t_p, req),
            table.system_name(),
            node2.0,
            if pick { "picked" } else { "released" },
            self.wp_name(w),
            node4.0
        ))
    }
}

fn stretched(t: f64, req: f64) -> String {
    if t > req {
        format!(" (stretched from {req:.2} s)")
    } else {
        String::new()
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
