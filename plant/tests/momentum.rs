//! Momentum of the plant, checked at the physics rate ([`PlantSim::step_observed`]) by
//! invariants and by an independent integration of the momentum law: the total
//! momentum is exact in free motion (self motions with stiff servos, latched to a table,
//! holding parts, tables drifting), changes by exactly the thrust impulse under thrust,
//! and the base pose is the one momentum conservation gives for the joint motion the
//! plant recorded.
//!
//! Each test prints the figures it measures (`cargo test -p float-plant --test momentum
//! -- --nocapture`).

mod common;

use float_plant::sim::{PlantEventKind, PlantSim};
use float_shared::geom::{cross, perp, rotate, Pose};
use float_shared::kinematics::{NB, NJ};
use float_shared::model::{ArmId, RobotModel};
use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;
use float_shared::wire::{ServoCommand, Truth, ValveCommand};
use glam::DVec2;

fn rig() -> RigConfig {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rig.toml");
    RigConfig::from_file(&p).unwrap()
}

/// The default rig (1 kHz physics, 100 Hz control) with stiff servos: the fast mode of
/// link 3 on `kd = 6` is about 6000 1/s.
fn stiff_rig() -> RigConfig {
    let mut rig = rig();
    rig.plant.servo.kp = 1000.0;
    rig.plant.servo.kd = 6.0;
    rig.plant.servo.max_torque = 50.0;
    rig.plant.servo.max_rate = 5.0;
    rig
}

fn no_thrust() -> ValveCommand {
    ValveCommand {
        period_ns: 10_000_000,
        ..ValveCommand::default()
    }
}

/// Total linear momentum and angular momentum about the origin of F of `bodies`, and the
/// scale their rounding is relative to: the sums of the bodies' `m |v|` and
/// `m |c x v| + I |omega|`.
fn totals(t: &Truth, bodies: std::ops::Range<usize>) -> (DVec2, f64, f64, f64) {
    let (mut p, mut l, mut sp, mut sl) = (DVec2::ZERO, 0.0, 0.0, 0.0);
    for [m, i, x, y, _, vx, vy, w] in &t.bodies[bodies] {
        let (c, v) = (DVec2::new(*x, *y), DVec2::new(*vx, *vy));
        p += v * *m;
        l += m * cross(c, v) + i * w;
        sp += m * v.length();
        sl += (m * cross(c, v)).abs() + (i * w).abs();
    }
    (p, l, sp, sl)
}

/// The truth after every physics step of `ticks` control periods, the initial one first.
fn record(
    sim: &mut PlantSim,
    ticks: u64,
    mut cmd: impl FnMut(u64, f64) -> (ValveCommand, ServoCommand),
) -> Vec<(f64, Truth, [float_plant::Momentum; 2])> {
    let mut out = vec![(sim.time(), sim.truth(), [float_plant::Momentum::ZERO; 2])];
    for _ in 0..ticks {
        let (v, s) = cmd(sim.tick(), sim.time());
        sim.step_observed(&v, &s, |p| out.push((p.t, p.truth(), p.thrust_impulse)))
            .unwrap();
    }
    out
}

/// Largest drift of the total momentum over a record, relative to the momentum scale
/// (the largest of the linear and angular relative drifts).
fn drift(rec: &[(f64, Truth, [float_plant::Momentum; 2])], n: usize) -> (f64, f64, f64, f64) {
    let (p0, l0, _, _) = totals(&rec[0].1, 0..n);
    let (mut dp, mut dl, mut sp, mut sl) = (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
    for (_, t, _) in rec {
        let (p, l, a, b) = totals(t, 0..n);
        dp = dp.max((p - p0).length());
        dl = dl.max((l - l0).abs());
        sp = sp.max(a);
        sl = sl.max(b);
    }
    (dp / sp, dl / sl, p0.length(), l0)
}

/// A smooth joint path of large amplitude from rest: `q0 + a (1 - cos(w t))` per joint.
struct Path {
    q0: [f64; NJ],
    amp: [f64; NJ],
    w: [f64; NJ],
}

impl Path {
    fn at(&self, t: f64) -> [f64; NJ] {
        std::array::from_fn(|j| self.q0[j] + self.amp[j] * (1.0 - (self.w[j] * t).cos()))
    }

    /// The servo command of the period `[t, t + period]`: the path's value at its start
    /// and the chord's slope as feedforward, so the servo reference is continuous.
    fn command(&self, t: f64, period: f64) -> ServoCommand {
        let (a, b) = (self.at(t), self.at(t + period));
        ServoCommand {
            q_set: a,
            qd_ff: std::array::from_fn(|j| (b[j] - a[j]) / period),
            ..ServoCommand::default()
        }
    }
}

/// The default scenario's robot, and an asymmetric one: heavier, longer links on arm B
/// with centres of mass off the link axes, the base's centre of mass off its axis.
fn robots() -> [(&'static str, Scenario); 2] {
    let sc = Scenario::default_l_assembly().unwrap();
    let mut asym = sc.clone();
    let r = &mut asym.model.robot;
    r.base.com = DVec2::new(-0.2, 0.05);
    for (i, l) in r.arm_b.links.iter_mut().enumerate() {
        l.mass *= 1.6;
        l.inertia *= 2.0;
        l.com.y = 0.02 * (i as f64 + 1.0);
        l.length *= 1.15;
    }
    r.arm_a.links[2].com.y = -0.015;
    [("default", sc), ("asymmetric", asym)]
}

/// The scenario with the robot drifting and turning, and the path of the self motion.
fn moving(mut sc: Scenario) -> (Scenario, Path) {
    sc.initial.robot.rates = [0.012, -0.007, 2f64.to_radians()];
    sc.initial.material_table.rates = [0.001, -0.0015, 0.2f64.to_radians()];
    sc.initial.assembly_table.rates = [-0.002, 0.001, -0.3f64.to_radians()];
    let q0 = sc.initial.robot.q;
    let path = Path {
        q0,
        amp: [0.5, -0.6, 0.7, -0.45, 0.55, -0.8],
        w: [1.9, 2.6, 3.3, 2.2, 2.9, 3.7],
    };
    (sc, path)
}

/// Ticks of the self motion window (3 s at 100 Hz).
const WINDOW: u64 = 300;

/// Stiff servos, default physics rate, a large self motion of both arms with the base
/// drifting and turning: the total momentum of all bodies after every physics step
/// stays within 1e-12 of its start, relative to the momentum scale.
#[test]
fn a_large_self_motion_keeps_the_total_momentum_at_the_physics_rate() {
    let rig = stiff_rig();
    for (name, sc) in robots() {
        let (sc, path) = moving(sc);
        let mut sim = PlantSim::new(&sc, &rig).unwrap();
        let period = sim.period_s();
        let rec = record(&mut sim, WINDOW, |_, t| {
            (no_thrust(), path.command(t, period))
        });
        assert_eq!(rec.len() as u64, 1 + WINDOW * rig.substeps() as u64);
        let n = rec[0].1.n as usize;
        let (ep, el, p0, l0) = drift(&rec, n);
        let turned = rec.last().unwrap().1.bodies[0][4] - rec[0].1.bodies[0][4];
        let moved = (0..NJ)
            .map(|j| (path.at(WINDOW as f64 * period)[j] - path.q0[j]).abs())
            .fold(0.0, f64::max);
        eprintln!(
            "{name}: {} physics steps, {} RK4 steps each; |P0| {p0:.4e} kg m/s, L0 {l0:.4e} kg m^2/s; \
             base turned {:.2} deg, a joint moved {moved:.2} rad; max drift: linear {ep:.1e}, angular {el:.1e} \
             (relative to the momentum scale)",
            rec.len() - 1,
            sim.integration_substeps(),
            turned.to_degrees()
        );
        assert!(sim.events().is_empty());
        assert!(turned.abs() > 0.05, "the base hardly turned");
        assert!(ep <= 1e-12 && el <= 1e-12, "drift {ep:e} {el:e}");
    }
}

/// The robot's bodies in F0 at joint angles `q`, from the model's link geometry alone:
/// per body its mass, centroidal inertia, centre of mass in F0, and the velocity of that
/// centre and the angular rate the joint rates `qd` give it with the base at rest.
fn bodies_f0(r: &RobotModel, q: &[f64; NJ], qd: &[f64; NJ]) -> [(f64, f64, DVec2, DVec2, f64); NB] {
    let mut out = [(r.base.mass, r.base.inertia, r.base.com, DVec2::ZERO, 0.0); NB];
    for arm in ArmId::BOTH {
        let m = r.arm(arm);
        let mut joints = [(DVec2::ZERO, 0.0); 3];
        let (mut p, mut a, mut rate) = (m.shoulder, m.zero_angle, 0.0);
        for i in 0..3 {
            let j = 3 * arm.index() + i;
            a += q[j];
            rate += qd[j];
            joints[i] = (p, qd[j]);
            let l = &m.links[i];
            let c = p + rotate(a, l.com);
            let v = joints[..=i]
                .iter()
                .map(|(pj, w)| *w * perp(c - *pj))
                .sum::<DVec2>();
            out[1 + j] = (l.mass, l.inertia, c, v, rate);
            p += rotate(a, DVec2::new(l.length, 0.0));
        }
    }
    out
}

/// The momentum law of the free robot: with the joints at `(q, qd)`, the angular momentum
/// `l_c` about the system's centre of mass fixes the base rate,
/// `l_c = H(q) theta0_dot + sum_b m_b (c_b - c) x u_b + I_b s_b` (`u_b`, `s_b` the
/// joint-rate parts of body b's velocity and rate, `H` the centroidal inertia). Returns
/// `theta0_dot` and the system's centre of mass in F0.
fn base_rate(r: &RobotModel, q: &[f64; NJ], qd: &[f64; NJ], l_c: f64) -> (f64, DVec2) {
    let b = bodies_f0(r, q, qd);
    let mass: f64 = b.iter().map(|x| x.0).sum();
    let c = b.iter().map(|x| x.2 * x.0).sum::<DVec2>() / mass;
    let (mut h, mut k) = (0.0, 0.0);
    for (m, i, cb, u, s) in b {
        h += i + m * (cb - c).length_squared();
        k += m * cross(cb - c, u) + i * s;
    }
    ((l_c - k) / h, c)
}

/// Base pose, joint angles and joint rates from the robot's bodies in a truth frame (the
/// base's centre of mass and the link frames' absolute angles and rates).
fn robot_of(r: &RobotModel, t: &Truth) -> (Pose, [f64; NJ], [f64; NJ]) {
    let b = &t.bodies;
    let th = b[0][4];
    let base = Pose::new(b[0][2], b[0][3], th);
    let base = Pose {
        p: base.p - rotate(th, r.base.com),
        theta: th,
    };
    let (mut q, mut qd) = ([0.0; NJ], [0.0; NJ]);
    for arm in ArmId::BOTH {
        for i in 0..3 {
            let j = 3 * arm.index() + i;
            let (parent, offset) = if i == 0 {
                (0, r.arm(arm).zero_angle)
            } else {
                (j, 0.0)
            };
            q[j] = b[1 + j][4] - b[parent][4] - offset;
            qd[j] = b[1 + j][7] - b[parent][7];
        }
    }
    (base, q, qd)
}

/// Cubic Hermite interpolation of the joints over `[0, h]` from both ends' angles and
/// rates: angles and rates at `s` (s).
fn hermite(
    a: (&[f64; NJ], &[f64; NJ]),
    b: (&[f64; NJ], &[f64; NJ]),
    h: f64,
    s: f64,
) -> ([f64; NJ], [f64; NJ]) {
    let u = s / h;
    let (h00, h10, h01, h11) = (
        2.0 * u * u * u - 3.0 * u * u + 1.0,
        u * u * u - 2.0 * u * u + u,
        -2.0 * u * u * u + 3.0 * u * u,
        u * u * u - u * u,
    );
    let (d00, d10, d01, d11) = (
        (6.0 * u * u - 6.0 * u) / h,
        3.0 * u * u - 4.0 * u + 1.0,
        (-6.0 * u * u + 6.0 * u) / h,
        3.0 * u * u - 2.0 * u,
    );
    (
        std::array::from_fn(|j| h00 * a.0[j] + h10 * h * a.1[j] + h01 * b.0[j] + h11 * h * b.1[j]),
        std::array::from_fn(|j| d00 * a.0[j] + d10 * a.1[j] + d01 * b.0[j] + d11 * b.1[j]),
    )
}

/// The base pose that momentum conservation gives for the joint motion the plant
/// recorded: the base rate of [`base_rate`] along the recorded joints (cubic Hermite
/// between physics steps, 5-point Gauss-Legendre per step), the base position from the
/// centre of mass moving at `P / m`. Compared with the plant's base after every physics
/// step; the largest angle and position differences.
fn base_vs_momentum_law(
    r: &RobotModel,
    rec: &[(f64, Truth, [float_plant::Momentum; 2])],
) -> (f64, f64) {
    let (p, l, _, _) = totals(&rec[0].1, 0..NB);
    let mass: f64 = rec[0].1.bodies[..NB].iter().map(|b| b[0]).sum();
    let c0 = rec[0].1.bodies[..NB]
        .iter()
        .map(|b| DVec2::new(b[2], b[3]) * b[0])
        .sum::<DVec2>()
        / mass;
    let l_c = l - cross(c0, p);
    let gl = [
        (0.0, 128.0 / 225.0),
        (
            -(5.0 - 2.0 * (10.0f64 / 7.0).sqrt()).sqrt() / 3.0,
            (322.0 + 13.0 * 70f64.sqrt()) / 900.0,
        ),
        (
            (5.0 - 2.0 * (10.0f64 / 7.0).sqrt()).sqrt() / 3.0,
            (322.0 + 13.0 * 70f64.sqrt()) / 900.0,
        ),
        (
            -(5.0 + 2.0 * (10.0f64 / 7.0).sqrt()).sqrt() / 3.0,
            (322.0 - 13.0 * 70f64.sqrt()) / 900.0,
        ),
        (
            (5.0 + 2.0 * (10.0f64 / 7.0).sqrt()).sqrt() / 3.0,
            (322.0 - 13.0 * 70f64.sqrt()) / 900.0,
        ),
    ];
    let (base0, _, _) = robot_of(r, &rec[0].1);
    let mut th = base0.theta;
    let (mut e_th, mut e_p) = (0.0_f64, 0.0_f64);
    for w in rec.windows(2) {
        let ((ta, a, _), (tb, b, _)) = (&w[0], &w[1]);
        let h = tb - ta;
        let (_, qa, qda) = robot_of(r, a);
        let (base, qb, qdb) = robot_of(r, b);
        for (x, wt) in gl {
            let (q, qd) = hermite((&qa, &qda), (&qb, &qdb), h, 0.5 * h * (1.0 + x));
            th += 0.5 * h * wt * base_rate(r, &q, &qd, l_c).0;
        }
        let (_, c_f0) = base_rate(r, &qb, &qdb, l_c);
        let p0 = c0 + p / mass * (tb - rec[0].0) - rotate(th, c_f0);
        e_th = e_th.max((base.theta - th).abs());
        e_p = e_p.max((base.p - p0).length());
    }
    (e_th, e_p)
}

/// The base pose of the large self motion against an independent integration of the
/// momentum law driven by the joint motion the plant recorded at the physics rate: to
/// 1e-9 rad and 1e-9 m, on the default and on an asymmetric robot. What is left (1e-10)
/// is the reference's: between two samples it interpolates the joints by a cubic, which
/// misses the servos' fast transient after each change of the reference's slope. At four
/// times the physics rate (samples four times as dense) it falls more than tenfold.
#[test]
fn the_base_pose_is_the_one_momentum_conservation_gives() {
    for (name, sc) in robots() {
        let mut errs = Vec::new();
        for rate in [1000.0, 4000.0] {
            let mut rig = stiff_rig();
            rig.physics_rate_hz = rate;
            let (sc, path) = moving(sc.clone());
            let mut sim = PlantSim::new(&sc, &rig).unwrap();
            let period = sim.period_s();
            let rec = record(&mut sim, WINDOW, |_, t| {
                (no_thrust(), path.command(t, period))
            });
            let (e_th, e_p) = base_vs_momentum_law(&sc.model.robot, &rec);
            let turned = rec.last().unwrap().1.bodies[0][4] - rec[0].1.bodies[0][4];
            eprintln!(
                "{name}, physics at {rate} Hz: base turned {:.3} rad over {} s; against the momentum \
                 law along the recorded joints: angle {e_th:.2e} rad, position {e_p:.2e} m",
                turned,
                WINDOW as f64 * period
            );
            assert!(turned.abs() > 0.05, "the base hardly turned");
            errs.push((e_th, e_p));
        }
        let (e_th, e_p) = errs[0];
        assert!(e_th < 1e-9 && e_p < 1e-9, "{e_th:e} rad, {e_p:e} m");
        assert!(
            errs[1].0 < e_th / 10.0,
            "the residual is not the reference's sampling"
        );
    }
}

/// Propulsion at the physics rate: over every physics step the total momentum changes
/// by the thrust impulse the plant reports for it, and the angular momentum by its
/// moment, to rounding. Independently, that moment is the moment of the impulse about
/// the thruster's point at mid-step (from the truth's base pose, O(h^2)), and the impulse
/// of a nozzle open over whole steps has the nozzle's full thrust.
#[test]
fn momentum_changes_by_exactly_the_thrust_impulse_at_the_physics_rate() {
    let sc = Scenario::default_l_assembly().unwrap();
    let mut sc = sc;
    sc.initial.robot.rates = [0.01, 0.004, 3f64.to_radians()];
    let rig = stiff_rig();
    let mut sim = PlantSim::new(&sc, &rig).unwrap();
    let r = sc.model.robot.clone();
    let q0 = sim.robot_state().q;
    let period = sim.period_s();
    let path = Path {
        q0,
        amp: [0.3, -0.3, 0.4, -0.3, 0.3, -0.4],
        w: [2.0, 2.5, 3.0, 2.2, 2.7, 3.2],
    };
    // 2 s: nozzles 0 and 6 open for 4.3 ms of every period, nozzle 3 open throughout
    // the second second; the arms moving.
    let rec = record(&mut sim, 200, |k, t| {
        let mut v = no_thrust();
        v.on_ns[0] = 4_300_000;
        v.on_ns[6] = 4_300_000;
        if k >= 100 {
            v.on_ns[3] = 10_000_000;
        }
        (v, path.command(t, period))
    });
    let n = rec[0].1.n as usize;
    let (mut e_p, mut e_l, mut e_mid, mut sp, mut sl) =
        (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
    let (mut total, mut full) = (DVec2::ZERO, Vec::new());
    for w in rec.windows(2) {
        let ((_, a, _), (_, b, imp)) = (&w[0], &w[1]);
        let (pa, la, _, _) = totals(a, 0..n);
        let (pb, lb, s_p, s_l) = totals(b, 0..n);
        let (ji, ki) = (
            imp[0].linear + imp[1].linear,
            imp[0].angular + imp[1].angular,
        );
        e_p = e_p.max((pb - pa - ji).length());
        e_l = e_l.max((lb - la - ki).abs());
        sp = sp.max(s_p);
        sl = sl.max(s_l);
        total += ji;
        for (th_k, imp_k) in r.thrusters().iter().zip(imp) {
            let point = |t: &Truth| {
                let th = t.bodies[0][4];
                let origin = DVec2::new(t.bodies[0][2], t.bodies[0][3]) - rotate(th, r.base.com);
                origin + rotate(th, th_k.position)
            };
            let mid = 0.5 * (point(a) + point(b));
            e_mid = e_mid.max((imp_k.angular - cross(mid, imp_k.linear)).abs());
        }
        // A force fixed in the base turning by `dth` over the step: its impulse is the
        // full one times `sinc(dth / 2)`.
        let dth = b.bodies[0][4] - a.bodies[0][4];
        let x = 0.5 * dth;
        full.push(imp[0].linear.length() / if x == 0.0 { 1.0 } else { x.sin() / x });
    }
    // The last second: nozzle 3 (thruster 1) open throughout, nozzle 0 pulsing; the
    // steps with nozzle 0 closed (its thrust starts 3 ms after the period start and stops
    // 2 ms after the 4.3 ms command: [3, 6.3] ms) carry exactly nozzle 3's full thrust,
    // turned with the base over the step.
    let h = 1.0 / rig.physics_rate_hz;
    let fmax = r.thruster_1.max_thrust;
    let steps_per_tick = rig.substeps();
    let e_full = full[steps_per_tick * 150..]
        .chunks(steps_per_tick)
        .flat_map(|c| c[7..].iter())
        .map(|j| (j - fmax * h).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "thrust at the physics rate: total impulse ({:.4}, {:.4}) N s; per step |dP - J| {e_p:.1e} N s \
         ({:.1e} of the momentum scale), |dL - K| {e_l:.1e} N m s ({:.1e}); moment vs mid-step lever \
         {e_mid:.1e} N m s; a step of full thrust off by {e_full:.1e} N s",
        total.x,
        total.y,
        e_p / sp,
        e_l / sl
    );
    assert!(total.length() > 0.05, "too little thrust to test");
    assert!(e_p <= 1e-12 * sp && e_l <= 1e-12 * sl);
    assert!(e_mid < 1e-9, "moment of the impulse {e_mid:e}");
    assert!(e_full < 1e-12 * fmax * h, "full-thrust step {e_full:e}");
}

/// The default scenario with the robot placed so that gripper A is 2 mm behind W1's
/// grasp frame (along the gripper's X axis) and moving towards it at 4 mm/s, arm A in a
/// reach posture; the material table drifting and turning, the assembly table drifting.
fn aligned_scenario() -> Scenario {
    let mut sc = common::aligned_scenario(0.002, 0.004);
    sc.initial.assembly_table.rates = [-0.002, 0.001, -0.3f64.to_radians()];
    sc
}

/// Latched and holding, default rig: arm A lowers and captures the material table at W1
/// (plastic impact), arm B swings through a large self motion while the table rides on
/// link 3 of arm A; then gripper A closes and lifts (pickup) and both arms swing with W1
/// held. Over every physics step, events included, the total momentum of all bodies stays
/// within 1e-12 of its start, relative to the momentum scale.
#[test]
fn latched_and_holding_keep_the_total_momentum() {
    let sc = aligned_scenario();
    let rig = rig();
    let mut sim = PlantSim::new(&sc, &rig).unwrap();
    let q0 = sim.robot_state().q;
    let amp = [0.4, -0.5, 0.6, -0.45, 0.55, -0.7];
    let w = [1.9, 2.6, 3.3, 2.2, 2.9, 3.7];
    // Arm B moves from 0.4 s (latched from about 0.3 s), arm A from 1.6 s (after the
    // pickup at 1.5 s).
    let start = [1.6, 1.6, 1.6, 0.4, 0.4, 0.4];
    let setpoint = |t: f64| -> [f64; NJ] {
        std::array::from_fn(|j| {
            let s = (t - start[j]).max(0.0);
            q0[j] + amp[j] * (1.0 - (w[j] * s).cos())
        })
    };
    let period = sim.period_s();
    let rec = record(&mut sim, 300, |k, t| {
        let (a, b) = (setpoint(t), setpoint(t + period));
        let cmd = ServoCommand {
            q_set: a,
            qd_ff: std::array::from_fn(|j| (b[j] - a[j]) / period),
            prismatic: [u8::from(k < 150), 0],
            gripper: [u8::from(k >= 130), 0],
            ..ServoCommand::default()
        };
        (no_thrust(), cmd)
    });
    let kinds: Vec<_> = sim.events().iter().map(|e| (e.tick, e.kind)).collect();
    for (tick, kind) in &kinds {
        eprintln!("tick {tick}: {kind:?}");
    }
    assert!(matches!(
        kinds.as_slice(),
        [
            (_, PlantEventKind::Capture { slot: None, .. }),
            (150, PlantEventKind::Pickup { .. })
        ]
    ));
    let n = rec[0].1.n as usize;
    let steps = rig.substeps();
    let capture = kinds[0].0 as usize * steps;
    let (ep, el, p0, l0) = drift(&rec, n);
    let (ep_l, el_l, _, _) = drift(&rec[capture + steps..150 * steps], n);
    let (ep_h, el_h, _, _) = drift(&rec[150 * steps + 1..], n);
    eprintln!(
        "|P0| {p0:.4e} kg m/s, L0 {l0:.4e} kg m^2/s; drift relative to the momentum scale over the whole \
         run (capture and pickup included): linear {ep:.1e}, angular {el:.1e}; latched: {ep_l:.1e}, \
         {el_l:.1e}; holding W1: {ep_h:.1e}, {el_h:.1e}"
    );
    assert!(
        sim.robot_state().qd.iter().any(|v| v.abs() > 0.5),
        "the arms hardly moved"
    );
    assert!(ep <= 1e-12 && el <= 1e-12, "drift {ep:e} {el:e}");
}
