//! `float up` end to end: the real process set (plant, psd, estimator, supervisor,
//! actuator) over real iceoryx2 services, each test in its own iceoryx2 domain, checked
//! from the run folder (the plant's ground truth, the estimator's record, the summary).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::OnceLock;

use float_tests::record_check::{check_derivatives, check_momentum, thrust_switches, ThrustHold};
use float_tests::{f, float, read_bodies, read_numeric, repo, summary, BodyRow, TestRig};

/// The default L assembly, run once for the tests of this file.
fn l_run() -> &'static (TestRig, PathBuf) {
    static RUN: OnceLock<(TestRig, PathBuf)> = OnceLock::new();
    RUN.get_or_init(|| {
        let rig = TestRig::new(
            env!("CARGO_TARGET_TMPDIR"),
            "l",
            "clock = \"lockstep\"\nseed = 7",
            None,
        );
        let dir = rig.up_ok("a");
        (rig, dir)
    })
}

#[test]
fn the_l_assembly_closes_the_loop_through_all_processes() {
    let (_, dir) = l_run();
    let s = summary(dir);
    assert_eq!(s["outcome"].as_str(), Some("done"));
    let (dp, da) = (
        f(&s, &["placement", "W1", "error_m"]),
        f(&s, &["placement", "W1", "error_deg"]),
    );
    println!("L on its AS slot: {:.2} mm, {:.3} deg", dp * 1e3, da);
    assert!(dp < 0.005 && da < 1.0);
    // The latch captured each docking: its centering offsets are the real docking errors.
    let ev = std::fs::read_to_string(dir.join("plant_events.csv")).unwrap();
    let captures: Vec<&str> = ev.lines().filter(|l| l.contains(",capture,")).collect();
    println!("captures:\n{}", captures.join("\n"));
    assert_eq!(
        captures.len(),
        3,
        "two pickup dockings and one release docking"
    );
    assert_meets_the_strategy(dir);
    let rtf = f(&s, &["real_time_factor"]);
    println!("lockstep real-time factor {rtf:.1}");
    assert!(rtf > 1.0);
}

/// What closed loop must achieve (the accuracy the README claims): every capture offset
/// the latch absorbed under half its tolerance (none zero: a latch that snaps without an
/// offset would hide the closed loop's error), and each table's final rates within 5 % of
/// the strategy or 0.2 mm/s and 0.02 deg/s, whichever is larger (below the rates the
/// strategy asks: tables left at rest fail).
fn assert_meets_the_strategy(dir: &std::path::Path) {
    let tol = float_shared::rig::PlantConfig::default().latch_tolerance;
    let mut captures = 0;
    float_shared::records::PLANT_EVENTS
        .for_each(dir, |e, _| {
            if e.event == "capture" {
                let off = e.offset_m.expect("a capture's offset");
                println!("capture at {:.2} s: {:.2} mm", e.t, off * 1e3);
                assert!(
                    off > 0.0 && off < tol / 2.0,
                    "capture offset {off} m, half the tolerance {} m",
                    tol / 2.0
                );
                captures += 1;
            }
            Ok(())
        })
        .unwrap();
    assert!(captures > 0, "no docking captured");
    let s = summary(dir);
    // Just after the table's last pickup or release (no drag or tilt here: the same at
    // the end of the run, checked too).
    let rates = s["delivered_rates"].as_table().expect("delivered_rates");
    assert_eq!(
        rates.keys().collect::<Vec<_>>(),
        s["final_rates"]
            .as_table()
            .unwrap()
            .keys()
            .collect::<Vec<_>>()
    );
    assert!(!rates.is_empty());
    for (sys, r) in rates {
        let r = r.as_table().unwrap();
        let want: Vec<f64> = r["want"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_float().unwrap())
            .collect();
        let (ev, ew) = (
            r["error_mps"].as_float().unwrap(),
            r["error_degps"].as_float().unwrap(),
        );
        let tv = (0.05 * want[0].hypot(want[1])).max(2e-4);
        let tw = (0.05 * want[2].abs()).max(0.02);
        println!(
            "{sys} rates when let go off the strategy by {:.3} mm/s, {:.4} deg/s (bounds {:.2}, {:.3})",
            ev * 1e3,
            ew,
            tv * 1e3,
            tw
        );
        assert!(ev <= tv && ew <= tw, "{sys}: {ev} m/s, {ew} deg/s");
        let end = f(&s, &["final_rates", sys, "error_mps"]);
        assert!(
            (end - ev).abs() < 1e-9,
            "{sys}: {end} at the end, {ev} when let go"
        );
    }
}

/// One of the shipped scenarios of `config/scenarios/`, closed loop with the default
/// rig's noise, lockstep: its rig (the folder goes when the test is over) and run folder.
fn scenario_run(name: &str) -> (TestRig, PathBuf) {
    let text =
        std::fs::read_to_string(repo().join(format!("config/scenarios/{name}.toml"))).unwrap();
    let rig = TestRig::new(
        env!("CARGO_TARGET_TMPDIR"),
        name,
        "clock = \"lockstep\"\nseed = 3",
        Some(&text),
    );
    let dir = rig.up_ok("a");
    assert_eq!(summary(&dir)["outcome"].as_str(), Some("done"));
    (rig, dir)
}

#[test]
fn three_parts_and_two_joins_meet_the_strategy() {
    assert_meets_the_strategy(&scenario_run("u_shape").1);
}

#[test]
fn an_off_centre_heavy_table_meets_the_strategy() {
    assert_meets_the_strategy(&scenario_run("heavy_table").1);
}

#[test]
fn a_single_pick_and_place_meets_the_strategy() {
    assert_meets_the_strategy(&scenario_run("pick_and_place").1);
}

#[test]
fn rotated_and_drifting_tables_meet_the_strategy() {
    assert_meets_the_strategy(&scenario_run("drifting_tables").1);
}

#[test]
fn the_plants_ground_truth_obeys_the_record_checks_of_a_plan() {
    let (_, dir) = l_run();
    // Momentum: the run's thrust rows are each tick's mean force, held over the tick, at
    // the thrusters' points at the tick's start.
    let r = check_momentum(dir, ThrustHold::Constant, &[]);
    println!("{r}");
    assert!(r.free_steps > 1000 && r.pushed_steps > 1000);
    assert!(r.largest_impulse > 1e-3, "the propulsions push");
    // The plant keeps momentum exact between impulses (its momentum form): free steps at
    // rounding, seen here ~1e-15. Under thrust the linear impulse is exact (the mean force
    // times the tick); the moment is taken at the points of the tick's start while the
    // base moves and turns during the tick, an O(h v) error, seen here ~1e-6 of the
    // largest angular momentum per propulsion. A missing or wrong impulse (a sign, a
    // thrust tick off by one, a point of action misplaced by a centimetre) is 1e-3 or more.
    assert!(r.free_p < 1e-11 && r.free_l < 1e-11, "free motion: {r}");
    assert!(r.pushed_p < 1e-11, "linear impulse: {r}");
    assert!(r.burst_l < 1e-4, "angular impulse: {r}");
    // Velocities: the fourth-order differences of the poses, away from where an
    // acceleration jumps: the latch's events and every tick in which the thrust switches
    // (the valves' pulses make the acceleration jump within the tick). The bodies the
    // servos move (the robot's, and the parts it holds at some time) are not checked at
    // the tick's spacing: the servos track a staircase of per-tick set points, so their
    // motion between ticks is not smooth enough for a difference of five ticks (seen here:
    // errors of 1e-3 to 2e-2 in most ticks); the plant's own tests check them at the
    // physics rate. A docked table is one of them: the supervisor damps the docking's
    // swing through the docked arm's set points, so from the capture to the pickup or
    // release it moves by the servos' staircase too.
    let h = 0.01;
    let mut marks: Vec<(f64, f64)> = thrust_switches(dir).iter().map(|t| (*t, t + h)).collect();
    let mut captured = None;
    let mut held = vec!["base".to_string()];
    held.extend(
        ["A", "B"]
            .iter()
            .flat_map(|a| (1..=3).map(move |i| format!("{a}{i}"))),
    );
    float_shared::records::PLANT_EVENTS
        .for_each(dir, |e, _| {
            marks.push((e.t, e.t + h));
            if let ("pickup", Some(part)) = (e.event.as_str(), e.part.clone()) {
                held.push(part);
            }
            match e.event.as_str() {
                "capture" => captured = Some(e.t),
                "pickup" | "release" => {
                    if let Some(t0) = captured.take() {
                        marks.push((t0, e.t + h));
                    }
                }
                _ => {}
            }
            Ok(())
        })
        .unwrap();
    let d = check_derivatives(dir, &marks, |name| held.iter().any(|h| h == name));
    println!("{d}");
    // Seen here: 27 552 of the L's body samples (the docked spans, a quarter of the run,
    // are left out for every body).
    assert!(d.checked > 20_000);
    // Seen here: at most 6e-7 (a table just after a release); a wrong velocity (the
    // frame's instead of the centre of mass's, a sign) is 1e-4 or more.
    assert!(d.worst < 1e-5, "{d}");
}

#[test]
fn estimates_track_the_ground_truth() {
    let (_, dir) = l_run();
    let (_, est) = read_numeric(&dir.join("estimates.csv"));
    let (_, truth) = read_bodies(&dir.join("systems.csv"));
    let truth: BTreeMap<u64, Vec<(String, BodyRow)>> = truth
        .into_iter()
        .map(|g| ((g[0].1.t * 1e6).round() as u64, g))
        .collect();
    // Settling after each event (the rates jump) is excluded: 1.5 s (150 ticks) from the
    // tick of the event on (by tick: the times of an event and a tick differ by rounding).
    let ev = std::fs::read_to_string(dir.join("plant_events.csv")).unwrap();
    let jumps: Vec<f64> = ev
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(1)?.parse().ok())
        .collect();
    let mut worst = [[0.0f64; 6]; 3];
    let mut sq = [[0.0f64; 6]; 3];
    let mut n = 0.0;
    for r in &est {
        let (t, tick) = (r[0], r[1]);
        if t < 1.0 || jumps.iter().any(|j| tick >= *j && tick < j + 150.0) {
            continue;
        }
        let Some(g) = truth.get(&((t * 1e6).round() as u64)) else {
            continue;
        };
        n += 1.0;
        for (i, sys) in ["RS", "MS", "AS"].iter().enumerate() {
            let b = g.iter().find(|(m, _)| m == sys).unwrap().1.clone();
            let tv = [b.x, b.y, b.theta, b.vx, b.vy, b.omega];
            for k in 0..6 {
                let mut e = r[3 + 9 * i + k] - tv[k];
                if k == 2 || k == 5 {
                    e = e.to_degrees();
                }
                worst[i][k] = worst[i][k].max(e.abs());
                sq[i][k] += e * e;
            }
        }
    }
    assert!(n > 5000.0, "{n} samples");
    let names = [
        "x mm",
        "y mm",
        "theta deg",
        "vx mm/s",
        "vy mm/s",
        "omega deg/s",
    ];
    for (i, sys) in ["RS", "MS", "AS"].iter().enumerate() {
        let line: Vec<String> = (0..6)
            .map(|k| {
                let s = if k == 2 || k == 5 { 1.0 } else { 1e3 };
                format!(
                    "{} rms {:.3} max {:.3}",
                    names[k],
                    (sq[i][k] / n).sqrt() * s,
                    worst[i][k] * s
                )
            })
            .collect();
        println!("{sys}: {}", line.join("; "));
        assert!(worst[i][0] < 0.003 && worst[i][1] < 0.003, "{sys} position");
        assert!(worst[i][2] < 0.5, "{sys} angle");
        assert!(worst[i][3] < 0.01 && worst[i][4] < 0.01, "{sys} velocity");
        assert!(worst[i][5] < 1.0, "{sys} angular rate");
    }
}

#[test]
fn lockstep_runs_are_identical_and_replay_gives_the_same_decisions() {
    let (rig, a) = l_run();
    let (b, out) = rig.up("b");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for file in ["boundary.bin", "bodies.csv", "events.csv", "estimates.csv"] {
        let (x, y) = (
            std::fs::read(a.join(file)).unwrap(),
            std::fs::read(b.join(file)).unwrap(),
        );
        assert!(x == y, "{file} differs between two lockstep runs");
        assert!(!x.is_empty());
    }
    // Replay the recorded boundary log into a fresh pipeline whose `[plant]` differs in
    // emulator-only settings (servo gains, latch, drag, tilt, the dead-man, and the PSD
    // noise injected, which the acquisition once read as its own): the same controller
    // inputs must give the same commands, so nothing of the control path reads `[plant]`.
    let replay = TestRig::new(
        env!("CARGO_TARGET_TMPDIR"),
        "replay",
        &format!(
            "[boundary]\nsource = \"replay\"\nlog = {:?}\n\
             [plant]\ndrag = 0.05\ntilt_deg = [0.1, -0.2]\nlatch_tolerance = 0.01\n\
             latch_angle_deg = 6.0\ncommand_timeout_periods = 5\n\
             [plant.servo]\nkp = 7.0\n[plant.psd]\nnoise = 0.004\n",
            a.join("boundary.bin").display().to_string()
        ),
        None,
    );
    let (c, out) = replay.up("c");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rs: toml::Table = std::fs::read_to_string(c.join("replay_summary.toml"))
        .unwrap()
        .parse()
        .unwrap();
    println!("replay: {rs:?}");
    assert!(f(&rs, &["ticks"]) > 5000.0);
    assert_eq!(f(&rs, &["valves_mismatch"]), 0.0);
    assert_eq!(f(&rs, &["servos_mismatch"]), 0.0);
    assert_eq!(
        std::fs::read(a.join("events.csv")).unwrap(),
        std::fs::read(c.join("events.csv")).unwrap(),
        "the supervisor decides the same on the replayed data"
    );
}

#[test]
fn a_realtime_run_completes_with_its_timing_figures() {
    let base = std::fs::read_to_string(repo().join("config/l_assembly.toml")).unwrap();
    let cut = base.find("[[step]]").unwrap();
    let scenario = base[..cut].to_string()
        + "[[step]]\ndo = \"S\"\nduration = 2.0\na = { pose = [0.42, 0.10, 0.0] }\n\n[[step]]\ndo = \"wait\"\nduration = 1.0\n";
    let rig = TestRig::new(
        env!("CARGO_TARGET_TMPDIR"),
        "rt",
        "clock = \"realtime\"",
        Some(&scenario),
    );
    let dir = rig.up_ok("a");
    let s = summary(&dir);
    let (wall, sim, rtf) = (
        f(&s, &["wall_s"]),
        f(&s, &["sim_s"]),
        f(&s, &["real_time_factor"]),
    );
    println!("realtime: {sim:.2} s simulated in {wall:.2} s wall (factor {rtf:.2})");
    for p in ["plant", "psd", "estimator", "supervisor", "actuator"] {
        println!(
            "  {p}: cycles {}, missed deadlines {}, last compute {} ns",
            f(&s, &["processes", p, "cycles"]),
            f(&s, &["processes", p, "missed_deadlines"]),
            f(&s, &["processes", p, "last_compute_ns"])
        );
        assert!(f(&s, &["processes", p, "cycles"]) > 100.0, "{p} ran");
    }
    // Real time: the simulated time cannot run ahead of the wall clock.
    assert!(sim >= 2.9 && rtf <= 1.05, "sim {sim} s, factor {rtf}");
}

#[test]
fn float_up_check_validates_without_starting_anything() {
    let rig = TestRig::new(env!("CARGO_TARGET_TMPDIR"), "check", "", None);
    let out = float(&["up", "--check", rig.rig.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bad = rig.dir.join("bad.toml");
    std::fs::write(&bad, "control_rate_hz = 300.0\n[plant]\nfriction = 1\n").unwrap();
    let out = float(&["up", "--check", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("friction"));
    std::fs::write(&bad, "control_rate_hz = 300.0\n").unwrap();
    let out = float(&["up", "--check", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("physics_rate_hz"));
    // A priority inversion along the chain: the estimator below the psd that feeds it.
    let text = std::fs::read_to_string(&rig.rig).unwrap();
    let inverted = text.replace(
        "\n[psd]\n",
        "\n[timing]\nfifo_priority = 10\npriorities = { estimator = 5 }\n[psd]\n",
    );
    assert_ne!(inverted, text);
    std::fs::write(&bad, inverted).unwrap();
    let out = float(&["up", "--check", bad.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("priority inversion, the estimator (5) is below the psd (10)"),
        "{err}"
    );
    rig.assert_clean();
}

#[test]
fn after_kill_9_of_float_up_its_children_die_and_the_next_start_is_clean() {
    let rig = TestRig::new(env!("CARGO_TARGET_TMPDIR"), "kill9", "", None);
    let out_dir = rig.dir.join("killed");
    let mut child = std::process::Command::new(float_tests::bin("float"))
        .args([
            "up",
            rig.rig.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
            "--quiet",
        ])
        .current_dir(repo())
        .spawn()
        .unwrap();
    // Let the process set come up and run a while, then kill float up with SIGKILL.
    let t = std::time::Instant::now();
    while !out_dir.join("bodies.csv").exists() && t.elapsed() < std::time::Duration::from_secs(30) {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    std::thread::sleep(std::time::Duration::from_millis(500));
    child.kill().unwrap();
    child.wait().unwrap();
    // Its children got SIGTERM from the kernel (PR_SET_PDEATHSIG) and stop by themselves.
    let t = std::time::Instant::now();
    let rig_path = rig.rig.to_string_lossy().into_owned();
    let alive = || -> Vec<String> {
        std::fs::read_dir("/proc")
            .unwrap()
            .flatten()
            .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok())
            .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
            .filter(|c| c.contains(&rig_path))
            .collect()
    };
    while !alive().is_empty() && t.elapsed() < std::time::Duration::from_secs(10) {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    println!(
        "children gone {:.2} s after kill -9 of float up",
        t.elapsed().as_secs_f64()
    );
    assert!(alive().is_empty(), "orphans: {:?}", alive());
    // The killed node of float up left stale resources: the next start removes them and runs.
    let (dir, out) = rig.up("again");
    let so = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}\n{so}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(summary(&dir)["outcome"].as_str(), Some("done"));
}

/// `[plant] truth = "physics"` through the whole process set: a large self motion of a
/// drifting, turning robot with stiff servos (the fast mode of link 3 about 6000 1/s at
/// the default 1 kHz physics), and no thrust from start to end. The physics-rate record
/// (`bodies_physics.csv`) has every physics step; the total momentum of every body, from
/// it, stays what it was to 1e-12 of its scale; at each tick it is the tick-rate truth;
/// `float export` writes it again byte for byte from `run.mcap`. (The base pose against
/// an independent integration of the momentum law, at the physics rate, is checked in
/// `plant/tests/momentum.rs`.)
#[test]
fn the_physics_rate_truth_keeps_momentum_exact_through_the_rig() {
    let l = std::fs::read_to_string(repo().join("config/l_assembly.toml")).unwrap();
    let mut sc = l[..l.find("[[step]]").unwrap()].replace(
        "rates = [0.0, 0.0, 0.0]          # X_RS rates",
        "rates = [0.002, -0.001, 1.0]",
    );
    assert!(
        sc.contains("rates = [0.002, -0.001, 1.0]"),
        "the robot drifts"
    );
    sc.push_str(
        "[[step]]\ndo = \"S\"\nduration = 3.0\na = { pose = [0.42, 0.10, 0.0] }\n\
         b = { pose = [0.30, -0.25, -60.0] }\n\n\
         [[step]]\ndo = \"S\"\nduration = 3.0\na = { pose = [0.25, 0.30, 80.0] }\n\
         b = { pose = [0.42, -0.10, 0.0] }\n\n\
         [[step]]\ndo = \"wait\"\nduration = 1.0\n",
    );
    let rig = TestRig::new(
        env!("CARGO_TARGET_TMPDIR"),
        "physics",
        "clock = \"lockstep\"\nseed = 1\n[plant]\ntruth = \"physics\"\n[plant.servo]\n\
         kp = 1000.0\nkd = 6.0\nmax_torque = 50.0\nmax_rate = 5.0",
        Some(&sc),
    );
    let dir = rig.up_ok("a");
    assert_eq!(summary(&dir)["outcome"].as_str(), Some("done"));
    let physics =
        float_shared::records::read_groups(&float_shared::records::BODIES_PHYSICS, &dir).unwrap();
    let ticks = float_shared::records::read_groups(&float_shared::records::BODIES, &dir).unwrap();
    // A group per physics step, 1 ms apart, over the whole run.
    assert!(physics.len() > 7000, "{} physics steps", physics.len());
    for w in physics.windows(2) {
        assert!(
            (w[1][0].t - w[0][0].t - 1e-3).abs() < 1e-9,
            "at {} s",
            w[0][0].t
        );
    }
    // The total momentum of every body and its scale (the sums of |m v| and
    // |m c x v| + |I omega|).
    let momentum = |g: &[BodyRow]| {
        let (mut p, mut l, mut sp, mut sl) = ([0.0; 2], 0.0, 0.0, 0.0);
        for b in g {
            p[0] += b.mass * b.vx;
            p[1] += b.mass * b.vy;
            let c = b.mass * (b.x * b.vy - b.y * b.vx);
            l += c + b.inertia * b.omega;
            sp += b.mass * b.vx.hypot(b.vy);
            sl += c.abs() + (b.inertia * b.omega).abs();
        }
        (p, l, sp, sl)
    };
    let (p0, l0, sp, sl) = momentum(&physics[0]);
    assert!(sp > 0.05 && sl > 0.01, "non-zero momentum: {sp} {sl}");
    let (mut dp, mut dl) = (0.0_f64, 0.0_f64);
    for g in &physics {
        let (p, l, _, _) = momentum(g);
        dp = dp.max((p[0] - p0[0]).hypot(p[1] - p0[1]) / sp);
        dl = dl.max((l - l0).abs() / sl);
    }
    // A large self motion: the base turns by degrees while the joints move.
    let base: Vec<f64> = physics
        .iter()
        .map(|g| g.iter().find(|b| b.name == "base").unwrap().theta)
        .collect();
    let turn = base.iter().cloned().fold(f64::MIN, f64::max)
        - base.iter().cloned().fold(f64::MAX, f64::min);
    println!(
        "{} physics steps: momentum drift {dp:.1e} linear, {dl:.1e} angular (relative); \
         base angle range {:.2} deg",
        physics.len(),
        turn.to_degrees()
    );
    assert!(turn.to_degrees() > 5.0, "the self motion turns the base");
    assert!(dp <= 1e-12 && dl <= 1e-12, "drift {dp} {dl}");
    // At each tick after the first, the tick-rate truth is the physics step ending there.
    let mut matched = 0;
    for g in ticks.iter().skip(1) {
        let k = physics.partition_point(|p| p[0].t < g[0].t - 1e-9);
        let p = &physics[k];
        assert!(
            (p[0].t - g[0].t).abs() < 1e-9,
            "a physics step ends at {} s",
            g[0].t
        );
        for (a, b) in g.iter().zip(p) {
            assert_eq!(
                (a.name.as_str(), a.x, a.y, a.theta, a.vx, a.vy, a.omega),
                (b.name.as_str(), b.x, b.y, b.theta, b.vx, b.vy, b.omega),
                "t = {} s",
                a.t
            );
        }
        matched += 1;
    }
    assert!(matched > 700);
    // The same bytes again from run.mcap.
    let export = rig.dir.join("export");
    let out = float(&[
        "export",
        dir.join("run.mcap").to_str().unwrap(),
        "--out",
        export.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        std::fs::read(dir.join("bodies_physics.csv")).unwrap(),
        std::fs::read(export.join("bodies_physics.csv")).unwrap()
    );
}
