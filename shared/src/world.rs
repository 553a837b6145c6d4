//! The state of the facility at one instant, and the systems RS, MS, AS derived from it.
//!
//! The state stores only what is independent: the pose and twist of the robot base and of
//! each table, the joint angles and rates, and where each workpiece is held. Everything
//! else (link poses, each body's velocity, the systems' mass, centre of mass and inertia)
//! is derived, so that a pickup or a release (a change of membership) cannot leave a stale
//! number behind.

use glam::DVec2;

use crate::geom::{cross, Pose, Twist};
use crate::kinematics::{self, RobotInertia, NB, NJ};
use crate::model::{ArmId, MassProps, Model, TableId};

/// Where a workpiece is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Holder {
    /// Resting in a slot of a table.
    Slot {
        /// The table.
        table: TableId,
        /// Slot index.
        slot: usize,
        /// The workpiece frame in the table frame: the slot's pose, or where a release
        /// within the docking tolerance left it.
        rel: Pose,
    },
    /// Held by a gripper; `rel` is the workpiece frame in the link-3 frame.
    Gripper {
        /// The arm.
        arm: ArmId,
        /// Workpiece frame in the link-3 frame.
        rel: Pose,
    },
    /// Joined rigidly to another workpiece; `rel` is this frame in the other's frame.
    Joined {
        /// Index of the workpiece it is joined to.
        to: usize,
        /// This workpiece's frame in the other's frame.
        rel: Pose,
    },
}

/// The unit a workpiece ultimately belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Owner {
    /// A table (system MS or AS).
    Table(TableId),
    /// The robot, through the gripper of an arm (system RS).
    Robot(ArmId),
}

/// The robot's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    /// Pose of the base frame F0 in F.
    pub base: Pose,
    /// Twist of the base (velocity of the F0 origin, base angular rate).
    pub twist: Twist,
    /// Joint angles (rad).
    pub q: [f64; NJ],
    /// Joint rates (rad/s).
    pub qd: [f64; NJ],
}

/// A table's state (its system's rigid motion).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableState {
    /// Pose of the table frame in F.
    pub pose: Pose,
    /// Twist of the table (velocity of the table frame origin, angular rate).
    pub twist: Twist,
}

/// A docking in force: RS and a table move as one rigid body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dock {
    /// The table docked with.
    pub table: TableId,
    /// The arm whose gripper (or held part) made the contact.
    pub arm: ArmId,
    /// The workpiece at the contact: the one to pick (pickup docking) or the held one
    /// placed on `slot` (release docking).
    pub part: usize,
    /// For a release docking, the slot of the table the part sits on.
    pub slot: Option<usize>,
}

/// The state of the whole facility.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// The robot.
    pub robot: RobotState,
    /// The tables, by [`TableId::index`].
    pub tables: [TableState; 2],
    /// Where each workpiece is, by workpiece index.
    pub holders: Vec<Holder>,
    /// The docking in force, if any.
    pub dock: Option<Dock>,
}

/// One rigid body as the output sees it, or a system of bodies (RS, MS, AS) seen as one:
/// its mass properties and `X`, `X_dot` in the paper's sense.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// Mass (kg).
    pub mass: f64,
    /// Centroidal inertia (kg m^2).
    pub inertia: f64,
    /// Centre of mass in F (m).
    pub com: DVec2,
    /// Orientation (rad): of the body's frame; of a system, theta0 of the base for RS and
    /// the table's angle for MS and AS.
    pub theta: f64,
    /// Velocity of the centre of mass (m/s).
    pub v: DVec2,
    /// Rate of `theta` (rad/s).
    pub omega: f64,
}

/// A system (RS, MS or AS): the state of its bodies seen as one rigid body, `theta` the
/// angle of its head body (the base, the table).
pub type SystemState = BodyState;

impl SystemState {
    /// The paper's rate vector `X_dot = (vx, vy, theta_dot)`.
    pub fn rates(&self) -> [f64; 3] {
        [self.v.x, self.v.y, self.omega]
    }
    /// The rates as a twist at the centre of mass.
    pub fn twist(&self) -> Twist {
        Twist {
            v: self.v,
            omega: self.omega,
        }
    }
}

/// The three systems.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Systems {
    /// The robot system.
    pub rs: SystemState,
    /// The material table system.
    pub ms: SystemState,
    /// The assembly table system.
    pub as_: SystemState,
}

impl Systems {
    /// The system headed by a table.
    pub fn table(&self, t: TableId) -> &SystemState {
        match t {
            TableId::Material => &self.ms,
            TableId::Assembly => &self.as_,
        }
    }
}

impl World {
    /// The initial world of a scenario.
    pub fn initial(s: &crate::scenario::Scenario) -> World {
        let m = &s.model;
        let ini = &s.initial;
        let holders = s
            .initial_slots
            .iter()
            .map(|&(table, slot)| Holder::Slot {
                table,
                slot,
                rel: m.table(table).slots[slot].pose,
            })
            .collect();
        let mut w = World {
            robot: RobotState {
                base: ini.robot.pose,
                twist: Twist::default(),
                q: ini.robot.q,
                qd: [0.0; NJ],
            },
            tables: [
                TableState {
                    pose: ini.material_table.pose,
                    twist: Twist::default(),
                },
                TableState {
                    pose: ini.assembly_table.pose,
                    twist: Twist::default(),
                },
            ],
            holders,
            dock: None,
        };
        let [vx, vy, om] = ini.robot.rates;
        w.set_rs_rates(m, Twist::new(vx, vy, om));
        for (t, u) in [
            (TableId::Material, &ini.material_table),
            (TableId::Assembly, &ini.assembly_table),
        ] {
            let [vx, vy, om] = u.rates;
            w.set_table_rates(m, t, Twist::new(vx, vy, om));
        }
        w
    }

    /// The unit a workpiece belongs to (following joins).
    pub fn owner(&self, w: usize) -> Owner {
        let mut i = w;
        for _ in 0..=self.holders.len() {
            match self.holders[i] {
                Holder::Slot { table, .. } => return Owner::Table(table),
                Holder::Gripper { arm, .. } => return Owner::Robot(arm),
                Holder::Joined { to, .. } => i = to,
            }
        }
        unreachable!("a cycle of joined workpieces")
    }

    /// The workpiece that heads the composite `w` belongs to.
    pub fn root(&self, w: usize) -> usize {
        let mut i = w;
        while let Holder::Joined { to, .. } = self.holders[i] {
            i = to;
        }
        i
    }

    /// The pose of a workpiece's frame relative to its owner's frame (the link-3 frame for
    /// a held part, the table frame for a resting one).
    pub fn pose_in_owner(&self, w: usize) -> Pose {
        match self.holders[w] {
            Holder::Slot { rel, .. } | Holder::Gripper { rel, .. } => rel,
            Holder::Joined { to, rel } => self.pose_in_owner(to).compose(&rel),
        }
    }

    /// Effective inertia of the robot's bodies: held parts are lumped into link 3.
    pub fn robot_inertia(&self, model: &Model) -> RobotInertia {
        let mut ri = RobotInertia::bare(&model.robot);
        for (i, wm) in model.workpieces.iter().enumerate() {
            if let Owner::Robot(arm) = self.owner(i) {
                let rel = self.pose_in_owner(i);
                let b = 3 + 3 * arm.index();
                ri.bodies[b] = ri.bodies[b].combine(&wm.mass_props().transformed(&rel));
            }
        }
        ri
    }

    /// Mass properties of a table system in the table frame (bare table plus the
    /// workpieces it holds).
    pub fn table_mass_props(&self, model: &Model, t: TableId) -> MassProps {
        let mut mp = model.table(t).mass_props();
        for (i, wm) in model.workpieces.iter().enumerate() {
            if self.owner(i) == Owner::Table(t) {
                let rel = self.pose_in_owner(i);
                mp = mp.combine(&wm.mass_props().transformed(&rel));
            }
        }
        mp
    }

    /// The robot's bodies (frame pose in F, twist at the frame origin), in body order.
    pub fn robot_frames(&self, model: &Model) -> [(Pose, Twist); NB] {
        let r = &self.robot;
        kinematics::body_frames(&model.robot, &r.base, &r.twist, &r.q, &r.qd)
    }

    /// The frame (pose in F, twist at its origin) of a workpiece.
    pub fn workpiece_frame(&self, w: usize, robot: &[(Pose, Twist); NB]) -> (Pose, Twist) {
        let rel = self.pose_in_owner(w);
        let (owner_pose, owner_twist) = match self.owner(w) {
            Owner::Table(t) => (self.tables[t.index()].pose, self.tables[t.index()].twist),
            Owner::Robot(arm) => robot[3 + 3 * arm.index()],
        };
        let pose = owner_pose.compose(&rel);
        let twist = owner_twist.shifted(pose.p - owner_pose.p);
        (pose, twist)
    }

    /// Every rigid body: the robot's seven, the two bare tables, then each workpiece.
    /// Names are [`body_names`].
    pub fn bodies(&self, model: &Model) -> Vec<BodyState> {
        let robot = self.robot_frames(model);
        let bare = RobotInertia::bare(&model.robot);
        let mut out = Vec::with_capacity(NB + 2 + model.workpieces.len());
        let body = |mp: &MassProps, (pose, twist): (Pose, Twist)| {
            let com = pose.transform(mp.com);
            BodyState {
                mass: mp.mass,
                inertia: mp.inertia,
                com,
                theta: pose.theta,
                v: twist.velocity_at(com - pose.p),
                omega: twist.omega,
            }
        };
        for (mp, frame) in bare.bodies.iter().zip(robot) {
            out.push(body(mp, frame));
        }
        for t in TableId::BOTH {
            let ts = &self.tables[t.index()];
            out.push(body(&model.table(t).mass_props(), (ts.pose, ts.twist)));
        }
        for (i, wm) in model.workpieces.iter().enumerate() {
            out.push(body(&wm.mass_props(), self.workpiece_frame(i, &robot)));
        }
        out
    }

    /// RS: its centre of mass and momentum follow from its bodies.
    pub fn rs(&self, model: &Model) -> SystemState {
        let m = kinematics::robot_motion(&self.robot_frames(model), &self.robot_inertia(model));
        SystemState {
            mass: m.mass,
            inertia: m.inertia,
            com: m.com,
            theta: self.robot.base.theta,
            v: m.v,
            omega: self.robot.twist.omega,
        }
    }

    /// MS or AS.
    pub fn table_system(&self, model: &Model, t: TableId) -> SystemState {
        let mp = self.table_mass_props(model, t);
        let ts = &self.tables[t.index()];
        let com = ts.pose.transform(mp.com);
        SystemState {
            mass: mp.mass,
            inertia: mp.inertia,
            com,
            theta: ts.pose.theta,
            v: ts.twist.velocity_at(com - ts.pose.p),
            omega: ts.twist.omega,
        }
    }

    /// RS, MS and AS.
    pub fn systems(&self, model: &Model) -> Systems {
        Systems {
            rs: self.rs(model),
            ms: self.table_system(model, TableId::Material),
            as_: self.table_system(model, TableId::Assembly),
        }
    }

    /// Sets the robot's rigid motion (joint rates zero) from the RS rates: `rates.v` is
    /// the velocity of RS's centre of mass, `rates.omega` the base rate.
    pub fn set_rs_rates(&mut self, model: &Model, rates: Twist) {
        self.robot.qd = [0.0; NJ];
        let c = self.rs(model).com;
        self.robot.twist = rates.shifted(self.robot.base.p - c);
    }

    /// Sets a table system's rigid motion from its rates (at its centre of mass).
    pub fn set_table_rates(&mut self, model: &Model, t: TableId, rates: Twist) {
        let c = self.table_system(model, t).com;
        let ts = &mut self.tables[t.index()];
        ts.twist = rates.shifted(ts.pose.p - c);
    }

    /// Total linear momentum and angular momentum about the origin of F, over all bodies.
    pub fn momentum(&self, model: &Model) -> (DVec2, f64) {
        momentum_of(&self.bodies(model))
    }

    /// Total kinetic energy of all bodies (J).
    pub fn kinetic_energy(&self, model: &Model) -> f64 {
        self.bodies(model)
            .iter()
            .map(|b| 0.5 * b.mass * b.v.length_squared() + 0.5 * b.inertia * b.omega * b.omega)
            .sum()
    }

    /// Advances every rigid cluster by `tau` seconds of free drift: the robot (joints
    /// locked), each undocked table, or the docked pair as one body. Each cluster's
    /// centre of mass moves on a straight line and it turns at a constant rate about it.
    pub fn drift(&mut self, model: &Model, tau: f64) {
        debug_assert!(self.robot.qd.iter().all(|q| *q == 0.0));
        let rs = self.rs(model);
        match self.dock {
            Some(d) => {
                let ts = self.table_system(model, d.table);
                let m = rs.mass + ts.mass;
                let c = (rs.com * rs.mass + ts.com * ts.mass) / m;
                let v = (rs.v * rs.mass + ts.v * ts.mass) / m;
                let om = self.robot.twist.omega;
                let (base, tw) = drift_frame(self.robot.base, c, v, om, tau);
                self.robot.base = base;
                self.robot.twist = tw;
                let t = &mut self.tables[d.table.index()];
                let (p, tw) = drift_frame(t.pose, c, v, om, tau);
                t.pose = p;
                t.twist = tw;
            }
            None => {
                let (base, tw) = drift_frame(self.robot.base, rs.com, rs.v, rs.omega, tau);
                self.robot.base = base;
                self.robot.twist = tw;
            }
        }
        for t in TableId::BOTH {
            if self.dock.is_some_and(|d| d.table == t) {
                continue;
            }
            let ts = self.table_system(model, t);
            let st = &mut self.tables[t.index()];
            let (p, tw) = drift_frame(st.pose, ts.com, ts.v, ts.omega, tau);
            st.pose = p;
            st.twist = tw;
        }
    }
}

/// Free drift of a frame rigidly attached to a body whose centre of mass is at `c` with
/// velocity `v` and which turns at `omega`: the frame's pose and twist after `tau`.
pub fn drift_frame(frame: Pose, c: DVec2, v: DVec2, omega: f64, tau: f64) -> (Pose, Twist) {
    let c1 = c + v * tau;
    let d = omega * tau;
    let p = c1 + crate::geom::rotate(d, frame.p - c);
    let pose = Pose {
        p,
        theta: frame.theta + d,
    };
    let twist = Twist { v, omega }.shifted(p - c1);
    (pose, twist)
}

/// Total linear momentum and angular momentum about the origin of F of a set of bodies.
pub fn momentum_of(bodies: &[BodyState]) -> (DVec2, f64) {
    let mut p = DVec2::ZERO;
    let mut l = 0.0;
    for b in bodies {
        p += b.v * b.mass;
        l += b.mass * cross(b.com, b.v) + b.inertia * b.omega;
    }
    (p, l)
}

/// Output names of all bodies, in the order of [`World::bodies`].
pub fn body_names(model: &Model) -> Vec<String> {
    let mut v: Vec<String> = kinematics::BODY_NAMES
        .iter()
        .map(|s| s.to_string())
        .collect();
    v.push("MS".into());
    v.push("AS".into());
    v.extend(model.workpieces.iter().map(|w| w.name.clone()));
    v
}
