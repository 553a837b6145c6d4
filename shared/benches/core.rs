//! Criterion benchmarks of the FLOAT core: one self-motion integration step, one docking
//! map, one nozzle allocation, and the whole plan of the L assembly.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use float_shared::alloc::allocate;
use float_shared::plan::{self, Motion};
use float_shared::primitives::{dock_maps, Inertial};
use float_shared::scenario::Scenario;
use glam::DVec2;
use nalgebra::Vector3;

fn benches(c: &mut Criterion) {
    let sc = Scenario::default_l_assembly().expect("default scenario");
    let plan = plan::run(&sc, &mut |_| {}).expect("plan");

    // One self-motion integration step: 3-point Gauss-Legendre of the base rate, each
    // point solving the momentum equations (Eqs. 1-6) of the 7-body robot.
    let sm = plan
        .segments
        .iter()
        .find_map(|s| match &s.motion {
            Motion::SelfMotion(m) => Some(m),
            _ => None,
        })
        .expect("a self motion");
    c.bench_function("self_motion_step", |b| {
        let mut tau = 0.0;
        b.iter(|| {
            tau = (tau + 0.001) % 3.9;
            black_box(sm.step(&plan.model, black_box(tau)))
        })
    });

    let rs = Inertial {
        mass: 22.6,
        inertia: 1.1,
        com: DVec2::new(1.0, 0.8),
    };
    let ms = Inertial {
        mass: 13.2,
        inertia: 0.6,
        com: DVec2::new(1.2, 1.4),
    };
    c.bench_function("docking_map", |b| {
        b.iter(|| {
            let m = dock_maps(
                black_box(&rs),
                black_box(&ms),
                black_box(DVec2::new(1.1, 1.25)),
            )
            .unwrap();
            black_box(m.apply(
                Vector3::new(0.001, 0.0, 0.0),
                Vector3::new(0.01, 0.02, 0.03),
            ))
        })
    });

    let th = sc.model.robot.thrusters();
    c.bench_function("nozzle_allocation", |b| {
        b.iter(|| {
            black_box(allocate(
                th,
                black_box(DVec2::new(-0.2, 0.01)),
                black_box(DVec2::new(0.3, -0.2)),
                black_box(0.05),
            ))
        })
    });

    c.bench_function("plan_l_assembly", |b| {
        b.iter(|| black_box(plan::run(black_box(&sc), &mut |_| {}).unwrap().t_end))
    });
}

criterion_group!(core, benches);
criterion_main!(core);
