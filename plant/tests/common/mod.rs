//! Fixtures shared by the plant's integration tests.

use float_shared::geom::{rotate, Pose};
use float_shared::kinematics::{arm_ik, gripper_in_base, link_frames};
use float_shared::model::{ArmId, TableId};
use float_shared::scenario::Scenario;
use glam::DVec2;

/// The default scenario with the robot placed so that gripper A is `behind` metres
/// behind W1's grasp frame (along the gripper's X axis) and moving towards it at
/// `speed`, arm A in the planner's reach posture; MS drifting and turning slowly.
pub fn aligned_scenario(behind: f64, speed: f64) -> Scenario {
    let mut sc = Scenario::default_l_assembly().unwrap();
    let m = &sc.model;
    let w1 = m.workpiece_index("W1").unwrap();
    let ms = m.table(TableId::Material);
    let slot = ms.slot_index("S1").unwrap();
    let grasp = sc
        .initial
        .material_table
        .pose
        .compose(&ms.slots[slot].pose)
        .compose(&m.workpieces[w1].grasp);
    let mut q = sc.initial.robot.q;
    let qa = arm_ik(
        &m.robot,
        ArmId::A,
        &Pose::new(0.42, 0.10, 0.0),
        None,
        [q[0], q[1], q[2]],
    )
    .unwrap();
    q[..3].copy_from_slice(&qa);
    let g_in_f0 = gripper_in_base(&m.robot, &link_frames(&m.robot, &q), ArmId::A);
    let g_target = grasp.compose(&Pose::new(-behind, 0.0, 0.0));
    let base = g_target.compose(&g_in_f0.inverse());
    let dir = rotate(grasp.theta, DVec2::X);
    sc.initial.robot.pose = base;
    sc.initial.robot.q = q;
    sc.initial.robot.rates = [speed * dir.x, speed * dir.y, 0.0];
    sc.initial.material_table.rates = [0.001, -0.0015, 0.2f64.to_radians()];
    sc
}
