//! The supervisor's re-plans off the tick: a re-plan started from the estimate of `t`
//! is tracked from the first cycle at or past `t + replan_lead_s`, whether it ran inline
//! or on the worker thread, so the closed loop does exactly the same with either.
//!
//! Each run is the L assembly closed loop in one process (`common/closed_loop.rs`) from
//! its start into its first propulsion (the PDK from 4.18 s; re-plans every 0.5 s).

use std::path::Path;

use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;

#[path = "common/closed_loop.rs"]
mod closed_loop;

use closed_loop::{Chain, Loop, TickOut};

/// Ticks run: 6.5 s at 100 Hz, past the first four re-plans of the first propulsion.
const TICKS: usize = 650;

fn rig(lead_s: f64) -> (Scenario, RigConfig) {
    let mut rig =
        RigConfig::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rig.toml"))
            .expect("rig");
    rig.supervisor.replan_lead_s = lead_s;
    let errors = rig.validate();
    assert!(errors.is_empty(), "{errors:?}");
    let sc = Scenario::from_file(&rig.resolve(&rig.scenario)).expect("scenario");
    (sc, rig)
}

/// The commands of every tick, with the re-plans started.
fn run(lead_s: f64, worker: bool) -> (Vec<TickOut>, u64) {
    let (sc, rig) = rig(lead_s);
    let mut lp = Loop {
        sim: float_plant::PlantSim::new(&sc, &rig).expect("plant"),
        chain: Chain::new(&sc, &rig).expect("chain"),
    };
    if worker {
        lp.chain.sup.replan_on_worker().expect("worker thread");
    }
    let outs = (0..TICKS).map(|_| lp.tick().2).collect();
    (outs, lp.chain.sup.replans())
}

/// The first tick whose outputs differ between two runs.
fn first_difference(a: &[TickOut], b: &[TickOut]) -> Option<usize> {
    a.iter().zip(b).position(|(x, y)| x != y)
}

#[test]
fn the_worker_changes_nothing_and_the_lead_sets_when_a_replan_is_tracked() {
    let (inline, n_inline) = run(0.05, false);
    let (worker, n_worker) = run(0.05, true);
    assert!(n_inline >= 4, "{n_inline} re-plans in {TICKS} ticks");
    assert_eq!(n_inline, n_worker);
    assert_eq!(
        first_difference(&inline, &worker),
        None,
        "the worker's loop differs from the inline one"
    );

    // Lead 0 tracks the first re-plan from the cycle after it started: the first
    // difference from lead 0.05 is there, and so gives the tick k the re-plan started.
    let (next, _) = run(0.0, false);
    let d0 = first_difference(&next, &inline).expect("lead 0 and 0.05 differ");
    let k = d0 - 1;
    let tick_s = |i: usize| inline[i].estimate.stamp.tick_ns as f64 * 1e-9;
    assert!(
        (4.6..4.8).contains(&tick_s(k)),
        "the first re-plan 0.5 s into the PDK of 4.18 s, not at {} s",
        tick_s(k)
    );
    // Lead 0.05 tracks it from 0.05 s after it started (five ticks), where lead 0.1
    // still tracks the plan before it.
    let (later, _) = run(0.1, false);
    let d = first_difference(&inline, &later).expect("lead 0.05 and 0.1 differ");
    assert_eq!(d, k + 5, "re-plan of tick {k} adopted at tick {d}");
    assert!((tick_s(d) - tick_s(k) - 0.05).abs() < 1e-6);
}
