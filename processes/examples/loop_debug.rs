//! Runs the L assembly closed loop in one process and prints the estimate against the
//! truth over time (a study tool: `cargo run --release -p float-processes --example loop_debug`).

use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;

#[path = "../tests/common/closed_loop.rs"]
mod closed_loop;

fn main() {
    let rig = RigConfig::from_file(std::path::Path::new("config/rig.toml")).unwrap();
    let sc = Scenario::from_file(&rig.resolve(&rig.scenario)).unwrap();
    let max: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(15000);
    let r = closed_loop::run(
        &sc,
        &rig,
        max,
        std::env::args()
            .nth(2)
            .and_then(|s| s.parse().ok())
            .unwrap_or(100),
    )
    .unwrap();
    let m = &sc.model;
    let slot = m.table(float_shared::model::TableId::Assembly).slots[0].pose;
    for (t, e, w, te) in &r.trace {
        let s = w.systems(&sc.model);
        let frames = w.robot_frames(m);
        let (p1, _) = w.workpiece_frame(0, &frames);
        let target = w.tables[1].pose.compose(&slot);
        let link3 = frames[3].0.compose(&m.robot.arm_a.gripper);
        let g = w.tables[0]
            .pose
            .compose(&w.pose_in_owner(0))
            .compose(&m.workpieces[0].grasp);
        println!(
            "   track err {:+.4} {:+.4} {:+.3}deg W1->L1 {:.4} m {:+.2} deg | gripA->W1grasp {:.4} m {:+.2} deg | q {:?}",
            te[0], te[1], te[2].to_degrees(),
            (p1.p - target.p).length(),
            (p1.theta - target.theta).to_degrees(),
            (link3.p - g.p).length(),
            float_shared::geom::wrap_angle(link3.theta - g.theta).to_degrees(),
            w.robot.q.map(|x| (x.to_degrees() * 10.0).round() / 10.0)
        );
        println!(
            "t {t:7.2} RS err {:+.4} {:+.4} {:+.3}deg v {:+.5} {:+.5} | MS err {:+.4} {:+.4} v {:+.5} {:+.5} (true {:+.5} {:+.5}) | AS err {:+.4} {:+.4}",
            e.x[0][0] - s.rs.com.x,
            e.x[0][1] - s.rs.com.y,
            (e.x[0][2] - s.rs.theta).to_degrees(),
            e.xd[0][0] - s.rs.v.x,
            e.xd[0][1] - s.rs.v.y,
            e.x[1][0] - s.ms.com.x,
            e.x[1][1] - s.ms.com.y,
            e.xd[1][0] - s.ms.v.x,
            e.xd[1][1] - s.ms.v.y,
            s.ms.v.x,
            s.ms.v.y,
            e.x[2][0] - s.as_.com.x,
            e.x[2][1] - s.as_.com.y,
        );
    }
    for l in &r.log {
        println!("{:8.2} step {} {} {}", l.t, l.step, l.primitive, l.event);
    }
    println!("ticks {} done {} failure {:?}", r.ticks, r.done, r.failure);
    let w = &r.world;
    let frames = w.robot_frames(m);
    let (p1, _) = w.workpiece_frame(0, &frames);
    let target = w.tables[1].pose.compose(&slot);
    let s = w.systems(m);
    println!(
        "final: W1 off L1 by {:.5} m {:+.3} deg; MS rates {:+.5} {:+.5} {:+.4} deg/s; AS rates {:+.5} {:+.5} {:+.4} deg/s",
        (p1.p - target.p).length(),
        float_shared::geom::wrap_angle(p1.theta - target.theta).to_degrees(),
        s.ms.v.x, s.ms.v.y, s.ms.omega.to_degrees(), s.as_.v.x, s.as_.v.y, s.as_.omega.to_degrees()
    );
}
