//! The membership and the supervisor's events: who holds which workpiece and the
//! docking in force; the events applied at their tick (dock, pickup, release, join); a
//! docking inferred from a latch seen in the encoder frame; the restart that waits for
//! the supervisor's membership.

use float_shared::geom::{rotate, Pose};
use float_shared::kinematics::{self, NJ};
use float_shared::model::{ArmId, TableId};
use float_shared::wire::{EventKind, SupervisorStatus};
use float_shared::world::{Dock, Holder, Owner, World};
use glam::DVec2;
use nalgebra::{SMatrix, SVector};

use super::filter::{all_finite, all_finite_m, jacobian, symmetrize};
use super::geometry::{
    merge, pair_frames, refit_free, rel_pose, systems_of, unit_of_table, PairModel,
};
use super::{Estimator, Free, Pair, M6, MAX_EVENT_LEAD, RS, V6, V9};

impl Estimator {
    /// Sets the membership (e.g. after a restart, from a record of the events applied).
    /// The filters are not touched.
    pub fn set_membership(&mut self, holders: Vec<Holder>, dock: Option<Dock>) {
        if holders.len() == self.members.holders.len() {
            self.members.holders = holders;
            self.members.dock = dock;
        }
    }

    /// A restart mid-run: the scenario's initial state says nothing any more. Until the
    /// supervisor's membership arrives ([`Estimator::take_membership`]) every estimate
    /// is invalid (the supervisor holds); then each unit is fixed from its bulbs with its
    /// rates unknown (at rest, `initial_rate_sigma`), so the supervisor holds until they
    /// have converged.
    pub fn cold_start(&mut self) {
        self.await_members = true;
        self.fixed_once = [true; 3];
        self.initial_rates = [[0.0; 3]; 3];
    }

    /// Whether the estimator waits for the supervisor's membership (after
    /// [`Estimator::cold_start`]).
    pub fn awaits_membership(&self) -> bool {
        self.await_members
    }

    /// Takes the supervisor's membership if the estimator waits for it; the events
    /// announced up to its `event_seq` count as applied. Returns whether it was taken; an
    /// inconsistent membership is an error (and is not taken).
    pub fn take_membership(
        &mut self,
        m: &float_shared::wire::Membership,
    ) -> Result<bool, float_shared::wire::MembershipError> {
        if !self.await_members {
            return Ok(false);
        }
        let (holders, dock) = m.to_world(&self.model)?;
        self.members.holders = holders;
        self.members.dock = dock;
        self.last_seq = m.event_seq;
        self.pair = None;
        self.free = [None, None, None];
        self.await_members = false;
        Ok(true)
    }

    /// The supervisor's status: takes its last event if it is new (each `event_seq`
    /// once). An event is taken to happen at the time of its `event_tick`: one for a tick
    /// already processed is applied now (at the estimate's time), one for the tick to come
    /// is applied in that tick's [`Estimator::update`], after the propagation to its time
    /// and before its bulbs. Returns whether a new event was taken.
    pub fn set_supervisor(&mut self, st: &SupervisorStatus) -> bool {
        if st.event_seq == 0 || st.event_seq == self.last_seq {
            return false;
        }
        if st.event_seq > self.last_seq.wrapping_add(1) {
            self.counters.events_missed += u64::from(st.event_seq - self.last_seq - 1);
        }
        self.last_seq = st.event_seq;
        let now = self.t_ns.is_none()
            || st.event_tick <= self.stamp.tick
            || st.event_tick > self.stamp.tick + MAX_EVENT_LEAD;
        if !now {
            if let Some(slot) = self.pending.iter_mut().find(|p| p.is_none()) {
                *slot = Some(*st);
                return true;
            }
            // No room: what is queued happens first.
            self.apply_due(u64::MAX);
        }
        self.apply_event(st);
        true
    }

    /// Applies the queued events due at or before `tick`, in the order announced.
    pub(super) fn apply_due(&mut self, tick: u64) {
        loop {
            let next = (0..self.pending.len())
                .filter(|&i| self.pending[i].is_some_and(|p| p.event_tick <= tick))
                .min_by_key(|&i| self.pending[i].map_or(u32::MAX, |p| p.event_seq));
            let Some(i) = next else {
                return;
            };
            if let Some(st) = self.pending[i].take() {
                self.apply_event(&st);
            }
        }
    }

    fn apply_event(&mut self, st: &SupervisorStatus) {
        let ok = match st.event() {
            Ok(EventKind::Dock) => self.on_dock(st),
            Ok(EventKind::Pickup) => self.on_pickup(st),
            Ok(EventKind::Release) => self.on_release(st),
            Ok(EventKind::Join) => self.on_join(st),
            Ok(EventKind::None) | Err(_) => false,
        };
        if ok {
            self.counters.events_applied += 1;
        } else {
            self.counters.events_ignored += 1;
        }
    }

    fn arm_of(code: u8) -> Option<ArmId> {
        match code {
            0 => Some(ArmId::A),
            1 => Some(ArmId::B),
            _ => None,
        }
    }

    fn table_of(code: u8) -> Option<TableId> {
        match code {
            0 => Some(TableId::Material),
            1 => Some(TableId::Assembly),
            _ => None,
        }
    }

    pub(super) fn on_dock(&mut self, st: &SupervisorStatus) -> bool {
        let (Some(table), Some(arm)) = (Self::table_of(st.event_table), Self::arm_of(st.event_arm))
        else {
            return false;
        };
        let part = st.event_part as usize;
        if let Some(d) = self.members.dock {
            // Already docked from the latch: the announcement confirms it.
            return d.table == table && d.arm == arm && d.part == part;
        }
        if part >= self.members.holders.len() {
            return false;
        }
        let release = self.members.owner(part) == Owner::Robot(arm);
        if !release && self.members.owner(part) != Owner::Table(table) {
            return false;
        }
        let slot = release.then_some(st.event_slot as usize);
        // The latch centres the table on the contact: its frame in the base frame follows
        // from the joint angles (gripper frame on the grasp frame for a pickup, the held
        // part's frame on the slot frame for a release).
        let q = self.q_meas;
        let links = kinematics::link_frames(&self.model.robot, &q);
        let link3 = links[3 * arm.index() + 2];
        let pio = self.members.pose_in_owner(part);
        let r_kin = match slot {
            None => link3
                .compose(&self.model.robot.arm(arm).gripper)
                .compose(&self.model.workpieces[part].grasp.inverse())
                .compose(&pio.inverse()),
            Some(k) => {
                let Some(sl) = self.model.table(table).slots.get(k) else {
                    return false;
                };
                link3.compose(&pio).compose(&sl.pose.inverse())
            }
        };
        self.members.dock = Some(Dock {
            table,
            arm,
            part,
            slot,
        });
        let u = unit_of_table(table);
        match (self.free[RS].take(), self.free[u].take()) {
            (Some(r), Some(t)) => self.merge_free(table, arm, &q, &r, &t, r_kin),
            _ => {
                // Not both known: the pair is fixed from its bulbs when they come.
                self.pair = None;
            }
        }
        let seen = self.last_seen[RS].max(self.last_seen[u]);
        self.last_seen[RS] = seen;
        self.last_seen[u] = seen;
        true
    }

    /// The docked pair from the free filters of RS (`r`) and the table (`t`) at a
    /// docking by `arm` (joint angles `q`): the table frame where the latch centres it
    /// (`r_kin`), unless the estimates put it far from there; the rates by conservation
    /// of momentum, their covariances and the relative pose's inflated for the latch.
    fn merge_free(
        &mut self,
        table: TableId,
        arm: ArmId,
        q: &[f64; NJ],
        r: &Free,
        t: &Free,
        r_kin: Pose,
    ) {
        let geo = self.pair_geo(table, arm, q);
        let mut x12 = SVector::<f64, 12>::zeros();
        x12.fixed_rows_mut::<6>(0).copy_from(&r.x);
        x12.fixed_rows_mut::<6>(6).copy_from(&t.x);
        // Where the estimates put the table; far from the contact (a wrong
        // announcement or a lost track), trust them rather than the geometry.
        let r_est = merge(&geo, &x12, None);
        let r_est = rel_pose(&r_est);
        let near = (r_est.p - r_kin.p).length() < 0.02
            && float_shared::geom::wrap_angle(r_est.theta - r_kin.theta).abs() < 0.1;
        let rel = near.then_some(r_kin);
        // The state holds the table frame in the link-3 frame.
        let f = |x: &SVector<f64, 12>| {
            let mut y = merge(&geo, x, rel);
            let a = geo.link3.inverse().compose(&rel_pose(&y));
            y[6] = a.p.x;
            y[7] = a.p.y;
            y[8] = a.theta;
            y
        };
        let x9 = f(&x12);
        let j = jacobian(&x12, f);
        let mut p12 = SMatrix::<f64, 12, 12>::zeros();
        p12.fixed_view_mut::<6, 6>(0, 0).copy_from(&r.p);
        p12.fixed_view_mut::<6, 6>(6, 6).copy_from(&t.p);
        let mut p9 = j * p12 * j.transpose();
        let (sv, sw) = self.opts.dock_rate_sigma;
        let (sp, sa) = self.opts.dock_pose_sigma;
        let inertia = geo.inertia(&geo.rel(&x9));
        p9[(3, 3)] += sv * sv;
        p9[(4, 4)] += sv * sv;
        p9[(5, 5)] += (sw * inertia).powi(2);
        p9[(6, 6)] += sp * sp;
        p9[(7, 7)] += sp * sp;
        p9[(8, 8)] += sa * sa;
        symmetrize(&mut p9);
        if all_finite(&x9) && all_finite_m(&p9) {
            self.pair = Some(Pair {
                table,
                arm,
                x: x9,
                p: p9,
            });
        }
    }

    /// The docking a capture by `arm` made, from the estimated poses: the workpiece on a
    /// table whose grasp frame is nearest the empty gripper (pickup docking), or the free
    /// slot nearest a part the arm holds (release docking). As an announcement.
    pub(super) fn infer_dock(&self, arm: ArmId) -> Option<SupervisorStatus> {
        let m = &self.model;
        let q = self.q_meas;
        let rs = self.free[RS].as_ref()?;
        let (rho, _, _) = self.robot_geo(&q);
        let base = Pose {
            p: DVec2::new(rs.x[0], rs.x[1]) - rotate(rs.x[2], rho),
            theta: rs.x[2],
        };
        let link3 = base.compose(&kinematics::link_frames(&m.robot, &q)[3 * arm.index() + 2]);
        let table_pose = |t: TableId| -> Option<Pose> {
            let f = self.free[unit_of_table(t)].as_ref()?;
            let com = self.table_geo(t).com;
            Some(Pose {
                p: DVec2::new(f.x[0], f.x[1]) - rotate(f.x[2], com),
                theta: f.x[2],
            })
        };
        let dist = |a: &Pose, b: &Pose| -> Option<f64> {
            let (dp, da) = (
                (a.p - b.p).length(),
                float_shared::geom::wrap_angle(a.theta - b.theta).abs(),
            );
            (dp < 0.02 && da < 0.2).then_some(dp + 0.1 * da)
        };
        let n = self.members.holders.len();
        let held: Vec<usize> = (0..n)
            .filter(|&w| self.members.owner(w) == Owner::Robot(arm))
            .collect();
        let mut best: Option<(f64, TableId, usize, usize)> = None;
        for t in TableId::BOTH {
            let Some(tp) = table_pose(t) else {
                continue;
            };
            if held.is_empty() {
                let gripper = link3.compose(&m.robot.arm(arm).gripper);
                for w in 0..n {
                    if self.members.owner(w) != Owner::Table(t) || self.members.root(w) != w {
                        continue;
                    }
                    let grasp = tp
                        .compose(&self.members.pose_in_owner(w))
                        .compose(&m.workpieces[w].grasp);
                    if let Some(d) = dist(&gripper, &grasp) {
                        if best.is_none_or(|b| d < b.0) {
                            best = Some((d, t, w, 0));
                        }
                    }
                }
            } else {
                for (k, sl) in m.table(t).slots.iter().enumerate() {
                    let taken = self.members.holders.iter().any(
                        |h| matches!(h, Holder::Slot { table, slot, .. } if *table == t && *slot == k),
                    );
                    if taken {
                        continue;
                    }
                    let slot = tp.compose(&sl.pose);
                    for &w in &held {
                        let part = link3.compose(&self.members.pose_in_owner(w));
                        if let Some(d) = dist(&part, &slot) {
                            if best.is_none_or(|b| d < b.0) {
                                best = Some((d, t, w, k));
                            }
                        }
                    }
                }
            }
        }
        let (_, t, w, k) = best?;
        Some(SupervisorStatus {
            event_kind: EventKind::Dock.into(),
            event_part: w as u8,
            event_arm: arm.index() as u8,
            event_table: t.index() as u8,
            event_slot: k as u8,
            ..SupervisorStatus::default()
        })
    }

    /// Ends the docking (if any) after a membership change made by `change`: the pair
    /// splits into two free units with the rigid field's velocities at their new centres
    /// of mass. Without a docking, each unit keeps its frame's motion.
    fn change_membership(&mut self, change: impl FnOnce(&mut World)) {
        let q = self.q_meas;
        match self.pair.take() {
            Some(pair) => {
                let qd = self.joints.map(|j| j.qd);
                let before = self.pair_model(pair.table, pair.arm);
                let (ri_before, mp_before) = (before.ri, before.mp_t);
                change(&mut self.members);
                self.members.dock = None;
                let ri_after = self.members.robot_inertia(&self.model);
                let mp_after = self.table_geo(pair.table);
                let pm = PairModel {
                    robot: &self.model.robot,
                    arm: pair.arm,
                    ri: ri_before,
                    mp_t: mp_before,
                };
                // The bodies' motion from the pair (old members); the systems' from the
                // new members: momentum about each new centre of mass.
                let f = |x: &V9| {
                    let (frames, table, ttw) = pair_frames(&pm, x, &q, &qd);
                    let y = systems_of(&frames, &table, &ttw, &ri_after, &mp_after);
                    SVector::<f64, 12>::from_column_slice(&[
                        y[0], y[1], y[2], y[3], y[4], y[5], y[7], y[8], y[9], y[10], y[11], y[12],
                    ])
                };
                let x12 = f(&pair.x);
                let j = jacobian(&pair.x, f);
                let p12 = j * pair.p * j.transpose();
                let mut xr = V6::zeros();
                let mut xt = V6::zeros();
                xr.copy_from(&x12.fixed_rows::<6>(0));
                xt.copy_from(&x12.fixed_rows::<6>(6));
                let mut pr: M6 = p12.fixed_view::<6, 6>(0, 0).into_owned();
                let mut pt: M6 = p12.fixed_view::<6, 6>(6, 6).into_owned();
                symmetrize(&mut pr);
                symmetrize(&mut pt);
                let u = unit_of_table(pair.table);
                self.free[RS] = Some(Free { x: xr, p: pr });
                self.free[u] = Some(Free { x: xt, p: pt });
            }
            None => {
                let before: [(DVec2, f64, f64); 3] = [0, 1, 2].map(|u| self.unit_geo(u, &q));
                change(&mut self.members);
                self.members.dock = None;
                for (u, b) in before.into_iter().enumerate() {
                    let after = self.unit_geo(u, &q);
                    if let Some(f) = self.free[u].as_mut() {
                        refit_free(f, b, after);
                    }
                }
            }
        }
    }

    fn on_pickup(&mut self, st: &SupervisorStatus) -> bool {
        let (Some(table), Some(arm)) = (Self::table_of(st.event_table), Self::arm_of(st.event_arm))
        else {
            return false;
        };
        let w = st.event_part as usize;
        if w >= self.members.holders.len() || self.members.owner(w) != Owner::Table(table) {
            return false;
        }
        if self
            .members
            .holders
            .iter()
            .any(|h| matches!(h, Holder::Gripper { arm: a, .. } if *a == arm))
        {
            return false;
        }
        let rel = self
            .model
            .robot
            .arm(arm)
            .gripper
            .compose(&self.model.workpieces[w].grasp.inverse());
        self.change_membership(|m| m.holders[w] = Holder::Gripper { arm, rel });
        true
    }

    fn on_release(&mut self, st: &SupervisorStatus) -> bool {
        let Some(table) = Self::table_of(st.event_table) else {
            return false;
        };
        let w = st.event_part as usize;
        let k = st.event_slot as usize;
        if w >= self.members.holders.len() || k >= self.model.table(table).slots.len() {
            return false;
        }
        if !matches!(self.members.owner(w), Owner::Robot(_)) {
            return false;
        }
        let root = self.members.root(w);
        let n = self.members.holders.len();
        let members: Vec<usize> = (0..n).filter(|&i| self.members.root(i) == root).collect();
        let pw = self.members.pose_in_owner(w);
        let rels: Vec<(usize, Pose)> = members
            .iter()
            .map(|&i| (i, pw.inverse().compose(&self.members.pose_in_owner(i))))
            .collect();
        let slot_pose = self.model.table(table).slots[k].pose;
        self.change_membership(|m| {
            for (i, rel) in rels {
                m.holders[i] = if i == w {
                    Holder::Slot {
                        table,
                        slot: k,
                        rel: slot_pose,
                    }
                } else {
                    Holder::Joined { to: w, rel }
                };
            }
        });
        true
    }

    fn on_join(&mut self, st: &SupervisorStatus) -> bool {
        let x = st.event_part as usize;
        let y = st.event_slot as usize;
        let n = self.members.holders.len();
        if x >= n || y >= n || x == y {
            return false;
        }
        let Holder::Gripper { arm: ax, rel: rx } = self.members.holders[x] else {
            return false;
        };
        let Owner::Robot(ay) = self.members.owner(y) else {
            return false;
        };
        if ax == ay || self.members.root(y) == x {
            return false;
        }
        let links = kinematics::link_frames(&self.model.robot, &self.q_meas);
        let px = links[3 * ax.index() + 2].compose(&rx);
        let py = links[3 * ay.index() + 2].compose(&self.members.pose_in_owner(y));
        let kin = py.inverse().compose(&px);
        // The features that coincide: the pair whose join pose is nearest the kinematic one.
        let mut rel = kin;
        let mut best = f64::INFINITY;
        for fx in &self.model.workpieces[x].features {
            for fy in &self.model.workpieces[y].features {
                let cand = fy.pose.compose(&fx.pose.inverse());
                let d = (cand.p - kin.p).length()
                    + 0.05 * float_shared::geom::wrap_angle(cand.theta - kin.theta).abs();
                if d < best && d < 0.02 {
                    best = d;
                    rel = cand;
                }
            }
        }
        self.change_membership(|m| m.holders[x] = Holder::Joined { to: y, rel });
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use float_shared::rig::EstimatorConfig;
    use float_shared::scenario::Scenario;
    use float_shared::wire::Bulbs;

    fn scenario() -> Scenario {
        Scenario::default_l_assembly().unwrap()
    }

    #[test]
    fn a_cold_start_is_invalid_until_the_supervisor_s_membership_is_taken() {
        use float_shared::wire::Membership;
        let sc = scenario();
        let mut e = Estimator::new(&sc, &EstimatorConfig::default());
        assert!(!e.awaits_membership());
        e.cold_start();
        let mut b = Bulbs::default();
        b.stamp.tick = 5;
        b.stamp.tick_ns = 50_000_000;
        assert_eq!(e.update(&b).valid, 0);
        // A membership from another scenario (wrong count) is refused: still waiting.
        let w = World::initial(&sc);
        let mut m = Membership::from_world(&w.holders, None).unwrap();
        m.n -= 1;
        assert!(e.take_membership(&m).is_err());
        assert!(e.awaits_membership());
        // The supervisor's: taken once, with its event count.
        let mut holders = w.holders.clone();
        holders[0] = Holder::Gripper {
            arm: ArmId::B,
            rel: Pose::new(0.0, 0.1, 0.2),
        };
        let mut m = Membership::from_world(&holders, None).unwrap();
        m.event_seq = 4;
        assert_eq!(e.take_membership(&m), Ok(true));
        assert!(!e.awaits_membership());
        assert_eq!(e.holders().0, &holders[..]);
        assert_eq!(e.take_membership(&m), Ok(false), "taken once only");
        // Event 4 counts as applied: announcing it again changes nothing.
        let st = SupervisorStatus {
            event_seq: 4,
            event_kind: EventKind::Pickup.into(),
            ..SupervisorStatus::default()
        };
        assert!(!e.set_supervisor(&st));
    }
}
