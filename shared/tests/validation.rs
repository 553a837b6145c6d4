//! Every kind of invalid scenario is refused at load time, before anything starts, with
//! a message naming the file and the field (or the step). Each case is the default
//! scenario with one edit.

mod support;

use float_shared::scenario::Scenario;
use support::*;

const BASE_OUTLINE: &str = "outline = [[-0.46, -0.22], [0.02, -0.22], [0.02, 0.22], [-0.46, 0.22]]";
const MS_OUTLINE: &str = "outline = [[-0.30, -0.20], [0.30, -0.20], [0.30, 0.20], [-0.30, 0.20]]";
const BAR: &str = "outline = [[-0.06, -0.015], [0.06, -0.015], [0.06, 0.015], [-0.06, 0.015]]";

#[test]
fn the_default_scenario_is_valid() {
    let s = accepted(float_shared::scenario::DEFAULT_SCENARIO);
    assert_eq!(s.model.workpieces.len(), 8);
}

// ---------------------------------------------------------------- outlines

#[test]
fn a_zero_area_outline() {
    expect_refused(
        &edit(
            BASE_OUTLINE,
            "outline = [[-0.46, 0.0], [0.02, 0.0], [-0.2, 0.0], [-0.3, 0.0]]",
        ),
        &["x.toml: robot.base.outline: encloses 0 m^2; an outline must be a simple polygon of at least 0.01 m^2"],
    );
}

#[test]
fn a_self_intersecting_outline() {
    expect_refused(
        &edit(
            MS_OUTLINE,
            "outline = [[-0.30, -0.20], [0.30, 0.20], [0.30, -0.20], [-0.30, 0.20]]",
        ),
        &["x.toml: material_table.outline: "],
    );
    // A bow tie whose lobes are unequal has area, and still is not simple.
    expect_refused(
        &edit(
            MS_OUTLINE,
            "outline = [[-0.30, -0.20], [0.30, 0.20], [0.30, -0.40], [-0.30, 0.20]]",
        ),
        &["x.toml: material_table.outline: not a simple polygon: edge 0-1 meets edge 2-3"],
    );
}

#[test]
fn a_workpiece_smaller_than_a_gripper_grasps() {
    expect_refused(
        &edit(
            BAR,
            "outline = [[-0.006, -0.0015], [0.006, -0.0015], [0.006, 0.0015], [-0.006, 0.0015]]",
        ),
        &["x.toml: workpiece[0].outline: encloses 3.60e-5 m^2; an outline must be a simple polygon of at least 0.0001 m^2"],
    );
}

// ---------------------------------------------------------------- slots and parts

#[test]
fn two_slots_at_the_same_pose() {
    expect_refused(
        &edit(
            "{ name = \"S2\", pose = [-0.07, -0.11, -90.0] }",
            "{ name = \"S2\", pose = [-0.21, -0.11, 90.0] }",
        ),
        &["x.toml: material_table.slots[1].pose: slot \"S2\" is at the position of slot \"S1\" (material_table.slots[0]), closer than 0.001 m"],
    );
}

#[test]
fn parts_that_overlap_in_their_slots() {
    expect_refused(
        &edit(
            "{ name = \"S2\", pose = [-0.07, -0.11, -90.0] }",
            "{ name = \"S2\", pose = [-0.20, -0.11, -90.0] }",
        ),
        &["x.toml: initial.workpieces.W2: W2 in slot S2 overlaps W1 in slot S1 on MS"],
    );
}

#[test]
fn a_slot_off_its_table() {
    // The message names the slot and how far off it is, not "the robot leaves the granite".
    let e = expect_refused(
        &edit(
            "{ name = \"S8\", pose = [0.21, 0.11, 90.0] }",
            "{ name = \"S8\", pose = [1.11, 0.11, 90.0] }",
        ),
        &["x.toml: material_table.slots[7].pose: the slot [1.11, 0.11] is 0.810 m outside the table's outline"],
    );
    assert!(!e.contains("granite"), "{e}");
}

#[test]
fn a_grasp_point_off_its_part() {
    expect_refused(
        &edit("grasp = [-0.05, 0.0, 0.0]", "grasp = [0.5, 0.0, 0.0]"),
        &["x.toml: workpiece[0].grasp: the grasp point [0.5, 0] is 0.440 m outside the part's outline"],
    );
}

#[test]
fn a_feature_off_its_part() {
    expect_refused(
        &edit(
            "features = [{ name = \"corner\", pose = [-0.045, -0.015, -90.0] }]",
            "features = [{ name = \"corner\", pose = [-0.045, -0.215, -90.0] }]",
        ),
        &["x.toml: workpiece[0].features[0].pose: the feature point [-0.045, -0.215] is 0.200 m outside the part's outline"],
    );
}

// ---------------------------------------------------------------- the start

#[test]
fn the_robot_starting_on_top_of_a_table() {
    expect_refused(
        &edit(
            "pose = [0.6, 0.5, 90.0]          # F0 in F: facing +Y",
            "pose = [1.2, 1.4, 90.0]",
        ),
        &["x.toml: initial.robot.pose: the robot base starts on top of the material table (MS): their outlines overlap"],
    );
}

#[test]
fn the_tables_starting_on_top_of_each_other() {
    expect_refused(
        &edit(
            "[initial.assembly_table]\npose = [2.7, 1.2, 0.0]",
            "[initial.assembly_table]\npose = [1.6, 1.2, 30.0]",
        ),
        &["x.toml: initial.material_table.pose: the material table (MS) starts on top of the assembly table (AS)"],
    );
}

#[test]
fn a_unit_starting_off_the_granite() {
    expect_refused(
        &edit(
            "pose = [0.6, 0.5, 90.0]          # F0 in F: facing +Y",
            "pose = [0.6, 0.3, 90.0]",
        ),
        &["x.toml: initial.robot.pose: the robot base starts off the granite: its outline reaches [0.820, -0.160] in F, the granite is [0, 0] to [3.6, 2.4]"],
    );
}

#[test]
fn initial_joint_angles_outside_the_joint_limits() {
    expect_refused(
        &edit(
            "shoulder = [0.0, 0.12]\nzero_angle_deg = 0.0\n",
            "shoulder = [0.0, 0.12]\nzero_angle_deg = 0.0\njoint_limits_deg = [[-180.0, 180.0], [-90.0, 90.0], [-180.0, 180.0]]\n",
        ),
        &["x.toml: initial.robot.q_deg[1]: -100 deg is outside the limits [-90, 90] deg of joint 2 of arm A"],
    );
}

#[test]
fn a_waypoint_outside_the_joint_limits() {
    let steps = "[[step]]\ndo = \"S\"\nduration = 2.0\nvia_deg = [[50.0, -100.0, 50.0, -50.0, 100.0, -50.0], [50.0, -100.0, 50.0, -50.0, 100.0, -200.0]]\n";
    expect_refused(
        &with_steps(float_shared::scenario::DEFAULT_SCENARIO, steps),
        &["x.toml: step[0] (S).via_deg[1][5]: -200 deg is outside the limits [-180, 180] deg of joint 3 of arm B"],
    );
}

#[test]
fn a_speed_no_unit_has_on_the_granite() {
    expect_refused(
        &edit(
            "[initial.material_table]\npose = [1.2, 1.4, 0.0]\nrates = [0.0, 0.0, 0.0]",
            "[initial.material_table]\npose = [1.2, 1.4, 0.0]\nrates = [3.0, 4.0, 0.0]",
        ),
        &["x.toml: initial.material_table.rates: a speed of 5.00 m/s is more than the 1 m/s a unit may have on the granite"],
    );
}

#[test]
fn a_propulsion_target_off_the_granite() {
    let steps = "[[step]]\ndo = \"P\"\nto = [5.0, 1.0, 0.0]\nduration = 20.0\n";
    expect_refused(
        &with_steps(float_shared::scenario::DEFAULT_SCENARIO, steps),
        &["x.toml: step[0] (P).to: [5, 1] is off the granite"],
    );
}

// ---------------------------------------------------------------- mass and inertia

#[test]
fn an_absurd_mass_is_named_not_reported_as_leaving_the_granite() {
    let e = expect_refused(
        &edit("mass = 18.0", "mass = 1e20"),
        &["x.toml: robot.base.mass: must be within [1, 1000] kg, the range of an air-bearing unit (got 1e20)"],
    );
    assert!(!e.contains("granite"), "{e}");
    expect_refused(
        &edit("mass = 0.15", "mass = 1e-9"),
        &["x.toml: workpiece[0].mass: must be within [0.001, 100] kg, the range of a workpiece (got 1e-9)"],
    );
    // The style of the README's example stays.
    expect_refused(
        &edit("mass = 18.0", "mass = -18.0"),
        &["x.toml: robot.base.mass: must be finite and > 0 (got -18)"],
    );
}

#[test]
fn an_inertia_the_outline_and_mass_do_not_allow() {
    // The base: 18 kg in 0.48 x 0.44 m, 0.636 kg m^2 as a plate.
    expect_refused(
        &edit("inertia = 0.636", "inertia = 60.0"),
        &["x.toml: robot.base.inertia: must be within [0.0636, 1.91] kg m^2 for 18 kg in this outline: from 0.1 of it as a uniform plate (0.636) to all the mass at its farthest point from the centre of mass (got 60)"],
    );
    expect_refused(
        &edit("inertia = 0.000191", "inertia = 0.0000001"),
        &["x.toml: workpiece[0].inertia: must be within [1.91e-5, 0.000574] kg m^2 for 0.15 kg"],
    );
    expect_refused(
        &edit(
            "{ length = 0.24, com = [0.12, 0.0], mass = 1.0, inertia = 0.0048 }",
            "{ length = 0.24, com = [0.12, 0.0], mass = 1.0, inertia = 0.5 }",
        ),
        &["x.toml: robot.arm_a.links[0].inertia: must be within [0.000493, 0.0148] kg m^2 for 1 kg in a link 0.240 m long"],
    );
}

#[test]
fn a_centre_of_mass_outside_its_body() {
    expect_refused(
        &edit("com = [-0.22, 0.0]", "com = [0.5, 0.0]"),
        &["x.toml: robot.base.com: the centre of mass [0.5, 0] is 0.480 m outside the outline's convex hull"],
    );
}

// ---------------------------------------------------------------- names

#[test]
fn names_that_break_csv_files() {
    expect_refused(
        &edit("name = \"W1\"", "name = \"W,1\""),
        &["x.toml: workpiece[0].name: \"W,1\" is not a name (',' in it): use letters, digits, _ and - only"],
    );
    expect_refused(
        &edit("name = \"S3\"", "name = \"S\\\"3\""),
        &["x.toml: material_table.slots[2].name: \"S\\\"3\" is not a name ('\"' in it)"],
    );
    expect_refused(
        &edit("{ name = \"corner\",", "{ name = \"cor\\nner\","),
        &["x.toml: workpiece[0].features[0].name: \"cor\\nner\" is not a name ('\\n' in it)"],
    );
    expect_refused(
        &edit("name = \"l_assembly\"", "name = \"../../etc\""),
        &["x.toml: name: \"../../etc\" is not a name ('.' in it)"],
    );
}

#[test]
fn an_empty_name() {
    expect_refused(
        &edit("name = \"W3\"", "name = \"\""),
        &["x.toml: workpiece[2].name: a name cannot be empty"],
    );
}

#[test]
fn duplicate_and_reserved_names() {
    expect_refused(
        &edit("name = \"W2\"", "name = \"W1\""),
        &["x.toml: workpiece[1].name: duplicate workpiece \"W1\" (also workpiece[0])"],
    );
    expect_refused(
        &edit("{ name = \"S2\",", "{ name = \"S1\","),
        &["x.toml: material_table.slots[1].name: duplicate slot \"S1\" (also material_table.slots[0])"],
    );
    expect_refused(
        &edit("name = \"W4\"", "name = \"MS\""),
        &["x.toml: workpiece[3].name: \"MS\" names another body of the record (base, A1, A2, A3, B1, B2, B3, MS, AS, RS, granite)"],
    );
}

#[test]
fn a_long_name_is_echoed_cut() {
    let long = "W".repeat(5000);
    let e = expect_refused(
        &edit("name = \"W5\"", &format!("name = \"{long}\"")),
        &[
            "x.toml: workpiece[4].name: \"WWWW",
            "...\" (5000 characters) is longer than the 32 characters a name may have",
        ],
    );
    assert!(e.len() < 2000, "{e}");
}

// ---------------------------------------------------------------- bounds

#[test]
fn a_dwell_that_would_loop_for_hours() {
    expect_refused(
        &edit("dwell = 1.0", "dwell = 1e9"),
        &["x.toml: step[1] (PDK).dwell: must be within [0, 60] s: the dwell stands for the lift joint's stroke (got 1e9)"],
    );
}

#[test]
fn a_step_too_long() {
    expect_refused(
        &edit(
            "do = \"wait\"\nduration = 10.0",
            "do = \"wait\"\nduration = 1e6",
        ),
        &["x.toml: step[8] (wait).duration: must be within [0.001, 1800] s (got 1000000)"],
    );
    let steps = "[[step]]\ndo = \"S\"\nduration = 20.0\nvia_deg = [".to_string()
        + &vec!["[50.0, -100.0, 50.0, -50.0, 100.0, -50.0]"; 100].join(", ")
        + "]\n";
    expect_refused(
        &with_steps(float_shared::scenario::DEFAULT_SCENARIO, &steps),
        &["x.toml: step[0] (S).duration: 100 legs of 20 s last 2000 s, more than the 1800 s a step may take"],
    );
}

#[test]
fn a_scenario_longer_than_the_gas_lasts() {
    let text = with_steps(
        float_shared::scenario::DEFAULT_SCENARIO,
        &(default_steps().to_string() + &waits(4, 1800.0)),
    );
    expect_refused(
        &text,
        &["x.toml: step: the steps last 7295 s, more than the 7200 s of simulated time a scenario may take"],
    );
}

#[test]
fn too_many_integration_steps() {
    expect_refused(
        &edit("integration_step = 0.001", "integration_step = 0.00001"),
        &["x.toml: settings.integration_step: must be within [0.0001, 0.1] s: finer gains nothing"],
    );
    // 0.1 ms is allowed, for 1000 s of self motion and propulsion.
    let long_s = "[[step]]\ndo = \"S\"\nduration = 500.0\nvia_deg = [[50.0, -100.0, 50.0, -50.0, 100.0, -50.0], [50.0, -100.0, 50.0, -50.0, 100.0, -50.0]]\n\n";
    let text = with_steps(
        &edit("integration_step = 0.001", "integration_step = 0.0001"),
        &(long_s.to_string() + default_steps()),
    );
    expect_refused(
        &text,
        &["x.toml: settings.integration_step: the self motions and propulsions last 1082 s, 1.08e7 steps of 0.0001 s, more than the 1e7 integration steps a scenario may take"],
    );
}

#[test]
fn a_record_larger_than_a_disk_takes() {
    expect_refused(
        &edit("output_step = 0.02", "output_step = 0.0001"),
        &["x.toml: settings.output_step: a record of 95.0 s at 0.0001 s for 17 bodies would take about 3.3 GB, more than the 2.0 GB a record may; raise the output step"],
    );
    // What `float plan --dt` can check after planning.
    let s = accepted(float_shared::scenario::DEFAULT_SCENARIO);
    assert!(s.check_record(95.0, 0.001).is_ok());
    assert!(s.check_record(95.0, 0.0001).unwrap_err().contains("3.3 GB"));
    assert!(s.check_record(95.0, 0.0).is_err());
}

#[test]
fn a_granite_larger_than_granite_comes() {
    expect_refused(
        &edit("max = [3.6, 2.4]", "max = [25.0, 2.4]"),
        &["x.toml: granite: its sides are 25 x 2.4 m; a granite table is at most 20 m on a side"],
    );
}

#[test]
fn a_nozzle_no_air_bearing_unit_carries() {
    expect_refused(
        &edit("max_thrust = 1.0 ", "max_thrust = 1e6 "),
        &["x.toml: robot.thruster_1.max_thrust: must be within [0.001, 100] N, the range of a cold-gas nozzle (got 1000000)"],
    );
}

#[test]
fn bulbs_the_psd_cannot_tell_apart() {
    expect_refused(
        &edit(
            "bulbs = [[-0.25, 0.15], [0.25, -0.15]]",
            "bulbs = [[-0.25, 0.15], [-0.25, 0.15]]",
        ),
        &["x.toml: material_table.bulbs: the two bulbs must be at least 0.01 m apart"],
    );
}

#[test]
fn coordinates_and_angles_out_of_range() {
    expect_refused(
        &edit("shoulder = [0.0, 0.12]", "shoulder = [1e300, 0.12]"),
        &["x.toml: robot.arm_a.shoulder: coordinates must be within +-100 m (got 1e300)"],
    );
    expect_refused(
        &edit(
            "{ name = \"S1\", pose = [-0.21, -0.11, 90.0] }",
            "{ name = \"S1\", pose = [-0.21, -0.11, 1e9] }",
        ),
        &["x.toml: material_table.slots[0].pose: the angle must be within +-360 deg (got 1e9)"],
    );
}

#[test]
fn counts_over_their_bounds() {
    let vs: Vec<String> = (0..65)
        .map(|k| {
            let a = k as f64 / 65.0 * std::f64::consts::TAU;
            format!("[{:?}, {:?}]", -0.22 + 0.2 * a.cos(), 0.2 * a.sin())
        })
        .collect();
    expect_refused(
        &edit(BASE_OUTLINE, &format!("outline = [{}]", vs.join(", "))),
        &["x.toml: robot.base.outline: at most 64 vertices (got 65)"],
    );
    let via = vec!["[50.0, -100.0, 50.0, -50.0, 100.0, -50.0]"; 101].join(", ");
    expect_refused(
        &with_steps(
            float_shared::scenario::DEFAULT_SCENARIO,
            &format!("[[step]]\ndo = \"S\"\nduration = 1.0\nvia_deg = [{via}]\n"),
        ),
        &["x.toml: step[0] (S).via_deg: at most 100 waypoints (got 101)"],
    );
    expect_refused(
        &with_steps(float_shared::scenario::DEFAULT_SCENARIO, &waits(2001, 1.0)),
        &["x.toml: step: at most 2000 steps (got 2001)"],
    );
    let feats = (0..17)
        .map(|k| format!("{{ name = \"f{k}\", pose = [0.0, 0.0, 0.0] }}"))
        .collect::<Vec<_>>()
        .join(", ");
    expect_refused(
        &edit(
            "features = [{ name = \"end\", pose = [-0.06, 0.0, 0.0] }]",
            &format!("features = [{feats}]"),
        ),
        &["x.toml: workpiece[1].features: at most 16 features (got 17)"],
    );
}

#[test]
fn too_many_workpieces() {
    let cut = float_shared::scenario::DEFAULT_SCENARIO
        .find("# ---------------------------------------------------------------- initial state")
        .unwrap();
    let mut text = float_shared::scenario::DEFAULT_SCENARIO.to_string();
    let extra: String = (9..=65)
        .map(|k| square_part(&format!("X{k}"), 0.012, 0.01, 4, 0))
        .collect();
    text.insert_str(cut, &extra);
    let e = expect_refused(
        &text,
        &["x.toml: workpiece: at most 64 workpieces (got 65)"],
    );
    // The ones beyond the bound are not checked one by one, but still have no slot.
    assert!(e.contains("has no initial slot"), "{e}");
}

// ---------------------------------------------------------------- messages

#[test]
fn a_huge_line_is_refused_unparsed_and_not_echoed() {
    let text = format!("name = \"{}\"\n", "x".repeat(50_000_000));
    let e = refused(&text);
    assert_eq!(
        e,
        "x.toml: the file is 50.0 MB, more than the 4 MiB a scenario may have"
    );
    // Read from a file, it is not read whole.
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("validation");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("huge.toml");
    std::fs::write(&p, &text[..8_000_000]).unwrap();
    let e = Scenario::from_file(&p).unwrap_err().to_string();
    assert!(
        e.ends_with("huge.toml: the file is 8.0 MB, more than the 4 MiB a scenario may have"),
        "{e}"
    );
}

#[test]
fn a_long_line_in_a_parse_error_is_cut_with_its_length() {
    let long = "x".repeat(1_000_000);
    let e = refused(&edit("mass = 18.0", &format!("mass = \"{long}\"")));
    println!("{e}");
    assert!(e.starts_with("x.toml: robot.base.mass: "), "{e}");
    assert!(e.len() < 1000, "{} characters:\n{e}", e.len());
    assert!(e.contains("(1000000 characters), expected f64"), "{e}");
    assert!(e.contains("(line of "), "{e}");
    // The window keeps the caret under the value.
    let lines: Vec<&str> = e.lines().collect();
    let src = lines
        .iter()
        .position(|l| l.contains("mass = \"xxx"))
        .unwrap();
    assert_eq!(
        lines[src].find("\"x").unwrap(),
        lines[src + 1].find('^').unwrap(),
        "{e}"
    );
}

#[test]
fn a_short_parse_error_is_unchanged() {
    let e = refused(&edit("[robot.base]\n", "[robot.base]\ncolour = 3\n"));
    assert!(e.contains("colour") && e.contains("x.toml"), "{e}");
    assert!(e.contains("| colour = 3"), "{e}");
}

#[test]
fn many_problems_are_listed_up_to_a_bound() {
    let slots: String = (0..200)
        .map(|k| format!("  {{ name = \"bad name {k}\", pose = [0.0, 0.0, 0.0] }},\n"))
        .collect();
    let e = refused(&edit(
        "slots = [\n  { name = \"L1\"",
        &format!("slots = [\n{slots}  {{ name = \"L1\""),
    ));
    let lines: Vec<&str> = e.lines().collect();
    assert_eq!(lines.len(), 101, "{e}");
    assert!(
        lines[100].contains("more problems (only the first 100 are shown)"),
        "{e}"
    );
}

#[test]
fn references_are_still_checked() {
    expect_refused(
        &edit("part = \"W1\"\narm", "part = \"W9\"\narm"),
        &["x.toml: step[1] (PDK).part: unknown workpiece \"W9\""],
    );
    expect_refused(
        &edit("W3 = \"MS:S3\"", "W3 = \"MS:S2\""),
        &["x.toml: initial.workpieces.W3: slot \"S2\" of MS is already taken by \"W2\""],
    );
    expect_refused(
        &edit("W3 = \"MS:S3\"", "W3 = \"XS:S3\""),
        &["x.toml: initial.workpieces.W3: \"XS:S3\" is not \"MS:slot\" or \"AS:slot\""],
    );
    expect_refused(
        &edit(
            "join = [\"W2.end\", \"W1.corner\"]",
            "join = [\"W2.end\", \"W1.edge\"]",
        ),
        &["x.toml: step[5] (S).join[1]: workpiece \"W1\" has no feature \"edge\""],
    );
}
