//! A scenario at each bound of `float_shared::scenario::limits` is accepted, and the
//! cheap ones plan; one past a bound is refused (see `validation.rs`). Lists far past
//! their bounds are refused or checked in linear time (only correctness is asserted;
//! the times are printed).

mod support;

use std::time::Instant;

use float_shared::plan;
use float_shared::scenario::limits::*;
use float_shared::scenario::{Scenario, DEFAULT_SCENARIO};
use support::*;

fn plans(s: &Scenario) -> plan::Plan {
    let t = Instant::now();
    let p = plan::run(s, &mut |_| {}).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "planned {:.1} s of simulated time in {:.2} s",
        p.t_end,
        t.elapsed().as_secs_f64()
    );
    p
}

/// The default scenario with every count at its bound: 64 workpieces (56 small squares
/// of 64 vertices in the middle of the material table, one with 16 features and a name
/// of 32 characters), 256 slots on each table.
fn every_count_at_its_bound() -> String {
    let mut text = DEFAULT_SCENARIO.to_string();
    // The extra parts and their slots: two rows of 28 between the bars.
    let mut ms_slots = String::new();
    let mut parts = String::new();
    let mut initial = String::new();
    let long_name = format!("X{}", "y".repeat(MAX_NAME_LEN - 1));
    for k in 0..(MAX_WORKPIECES - 8) {
        let (row, col) = (k / 28, k % 28);
        let (x, y) = (
            -0.27 + 0.02 * col as f64,
            if row == 0 { -0.02 } else { 0.02 },
        );
        let name = if k == 0 {
            long_name.clone()
        } else {
            format!("X{k}")
        };
        ms_slots += &format!("  {{ name = \"P{k}\", pose = [{x:.3}, {y:.3}, 0.0] }},\n");
        parts += &square_part(
            &name,
            0.012,
            0.01,
            MAX_VERTICES,
            if k == 0 { MAX_FEATURES } else { 0 },
        );
        initial += &format!("{name} = \"MS:P{k}\"\n");
    }
    // Empty slots up to the bound, 3 mm apart along the +Y edge of each table.
    let used_ms = 8 + MAX_WORKPIECES - 8;
    for k in 0..(MAX_SLOTS - used_ms) {
        let (row, col) = (k / 180, k % 180);
        let (x, y) = (-0.27 + 0.003 * col as f64, 0.185 + 0.005 * row as f64);
        ms_slots += &format!("  {{ name = \"E{k}\", pose = [{x:.3}, {y:.3}, 0.0] }},\n");
    }
    let mut as_slots = String::new();
    for k in 0..(MAX_SLOTS - 2) {
        let (row, col) = (k / 120, k % 120);
        let (x, y) = (-0.24 + 0.004 * col as f64, 0.2 + 0.01 * row as f64);
        as_slots += &format!("  {{ name = \"E{k}\", pose = [{x:.3}, {y:.3}, 0.0] }},\n");
    }
    let at = |t: &str, s: &str| t.find(s).unwrap_or_else(|| panic!("{s:?}")) + s.len();
    let p = at(&text, "  { name = \"S8\", pose = [0.21, 0.11, 90.0] },\n");
    text.insert_str(p, &ms_slots);
    let p = at(&text, "  { name = \"L2\", pose = [0.0, 0.15, -90.0] },\n");
    text.insert_str(p, &as_slots);
    let p = text
        .find("# ---------------------------------------------------------------- initial state")
        .unwrap();
    text.insert_str(p, &parts);
    let p = at(&text, "W8 = \"MS:S8\"\n");
    text.insert_str(p, &initial);
    text
}

#[test]
fn every_count_at_its_bound_is_accepted_and_plans() {
    let text = every_count_at_its_bound();
    let t = Instant::now();
    let s = accepted(&text);
    println!(
        "{} bytes validated in {:.3} s",
        text.len(),
        t.elapsed().as_secs_f64()
    );
    assert_eq!(s.model.workpieces.len(), MAX_WORKPIECES);
    assert_eq!(s.model.tables[0].slots.len(), MAX_SLOTS);
    assert_eq!(s.model.tables[1].slots.len(), MAX_SLOTS);
    let p = plans(&s);
    assert_eq!(p.nodes.len(), 3);
    // One more of anything is refused.
    refused(&text.replacen(
        "  { name = \"E0\", pose",
        "  { name = \"E-1\", pose = [0.0, 0.0, 0.0] },\n  { name = \"E0\", pose",
        1,
    ));
}

#[test]
fn the_most_steps_the_longest_steps_and_the_longest_time_plan() {
    // Everything at rest: one wait of the longest a step may take, then waits up to the
    // most steps and (within a second) the longest time.
    let rest = MAX_STEPS - 1;
    let d = ((MAX_SIMULATED_TIME - MAX_STEP_DURATION) / rest as f64 * 1000.0).floor() / 1000.0;
    let steps = waits(1, MAX_STEP_DURATION) + &waits(rest, d);
    let s = accepted(&with_steps(DEFAULT_SCENARIO, &steps));
    assert_eq!(s.steps.len(), MAX_STEPS);
    let p = plans(&s);
    assert!(p.t_end > MAX_SIMULATED_TIME - 1.0 && p.t_end <= MAX_SIMULATED_TIME);
    // The planner itself stops a run at the bound (a stretched propulsion could pass it).
    let mut s = s;
    s.steps
        .push(float_shared::scenario::Step::Wait { duration: 10.0 });
    let e = plan::run(&s, &mut |_| {}).unwrap_err().to_string();
    assert!(
        e.contains("the plan would run past 7200 s of simulated time"),
        "{e}"
    );
}

#[test]
fn the_longest_dwell_plans() {
    let s = accepted(&edit("dwell = 1.0", &format!("dwell = {MAX_DWELL:?}")));
    let p = plans(&s);
    let n = &p.nodes[0];
    assert!((n.nodes[2].0 - n.nodes[1].0 - MAX_DWELL).abs() < 1e-9);
}

#[test]
fn the_finest_integration_step_plans_and_its_budget_is_accepted() {
    let fine = format!("integration_step = {:?}", INTEGRATION_STEP[0]);
    let s = accepted(&edit("integration_step = 0.001", &fine));
    plans(&s);
    // At the budget: 1e7 steps of 0.1 ms, 1000 s of self motion and propulsion (82 s in the
    // default sequence). Not planned here: about 30 s in the dev profile.
    let leg = (MAX_INTEGRATION_STEPS * INTEGRATION_STEP[0] - 82.0) / 2.0;
    let q = "[50.0, -100.0, 50.0, -50.0, 100.0, -50.0]";
    let long_s = format!("[[step]]\ndo = \"S\"\nduration = {leg:?}\nvia_deg = [{q}, {q}]\n\n");
    accepted(&with_steps(
        &edit("integration_step = 0.001", &fine),
        &(long_s + default_steps()),
    ));
}

#[test]
fn the_most_waypoints_plan() {
    let q = |k: usize| {
        let a = 50.0 + 10.0 * (k % 2) as f64;
        format!("[{a:?}, -100.0, 50.0, -50.0, 100.0, -50.0]")
    };
    let via = (0..MAX_VIA).map(q).collect::<Vec<_>>().join(", ");
    let steps = format!("[[step]]\ndo = \"S\"\nduration = 0.05\nvia_deg = [{via}]\n");
    let s = accepted(&with_steps(DEFAULT_SCENARIO, &steps));
    let p = plans(&s);
    assert!((p.t_end - 0.05 * MAX_VIA as f64).abs() < 1e-9);
}

#[test]
fn the_longest_stretch_plans() {
    // A 4 s propulsion the nozzles cannot give, stretched, with the longest limit.
    let s = accepted(&edits(&[
        (
            "max_propulsion_duration = 600.0",
            &format!("max_propulsion_duration = {MAX_STEP_DURATION:?}"),
        ),
        ("duration = 20.0", "duration = 4.0"),
    ]));
    let p = plans(&s);
    assert!(p.nodes[0].duration.1 > 4.0);
}

#[test]
fn numbers_at_their_bounds_are_accepted() {
    let cases: Vec<(&str, String)> = vec![
        (
            "output_step = 0.02",
            // The record at its bound: 95 s at this step is just under 2 GB.
            "output_step = 0.000168".into(),
        ),
        (
            "max = [3.6, 2.4]",
            format!("max = [{MAX_GRANITE_SIDE:?}, {MAX_GRANITE_SIDE:?}]"),
        ),
        (
            "mass = 18.0                 # kg, base with tank, batteries, electronics\ninertia = 0.636",
            format!("mass = {:?}\ninertia = 35.33", UNIT_MASS[1]),
        ),
        (
            "mass = 18.0                 # kg, base with tank, batteries, electronics\ninertia = 0.636",
            format!("mass = {:?}\ninertia = 0.0353", UNIT_MASS[0]),
        ),
        ("mass = 0.15\ninertia = 0.000191", "mass = 0.001\ninertia = 0.00000128".into()),
        (
            "[initial.material_table]\npose = [1.2, 1.4, 0.0]\nrates = [0.0, 0.0, 0.0]",
            format!(
                "[initial.material_table]\npose = [1.2, 1.4, 0.0]\nrates = [{:?}, 0.0, {MAX_TURN_RATE_DEG:?}]",
                MAX_SPEED
            ),
        ),
        ("max_thrust = 1.0 ", format!("max_thrust = {:?} ", NOZZLE_THRUST[1])),
        ("dock_tolerance = 0.002", format!("dock_tolerance = {MAX_DOCK_TOLERANCE:?}")),
        ("pose = [0.6, 0.5, 90.0]", format!("pose = [0.6, 0.5, {MAX_ANGLE_DEG:?}]")),
    ];
    for (from, to) in &cases {
        accepted(&edit(from, to));
    }
    // A file of the largest size.
    let mut text = DEFAULT_SCENARIO.to_string();
    let line = format!("# {}\n", "x".repeat(998));
    while text.len() + line.len() <= MAX_TEXT_BYTES {
        text += &line;
    }
    text += &"#".repeat(MAX_TEXT_BYTES - text.len() - 1);
    text += "\n";
    assert_eq!(text.len(), MAX_TEXT_BYTES);
    accepted(&text);
    text.push('\n');
    assert!(refused(&text).contains("more than the 4 MiB"));
}

/// Times a refusal or an acceptance of `text`.
fn timed(what: &str, text: &str) -> Result<Scenario, String> {
    let t = Instant::now();
    let r = Scenario::from_str(text, "x.toml", "x").map_err(|e| e.to_string());
    println!(
        "{what}: {} bytes {} in {:.3} s",
        text.len(),
        if r.is_ok() { "accepted" } else { "refused" },
        t.elapsed().as_secs_f64()
    );
    r
}

#[test]
fn lists_far_past_their_bounds_are_refused_in_linear_time() {
    let n = 100_000;
    // 100 000 slots, every name different: the duplicate check was quadratic.
    let slots: String = (0..n)
        .map(|k| format!("{{name=\"s{k}\",pose=[0.0,0.0,0.0]}},"))
        .collect();
    let text = edit(
        "slots = [\n  { name = \"L1\"",
        &format!("slots = [{slots}\n  {{ name = \"L1\""),
    );
    let e = timed("100 000 slots", &text).unwrap_err();
    let t = Instant::now();
    let _ = toml::from_str::<toml::Table>(&text).unwrap();
    println!(
        "  of which parsing the TOML alone: {:.3} s",
        t.elapsed().as_secs_f64()
    );
    assert!(
        e.contains("x.toml: assembly_table.slots: at most 256 slots (got 100002)"),
        "{e}"
    );
    assert!(e.lines().count() <= MAX_PROBLEMS + 1);
    // The same within the bound, all at one position: each is refused against the first.
    let slots: String = (0..MAX_SLOTS - 2)
        .map(|k| format!("{{name=\"s{k}\",pose=[0.1,0.1,0.0]}},"))
        .collect();
    let text = edit(
        "slots = [\n  { name = \"L1\"",
        &format!("slots = [{slots}\n  {{ name = \"L1\""),
    );
    let e = timed("254 slots at one position", &text).unwrap_err();
    assert!(
        e.contains("assembly_table.slots[1].pose: slot \"s1\" is at the position of slot \"s0\""),
        "{e}"
    );
    // 100 000 initial places of unknown workpieces.
    let places: String = (0..n).map(|k| format!("Y{k} = \"MS:S1\"\n")).collect();
    let text = edit("W8 = \"MS:S8\"\n", &format!("W8 = \"MS:S8\"\n{places}"));
    let e = timed("100 000 initial places", &text).unwrap_err();
    assert!(e.contains("unknown workpiece"), "{e}");
    assert!(
        e.contains(&format!("and {} more problems", 2 * n - MAX_PROBLEMS)),
        "{e}"
    );
    // 100 000 steps.
    let steps: String = (0..n)
        .map(|_| "[[step]]\ndo=\"wait\"\nduration=1.0\n")
        .collect();
    let e = timed("100 000 steps", &with_steps(DEFAULT_SCENARIO, &steps)).unwrap_err();
    assert!(
        e.contains("x.toml: step: at most 2000 steps (got 100000)"),
        "{e}"
    );
    // 100 000 vertices of an outline.
    let vs: String = (0..n)
        .map(|k| {
            let a = k as f64 / n as f64 * std::f64::consts::TAU;
            format!("[{:.6},{:.6}],", 0.2 * a.cos(), 0.2 * a.sin())
        })
        .collect();
    let text = edit(
        "outline = [[-0.30, -0.20], [0.30, -0.20], [0.30, 0.20], [-0.30, 0.20]]",
        &format!("outline = [{vs}]"),
    );
    let e = timed("100 000 vertices", &text).unwrap_err();
    assert!(
        e.contains("x.toml: material_table.outline: at most 64 vertices (got 100000)"),
        "{e}"
    );
}

/// The costliest plans within the bounds, for the record (about a minute in the dev
/// profile): run with `cargo test -p float-shared --test bounds -- --ignored --nocapture`.
#[test]
#[ignore]
fn the_costliest_valid_plans_take_bounded_time() {
    // 64 parts, 1e7 integration steps of self motion at 0.1 ms, waits to 7200 s.
    let base = every_count_at_its_bound()
        .replacen("integration_step = 0.001", "integration_step = 0.0001", 1)
        .replacen("output_step = 0.02", "output_step = 0.1", 1);
    let leg = (MAX_INTEGRATION_STEPS * INTEGRATION_STEP[0] - 82.0) / 2.0;
    let q = "[50.0, -100.0, 50.0, -50.0, 100.0, -50.0]";
    let steps = format!("[[step]]\ndo = \"S\"\nduration = {leg:?}\nvia_deg = [[60.0, -90.0, 40.0, -50.0, 100.0, -50.0], {q}]\n\n")
        + &waits(3, MAX_STEP_DURATION)
        + &waits(1, MAX_SIMULATED_TIME - 1000.0 - 13.0 - 3.0 * MAX_STEP_DURATION - 1.0)
        + default_steps();
    let s = accepted(&with_steps(&base, &steps));
    plans(&s);
    // A propulsion stretched as far as the budget goes: weak nozzles, a far target.
    let weak = edits(&[
        ("max_thrust = 1.0 ", "max_thrust = 0.001 "),
        ("max_thrust = 1.0\n", "max_thrust = 0.001\n"),
        (
            "max_propulsion_duration = 600.0",
            &format!("max_propulsion_duration = {MAX_STEP_DURATION:?}"),
        ),
        ("integration_step = 0.001", "integration_step = 0.0001"),
    ]);
    let steps = "[[step]]\ndo = \"P\"\nto = [3.0, 2.0, 0.0]\nduration = 1.0\n";
    let s = accepted(&with_steps(&weak, steps));
    let t = Instant::now();
    let r = plan::run(&s, &mut |_| {});
    println!(
        "the stretched propulsion: {:?} in {:.2} s",
        r.as_ref().map(|p| p.t_end).map_err(|e| e.to_string()),
        t.elapsed().as_secs_f64()
    );
}

#[test]
fn the_record_estimate_is_not_below_the_record() {
    for (file, text) in [
        ("default", DEFAULT_SCENARIO.to_string()),
        ("every count at its bound", every_count_at_its_bound()),
    ] {
        let s = accepted(&text);
        let p = plans(&s);
        let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join("record-estimate")
            .join(file.replace(' ', "-"));
        std::fs::create_dir_all(&dir).unwrap();
        let dt = s.settings.output_step;
        float_shared::records::plan::write_plan(&p, &dir, dt).unwrap();
        let written: u64 = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().metadata().unwrap().len())
            .sum();
        let estimate = float_shared::scenario::record_bytes(
            s.model.workpieces.len(),
            s.steps.len(),
            p.t_end,
            dt,
        );
        println!("{file}: record {written} bytes, estimated {estimate:.0}");
        assert!(written as f64 <= estimate, "{file}: {written} > {estimate}");
    }
}
