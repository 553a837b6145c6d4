//! Scenarios at the validated bounds through the real `float plan` (plan and write),
//! each under a 1 GiB address-space limit (`ulimit -v` in the child's shell): it exits 0
//! with its record, or 2 naming the bound, never aborts, and leaves no temporary folder.
//! The costs are printed (`cargo test --test bounds -- --nocapture`), not asserted.

use std::path::Path;
use std::time::Instant;

use float_tests::{left_behind, plan_within_a_gib, repo, Scratch};

/// The default scenario with its steps replaced and `edits` made.
fn scenario(steps: Option<&str>, edits: &[(&str, &str)]) -> String {
    let mut s = std::fs::read_to_string(repo().join("config/l_assembly.toml")).unwrap();
    for (from, to) in edits {
        assert!(s.contains(from), "fixture text {from:?}");
        s = s.replacen(from, to, 1);
    }
    match steps {
        Some(st) => s[..s.find("[[step]]").unwrap()].to_string() + st,
        None => s,
    }
}

fn waits(n: usize, d: f64) -> String {
    (0..n).fold(String::new(), |s, _| {
        s + &format!("[[step]]\ndo = \"wait\"\nduration = {d:?}\n\n")
    })
}

/// What happened to one case.
enum Want {
    /// Planned and written.
    Done,
    /// Refused with exit 2, the message naming this.
    Refused(&'static str),
}

/// `float plan` on `text` (and `extra` arguments) under the limit, in its own scratch
/// folder; checks the outcome and that nothing but the scenario and (when done) the
/// record is left.
fn case(name: &str, text: &str, extra: &[&str], want: Want) {
    let tmp = Scratch::new(&format!("bounds-{name}"));
    let sc = tmp.join("s.toml");
    std::fs::write(&sc, text).unwrap();
    let out_dir = tmp.join("out");
    let t = Instant::now();
    let out = plan_within_a_gib(&sc, &out_dir, extra);
    let secs = t.elapsed().as_secs_f64();
    let err = String::from_utf8_lossy(&out.stderr);
    let code = out.status.code();
    assert!(
        code.is_some(),
        "{name}: killed by a signal ({:?}): {err}",
        out.status
    );
    let left = left_behind(&tmp.0, &["s.toml", "out"]);
    assert!(left.is_empty(), "{name}: left behind {left:?}");
    let record = dir_bytes(&out_dir);
    match want {
        Want::Done => {
            assert_eq!(code, Some(0), "{name}: {err}");
            assert!(out_dir.join("bodies.csv").exists(), "{name}: no record");
        }
        Want::Refused(needle) => {
            assert_eq!(code, Some(2), "{name}: {err}");
            assert!(err.contains(needle), "{name}: {needle:?} not in {err}");
            assert!(
                !out_dir.exists(),
                "{name}: a refused scenario wrote a record"
            );
        }
    }
    let first = err
        .lines()
        .next()
        .unwrap_or("")
        .chars()
        .take(150)
        .collect::<String>();
    println!(
        "{name}: exit {}, {secs:.1} s, record {:.1} MB{}",
        code.unwrap_or(-1),
        record as f64 / 1e6,
        if code == Some(2) {
            format!(", {first}")
        } else {
            String::new()
        }
    );
}

fn dir_bytes(d: &Path) -> u64 {
    std::fs::read_dir(d)
        .map(|r| {
            r.flatten()
                .filter_map(|e| e.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

#[test]
fn every_bound_plans_and_writes_or_is_refused_within_a_gib() {
    let q = "[50.0, -100.0, 50.0, -50.0, 100.0, -50.0]";
    // The most steps (2000) over the longest time (7200 s), the first the longest a step
    // may be (1800 s), at the coarsest output step.
    let d = ((7200.0 - 1800.0) / 1999.0 * 1000.0_f64).floor() / 1000.0;
    case(
        "most-steps-longest-time",
        &scenario(
            Some(&(waits(1, 1800.0) + &waits(1999, d))),
            &[("output_step = 0.02", "output_step = 10.0")],
        ),
        &[],
        Want::Done,
    );
    // One step past the most steps.
    case(
        "one-step-too-many",
        &scenario(Some(&waits(2001, 1.0)), &[]),
        &[],
        Want::Refused("at most 2000 steps"),
    );
    // The longest step at the finest output step: a record larger than a disk takes.
    case(
        "finest-output-of-the-longest-step",
        &scenario(
            Some(&waits(1, 1800.0)),
            &[("output_step = 0.02", "output_step = 0.0001")],
        ),
        &[],
        Want::Refused("settings.output_step"),
    );
    // The same through `--dt`.
    case(
        "finest-dt-of-the-longest-step",
        &scenario(Some(&waits(1, 1800.0)), &[]),
        &["--dt", "0.0001"],
        Want::Refused("--dt"),
    );
    // The finest integration step on the L assembly, written at the default output step.
    case(
        "finest-integration-step",
        &scenario(
            None,
            &[("integration_step = 0.001", "integration_step = 0.0001")],
        ),
        &[],
        Want::Done,
    );
    // The integration budget (1e7 steps of 0.1 ms) spent on one long self motion.
    let leg = (1e7 * 1e-4 - 2.0) / 2.0;
    case(
        "integration-budget",
        &scenario(
            Some(&format!(
                "[[step]]\ndo = \"S\"\nduration = {leg:?}\nvia_deg = [{q}, {q}]\n"
            )),
            &[
                ("integration_step = 0.001", "integration_step = 0.0001"),
                ("output_step = 0.02", "output_step = 1.0"),
            ],
        ),
        &[],
        Want::Done,
    );
    // Past it.
    case(
        "past-the-integration-budget",
        &scenario(
            Some(&format!(
                "[[step]]\ndo = \"S\"\nduration = 600.0\nvia_deg = [{q}, {q}]\n\
                 [[step]]\ndo = \"S\"\nduration = 600.0\nvia_deg = [{q}, {q}]\n"
            )),
            &[("integration_step = 0.001", "integration_step = 0.0001")],
        ),
        &[],
        Want::Refused("settings.integration_step"),
    );
    // The longest dwell.
    case(
        "longest-dwell",
        &scenario(None, &[("dwell = 1.0", "dwell = 60.0")]),
        &[],
        Want::Done,
    );
    // A scenario file past the largest: refused before it is parsed.
    let mut big = scenario(None, &[]);
    big += &format!("\n# {}\n", "x".repeat(4 << 20));
    case("largest-file", &big, &[], Want::Refused("MiB"));
}
