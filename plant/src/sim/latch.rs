//! The latches of [`PlantSim`] and what they do: capture (centering, the plastic
//! impact as a momentum-conserving projection, the rigid latch), pickup, release,
//! unlatch, the gripper opening that joins two parts or faults, and the events they
//! record ([`PlantEvent`], [`PlantEventKind`], [`EventBodies`]).
//!
//! See "Latch, pickup, release, join" in the [module documentation](super).

use float_shared::geom::{cross, wrap_angle, Pose, Twist};
use float_shared::kinematics::{body_frames, link_frames, NB, NJ};
use float_shared::model::{ArmId, Model, TableId};
use float_shared::wire::{
    EventKind, PlantEventCode, PlantEventMsg, Stamp, TruthBody, MAX_BODIES, NO_INDEX,
};
use float_shared::world::{Holder, Owner};
use glam::DVec2;
use nalgebra::Cholesky;

use super::{PlantSim, MAX_WORKPIECES};
use crate::dynamics::{mass_matrix, GenVector, RobotDynState, NDOF};

/// What a latch holds on to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LatchTarget {
    /// (a) A workpiece resting in a table slot, to pick up.
    Part(usize),
    /// (b) A free slot of the table, under a held part, to release onto.
    Slot {
        /// The held part whose frame met the slot.
        part: usize,
        /// Slot index on the table.
        slot: usize,
    },
}

/// A latch in force: the table is part of link 3 of the arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latch {
    /// The table latched.
    pub table: TableId,
    /// What was captured.
    pub target: LatchTarget,
    /// The table frame in the link-3 frame (constant while latched).
    pub rel: Pose,
}

/// What happened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlantEventKind {
    /// A latch captured: (a) `slot = None`, the workpiece `part` to pick; (b) the held
    /// `part` on the free `slot`.
    Capture {
        /// The arm.
        arm: ArmId,
        /// The table.
        table: TableId,
        /// The workpiece at the contact.
        part: usize,
        /// The slot, for a release latch.
        slot: Option<usize>,
        /// How far the centering moved the table at the contact (m).
        offset: f64,
        /// How far it turned the table (rad, signed).
        offset_angle: f64,
        /// Kinetic energy of all bodies before the impact (J).
        ke_before: f64,
        /// Kinetic energy of all bodies after it (J).
        ke_after: f64,
    },
    /// The workpiece moved from the table to the gripper; the latch ended.
    Pickup {
        /// The arm.
        arm: ArmId,
        /// The table it came from.
        table: TableId,
        /// The workpiece.
        part: usize,
    },
    /// The part (and what is joined to it) moved to the slot; the latch ended.
    Release {
        /// The arm.
        arm: ArmId,
        /// The table.
        table: TableId,
        /// The part placed on the slot.
        part: usize,
        /// The slot.
        slot: usize,
    },
    /// The prismatic joint lifted without a pickup or release: the latch ended, nothing
    /// changed hands.
    Unlatch {
        /// The arm.
        arm: ArmId,
        /// The table.
        table: TableId,
    },
    /// `part` (held by `arm`, which let go) joined `to`, held by the other arm.
    Join {
        /// The gripper that opened.
        arm: ArmId,
        /// The part whose feature met.
        part: usize,
        /// The part it joined.
        to: usize,
        /// Kinetic energy before (J).
        ke_before: f64,
        /// Kinetic energy after (J).
        ke_after: f64,
    },
    /// A gripper was opened holding `part` with nothing to join or release onto: the
    /// jaws keep the part.
    GripperFault {
        /// The arm.
        arm: ArmId,
        /// The part still held.
        part: usize,
    },
}

/// An event of the plant, at the physics step it happened in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantEvent {
    /// The tick (control period) it happened in: the tick counter before the step.
    pub tick: u64,
    /// Simulated time (s).
    pub t: f64,
    /// What happened.
    pub kind: PlantEventKind,
}

/// All bodies just before and just after an event (as in
/// [`Truth::bodies`](float_shared::wire::Truth::bodies)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EventBodies {
    /// Bodies before the event.
    pub before: [TruthBody; MAX_BODIES],
    /// Bodies after it.
    pub after: [TruthBody; MAX_BODIES],
    /// Number of bodies used.
    pub n: usize,
}

impl PlantEvent {
    /// The wire code of the event ([`EventKind`]); `None` for unlatch and faults.
    pub fn code(&self) -> Option<u8> {
        match self.kind {
            PlantEventKind::Capture { .. } => Some(EventKind::Dock.into()),
            PlantEventKind::Pickup { .. } => Some(EventKind::Pickup.into()),
            PlantEventKind::Release { .. } => Some(EventKind::Release.into()),
            PlantEventKind::Join { .. } => Some(EventKind::Join.into()),
            PlantEventKind::Unlatch { .. } | PlantEventKind::GripperFault { .. } => None,
        }
    }

    /// The event as published on `float/plant/events` (a row of `plant_events.csv`),
    /// stamped with the tick's `stamp`.
    pub fn to_msg(&self, stamp: Stamp) -> PlantEventMsg {
        let idx = |i: usize| i as u32;
        let mut m = PlantEventMsg {
            stamp,
            t_s: self.t,
            table: u8::MAX,
            part: NO_INDEX,
            slot: NO_INDEX,
            to: NO_INDEX,
            ..PlantEventMsg::default()
        };
        let (code, arm) = match self.kind {
            PlantEventKind::Capture {
                arm,
                table,
                part,
                slot,
                offset,
                offset_angle,
                ke_before,
                ke_after,
            } => {
                (m.table, m.part, m.slot) =
                    (table.index() as u8, idx(part), slot.map_or(NO_INDEX, idx));
                (m.offset_m, m.offset_rad, m.ke_before, m.ke_after) =
                    (offset, offset_angle, ke_before, ke_after);
                m.has_energy = 1;
                (PlantEventCode::Capture, arm)
            }
            PlantEventKind::Pickup { arm, table, part } => {
                (m.table, m.part) = (table.index() as u8, idx(part));
                (PlantEventCode::Pickup, arm)
            }
            PlantEventKind::Release {
                arm,
                table,
                part,
                slot,
            } => {
                (m.table, m.part, m.slot) = (table.index() as u8, idx(part), idx(slot));
                (PlantEventCode::Release, arm)
            }
            PlantEventKind::Unlatch { arm, table } => {
                m.table = table.index() as u8;
                (PlantEventCode::Unlatch, arm)
            }
            PlantEventKind::Join {
                arm,
                part,
                to,
                ke_before,
                ke_after,
            } => {
                (m.part, m.to, m.ke_before, m.ke_after) = (idx(part), idx(to), ke_before, ke_after);
                m.has_energy = 1;
                (PlantEventCode::Join, arm)
            }
            PlantEventKind::GripperFault { arm, part } => {
                m.part = idx(part);
                (PlantEventCode::GripperFault, arm)
            }
        };
        m.kind = code.into();
        m.arm = arm.index() as u8;
        m
    }
}

/// Joint positions in F (joint `k` is link `k+1`'s frame origin).
fn joint_points(model: &Model, s: &RobotDynState) -> [DVec2; NJ] {
    let links = link_frames(&model.robot, &s.q);
    let mut out = [DVec2::ZERO; NJ];
    for k in 0..NJ {
        out[k] = s.base.transform(links[k].p);
    }
    out
}

/// `J^T (p, h)`: the generalized momentum of a body with linear momentum `p` and angular
/// momentum `h` about its centre of mass `c`, attached to link 3 of `arm`.
fn gen_momentum_on_link3(
    base: DVec2,
    joints: &[DVec2; NJ],
    arm: ArmId,
    c: DVec2,
    p: DVec2,
    h: f64,
) -> GenVector {
    let mut g = GenVector::zeros();
    g[0] = p.x;
    g[1] = p.y;
    g[2] = cross(c - base, p) + h;
    for k in 0..3 {
        let j = 3 * arm.index() + k;
        g[3 + j] = cross(c - joints[j], p) + h;
    }
    g
}

fn rates_vec(s: &RobotDynState) -> GenVector {
    GenVector::from_column_slice(&s.rates())
}

impl PlantSim {
    /// The latch of `world.dock`, if any, as of a start: its arm's prismatic joint down.
    pub(super) fn latch_from_dock(&mut self) {
        if let Some(d) = self.world.dock {
            let link3 = self.link3(d.arm).0;
            let target = match d.slot {
                Some(slot) => LatchTarget::Slot { part: d.part, slot },
                None => LatchTarget::Part(d.part),
            };
            self.latch[d.arm.index()] = Some(Latch {
                table: d.table,
                target,
                rel: link3
                    .inverse()
                    .compose(&self.world.tables[d.table.index()].pose),
            });
            self.prismatic_cmd[d.arm.index()] = true;
            self.prismatic_pos[d.arm.index()] = 1.0;
        }
    }

    /// The arm latched to table `t`, if any.
    pub(super) fn latched_table(&self, t: TableId) -> Option<ArmId> {
        ArmId::BOTH
            .into_iter()
            .find(|a| self.latch[a.index()].is_some_and(|l| l.table == t))
    }

    /// The part the gripper of `arm` holds directly, if any.
    pub(super) fn held_part(&self, arm: ArmId) -> Option<usize> {
        self.world
            .holders
            .iter()
            .position(|h| matches!(h, Holder::Gripper { arm: a, .. } if *a == arm))
    }

    fn owned_by(&self, i: usize, arm: ArmId) -> bool {
        self.world.owner(i) == Owner::Robot(arm)
    }

    fn slot_taken(&self, t: TableId, k: usize) -> bool {
        self.world
            .holders
            .iter()
            .any(|h| matches!(h, Holder::Slot { table, slot, .. } if *table == t && *slot == k))
    }

    fn within_latch(&self, a: &Pose, b: &Pose) -> Option<f64> {
        let d = (a.p - b.p).length();
        let da = wrap_angle(a.theta - b.theta).abs();
        (d <= self.cfg.latch_tolerance && da <= self.cfg.latch_angle_deg.to_radians()).then_some(d)
    }

    fn push_event(&mut self, t: f64, kind: PlantEventKind, before: [TruthBody; MAX_BODIES]) {
        let mut after = [[0.0; 8]; MAX_BODIES];
        let n = self.bodies_into(&mut after);
        self.events.push(PlantEvent {
            tick: self.tick,
            t,
            kind,
        });
        self.event_bodies.push(EventBodies { before, after, n });
    }

    /// After a physics step ending at `t`: pickup, release or unlatch of the latched arms
    /// whose prismatic joint is commanded up, capture for the free ones fully down.
    pub(super) fn latch_logic(&mut self, t: f64) {
        for arm in ArmId::BOTH {
            let a = arm.index();
            match self.latch[a] {
                Some(l) if !self.prismatic_cmd[a] => match l.target {
                    LatchTarget::Part(w) if self.grip_cmd[a] => self.pickup(arm, l, w, t),
                    LatchTarget::Slot { part, slot } if !self.grip_cmd[a] => {
                        self.release(arm, l, part, slot, t)
                    }
                    _ => {
                        let before = self.bodies();
                        self.latch[a] = None;
                        self.refresh_mass_props();
                        self.push_event(
                            t,
                            PlantEventKind::Unlatch {
                                arm,
                                table: l.table,
                            },
                            before,
                        );
                    }
                },
                None if self.prismatic_pos[a] >= 1.0 => self.try_capture(arm, t),
                _ => {}
            }
        }
    }

    fn try_capture(&mut self, arm: ArmId, t: f64) {
        let m = &self.model;
        let other = ArmId::BOTH[1 - arm.index()];
        let free = |tid: TableId| self.latch[other.index()].is_none_or(|l| l.table != tid);
        let link3 = self.link3(arm).0;
        let holds = (0..m.workpieces.len()).any(|i| self.owned_by(i, arm));
        // (target, table, new table pose, distance)
        let mut best: Option<(LatchTarget, TableId, Pose, f64)> = None;
        if !holds {
            if self.grip_cmd[arm.index()] {
                return;
            }
            let g = link3.compose(&m.robot.arm(arm).gripper);
            for (w, h) in self.world.holders.iter().enumerate() {
                let Holder::Slot { table, rel, .. } = *h else {
                    continue;
                };
                if !free(table) {
                    continue;
                }
                let grasp = m.workpieces[w].grasp;
                let frame = self.world.tables[table.index()]
                    .pose
                    .compose(&rel)
                    .compose(&grasp);
                if let Some(d) = self.within_latch(&g, &frame) {
                    if best.is_none_or(|b| d < b.3) {
                        let pose = g.compose(&grasp.inverse()).compose(&rel.inverse());
                        best = Some((LatchTarget::Part(w), table, pose, d));
                    }
                }
            }
        } else {
            for p in 0..m.workpieces.len() {
                if !self.owned_by(p, arm) {
                    continue;
                }
                let pf = link3.compose(&self.world.pose_in_owner(p));
                for tid in TableId::BOTH {
                    if !free(tid) {
                        continue;
                    }
                    let tpose = self.world.tables[tid.index()].pose;
                    for (k, slot) in m.table(tid).slots.iter().enumerate() {
                        if self.slot_taken(tid, k) {
                            continue;
                        }
                        let sf = tpose.compose(&slot.pose);
                        if let Some(d) = self.within_latch(&pf, &sf) {
                            if best.is_none_or(|b| d < b.3) {
                                let pose = pf.compose(&slot.pose.inverse());
                                best = Some((LatchTarget::Slot { part: p, slot: k }, tid, pose, d));
                            }
                        }
                    }
                }
            }
        }
        if let Some((target, table, pose, d)) = best {
            self.capture(arm, table, target, pose, d, t);
        }
    }

    /// Centering, plastic impact and rigid latch (see the module documentation).
    fn capture(
        &mut self,
        arm: ArmId,
        table: TableId,
        target: LatchTarget,
        new_pose: Pose,
        offset: f64,
        t: f64,
    ) {
        let before = self.bodies();
        let ke_before = self.kinetic_energy();
        let s = self.robot;
        let mp = self.table_mp[table.index()];
        let ts = self.world.tables[table.index()];
        let c_old = ts.pose.transform(mp.com);
        let v_old = ts.twist.velocity_at(c_old - ts.pose.p);
        let joints = joint_points(&self.model, &s);
        let p_gen = mass_matrix(&self.model.robot, &self.ri, &s) * rates_vec(&s)
            + gen_momentum_on_link3(
                s.base.p,
                &joints,
                arm,
                c_old,
                v_old * mp.mass,
                mp.inertia * ts.twist.omega,
            );
        let offset_angle = wrap_angle(new_pose.theta - ts.pose.theta);
        self.world.tables[table.index()].pose = new_pose;
        let link3 = self.link3(arm).0;
        self.latch[arm.index()] = Some(Latch {
            table,
            target,
            rel: link3.inverse().compose(&new_pose),
        });
        self.refresh_mass_props();
        self.set_rates_from_momentum(&p_gen);
        self.sync();
        let (part, slot) = match target {
            LatchTarget::Part(w) => (w, None),
            LatchTarget::Slot { part, slot } => (part, Some(slot)),
        };
        let ke_after = self.kinetic_energy();
        self.push_event(
            t,
            PlantEventKind::Capture {
                arm,
                table,
                part,
                slot,
                offset,
                offset_angle,
                ke_before,
                ke_after,
            },
            before,
        );
    }

    /// Solves `M(g) g_dot = p_gen` with the current (lumped) inertia for the rates.
    fn set_rates_from_momentum(&mut self, p_gen: &GenVector) {
        let m = mass_matrix(&self.model.robot, &self.ri, &self.robot);
        if let Some(ch) = Cholesky::new(m) {
            let gd = ch.solve(p_gen);
            if gd.iter().all(|v| v.is_finite()) {
                let mut r = [0.0; NDOF];
                r.copy_from_slice(gd.as_slice());
                self.robot = RobotDynState::from_coords(&self.robot.coords(), &r);
            }
        }
        self.resync_momentum();
    }

    fn pickup(&mut self, arm: ArmId, l: Latch, w: usize, t: f64) {
        let before = self.bodies();
        let m = &self.model;
        let rel = m
            .robot
            .arm(arm)
            .gripper
            .compose(&m.workpieces[w].grasp.inverse());
        self.world.holders[w] = Holder::Gripper { arm, rel };
        self.latch[arm.index()] = None;
        self.refresh_mass_props();
        self.push_event(
            t,
            PlantEventKind::Pickup {
                arm,
                table: l.table,
                part: w,
            },
            before,
        );
    }

    fn release(&mut self, arm: ArmId, l: Latch, part: usize, slot: usize, t: f64) {
        let before = self.bodies();
        let n = self.model.workpieces.len();
        let frames = {
            let s = &self.robot;
            body_frames(&self.model.robot, &s.base, &s.base_twist(), &s.q, &s.qd)
        };
        let mut member = [false; MAX_WORKPIECES];
        let mut pose = [Pose::IDENTITY; MAX_WORKPIECES];
        for i in 0..n {
            member[i] = self.owned_by(i, arm);
            pose[i] = self.world.workpiece_frame(i, &frames).0;
        }
        let slot_pose = self.model.table(l.table).slots[slot].pose;
        for i in 0..n {
            if i == part {
                self.world.holders[i] = Holder::Slot {
                    table: l.table,
                    slot,
                    rel: slot_pose,
                };
            } else if member[i] {
                self.world.holders[i] = Holder::Joined {
                    to: part,
                    rel: pose[part].inverse().compose(&pose[i]),
                };
            }
        }
        self.latch[arm.index()] = None;
        self.refresh_mass_props();
        self.push_event(
            t,
            PlantEventKind::Release {
                arm,
                table: l.table,
                part,
                slot,
            },
            before,
        );
    }

    /// A gripper command went from closed to open.
    pub(super) fn gripper_opened(&mut self, arm: ArmId, t: f64) {
        let n = self.model.workpieces.len();
        let Some(held) = self.held_part(arm) else {
            return;
        };
        if matches!(
            self.latch[arm.index()],
            Some(Latch {
                target: LatchTarget::Slot { .. },
                ..
            })
        ) {
            return; // the release comes with the lift
        }
        let other = ArmId::BOTH[1 - arm.index()];
        let frames = {
            let s = &self.robot;
            body_frames(&self.model.robot, &s.base, &s.base_twist(), &s.q, &s.qd)
        };
        let m = &self.model;
        // (x, feature of x, y, feature of y, distance)
        let mut best: Option<(usize, Pose, usize, Pose, f64)> = None;
        for x in 0..n {
            if !self.owned_by(x, arm) {
                continue;
            }
            let px = self.world.workpiece_frame(x, &frames).0;
            for y in 0..n {
                if !self.owned_by(y, other) {
                    continue;
                }
                let py = self.world.workpiece_frame(y, &frames).0;
                for fx in &m.workpieces[x].features {
                    for fy in &m.workpieces[y].features {
                        let a = px.compose(&fx.pose);
                        let b = py.compose(&fy.pose);
                        if let Some(d) = self.within_latch(&a, &b) {
                            if best.is_none_or(|bb| d < bb.4) {
                                best = Some((x, fx.pose, y, fy.pose, d));
                            }
                        }
                    }
                }
            }
        }
        match best {
            Some((x, fx, y, fy, _)) => self.join(arm, other, x, fx, y, fy, &frames, t),
            None => {
                let before = self.bodies();
                self.push_event(t, PlantEventKind::GripperFault { arm, part: held }, before)
            }
        }
    }

    /// Re-attaches the composite of `arm` to the part `y` of `other` with features `fx`
    /// and `fy` coincident, conserving the projected generalized momentum.
    #[allow(clippy::too_many_arguments)]
    fn join(
        &mut self,
        arm: ArmId,
        other: ArmId,
        x: usize,
        fx: Pose,
        y: usize,
        fy: Pose,
        frames: &[(Pose, Twist); NB],
        t: f64,
    ) {
        let before = self.bodies();
        let ke_before = self.kinetic_energy();
        let n = self.model.workpieces.len();
        let s = self.robot;
        let joints = joint_points(&self.model, &s);
        let mut p_gen = mass_matrix(&self.model.robot, &self.ri, &s) * rates_vec(&s);
        let mut member = [false; MAX_WORKPIECES];
        let mut pose = [Pose::IDENTITY; MAX_WORKPIECES];
        for i in 0..n {
            member[i] = self.owned_by(i, arm);
            let (pi, ti) = self.world.workpiece_frame(i, frames);
            pose[i] = pi;
            if member[i] {
                let wm = &self.model.workpieces[i];
                let (p, hh) = (ti.v * wm.mass, wm.inertia * ti.omega);
                p_gen += gen_momentum_on_link3(s.base.p, &joints, other, pi.p, p, hh)
                    - gen_momentum_on_link3(s.base.p, &joints, arm, pi.p, p, hh);
            }
        }
        let rel_xy = fy.compose(&fx.inverse());
        for i in 0..n {
            if i == x {
                self.world.holders[i] = Holder::Joined { to: y, rel: rel_xy };
            } else if member[i] {
                self.world.holders[i] = Holder::Joined {
                    to: x,
                    rel: pose[x].inverse().compose(&pose[i]),
                };
            }
        }
        self.refresh_mass_props();
        self.set_rates_from_momentum(&p_gen);
        self.sync();
        let ke_after = self.kinetic_energy();
        self.push_event(
            t,
            PlantEventKind::Join {
                arm,
                part: x,
                to: y,
                ke_before,
                ke_after,
            },
            before,
        );
    }

    /// The latch bits of the frames: A = 1, B = 2.
    pub(super) fn latched_bits(&self) -> u32 {
        u32::from(self.latch[0].is_some()) | (u32::from(self.latch[1].is_some()) << 1)
    }

    /// Every event so far, in time order.
    pub fn events(&self) -> &[PlantEvent] {
        &self.events
    }

    /// All bodies just before and after each event, one per [`events`](Self::events)
    /// entry.
    pub fn event_bodies(&self) -> &[EventBodies] {
        &self.event_bodies
    }

    /// The latch of an arm, if any.
    pub fn latch(&self, arm: ArmId) -> Option<Latch> {
        self.latch[arm.index()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use float_shared::rig::RigConfig;
    use float_shared::scenario::Scenario;
    use nalgebra::SMatrix;

    fn rig() -> RigConfig {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rig.toml");
        RigConfig::from_file(&p).unwrap()
    }

    /// The default scenario with gripper A exactly on W1's grasp frame.
    fn aligned() -> Scenario {
        use float_shared::kinematics::{arm_ik, gripper_in_base};
        let mut sc = Scenario::default_l_assembly().unwrap();
        let m = &sc.model;
        let ms = m.table(TableId::Material);
        let grasp = sc
            .initial
            .material_table
            .pose
            .compose(&ms.slots[0].pose)
            .compose(&m.workpieces[0].grasp);
        let mut q = sc.initial.robot.q;
        let qa = arm_ik(
            &m.robot,
            ArmId::A,
            &Pose::new(0.42, 0.1, 0.0),
            None,
            [q[0], q[1], q[2]],
        )
        .unwrap();
        q[..3].copy_from_slice(&qa);
        let g = gripper_in_base(&m.robot, &link_frames(&m.robot, &q), ArmId::A);
        sc.initial.robot.pose = grasp.compose(&g.inverse());
        sc.initial.robot.q = q;
        sc
    }

    /// The capture's reduced-coordinate projection against the textbook constrained
    /// impulse in the 12 coordinates of robot and table: `M u+ = M u- + A^T lambda`,
    /// `A u+ = 0`, `A = [-J_3, I]` (table velocity = link 3's field at its centre of
    /// mass), solved as `lambda = -(A M^-1 A^T)^-1 A u-`.
    #[test]
    fn capture_equals_the_constrained_impulse_in_full_coordinates() {
        let mut sim = PlantSim::new(&aligned(), &rig()).unwrap();
        sim.robot.base_vel = [0.012, -0.004, 0.03];
        sim.robot.qd = [0.1, -0.2, 0.15, 0.05, 0.02, -0.1];
        sim.world.tables[0].twist = Twist::new(-0.003, 0.002, 0.01);
        sim.sync();
        let s = sim.robot;
        let mp = sim.table_mp[0];
        let ts = sim.world.tables[0];
        let c = ts.pose.transform(mp.com);
        let vc = ts.twist.velocity_at(c - ts.pose.p);
        let joints = joint_points(&sim.model, &s);
        let mut mfull = SMatrix::<f64, 12, 12>::zeros();
        mfull
            .fixed_view_mut::<9, 9>(0, 0)
            .copy_from(&mass_matrix(&sim.model.robot, &sim.ri, &s));
        mfull[(9, 9)] = mp.mass;
        mfull[(10, 10)] = mp.mass;
        mfull[(11, 11)] = mp.inertia;
        let mut a = SMatrix::<f64, 3, 12>::zeros();
        let mut col = |k: usize, r: DVec2| {
            let v = float_shared::geom::perp(r);
            a[(0, k)] = -v.x;
            a[(1, k)] = -v.y;
            a[(2, k)] = -1.0;
        };
        col(2, c - s.base.p);
        for (j, p) in joints.iter().take(3).enumerate() {
            col(3 + j, c - *p);
        }
        a[(0, 0)] = -1.0;
        a[(1, 1)] = -1.0;
        a[(2, 0)] = 0.0;
        a[(2, 1)] = 0.0;
        for i in 0..3 {
            a[(i, 9 + i)] = 1.0;
        }
        let mut u = SMatrix::<f64, 12, 1>::zeros();
        for i in 0..9 {
            u[i] = s.rates()[i];
        }
        u[9] = vc.x;
        u[10] = vc.y;
        u[11] = ts.twist.omega;
        let minv = mfull.try_inverse().unwrap();
        let lam = -(a * minv * a.transpose()).try_inverse().unwrap() * (a * u);
        let up = u + minv * a.transpose() * lam;
        assert!(
            (a * up).norm() < 1e-12 * up.norm(),
            "constraint residual {}",
            (a * up).norm()
        );
        let pose = ts.pose;
        sim.capture(
            ArmId::A,
            TableId::Material,
            LatchTarget::Part(0),
            pose,
            0.0,
            0.0,
        );
        let got = sim.robot.rates();
        let scale = up.norm();
        let err = (0..9).map(|i| (got[i] - up[i]).abs()).fold(0.0, f64::max) / scale;
        let ts1 = sim.world.tables[0];
        let c1 = ts1.pose.transform(mp.com);
        let v1 = ts1.twist.velocity_at(c1 - ts1.pose.p);
        let err_t = ((v1.x - up[9]).abs())
            .max((v1.y - up[10]).abs())
            .max((ts1.twist.omega - up[11]).abs())
            / scale;
        eprintln!(
            "capture vs 12-coordinate impulse: robot rates {err:.1e}, table {err_t:.1e} (relative)"
        );
        assert!(err < 1e-12 && err_t < 1e-12);
    }
}
