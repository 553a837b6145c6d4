//! `float view` (the Rerun view, `view/`): a plan and the lockstep L assembly run
//! converted to Rerun recordings and read back with the Rerun SDK (PyPI `rerun-sdk`, in
//! `target/py-rerun`), and `float up --view` leaving the run unchanged with the viewer
//! absent or killed mid-run (the real Rerun server, `rerun --serve-grpc`).
//!
//! `float-view` is built by `.ci/run` into `target/view`; these tests build it there
//! when it is missing (the Rerun SDK: several minutes once).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use float_tests::{bin, float, read_bodies, repo, Scratch, TestRig};
use serde_json::Value;

/// The viewer's PyPI package, at the version the SDK is pinned to (`view/Cargo.toml`).
const RERUN_SDK: &str = "rerun-sdk==0.36.3";

/// `float-view`, built into `<target>/view` (up to date: quick when `.ci/run` built it;
/// the first time on a machine, the Rerun SDK's several minutes).
fn view_bin() -> PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let float = bin("float");
        let target = float.parent().and_then(Path::parent).expect("target dir");
        let view_target = target.join("view");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let st = Command::new(cargo)
            .args(["build", "--locked", "--manifest-path"])
            .arg(repo().join("view/Cargo.toml"))
            .arg("--target-dir")
            .arg(&view_target)
            .status()
            .expect("run cargo");
        assert!(st.success(), "building float-view failed");
        let exe = view_target.join("debug/float-view");
        assert!(exe.is_file(), "{} not built", exe.display());
        exe
    })
    .clone()
}

/// The Rerun viewer and server of [`rerun_python`]'s package (the binary itself, not its
/// Python wrapper, so that a kill reaches it).
fn rerun_binary() -> PathBuf {
    let out = Command::new(rerun_python())
        .args([
            "-c",
            "import os, rerun_cli; print(os.path.join(os.path.dirname(rerun_cli.__file__), 'rerun'))",
        ])
        .output()
        .expect("run python");
    let p = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    assert!(p.is_file(), "no rerun binary at {}", p.display());
    p
}

/// A Python with the Rerun SDK (and its `rerun` viewer and server): `target/py-rerun`,
/// which `.ci/run` creates, made here if it is missing.
fn rerun_python() -> PathBuf {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        float_tests::venv(
            "target/py-rerun",
            &[RERUN_SDK],
            "import rerun; assert rerun.__version__ == '0.36.3'",
        )
    })
    .clone()
}

/// `float view ARGS` (through the `float` entry point, with `float-view` built).
fn float_view(args: &[&str]) -> std::process::Output {
    view_bin();
    let mut all = vec!["view"];
    all.extend_from_slice(args);
    float(&all)
}

/// What the Rerun SDK reads of a recording (tests/py/check_rrd.py).
fn read_rrd(rrd: &Path) -> Value {
    let out = Command::new(rerun_python())
        .arg(repo().join("tests/py/check_rrd.py"))
        .arg(rrd)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "check_rrd.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json")
}

fn entity<'a>(v: &'a Value, path: &str) -> &'a Value {
    let e = &v["entities"][path];
    assert!(
        e.is_object(),
        "{path} not in the recording; it has: {:?}",
        v["entities"]
            .as_object()
            .map(|o| o.keys().collect::<Vec<_>>())
    );
    e
}

fn ticks(v: &Value, path: &str) -> u64 {
    entity(v, path)["ticks"].as_u64().unwrap()
}

/// One frame per tick: the entity has a row at each of `n` ticks, one each.
fn one_per_tick(v: &Value, path: &str, n: u64) {
    let e = entity(v, path);
    assert_eq!(e["ticks"].as_u64(), Some(n), "{path}: ticks");
    assert_eq!(e["rows"].as_u64(), Some(n), "{path}: rows (one per tick)");
    assert_eq!(
        e["sim_time"],
        Value::Bool(true),
        "{path}: on the sim_time timeline"
    );
}

/// Every pose of the recording equals the ground truth of its tick in `bodies.csv` (the
/// tick is the index of the output time) to 1e-9; returns the poses checked and the
/// ticks of the base (a live view may join late).
fn poses_match_truth(v: &Value, bodies_csv: &Path) -> (usize, usize) {
    let (_, groups) = read_bodies(bodies_csv);
    let poses = v["poses"].as_object().expect("poses");
    let mut checked = 0;
    for (name, rows) in poses {
        for row in rows.as_array().unwrap() {
            let row = row.as_array().unwrap();
            let tick = row[0].as_u64().unwrap() as usize;
            let r = &groups[tick]
                .iter()
                .find(|(n, _)| n == name)
                .unwrap_or_else(|| panic!("{name} not in bodies.csv at tick {tick}"))
                .1;
            for (k, want) in [r.x, r.y, r.theta].iter().enumerate() {
                let got = row[1 + k].as_f64().unwrap();
                assert!(
                    (got - want).abs() <= 1e-9,
                    "{name} tick {tick} component {k}: {got} vs truth {want}"
                );
            }
            checked += 1;
        }
    }
    let base = poses["base"].as_array().map_or(0, Vec::len);
    (checked, base)
}

/// [`poses_match_truth`], and every body has a pose at every tick of `bodies.csv`.
fn poses_equal_truth(v: &Value, bodies_csv: &Path) -> usize {
    let (_, groups) = read_bodies(bodies_csv);
    let (checked, _) = poses_match_truth(v, bodies_csv);
    let rows: usize = groups.iter().map(Vec::len).sum();
    assert_eq!(checked, rows, "every body of every tick");
    checked
}

const UNITS: [&str; 11] = [
    "base", "A1", "A2", "A3", "B1", "B2", "B3", "MS", "AS", "W1", "W2",
];

#[test]
fn a_plan_converts_to_rerun_and_reads_back() {
    let s = Scratch::new("view-plan");
    let plan = s.join("plan");
    let out = float(&["plan", "--out", plan.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        plan.join("scenario.toml").is_file(),
        "the plan keeps its scenario"
    );
    let rrd = s.join("plan.rrd");
    let out = float_view(&[plan.to_str().unwrap(), "--save", rrd.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = read_rrd(&rrd);
    assert_eq!(v["recordings"], 1);
    assert_eq!(v["blueprints"], 1, "the layout is in the file");
    let frames = read_bodies(&plan.join("bodies.csv")).1.len() as u64;
    assert!(frames > 100);
    assert_eq!(entity(&v, "/world/granite")["static"], Value::Bool(true));
    for u in UNITS {
        one_per_tick(&v, &format!("/world/units/{u}"), frames);
    }
    // An arrow while a nozzle thrusts, cleared while it does not: a row every frame, and
    // arrows on exactly the nozzles the plan fires.
    let (_, thrusts) = float_tests::read_numeric(&plan.join("nozzles.csv"));
    for n in 1..=8 {
        one_per_tick(&v, &format!("/world/nozzles/n{n}"), frames);
        let c = entity(&v, &format!("/world/nozzles/n{n}"))["components"].to_string();
        let fires = thrusts.iter().any(|r| r[n] > 0.0);
        assert_eq!(c.contains("Arrows2D:vectors"), fires, "n{n}: {c}");
    }
    assert!(thrusts.iter().any(|r| r[1] > 0.0), "the plan fires n1");
    one_per_tick(&v, "/world/bulbs/true", frames);
    one_per_tick(&v, "/world/grippers", frames);
    for sys in ["RS", "MS", "AS"] {
        one_per_tick(&v, &format!("/plots/rates/{sys}/vx"), frames);
        one_per_tick(&v, &format!("/world/truth/{sys}"), frames);
        assert!(ticks(&v, &format!("/world/paths/{sys}")) > 0);
    }
    // The strategy's rates at the end of each PDK (MS) and PDR (AS) step.
    assert!(ticks(&v, "/plots/strategy/MS/vx") >= 1);
    assert!(ticks(&v, "/plots/strategy/AS/omega") >= 1);
    one_per_tick(&v, "/plots/valves/duty", frames);
    let events = float_tests::read_events(&plan.join("events.csv")).len() as u64;
    assert_eq!(entity(&v, "/supervisor")["rows"].as_u64(), Some(events));
    let n = poses_equal_truth(&v, &plan.join("bodies.csv"));
    assert!(n as u64 >= frames * 11, "{n} poses");
}

/// The lockstep L assembly with per-tick timing records, once for the file's tests.
fn l_run() -> &'static (TestRig, PathBuf) {
    static RUN: OnceLock<(TestRig, PathBuf)> = OnceLock::new();
    RUN.get_or_init(|| {
        let rig = TestRig::new(
            env!("CARGO_TARGET_TMPDIR"),
            "view",
            "clock = \"lockstep\"\n[timing]\nrecord = true\n",
            None,
        );
        let dir = rig.up_ok("run");
        (rig, dir)
    })
}

#[test]
fn the_l_run_converts_to_rerun_and_reads_back() {
    let (_rig, run) = l_run();
    let s = Scratch::new("view-run");
    let rrd = s.join("run.rrd");
    let out = float_view(&[run.to_str().unwrap(), "--save", rrd.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = read_rrd(&rrd);
    let frames = read_bodies(&run.join("bodies.csv")).1.len() as u64;
    assert!(frames > 1000, "{frames} ticks");
    for u in UNITS {
        one_per_tick(&v, &format!("/world/units/{u}"), frames);
    }
    for n in 1..=8 {
        let e = entity(&v, &format!("/world/nozzles/n{n}"));
        assert!(
            e["ticks"].as_u64().unwrap() >= frames - 1,
            "n{n}: a row per plant tick"
        );
    }
    // The PSD's bulbs as seen, the lost ones marked (empty or cleared when none is lost).
    assert!(ticks(&v, "/world/bulbs/seen") >= frames - 1);
    assert!(ticks(&v, "/world/bulbs/lost") >= frames - 1);
    for sys in ["RS", "MS", "AS"] {
        assert!(ticks(&v, &format!("/world/estimate/{sys}")) >= frames - 1);
        assert!(ticks(&v, &format!("/world/estimate/{sys}/sigma")) > 0);
        assert!(ticks(&v, &format!("/plots/estimate/{sys}/vx")) > 0);
        one_per_tick(&v, &format!("/plots/rates/{sys}/omega"), frames);
    }
    assert!(ticks(&v, "/plots/hold") > 0);
    assert!(ticks(&v, "/plots/valves/dead_man") >= frames - 1);
    assert!(ticks(&v, "/plots/latency/end_to_end_us") >= frames - 2);
    for p in ["plant", "psd", "estimator", "supervisor", "actuator"] {
        assert!(
            ticks(&v, &format!("/plots/latency/{p}_us")) > frames / 2,
            "{p} timing"
        );
    }
    assert!(entity(&v, "/supervisor")["rows"].as_u64().unwrap() >= 10);
    assert!(entity(&v, "/supervisor/state")["rows"].as_u64().unwrap() >= 1);
    poses_equal_truth(&v, &run.join("bodies.csv"));
    // The same from the MCAP file itself.
    let rrd2 = s.join("mcap.rrd");
    let mcap = run.join("run.mcap");
    let out = float_view(&[mcap.to_str().unwrap(), "--save", rrd2.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v2 = read_rrd(&rrd2);
    assert_eq!(v2["poses"], v["poses"]);
}

#[test]
fn bad_inputs_are_refused_with_exit_2() {
    let s = Scratch::new("view-bad");
    std::fs::write(s.join("x.mcap"), b"not mcap").unwrap();
    for (args, want) in [
        (
            vec![s.join("missing").to_string_lossy().into_owned()],
            "no such file",
        ),
        (
            vec![s.0.to_string_lossy().into_owned()],
            "neither a run folder",
        ),
        (
            vec![s.join("x.mcap").to_string_lossy().into_owned()],
            "not an MCAP file",
        ),
        (
            vec![
                s.0.to_string_lossy().into_owned(),
                "--save".into(),
                s.join("a.txt").to_string_lossy().into_owned(),
            ],
            "must end in .rrd",
        ),
    ] {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = float_view(&a);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{a:?}: {err}");
        assert!(err.contains(want), "{a:?}: {err}");
    }
    // A plan folder without its scenario names the way out.
    let plan = s.join("plan");
    assert!(float(&["plan", "--out", plan.to_str().unwrap()])
        .status
        .success());
    std::fs::remove_file(plan.join("scenario.toml")).unwrap();
    let rrd = s.join("p.rrd");
    let out = float_view(&[plan.to_str().unwrap(), "--save", rrd.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--scenario"));
}

/// The record files a closed-loop run is judged by.
const RECORDS: [&str; 7] = [
    "bodies.csv",
    "systems.csv",
    "estimates.csv",
    "actuation.csv",
    "events.csv",
    "plant_events.csv",
    "boundary.bin",
];

fn records(dir: &Path) -> BTreeMap<&'static str, Vec<u8>> {
    RECORDS
        .iter()
        .map(|f| {
            (
                *f,
                std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}")),
            )
        })
        .collect()
}

/// A process killed when the test ends, passing or not.
struct Server(std::process::Child);

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A free TCP port on loopback.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn float_up_view_leaves_the_run_unchanged_without_or_losing_its_viewer() {
    let rig = TestRig::new(env!("CARGO_TARGET_TMPDIR"), "viewup", "", None);
    let plain = rig.up_ok("plain");
    let want = records(&plain);
    view_bin();

    // The viewer absent: nothing listens at the address.
    let addr = format!("rerun+http://127.0.0.1:{}/proxy", free_port());
    let (dir, out) = {
        let out_dir = rig.dir.join("absent");
        let out = float(&[
            "up",
            rig.rig.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
            "--quiet",
            &format!("--view={addr}"),
        ]);
        rig.assert_clean();
        (out_dir, out)
    };
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The view finds no viewer and ends; float up says so and goes on.
    let log = std::fs::read_to_string(dir.join("view.log")).unwrap_or_default();
    assert!(log.contains("no viewer listens at"), "{log}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("the run goes on without view"), "{err}");
    assert_eq!(
        records(&dir),
        want,
        "--view with no viewer changed the records"
    );

    // No viewer to spawn: `--view` alone with no `rerun` on PATH.
    let out_dir = rig.dir.join("nospawn");
    let out = Command::new(bin("float"))
        .args(["up", rig.rig.to_str().unwrap(), "--out"])
        .arg(&out_dir)
        .args(["--quiet", "--view"])
        .env("PATH", "/usr/bin:/bin")
        .current_dir(repo())
        .output()
        .expect("run float up");
    rig.assert_clean();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("the run goes on without view"), "{err}");
    let log = std::fs::read_to_string(out_dir.join("view.log")).unwrap_or_default();
    assert!(log.contains("spawning the viewer"), "{log}");
    assert_eq!(
        records(&out_dir),
        want,
        "--view with no viewer to spawn changed the records"
    );

    // A real Rerun server, killed mid-run.
    let port = free_port();
    let mut server = Server(
        Command::new(rerun_binary())
            .args(["--serve-grpc", "--port", &port.to_string()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start rerun --serve-grpc"),
    );
    let t = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "rerun server did not listen"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let addr = format!("rerun+http://127.0.0.1:{port}/proxy");
    let (dir, mut child) = rig.spawn_up("killed", &[&format!("--view={addr}")]);
    // Kill the server once the run is under way (the plant's first ticks recorded).
    let t = Instant::now();
    while !dir.join("bodies.csv").is_file()
        || std::fs::metadata(dir.join("bodies.csv")).map_or(0, |m| m.len()) < 100_000
    {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "the run did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run ended before its viewer could be killed"
    );
    server.0.kill().unwrap();
    server.0.wait().unwrap();
    let st = child.wait().unwrap();
    rig.assert_clean();
    let log = std::fs::read_to_string(rig.dir.join("killed.out")).unwrap_or_default();
    assert!(st.success(), "{log}");
    let view = std::fs::read_to_string(dir.join("view.log")).unwrap_or_default();
    assert!(view.contains("joined the rig"), "{view}");
    assert_eq!(
        records(&dir),
        want,
        "killing the viewer changed the records"
    );
}

#[test]
fn the_live_view_joins_a_running_rig_and_draws_what_it_publishes() {
    view_bin();
    let rig = TestRig::new(env!("CARGO_TARGET_TMPDIR"), "viewlive", "", None);
    let (dir, mut child) = rig.spawn_up("live", &[]);
    let t = Instant::now();
    while std::fs::metadata(dir.join("bodies.csv")).map_or(0, |m| m.len()) == 0 {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "the run did not start"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let rrd = rig.dir.join("live.rrd");
    let out = float_view(&[
        "--rig",
        rig.rig.to_str().unwrap(),
        "--save",
        rrd.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("joined the rig"), "{err}");
    assert!(child.wait().unwrap().success());
    rig.assert_clean();
    let v = read_rrd(&rrd);
    let frames = read_bodies(&dir.join("bodies.csv")).1.len();
    let (checked, base) = poses_match_truth(&v, &dir.join("bodies.csv"));
    // Joined a moment after the start, then every tick: the readers' buffers hold more
    // than the ticks of one 10 ms poll even at the lockstep rig's pace.
    assert!(base * 2 > frames, "{base} of {frames} ticks drawn");
    assert!(checked >= base * 11);
    assert_eq!(ticks(&v, "/world/units/base") as usize, base);
    for path in [
        "/world/nozzles/n1",
        "/world/estimate/RS",
        "/world/bulbs/seen",
        "/plots/hold",
        "/supervisor/state",
    ] {
        assert!(ticks(&v, path) > 0, "{path}");
    }
}
