//! Physics checks of the 9-DOF forward dynamics: invariants and independent derivations.
//!
//! Each test prints the errors it measures (`cargo test -p float-plant -- --nocapture`).

use float_plant::dynamics::*;
use float_shared::geom::{cross, rotate, Pose};
use float_shared::kinematics::{free_base_rates, link_frames, posture, RobotInertia, NB, NJ};
use float_shared::model::{MassProps, RobotModel};
use float_shared::scenario::Scenario;
use glam::DVec2;
use proptest::prelude::*;

fn robot() -> RobotModel {
    Scenario::default_l_assembly().unwrap().model.robot
}

/// The bare robot, and the robot holding workpieces: W1 of the scenario in gripper A
/// (as held: its grasp frame on the gripper frame) and a heavy 1.2 kg part with an
/// off-axis centre of mass in gripper B.
fn inertias(robot: &RobotModel) -> [(&'static str, RobotInertia); 2] {
    let bare = RobotInertia::bare(robot);
    let sc = Scenario::default_l_assembly().unwrap();
    let w1 = &sc.model.workpieces[0];
    let rel = robot.arm_a.gripper.compose(&w1.grasp.inverse());
    let mut held = bare;
    held.bodies[3] = held.bodies[3].combine(&w1.mass_props().transformed(&rel));
    let heavy = MassProps {
        mass: 1.2,
        com: DVec2::new(0.14, 0.04),
        inertia: 0.004,
    };
    held.bodies[6] = held.bodies[6].combine(&heavy);
    assert!(held.bodies[3].mass > bare.bodies[3].mass + 0.1);
    [("bare", bare), ("holding", held)]
}

fn moving_state() -> RobotDynState {
    RobotDynState {
        base: Pose::new(1.3, 0.9, 0.4),
        base_vel: [0.05, -0.03, 0.3],
        q: [0.4, 0.8, -0.3, -0.6, -0.9, 0.5],
        qd: [0.8, -1.1, 1.5, -0.7, 1.2, -0.9],
    }
}

fn max_abs(m: &MassMatrix) -> f64 {
    m.iter().fold(0.0_f64, |a, v| a.max(v.abs()))
}

/// Centre of mass and absolute angle of body `b` for generalized coordinates `g`, from
/// the shared `posture` / `link_frames` (independent of the plant's kinematics).
fn body_com_angle(
    robot: &RobotModel,
    inertia: &RobotInertia,
    g: &[f64; NDOF],
    b: usize,
) -> (DVec2, f64) {
    let base = Pose::new(g[0], g[1], g[2]);
    let mut q = [0.0; NJ];
    q.copy_from_slice(&g[3..]);
    let post = posture(robot, inertia, &q);
    let links = link_frames(robot, &q);
    let angle = if b == 0 {
        g[2]
    } else {
        g[2] + links[b - 1].theta
    };
    (base.transform(post.com[b]), angle)
}

/// `sum_b m J_v^T J_v + I J_w^T J_w` with Jacobians by central differences of positions.
fn fd_mass_matrix(robot: &RobotModel, inertia: &RobotInertia, g: &[f64; NDOF]) -> MassMatrix {
    let eps = 1e-5;
    let mut m = MassMatrix::zeros();
    for b in 0..NB {
        let mut jv = [DVec2::ZERO; NDOF];
        let mut jw = [0.0; NDOF];
        for i in 0..NDOF {
            let mut gp = *g;
            let mut gm = *g;
            gp[i] += eps;
            gm[i] -= eps;
            let (cp, ap) = body_com_angle(robot, inertia, &gp, b);
            let (cm, am) = body_com_angle(robot, inertia, &gm, b);
            jv[i] = (cp - cm) / (2.0 * eps);
            jw[i] = (ap - am) / (2.0 * eps);
        }
        let mp = inertia.bodies[b];
        for r in 0..NDOF {
            for c in 0..NDOF {
                m[(r, c)] += mp.mass * jv[r].dot(jv[c]) + mp.inertia * jw[r] * jw[c];
            }
        }
    }
    m
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 48,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// The mass matrix equals the one built from finite-difference Jacobians of the
    /// shared forward kinematics, and is symmetric positive definite.
    #[test]
    fn mass_matrix_matches_finite_difference_jacobians(
        g in proptest::array::uniform9(-3.0f64..3.0),
        which in 0usize..2,
    ) {
        let r = robot();
        let (_, inertia) = inertias(&r)[which];
        let s = RobotDynState::from_coords(&g, &[0.0; NDOF]);
        let m = mass_matrix(&r, &inertia, &s);
        let m_fd = fd_mass_matrix(&r, &inertia, &g);
        let err = max_abs(&(m - m_fd));
        // FD truncation eps^2 ~ 1e-10 and rounding 1e-16 / eps ~ 1e-11, times ~20 kg m^2.
        prop_assert!(err < 1e-8 * max_abs(&m), "max |M - M_fd| = {err:e}");
        prop_assert_eq!(m, m.transpose());
        prop_assert!(m.cholesky().is_some());
    }

    /// The velocity-product forces equal Lagrange's `d/dt(dT/dg_dot) - dT/dg` at
    /// `g_ddot = 0`, with `T` summed over the body velocities of `body_frames`
    /// (`momenta`) and `d/dt` of the momentum `M g_dot` taken by central differences
    /// along `g_dot`.
    #[test]
    fn bias_forces_match_lagrange(
        g in proptest::array::uniform9(-3.0f64..3.0),
        gd in proptest::array::uniform9(-1.5f64..1.5),
        which in 0usize..2,
    ) {
        let r = robot();
        let (_, inertia) = inertias(&r)[which];
        let s = RobotDynState::from_coords(&g, &gd);
        let h = bias_forces(&r, &inertia, &s);
        let eps = 1e-5;
        let gdv = GenVector::from_column_slice(&gd);
        let shifted = |k: f64| {
            let mut gg = g;
            for i in 0..NDOF {
                gg[i] += k * gd[i];
            }
            RobotDynState::from_coords(&gg, &gd)
        };
        let mdot_gd = (mass_matrix(&r, &inertia, &shifted(eps))
            - mass_matrix(&r, &inertia, &shifted(-eps)))
            * gdv
            / (2.0 * eps);
        let mut h_lag = GenVector::zeros();
        for i in 0..NDOF {
            let mut gp = g;
            let mut gm = g;
            gp[i] += eps;
            gm[i] -= eps;
            let tp = momenta(&r, &inertia, &RobotDynState::from_coords(&gp, &gd)).kinetic_energy;
            let tm = momenta(&r, &inertia, &RobotDynState::from_coords(&gm, &gd)).kinetic_energy;
            h_lag[i] = mdot_gd[i] - (tp - tm) / (2.0 * eps);
        }
        let scale = 1.0 + h.amax();
        let err = (h - h_lag).amax();
        prop_assert!(err < 1e-7 * scale, "max |h - h_lagrange| = {err:e}, |h| = {}", h.amax());
        // The kinetic energy of the mass matrix is the bodies' kinetic energy.
        let t_m = 0.5 * gdv.dot(&(mass_matrix(&r, &inertia, &s) * gdv));
        let t_b = momenta(&r, &inertia, &s).kinetic_energy;
        prop_assert!((t_m - t_b).abs() < 1e-12 * (1.0 + t_b));
    }
}

/// Relative change of energy, linear and angular momentum over a run.
struct Drift {
    energy: f64,
    linear: f64,
    angular: f64,
}

fn run_free(
    r: &RobotModel,
    inertia: &RobotInertia,
    s0: &RobotDynState,
    tau: &[f64; NJ],
    steps: usize,
    h: f64,
) -> (RobotDynState, Drift) {
    let m0 = momenta(r, inertia, s0);
    let mut s = *s0;
    let mut d = Drift {
        energy: 0.0,
        linear: 0.0,
        angular: 0.0,
    };
    for _ in 0..steps {
        s = rk4_step(r, inertia, &s, tau, &[], h).unwrap();
        let m = momenta(r, inertia, &s);
        let work = (0..NJ).map(|j| tau[j] * (s.q[j] - s0.q[j])).sum::<f64>();
        d.energy = d
            .energy
            .max((m.kinetic_energy - m0.kinetic_energy - work).abs() / m0.kinetic_energy);
        d.linear = d
            .linear
            .max((m.linear - m0.linear).length() / m0.linear.length());
        d.angular = d
            .angular
            .max((m.angular - m0.angular).abs() / m0.angular.abs());
    }
    (s, d)
}

/// No torque, no force: 2000 RK4 steps of 1 ms from nonzero base and joint rates.
#[test]
fn free_motion_conserves_energy_and_momenta() {
    let r = robot();
    for (name, inertia) in inertias(&r) {
        let s0 = moving_state();
        let (s, d) = run_free(&r, &inertia, &s0, &[0.0; NJ], 2000, 1e-3);
        eprintln!(
            "free motion, {name}: max rel. drift energy {:.2e}, linear {:.2e}, angular {:.2e}; \
             joints moved {:.2} rad",
            d.energy,
            d.linear,
            d.angular,
            (0..NJ).map(|j| (s.q[j] - s0.q[j]).abs()).sum::<f64>()
        );
        assert!(d.linear < 1e-11, "linear momentum drift {:e}", d.linear);
        assert!(d.angular < 1e-11, "angular momentum drift {:e}", d.angular);
        assert!(d.energy < 1e-9, "energy drift {:e}", d.energy);
        // The motion is not trivial: the joints moved and the base turned.
        assert!((s.base.theta - s0.base.theta).abs() > 0.1);
    }
}

/// The RK4 energy error is of fourth order: halving the step divides it by about 16.
/// (Guards against the invariants being met only because the motion is too gentle.)
#[test]
fn energy_error_is_fourth_order() {
    let r = robot();
    let (_, inertia) = inertias(&r)[1];
    let mut s0 = moving_state();
    for v in s0.qd.iter_mut() {
        *v *= 4.0;
    }
    let (_, d1) = run_free(&r, &inertia, &s0, &[0.0; NJ], 100, 0.02);
    let (_, d2) = run_free(&r, &inertia, &s0, &[0.0; NJ], 200, 0.01);
    let ratio = d1.energy / d2.energy;
    eprintln!(
        "energy error h=20ms {:.3e}, h=10ms {:.3e}, ratio {ratio:.1}",
        d1.energy, d2.energy
    );
    assert!(d1.energy > 1e-9, "too gentle to measure the order");
    assert!((10.0..25.0).contains(&ratio), "ratio {ratio}");
}

/// Joint torques are internal: momenta are conserved, and the energy changes by the
/// work of the torques, `tau . (q(T) - q(0))` for constant torques.
///
/// The torques triple the energy, so the rates grow and RK4's truncation error is larger
/// than in free motion: momenta are nonlinear functions of the state, which RK4 keeps only
/// to its order. The run is repeated with half the step: the errors must fall by about
/// 2^4 = 16, which shows they are truncation, not a modelling error.
#[test]
fn internal_torques_change_no_momentum_and_do_work() {
    let r = robot();
    let tau = [0.05, -0.03, 0.01, -0.04, 0.02, -0.015];
    for (name, inertia) in inertias(&r) {
        let s0 = moving_state();
        let (s, d) = run_free(&r, &inertia, &s0, &tau, 2000, 1e-3);
        let (_, d2) = run_free(&r, &inertia, &s0, &tau, 4000, 0.5e-3);
        let m0 = momenta(&r, &inertia, &s0);
        let m1 = momenta(&r, &inertia, &s);
        let work = (0..NJ).map(|j| tau[j] * (s.q[j] - s0.q[j])).sum::<f64>();
        eprintln!(
            "constant torques, {name}: E {:.4} -> {:.4} J, work {:.4} J; max rel. error of \
             dE - W {:.2e} (h/2: {:.2e}); momentum drift linear {:.2e} (h/2: {:.2e}), \
             angular {:.2e} (h/2: {:.2e})",
            m0.kinetic_energy,
            m1.kinetic_energy,
            work,
            d.energy,
            d2.energy,
            d.linear,
            d2.linear,
            d.angular,
            d2.angular
        );
        // The test means something: the torques did work of the order of the energy.
        assert!(work.abs() > 0.5 * m0.kinetic_energy);
        assert!(d.linear < 1e-9 && d.angular < 1e-9 && d.energy < 2e-9);
        assert!(d.linear / d2.linear > 10.0 && d.energy / d2.energy > 10.0);
    }
}

/// Joint torques from a servo law evaluated at every RK4 stage (a PD towards a fixed
/// posture): still internal, momenta conserved; the mechanical energy (kinetic plus the
/// PD springs') decreases by the energy the PD dampers dissipate, `int kd |qd|^2 dt`
/// (Simpson's rule over pairs of steps).
#[test]
fn servo_torques_change_no_momentum() {
    let r = robot();
    let (_, inertia) = inertias(&r)[1];
    let s0 = moving_state();
    let m0 = momenta(&r, &inertia, &s0);
    let target = [0.3, 0.6, -0.2, -0.4, -0.7, 0.3];
    let (kp, kd) = (0.5, 0.08);
    let spring =
        |s: &RobotDynState| 0.5 * kp * (0..NJ).map(|j| (s.q[j] - target[j]).powi(2)).sum::<f64>();
    let damping = |s: &RobotDynState| kd * s.qd.iter().map(|v| v * v).sum::<f64>();
    let h = 1e-3;
    let n = 2000;
    let mut s = s0;
    let mut dissip = vec![damping(&s)];
    for k in 0..n {
        s = rk4_step_with(&r, &inertia, &s, k as f64 * h, h, &[], |_, st| {
            let mut tau = [0.0; NJ];
            for j in 0..NJ {
                tau[j] = -kp * (st.q[j] - target[j]) - kd * st.qd[j];
            }
            tau
        })
        .unwrap();
        dissip.push(damping(&s));
    }
    let lost: f64 = (0..n)
        .step_by(2)
        .map(|k| h / 3.0 * (dissip[k] + 4.0 * dissip[k + 1] + dissip[k + 2]))
        .sum();
    let m1 = momenta(&r, &inertia, &s);
    let e0 = m0.kinetic_energy + spring(&s0);
    let e1 = m1.kinetic_energy + spring(&s);
    let e_bal = (e1 - e0 + lost).abs() / e0;
    let dl = (m1.linear - m0.linear).length() / m0.linear.length();
    let da = (m1.angular - m0.angular).abs() / m0.angular.abs();
    eprintln!(
        "PD servo: E + V {e0:.4} -> {e1:.4} J, dissipated {lost:.4} J (balance error {e_bal:.2e}); \
         momentum drift linear {dl:.2e}, angular {da:.2e}"
    );
    assert!(lost > 0.1 * e0, "the damping took little energy");
    assert!(e_bal < 1e-9, "energy balance {e_bal:e}");
    assert!(dl < 1e-9 && da < 1e-9);
}

/// Rates of change along the flow, by central differences of the state along
/// `(g_dot, g_ddot)`: `d/dt` of momenta and of the energy.
fn flow_derivative(
    r: &RobotModel,
    inertia: &RobotInertia,
    s: &RobotDynState,
    tau: &[f64; NJ],
    ext: &[ExternalForce],
) -> (DVec2, f64, f64) {
    let (ab, qdd) = forward_dynamics(r, inertia, s, tau, ext).unwrap();
    let g = s.coords();
    let gd = s.rates();
    let mut gdd = [0.0; NDOF];
    gdd[..3].copy_from_slice(&ab);
    gdd[3..].copy_from_slice(&qdd);
    let eps = 1e-6;
    let at = |k: f64| {
        let mut a = g;
        let mut b = gd;
        for i in 0..NDOF {
            a[i] += k * gd[i];
            b[i] += k * gdd[i];
        }
        momenta(r, inertia, &RobotDynState::from_coords(&a, &b))
    };
    let (p, m) = (at(eps), at(-eps));
    (
        (p.linear - m.linear) / (2.0 * eps),
        (p.angular - m.angular) / (2.0 * eps),
        (p.kinetic_energy - m.kinetic_energy) / (2.0 * eps),
    )
}

/// World position and velocity of a body-fixed point, from `body_frames`.
fn point_state(
    r: &RobotModel,
    s: &RobotDynState,
    body: usize,
    local: DVec2,
) -> (DVec2, DVec2, f64, f64) {
    let frames = float_shared::kinematics::body_frames(r, &s.base, &s.base_twist(), &s.q, &s.qd);
    let (f, t) = frames[body];
    let p = f.transform(local);
    (p, t.velocity_at(p - f.p), f.theta, t.omega)
}

/// External forces and moments on any body: `dP/dt = sum F`, `dL_O/dt = sum (r x F + M)`,
/// `dE/dt = sum (F . v + M omega) + tau . qd`, at several states.
#[test]
fn external_forces_change_momenta_by_their_resultants() {
    let r = robot();
    let tau = [0.05, -0.03, 0.01, -0.04, 0.02, -0.015];
    let ext = [
        ExternalForce::at_base(DVec2::new(-0.44, 0.20), DVec2::new(0.7, -0.4)),
        ExternalForce::base_fixed(DVec2::new(-0.44, -0.20), DVec2::new(0.0, 1.0)),
        ExternalForce::on_body(5, DVec2::new(0.15, 0.02), DVec2::new(-0.3, 0.2), Axes::Body),
        ExternalForce::on_body(
            3,
            DVec2::new(0.1, -0.01),
            DVec2::new(0.25, 0.5),
            Axes::World,
        ),
        ExternalForce::moment(2, 0.07),
        ExternalForce::moment(0, -0.05),
    ];
    let mut worst = [0.0_f64; 3];
    for (_, inertia) in inertias(&r) {
        for k in 0..5 {
            let mut s = moving_state();
            s.base.theta += 0.9 * k as f64;
            for j in 0..NJ {
                s.q[j] += 0.37 * (k * (j + 1)) as f64;
            }
            let (dp, dl, de) = flow_derivative(&r, &inertia, &s, &tau, &ext);
            let mut f_sum = DVec2::ZERO;
            let mut l_sum = 0.0;
            let mut power = (0..NJ).map(|j| tau[j] * s.qd[j]).sum::<f64>();
            for e in &ext {
                let (p, v, th, om) = point_state(&r, &s, e.body, e.point);
                let f = match e.axes {
                    Axes::World => e.force,
                    Axes::Body => rotate(th, e.force),
                };
                f_sum += f;
                l_sum += cross(p, f) + e.moment;
                power += f.dot(v) + e.moment * om;
            }
            worst[0] = worst[0].max((dp - f_sum).length());
            worst[1] = worst[1].max((dl - l_sum).abs());
            worst[2] = worst[2].max((de - power).abs());
        }
    }
    eprintln!(
        "external forces: max |dP/dt - F| {:.2e} N, |dL/dt - r x F| {:.2e} N m, \
         |dE/dt - power| {:.2e} W",
        worst[0], worst[1], worst[2]
    );
    // Central differences with eps = 1e-6 of quantities of order 1-10: ~1e-9.
    assert!(worst.iter().all(|w| *w < 1e-7), "{worst:?}");
}

/// Over 2 s of RK4 steps, with a force constant in F at a base point and a thruster
/// fixed in the base: `P(T) - P(0) = int F dt`, `L(T) - L(0) = int r x F dt`,
/// `E(T) - E(0) = work`, the integrals by Simpson's rule over pairs of steps.
#[test]
fn thrust_impulse_over_a_run() {
    let r = robot();
    let (_, inertia) = inertias(&r)[1];
    let p1 = r.thruster_1.position;
    let p2 = r.thruster_2.position;
    let f_world = DVec2::new(0.6, -0.8);
    let f_base = DVec2::new(1.0, 0.0);
    let ext = [
        ExternalForce::at_base(p1, f_world),
        ExternalForce::base_fixed(p2, f_base),
    ];
    let h = 1e-3;
    let n = 2000;
    let mut s = moving_state();
    let m0 = momenta(&r, &inertia, &s);
    // Samples of (resultant force, moment about O, power of the external forces).
    let sample = |s: &RobotDynState| {
        let base = s.base;
        let f2 = rotate(base.theta, f_base);
        let (a, b) = (base.transform(p1), base.transform(p2));
        let tw = s.base_twist();
        let (va, vb) = (tw.velocity_at(a - base.p), tw.velocity_at(b - base.p));
        (
            f_world + f2,
            cross(a, f_world) + cross(b, f2),
            f_world.dot(va) + f2.dot(vb),
        )
    };
    let mut samples = vec![sample(&s)];
    for _ in 0..n {
        s = rk4_step(&r, &inertia, &s, &[0.0; NJ], &ext, h).unwrap();
        samples.push(sample(&s));
    }
    let (mut imp, mut ang, mut work) = (DVec2::ZERO, 0.0, 0.0);
    for k in (0..n).step_by(2) {
        let w = [1.0, 4.0, 1.0];
        for (i, wi) in w.iter().enumerate() {
            let (f, l, p) = samples[k + i];
            imp += f * (wi * h / 3.0);
            ang += l * (wi * h / 3.0);
            work += p * (wi * h / 3.0);
        }
    }
    let m1 = momenta(&r, &inertia, &s);
    let e_p = (m1.linear - m0.linear - imp).length();
    let e_l = (m1.angular - m0.angular - ang).abs();
    let e_e = (m1.kinetic_energy - m0.kinetic_energy - work).abs();
    eprintln!(
        "thrust over 2 s: impulse {:.4} N s (error {e_p:.2e}), angular impulse {:.4} N m s \
         (error {e_l:.2e}), work {:.4} J (error {e_e:.2e})",
        imp.length(),
        ang,
        work
    );
    assert!(imp.length() > 1.0 && ang.abs() > 0.1);
    assert!(e_p < 1e-10 && e_l < 1e-10 && e_e < 1e-9);
}

/// Joints locked (computed torque for `qdd = 0` at every stage) under a constant force
/// in F off the centre of mass: the centre of mass accelerates as `F / m`, and the base
/// angle follows the rigid body's `I_c theta'' = (R(theta) d) x F`, integrated apart.
#[test]
fn locked_joints_move_as_one_rigid_body() {
    let r = robot();
    for (name, inertia) in inertias(&r) {
        let q0 = [0.4, 0.8, -0.3, -0.6, -0.9, 0.5];
        let mut s = RobotDynState::at_rest(Pose::new(1.0, 1.2, 0.3), q0);
        s.base_vel[2] = 0.2;
        // Rigid-body velocity of the base origin for a pure rotation about the COM.
        let post = posture(&r, &inertia, &q0);
        let c0_rel = rotate(s.base.theta, post.rs_com);
        let v_c0 = DVec2::new(0.02, 0.01);
        let vo = v_c0 + s.base_vel[2] * DVec2::new(c0_rel.y, -c0_rel.x);
        s.base_vel[0] = vo.x;
        s.base_vel[1] = vo.y;
        let point = DVec2::new(-0.44, 0.20);
        let f = DVec2::new(0.8, -0.5);
        let ext = [ExternalForce::at_base(point, f)];
        let m0 = momenta(&r, &inertia, &s);
        assert!((m0.com_velocity() - v_c0).length() < 1e-14);
        let h = 1e-3;
        let n = 2000;
        let mut st = s;
        for k in 0..n {
            st = rk4_step_with(&r, &inertia, &st, k as f64 * h, h, &ext, |_, x| {
                computed_torque(&r, &inertia, x, &[0.0; NJ], &ext)
                    .unwrap()
                    .1
            })
            .unwrap();
        }
        let t = n as f64 * h;
        let m1 = momenta(&r, &inertia, &st);
        let c_expect = m0.com + v_c0 * t + 0.5 * f / post.mass * t * t;
        let e_c = (m1.com - c_expect).length();
        let e_q = (0..NJ).map(|j| (st.q[j] - q0[j]).abs()).fold(0.0, f64::max);
        // The rigid body: I_c theta'' = (R(theta) (point - com)) x F, RK4 with h / 10.
        let d = point - post.rs_com;
        let acc = |th: f64| cross(rotate(th, d), f) / post.inertia;
        let (mut th, mut w) = (s.base.theta, s.base_vel[2]);
        let hh = h / 10.0;
        for _ in 0..n * 10 {
            let (k1t, k1w) = (w, acc(th));
            let (k2t, k2w) = (w + 0.5 * hh * k1w, acc(th + 0.5 * hh * k1t));
            let (k3t, k3w) = (w + 0.5 * hh * k2w, acc(th + 0.5 * hh * k2t));
            let (k4t, k4w) = (w + hh * k3w, acc(th + hh * k3t));
            th += hh / 6.0 * (k1t + 2.0 * (k2t + k3t) + k4t);
            w += hh / 6.0 * (k1w + 2.0 * (k2w + k3w) + k4w);
        }
        let e_th = (st.base.theta - th).abs();
        eprintln!(
            "locked joints, {name}: COM error {e_c:.2e} m (moved {:.3} m), base angle error \
             {e_th:.2e} rad (turned {:.3} rad), joint drift {e_q:.2e} rad",
            (m1.com - m0.com).length(),
            st.base.theta - s.base.theta
        );
        assert!(e_c < 1e-10 && e_th < 1e-9 && e_q < 1e-10);
    }
}

/// A smooth joint path of both arms and its rates and accelerations.
struct JointPath {
    q0: [f64; NJ],
    amp: [f64; NJ],
    w: [f64; NJ],
    /// `1 - cos` (starts at rest) or `sin` (starts moving).
    from_rest: bool,
}

impl JointPath {
    fn at(&self, t: f64) -> ([f64; NJ], [f64; NJ], [f64; NJ]) {
        let (mut q, mut qd, mut qdd) = ([0.0; NJ], [0.0; NJ], [0.0; NJ]);
        for j in 0..NJ {
            let (a, w) = (self.amp[j], self.w[j]);
            let (sn, cs) = (w * t).sin_cos();
            if self.from_rest {
                q[j] = self.q0[j] + a * (1.0 - cs);
                qd[j] = a * w * sn;
                qdd[j] = a * w * w * cs;
            } else {
                q[j] = self.q0[j] + a * sn;
                qd[j] = a * w * cs;
                qdd[j] = -a * w * w * sn;
            }
        }
        (q, qd, qdd)
    }
}

/// Cross-check with the planner's self-motion law: drive the joints along a smooth path
/// with computed torque, integrate the 9-DOF dynamics, and compare the base angle with the
/// quadrature of `free_base_rates`' omega0 along the same path (and the base position
/// with the centre-of-mass constraint).
#[test]
fn self_motion_matches_free_base_rates() {
    let r = robot();
    let paths = [
        JointPath {
            q0: [0.4, 0.8, -0.3, -0.6, -0.9, 0.5],
            amp: [0.6, -0.5, 0.7, -0.4, 0.6, -0.8],
            w: [1.3, 2.1, 2.9, 1.7, 2.3, 3.1],
            from_rest: true,
        },
        JointPath {
            q0: [0.2, 1.1, 0.0, -0.3, -1.2, 0.3],
            amp: [0.5, 0.4, -0.6, -0.5, -0.3, 0.7],
            w: [1.1, 1.9, 2.5, 1.4, 2.7, 2.2],
            from_rest: false,
        },
    ];
    let h = 1e-3;
    let n = 4000;
    for (name, inertia) in inertias(&r) {
        for path in &paths {
            // Initial state: on the path; the base from the planner's law with the chosen
            // momenta (zero from rest).
            let (l_c, v_c) = if path.from_rest {
                (0.0, DVec2::ZERO)
            } else {
                (0.12, DVec2::new(0.015, -0.01))
            };
            let base0 = Pose::new(1.5, 1.0, -0.35);
            let (q0, qd0, _) = path.at(0.0);
            let fr0 = free_base_rates(&r, &inertia, &q0, &qd0, l_c);
            let vb = v_c + rotate(base0.theta, fr0.v_rel);
            let mut s = RobotDynState {
                base: base0,
                base_vel: [vb.x, vb.y, fr0.omega0],
                q: q0,
                qd: qd0,
            };
            let m0 = momenta(&r, &inertia, &s);
            assert!((m0.com_velocity() - v_c).length() < 1e-13);
            assert!((m0.angular_about_com() - l_c).abs() < 1e-13);
            let c0 = m0.com;
            // Reference: Simpson quadrature of omega0 along the same path.
            let omega = |t: f64| {
                let (q, qd, _) = path.at(t);
                free_base_rates(&r, &inertia, &q, &qd, l_c).omega0
            };
            let mut th_ref = base0.theta;
            let (mut e_th, mut e_p, mut e_q) = (0.0_f64, 0.0_f64, 0.0_f64);
            let mut th_span = (th_ref, th_ref);
            for k in 0..n {
                let t = k as f64 * h;
                s = rk4_step_with(&r, &inertia, &s, t, h, &[], |tt, x| {
                    let (_, _, qdd) = path.at(tt);
                    computed_torque(&r, &inertia, x, &qdd, &[]).unwrap().1
                })
                .unwrap();
                th_ref += h / 6.0 * (omega(t) + 4.0 * omega(t + 0.5 * h) + omega(t + h));
                let (q, _, _) = path.at(t + h);
                let rs_com = posture(&r, &inertia, &q).rs_com;
                let p_ref = c0 + v_c * (t + h) - rotate(th_ref, rs_com);
                e_th = e_th.max((s.base.theta - th_ref).abs());
                e_p = e_p.max((s.base.p - p_ref).length());
                e_q = e_q.max((0..NJ).map(|j| (s.q[j] - q[j]).abs()).fold(0.0, f64::max));
                th_span = (th_span.0.min(th_ref), th_span.1.max(th_ref));
            }
            let kind = if path.from_rest {
                "from rest"
            } else {
                "moving, l_c = 0.12"
            };
            eprintln!(
                "self motion vs free_base_rates, {name}, {kind}, 4 s: max base angle error \
                 {e_th:.2e} rad (base angle range {:.3} rad), base position error {e_p:.2e} m, \
                 joint tracking {e_q:.2e} rad",
                th_span.1 - th_span.0
            );
            assert!(th_span.1 - th_span.0 > 0.05, "the base hardly turned");
            assert!(e_th < 1e-8 && e_p < 1e-8 && e_q < 1e-9);
        }
    }
}

/// Computed torque and forward dynamics invert each other, and the torques computed for
/// a free-floating robot are not those of a fixed base (the base rows are solved for).
#[test]
fn computed_torque_inverts_forward_dynamics() {
    let r = robot();
    let (_, inertia) = inertias(&r)[1];
    let s = moving_state();
    let ext = [ExternalForce::base_fixed(
        r.thruster_1.position,
        DVec2::new(1.0, 0.0),
    )];
    let qdd = [0.3, -0.2, 0.5, -0.4, 0.1, 0.6];
    let (ab, tau) = computed_torque(&r, &inertia, &s, &qdd, &ext).unwrap();
    let (ab2, qdd2) = forward_dynamics(&r, &inertia, &s, &tau, &ext).unwrap();
    for j in 0..NJ {
        assert!((qdd[j] - qdd2[j]).abs() < 1e-10, "{qdd:?} vs {qdd2:?}");
    }
    for i in 0..3 {
        assert!((ab[i] - ab2[i]).abs() < 1e-10);
    }
    // The base rows of the equations of motion hold with zero actuation on the base.
    let m = mass_matrix(&r, &inertia, &s);
    let h = bias_forces(&r, &inertia, &s);
    let qx = external_gen_forces(&r, &inertia, &s, &ext).unwrap();
    let mut a = GenVector::zeros();
    for i in 0..3 {
        a[i] = ab[i];
    }
    for j in 0..NJ {
        a[3 + j] = qdd[j];
    }
    let res = m * a + h - qx;
    for i in 0..3 {
        assert!(res[i].abs() < 1e-10);
    }
    for j in 0..NJ {
        assert!((res[3 + j] - tau[j]).abs() < 1e-10);
    }
}

#[test]
fn degenerate_inputs_are_errors_not_nan() {
    let r = robot();
    let s = moving_state();
    let mut zero = RobotInertia::bare(&r);
    zero.bodies[2].mass = 0.0;
    zero.bodies[2].inertia = 0.0;
    zero.bodies[3] = MassProps::default();
    // Links 2 and 3 of arm A massless: joints 2A and 3A have no inertia.
    assert_eq!(
        forward_dynamics(&r, &zero, &s, &[0.0; NJ], &[]),
        Err(DynError::NotPositiveDefinite)
    );
    let mut neg = RobotInertia::bare(&r);
    neg.bodies[0].mass = -30.0;
    assert_eq!(
        forward_dynamics(&r, &neg, &s, &[0.0; NJ], &[]),
        Err(DynError::NotPositiveDefinite)
    );
    let inertia = RobotInertia::bare(&r);
    let mut bad = s;
    bad.qd[4] = f64::NAN;
    assert!(matches!(
        forward_dynamics(&r, &inertia, &bad, &[0.0; NJ], &[]),
        Err(DynError::NonFinite(_))
    ));
    assert!(matches!(
        forward_dynamics(
            &r,
            &inertia,
            &s,
            &[0.0, f64::INFINITY, 0.0, 0.0, 0.0, 0.0],
            &[]
        ),
        Err(DynError::NonFinite(_))
    ));
    let e = ExternalForce::moment(7, 1.0);
    assert_eq!(
        forward_dynamics(&r, &inertia, &s, &[0.0; NJ], &[e]),
        Err(DynError::BadBody(7))
    );
    assert!(rk4_step(&r, &zero, &s, &[0.0; NJ], &[], 1e-3).is_err());
}

/// Angles are integrated unwrapped: a spinning base passes pi without a jump.
#[test]
fn angles_are_not_wrapped() {
    let r = robot();
    let inertia = RobotInertia::bare(&r);
    let mut s = RobotDynState::at_rest(Pose::new(0.0, 0.0, 3.0), [0.0; NJ]);
    s.base_vel[2] = 2.0;
    let mut prev = s.base.theta;
    for _ in 0..1000 {
        s = rk4_step(&r, &inertia, &s, &[0.0; NJ], &[], 1e-3).unwrap();
        assert!(
            (s.base.theta - prev).abs() < 0.01,
            "jump {} -> {}",
            prev,
            s.base.theta
        );
        prev = s.base.theta;
    }
    assert!(s.base.theta > 4.0, "{}", s.base.theta);
}
