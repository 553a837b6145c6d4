//! Self motion (`S`): the joints follow smooth rest-to-rest paths to via points, gripper
//! targets (by inverse kinematics) or a join posture; the base follows from momentum
//! conservation. A join step ends with the held parts joined.

use crate::kinematics::{self, NJ};
use crate::model::ArmId;
use crate::primitives::JointPath;
use crate::scenario::GripperTarget;
use crate::world::Holder;

use super::run::Planner;
use super::{Motion, PlanError, SelfMotion};

impl<'a> Planner<'a> {
    /// Plans an `S` step: legs of `duration` to the via points, the gripper targets `a`
    /// and `b`, or the posture of a join (then joins the parts).
    pub(super) fn self_motion_step(
        &mut self,
        duration: f64,
        a: &Option<GripperTarget>,
        b: &Option<GripperTarget>,
        via: &[[f64; 6]],
        join: &Option<[String; 2]>,
    ) -> Result<String, PlanError> {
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
                    let sol = kinematics::arm_ik(&self.model.robot, arm, &t.pose, t.elbow, cur)
                        .map_err(|e| self.err(e.to_string()))?;
                    q1[j..j + 3].copy_from_slice(&sol);
                }
            }
            points.push(q1);
        }
        let path = JointPath {
            points,
            leg: duration,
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
}
