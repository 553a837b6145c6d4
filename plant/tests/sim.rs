//! Physics checks of the plant simulation, by invariants (not snapshots): momentum
//! through latches, pickups and releases; thrust impulses and valve delays; the servo;
//! the sensors; determinism; and cross-checks with the offline planner.
//!
//! Each test prints the figures it measures (`cargo test -p float-plant --test sim --
//! --nocapture`).

mod common;

use common::aligned_scenario;
use float_plant::sim::{PlantEventKind, PlantSim};
use float_shared::geom::rotate;
use float_shared::kinematics::NJ;
use float_shared::model::{ArmId, TableId};
use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;
use float_shared::wire::{ServoCommand, Truth, ValveCommand, MAX_BODIES};
use float_shared::world::{body_names, Holder, World};
use glam::DVec2;

fn rig() -> RigConfig {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rig.toml");
    RigConfig::from_file(&p).unwrap()
}

fn scenario() -> Scenario {
    Scenario::default_l_assembly().unwrap()
}

/// Total linear momentum, angular momentum about the origin of F and kinetic energy of
/// the bodies of a truth frame.
fn totals(t: &Truth) -> (DVec2, f64, f64) {
    let mut p = DVec2::ZERO;
    let mut l = 0.0;
    let mut e = 0.0;
    for [m, i, x, y, _, vx, vy, w] in &t.bodies[..t.n as usize] {
        p += DVec2::new(*vx, *vy) * *m;
        l += m * (x * vy - y * vx) + i * w;
        e += 0.5 * (m * (vx * vx + vy * vy) + i * w * w);
    }
    (p, l, e)
}

fn body_totals(b: &[[f64; 8]; MAX_BODIES], n: usize) -> (DVec2, f64, f64) {
    totals(&Truth {
        bodies: *b,
        n: n as u32,
        ..Truth::default()
    })
}

/// Servo command: hold the joints, prismatic and gripper states per arm.
fn hold(prismatic: [u8; 2], gripper: [u8; 2]) -> ServoCommand {
    ServoCommand {
        hold: 1,
        prismatic,
        gripper,
        ..ServoCommand::default()
    }
}

fn no_thrust() -> ValveCommand {
    ValveCommand {
        period_ns: 10_000_000,
        ..ValveCommand::default()
    }
}

/// Drives a sim through `ticks` with `cmd(tick)` and records every truth frame (before
/// the first step and after each).
fn run(
    sim: &mut PlantSim,
    ticks: u64,
    mut cmd: impl FnMut(u64) -> (ValveCommand, ServoCommand),
) -> Vec<Truth> {
    let mut out = vec![sim.truth()];
    for _ in 0..ticks {
        let (v, s) = cmd(sim.tick());
        sim.step(&v, &s).unwrap();
        out.push(sim.truth());
    }
    out
}

fn max_velocity_jump(
    before: &[[f64; 8]; MAX_BODIES],
    after: &[[f64; 8]; MAX_BODIES],
    n: usize,
) -> f64 {
    (0..n)
        .map(|b| {
            (5..8)
                .map(|k| (after[b][k] - before[b][k]).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

/// With drag and tilt off and no thrust, the total momentum of all bodies is constant
/// over 3000 ticks (30 000 physics steps) that include a capture (a), a pickup, a
/// capture (b) on the slot just freed, and a release. The capture loses kinetic energy;
/// pickup and release change no body's velocity.
#[test]
fn momentum_is_conserved_through_capture_pickup_and_release() {
    let sc = aligned_scenario(0.002, 0.004);
    let mut sim = PlantSim::new(&sc, &rig()).unwrap();
    // A: lower at 0, close at 60, lift at 80 (pickup), lower at 100, open at 160, lift at
    // 180 (release).
    let truths = run(&mut sim, 3000, |k| {
        let down = u8::from((0..80).contains(&k) || (100..180).contains(&k));
        let closed = u8::from((60..160).contains(&k));
        (no_thrust(), hold([down, 0], [closed, 0]))
    });
    let kinds: Vec<_> = sim.events().iter().map(|e| e.kind).collect();
    for e in sim.events() {
        eprintln!("tick {:4} t {:.3} s: {:?}", e.tick, e.t, e.kind);
    }
    assert!(matches!(
        kinds.as_slice(),
        [
            PlantEventKind::Capture { slot: None, .. },
            PlantEventKind::Pickup { .. },
            PlantEventKind::Capture { slot: Some(_), .. },
            PlantEventKind::Release { .. },
        ]
    ));
    let (p0, l0, e0) = totals(&truths[0]);
    let (mut dp, mut dl) = (0.0_f64, 0.0_f64);
    for t in &truths {
        let (p, l, _) = totals(t);
        dp = dp.max((p - p0).length());
        dl = dl.max((l - l0).abs());
    }
    let (_, _, e_end) = totals(truths.last().unwrap());
    eprintln!(
        "3000 ticks: |P0| = {:.4e} kg m/s, L0 = {:.4e} kg m^2/s; max drift |dP| = {dp:.2e} \
         ({:.1e} rel), |dL| = {dl:.2e} ({:.1e} rel); KE {e0:.4e} -> {e_end:.4e} J",
        p0.length(),
        l0,
        dp / p0.length(),
        dl / l0.abs()
    );
    assert!(
        dp < 1e-10 * p0.length().max(1e-3),
        "linear momentum drift {dp:e}"
    );
    assert!(
        dl < 1e-10 * l0.abs().max(1e-3),
        "angular momentum drift {dl:e}"
    );
    // At each event: momentum exact; capture loses energy; the others change no velocity.
    for (e, b) in sim.events().iter().zip(sim.event_bodies()) {
        let (pb, lb, eb) = body_totals(&b.before, b.n);
        let (pa, la, ea) = body_totals(&b.after, b.n);
        let jump = max_velocity_jump(&b.before, &b.after, b.n);
        eprintln!(
            "{:?}: dP {:.1e}, dL {:.1e}, KE {eb:.4e} -> {ea:.4e} J, largest velocity jump {jump:.2e}",
            e.kind,
            (pa - pb).length(),
            (la - lb).abs()
        );
        assert!((pa - pb).length() < 1e-15 && (la - lb).abs() < 1e-15);
        match e.kind {
            PlantEventKind::Capture {
                ke_before,
                ke_after,
                offset,
                ..
            } => {
                assert!(ke_after < ke_before, "the capture gained energy");
                assert!(offset < 4e-3);
                assert!(jump > 1e-4, "the capture did not change velocities");
            }
            _ => assert!(jump < 1e-15, "velocity jump {jump:e}"),
        }
    }
    // The part ended on its slot, exactly on the slot pose.
    let w = sim.world();
    let w1 = sc.model.workpiece_index("W1").unwrap();
    assert!(
        matches!(w.holders[w1], Holder::Slot { table: TableId::Material, slot: 0, rel } if rel == sc.model.tables[0].slots[0].pose)
    );
}

/// The thruster point of thruster `k` in F, from the base body of a truth frame.
fn thruster_point(sc: &Scenario, t: &Truth, k: usize) -> DVec2 {
    let [_, _, x, y, th, ..] = t.bodies[0];
    let r = &sc.model.robot;
    let origin = DVec2::new(x, y) - rotate(th, r.base.com);
    origin + rotate(th, r.thrusters()[k].position)
}

/// A small deterministic pseudo-random sequence for the valve patterns.
fn lcg(state: &mut u64) -> u64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    *state >> 33
}

/// Mass, centroidal inertia, centre of mass and centre-of-mass velocity of a set of
/// bodies of a truth frame.
fn system_of(b: &[[f64; 8]; MAX_BODIES], set: &[usize]) -> (f64, f64, DVec2, DVec2) {
    let m: f64 = set.iter().map(|&i| b[i][0]).sum();
    let c = set
        .iter()
        .map(|&i| DVec2::new(b[i][2], b[i][3]) * b[i][0])
        .sum::<DVec2>()
        / m;
    let v = set
        .iter()
        .map(|&i| DVec2::new(b[i][5], b[i][6]) * b[i][0])
        .sum::<DVec2>()
        / m;
    let inertia = set
        .iter()
        .map(|&i| b[i][1] + b[i][0] * (DVec2::new(b[i][2], b[i][3]) - c).length_squared())
        .sum();
    (m, inertia, c, v)
}

/// Captures from many approaches: momentum exact, kinetic energy never gained. Cross-check
/// with the planner's docking map (Eq. 14, joints locked, from `float_shared::primitives`):
/// the plant's joints are free during the impulse (servo torques are finite), so its
/// post-impact velocities lie in a larger space than the locked robot's, and it must keep
/// at least the energy the locked map keeps (both are momentum-conserving projections).
/// Once the servos have damped the internal motion the two agree: the rigid motion is
/// fixed by the conserved momenta.
#[test]
fn captures_never_gain_energy_and_keep_at_least_the_locked_joint_energy() {
    use float_shared::primitives::{dock_maps, Inertial};
    use nalgebra::Vector3;
    let d = |x: f64| x.to_radians();
    // (robot rates [vx, vy, omega], material table rates)
    let cases = [
        ([0.006, 0.0, 0.0], [0.0, 0.0, 0.0]),
        ([0.0, 0.006, 0.0], [0.0, 0.0, 0.0]),
        ([-0.004, 0.003, d(0.3)], [0.001, -0.002, d(-0.5)]),
        ([0.0, 0.0, 0.0], [0.003, 0.003, d(0.8)]),
        ([0.003, -0.004, d(-0.4)], [-0.002, 0.0, d(0.2)]),
        ([0.005, 0.002, d(0.2)], [0.0, 0.003, 0.0]),
        ([-0.002, -0.005, d(-0.2)], [0.002, 0.001, d(-0.6)]),
    ];
    let rig = rig();
    let link = &scenario().model.robot.arm_a;
    let (mut loss_free, mut loss_locked) = (Vec::new(), Vec::new());
    for (rs, ms) in cases {
        let mut sc = aligned_scenario(0.0, 0.0);
        sc.initial.robot.rates = rs;
        sc.initial.material_table.rates = ms;
        let mut sim = PlantSim::new(&sc, &rig).unwrap();
        run(&mut sim, 40, |_| (no_thrust(), hold([1, 0], [0, 0])));
        let mut late = sim.clone();
        let settled = run(&mut late, 1000, |_| (no_thrust(), hold([1, 0], [0, 0])));
        let Some((e, b)) = sim
            .events()
            .iter()
            .zip(sim.event_bodies())
            .find(|(e, _)| matches!(e.kind, PlantEventKind::Capture { .. }))
        else {
            panic!("no capture for {rs:?} {ms:?}");
        };
        let PlantEventKind::Capture {
            ke_before,
            ke_after,
            offset,
            ..
        } = e.kind
        else {
            unreachable!()
        };
        let (pb, lb, _) = body_totals(&b.before, b.n);
        let (pa, la, _) = body_totals(&b.after, b.n);
        assert!((pa - pb).length() < 1e-15 && (la - lb).abs() < 1e-15);
        assert!(ke_after <= ke_before, "the capture gained energy");
        // The locked-joint map, from the bodies just before: RS = the robot's seven
        // bodies, MS = the table and its eight workpieces; contact at the gripper point.
        let bb = &b.before;
        let rs_set: Vec<usize> = (0..7).collect();
        let ms_set: Vec<usize> = std::iter::once(7).chain(9..17).collect();
        let (m_r, i_r, c_r, v_r) = system_of(bb, &rs_set);
        let (m_t, i_t, c_t, v_t) = system_of(bb, &ms_set);
        let [_, _, x3, y3, th3, ..] = bb[3];
        let origin3 = DVec2::new(x3, y3) - rotate(th3, link.links[2].com);
        let p = origin3 + rotate(th3, link.gripper.p);
        let maps = dock_maps(
            &Inertial {
                mass: m_r,
                inertia: i_r,
                com: c_r,
            },
            &Inertial {
                mass: m_t,
                inertia: i_t,
                com: c_t,
            },
            p,
        )
        .unwrap();
        let (t1, r1) = maps.apply(
            Vector3::new(v_t.x, v_t.y, bb[7][7]),
            Vector3::new(v_r.x, v_r.y, bb[0][7]),
        );
        let ke_sys = |m: f64, i: f64, r: Vector3<f64>| {
            0.5 * (m * (r[0] * r[0] + r[1] * r[1]) + i * r[2] * r[2])
        };
        let ke_as =
            0.5 * (bb[8][0] * (bb[8][5].powi(2) + bb[8][6].powi(2)) + bb[8][1] * bb[8][7].powi(2));
        let ke_locked = ke_sys(m_r, i_r, r1) + ke_sys(m_t, i_t, t1) + ke_as;
        let lf = 1.0 - ke_after / ke_before;
        let ll = 1.0 - ke_locked / ke_before;
        eprintln!(
            "robot {rs:.4?} MS {ms:.4?}: centering {:.2} mm; energy lost {:.2} % (free joints) vs {:.2} % (locked, Eq. 14)",
            offset * 1e3,
            100.0 * lf,
            100.0 * ll
        );
        assert!(
            lf >= 0.0 && lf <= ll + 1e-3 * ll,
            "free joints lost more than locked ones"
        );
        // 10 s later the servos have damped the internal motion: the combined body turns
        // at the locked map's rate with the locked map's energy (the default servo with a
        // 12 kg table on link 3 is a 2.6 rad/s mode with damping ratio 0.26: slow).
        let end = settled.last().unwrap();
        let (_, _, ke_end) = totals(end);
        let om_end = end.bodies[7][7];
        eprintln!(
            "    10 s later: rate {:.6} vs locked map {:.6} deg/s; energy {:.4e} vs locked {:.4e} J",
            om_end.to_degrees(),
            t1[2].to_degrees(),
            ke_end,
            ke_locked
        );
        assert!(
            (om_end - t1[2]).abs() < 2e-3f64.to_radians(),
            "settled rate"
        );
        assert!(
            (ke_end - ke_locked).abs() < 5e-3 * ke_locked,
            "settled energy"
        );
        loss_free.push(lf);
        loss_locked.push(ll);
    }
    let range = |v: &[f64]| {
        let lo = v.iter().cloned().fold(f64::MAX, f64::min);
        let hi = v.iter().cloned().fold(0.0, f64::max);
        (100.0 * lo, 100.0 * hi)
    };
    let (f, l) = (range(&loss_free), range(&loss_locked));
    eprintln!(
        "energy lost at capture: free joints {:.1}-{:.1} %, locked joints {:.1}-{:.1} %",
        f.0, f.1, l.0, l.1
    );
}

/// With thrust, the change of total momentum equals the thrust impulse summed from
/// `Truth.thrust`, and the change of angular momentum the moment of the thrust about the
/// origin. Here the rig ticks at the physics rate (one physics step per tick, over which
/// the plant holds each nozzle's time-averaged thrust), so the moment can be integrated
/// from the truth frames, with the lever arm at mid-step: that quadrature is O(h^2),
/// which the run at four times the rate shows.
#[test]
fn momentum_changes_by_the_thrust_impulse() {
    let sc = scenario();
    let mut e_l_rel = Vec::new();
    for rate in [1000.0, 4000.0] {
        let mut rig = rig();
        rig.physics_rate_hz = rate;
        rig.control_rate_hz = rate;
        let mut sim = PlantSim::new(&sc, &rig).unwrap();
        let period = sim.period_s();
        let on_max = rig.period_ns();
        let per_ms = (1e-3 / period).round() as u64;
        // 3 s of thrust in blocks of 40 ms, each nozzle closed, open, or pulsing at random
        // per block; then 50 ms without (the last valves close).
        let mut seed = 12345_u64;
        let truths = run(&mut sim, 3050 * per_ms, |k| {
            let mut v = no_thrust();
            let ms = k / per_ms;
            if ms < 3000 {
                for n in 0..8 {
                    let mut block = (ms / 40) * 8 + n as u64;
                    let r = lcg(&mut seed);
                    v.on_ns[n] = match lcg(&mut block) % 3 {
                        0 => 0,
                        1 => on_max as u32,
                        _ => (r % (on_max + 1)) as u32,
                    };
                }
            }
            (v, hold([0, 0], [0, 0]))
        });
        let mut impulse = DVec2::ZERO;
        let mut moment = 0.0;
        for w in truths.windows(2) {
            for k in 0..2 {
                let f = DVec2::new(w[1].thrust[k][0], w[1].thrust[k][1]);
                let r = 0.5 * (thruster_point(&sc, &w[0], k) + thruster_point(&sc, &w[1], k));
                impulse += f * period;
                moment += (r.x * f.y - r.y * f.x) * period;
            }
        }
        let (p0, l0, _) = totals(&truths[0]);
        let (p1, l1, _) = totals(truths.last().unwrap());
        let dp = p1 - p0;
        let e_p = (dp - impulse).length();
        let e_l = (l1 - l0 - moment).abs();
        eprintln!(
            "thrust at {rate} Hz: impulse ({:.6}, {:.6}) N s, momentum change ({:.6}, {:.6}); mismatch \
             {e_p:.2e} N s ({:.1e} rel); moment {moment:.6} N m s, dL {:.6}: mismatch {e_l:.2e} ({:.1e} rel)",
            impulse.x,
            impulse.y,
            dp.x,
            dp.y,
            e_p / impulse.length(),
            l1 - l0,
            e_l / moment.abs()
        );
        assert!(impulse.length() > 0.1, "too little thrust to test");
        assert!(e_p < 1e-9 * impulse.length(), "linear mismatch {e_p:e}");
        e_l_rel.push(e_l / moment.abs());
    }
    assert!(e_l_rel[0] < 1e-5, "angular mismatch {:e}", e_l_rel[0]);
    assert!(
        e_l_rel[1] < e_l_rel[0] / 8.0,
        "the angular mismatch is not the O(h^2) quadrature"
    );
}

/// Valve delays: a single pulse of `on` gives `max_thrust (on + close - open)`; a pulse
/// spilling into the next period and a valve open over several periods likewise; a pulse
/// shorter than the delay difference gives nothing.
#[test]
fn valve_delays_give_the_expected_impulse() {
    let sc = scenario();
    let rig = rig();
    let (open, close) = (
        rig.hardware.valve_open_ms * 1e-3,
        rig.hardware.valve_close_ms * 1e-3,
    );
    let fmax = sc.model.robot.thruster_1.max_thrust;
    // (on-times of the first periods in ms, expected open time in s)
    let cases: [(&[f64], f64); 5] = [
        (&[5.0], 0.005 + close - open),
        (&[9.0], 0.009 + close - open),
        (&[10.0, 10.0, 10.0], 0.030 + close - open),
        (&[10.0, 4.0], 0.014 + close - open),
        (&[0.5], 0.0),
    ];
    for (ons, expect) in cases {
        for nozzle in [0usize, 6] {
            let mut sim = PlantSim::new(&sc, &rig).unwrap();
            let period = sim.period_s();
            let truths = run(&mut sim, 8, |k| {
                let mut v = no_thrust();
                if let Some(ms) = ons.get(k as usize) {
                    v.on_ns[nozzle] = (ms * 1e6).round() as u32;
                }
                (v, hold([0, 0], [0, 0]))
            });
            let mut impulse = DVec2::ZERO;
            for t in &truths[1..] {
                for k in 0..2 {
                    impulse += DVec2::new(t.thrust[k][0], t.thrust[k][1]) * period;
                }
            }
            let (p0, _, _) = totals(&truths[0]);
            let (p1, _, _) = totals(truths.last().unwrap());
            let want = fmax * expect;
            let e = (impulse.length() - want).abs();
            let e_p = (p1 - p0 - impulse).length();
            eprintln!(
                "valve {nozzle}, on {ons:?} ms: impulse {:.6e} N s, expected {want:.6e} (error {e:.1e}), momentum mismatch {e_p:.1e}",
                impulse.length()
            );
            assert!(e < 1e-9 * fmax, "impulse error {e:e}");
            assert!(e_p < 1e-12, "momentum mismatch {e_p:e}");
        }
    }
}

/// `[plant.deviation]`: the emulated bodies carry the scaled masses and inertias (each
/// unit by its own factor), and a pulse of a nozzle gives its scaled thrust over the
/// deviated delays, `scale max_thrust (on + close' - open')`, all of it in the momentum.
#[test]
fn deviations_scale_masses_thrust_and_valve_delays() {
    let sc = scenario();
    let nominal = PlantSim::new(&sc, &rig()).unwrap().truth();
    let mut dev = rig();
    let d = &mut dev.plant.deviation;
    d.mass_scale.robot = 1.2;
    d.mass_scale.ms = 0.9;
    d.mass_scale.as_ = 1.1;
    d.mass_scale.workpieces = 1.05;
    d.inertia_scale.robot = 0.8;
    d.inertia_scale.ms = 1.3;
    d.inertia_scale.as_ = 0.7;
    d.inertia_scale.workpieces = 1.5;
    d.thrust_scale = [0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.3, 0.0];
    d.valve_open_ms = 0.7;
    d.valve_close_ms = -0.4;
    assert!(dev.validate().is_empty(), "{:?}", dev.validate());
    let names = body_names(&sc.model);
    let t = PlantSim::new(&sc, &dev).unwrap().truth();
    for (k, name) in names.iter().enumerate() {
        let (ms, is) = match name.as_str() {
            "MS" => (0.9, 1.3),
            "AS" => (1.1, 0.7),
            n if sc.model.workpieces.iter().any(|w| w.name == n) => (1.05, 1.5),
            _ => (1.2, 0.8),
        };
        let (m0, i0) = (nominal.bodies[k][0], nominal.bodies[k][1]);
        let (m1, i1) = (t.bodies[k][0], t.bodies[k][1]);
        assert!(
            (m1 - ms * m0).abs() <= 1e-12 * m0,
            "{name}: mass {m1} vs {ms} x {m0}"
        );
        assert!(
            (i1 - is * i0).abs() <= 1e-12 * i0,
            "{name}: inertia {i1} vs {is} x {i0}"
        );
    }
    let fmax = sc.model.robot.thruster_1.max_thrust;
    let (open, close) = (
        (dev.hardware.valve_open_ms + 0.7) * 1e-3,
        (dev.hardware.valve_close_ms - 0.4) * 1e-3,
    );
    for (nozzle, scale) in [(0usize, 0.5), (6, 1.3), (7, 0.0)] {
        let mut sim = PlantSim::new(&sc, &dev).unwrap();
        let period = sim.period_s();
        let truths = run(&mut sim, 4, |k| {
            let mut v = no_thrust();
            if k == 0 {
                v.on_ns[nozzle] = 5_000_000;
            }
            (v, hold([0, 0], [0, 0]))
        });
        let mut impulse = DVec2::ZERO;
        for t in &truths[1..] {
            for k in 0..2 {
                impulse += DVec2::new(t.thrust[k][0], t.thrust[k][1]) * period;
            }
        }
        let want = scale * fmax * (0.005 + close - open);
        let (p0, _, _) = totals(&truths[0]);
        let (p1, _, _) = totals(truths.last().unwrap());
        eprintln!(
            "nozzle {nozzle} at {scale}: impulse {:.6e} N s, expected {want:.6e}",
            impulse.length()
        );
        assert!((impulse.length() - want).abs() < 1e-9 * fmax, "{nozzle}");
        assert!(
            (p1 - p0 - impulse).length() < 1e-12,
            "{nozzle}: momentum mismatch"
        );
    }
    // Out of range: refused naming the key.
    let mut bad = rig();
    bad.plant.deviation.mass_scale.as_ = 0.1;
    bad.plant.deviation.valve_close_ms = -5.0;
    let p = bad.validate();
    assert!(
        p.iter()
            .any(|m| m.starts_with("plant.deviation.mass_scale.AS")),
        "{p:?}"
    );
    assert!(
        p.iter()
            .any(|m| m.starts_with("plant.deviation.valve_close_ms")),
        "{p:?}"
    );
}

/// Servo: a step of 0.5 rad in one joint's setpoint is tracked within the limits: the
/// reference moves at `max_rate`, the torque never exceeds `max_torque`, the joint rate
/// stays near `max_rate`, the joint settles on the setpoint; the other joints (held at
/// their setpoints) barely move.
#[test]
fn a_setpoint_step_is_tracked_within_the_limits() {
    let sc = scenario();
    let rig = rig();
    let sv = rig.plant.servo.clone();
    let mut sim = PlantSim::new(&sc, &rig).unwrap();
    let q0 = sim.robot_state().q;
    let j = 4; // q2B
    let step = 0.5;
    let mut q_set = q0;
    q_set[j] += step;
    let (mut peak_rate, mut peak_tau, mut peak_ref_rate, mut other) =
        (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
    let mut t_settle = None;
    let mut prev_ref = sim.servo_reference()[j];
    for k in 0..200 {
        let cmd = if k < 5 {
            hold([0, 0], [0, 0])
        } else {
            ServoCommand {
                q_set,
                ..ServoCommand::default()
            }
        };
        sim.step(&no_thrust(), &cmd).unwrap();
        let s = sim.robot_state();
        let r = sim.servo_reference()[j];
        peak_ref_rate = peak_ref_rate.max((r - prev_ref).abs() / sim.period_s());
        prev_ref = r;
        peak_rate = peak_rate.max(s.qd[j].abs());
        peak_tau = peak_tau.max(
            sim.joint_torques()
                .iter()
                .fold(0.0, |a: f64, t| a.max(t.abs())),
        );
        for (i, (q, q0)) in s.q.iter().zip(q0).enumerate() {
            if i != j {
                other = other.max((q - q0).abs());
            }
        }
        if t_settle.is_none() && k > 5 && (s.q[j] - q_set[j]).abs() < 0.01 * step {
            t_settle = Some(sim.time() - 0.05);
        }
    }
    let s = sim.robot_state();
    let err = (s.q[j] - q_set[j]).abs();
    let enc = sim.encoder_frame().counts[j];
    eprintln!(
        "servo step {step} rad on q2B: reference rate {peak_ref_rate:.4} rad/s (limit {}), peak joint rate {peak_rate:.4} rad/s, \
         peak torque {peak_tau:.3} N m (limit {}), within 1 % after {:.3} s (ramp alone {:.3} s), error after 1.95 s {err:.2e} rad \
         ({enc} counts), other joints moved at most {other:.2e} rad",
        sv.max_rate,
        sv.max_torque,
        t_settle.unwrap_or(f64::NAN),
        step / sv.max_rate
    );
    assert!(peak_ref_rate <= sv.max_rate * (1.0 + 1e-9));
    assert!(peak_tau <= sv.max_torque * (1.0 + 1e-12));
    assert!(peak_rate < 1.15 * sv.max_rate && peak_rate > 0.9 * sv.max_rate);
    assert!(t_settle.is_some_and(|t| t < step / sv.max_rate + 0.3));
    assert!(err < 1e-4, "steady-state error {err:e}");
    assert!(other < 0.02, "the other joints moved {other}");
}

/// Encoders: counts are `round(q N / 2 pi)`, quantised to half a count; the prismatic
/// reports 1 only when fully down, the gripper its command 0.1 s later. PSD: every bulb
/// on the field is seen with the gain as voltage sum; a robot moved off the field is not.
#[test]
fn encoders_are_quantised_and_bulbs_off_the_field_are_not_seen() {
    let sc = scenario();
    let rig = rig();
    let n = rig.hardware.encoder_counts;
    let mut sim = PlantSim::new(&sc, &rig).unwrap();
    let e = sim.encoder_frame();
    let q = sim.robot_state().q;
    for (c, q) in e.counts.iter().zip(q) {
        let back = *c as f64 * std::f64::consts::TAU / n;
        assert!((back - q).abs() <= std::f64::consts::PI / n + 1e-15);
    }
    assert_eq!(e.counts[0], (50.0_f64 / 360.0 * n).round() as i32);
    assert_eq!(e.counts[1], (-100.0_f64 / 360.0 * n).round() as i32);
    // Prismatic A down over 0.3 s, gripper B closed after 0.1 s.
    let mut seen = Vec::new();
    for _ in 0..40 {
        sim.step(&no_thrust(), &hold([1, 0], [0, 1])).unwrap();
        let e = sim.encoder_frame();
        seen.push((sim.tick(), e.prismatic[0], e.gripper[1]));
    }
    let first_down = seen.iter().find(|s| s.1 == 1).unwrap().0;
    let first_closed = seen.iter().find(|s| s.2 == 1).unwrap().0;
    eprintln!(
        "prismatic reported down at tick {first_down}, gripper closed at tick {first_closed}"
    );
    assert_eq!(first_down, 30);
    assert_eq!(first_closed, 10);
    let f = sim.psd_frame();
    assert_eq!(f.seen, 0b11_1111);
    for v in &f.volts {
        let s: f32 = v.iter().sum();
        assert!((s - rig.plant.psd.gain as f32).abs() < 0.01, "sum {s}");
    }
    assert_eq!(f.stamp.tick, 40);
    assert_eq!(f.stamp.tick_ns, 400_000_000);
    // The robot far beyond the detector's field: its two bulbs are gone, the tables stay.
    let mut far = sc.clone();
    let half = rig.plant.psd.field_half_width();
    far.initial.robot.pose.p.x = 1.8 + 1.5 * half;
    let mut sim = PlantSim::new(&far, &rig).unwrap();
    let f = sim.psd_frame();
    eprintln!(
        "robot at x = {:.2} m (field half width {half:.2} m): seen bits {:06b}",
        far.initial.robot.pose.p.x, f.seen
    );
    assert_eq!(f.seen, 0b11_1100);
    assert_eq!(f.volts[0], [0.0; 4]);
    assert_eq!(f.volts[1], [0.0; 4]);
}

/// Determinism: two sims with the same seed and inputs give identical frames, bit for
/// bit; another seed changes only the PSD noise.
#[test]
fn same_seed_and_inputs_give_identical_frames() {
    let sc = aligned_scenario(0.002, 0.004);
    let mut rig2 = rig();
    rig2.seed = 99;
    let record = |rig: &RigConfig| {
        let mut sim = PlantSim::new(&sc, rig).unwrap();
        let mut out = Vec::new();
        let mut seed = 7_u64;
        for k in 0..150_u64 {
            let mut v = no_thrust();
            for n in 0..8 {
                v.on_ns[n] = (lcg(&mut seed) % 4_000_000) as u32;
            }
            let s = hold([u8::from(k < 80), 0], [u8::from(k >= 50), 0]);
            sim.step(&v, &s).unwrap();
            out.push((sim.psd_frame(), sim.encoder_frame(), sim.truth()));
        }
        (out, sim.events().to_vec())
    };
    let (a, ea) = record(&rig());
    let (b, eb) = record(&rig());
    let (c, ec) = record(&rig2);
    assert!(a == b && ea == eb, "same seed, different frames");
    assert!(!ea.is_empty());
    assert!(a.iter().zip(&c).all(|(x, y)| x.1 == y.1 && x.2 == y.2) && ea == ec);
    assert!(
        a.iter().zip(&c).any(|(x, y)| x.0 != y.0),
        "the seed changed nothing"
    );
    eprintln!(
        "determinism: 150 ticks, {} events, identical with the same seed; another seed changes only the PSD noise",
        ea.len()
    );
}

/// Drag and tilt: the drag is `-drag m v` on every body and the tilt `m a` on every
/// body, so the total momentum follows `P' = -d P + M a` and `L' = -d L + M c x a` in
/// closed form (servo torques and latches are internal).
#[test]
fn drag_and_tilt_act_on_the_total_momentum_in_closed_form() {
    let mut sc = scenario();
    sc.initial.robot.rates = [0.01, 0.005, 1f64.to_radians()];
    sc.initial.material_table.rates = [-0.004, 0.002, -0.5f64.to_radians()];
    sc.initial.assembly_table.rates = [0.003, 0.001, 0.3f64.to_radians()];
    let mut rig = rig();
    rig.plant.drag = 0.05;
    rig.plant.tilt_deg = [0.01, -0.02];
    let d = rig.plant.drag;
    let g = float_plant::sim::GRAVITY;
    let a = g * DVec2::new(
        rig.plant.tilt_deg[1].to_radians().sin(),
        -rig.plant.tilt_deg[0].to_radians().sin(),
    );
    let mut sim = PlantSim::new(&sc, &rig).unwrap();
    let truths = run(&mut sim, 1000, |_| (no_thrust(), hold([0, 0], [0, 0])));
    let t0 = &truths[0];
    let (p0, l0, _) = totals(t0);
    let n = t0.n as usize;
    let mass: f64 = t0.bodies[..n].iter().map(|b| b[0]).sum();
    let c0 = t0.bodies[..n]
        .iter()
        .map(|b| DVec2::new(b[2], b[3]) * b[0])
        .sum::<DVec2>()
        / mass;
    let v0 = p0 / mass;
    let cross = |u: DVec2, v: DVec2| u.x * v.y - u.y * v.x;
    let (k0, k1) = (mass * cross(c0, a), mass * cross(v0, a));
    let (mut e_p, mut e_l) = (0.0_f64, 0.0_f64);
    for (k, tr) in truths.iter().enumerate() {
        let t = k as f64 * sim.period_s();
        let ex = (-d * t).exp();
        let phi1 = (1.0 - ex) / d;
        let p_ref = p0 * ex + a * mass * phi1;
        let l_ref = l0 * ex + k0 * phi1 + k1 * (phi1 - t * ex) / d;
        let (p, l, _) = totals(tr);
        e_p = e_p.max((p - p_ref).length());
        e_l = e_l.max((l - l_ref).abs());
    }
    let (p1, l1, _) = totals(truths.last().unwrap());
    eprintln!(
        "drag {d}/s, tilt {:?} deg (a = {:.2e} m/s^2), 10 s: |P| {:.4e} -> {:.4e}, L {:.4e} -> {:.4e}; \
         closed-form error |P| {e_p:.1e}, L {e_l:.1e}",
        rig.plant.tilt_deg,
        a.length(),
        p0.length(),
        p1.length(),
        l0,
        l1
    );
    assert!(
        (p1 - p0).length() > 0.1 * p0.length(),
        "the drag and tilt did little"
    );
    assert!(e_p < 1e-9 * p0.length() && e_l < 1e-9 * l0.abs());
}

/// Cross-check with the planner: the first step of the L assembly is a self motion (arm
/// A to its reach posture, 4 s). Feeding the planner's joint path to stiff servos, the
/// plant's base (from the equations of motion) follows the planner's base (from momentum
/// conservation, Eqs. 1-6) to the servos' tracking accuracy.
#[test]
fn a_self_motion_follows_the_planner_to_tracking_accuracy() {
    use float_shared::plan::{self, Motion};
    let sc = scenario();
    let plan = plan::run(&sc, &mut |_| {}).unwrap();
    let seg = &plan.segments[0];
    let Motion::SelfMotion(sm) = &seg.motion else {
        panic!("step 0 is not a self motion");
    };
    let mut rig = rig();
    rig.plant.servo.kp = 1000.0;
    rig.plant.servo.kd = 6.0;
    rig.plant.servo.max_torque = 50.0;
    rig.plant.servo.max_rate = 5.0;
    let mut sim = PlantSim::new(&sc, &rig).unwrap();
    let n = (seg.t1 / sim.period_s()).round() as u64 + 100;
    let (mut e_th, mut e_p, mut e_q, mut span) = (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
    let th0 = sim.robot_state().base.theta;
    for _ in 0..n {
        let t = sim.time();
        let (q, qd) = sm.path.eval(t.min(seg.t1));
        let cmd = ServoCommand {
            q_set: q,
            qd_ff: qd,
            ..ServoCommand::default()
        };
        sim.step(&no_thrust(), &cmd).unwrap();
        let t = sim.time();
        let w = seg.state_at(&sc.model, t);
        let s = sim.robot_state();
        e_th = e_th.max((s.base.theta - w.robot.base.theta).abs());
        e_p = e_p.max((s.base.p - w.robot.base.p).length());
        span = span.max((w.robot.base.theta - th0).abs());
        let (q_ref, _) = sm.path.eval(t.min(seg.t1));
        e_q = e_q.max(
            (0..NJ)
                .map(|j| (s.q[j] - q_ref[j]).abs())
                .fold(0.0, f64::max),
        );
    }
    let s = sim.robot_state();
    let w = seg.state_at(&sc.model, sim.time());
    eprintln!(
        "self motion vs planner ({:.1} s + 1 s, kp {} kd {}, {} RK4 steps per physics step): base turned {:.4} deg; \
         max base angle error {e_th:.2e} rad, base position error {e_p:.2e} m, joint tracking error {e_q:.2e} rad; \
         at the end {:.2e} rad, {:.2e} m",
        seg.t1,
        rig.plant.servo.kp,
        rig.plant.servo.kd,
        sim.integration_substeps(),
        span.to_degrees(),
        (s.base.theta - w.robot.base.theta).abs(),
        (s.base.p - w.robot.base.p).length()
    );
    assert!(span > 0.01, "the base hardly turned");
    assert!(e_th < 0.02 * span && e_th < 1e-3, "base angle error {e_th}");
    assert!(e_p < 1e-3, "base position error {e_p}");
}

/// Join: from the planner's state at the end of the L assembly's join self motion (W1 in
/// gripper A, W2 in gripper B, W2.end on W1.corner), opening gripper B joins W2 to W1:
/// momentum exact, no velocity jump, W2 now rides on arm A. Opening gripper A then (no
/// slot, nothing to join) is a fault: W1 stays held.
#[test]
fn opening_a_gripper_joins_or_faults() {
    use float_shared::plan;
    let sc = scenario();
    let plan = plan::run(&sc, &mut |_| {}).unwrap();
    let seg = plan
        .segments
        .iter()
        .find(|s| s.step == 5)
        .expect("the join step");
    let world: World = seg.state_at(&sc.model, seg.t1);
    let (w1, w2) = (
        sc.model.workpiece_index("W1").unwrap(),
        sc.model.workpiece_index("W2").unwrap(),
    );
    assert!(matches!(
        world.holders[w1],
        Holder::Gripper { arm: ArmId::A, .. }
    ));
    assert!(matches!(
        world.holders[w2],
        Holder::Gripper { arm: ArmId::B, .. }
    ));
    let mut sim = PlantSim::with_world(&sc, &rig(), world).unwrap();
    let e0 = sim.encoder_frame();
    assert_eq!(e0.gripper, [1, 1]);
    run(&mut sim, 30, |k| {
        (no_thrust(), hold([0, 0], [1, u8::from(k < 5)]))
    });
    run(&mut sim, 20, |_| (no_thrust(), hold([0, 0], [0, 0])));
    let ev = sim.events();
    for e in ev {
        eprintln!("tick {:3}: {:?}", e.tick, e.kind);
    }
    assert!(matches!(
        ev,
        [
            float_plant::PlantEvent { kind: PlantEventKind::Join { arm: ArmId::B, part, to, .. }, .. },
            float_plant::PlantEvent { kind: PlantEventKind::GripperFault { arm: ArmId::A, part: held }, .. },
        ] if *part == w2 && *to == w1 && *held == w1
    ));
    let b = &sim.event_bodies()[0];
    let (pb, lb, eb) = body_totals(&b.before, b.n);
    let (pa, la, ea) = body_totals(&b.after, b.n);
    let jump = max_velocity_jump(&b.before, &b.after, b.n);
    // The servos hold both arms against the robot's spin, with slightly different
    // deflections: W2 moved relative to W1's rigid field by this much before the join.
    let (i1, i2) = (9 + w1, 9 + w2);
    let (c1, c2) = (
        DVec2::new(b.before[i1][2], b.before[i1][3]),
        DVec2::new(b.before[i2][2], b.before[i2][3]),
    );
    let v1 = DVec2::new(b.before[i1][5], b.before[i1][6]);
    let v2 = DVec2::new(b.before[i2][5], b.before[i2][6]);
    let om1 = b.before[i1][7];
    let d = c2 - c1;
    let rel = (v2 - v1 - om1 * DVec2::new(-d.y, d.x))
        .length()
        .max((b.before[i2][7] - om1).abs());
    eprintln!(
        "join: dP {:.1e}, dL {:.1e}, KE {eb:.9e} -> {ea:.9e} J (change {:.1e}), W2's velocity relative to W1's          field before {rel:.1e}, largest velocity jump {jump:.1e}",
        (pa - pb).length(),
        (la - lb).abs(),
        ea - eb
    );
    assert!((pa - pb).length() < 1e-15 && (la - lb).abs() < 1e-15);
    assert!(ea <= eb + 1e-15, "the join gained energy");
    assert!(
        jump <= 1.01 * rel + 1e-12,
        "velocity jump {jump:e} beyond the relative velocity {rel:e}"
    );
    assert!(rel < 1e-5);
    let w = sim.world();
    assert!(matches!(w.holders[w2], Holder::Joined { to, .. } if to == w1));
    assert!(matches!(
        w.holders[w1],
        Holder::Gripper { arm: ArmId::A, .. }
    ));
    // W2's pose: its feature exactly on W1's.
    let frames = w.robot_frames(&sc.model);
    let p1 = w
        .workpiece_frame(w1, &frames)
        .0
        .compose(&sc.model.workpieces[w1].feature("corner").unwrap().pose);
    let p2 = w
        .workpiece_frame(w2, &frames)
        .0
        .compose(&sc.model.workpieces[w2].feature("end").unwrap().pose);
    assert!((p1.p - p2.p).length() < 1e-12 && (p1.theta - p2.theta).abs() < 1e-12);
    assert_eq!(body_names(&sc.model).len(), b.n);
}

/// Speed (release build): `cargo test --release -p float-plant --test sim -- --ignored
/// --nocapture`. Prints the cost of one control period; asserts nothing about time.
#[test]
#[ignore]
fn speed_of_one_control_period() {
    let sc = scenario();
    let rig = rig();
    let mut sim = PlantSim::new(&sc, &rig).unwrap();
    let q0 = sim.robot_state().q;
    let n = 3000;
    let start = std::time::Instant::now();
    for k in 0..n {
        let mut v = no_thrust();
        v.on_ns[k % 8] = 4_000_000;
        let mut q = q0;
        q[0] += 0.2 * (k as f64 * 0.01).sin();
        let cmd = ServoCommand {
            q_set: q,
            ..ServoCommand::default()
        };
        sim.step(&v, &cmd).unwrap();
        std::hint::black_box(sim.truth());
    }
    let dt = start.elapsed().as_secs_f64() / n as f64;
    eprintln!(
        "one control period ({} physics steps, {} RK4 steps each) plus truth(): {:.1} us",
        rig.substeps(),
        sim.integration_substeps(),
        dt * 1e6
    );
}
