//! The scenarios of `config/scenarios/` plan, meet the strategy's table rates at every
//! PDK and PDR, need no stretched propulsion (they refuse infeasible thrust), and keep
//! the units clear of each other and on the granite all along.

use float_shared::geom::Pose;
use float_shared::model::TableId;
use float_shared::plan::{self, Plan};
use float_shared::scenario::{Scenario, Step};
use glam::DVec2;

fn load(name: &str) -> Scenario {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/scenarios")
        .join(name);
    Scenario::from_file(&p).unwrap_or_else(|e| panic!("{e}"))
}

fn run(sc: &Scenario) -> Plan {
    plan::run(sc, &mut |r| {
        println!(
            "[{:>2}/{}] {:<4} t {:8.2} -> {:8.2} s  {}",
            r.step + 1,
            r.of,
            r.primitive,
            r.t.0,
            r.t.1,
            r.summary
        )
    })
    .unwrap_or_else(|e| panic!("{}: {e}", sc.name))
}

/// Every PDK and PDR leaves its table with the strategy's rates (node 4), in the node
/// reports and in the events, and the propulsion took the requested time.
fn strategy_rates_are_met(sc: &Scenario, plan: &Plan) -> usize {
    let mut checked = 0;
    for (k, st) in sc.steps.iter().enumerate() {
        let (want, table) = match st {
            Step::PDK { ms_rates, .. } => (*ms_rates, TableId::Material),
            Step::PDR { as_rates, .. } => (*as_rates, TableId::Assembly),
            _ => continue,
        };
        let n = plan
            .nodes
            .iter()
            .find(|n| n.step == k)
            .unwrap_or_else(|| panic!("{}: no node report for step {k}", sc.name));
        assert_eq!(n.table, table);
        assert_eq!(n.desired, want);
        let e = plan
            .events
            .iter()
            .find(|e| e.step == k && e.node == Some(4))
            .unwrap_or_else(|| panic!("{}: no node 4 for step {k}", sc.name));
        for i in 0..3 {
            let got = [n.nodes[3].2[i], e.rates[1 + table.index()][i]];
            for g in got {
                assert!(
                    (g - want[i]).abs() < 1e-6,
                    "{}: step {k}: {got:?} vs {want:?}",
                    sc.name
                );
            }
        }
        assert_eq!(
            n.duration.0, n.duration.1,
            "{}: step {k} was stretched",
            sc.name
        );
        checked += 1;
    }
    checked
}

/// Whether two convex polygons overlap by more than 1 mm (separating axis test).
fn convex_overlap(a: &[DVec2], b: &[DVec2]) -> bool {
    for poly in [a, b] {
        for i in 0..poly.len() {
            let e = poly[(i + 1) % poly.len()] - poly[i];
            let n = DVec2::new(-e.y, e.x).normalize();
            let (amin, amax) = a
                .iter()
                .map(|p| p.dot(n))
                .fold((f64::MAX, f64::MIN), |(l, h), x| (l.min(x), h.max(x)));
            let (bmin, bmax) = b
                .iter()
                .map(|p| p.dot(n))
                .fold((f64::MAX, f64::MIN), |(l, h), x| (l.min(x), h.max(x)));
            if amax < bmin + 1e-3 || bmax < amin + 1e-3 {
                return false;
            }
        }
    }
    true
}

fn placed(vs: &[DVec2], pose: &Pose) -> Vec<DVec2> {
    vs.iter().map(|v| pose.transform(*v)).collect()
}

/// The robot base and the two tables never overlap, sampled every 0.1 s (the planner
/// does not model collisions; these scenarios are laid out so that none happens).
fn units_stay_apart(sc: &Scenario, plan: &Plan) {
    let m = &plan.model;
    for seg in &plan.segments {
        let n = ((seg.t1 - seg.t0) / 0.1).ceil().max(1.0) as usize;
        for i in 0..=n {
            let t = seg.t0 + (seg.t1 - seg.t0) * i as f64 / n as f64;
            let w = seg.state_at(m, t);
            let units = [
                (
                    "the robot base",
                    placed(&m.robot.base.outline, &w.robot.base),
                ),
                ("MS", placed(&m.tables[0].outline, &w.tables[0].pose)),
                ("AS", placed(&m.tables[1].outline, &w.tables[1].pose)),
            ];
            for (a, b) in [(0, 1), (0, 2), (1, 2)] {
                assert!(
                    !convex_overlap(&units[a].1, &units[b].1),
                    "{}: {} and {} overlap at t = {t:.2} s (step {})",
                    sc.name,
                    units[a].0,
                    units[b].0,
                    seg.step
                );
            }
        }
    }
}

fn check(file: &str, strategy_steps: usize) -> Plan {
    let sc = load(file);
    assert_eq!(
        sc.settings.on_infeasible_thrust,
        float_shared::scenario::OnInfeasible::Refuse,
        "{file}: the propulsions must fit the nozzles as written"
    );
    let plan = run(&sc);
    assert_eq!(strategy_rates_are_met(&sc, &plan), strategy_steps);
    units_stay_apart(&sc, &plan);
    println!("{file}: {:.2} s simulated", plan.t_end);
    plan
}

#[test]
fn three_parts_joined_into_a_u() {
    let plan = check("u_shape.toml", 4);
    let joins = plan.events.iter().filter(|e| e.event == "join").count();
    assert_eq!(joins, 2);
    // The three parts end on the assembly table as one composite.
    use float_shared::world::{Holder, Owner};
    let w = &plan.end;
    assert!((0..3).all(|i| w.owner(i) == Owner::Table(TableId::Assembly)));
    assert_eq!(
        w.holders
            .iter()
            .filter(|h| matches!(h, Holder::Joined { .. }))
            .count(),
        2
    );
}

#[test]
fn rotated_and_drifting_tables() {
    let sc = load("drifting_tables.toml");
    for u in [&sc.initial.material_table, &sc.initial.assembly_table] {
        assert!(u.pose.theta != 0.0 && u.rates.iter().all(|r| *r != 0.0));
    }
    let plan = check("drifting_tables.toml", 3);
    // The assembly table drifts untouched until the PDR: its rates at node 1 are the
    // initial ones, and its docking was planned where the drift had turned it.
    let pdr = plan.nodes.iter().find(|n| n.primitive == "PDR").unwrap();
    let r0 = sc.initial.assembly_table.rates;
    for i in 0..3 {
        assert!(
            (pdr.nodes[0].2[i] - r0[i]).abs() < 1e-12,
            "{:?} vs {r0:?}",
            pdr.nodes[0].2
        );
    }
    let at_dock = plan
        .segments
        .iter()
        .find(|s| s.step == pdr.step && matches!(s.motion, float_shared::plan::Motion::Drift))
        .unwrap()
        .start
        .tables[1]
        .pose
        .theta;
    let expected = sc.initial.assembly_table.pose.theta + r0[2] * pdr.nodes[1].0;
    assert!((at_dock - expected).abs() < 1e-9, "{at_dock} vs {expected}");
    println!(
        "AS turned to {:.2} deg at the docking",
        at_dock.to_degrees()
    );
}

#[test]
fn a_single_pick_and_place() {
    let plan = check("pick_and_place.toml", 2);
    use float_shared::world::Owner;
    assert_eq!(plan.end.owner(0), Owner::Table(TableId::Assembly));
}

#[test]
fn the_default_scenario_keeps_its_units_apart_too() {
    let sc = Scenario::default_l_assembly().unwrap();
    let plan = run(&sc);
    assert_eq!(strategy_rates_are_met(&sc, &plan), 3);
    units_stay_apart(&sc, &plan);
}
