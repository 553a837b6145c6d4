//! Criterion benchmarks of the plant: the 9-DOF forward dynamics, one RK4 step, one whole
//! plant tick ([`PlantSim::step`]: `rig.substeps()` physics steps) and the emulated
//! sensors.
//!
//! Every input comes from the real code: the robot and the states are those of the
//! planned L assembly (`Scenario::default_l_assembly`, `plan::run`) at mid-propulsion of
//! the first PDK (bare arms, thrusters firing) and at mid self-motion of the step after
//! it (arm A holding W1, joints moving); the joint torques are the plant's servo torques
//! there; the valve and servo commands of a plant tick follow the plan tick by tick (the
//! planned nozzle thrusts as PWM on-times, the planned joint path as setpoints and
//! feedforward), as the actuator would send them. The rig is `config/rig.toml`.
//!
//! Benchmarks whose code mutates state (a plant tick advances the world) replay a window
//! of consecutive ticks from a clone of the state at its start (the clone is not timed),
//! so each iteration is one real tick of that window.
//!
//! `cargo bench -p float-plant --bench dynamics -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Bencher, Criterion};
use float_plant::{forward_dynamics, rk4_step, ExternalForce, PlantSim};
use float_shared::kinematics::{RobotInertia, NJ};
use float_shared::plan::{self, Motion, Plan, Propulsion, Segment};
use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;
use float_shared::wire::{ServoCommand, ValveCommand, NOZZLES};
use float_shared::world::{Holder, World};

/// Ticks replayed by the plant-tick benchmarks (1 s at the default 100 Hz).
const WINDOW: usize = 100;

/// Times `f` over consecutive `inputs`, starting from a clone of `start`; when the inputs
/// run out the state is cloned again (untimed) and the replay starts over.
fn replay<S: Clone, I, O>(
    b: &mut Bencher,
    start: &S,
    inputs: &[I],
    mut f: impl FnMut(&mut S, &I) -> O,
) {
    b.iter_custom(|iters| {
        let mut total = Duration::ZERO;
        let mut left = iters as usize;
        while left > 0 {
            let mut s = start.clone();
            let n = left.min(inputs.len());
            let t0 = Instant::now();
            for i in &inputs[..n] {
                black_box(f(&mut s, black_box(i)));
            }
            total += t0.elapsed();
            drop(s);
            left -= n;
        }
        total
    })
}

fn rig() -> RigConfig {
    RigConfig::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rig.toml"))
        .expect("config/rig.toml")
}

fn holds_part(w: &World) -> bool {
    w.holders
        .iter()
        .any(|h| matches!(h, Holder::Gripper { .. }))
}

fn gripper_cmd(w: &World) -> [u8; 2] {
    let mut g = [0u8; 2];
    for h in &w.holders {
        if let Holder::Gripper { arm, .. } = h {
            g[arm.index()] = 1;
        }
    }
    g
}

/// The first propulsion of the plan and its propulsion data.
fn first_propulsion(plan: &Plan) -> (&Segment, &Propulsion) {
    plan.segments
        .iter()
        .find_map(|s| match &s.motion {
            Motion::Propel(p) => Some((s, p)),
            _ => None,
        })
        .expect("a propulsion in the plan")
}

/// The first self motion during which the robot holds a part.
fn held_self_motion(plan: &Plan) -> &Segment {
    plan.segments
        .iter()
        .find(|s| matches!(s.motion, Motion::SelfMotion(_)) && holds_part(&s.start))
        .expect("a self motion holding a part")
}

/// The valve command of the tick starting at `t` of a planned propulsion: each nozzle's
/// planned thrust as a PWM on-time (`thrust / max_thrust` of the period).
fn valves_at(sc: &Scenario, seg: &Segment, p: &Propulsion, t: f64, period_ns: u64) -> ValveCommand {
    let al = p
        .allocation(&sc.model, t - seg.t0)
        .expect("the planned thrust is feasible");
    let th = sc.model.robot.thrusters();
    let mut on_ns = [0u32; NOZZLES];
    for k in 0..2 {
        for i in 0..4 {
            let frac = (al.nozzles[k][i] / th[k].max_thrust).clamp(0.0, 1.0);
            on_ns[4 * k + i] = (frac * period_ns as f64).round() as u32;
        }
    }
    ValveCommand {
        on_ns,
        period_ns: period_ns as u32,
        ..ValveCommand::default()
    }
}

fn servo_cmd(q: [f64; NJ], qd: [f64; NJ], w: &World) -> ServoCommand {
    ServoCommand {
        q_set: q,
        qd_ff: qd,
        gripper: gripper_cmd(w),
        ..ServoCommand::default()
    }
}

/// Plant-tick commands for `WINDOW` ticks from `t`: a propulsion (planned thrust, joints
/// held at the planned posture) or a self motion (the planned joint path).
fn commands(
    sc: &Scenario,
    seg: &Segment,
    t: f64,
    period_ns: u64,
) -> Vec<(ValveCommand, ServoCommand)> {
    let period = period_ns as f64 * 1e-9;
    (0..WINDOW)
        .map(|k| {
            let tk = t + k as f64 * period;
            match &seg.motion {
                Motion::Propel(p) => (
                    valves_at(sc, seg, p, tk, period_ns),
                    servo_cmd(seg.start.robot.q, [0.0; NJ], &seg.start),
                ),
                Motion::SelfMotion(m) => {
                    let (q, qd) = m.path.eval(tk - seg.t0);
                    (
                        ValveCommand {
                            period_ns: period_ns as u32,
                            ..ValveCommand::default()
                        },
                        servo_cmd(q, qd, &seg.start),
                    )
                }
                Motion::Drift => unreachable!("a propulsion or a self motion"),
            }
        })
        .collect()
}

/// The plant at time `t` of `seg` (the planned world), run for one window of its commands
/// so the valves and servos are in their steady regime; returns it and the next window.
/// (The plant's own clock starts at 0: plan time is `t` plus its time.)
fn plant_at(
    sc: &Scenario,
    rig: &RigConfig,
    seg: &Segment,
    t: f64,
) -> (PlantSim, Vec<(ValveCommand, ServoCommand)>) {
    let mut sim = PlantSim::with_world(sc, rig, seg.state_at(&sc.model, t)).expect("plant");
    let period = rig.period_ns() as f64 * 1e-9;
    for (v, s) in commands(sc, seg, t, rig.period_ns()) {
        sim.step(&v, &s).expect("plant tick");
    }
    let next = commands(sc, seg, t + WINDOW as f64 * period, rig.period_ns());
    (sim, next)
}

fn benches(c: &mut Criterion) {
    let sc = Scenario::default_l_assembly().expect("default scenario");
    let rig = rig();
    let plan = plan::run(&sc, &mut |_| {}).expect("plan");
    let model = &sc.model;
    let robot = &model.robot;
    let (pseg, prop) = first_propulsion(&plan);
    let sseg = held_self_motion(&plan);
    let t_prop = 0.5 * (pseg.t0 + pseg.t1);
    let t_self = 0.5 * (sseg.t0 + sseg.t1);
    let (sim_prop, cmd_prop) = plant_at(&sc, &rig, pseg, t_prop);
    let (sim_self, cmd_self) = plant_at(&sc, &rig, sseg, t_self);

    // Forward dynamics at mid self-motion (joints moving, base turning), with the
    // plant's servo torques there; the inertia without and with the held part (W1 in
    // link 3 of arm A, `World::robot_inertia`).
    let s_self = *sim_self.robot_state();
    let tau_self = sim_self.joint_torques();
    let ri_bare = RobotInertia::bare(robot);
    let ri_held = sim_self.world().robot_inertia(model);
    // Mid-propulsion: bare arms held by the servos, both thrusters firing (the planned
    // thrust, fixed in F0).
    let s_prop = *sim_prop.robot_state();
    let tau_prop = sim_prop.joint_torques();
    let ri_prop = sim_prop.world().robot_inertia(model);
    // Plan time of the benchmarked states: one window after the mid-points.
    let settle = WINDOW as f64 * rig.period_ns() as f64 * 1e-9;
    let al = prop
        .allocation(model, t_prop + settle - pseg.t0)
        .expect("planned thrust");
    let th = robot.thrusters();
    let ext_prop = [
        ExternalForce::base_fixed(th[0].position, al.force[0]),
        ExternalForce::base_fixed(th[1].position, al.force[1]),
    ];
    let h = 1.0 / rig.physics_rate_hz;
    eprintln!(
        "dynamics bench: self motion of step {} at t = {:.2} s (q = {:.3?}, qd = {:.3?}, \
         theta0_dot = {:.4}), RK4 steps per physics step {}; propulsion of step {} at \
         t = {:.2} s (thrust {:.3?} N, {:.3?} N in F0), RK4 steps per physics step {}; \
         {} physics steps of {} s per tick; first propulsion tick's valve on-times {:?} ns",
        sseg.step,
        t_self + settle,
        s_self.q,
        s_self.qd,
        s_self.base_vel[2],
        sim_self.integration_substeps(),
        pseg.step,
        t_prop + settle,
        al.force[0],
        al.force[1],
        sim_prop.integration_substeps(),
        rig.substeps(),
        h,
        cmd_prop[0].0.on_ns,
    );

    let mut g = c.benchmark_group("forward_dynamics");
    g.bench_function("self_motion_bare", |b| {
        b.iter(|| {
            forward_dynamics(
                black_box(robot),
                black_box(&ri_bare),
                black_box(&s_self),
                black_box(&tau_self),
                black_box(&[]),
            )
            .unwrap()
        })
    });
    g.bench_function("self_motion_held_part", |b| {
        b.iter(|| {
            forward_dynamics(
                black_box(robot),
                black_box(&ri_held),
                black_box(&s_self),
                black_box(&tau_self),
                black_box(&[]),
            )
            .unwrap()
        })
    });
    g.bench_function("propulsion_two_thrusters", |b| {
        b.iter(|| {
            forward_dynamics(
                black_box(robot),
                black_box(&ri_prop),
                black_box(&s_prop),
                black_box(&tau_prop),
                black_box(&ext_prop),
            )
            .unwrap()
        })
    });
    g.finish();

    // One RK4 step of the robot, of the length the plant uses at that state
    // (`h / integration_substeps`).
    let mut g = c.benchmark_group("rk4_step");
    let h_self = h / sim_self.integration_substeps() as f64;
    let h_prop = h / sim_prop.integration_substeps() as f64;
    g.bench_function("self_motion_held_part", |b| {
        b.iter(|| {
            rk4_step(
                black_box(robot),
                black_box(&ri_held),
                black_box(&s_self),
                black_box(&tau_self),
                black_box(&[]),
                black_box(h_self),
            )
            .unwrap()
        })
    });
    g.bench_function("propulsion_two_thrusters", |b| {
        b.iter(|| {
            rk4_step(
                black_box(robot),
                black_box(&ri_prop),
                black_box(&s_prop),
                black_box(&tau_prop),
                black_box(&ext_prop),
                black_box(h_prop),
            )
            .unwrap()
        })
    });
    g.finish();

    // One whole plant tick: `rig.substeps()` physics steps (each `integration_substeps`
    // RK4 steps of the robot with the servo law at every stage, the valve sweep, the
    // tables, prismatic joints, grippers and the latch logic), over a window of real
    // consecutive commands.
    let mut g = c.benchmark_group("plant_tick");
    g.bench_function("propulsion", |b| {
        replay(b, &sim_prop, &cmd_prop, |s, (v, sv)| s.step(v, sv).unwrap())
    });
    g.bench_function("self_motion_held_part", |b| {
        replay(b, &sim_self, &cmd_self, |s, (v, sv)| s.step(v, sv).unwrap())
    });
    g.finish();

    // The emulated sensors of one tick.
    let mut g = c.benchmark_group("sensors");
    g.bench_function("psd_frame", |b| {
        let mut sim = sim_prop.clone();
        b.iter(|| sim.psd_frame())
    });
    g.bench_function("encoder_frame", |b| {
        b.iter(|| black_box(&sim_prop).encoder_frame())
    });
    g.finish();
}

criterion_group!(dynamics, benches);
criterion_main!(dynamics);
