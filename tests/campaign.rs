//! `float campaign` end to end: real `float up` runs (the real processes over real
//! iceoryx2 services, each run in its own domain), on the L assembly's first pickup and
//! the self motion after it (31 s simulated). Checked from the files: the drawn values
//! reach the plant (the masses in the run's `bodies.csv`), the verdict of each run is
//! recomputed from its summary, an interrupted campaign keeps its finished runs and a
//! rerun finishes only the rest (and a run whose summary was torn, with the same figures:
//! lockstep), and bad input is refused before anything is written or started.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use float_tests::{bin, f, float, read_bodies, repo, signal, summary, TestRig};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");

/// The campaign section of the tests: three keys, one of them an array.
const CAMPAIGN: &str = r#"
[campaign]
seed = 3
runs = 3
max_wall_s = 300.0

[campaign.vary]
"plant.deviation.mass_scale.MS" = { normal = [1.0, 0.05], min = 0.8, max = 1.2 }
"plant.deviation.thrust_scale" = { normal = [1.0, 0.05], count = 8, min = 0.0 }
"plant.drag" = { uniform = [0.0, 0.002] }
"#;

/// The L assembly up to its first pickup and the self motion after it (MS released to
/// drift), then a second of drift.
fn short_scenario() -> String {
    let base = std::fs::read_to_string(repo().join("config/l_assembly.toml")).unwrap();
    let cut = base
        .find("# (iv)-(vi)")
        .expect("the L assembly's fourth step");
    base[..cut].to_string() + "[[step]]\ndo = \"wait\"\nduration = 1.0\n"
}

/// A rig with `extra` after its top-level keys.
fn rig(tag: &str, extra: &str) -> TestRig {
    TestRig::new(
        TMP,
        tag,
        &format!("clock = \"lockstep\"\n{extra}"),
        Some(&short_scenario()),
    )
}

/// `results.csv` as rows of column -> value.
fn results(dir: &Path) -> Vec<BTreeMap<String, String>> {
    let mut r = csv::Reader::from_path(dir.join("results.csv")).unwrap();
    let h = r.headers().unwrap().clone();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            h.iter()
                .zip(rec.iter())
                .map(|(a, b)| (a.to_string(), b.to_string()))
                .collect()
        })
        .collect()
}

fn num(row: &BTreeMap<String, String>, k: &str) -> f64 {
    row[k]
        .parse()
        .unwrap_or_else(|_| panic!("{k} = {:?}", row[k]))
}

fn campaign(args: &[&str]) -> std::process::Output {
    let mut a = vec!["campaign"];
    a.extend_from_slice(args);
    float(&a)
}

fn text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Nothing of the campaign's domains left in shared memory.
fn assert_no_leftovers(pid: u32) {
    let prefix = format!("fc{pid}r");
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix))
        .collect();
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
}

#[test]
fn a_campaign_draws_runs_judges_and_continues() {
    let r = rig("campaign", CAMPAIGN);
    let out = r.dir.join("c");
    let (rig_s, out_s) = (r.rig.to_str().unwrap(), out.to_str().unwrap());
    let t0 = Instant::now();
    let o = campaign(&[rig_s, "--out", out_s, "--jobs", "2"]);
    println!("{}", text(&o));
    assert!(o.status.success(), "{}", text(&o));
    println!("3 runs, 2 at once: {:.1} s", t0.elapsed().as_secs_f64());
    let rows = results(&out);
    assert_eq!(rows.len(), 3);
    let sc = float_shared::scenario::Scenario::from_file(&r.dir.join("scenario.toml")).unwrap();
    let ms_mass = sc.model.tables[0].mass;
    let mut scales = Vec::new();
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(num(row, "run") as usize, i);
        // The drawn values are in the run's rig file and in its plant.
        let run_rig: toml::Table = toml::from_str(
            &std::fs::read_to_string(out.join(format!("rigs/{i:04}.toml"))).unwrap(),
        )
        .unwrap();
        let dev = &run_rig["plant"]["deviation"];
        let scale = num(row, "plant.deviation.mass_scale.MS");
        assert_eq!(dev["mass_scale"]["MS"].as_float(), Some(scale));
        assert!((0.8..=1.2).contains(&scale));
        for k in 0..8 {
            let v = num(row, &format!("plant.deviation.thrust_scale[{k}]"));
            assert_eq!(dev["thrust_scale"][k].as_float(), Some(v));
        }
        assert_eq!(
            run_rig["seed"].as_integer().map(|v| v.to_string()),
            Some(row["seed"].clone()),
            "the seed in results.csv is the run's"
        );
        let drag = num(row, "plant.drag");
        assert!((0.0..0.002).contains(&drag));
        assert_eq!(run_rig["plant"]["drag"].as_float(), Some(drag));
        let run = out.join(format!("runs/{i:04}"));
        let (_, groups) = read_bodies(&run.join("bodies.csv"));
        let ms = groups[0].iter().find(|(n, _)| n == "MS").unwrap();
        assert!(
            (ms.1.mass - scale * ms_mass).abs() < 1e-9 * ms_mass,
            "run {i}: MS mass {} vs {scale} x {ms_mass}",
            ms.1.mass
        );
        scales.push(scale);
        // The verdict, recomputed from the run's own summary.
        let s = summary(&run);
        assert_eq!(row["outcome"], s["outcome"].as_str().unwrap());
        let err = f(&s, &["delivered_rates", "MS", "error_mps"]);
        let err_w = f(&s, &["delivered_rates", "MS", "error_degps"]);
        let want = s["delivered_rates"]["MS"]["want"].as_array().unwrap();
        let w = |k: usize| want[k].as_float().unwrap();
        let tol_v = (0.05 * w(0).hypot(w(1))).max(0.2e-3);
        let tol_w = (0.05 * w(2).abs()).max(0.02);
        assert!((num(row, "ms_rate_err_mmps") - err * 1e3).abs() < 1e-9);
        let rates_ok = err <= tol_v && err_w <= tol_w;
        let capture_ok = num(row, "capture_mm") <= 0.5 * 4.0;
        let success = s["outcome"].as_str() == Some("done") && rates_ok && capture_ok;
        assert_eq!(
            row["success"],
            if success { "1" } else { "0" },
            "run {i}: {row:?}"
        );
        assert!(num(row, "valve_s") > 0.1, "the propulsion opened valves");
        println!(
            "run {i}: MS x {scale:.4}, drag {drag:.5}: MS {:.3} mm/s {:.4} deg/s off, capture {:.2} mm, success {}",
            err * 1e3,
            err_w,
            num(row, "capture_mm"),
            row["success"]
        );
    }
    assert!(
        scales[0] != scales[1] && scales[1] != scales[2],
        "{scales:?}"
    );
    let s: toml::Table =
        toml::from_str(&std::fs::read_to_string(out.join("summary.toml")).unwrap()).unwrap();
    assert_eq!(s["finished"].as_integer(), Some(3));
    let ok = rows.iter().filter(|r| r["success"] == "1").count() as i64;
    assert_eq!(s["success"].as_integer(), Some(ok));
    for p in [
        "histograms.svg",
        "histograms.png",
        "success.svg",
        "success.png",
    ] {
        assert!(std::fs::metadata(out.join(p)).unwrap().len() > 1000, "{p}");
    }

    // Run again: nothing to run, the run folders untouched, the same results.
    let stamp = |i: usize| {
        std::fs::metadata(out.join(format!("runs/{i:04}/summary.toml")))
            .unwrap()
            .modified()
            .unwrap()
    };
    let before: Vec<_> = (0..3).map(stamp).collect();
    let o = campaign(&[rig_s, "--out", out_s]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("3 finished before, 0 to run"),
        "{}",
        text(&o)
    );
    assert_eq!(before, (0..3).map(stamp).collect::<Vec<_>>());
    assert_eq!(results(&out), rows);

    // More runs continue the same campaign: runs 0-2 are kept, 3 is new.
    let o = campaign(&[rig_s, "--out", out_s, "--runs", "4"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("3 finished before, 1 to run"),
        "{}",
        text(&o)
    );
    let rows4 = results(&out);
    assert_eq!(rows4.len(), 4);
    assert_eq!(rows4[..3], rows[..]);

    // The same folder for another rig file is refused, the folder left as it is.
    let other = rig("campaign-other", &CAMPAIGN.replace("seed = 3", "seed = 4"));
    let o = campaign(&[other.rig.to_str().unwrap(), "--out", out_s]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("holds a campaign of another rig file"),
        "{}",
        text(&o)
    );
    assert_eq!(results(&out), rows4);
}

#[test]
fn an_interrupted_campaign_keeps_its_finished_runs_and_a_rerun_finishes_the_rest() {
    let r = rig("campaign-int", &CAMPAIGN.replace("runs = 3", "runs = 4"));
    let out = r.dir.join("c");
    let mut child = Command::new(bin("float"))
        .args(["campaign", r.rig.to_str().unwrap(), "--jobs", "1", "--out"])
        .arg(&out)
        .current_dir(repo())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    // Interrupt while the second run is under way.
    let t0 = Instant::now();
    while !out.join("runs/0001.log").exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "run 1 never started"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the campaign ended early"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    signal(pid, "INT");
    let o = child.wait_with_output().unwrap();
    println!("{}", text(&o));
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    assert!(text(&o).contains("run the same command again to continue"));
    assert_no_leftovers(pid);
    let kept = results(&out);
    assert!(!kept.is_empty() && kept.len() < 4, "{} rows", kept.len());
    assert!(kept.iter().all(|row| row["outcome"] != "interrupted"));
    // The interrupted run left a run folder that says so; it is run again, and so is a
    // finished run whose summary was torn (as by a kill of its float up mid-write).
    let summary_0 = out.join("runs/0000/summary.toml");
    let whole = std::fs::read_to_string(&summary_0).unwrap();
    std::fs::write(&summary_0, &whole[..whole.len() / 2]).unwrap();
    let o = campaign(&[r.rig.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let said = format!(
        "{} finished before, {} to run",
        kept.len() - 1,
        5 - kept.len()
    );
    assert!(text(&o).contains(&said), "{said} not in {}", text(&o));
    let all = results(&out);
    assert_eq!(all.len(), 4);
    // Lockstep: run 0 again gives the same figures (only its wall time differs).
    for k in [
        "margin",
        "ms_rate_err_mmps",
        "capture_mm",
        "valve_s",
        "seed",
    ] {
        assert_eq!(all[0][k], kept[0][k], "run 0 again: {k}");
    }
    assert_eq!(all[1..kept.len()], kept[1..]);
}

#[test]
fn bad_campaigns_are_refused_before_anything_is_written() {
    // (what, clock, the campaign section, what the message says)
    let cases = [
        (
            "unknown key",
            "lockstep",
            CAMPAIGN.replace("plant.drag", "plant.dragg"),
            "plant.dragg: TOML parse error",
        ),
        (
            "draws out of range",
            "lockstep",
            CAMPAIGN.replace("uniform = [0.0, 0.002]", "uniform = [-1.0, -0.5]"),
            "plant.drag: must be finite and >= 0",
        ),
        (
            "a section as a key",
            "lockstep",
            CAMPAIGN.replace("\"plant.drag\"", "\"plant.servo\""),
            "plant.servo: TOML parse error",
        ),
        (
            "two distributions",
            "lockstep",
            CAMPAIGN.replace("{ uniform", "{ normal = [0.0, 1.0], uniform"),
            "give exactly one of normal and uniform",
        ),
        (
            "realtime",
            "realtime",
            CAMPAIGN.to_string(),
            "a campaign runs in lockstep",
        ),
    ];
    for (i, (what, clock, section, want)) in cases.iter().enumerate() {
        let r = TestRig::new(
            TMP,
            &format!("campaign-bad{i}"),
            &format!("clock = {clock:?}\n{section}"),
            Some(&short_scenario()),
        );
        let out: PathBuf = r.dir.join("c");
        let o = campaign(&[r.rig.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{what}: {}", text(&o));
        assert!(
            text(&o).contains(want),
            "{what}: {want:?} not in {}",
            text(&o)
        );
        assert!(!out.exists(), "{what}: the folder was written");
        println!(
            "{what:>20}: exit 2, {}",
            text(&o).lines().next().unwrap_or("")
        );
    }
}
