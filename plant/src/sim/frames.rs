//! What [`PlantSim`] shows: the emulated sensors' frames (PSD with its faults, encoders),
//! the ground truth of every body, the state as a [`World`], the clock, and the
//! accessors the plant process and the tests read.

use float_shared::geom::{Pose, Twist};
use float_shared::kinematics::{body_frames, RobotInertia};
use float_shared::model::{ArmId, MassProps, Model, TableId};
use float_shared::rig::FaultKind;
use float_shared::wire::{EncoderFrame, PsdFrame, Stamp, Truth, TruthBody, MAX_BODIES, MAX_BULBS};
use float_shared::world::{Dock, World};
use glam::DVec2;

use super::{LatchTarget, PlantSim};
use crate::dynamics::RobotDynState;
use crate::sensors::encoder_counts;

impl PlantSim {
    /// The pose and twist of link 3 of `arm` in F.
    pub(super) fn link3(&self, arm: ArmId) -> (Pose, Twist) {
        let s = &self.robot;
        body_frames(&self.model.robot, &s.base, &s.base_twist(), &s.q, &s.qd)[3 + 3 * arm.index()]
    }

    /// Every body as in [`Truth::bodies`].
    pub(super) fn bodies(&self) -> [TruthBody; MAX_BODIES] {
        let mut b = [[0.0; 8]; MAX_BODIES];
        self.bodies_into(&mut b);
        b
    }

    /// Every body's `[mass, inertia, x, y, theta, vx, vy, omega]` (centre of mass, frame
    /// angle, centre-of-mass velocity) in the order of `world::body_names`; returns the
    /// count.
    pub(super) fn bodies_into(&self, out: &mut [TruthBody; MAX_BODIES]) -> usize {
        let s = &self.robot;
        let frames = body_frames(&self.model.robot, &s.base, &s.base_twist(), &s.q, &s.qd);
        let body = |mp: &MassProps, pose: Pose, tw: Twist| -> TruthBody {
            let c = pose.transform(mp.com);
            let v = tw.velocity_at(c - pose.p);
            [
                mp.mass, mp.inertia, c.x, c.y, pose.theta, v.x, v.y, tw.omega,
            ]
        };
        let mut n = 0;
        for (b, (pose, tw)) in frames.iter().enumerate() {
            out[n] = body(&self.bare.bodies[b], *pose, *tw);
            n += 1;
        }
        for t in TableId::BOTH {
            let ts = &self.world.tables[t.index()];
            out[n] = body(&self.model.table(t).mass_props(), ts.pose, ts.twist);
            n += 1;
        }
        for (i, wm) in self.model.workpieces.iter().enumerate() {
            let (pose, tw) = self.world.workpiece_frame(i, &frames);
            out[n] = body(&wm.mass_props(), pose, tw);
            n += 1;
        }
        n
    }

    /// Total kinetic energy of all bodies (J).
    pub fn kinetic_energy(&self) -> f64 {
        let mut b = [[0.0; 8]; MAX_BODIES];
        let n = self.bodies_into(&mut b);
        b[..n]
            .iter()
            .map(|[m, i, _, _, _, vx, vy, w]| 0.5 * (m * (vx * vx + vy * vy) + i * w * w))
            .sum()
    }

    /// Total linear momentum (kg m/s) and angular momentum about the origin of F
    /// (kg m^2/s) of all bodies.
    pub fn momentum(&self) -> (DVec2, f64) {
        let mut b = [[0.0; 8]; MAX_BODIES];
        let n = self.bodies_into(&mut b);
        let mut p = DVec2::ZERO;
        let mut l = 0.0;
        for [m, i, x, y, _, vx, vy, w] in &b[..n] {
            p += DVec2::new(*vx, *vy) * *m;
            l += m * (x * vy - y * vx) + i * w;
        }
        (p, l)
    }

    /// The stamp of the frames of the current tick (`sent_ns` 0: the process sets it).
    fn stamp(&self) -> Stamp {
        Stamp {
            tick: self.tick,
            tick_ns: self.tick * self.period_ns,
            sent_ns: 0,
        }
    }

    /// Ticks simulated so far (+1 per [`step`](Self::step)).
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Simulated time (s): `tick * period`.
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.period_s()
    }

    /// The control period (s): `substeps / physics_rate_hz`.
    pub fn period_s(&self) -> f64 {
        self.substeps as f64 * self.h
    }

    /// Bulb positions in F: the robot's first two (F0), the material table's two, the
    /// assembly table's two (their table frames); `None` where the model has fewer.
    pub fn bulb_positions(&self) -> [Option<DVec2>; MAX_BULBS] {
        let mut out = [None; MAX_BULBS];
        let m = &self.model;
        for (k, b) in m.robot.bulbs.iter().take(2).enumerate() {
            out[k] = Some(self.robot.base.transform(*b));
        }
        for t in TableId::BOTH {
            let pose = self.world.tables[t.index()].pose;
            for (k, b) in m.table(t).bulbs.iter().take(2).enumerate() {
                out[2 + 2 * t.index() + k] = Some(pose.transform(*b));
            }
        }
        out
    }

    /// The PSD frame of the current state: the optics of `rig.plant.psd` and Gaussian
    /// electrode noise from the seeded generator (four draws per seen bulb).
    /// `stamp.tick` is the tick, `stamp.tick_ns` the simulated time in ns, `sent_ns` 0.
    ///
    /// The rig's `[[fault]]`s act here: a `psd_outlier` displaces its bulbs before the
    /// optics, a `psd_dropout` leaves them unseen (and draws no noise for them).
    pub fn psd_frame(&mut self) -> PsdFrame {
        let mut bulbs = self.bulb_positions();
        let stamp = self.stamp();
        let t = self.time();
        for f in &self.faults {
            for (i, b) in bulbs.iter_mut().enumerate() {
                if f.acts(t, i) {
                    match f.kind {
                        FaultKind::PsdDropout => *b = None,
                        FaultKind::PsdOutlier => {
                            *b = b.map(|p| p + DVec2::new(f.offset_m[0], f.offset_m[1]))
                        }
                    }
                }
            }
        }
        self.psd.frame(&bulbs, &mut self.rng, stamp)
    }

    /// Encoder counts (`round(q * encoder_counts / 2 pi)`), prismatic positions (1 only
    /// when fully down), reported gripper states and latch bits (A = 1, B = 2).
    pub fn encoder_frame(&self) -> EncoderFrame {
        let counts = self
            .robot
            .q
            .map(|q| encoder_counts(q, self.hw.encoder_counts));
        EncoderFrame {
            stamp: self.stamp(),
            counts,
            prismatic: self.prismatic_pos.map(|z| u8::from(z >= 1.0)),
            gripper: self.grip_state.map(u8::from),
            latched: self.latched_bits() as u8,
            _pad: [0; 3],
        }
    }

    /// The ground truth: every body as in `bodies.csv` (base, A1..B3, MS, AS, W1..),
    /// `[mass, inertia, x, y, theta, vx, vy, omega]` of each centre of mass; latch bits;
    /// the last period's average force of each thruster in F.
    pub fn truth(&self) -> Truth {
        let mut t = Truth {
            stamp: self.stamp(),
            t_s: self.time(),
            latched: self.latched_bits(),
            thrust: self.thrust,
            systems: system_values(&self.model, &self.world()),
            ..Truth::default()
        };
        t.n = self.bodies_into(&mut t.bodies) as u32;
        t
    }

    /// The state as a [`World`]: the robot, the tables, where each workpiece is, and the
    /// latch of arm A (else B) as the docking.
    pub fn world(&self) -> World {
        let mut w = self.world.clone();
        w.dock = ArmId::BOTH.into_iter().find_map(|arm| {
            self.latch[arm.index()].map(|l| {
                let (part, slot) = match l.target {
                    LatchTarget::Part(p) => (p, None),
                    LatchTarget::Slot { part, slot } => (part, Some(slot)),
                };
                Dock {
                    table: l.table,
                    arm,
                    part,
                    slot,
                }
            })
        });
        w
    }

    /// The robot's mechanical state (base origin, base angle, joints, their rates).
    pub fn robot_state(&self) -> &RobotDynState {
        &self.robot
    }

    /// The robot's bodies with held parts and latched tables lumped into link 3.
    pub fn robot_inertia(&self) -> &RobotInertia {
        &self.ri
    }

    /// The facility's model.
    pub fn model(&self) -> &Model {
        &self.model
    }
}

/// The systems RS, MS, AS of `w` as [`Truth::systems`] (the rows of `systems.csv`).
pub(super) fn system_values(model: &Model, w: &World) -> [TruthBody; 3] {
    let s = w.systems(model);
    [&s.rs, &s.ms, &s.as_].map(|st| {
        [
            st.mass, st.inertia, st.com.x, st.com.y, st.theta, st.v.x, st.v.y, st.omega,
        ]
    })
}
