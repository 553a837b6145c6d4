//! Fuzzing that plans and writes: the L assembly with its numbers drawn at random
//! (step durations, dwells, the strategy's rates, the tables' initial poses and rates,
//! the integration and output steps, within and past their validated ranges), each
//! through the real `float plan` under a 1 GiB address-space limit. Every case either
//! plans and writes a complete record (exit 0) or is refused with the file named (exit 2):
//! never a signal, never a partial or temporary folder. The slowest case is printed.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use float_tests::{left_behind, plan_within_a_gib, repo, Scratch};
use proptest::prelude::*;

/// The slowest case so far (ms), printed at the end of each.
static SLOWEST_MS: AtomicU64 = AtomicU64::new(0);

/// The numbers of one case, in the order they replace the default scenario's.
#[derive(Debug, Clone)]
struct Draw {
    integration_step: f64,
    output_step: f64,
    ms_pose: [f64; 3],
    ms_rates: [f64; 3],
    as_pose: [f64; 3],
    durations: [f64; 4],
    dwell: f64,
    ms_strategy: [f64; 3],
    as_strategy: [f64; 3],
}

fn draw() -> impl Strategy<Value = Draw> {
    (
        prop_oneof![Just(0.001), 1e-4..0.02f64],
        prop_oneof![Just(0.02), 0.005..2.0f64],
        (0.6..2.4f64, 0.4..2.0f64, -180.0..180.0f64),
        (-0.003..0.003f64, -0.003..0.003f64, -0.3..0.3f64),
        (2.0..3.2f64, 0.5..1.9f64, -180.0..180.0f64),
        (0.5..10.0f64, 5.0..60.0f64, 5.0..60.0f64, 5.0..60.0f64),
        0.0..5.0f64,
        (-0.006..0.006f64, -0.006..0.006f64, -0.5..0.5f64),
        (-0.006..0.006f64, -0.006..0.006f64, -0.5..0.5f64),
    )
        .prop_map(|(h, dt, mp, mr, ap, d, dwell, ms, as_)| Draw {
            integration_step: h,
            output_step: dt,
            ms_pose: [mp.0, mp.1, mp.2],
            ms_rates: [mr.0, mr.1, mr.2],
            as_pose: [ap.0, ap.1, ap.2],
            durations: [d.0, d.1, d.2, d.3],
            dwell,
            ms_strategy: [ms.0, ms.1, ms.2],
            as_strategy: [as_.0, as_.1, as_.2],
        })
}

fn v3(v: [f64; 3]) -> String {
    format!("[{:?}, {:?}, {:?}]", v[0], v[1], v[2])
}

/// The default scenario with the drawn numbers in place.
fn scenario(d: &Draw) -> String {
    let mut s = std::fs::read_to_string(repo().join("config/l_assembly.toml")).unwrap();
    let mut rep = |from: &str, to: String| {
        assert!(s.contains(from), "fixture {from:?}");
        s = s.replacen(from, &to, 1);
    };
    rep(
        "integration_step = 0.001",
        format!("integration_step = {:?}", d.integration_step),
    );
    rep(
        "output_step = 0.02",
        format!("output_step = {:?}", d.output_step),
    );
    rep(
        "pose = [1.2, 1.4, 0.0]\nrates = [0.0, 0.0, 0.0]",
        format!("pose = {}\nrates = {}", v3(d.ms_pose), v3(d.ms_rates)),
    );
    rep(
        "pose = [2.7, 1.2, 0.0]",
        format!("pose = {}", v3(d.as_pose)),
    );
    rep("duration = 4.0", format!("duration = {:?}", d.durations[0]));
    rep(
        "duration = 20.0",
        format!("duration = {:?}", d.durations[1]),
    );
    rep(
        "duration = 15.0",
        format!("duration = {:?}", d.durations[2]),
    );
    rep(
        "duration = 25.0",
        format!("duration = {:?}", d.durations[3]),
    );
    rep("dwell = 1.0", format!("dwell = {:?}", d.dwell));
    rep(
        "ms_rates = [-0.004, 0.003, 0.3]",
        format!("ms_rates = {}", v3(d.ms_strategy)),
    );
    rep(
        "as_rates = [0.003, -0.002, 0.2]",
        format!("as_rates = {}", v3(d.as_strategy)),
    );
    s
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn drawn_scenarios_plan_and_write_or_are_refused_within_a_gib(d in draw()) {
        let tmp = Scratch::new("fuzz-plan");
        let sc = tmp.join("drawn.toml");
        std::fs::write(&sc, scenario(&d)).unwrap();
        let out_dir = tmp.join("out");
        let t = Instant::now();
        let out = plan_within_a_gib(&sc, &out_dir, &[]);
        let ms = t.elapsed().as_millis() as u64;
        let err = String::from_utf8_lossy(&out.stderr);
        prop_assert!(out.status.code().is_some(), "killed by a signal: {:?} {}", out.status, err);
        let left = left_behind(&tmp.0, &["drawn.toml", "out"]);
        prop_assert!(left.is_empty(), "left behind: {:?}", left);
        match out.status.code() {
            Some(0) => {
                for f in ["bodies.csv", "systems.csv", "events.csv", "thrust.csv", "nozzles.csv", "shapes.csv"] {
                    let text = std::fs::read_to_string(out_dir.join(f)).unwrap();
                    prop_assert!(text.lines().count() > 1, "{} has no rows", f);
                }
            }
            Some(2) => {
                prop_assert!(err.contains("drawn.toml"), "the file is named: {}", err);
                prop_assert!(!out_dir.exists(), "a refused scenario wrote a record");
            }
            c => prop_assert!(false, "exit {:?}: {}", c, err),
        }
        let slowest = SLOWEST_MS.fetch_max(ms, Ordering::Relaxed).max(ms);
        println!(
            "exit {:?} in {ms} ms (slowest so far {slowest} ms): {}",
            out.status.code(),
            err.lines().next().unwrap_or("planned and written")
        );
    }
}
