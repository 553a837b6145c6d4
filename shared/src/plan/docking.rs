//! Docking (`D`), pickup (`K`) and release (`R`): where a docking must put the robot
//! (the gripper on a part's grasp frame, or a held part on a slot, with the tables where
//! they will be), the plastic impact of the docking, and the change of holder at a pickup
//! or a release.

use glam::DVec2;
use nalgebra::Vector3;

use crate::geom::{wrap_angle, Pose, Twist};
use crate::kinematics;
use crate::model::{ArmId, TableId};
use crate::primitives::{dock_maps, Inertial};
use crate::world::{Dock, Holder, Owner, SystemState};

use super::run::Planner;
use super::PlanError;

/// The mass, inertia and centre of mass of a system, for the impact maps.
pub(super) fn inertial(s: &SystemState) -> Inertial {
    Inertial {
        mass: s.mass,
        inertia: s.inertia,
        com: s.com,
    }
}

/// Rates `[vx, vy, omega]` as a vector of the impact maps.
pub(super) fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn tw(a: Vector3<f64>) -> Twist {
    Twist::new(a[0], a[1], a[2])
}

/// Where a docking must put the robot: the base pose, and the contact point.
pub(super) struct DockPose {
    /// The base pose at the docking.
    pub(super) base: Pose,
    /// The contact point in F.
    pub(super) contact: DVec2,
}

impl<'a> Planner<'a> {
    /// Plans a `D` step: docks now, if the robot is already at the docking pose for
    /// `part` (within the tolerances).
    pub(super) fn docking_step(
        &mut self,
        part: &str,
        arm: Option<ArmId>,
        slot: Option<&str>,
    ) -> Result<String, PlanError> {
        self.require_free("docking")?;
        let w = self.part(part)?;
        let (table, arm, slot, pose) = self.dock_target(w, arm, slot, self.t)?;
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

    /// The arm holding a workpiece (through joins), if any.
    pub(super) fn holding_arm(&self, w: usize) -> Option<ArmId> {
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

    /// The docking target for part `w`: a pickup docking (arm given: the gripper meets
    /// the part's grasp frame) or a release docking (slot given: the held part's frame
    /// meets the slot), with the tables where they will be at time `t`.
    pub(super) fn dock_target(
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
    pub(super) fn dock(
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

    pub(super) fn pickup(&mut self, nodes: Option<(u8, u8)>) -> Result<(), PlanError> {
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

    pub(super) fn release(&mut self, nodes: Option<(u8, u8)>) -> Result<(), PlanError> {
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
}
