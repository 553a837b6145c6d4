//! `float plan` end to end: the real binary on the L assembly, checked by physics laws
//! computed from its output files alone.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use float_tests::{float, read_bodies, read_events, read_numeric, repo, BodyRow, Scratch};

const DT: f64 = 0.005;

/// One run of the default scenario shared by the tests of this file.
fn default_run() -> &'static PathBuf {
    static RUN: OnceLock<PathBuf> = OnceLock::new();
    RUN.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("plan-default");
        let out = float(&[
            "plan",
            "--out",
            dir.to_str().unwrap(),
            "--dt",
            &DT.to_string(),
        ]);
        assert!(
            out.status.success(),
            "float plan failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        dir
    })
}

fn cross(ax: f64, ay: f64, bx: f64, by: f64) -> f64 {
    ax * by - ay * bx
}

/// Total linear momentum and angular momentum about the origin of one time group.
fn momentum(group: &[(String, BodyRow)]) -> (f64, f64, f64) {
    let mut p = (0.0, 0.0, 0.0);
    for (_, b) in group {
        p.0 += b.mass * b.vx;
        p.1 += b.mass * b.vy;
        p.2 += b.mass * cross(b.x, b.y, b.vx, b.vy) + b.inertia * b.omega;
    }
    p
}

/// The propulsion intervals: from a P/PDK/PDR step's start to its end (P) or its
/// docking (PDK/PDR).
fn propulsions(events: &[std::collections::BTreeMap<String, String>]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = None;
    for e in events {
        let t: f64 = e["t"].parse().unwrap();
        match (e["primitive"].as_str(), e["event"].as_str()) {
            ("P" | "PDK" | "PDR", "start") => start = Some(t),
            ("P", "end") | ("PDK" | "PDR", "dock-") => out.push((start.take().unwrap(), t)),
            _ => {}
        }
    }
    out
}

#[test]
fn files_have_the_documented_headers_and_every_body() {
    let dir = default_run();
    let (h, groups) = read_bodies(&dir.join("bodies.csv"));
    assert_eq!(h, "t,body,mass,inertia,x,y,theta,vx,vy,omega");
    let (h, _) = read_numeric(&dir.join("thrust.csv"));
    assert_eq!(h, "t,f1x,f1y,f2x,f2y,t1x,t1y,t2x,t2y");
    let (h, _) = read_bodies(&dir.join("systems.csv"));
    assert_eq!(h, "t,system,mass,inertia,x,y,theta,vx,vy,omega");
    let want: Vec<String> = ["base", "A1", "A2", "A3", "B1", "B2", "B3", "MS", "AS"]
        .iter()
        .map(|s| s.to_string())
        .chain((1..=8).map(|i| format!("W{i}")))
        .collect();
    for g in &groups {
        let names: Vec<String> = g.iter().map(|(n, _)| n.clone()).collect();
        assert_eq!(names, want, "at t = {}", g[0].1.t);
    }
    let t_end = groups.last().unwrap()[0].1.t;
    assert!(
        t_end > 60.0,
        "the L assembly lasts more than a minute, got {t_end}"
    );
    // Output times are the grid plus event times.
    let n_grid = (t_end / DT).round() as usize + 1;
    assert!(
        groups.len() >= n_grid && groups.len() < n_grid + 40,
        "{} rows",
        groups.len()
    );
}

#[test]
fn momentum_is_conserved_outside_propulsion_and_changes_by_the_thrust_impulse() {
    let dir = default_run();
    let (_, groups) = read_bodies(&dir.join("bodies.csv"));
    let events = read_events(&dir.join("events.csv"));
    let props = propulsions(&events);
    assert_eq!(props.len(), 3, "two PDK and one PDR");
    let mom: Vec<(f64, (f64, f64, f64))> = groups.iter().map(|g| (g[0].1.t, momentum(g))).collect();
    let scale_p = mom.iter().map(|(_, m)| m.0.hypot(m.1)).fold(0.0, f64::max);
    let scale_l = mom.iter().map(|(_, m)| m.2.abs()).fold(0.0, f64::max);
    assert!(
        scale_p > 0.01 && scale_l > 0.01,
        "the assembly moves: {scale_p} {scale_l}"
    );
    let inside = |a: f64, b: f64| props.iter().any(|&(s, e)| a >= s - 1e-9 && b <= e + 1e-9);
    let (mut worst_p, mut worst_l) = (0.0f64, 0.0f64);
    for w in mom.windows(2) {
        let ((ta, a), (tb, b)) = (w[0], w[1]);
        if inside(ta, tb) {
            continue;
        }
        worst_p = worst_p.max((b.0 - a.0).hypot(b.1 - a.1) / scale_p);
        worst_l = worst_l.max((b.2 - a.2).abs() / scale_l);
    }
    println!("outside propulsion: largest relative step in P {worst_p:.2e}, in L {worst_l:.2e}");
    assert!(worst_p < 1e-9 && worst_l < 1e-9);

    // During each propulsion: the change of momentum equals the thrust impulse, and the
    // change of angular momentum the integral of the thrust moments about the origin.
    let (_, thrust) = read_numeric(&dir.join("thrust.csv"));
    for &(s, e) in &props {
        let at = |t: f64| mom.iter().find(|(tt, _)| (tt - t).abs() < 1e-9).unwrap().1;
        let (a, b) = (at(s), at(e));
        let mut imp = (0.0, 0.0, 0.0);
        let rows: Vec<&Vec<f64>> = thrust
            .iter()
            .filter(|r| r[0] >= s - 1e-9 && r[0] <= e + 1e-9)
            .collect();
        let val = |r: &Vec<f64>| {
            let (f1, f2) = ((r[1], r[2]), (r[3], r[4]));
            (
                f1.0 + f2.0,
                f1.1 + f2.1,
                cross(r[5], r[6], f1.0, f1.1) + cross(r[7], r[8], f2.0, f2.1),
            )
        };
        // The last row at t = e is the one just before the propulsion ended; rows after
        // it at the same time belong to the docking (zero thrust).
        let mut prev: Option<(f64, (f64, f64, f64))> = None;
        let mut end_seen = false;
        for r in rows {
            if end_seen {
                break;
            }
            let v = val(r);
            if let Some((tp, vp)) = prev {
                let h = r[0] - tp;
                imp.0 += 0.5 * h * (v.0 + vp.0);
                imp.1 += 0.5 * h * (v.1 + vp.1);
                imp.2 += 0.5 * h * (v.2 + vp.2);
            }
            if (r[0] - e).abs() < 1e-9 {
                end_seen = true;
            }
            prev = Some((r[0], v));
        }
        let dp = ((b.0 - a.0) - imp.0).hypot((b.1 - a.1) - imp.1);
        let dl = ((b.2 - a.2) - imp.2).abs();
        println!(
            "propulsion {s:.2}-{e:.2} s: impulse ({:.6}, {:.6}) N s, moment {:.6} N m s; mismatch {dp:.2e}, {dl:.2e}",
            imp.0, imp.1, imp.2
        );
        // The trapezoidal rule is exact for the linear force; the moment is a polynomial of
        // higher degree, integrated with an O(dt^2) error.
        assert!(
            dp < 1e-9 * scale_p.max(1e-3),
            "linear impulse mismatch {dp}"
        );
        assert!(
            dl < 1e-6 * scale_l.max(1e-3),
            "angular impulse mismatch {dl}"
        );
        assert!(imp.0.hypot(imp.1) > 1e-4, "the propulsion pushes");
    }
}

#[test]
fn every_velocity_is_the_derivative_of_its_pose() {
    let dir = default_run();
    let (_, groups) = read_bodies(&dir.join("bodies.csv"));
    let events = read_events(&dir.join("events.csv"));
    // Impulses and the ends of primitives (where accelerations jump) are excluded.
    let marks: Vec<f64> = events.iter().map(|e| e["t"].parse().unwrap()).collect();
    let near_mark = |a: f64, b: f64| marks.iter().any(|&m| m >= a - 1e-9 && m <= b + 1e-9);
    let mut worst: f64 = 0.0;
    let mut checked = 0;
    for w in groups.windows(5) {
        let ts: Vec<f64> = w.iter().map(|g| g[0].1.t).collect();
        let h = ts[2] - ts[1];
        if near_mark(ts[0], ts[4]) || ts.windows(2).any(|p| ((p[1] - p[0]) - h).abs() > 1e-9) {
            continue;
        }
        for i in 0..w[2].len() {
            let r: Vec<&BodyRow> = w.iter().map(|g| &g[i].1).collect();
            // Fourth-order central difference: error O(h^4).
            let d = |f: &dyn Fn(&BodyRow) -> f64| {
                (8.0 * (f(r[3]) - f(r[1])) - (f(r[4]) - f(r[0]))) / (12.0 * h)
            };
            let fd = [d(&|b| b.x), d(&|b| b.y), d(&|b| b.theta)];
            let v = [r[2].vx, r[2].vy, r[2].omega];
            for k in 0..3 {
                worst = worst.max((fd[k] - v[k]).abs());
            }
            checked += 1;
        }
    }
    println!("{checked} body samples: largest |finite difference - velocity| = {worst:.2e}");
    assert!(checked > 100_000);
    // Fourth-order differences at dt = 5 ms: truncation of order 1e-9 here; a wrong
    // velocity (a sign, a missing term) shows as 1e-4 or more.
    assert!(worst < 1e-7, "{worst}");
}

#[test]
fn each_pdk_and_pdr_reaches_the_strategy_rates() {
    let dir = default_run();
    let sc = float_shared::scenario::Scenario::default_l_assembly().unwrap();
    let events = read_events(&dir.join("events.csv"));
    let mut checked = 0;
    for (k, st) in sc.steps.iter().enumerate() {
        let (want, col) = match st {
            float_shared::scenario::Step::PDK { ms_rates, .. } => (*ms_rates, "ms"),
            float_shared::scenario::Step::PDR { as_rates, .. } => (*as_rates, "as"),
            _ => continue,
        };
        let e = events
            .iter()
            .find(|e| e["step"] == k.to_string() && e["node"] == "4")
            .unwrap_or_else(|| panic!("no node 4 for step {k}"));
        let got = [
            e[&format!("{col}_vx")].parse::<f64>().unwrap(),
            e[&format!("{col}_vy")].parse::<f64>().unwrap(),
            e[&format!("{col}_omega")].parse::<f64>().unwrap(),
        ];
        for i in 0..3 {
            assert!(
                (got[i] - want[i]).abs() < 1e-6,
                "step {k}: {got:?} vs {want:?}"
            );
        }
        assert!(
            want.iter().any(|w| *w != 0.0),
            "the strategy's rates are not all zero"
        );
        checked += 1;
    }
    assert_eq!(checked, 3);
    // The table rates then stay: the last systems.csv row has the final strategy rates.
    let (_, sys) = read_bodies(&dir.join("systems.csv"));
    let last = sys.last().unwrap();
    let as_ = last.iter().find(|(n, _)| n == "AS").unwrap().1.clone();
    assert!((as_.vx - 0.003).abs() < 1e-6 && (as_.vy + 0.002).abs() < 1e-6);
}

/// Writes `text` as `file` in `tmp` and runs `float plan` on it into `tmp/out`, with
/// `extra` arguments; returns the output folder and the process output.
fn plan_text(
    tmp: &Scratch,
    file: &str,
    text: &str,
    extra: &[&str],
) -> (PathBuf, std::process::Output) {
    let sc = tmp.join(file);
    std::fs::write(&sc, text).unwrap();
    let out_dir = tmp.join("out");
    let mut args = vec![
        "plan",
        sc.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = float(&args);
    (out_dir, out)
}

/// A closed loop in joint space: arm A's first two joints around a rectangle, from and
/// back to the default initial posture, in four legs of 3 s.
const CLOSED_LOOP: &str = r#"
[[step]]
do = "S"
duration = 3.0
via_deg = [
  [80.0, -100.0, 50.0, -50.0, 100.0, -50.0],
  [80.0, -60.0, 50.0, -50.0, 100.0, -50.0],
  [50.0, -60.0, 50.0, -50.0, 100.0, -50.0],
  [50.0, -100.0, 50.0, -50.0, 100.0, -50.0],
]
"#;

/// The default scenario with its steps (and optionally other text) replaced.
fn variant(steps: &str, edits: &[(&str, &str)]) -> String {
    let base = std::fs::read_to_string(repo().join("config/l_assembly.toml")).unwrap();
    let cut = base.find("[[step]]").unwrap();
    let mut s = base[..cut].to_string();
    for (from, to) in edits {
        assert!(s.contains(from), "fixture text {from:?}");
        s = s.replacen(from, to, 1);
    }
    s + steps
}

#[test]
fn a_closed_loop_in_joint_space_turns_the_base_while_the_com_only_drifts() {
    let tmp = Scratch::new("closed-loop");
    let steps = CLOSED_LOOP;
    // Start drifting and turning, so the law holds for any initial momentum.
    let text = variant(
        steps,
        &[(
            "rates = [0.0, 0.0, 0.0]          # X_RS rates",
            "rates = [0.01, 0.005, 0.5]",
        )],
    );
    let (out_dir, out) = plan_text(&tmp, "loop.toml", &text, &["--dt", "0.01"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (_, sys) = read_bodies(&out_dir.join("systems.csv"));
    let (_, bodies) = read_bodies(&out_dir.join("bodies.csv"));
    let rs = |g: &Vec<(String, BodyRow)>| g.iter().find(|(n, _)| n == "RS").unwrap().1.clone();
    let (first, last) = (rs(&sys[0]), rs(sys.last().unwrap()));
    let t = last.t - first.t;
    assert!((t - 12.0).abs() < 1e-9, "four legs of 3 s");
    let (ex, ey) = (first.x + 0.01 * t, first.y + 0.005 * t);
    let com_err = (last.x - ex).hypot(last.y - ey);
    // The joints return to where they started; the base angle does not return to its
    // initial drift: the difference is the holonomy of the loop.
    let base = |g: &Vec<(String, BodyRow)>| g.iter().find(|(n, _)| n == "base").unwrap().1.clone();
    let (b0, b1) = (base(&bodies[0]), base(bodies.last().unwrap()));
    let drift = 0.5f64.to_radians() * t;
    let net = (b1.theta - b0.theta) - drift;
    // Joint angles are back: the links keep their angle relative to the base.
    let link =
        |g: &Vec<(String, BodyRow)>, n: &str| g.iter().find(|(m, _)| m == n).unwrap().1.theta;
    for n in ["A1", "A2", "A3", "B1", "B2", "B3"] {
        let rel0 = link(&bodies[0], n) - b0.theta;
        let rel1 = link(bodies.last().unwrap(), n) - b1.theta;
        assert!((rel0 - rel1).abs() < 1e-9, "{n} back to its start");
    }
    println!("closed loop: net base rotation beyond the drift {:.4} deg; COM off its drift by {com_err:.2e} m", net.to_degrees());
    assert!(com_err < 1e-12, "{com_err}");
    // With the initial spin the base angle also depends on the inertia along the loop;
    // the net rotation must be clearly nonzero (a holonomic system would give 0 at rest).
    assert!(net.abs() > 0.05f64.to_radians(), "net rotation {net}");
}

#[test]
fn a_closed_loop_from_rest_leaves_a_net_base_rotation() {
    // From rest the drift is zero, so any net rotation is the non-holonomic effect alone.
    let tmp = Scratch::new("closed-loop-rest");
    let steps = CLOSED_LOOP;
    let (out_dir, out) = plan_text(&tmp, "loop.toml", &variant(steps, &[]), &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (_, bodies) = read_bodies(&out_dir.join("bodies.csv"));
    let base = |g: &Vec<(String, BodyRow)>| g.iter().find(|(n, _)| n == "base").unwrap().1.clone();
    let (b0, b1) = (base(&bodies[0]), base(bodies.last().unwrap()));
    let net = b1.theta - b0.theta;
    println!(
        "closed loop from rest: net base rotation {:.4} deg",
        net.to_degrees()
    );
    assert!(net.abs() > 0.05f64.to_radians());
    assert!(
        b1.vx.abs() + b1.vy.abs() + b1.omega.abs() < 1e-12,
        "at rest again"
    );
}

/// Runs `float plan` on scenario text and expects exit code 2 with `needles` in stderr,
/// and no output folder.
fn expect_bad(name: &str, text: &str, needles: &[&str]) {
    let tmp = Scratch::new(name);
    let (out_dir, out) = plan_text(&tmp, "bad.toml", text, &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{name}: {err}");
    assert!(
        err.contains("bad.toml"),
        "{name}: the message names the file: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "{name}: expected {n:?} in: {err}");
    }
    assert!(!out_dir.exists(), "{name}: no output folder");
    let leftovers: Vec<_> = std::fs::read_dir(&tmp.0)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(
        leftovers.len(),
        1,
        "{name}: nothing but the scenario left: {leftovers:?}"
    );
}

#[test]
fn bad_scenarios_exit_2_naming_the_file_and_the_field_or_step() {
    let base = std::fs::read_to_string(repo().join("config/l_assembly.toml")).unwrap();
    let rep = |from: &str, to: &str| {
        assert!(base.contains(from), "fixture {from:?}");
        base.replacen(from, to, 1)
    };
    expect_bad("syntax", &rep("[granite]", "[granite"), &["line"]);
    expect_bad(
        "unknown-key",
        &rep("[granite]\n", "[granite]\ncolour = 1\n"),
        &["colour"],
    );
    expect_bad("missing", &rep("mass = 18.0", ""), &["mass"]);
    expect_bad(
        "negative-mass",
        &rep("mass = 18.0", "mass = -18.0"),
        &["robot.base.mass"],
    );
    expect_bad(
        "nan",
        &rep("mass = 18.0", "mass = nan"),
        &["robot.base.mass", "finite"],
    );
    expect_bad(
        "unknown-part",
        &rep("part = \"W2\"\narm", "part = \"W12\"\narm"),
        &["step[3] (PDK)", "W12"],
    );
    expect_bad(
        "unknown-slot",
        &rep("slot = \"L1\"", "slot = \"L9\""),
        &["step[7] (PDR)", "L9"],
    );
    // Impossible sequences, found while planning.
    let pdk = |arm: &str| {
        format!("[[step]]\ndo = \"PDK\"\npart = \"W1\"\narm = \"{arm}\"\nduration = 20.0\nms_rates = [0.0, 0.0, 0.0]\n")
    };
    expect_bad(
        "pick-twice",
        &variant(&(pdk("A") + &pdk("B")), &[]),
        &["step 1 (PDK)", "not on a table"],
    );
    expect_bad(
        "release-not-held",
        &rep(
            "part = \"W1\"\nslot = \"L1\"",
            "part = \"W3\"\nslot = \"L1\"",
        ),
        &["step 7 (PDR)", "does not hold"],
    );
    expect_bad(
        "out-of-reach",
        &rep(
            "a = { pose = [0.42, 0.10, 0.0] }",
            "a = { pose = [0.92, 0.10, 0.0] }",
        ),
        &["step 0 (S)", "out of reach"],
    );
    expect_bad(
        "pickup-without-dock",
        &variant("[[step]]\ndo = \"K\"\n", &[]),
        &["step 0 (K)", "docking"],
    );
    expect_bad(
        "off-the-granite",
        &variant(
            "[[step]]\ndo = \"wait\"\nduration = 100.0\n",
            &[(
                "[initial.material_table]\npose = [1.2, 1.4, 0.0]\nrates = [0.0, 0.0, 0.0]",
                "[initial.material_table]\npose = [1.2, 1.4, 0.0]\nrates = [0.05, 0.0, 0.0]",
            )],
        ),
        &["step 0 (wait)", "leaves the granite"],
    );
}

#[test]
fn an_infeasible_cubic_is_refused_or_stretched_as_the_scenario_says() {
    let base = std::fs::read_to_string(repo().join("config/l_assembly.toml")).unwrap();
    let short = base.replacen("duration = 20.0", "duration = 4.0", 1);
    expect_bad(
        "refuse",
        &short.replacen(
            "on_infeasible_thrust = \"stretch\"",
            "on_infeasible_thrust = \"refuse\"",
            1,
        ),
        &["step 1 (PDK)", "exceeds what the nozzles give", "lengthen"],
    );
    let tmp = Scratch::new("stretch");
    let (out_dir, out) = plan_text(&tmp, "s.toml", &short, &[]);
    let so = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(so.contains("stretched from 4.00 s"), "{so}");
    // The stretched propulsion keeps every nozzle within its maximum thrust.
    let (_, noz) = read_numeric(&out_dir.join("nozzles.csv"));
    let peak = noz
        .iter()
        .flat_map(|r| r[1..].iter().copied())
        .fold(0.0, f64::max);
    println!("stretched plan: peak nozzle thrust {peak:.4} N (max 1 N)");
    assert!(peak <= 1.0 + 1e-9 && peak > 0.5, "{peak}");
}
