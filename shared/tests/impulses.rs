//! Invariants of the impulsive events of the whole L assembly, from the planner's own
//! record of the bodies just before and just after each event.

use float_shared::plan;
use float_shared::scenario::Scenario;
use float_shared::world::{momentum_of, BodyState};

fn energy(b: &[BodyState]) -> f64 {
    b.iter()
        .map(|b| 0.5 * b.mass * b.v.length_squared() + 0.5 * b.inertia * b.omega * b.omega)
        .sum()
}

#[test]
fn docking_never_gains_energy_and_pickup_release_join_change_no_velocity() {
    let sc = Scenario::default_l_assembly().unwrap();
    let plan = plan::run(&sc, &mut |_| {}).unwrap();
    let kinds: Vec<&str> = plan.impulses.iter().map(|i| i.kind).collect();
    assert_eq!(
        kinds,
        ["dock", "pickup", "dock", "pickup", "join", "dock", "release"],
        "the L assembly's impulsive events"
    );
    for imp in &plan.impulses {
        let (p0, l0) = momentum_of(&imp.before);
        let (p1, l1) = momentum_of(&imp.after);
        let scale = 1.0 + p0.length() + l0.abs();
        assert!(
            (p1 - p0).length() < 1e-12 * scale,
            "{} at {}: linear momentum",
            imp.kind,
            imp.t
        );
        assert!(
            (l1 - l0).abs() < 1e-12 * scale,
            "{} at {}: angular momentum",
            imp.kind,
            imp.t
        );
        // Positions never jump.
        for (a, b) in imp.before.iter().zip(&imp.after) {
            assert!((a.com - b.com).length() < 1e-12 && (a.theta - b.theta).abs() < 1e-12);
        }
        match imp.kind {
            "dock" => {
                let (e0, e1) = (energy(&imp.before), energy(&imp.after));
                println!(
                    "dock at t = {:.3} s: kinetic energy {e0:.6e} J -> {e1:.6e} J",
                    imp.t
                );
                assert!(
                    e1 <= e0 * (1.0 + 1e-12),
                    "docking gained energy: {e0} -> {e1}"
                );
                assert!(
                    e1 < e0,
                    "a docking with a relative velocity must lose energy"
                );
            }
            _ => {
                for (a, b) in imp.before.iter().zip(&imp.after) {
                    assert!(
                        (a.v - b.v).length() < 1e-13 && (a.omega - b.omega).abs() < 1e-13,
                        "{} at {} changed a body's velocity: {:?} -> {:?}",
                        imp.kind,
                        imp.t,
                        a,
                        b
                    );
                }
            }
        }
    }
}

#[test]
fn self_motion_integration_error_is_far_below_the_sensor_resolution() {
    // The base angle after every self motion, at the default 1 ms step and at 0.1 ms: a
    // converged high-order scheme agrees to far less than a PSD can see (~1e-4 rad).
    let sc = Scenario::default_l_assembly().unwrap();
    let mut fine = sc.clone();
    fine.settings.integration_step = 1e-4;
    let a = plan::run(&sc, &mut |_| {}).unwrap();
    let b = plan::run(&fine, &mut |_| {}).unwrap();
    let mut worst: f64 = 0.0;
    for (sa, sb) in a.segments.iter().zip(&b.segments) {
        let wa = sa.state_at(&a.model, sa.t1);
        let wb = sb.state_at(&b.model, sb.t1);
        worst = worst.max((wa.robot.base.theta - wb.robot.base.theta).abs());
        worst = worst.max((wa.robot.base.p - wb.robot.base.p).length());
    }
    println!("largest base pose difference, 1 ms vs 0.1 ms steps: {worst:.3e}");
    assert!(worst < 1e-10, "{worst}");
}
