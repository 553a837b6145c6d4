//! `float plan` end to end: the real binary on the L assembly, checked by physics laws
//! computed from its output files alone.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use float_tests::record_check::{check_derivatives, check_momentum, ThrustHold};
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
    // A propulsion's thrust starts with a jump at its start event.
    let events = read_events(&dir.join("events.csv"));
    let starts = propulsion_starts(&events);
    assert_eq!(starts.len(), 3, "two PDK and one PDR");
    let r = check_momentum(dir, ThrustHold::Linear, &starts);
    println!("{r}");
    assert!(
        r.scale_p > 0.01 && r.scale_l > 0.01,
        "the assembly moves: {} {}",
        r.scale_p,
        r.scale_l
    );
    assert_eq!(r.bursts, 3, "two PDK and one PDR");
    assert!(r.free_steps > 5000 && r.pushed_steps > 5000);
    assert!(r.largest_impulse > 1e-4, "the propulsions push");
    // Outside propulsion the planner's momentum is exact.
    assert!(r.free_p < 1e-9 && r.free_l < 1e-9);
    // Over each propulsion the change of momentum equals the thrust impulse: the
    // trapezoidal rule is exact for the linear force; the moment is a polynomial of
    // higher degree, integrated with an O(dt^2) error.
    assert!(r.burst_p < 1e-9, "linear impulse mismatch {}", r.burst_p);
    assert!(r.burst_l < 1e-6, "angular impulse mismatch {}", r.burst_l);
}

#[test]
fn every_velocity_is_the_derivative_of_its_pose() {
    let dir = default_run();
    let events = read_events(&dir.join("events.csv"));
    // Impulses and the ends of primitives (where accelerations jump) are excluded.
    let marks = event_marks(&events);
    let r = check_derivatives(dir, &marks, |_| false);
    println!("{r}");
    assert!(r.checked > 100_000);
    // Fourth-order differences at dt = 5 ms: truncation of order 1e-9 here; a wrong
    // velocity (a sign, a missing term) shows as 1e-4 or more.
    assert!(r.worst < 1e-7, "{}", r.worst);
}

/// The start times of the propulsions (where the thrust jumps) in `events.csv` rows.
fn propulsion_starts(events: &[std::collections::BTreeMap<String, String>]) -> Vec<f64> {
    events
        .iter()
        .filter(|e| e["event"] == "start" && e["primitive"].starts_with('P'))
        .map(|e| e["t"].parse().unwrap())
        .collect()
}

/// Every event's time as an interval to leave out of the derivative check (impulses and
/// the ends of primitives, where accelerations jump).
fn event_marks(events: &[std::collections::BTreeMap<String, String>]) -> Vec<(f64, f64)> {
    events
        .iter()
        .map(|e| e["t"].parse().unwrap())
        .map(|t| (t, t))
        .collect()
}

/// Checks that every PDK and PDR of `sc` ends (node 4 in `events.csv` of `dir`) at its
/// strategy rates, to 1e-6, and that those are not all zero; returns how many.
fn strategy_rates_met(dir: &Path, sc: &float_shared::scenario::Scenario, name: &str) -> usize {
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
            .unwrap_or_else(|| panic!("{name}: no node 4 for step {k}"));
        let got = ["vx", "vy", "omega"].map(|c| e[&format!("{col}_{c}")].parse::<f64>().unwrap());
        for i in 0..3 {
            assert!(
                (got[i] - want[i]).abs() < 1e-6,
                "{name} step {k}: {got:?} vs {want:?}"
            );
        }
        assert!(
            want.iter().any(|w| *w != 0.0),
            "{name}: the strategy's rates are not all zero"
        );
        checked += 1;
    }
    checked
}

#[test]
fn each_pdk_and_pdr_reaches_the_strategy_rates() {
    let dir = default_run();
    let sc = float_shared::scenario::Scenario::default_l_assembly().unwrap();
    let checked = strategy_rates_met(dir, &sc, "l_assembly");
    assert_eq!(checked, 3);
    // The table rates then stay: the last systems.csv row has the final strategy rates.
    let (_, sys) = read_bodies(&dir.join("systems.csv"));
    let last = sys.last().unwrap();
    let as_ = last.iter().find(|(n, _)| n == "AS").unwrap().1.clone();
    assert!((as_.vx - 0.003).abs() < 1e-6 && (as_.vy + 0.002).abs() < 1e-6);
}

/// Every scenario shipped in `config/scenarios/` planned by the real `float plan`, and
/// its record through the same checks as the default's: momentum exact outside
/// propulsion and changed by the thrust impulse inside, every velocity the derivative of
/// its pose, each PDK and PDR at its strategy rates.
#[test]
fn every_shipped_scenario_plans_and_passes_the_record_checks() {
    let mut names: Vec<PathBuf> = std::fs::read_dir(repo().join("config/scenarios"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    names.sort();
    assert!(names.len() >= 4, "{names:?}");
    for path in names {
        let name = path.file_stem().unwrap().to_str().unwrap().to_string();
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("plan-{name}"));
        let out = float(&[
            "plan",
            path.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
            "--dt",
            &DT.to_string(),
        ]);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let sc = float_shared::scenario::Scenario::from_file(&path).unwrap();
        let events = read_events(&dir.join("events.csv"));
        let starts = propulsion_starts(&events);
        let m = check_momentum(&dir, ThrustHold::Linear, &starts);
        assert!(m.bursts >= 2 && m.largest_impulse > 1e-4, "{name}: {m}");
        assert!(m.free_p < 1e-9 && m.free_l < 1e-9, "{name}: {m}");
        assert!(m.burst_p < 1e-9 && m.burst_l < 1e-6, "{name}: {m}");
        let marks = event_marks(&events);
        let d = check_derivatives(&dir, &marks, |_| false);
        assert!(d.checked > 10_000 && d.worst < 1e-7, "{name}: {d}");
        let strategy = strategy_rates_met(&dir, &sc, &name);
        println!(
            "{name}: {strategy} PDK/PDR at their rates; momentum outside propulsion {:.1e} \
             {:.1e}, impulse {:.1e} {:.1e}; derivatives {:.1e} over {} samples",
            m.free_p, m.free_l, m.burst_p, m.burst_l, d.worst, d.checked
        );
        assert!(strategy >= 2, "{name}");
    }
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
/// and no output folder; then `float up --check` on a rig naming the same scenario, which
/// must refuse it too (exit 2, the file named). Prints the README's table row: the kind
/// and each command's first line.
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
    let rig = tmp.join("rig.toml");
    std::fs::write(
        &rig,
        format!(
            "scenario = \"bad.toml\"\n[psd]\ncalibration = {:?}\n",
            repo()
                .join("config/psd_calibration.toml")
                .display()
                .to_string()
        ),
    )
    .unwrap();
    let check = float(&["up", "--check", rig.to_str().unwrap()]);
    let check_err = String::from_utf8_lossy(&check.stderr);
    assert_eq!(
        check.status.code(),
        Some(2),
        "{name}: float up --check agrees with float plan: {check_err}"
    );
    assert!(check_err.contains("bad.toml"), "{name}: {check_err}");
    let first = |e: &str| {
        e.lines()
            .next()
            .unwrap_or("")
            .replace(&tmp.0.display().to_string(), "")
            .replace("error: /", "")
    };
    println!(
        "| {name} | {} | {} |",
        first(&err).replace('|', "\\|"),
        first(&check_err).replace('|', "\\|")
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
    // The scenario's geometry and physics, checked before planning.
    let w1 = "outline = [[-0.06, -0.015], [0.06, -0.015], [0.06, 0.015], [-0.06, 0.015]]";
    expect_bad(
        "zero-area-outline",
        &rep(w1, "outline = [[-0.06, 0.0], [0.06, 0.0], [0.0, 0.0]]"),
        &["workpiece[0].outline", "0 m^2"],
    );
    expect_bad(
        "name-with-comma",
        &rep("name = \"W1\"", "name = \"W,1\""),
        &["workpiece[0].name", "','"],
    );
    expect_bad(
        "empty-name",
        &rep("name = \"W1\"", "name = \"\""),
        &["workpiece[0].name", "empty"],
    );
    expect_bad(
        "duplicate-part",
        &rep("name = \"W2\"", "name = \"W1\""),
        &["workpiece[1].name", "duplicate"],
    );
    expect_bad(
        "slots-at-one-pose",
        &rep(
            "{ name = \"S2\", pose = [-0.07, -0.11, -90.0] }",
            "{ name = \"S2\", pose = [-0.21, -0.11, 90.0] }",
        ),
        &["material_table.slots[1].pose", "S1"],
    );
    expect_bad(
        "slot-off-its-table",
        &rep(
            "{ name = \"L2\", pose = [0.0, 0.15, -90.0] }",
            "{ name = \"L2\", pose = [0.0, 0.9, -90.0] }",
        ),
        &["assembly_table.slots[1].pose", "outside the table"],
    );
    expect_bad(
        "absurd-mass",
        &rep("mass = 14.0", "mass = 1e20"),
        &["assembly_table.mass", "[1, 1000] kg"],
    );
    expect_bad(
        "inertia-off-its-outline",
        &rep("inertia = 0.583", "inertia = 583.0"),
        &["assembly_table.inertia", "must be within"],
    );
    expect_bad(
        "joint-outside-limits",
        &rep(
            "q_deg = [50.0, -100.0, 50.0, -50.0, 100.0, -50.0]",
            "q_deg = [50.0, -100.0, 200.0, -50.0, 100.0, -50.0]",
        ),
        &["initial.robot.q_deg[2]", "outside the limits"],
    );
    expect_bad(
        "robot-on-a-table",
        &rep("pose = [0.6, 0.5, 90.0]", "pose = [1.2, 1.4, 90.0]"),
        &["initial.robot.pose", "on top of"],
    );
    expect_bad(
        "unknown-step-kind",
        &variant("[[step]]\ndo = \"X\"\nduration = 1.0\n", &[]),
        &["step[0].do"],
    );
    expect_bad(
        "negative-duration",
        &rep("duration = 20.0", "duration = -20.0"),
        &["duration", "must be within"],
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
