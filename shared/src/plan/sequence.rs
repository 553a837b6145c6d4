//! PDK and PDR, constructive (Section 4.2): from the table rates the strategy wants after
//! the sequence (node 4) the pickup or release map is inverted (node 3), then the docking
//! map (node 2), and the propulsion planned that reaches that state at the docking pose
//! predicted from the table's drift; then dock, dwell, and pick or release.

use glam::DVec2;

use crate::geom::{rotate, wrap_angle, Pose, Twist};
use crate::kinematics;
use crate::model::ArmId;
use crate::primitives::{dock_maps, Inertial};

use super::docking::{inertial, v3};
use super::propulsion::stretched;
use super::run::Planner;
use super::{Motion, NodeReport, PlanError};

impl<'a> Planner<'a> {
    /// PDK (arm given) or PDR (slot given): propel, dock, then pick or release, so that
    /// the table ends with the rates the strategy wants.
    ///
    /// Long: the paper's PDK / PDR sequence of nodes 1 to 4 (Fig. 8) in its order, each
    /// node a few lines that use the maps of the nodes before it.
    pub(super) fn pd_sequence(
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
