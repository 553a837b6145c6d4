//! The recorder end to end: `float up` of the L assembly, its run folder read back by
//! tools that know nothing of this project (Python's `mcap` reader from PyPI and the
//! standard `csv` and `json` modules, `tests/py/check_run.py`) and by the `csv` crate
//! through the record schemas; `float plot` on the run folder and on its run.mcap.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use float_shared::records::{
    ACTUATION, BODIES, ESTIMATES, EVENTS, NOZZLES, PLANT_EVENTS, SHAPES, SYSTEMS, THRUST,
};
use float_tests::{float, python, repo, TestRig};

/// The L assembly in lockstep, run once for the tests of this file.
fn l_run() -> &'static (TestRig, PathBuf) {
    static RUN: OnceLock<(TestRig, PathBuf)> = OnceLock::new();
    RUN.get_or_init(|| {
        let rig = TestRig::new(
            env!("CARGO_TARGET_TMPDIR"),
            "rec",
            "clock = \"lockstep\"\nseed = 3",
            None,
        );
        let dir = rig.up_ok("a");
        (rig, dir)
    })
}

/// What `tests/py/check_run.py` found in the run folder.
fn python_view(dir: &Path) -> serde_json::Value {
    let out = Command::new(python())
        .arg(repo().join("tests/py/check_run.py"))
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "check_run.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The plant ticks of the run (rows of `actuation.csv`).
fn ticks(dir: &Path) -> u64 {
    let mut n = 0;
    ACTUATION
        .for_each(dir, |_, _| {
            n += 1;
            Ok(())
        })
        .unwrap();
    n
}

#[test]
fn run_mcap_has_every_service_one_message_per_tick_decodable_without_our_code() {
    let (_, dir) = l_run();
    let v = python_view(dir);
    let n = ticks(dir);
    assert!(n > 9000, "{n} ticks");
    let ch = &v["channels"];
    let declared: Vec<&str> = v["declared"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    // Every service of the domain has its channel, with its versioned schema name.
    for (topic, schema) in [
        ("float/hw/psd", "float::PsdFrame::v1"),
        ("float/hw/encoders", "float::EncoderFrame::v1"),
        ("float/hw/valves", "float::ValveCommand::v1"),
        ("float/hw/servos", "float::ServoCommand::v1"),
        ("float/psd/bulbs", "float::Bulbs::v1"),
        ("float/est/state", "float::Estimate::v2"),
        ("float/sup/command", "float::SupervisorCommand::v1"),
        ("float/sup/status", "float::SupervisorStatus::v2"),
        ("float/sup/membership", "float::Membership::v1"),
        ("float/plant/truth", "float::Truth::v2"),
        ("float/plant/tick", "float::PlantTick::v1"),
        ("float/plant/events", "float::PlantEvent::v1"),
        ("float/sup/log", "float::StepLog::v1"),
    ] {
        assert!(
            declared.contains(&topic),
            "no channel {topic}: {declared:?}"
        );
        assert_eq!(ch[topic]["schema"], schema, "{topic}");
    }
    for p in ["plant", "psd", "estimator", "supervisor", "actuator"] {
        for s in ["health", "timing"] {
            let t = format!("float/{p}/{s}");
            assert!(declared.contains(&t.as_str()), "no channel {t}");
        }
    }
    // The per-tick services: every tick once (the actuation's last command answers the
    // tick after the plant's last, or repeats the last: one more message at most).
    for topic in [
        "float/hw/psd",
        "float/hw/encoders",
        "float/psd/bulbs",
        "float/est/state",
        "float/sup/membership",
        "float/plant/truth",
        "float/plant/tick",
        "float/sup/command",
        "float/sup/status",
        "float/hw/valves",
        "float/hw/servos",
    ] {
        let c = &ch[topic];
        let (m, d) = (
            c["messages"].as_u64().unwrap(),
            c["distinct_ticks"].as_u64().unwrap(),
        );
        assert_eq!(c["min_tick"], 0, "{topic}");
        assert!(d >= n && d <= n + 1, "{topic}: {d} distinct ticks of {n}");
        assert!(m >= n && m <= n + 1, "{topic}: {m} messages for {n} ticks");
    }
    // The plant's events: the three captures of the L assembly and what followed.
    assert!(ch["float/plant/events"]["messages"].as_u64().unwrap() >= 5);
}

#[test]
fn every_csv_reads_back_with_pythons_csv_and_the_csv_crate() {
    let (_, dir) = l_run();
    let v = python_view(dir);
    let csv = v["csv"].as_object().unwrap();
    let n = ticks(dir);
    // Python's csv: every line has the header's fields (the Rust side: the same files
    // through their schemas, each row a typed record).
    macro_rules! both {
        ($($table:expr),*) => {$({
            let mut rows = 0u64;
            $table.for_each(dir, |_, _| { rows += 1; Ok(()) }).unwrap();
            let name = $table.path(dir).file_name().unwrap().to_string_lossy().into_owned();
            let py = &csv[&name];
            assert_eq!(py["rows"].as_u64().unwrap(), rows, "{name}");
            let header: Vec<&str> = py["header"].as_array().unwrap().iter().map(|h| h.as_str().unwrap()).collect();
            assert_eq!($table.header_line(), header.join(","), "{name}");
        })*};
    }
    both!(
        BODIES,
        SYSTEMS,
        THRUST,
        NOZZLES,
        ACTUATION,
        ESTIMATES,
        EVENTS,
        PLANT_EVENTS,
        SHAPES
    );
    let count = |t: &str| csv[t]["rows"].as_u64().unwrap();
    assert_eq!(count("thrust.csv"), n);
    assert_eq!(count("nozzles.csv"), n);
    assert_eq!(count("estimates.csv"), n);
    assert_eq!(count("systems.csv"), 3 * n);
    // plant_events.csv: one value per field, named (no Rust debug text).
    let mut captures = 0;
    PLANT_EVENTS
        .for_each(dir, |r, _| {
            if r.event == "capture" {
                captures += 1;
                assert!(r.table.is_some() && r.part.is_some() && r.offset_m.is_some());
                assert!(r.ke_after_j.unwrap() <= r.ke_before_j.unwrap() + 1e-12);
            }
            Ok(())
        })
        .unwrap();
    assert_eq!(captures, 3, "two pickup dockings and one release docking");
}

/// The plots `float plot` writes in a run folder.
const RUN_PLOTS: [&str; 8] = [
    "table.svg",
    "table.png",
    "rates.svg",
    "rates.png",
    "estimate.svg",
    "estimate.png",
    "actuation.svg",
    "actuation.png",
];

/// Asserts that every plot of a run is in `dir`: a whole SVG document or a PNG file, of
/// a real size.
fn assert_run_plots(dir: &Path) {
    for f in RUN_PLOTS {
        let bytes = std::fs::read(dir.join(f)).unwrap_or_default();
        assert!(bytes.len() > 10_000, "{f}: {} bytes", bytes.len());
        if f.ends_with(".svg") {
            let text = String::from_utf8_lossy(&bytes);
            assert!(
                text.starts_with("<svg") && text.trim_end().ends_with("</svg>"),
                "{f}: not a whole SVG document"
            );
        } else {
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{f}: not a PNG file");
        }
    }
}

#[test]
fn float_plot_draws_a_run_folder() {
    let (rig, dir) = l_run();
    // A copy, so the other tests' folder stays as recorded.
    let copy = rig.dir.join("plot");
    let _ = std::fs::remove_dir_all(&copy);
    std::fs::create_dir_all(&copy).unwrap();
    for e in std::fs::read_dir(dir).unwrap() {
        let e = e.unwrap();
        if e.path().extension().is_some_and(|x| x == "csv")
            || e.file_name() == ".float-record"
            || e.file_name() == "summary.toml"
        {
            std::fs::copy(e.path(), copy.join(e.file_name())).unwrap();
        }
    }
    let out = float(&["plot", copy.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "float plot: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_run_plots(&copy);
    let svg = |f: &str| std::fs::read_to_string(copy.join(f)).unwrap();
    let (table, actuation, estimate) =
        (svg("table.svg"), svg("actuation.svg"), svg("estimate.svg"));
    // The scenario of summary.toml in the titles.
    assert!(
        table.contains("l_assembly (plot): granite table"),
        "table title"
    );
    // The table's outlines are drawn at the plant's events: each capture (a docking)
    // has its instant in the legend, at the tick nearest to it.
    let mut captures = Vec::new();
    PLANT_EVENTS
        .for_each(&copy, |r, _| {
            if r.event == "capture" {
                captures.push((r.t, r.table.unwrap(), r.part.unwrap(), r.offset_m.unwrap()));
            }
            Ok(())
        })
        .unwrap();
    assert_eq!(captures.len(), 3);
    for (t, table_name, part, offset) in &captures {
        let at = |t: f64| format!("t = {t:.1} s dock");
        assert!(
            [t - 0.01, *t, t + 0.01]
                .iter()
                .any(|&t| table.contains(&at(t))),
            "no outline at the capture at {t} s"
        );
        // Each capture's centering offset is written at its stem.
        assert!(
            actuation.contains(&format!("{table_name} {part} (")),
            "capture {part}"
        );
        assert!(
            actuation.contains(&format!("{:.2} mm", 1e3 * offset)),
            "capture offset {offset} m"
        );
    }
    // The estimate's panels say how much of the error is inside the 3-sigma band: most
    // of it, for every position and angle of every system.
    let shares: Vec<f64> = estimate
        .match_indices("within \u{b1}3\u{3c3}: ")
        .map(|(i, m)| {
            let rest = &estimate[i + m.len()..];
            rest[..rest.find(' ').unwrap()].parse().unwrap()
        })
        .collect();
    assert_eq!(shares.len(), 9, "x, y, theta of RS, MS, AS");
    assert!(shares.iter().all(|&s| s > 90.0), "{shares:?}");
}

#[test]
fn float_plot_of_a_torn_run_mcap_exports_it_beside_and_plots_what_was_recorded() {
    let (rig, dir) = l_run();
    let full = std::fs::read(dir.join("run.mcap")).unwrap();
    let torn = rig.dir.join("plot-torn.mcap");
    std::fs::write(&torn, &full[..full.len() * 7 / 10 + 29]).unwrap();
    let out_dir = rig.dir.join("plot-torn-csv");
    let _ = std::fs::remove_dir_all(&out_dir);
    let o = float(&["plot", torn.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("damaged from about byte"), "{err}");
    assert_run_plots(&out_dir);
    // Plotted again: the earlier export (a run record) is replaced.
    let o = float(&["plot", torn.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A folder of the user's where the export would go is refused (exit 2), untouched.
    let mine = rig.dir.join("mine.mcap");
    std::fs::copy(&torn, &mine).unwrap();
    let theirs = rig.dir.join("mine-csv");
    std::fs::create_dir_all(&theirs).unwrap();
    std::fs::write(theirs.join("notes.txt"), "mine").unwrap();
    let o = float(&["plot", mine.to_str().unwrap()]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("not replacing it"));
    let names: Vec<_> = std::fs::read_dir(&theirs)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["notes.txt"]);
    // Not an MCAP file, and a file that is neither a folder nor .mcap: exit 2.
    let bad = rig.dir.join("plot-notes.mcap");
    std::fs::write(&bad, "not a recording\n").unwrap();
    let o = float(&["plot", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not an MCAP file"));
    assert!(!rig.dir.join("plot-notes-csv").exists());
    let o = float(&["plot", dir.join("summary.toml").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn float_export_writes_the_recorders_csv_files_from_run_mcap_byte_for_byte() {
    let (rig, dir) = l_run();
    let out = rig.dir.join("export");
    let _ = std::fs::remove_dir_all(&out);
    let mcap = dir.join("run.mcap");
    let o = float(&[
        "export",
        mcap.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "bodies.csv",
        "systems.csv",
        "thrust.csv",
        "nozzles.csv",
        "actuation.csv",
        "estimates.csv",
        "events.csv",
        "plant_events.csv",
        "shapes.csv",
        "boundary.bin",
    ] {
        let (a, b) = (
            std::fs::read(dir.join(f)).unwrap(),
            std::fs::read(out.join(f)).unwrap(),
        );
        assert!(
            !a.is_empty() && a == b,
            "{f}: the export differs from the live record"
        );
    }
}

#[test]
fn a_torn_run_mcap_exports_every_complete_record_and_says_where_the_damage_starts() {
    let (rig, dir) = l_run();
    let full = std::fs::read(dir.join("run.mcap")).unwrap();
    // A kill -9 of the recorder cuts the file short: no summary, a torn last chunk.
    let torn = rig.dir.join("torn.mcap");
    std::fs::write(&torn, &full[..full.len() * 6 / 10 + 13]).unwrap();
    let out = rig.dir.join("torn-csv");
    let _ = std::fs::remove_dir_all(&out);
    let o = float(&[
        "export",
        torn.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("damaged from about byte"), "{err}");
    // What was exported is the start of the full record, every row whole.
    let (a, b) = (
        std::fs::read_to_string(dir.join("actuation.csv")).unwrap(),
        std::fs::read_to_string(out.join("actuation.csv")).unwrap(),
    );
    let (na, nb) = (a.lines().count(), b.lines().count());
    assert!(nb > na / 3 && nb < na, "{nb} of {na} rows");
    assert!(a.starts_with(&b), "not a prefix of the full record");
    assert!(b.ends_with('\n'));
    // Not an MCAP file: exit 2, the file named; nothing written.
    let bad = rig.dir.join("notes.mcap");
    std::fs::write(&bad, "not a recording\n").unwrap();
    let bad_out = rig.dir.join("bad-csv");
    let o = float(&[
        "export",
        bad.to_str().unwrap(),
        "--out",
        bad_out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("notes.mcap: not an MCAP file"));
    assert!(!bad_out.exists());
}
