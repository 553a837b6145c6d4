//! The supervisor's plans off the tick: a plan (a step's, or a propulsion's re-plan)
//! started from the estimate of `t` is used from the first cycle at or past
//! `t + plan_lead_s`, whether it ran inline or on the worker thread, so the closed loop
//! does exactly the same with either.
//!
//! Each run is the L assembly closed loop in one process (`common/closed_loop.rs`) from
//! its start into its first propulsion (the PDK from about 4.2 s; re-plans every 0.5 s).

use std::path::Path;

use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;

#[path = "common/closed_loop.rs"]
mod closed_loop;

use closed_loop::{Chain, Loop, TickOut};

/// Ticks run: 7 s at 100 Hz, through the self motion and past the first four re-plans
/// of the first propulsion.
const TICKS: usize = 700;

/// The control period (s).
const PERIOD: f64 = 0.01;

fn rig(lead_s: f64) -> (Scenario, RigConfig) {
    let mut rig =
        RigConfig::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rig.toml"))
            .expect("rig");
    rig.supervisor.plan_lead_s = lead_s;
    let errors = rig.validate();
    assert!(errors.is_empty(), "{errors:?}");
    let sc = Scenario::from_file(&rig.resolve(&rig.scenario)).expect("scenario");
    (sc, rig)
}

/// A run's outputs of every tick, with the time of the estimate its plan came from, and
/// the re-plans started.
struct Run {
    outs: Vec<TickOut>,
    plan_from: Vec<Option<f64>>,
    replans: u64,
}

fn run(lead_s: f64, worker: bool) -> Run {
    let (sc, rig) = rig(lead_s);
    let mut lp = Loop {
        sim: float_plant::PlantSim::new(&sc, &rig).expect("plant"),
        chain: Chain::new(&sc, &rig).expect("chain"),
    };
    if worker {
        lp.chain.sup.plan_on_worker().expect("worker thread");
    }
    let (mut outs, mut plan_from) = (Vec::new(), Vec::new());
    for _ in 0..TICKS {
        outs.push(lp.tick().2);
        plan_from.push(lp.chain.sup.plan_from());
    }
    Run {
        outs,
        plan_from,
        replans: lp.chain.sup.replans(),
    }
}

/// For every cycle that took up a new plan: how long after its estimate (s), and whether
/// it was a step's (the first of its step) or a re-plan.
fn adoptions(r: &Run) -> Vec<(f64, bool)> {
    let t = |i: usize| r.outs[i].estimate.stamp.tick_ns as f64 * 1e-9;
    (1..r.outs.len())
        .filter_map(|i| match (r.plan_from[i - 1], r.plan_from[i]) {
            (before, Some(from)) if before != Some(from) => Some((t(i) - from, before.is_none())),
            _ => None,
        })
        .collect()
}

#[test]
fn the_worker_changes_nothing() {
    let inline = run(0.05, false);
    let worker = run(0.05, true);
    assert!(
        inline.replans >= 4,
        "{} re-plans in {TICKS} ticks",
        inline.replans
    );
    assert_eq!(inline.replans, worker.replans);
    let first = inline
        .outs
        .iter()
        .zip(&worker.outs)
        .position(|(a, b)| a != b);
    assert_eq!(first, None, "the worker's loop differs from the inline one");
    assert_eq!(inline.plan_from, worker.plan_from);
}

#[test]
fn every_plan_is_used_the_lead_after_its_estimate() {
    for lead in [0.05, 0.1] {
        let a = adoptions(&run(lead, false));
        // The self motion's plan, the propulsion's, and its re-plans.
        assert!(a.iter().filter(|(_, step)| *step).count() >= 2, "{a:?}");
        assert!(a.iter().filter(|(_, step)| !*step).count() >= 4, "{a:?}");
        for (after, _) in &a {
            assert!(
                (after - lead).abs() < 1e-6,
                "lead {lead}: used {after} s after: {a:?}"
            );
        }
    }
    // No lead: a step's plan on its own cycle, a re-plan on the next.
    let a = adoptions(&run(0.0, false));
    assert!(a.len() >= 6, "{a:?}");
    for (after, step) in &a {
        let want = if *step { 0.0 } else { PERIOD };
        assert!(
            (after - want).abs() < 1e-6,
            "lead 0: used {after} s after: {a:?}"
        );
    }
}
