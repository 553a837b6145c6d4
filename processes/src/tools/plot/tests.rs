//! Tests of `plot` on synthetic output folders (a plan's, and a closed-loop run's): the
//! files written, what the plots are drawn from (the outline instants, the 3-sigma band,
//! the valve on-times, the holds, the axis ranges, the title), and the errors naming the
//! file and the line.

use super::*;
use std::fmt::Write as _;

/// A fresh, empty folder under the system temp dir, removed on drop.
pub(super) struct TempDir(pub(super) PathBuf);

impl TempDir {
    pub(super) fn new(tag: &str) -> TempDir {
        static COUNT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("float-plot-{tag}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Writes a small synthetic output folder: a robot with one link drifting to a
/// material table, picking a workpiece and carrying it to an assembly table.
fn write_fixture(dir: &Path) {
    let mut bodies = String::from("t,body,mass,inertia,x,y,theta,vx,vy,omega\n");
    let mut systems = String::from("t,system,mass,inertia,x,y,theta,vx,vy,omega\n");
    let mut nozzles = String::from("t,n1,n2,n3,n4,n5,n6,n7,n8\n");
    let n = 400;
    let duration = 40.0;
    for k in 0..=n {
        let t = duration * k as f64 / n as f64;
        let s = t / duration;
        let (bx, by, bth) = (0.5 + 2.0 * s, 0.5 + 0.8 * s, 0.3 * s);
        let (mx, my, mth) = (1.2 - 0.1 * s, 1.5 + 0.05 * s, 0.2 * s);
        let (ax, ay, ath) = (2.8, 1.2 + 0.1 * s, -0.1 * s);
        let (lx, ly) = (bx + 0.2 * bth.cos(), by + 0.2 * bth.sin());
        let (wx, wy, wth) = if t < 20.0 {
            (mx, my, mth)
        } else {
            (ax - 0.1, ay, ath)
        };
        for (name, x, y, th) in [
            ("base", bx, by, bth),
            ("A1", lx, ly, bth + 0.5),
            ("MS", mx, my, mth),
            ("AS", ax, ay, ath),
            ("W1", wx, wy, wth),
        ] {
            writeln!(bodies, "{t},{name},1,0.1,{x},{y},{th},0.05,0.02,0.01").unwrap();
        }
        for (name, x, y, v) in [
            ("RS", bx + 0.05, by, 0.05),
            ("MS", mx, my, -0.0025),
            ("AS", ax, ay, 0.0025),
        ] {
            writeln!(systems, "{t},{name},20,0.6,{x},{y},0,{v},{},{}", v / 2.0, v).unwrap();
        }
        let on = if (t as usize / 3) & 1 == 0 { 1.0 } else { 0.0 };
        writeln!(nozzles, "{t},{on},0,{},0,0,{on},0,0.5", 1.0 - on).unwrap();
    }
    let shapes = "body,vertex,x,y\n\
        granite,0,0,0\ngranite,1,3.6,0\ngranite,2,3.6,2.4\ngranite,3,0,2.4\n\
        base,0,-0.24,-0.22\nbase,1,0.24,-0.22\nbase,2,0.24,0.22\nbase,3,-0.24,0.22\n\
        A1,0,-0.12,-0.02\nA1,1,0.12,-0.02\nA1,2,0.12,0.02\nA1,3,-0.12,0.02\n\
        MS,0,-0.3,-0.2\nMS,1,0.3,-0.2\nMS,2,0.3,0.2\nMS,3,-0.3,0.2\n\
        AS,0,-0.25,-0.25\nAS,1,0.25,-0.25\nAS,2,0.25,0.25\nAS,3,-0.25,0.25\n\
        W1,0,-0.06,-0.015\nW1,1,0.06,-0.015\nW1,2,0.06,0.015\nW1,3,-0.06,0.015\n";
    let z = "0,0,0,0,0,0,0,0,0";
    let events = format!(
        "t,step,primitive,event,node,rs_vx,rs_vy,rs_omega,ms_vx,ms_vy,ms_omega,as_vx,as_vy,as_omega\n\
         0,0,S,start,,{z}\n4,0,S,end,,{z}\n\
         4,1,PDK,start,,{z}\n18,1,PDK,dock-,1,{z}\n18,1,PDK,dock+,1,{z}\n\
         20,1,PDK,pickup+,1,{z}\n22,1,PDK,end,,{z}\n\
         22,2,PDR,start,,{z}\n36,2,PDR,release+,2,{z}\n38,2,PDR,end,,{z}\n\
         38,3,wait,start,,{z}\n40,3,wait,end,,{z}\n"
    );
    std::fs::write(dir.join("bodies.csv"), bodies).unwrap();
    std::fs::write(dir.join("systems.csv"), systems).unwrap();
    std::fs::write(dir.join("nozzles.csv"), nozzles).unwrap();
    std::fs::write(dir.join("shapes.csv"), shapes).unwrap();
    std::fs::write(dir.join("events.csv"), events).unwrap();
}

/// The full thrust of thruster 1 and 2's nozzles in the run fixture (N).
const FULL_THRUST: [f64; 2] = [1.0, 2.0];

/// Turns the fixture into a closed-loop run's folder: `estimates.csv` (the truth plus
/// known errors, RS invalid over 30..31 s), `actuation.csv` (valve-seconds from the
/// nozzle thrusts and `FULL_THRUST`, safe and late over 10..12 s), `plant_events.csv`
/// (captures at 18 s and 36 s, a pickup at 20 s, a release at 36 s), a supervisor's hold
/// from 25 s to 26 s in `events.csv`, and `summary.toml` naming the scenario.
fn write_run_fixture(dir: &Path) {
    write_fixture(dir);
    let systems = std::fs::read_to_string(dir.join("systems.csv")).unwrap();
    let nozzles = std::fs::read_to_string(dir.join("nozzles.csv")).unwrap();
    let mut est = String::from(float_shared::records::ESTIMATES.header_line().as_str());
    est.push('\n');
    let mut act = String::from("tick,t,cmd_tick,fresh,safe,valves_open_s,joints_held\n");
    let rows: Vec<Vec<&str>> = systems
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let noz: Vec<Vec<f64>> = nozzles
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    for (k, (sys, n)) in rows.chunks(3).zip(&noz).enumerate() {
        let t = sys[0][0];
        let tf: f64 = t.parse().unwrap();
        let valid = if (30.0..31.0).contains(&tf) { 6 } else { 7 };
        write!(est, "{t},{k},{valid}").unwrap();
        for (i, r) in sys.iter().enumerate() {
            let v: Vec<f64> = r[4..10].iter().map(|x| x.parse().unwrap()).collect();
            // x off by 2 mm (i + 1), theta by -1 mrad across the wrap, vx by 1 mm/s.
            let e = [
                0.002 * (i + 1) as f64,
                0.0,
                std::f64::consts::TAU - 0.001,
                0.001,
                0.0,
                0.0,
            ];
            for q in 0..6 {
                write!(est, ",{}", v[q] + e[q]).unwrap();
            }
            write!(est, ",0.001,0.002,0.0005").unwrap();
        }
        est.push_str(",0,0\n");
        let open = 0.1
            * (n[1..5].iter().sum::<f64>() / FULL_THRUST[0]
                + n[5..9].iter().sum::<f64>() / FULL_THRUST[1]);
        let late = (10.0..12.0).contains(&tf);
        let (fresh, safe) = if late { (0, 1) } else { (1, 0) };
        writeln!(act, "{k},{t},{k},{fresh},{safe},{open},{safe}").unwrap();
    }
    std::fs::write(dir.join("estimates.csv"), est).unwrap();
    std::fs::write(dir.join("actuation.csv"), act).unwrap();
    std::fs::write(
        dir.join("plant_events.csv"),
        "t,tick,event,arm,table,part,slot,to,offset_m,offset_rad,ke_before_j,ke_after_j\n\
         18,180,capture,A,MS,W1,,,0.0012,0.004,0.5,0.4\n\
         20,200,pickup,A,MS,W1,,,,,,\n\
         36,360,capture,A,AS,W1,,,0.0031,-0.002,0.3,0.2\n\
         36,360,release,A,AS,W1,0,,,,,\n",
    )
    .unwrap();
    let events_path = dir.join("events.csv");
    let mut events = std::fs::read_to_string(&events_path).unwrap();
    let z = "0,0,0,0,0,0,0,0,0";
    let at = events.find("\n36,2,PDR").unwrap() + 1;
    events.insert_str(
        at,
        &format!("25,2,PDR,hold: estimate too uncertain,,{z}\n26,2,PDR,resume after 1.00 s,,{z}\n"),
    );
    std::fs::write(&events_path, events).unwrap();
    std::fs::write(
        dir.join("summary.toml"),
        "outcome = \"done\"\nscenario = \"l_test\"\n",
    )
    .unwrap();
}

/// Asserts that `path` is a valid, non-trivial SVG or PNG file (by its name).
fn assert_image(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    let name = path.display();
    assert!(bytes.len() > 1000, "{name} is nearly empty");
    if path.extension().is_some_and(|e| e == "svg") {
        let text = String::from_utf8_lossy(&bytes);
        assert!(
            text.contains("<svg") && text.trim_end().ends_with("</svg>"),
            "{name}"
        );
    } else {
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name}");
    }
}

#[test]
fn plot_writes_the_four_files() {
    let dir = TempDir::new("ok");
    write_fixture(&dir.0);
    let written = plot(&dir.0).unwrap();
    assert_eq!(written.len(), 4);
    for name in ["table.svg", "table.png", "rates.svg", "rates.png"] {
        let path = dir.0.join(name);
        assert!(written.contains(&path), "{name} not reported");
        assert_image(&path);
    }
    // A plan's folder has no closed-loop plots.
    assert!(!dir.0.join("estimate.svg").exists());
    assert!(!dir.0.join("actuation.svg").exists());
}

#[test]
fn a_run_folder_gets_the_closed_loop_plots_and_its_scenario_in_the_titles() {
    let dir = TempDir::new("run");
    write_run_fixture(&dir.0);
    let written = plot(&dir.0).unwrap();
    let names = [
        "table.svg",
        "table.png",
        "rates.svg",
        "rates.png",
        "estimate.svg",
        "estimate.png",
        "actuation.svg",
        "actuation.png",
    ];
    assert_eq!(written.len(), names.len());
    for name in names {
        let path = dir.0.join(name);
        assert!(written.contains(&path), "{name} not reported");
        assert_image(&path);
    }
    let folder = dir.0.file_name().unwrap().to_string_lossy().into_owned();
    let table = std::fs::read_to_string(dir.0.join("table.svg")).unwrap();
    assert!(
        table.contains(&format!("l_test ({folder})")),
        "no scenario in the title"
    );
    // The outlines' legend names the instants at the plant's events.
    for label in [
        "t = 18.0 s dock",
        "t = 20.0 s pickup",
        "t = 36.0 s dock/release",
    ] {
        assert!(table.contains(label), "{label} not in table.svg");
    }
    let actuation = std::fs::read_to_string(dir.0.join("actuation.svg")).unwrap();
    assert!(
        actuation.contains("1.20 mm, +0.23\u{b0}"),
        "capture offset label"
    );
    assert!(actuation.contains("MS W1 (A)"), "capture label");
}

#[test]
fn the_outlines_are_drawn_at_the_events_or_evenly_without_them() {
    let dir = TempDir::new("instants");
    // A plan: the dock, pickup and release of events.csv.
    write_fixture(&dir.0);
    let data = Data::read(&dir.0).unwrap();
    let times = |data: &Data| -> Vec<f64> {
        table::instants(data)
            .iter()
            .map(|i| data.frames[i.frame].t)
            .collect()
    };
    assert_eq!(times(&data), [0.0, 18.0, 20.0, 36.0, 40.0]);
    let labels: Vec<String> = table::instants(&data)
        .into_iter()
        .map(|i| i.label)
        .collect();
    assert_eq!(labels, ["start", "dock", "pickup", "release", ""]);
    // At an impulsive time the frame after the impulse (the last group at that time).
    let dock = table::instants(&data)[1].frame;
    assert!(data.frames[dock + 1].t > 18.0);
    // A run: the plant's events; the capture and release at 36 s share an instant.
    write_run_fixture(&dir.0);
    let data = Data::read(&dir.0).unwrap();
    assert_eq!(times(&data), [0.0, 18.0, 20.0, 36.0, 40.0]);
    assert_eq!(table::instants(&data)[3].label, "dock/release");
    // No events: six instants spread evenly.
    for f in data::RUN_FILES {
        std::fs::remove_file(dir.0.join(f)).unwrap();
    }
    write_fixture(&dir.0);
    let events = std::fs::read_to_string(dir.0.join("events.csv")).unwrap();
    let kept: String = events
        .lines()
        .filter(|l| !l.contains("dock") && !l.contains("pickup") && !l.contains("release"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(dir.0.join("events.csv"), kept).unwrap();
    let data = Data::read(&dir.0).unwrap();
    assert_eq!(times(&data), [0.0, 8.0, 16.0, 24.0, 32.0, 40.0]);
}

#[test]
fn the_estimate_error_and_its_band_come_from_the_estimates_and_the_truth() {
    let dir = TempDir::new("band");
    write_run_fixture(&dir.0);
    let data = Data::read(&dir.0).unwrap();
    let run = data.run.as_ref().expect("a run folder");
    for s in 0..3 {
        let x = closed::estimate_error(&data, run, s, 0);
        // RS is invalid over 30..31 s: two runs of points; MS and AS one.
        assert_eq!(x.len(), if s == 0 { 2 } else { 1 }, "system {s}");
        for p in x.iter().flatten() {
            assert!((p.error - 0.002 * (s + 1) as f64).abs() < 1e-9, "{p:?}");
            // 3 sigma of rs_sx = 0.001 m.
            assert!((p.three_sigma.unwrap() - 0.003).abs() < 1e-12, "{p:?}");
        }
    }
    // Estimates missing over 12..13 s (a stalled estimator) cut the runs too.
    let stalled = data::Run {
        estimates: run
            .estimates
            .iter()
            .filter(|e| !(12.0..13.0).contains(&e.t))
            .copied()
            .collect(),
        actuation: run.actuation.clone(),
        plant_events: run.plant_events.clone(),
    };
    let x = closed::estimate_error(&data, &stalled, 1, 0);
    assert_eq!(x.len(), 2);
    assert!(x[0].last().unwrap().t < 12.0 && x[1][0].t >= 13.0);
    // y: 3 * 0.002; theta: wrapped across 2 pi, 3 * 0.0005; the rates have no band.
    let y = closed::estimate_error(&data, run, 1, 1);
    assert!(y
        .iter()
        .flatten()
        .all(|p| p.three_sigma == Some(3.0 * 0.002)));
    let th = closed::estimate_error(&data, run, 2, 2);
    assert!(th
        .iter()
        .flatten()
        .all(|p| (p.error + 0.001).abs() < 1e-9 && p.three_sigma == Some(1.5e-3)));
    let vx = closed::estimate_error(&data, run, 0, 3);
    assert!(vx
        .iter()
        .flatten()
        .all(|p| (p.error - 0.001).abs() < 1e-9 && p.three_sigma.is_none()));
    // MS's x error (4 mm) is outside its 3 mm band everywhere, RS's y (0) inside.
    assert_eq!(
        closed::within_band(&closed::estimate_error(&data, run, 1, 0)),
        Some(0.0)
    );
    assert_eq!(
        closed::within_band(&closed::estimate_error(&data, run, 0, 1)),
        Some(1.0)
    );
    assert_eq!(closed::within_band(&vx), None);
}

#[test]
fn valve_on_times_and_holds_come_from_actuation_and_events() {
    let dir = TempDir::new("valves");
    write_run_fixture(&dir.0);
    let data = Data::read(&dir.0).unwrap();
    let run = data.run.as_ref().unwrap();
    let on = closed::valve_on_times(&data, run);
    assert_eq!(on.len(), data.nozzles.len());
    for ((t, on), (tn, n)) in on.iter().zip(&data.nozzles) {
        assert_eq!(t, tn);
        for i in 0..8 {
            // Open time = mean thrust / full thrust * tick (0.1 s).
            let want = n[i] / FULL_THRUST[i / 4] * 0.1;
            assert!(
                (on[i] - want).abs() < 1e-9,
                "t {t} n{}: {} vs {want}",
                i + 1,
                on[i]
            );
        }
    }
    let [sup, safe, held, late] = closed::hold_intervals(&data, run);
    assert_eq!(sup, [(25.0, 26.0)]);
    for lane in [safe, held, late] {
        assert_eq!(lane.len(), 1);
        assert!((lane[0].0 - 10.0).abs() < 1e-9 && (lane[0].1 - 12.0).abs() < 1e-9);
    }
    let caps = closed::captures(run);
    assert_eq!(caps.len(), 2);
    assert_eq!(caps[0].offset_m, Some(0.0012));
}

#[test]
fn rate_axes_keep_the_tables_apart_and_fit_any_thrust() {
    let dir = TempDir::new("ranges");
    write_fixture(&dir.0);
    // A run's nozzles: mean thrusts of 2.5 N, above the plan's 1 N.
    let mut text = String::from("t,n1,n2,n3,n4,n5,n6,n7,n8\n");
    for k in 0..=10 {
        writeln!(text, "{},2.5,0,0.3,0,0,1.7,0,0.2", 4 * k).unwrap();
    }
    std::fs::write(dir.0.join("nozzles.csv"), text).unwrap();
    let data = Data::read(&dir.0).unwrap();
    let panels = rates::rate_panels(&data);
    let names: Vec<Vec<&str>> = panels
        .iter()
        .map(|p| p.series.iter().map(|s| s.0.as_str()).collect())
        .collect();
    assert_eq!(names[0], ["RS (robot)"]);
    assert_eq!(names[3], ["MS (material)", "AS (assembly)"]);
    assert!(panels[3].y_desc.contains("mm/s"));
    // MS's vx of -2.5 mm/s.
    assert!((panels[3].series[0].2[0].1 + 2.5).abs() < 1e-9);
    // A run's thrusts, jumping up and down from tick to tick, are jagged (drawn thin);
    // a plan's ramps are not.
    let run_like: Vec<(f64, f64)> = (0..100).map(|k| (k as f64, (k % 2) as f64)).collect();
    let ramp: Vec<(f64, f64)> = (0..100).map(|k| (k as f64, (k % 50) as f64)).collect();
    assert!(rates::jagged(&run_like) && !rates::jagged(&ramp));
    for p in &panels[6..] {
        let (lo, hi) = rates::y_range(p);
        let max = p
            .series
            .iter()
            .flat_map(|s| &s.2)
            .map(|v| v.1)
            .fold(0.0, f64::max);
        assert!(lo < 0.0 && hi > max, "{}: {lo}..{hi} for {max}", p.y_desc);
    }
}

#[test]
fn the_title_names_the_scenario_or_the_folder() {
    let dir = TempDir::new("title");
    assert_eq!(scenario_name(&dir.0), None);
    let folder = dir.0.file_name().unwrap().to_string_lossy().into_owned();
    assert_eq!(folder_title(&dir.0), folder);
    std::fs::write(dir.0.join("scenario.toml"), "name = \"from_scenario\"\n").unwrap();
    assert_eq!(scenario_name(&dir.0).as_deref(), Some("from_scenario"));
    std::fs::write(dir.0.join("summary.toml"), "scenario = \"from_summary\"\n").unwrap();
    assert_eq!(folder_title(&dir.0), format!("from_summary ({folder})"));
}

/// Development aid: `FLOAT_PLOT_DIR=folder cargo test -p float-processes plot_folder
/// -- --ignored` plots that folder, writing the synthetic fixture first when it has
/// no `bodies.csv` (the run fixture with `FLOAT_PLOT_RUN=1`).
#[test]
#[ignore]
fn plot_folder() {
    let dir = PathBuf::from(std::env::var("FLOAT_PLOT_DIR").expect("set FLOAT_PLOT_DIR"));
    std::fs::create_dir_all(&dir).unwrap();
    if !dir.join("bodies.csv").exists() {
        if std::env::var_os("FLOAT_PLOT_RUN").is_some() {
            write_run_fixture(&dir);
        } else {
            write_fixture(&dir);
        }
    }
    let start = std::time::Instant::now();
    let written = plot(&dir).unwrap();
    eprintln!("plotted {written:?} in {:?}", start.elapsed());
}

#[test]
fn missing_events_is_an_error_naming_the_file() {
    let dir = TempDir::new("missing");
    write_fixture(&dir.0);
    std::fs::remove_file(dir.0.join("events.csv")).unwrap();
    let err = format!("{:#}", plot(&dir.0).unwrap_err());
    assert!(err.contains("events.csv"), "{err}");
}

#[test]
fn malformed_row_is_an_error_naming_the_file_and_line() {
    let dir = TempDir::new("bad");
    write_fixture(&dir.0);
    let path = dir.0.join("bodies.csv");
    let mut text = std::fs::read_to_string(&path).unwrap();
    text.push_str("40.1,base,1,0.1,oops,0,0,0,0,0\n");
    let line = text.lines().count();
    std::fs::write(&path, text).unwrap();
    let err = format!("{:#}", plot(&dir.0).unwrap_err());
    assert!(err.contains("bodies.csv"), "{err}");
    assert!(err.contains(&format!("line {line}")), "{err}");
    assert!(err.contains("`x`"), "{err}");

    write_fixture(&dir.0);
    std::fs::write(
        dir.0.join("nozzles.csv"),
        "t,n1,n2,n3,n4,n5,n6,n7,n8\n0,1,2\n",
    )
    .unwrap();
    let err = format!("{:#}", plot(&dir.0).unwrap_err());
    assert!(err.contains("nozzles.csv: line 2"), "{err}");
}

#[test]
fn supervisor_lines_get_short_labels() {
    use timeline::event_label;
    assert_eq!(event_label("hold: estimate stale or invalid"), "hold");
    assert_eq!(event_label("resume after 0.17 s"), "resume");
    assert_eq!(event_label("dock with MS"), "dock with MS");
    assert_eq!(event_label("let go of W2 to join"), "let go of W2");
    assert_eq!(event_label("dock+"), "dock");
    assert_eq!(event_label("pickup-"), "pickup");
}
