//! What the view knows of the units before any sample: their names and outlines, where
//! the nozzles, bulbs and slots sit on them, and the strategy's rates, all from the
//! scenario (the same model the plant integrates and the planner plans with).

use std::collections::HashMap;

use float_shared::model::{ArmId, Model};
use float_shared::records::plan::shapes;
use float_shared::scenario::{Scenario, Step};
use float_shared::world::body_names;
use glam::DVec2;

/// A planar pose of a body: centre of mass and frame angle in F.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose {
    /// Centre of mass (m).
    pub c: DVec2,
    /// Frame angle (rad).
    pub theta: f64,
}

impl Pose {
    /// A point given relative to the centre of mass in the body's frame, in F.
    pub fn place(&self, r: DVec2) -> DVec2 {
        self.c + DVec2::from_angle(self.theta).rotate(r)
    }

    /// A direction given in the body's frame, in F.
    pub fn turn(&self, d: DVec2) -> DVec2 {
        DVec2::from_angle(self.theta).rotate(d)
    }
}

/// One nozzle: where it pushes from and which way, in the base's frame relative to the
/// base's centre of mass.
#[derive(Clone, Copy, Debug)]
pub struct Nozzle {
    /// Point of action relative to the base's centre of mass, in F0 axes (m).
    pub at: DVec2,
    /// Push direction in F0.
    pub dir: DVec2,
    /// Its maximum thrust (N).
    pub max_n: f64,
}

/// A light bulb the PSD sees: the body it sits on and where.
#[derive(Clone, Debug)]
pub struct Bulb {
    /// The body (`base`, `MS`, `AS`).
    pub body: String,
    /// Relative to the body's centre of mass, in its frame (m).
    pub at: DVec2,
}

/// A slot of a table: where a workpiece rests.
#[derive(Clone, Debug)]
pub struct Slot {
    /// The table (`MS`, `AS`).
    pub table: String,
    /// The slot's name.
    pub name: String,
    /// Relative to the bare table's centre of mass, in its frame (m).
    pub at: DVec2,
}

/// A gripper: the link it ends, its point and the direction of its jaws.
#[derive(Clone, Debug)]
pub struct Gripper {
    /// The link (`A3`, `B3`).
    pub link: String,
    /// `P` (arm A) or `Q` (arm B), as in the paper.
    pub name: &'static str,
    /// The gripper point relative to the link's centre of mass, in the link's frame (m).
    pub at: DVec2,
    /// The jaws' direction (the gripper frame's x axis) in the link's frame.
    pub dir: DVec2,
}

/// The rates a step's strategy wants of a table system once the step ends.
#[derive(Clone, Debug)]
pub struct Wanted {
    /// The step (0-based).
    pub step: usize,
    /// The system: 1 MS, 2 AS (as in `systems.csv`'s order RS, MS, AS).
    pub system: usize,
    /// `[vx, vy, omega]` (m/s, rad/s).
    pub rates: [f64; 3],
}

/// The static part of the view.
pub struct Scene {
    /// The scenario's name.
    pub name: String,
    /// Body names, in the order of the plant's truth (`world::body_names`).
    pub bodies: Vec<String>,
    /// Each body's outline relative to its centre of mass, in its frame.
    pub outlines: HashMap<String, Vec<DVec2>>,
    /// The granite's corners in F.
    pub granite: Vec<DVec2>,
    /// n1..n8: thruster 1's four, then thruster 2's.
    pub nozzles: [Nozzle; 8],
    /// The PSD's bulbs, in the order of the PSD frame.
    pub bulbs: Vec<Bulb>,
    /// Every table's slots.
    pub slots: Vec<Slot>,
    /// The two grippers.
    pub grippers: Vec<Gripper>,
    /// The strategy's rates per PDK / PDR step.
    pub wanted: Vec<Wanted>,
}

/// The systems of `systems.csv`, in its order.
pub const SYSTEMS: [&str; 3] = ["RS", "MS", "AS"];

impl Scene {
    /// The scene of `sc`.
    pub fn new(sc: &Scenario) -> Self {
        let m: &Model = &sc.model;
        let mut outlines: HashMap<String, Vec<DVec2>> = HashMap::new();
        for r in shapes(m) {
            outlines
                .entry(r.body)
                .or_default()
                .push(DVec2::new(r.x, r.y));
        }
        let granite = outlines.remove("granite").unwrap_or_default();
        let base_com = m.robot.base.com;
        let mut nozzles = [Nozzle {
            at: DVec2::ZERO,
            dir: DVec2::X,
            max_n: 0.0,
        }; 8];
        for (k, th) in m.robot.thrusters().into_iter().enumerate() {
            for (j, d) in th.nozzle_directions().into_iter().enumerate() {
                nozzles[4 * k + j] = Nozzle {
                    at: th.position - base_com,
                    dir: d,
                    max_n: th.max_thrust,
                };
            }
        }
        // The PSD frame's order: the robot's two (F0), then each table's two.
        let mut bulbs: Vec<Bulb> = m
            .robot
            .bulbs
            .iter()
            .take(2)
            .map(|b| Bulb {
                body: "base".into(),
                at: *b - base_com,
            })
            .collect();
        let mut slots = Vec::new();
        for (name, t) in [("MS", &m.tables[0]), ("AS", &m.tables[1])] {
            bulbs.extend(t.bulbs.iter().take(2).map(|b| Bulb {
                body: name.into(),
                at: *b - t.com,
            }));
            slots.extend(t.slots.iter().map(|s| Slot {
                table: name.into(),
                name: s.name.clone(),
                at: s.pose.p - t.com,
            }));
        }
        let grippers = [(ArmId::A, "P"), (ArmId::B, "Q")]
            .into_iter()
            .map(|(arm, name)| {
                let a = m.robot.arm(arm);
                Gripper {
                    link: format!("{}3", arm.name()),
                    name,
                    at: a.gripper.p - a.links[2].com,
                    dir: DVec2::from_angle(a.gripper.theta),
                }
            })
            .collect();
        let wanted = sc
            .steps
            .iter()
            .enumerate()
            .filter_map(|(i, s)| match s {
                Step::PDK { ms_rates, .. } => Some(Wanted {
                    step: i,
                    system: 1,
                    rates: *ms_rates,
                }),
                Step::PDR { as_rates, .. } => Some(Wanted {
                    step: i,
                    system: 2,
                    rates: *as_rates,
                }),
                _ => None,
            })
            .collect();
        Self {
            name: sc.name.clone(),
            bodies: body_names(m),
            outlines,
            granite,
            nozzles,
            bulbs,
            slots,
            grippers,
            wanted,
        }
    }
}
