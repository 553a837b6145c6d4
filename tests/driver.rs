//! The published wire contract, and a third-party driver on it: the `float_rig` Python
//! package (`python/`) and the generated C header (`c/include/float_wire.h`, with a C
//! program compiled on it) against the Rust wire types (layouts, golden bytes through the
//! boundary log), a C driver on the C API (`c/`) seeing the rig hold a robot at rest
//! safe, then a Python driver on PyPI's `iceoryx2` behind an external boundary,
//! started and supervised by `float up`, that plays back a recorded lockstep run and gets
//! the recorded commands back, and whose death mid-run is handled by its policy.

use std::mem::{align_of, offset_of, size_of};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use float_shared::boundary::{LogWriter, Record};
use float_shared::rig::transport::{self, type_name, Payload};
use float_shared::wire::services;
use float_shared::wire::{EncoderFrame, PsdFrame, ServoCommand, Stamp, ValveCommand};
use float_tests::{cheader, own_process_list, python, repo, stop_order, summary, TestRig};
use serde_json::{json, Value};

/// `tests/py/check_wire.py ARGS` with the repository's `float_rig` package; its JSON.
fn check_wire(args: &[&str]) -> Value {
    let out = Command::new(python())
        .arg(repo().join("tests/py/check_wire.py"))
        .args(args)
        .env("PYTHONPATH", repo().join("python"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "check_wire.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn layout<T: Payload>(offsets: Value) -> Value {
    json!({
        "type_name": type_name::<T>(),
        "size": size_of::<T>(),
        "align": align_of::<T>(),
        "offsets": offsets,
    })
}

/// The Rust types' layouts, in the form the checkers print.
fn rust_layout() -> Value {
    json!({
        "Stamp": layout::<Stamp>(json!({
            "tick": offset_of!(Stamp, tick),
            "tick_ns": offset_of!(Stamp, tick_ns),
            "sent_ns": offset_of!(Stamp, sent_ns),
        })),
        "PsdFrame": layout::<PsdFrame>(json!({
            "stamp": offset_of!(PsdFrame, stamp),
            "volts": offset_of!(PsdFrame, volts),
            "seen": offset_of!(PsdFrame, seen),
            "_pad": offset_of!(PsdFrame, _pad),
        })),
        "EncoderFrame": layout::<EncoderFrame>(json!({
            "stamp": offset_of!(EncoderFrame, stamp),
            "counts": offset_of!(EncoderFrame, counts),
            "prismatic": offset_of!(EncoderFrame, prismatic),
            "gripper": offset_of!(EncoderFrame, gripper),
            "latched": offset_of!(EncoderFrame, latched),
            "_pad": offset_of!(EncoderFrame, _pad),
        })),
        "ValveCommand": layout::<ValveCommand>(json!({
            "stamp": offset_of!(ValveCommand, stamp),
            "on_ns": offset_of!(ValveCommand, on_ns),
            "period_ns": offset_of!(ValveCommand, period_ns),
            "safe": offset_of!(ValveCommand, safe),
            "_pad": offset_of!(ValveCommand, _pad),
        })),
        "ServoCommand": layout::<ServoCommand>(json!({
            "stamp": offset_of!(ServoCommand, stamp),
            "q_set": offset_of!(ServoCommand, q_set),
            "qd_ff": offset_of!(ServoCommand, qd_ff),
            "hold": offset_of!(ServoCommand, hold),
            "prismatic": offset_of!(ServoCommand, prismatic),
            "gripper": offset_of!(ServoCommand, gripper),
            "_pad": offset_of!(ServoCommand, _pad),
        })),
    })
}

/// The contract's constants, as the checkers print them: the array sizes, the boundary
/// services' names and their subscriber buffer and history (the same for all four).
fn rust_constants() -> Value {
    let q = transport::qos(services::HW_PSD);
    for s in [
        services::HW_ENCODERS,
        services::HW_VALVES,
        services::HW_SERVOS,
    ] {
        assert_eq!(transport::qos(s), q, "{s}");
    }
    json!({
        "MAX_BULBS": float_shared::wire::MAX_BULBS,
        "JOINTS": float_shared::wire::JOINTS,
        "NOZZLES": float_shared::wire::NOZZLES,
        "HW_PSD": services::HW_PSD,
        "HW_ENCODERS": services::HW_ENCODERS,
        "HW_VALVES": services::HW_VALVES,
        "HW_SERVOS": services::HW_SERVOS,
        "SUBSCRIBER_BUFFER": q.0,
        "HISTORY": q.1,
    })
}

#[test]
fn the_python_package_has_the_rust_wire_types_layouts() {
    assert_eq!(check_wire(&["layout"]), rust_layout());
    assert_eq!(check_wire(&["constants"]), rust_constants());
    // The limits it joins a domain with when the rig names no iceoryx2 file.
    let d = float_shared::rig::domain::rig_defaults();
    let (p, e) = (&d.defaults.publish_subscribe, &d.defaults.event);
    assert_eq!(
        check_wire(&["limits"]),
        json!({
            "publish_subscribe": {"max_publishers": p.max_publishers,
                "max_subscribers": p.max_subscribers, "max_nodes": p.max_nodes},
            "event": {"max_listeners": e.max_listeners, "max_notifiers": e.max_notifiers,
                "max_nodes": e.max_nodes},
        })
    );
}

/// A boundary log of one record of each kind, every field distinct, and what a decoder
/// must find in it.
fn golden() -> (PathBuf, Value) {
    // Every field distinct, values exact in their types (f32 and f64 alike), so that
    // a swapped, shifted or mistyped field shows.
    let stamp = |k: u64| Stamp {
        tick: 1_000_000_007 + k,
        tick_ns: 9_000_000_000_123 + k,
        sent_ns: 0,
    };
    let mut psd = PsdFrame {
        stamp: stamp(1),
        seen: 0b101101,
        ..PsdFrame::default()
    };
    for (b, v) in psd.volts.iter_mut().enumerate() {
        for (e, x) in v.iter_mut().enumerate() {
            *x = (b * 4 + e) as f32 * 0.25 - 2.5;
        }
    }
    let enc = EncoderFrame {
        stamp: stamp(2),
        counts: [-40_000, 1, -2, 3, 2_000_000_000, -7],
        prismatic: [1, 0],
        gripper: [0, 1],
        latched: 2,
        ..EncoderFrame::default()
    };
    let valves = ValveCommand {
        stamp: stamp(3),
        on_ns: [0, 1, 2_000_000, 3, 4_000_000_000, 5, 6, 7_654_321],
        period_ns: 10_000_000,
        safe: 1,
        ..ValveCommand::default()
    };
    let servos = ServoCommand {
        stamp: stamp(4),
        q_set: [0.1, -0.2, 1.25e-7, 3e-9, -1e300, 2.5],
        qd_ff: [-0.01, 0.02, -0.03, 0.04, -0.05, 123.456],
        hold: 1,
        prismatic: [0, 1],
        gripper: [1, 0],
        ..ServoCommand::default()
    };
    let records = [
        Record::Psd(psd),
        Record::Encoders(enc),
        Record::Valves(valves),
        Record::Servos(servos),
    ];
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("golden");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("golden.bin");
    let mut w = LogWriter::new(std::fs::File::create(&path).unwrap()).unwrap();
    for r in &records {
        w.write(r).unwrap();
    }
    w.flush().unwrap();
    drop(w);
    let want = json!([
        {"PsdFrame": serde_json::to_value(psd).unwrap()},
        {"EncoderFrame": serde_json::to_value(enc).unwrap()},
        {"ValveCommand": serde_json::to_value(valves).unwrap()},
        {"ServoCommand": serde_json::to_value(servos).unwrap()},
    ]);
    (path, want)
}

#[test]
fn the_python_package_decodes_golden_bytes_written_by_rust() {
    let (path, want) = golden();
    assert_eq!(
        check_wire(&["decode", path.to_str().unwrap()]),
        want,
        "decoded by float_rig.log"
    );
}

/// Each wire type's size, by its name in the source.
fn size_by_name(name: &str) -> usize {
    match name {
        "Stamp" => size_of::<Stamp>(),
        "PsdFrame" => size_of::<PsdFrame>(),
        "EncoderFrame" => size_of::<EncoderFrame>(),
        "ValveCommand" => size_of::<ValveCommand>(),
        "ServoCommand" => size_of::<ServoCommand>(),
        other => panic!("no wire type {other}"),
    }
}

#[test]
fn the_c_header_is_generated_from_the_rust_wire_types() {
    let read = |p: &str| std::fs::read_to_string(repo().join(p)).unwrap();
    let header = cheader::generate(
        &read("shared/src/wire/mod.rs"),
        &read("shared/src/wire/boundary.rs"),
        &size_by_name,
        transport::qos(services::HW_PSD),
    );
    let path = repo().join("c/include/float_wire.h");
    if std::env::var_os("FLOAT_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &header).unwrap();
    }
    assert!(
        std::fs::read_to_string(&path).ok().as_deref() == Some(header.as_str()),
        "{} is not what the wire types generate: run FLOAT_BLESS=1 cargo test --test driver",
        path.display()
    );
}

/// `tests/c/check_wire.c` compiled on the committed header (warnings are errors).
fn c_checker() -> PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("check_wire_c");
        let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
        let st = Command::new(&cc)
            .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-O1", "-I"])
            .arg(repo().join("c/include"))
            .arg(repo().join("tests/c/check_wire.c"))
            .arg("-o")
            .arg(&out)
            .status()
            .unwrap_or_else(|e| panic!("{cc}: {e} (a C compiler is needed)"));
        assert!(
            st.success(),
            "tests/c/check_wire.c does not compile on the header"
        );
        out
    })
    .clone()
}

fn run_c(args: &[&str]) -> Value {
    let out = Command::new(c_checker()).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "check_wire (C): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_c_program_on_the_header_has_the_rust_layouts_and_decodes_golden_bytes() {
    assert_eq!(run_c(&["layout"]), rust_layout());
    assert_eq!(run_c(&["constants"]), rust_constants());
    let (path, want) = golden();
    assert_eq!(
        run_c(&["decode", path.to_str().unwrap()]),
        want,
        "decoded through float_wire.h"
    );
}

/// `c/examples/at_rest.c` compiled on the headers (warnings are errors) and linked with
/// the C API's static library, `libfloat_driver.a`, which cargo builds for this crate
/// (a dependency): the newest in the test's own `deps` folder.
fn c_driver() -> PathBuf {
    let deps = std::env::current_exe()
        .unwrap()
        .parent()
        .unwrap()
        .to_path_buf();
    let lib = std::fs::read_dir(&deps)
        .unwrap()
        .flatten()
        .filter(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            n.starts_with("libfloat_driver-") && n.ends_with(".a")
        })
        .max_by_key(|e| e.metadata().and_then(|m| m.modified()).ok())
        .expect("libfloat_driver.a built (cargo test --workspace builds it)")
        .path();
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("at_rest");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let st = Command::new(&cc)
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-O1", "-I"])
        .arg(repo().join("c/include"))
        .arg(repo().join("c/examples/at_rest.c"))
        .arg(&lib)
        // What rustc's `--print native-static-libs` names for this target.
        .args([
            "-lgcc_s",
            "-lutil",
            "-lrt",
            "-lpthread",
            "-lm",
            "-ldl",
            "-lc",
        ])
        .arg("-o")
        .arg(&out)
        .status()
        .unwrap_or_else(|e| panic!("{cc}: {e} (a C compiler is needed)"));
    assert!(st.success(), "c/examples/at_rest.c does not build");
    out
}

#[test]
fn a_c_driver_of_a_robot_at_rest_sees_the_rig_hold_safe() {
    let bin = c_driver();
    let mut list = own_process_list("");
    list += &format!(
        "[[process]]\nname = \"driver\"\ncommand = {:?}\nargs = [\"{{rig}}\", \"300\"]\n\
         role = \"boundary\"\n",
        bin.display().to_string()
    );
    let rig = TestRig::new(
        env!("CARGO_TARGET_TMPDIR"),
        "drv-c",
        &format!("clock = \"lockstep\"\n[boundary]\nsource = \"external\"\n{list}"),
        None,
    );
    let (dir, out) = rig.up("a");
    let log = std::fs::read_to_string(dir.join("driver.log")).unwrap_or_default();
    assert!(
        out.status.success(),
        "{}\n{log}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The driver itself checks every command: valves closed, joints held, none missing.
    assert!(log.contains("at_rest: held safe for 300 ticks"), "{log}");
    assert_eq!(summary(&dir)["outcome"].as_str(), Some("done"));
    println!("C driver: {}", log.trim());
}

/// A recorded lockstep run of the L assembly: its rig and run folder.
fn recorded() -> &'static (TestRig, PathBuf) {
    static RUN: OnceLock<(TestRig, PathBuf)> = OnceLock::new();
    RUN.get_or_init(|| {
        let rig = TestRig::new(
            env!("CARGO_TARGET_TMPDIR"),
            "drv-src",
            "clock = \"lockstep\"",
            None,
        );
        let (dir, out) = rig.up("src");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        (rig, dir)
    })
}

/// A rig whose boundary is the Python replay driver playing `log`, with `policy` and
/// the driver's `extra` arguments.
fn python_driver_rig(tag: &str, log: &Path, policy: &str, extra: &str) -> TestRig {
    let mut list = own_process_list("");
    let script = repo().join("python/examples/replay_driver.py");
    list += &format!(
        "[[process]]\nname = \"driver\"\ncommand = {:?}\n\
         args = [{:?}, \"--rig\", \"{{rig}}\", \"--run-dir\", \"{{run_dir}}\", \"--log\", {:?}{extra}]\n\
         role = \"boundary\"\npolicy = \"{policy}\"\n",
        python().display().to_string(),
        script.display().to_string(),
        log.display().to_string()
    );
    TestRig::new(
        env!("CARGO_TARGET_TMPDIR"),
        tag,
        &format!("clock = \"lockstep\"\n[boundary]\nsource = \"external\"\n{list}"),
        None,
    )
}

#[test]
fn a_python_driver_closes_the_loop_with_the_recorded_commands() {
    let (_, src) = recorded();
    let rig = python_driver_rig("drv-py", &src.join("boundary.bin"), "stop", "");
    let (dir, out) = rig.up("a");
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stderr),
        std::fs::read_to_string(dir.join("driver.log")).unwrap_or_default()
    );
    let d: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("driver_summary.json")).unwrap())
            .unwrap();
    println!("python driver: {d}");
    assert!(d["ticks"].as_u64().unwrap() > 5000, "{d}");
    assert_eq!(d["valves_mismatch"], 0, "{d}");
    assert_eq!(d["servos_mismatch"], 0, "{d}");
    assert_eq!(d["missing"], 0, "{d}");
    assert_eq!(
        std::fs::read(src.join("events.csv")).unwrap(),
        std::fs::read(dir.join("events.csv")).unwrap(),
        "the supervisor decides the same behind the Python driver"
    );
    assert_eq!(summary(&dir)["outcome"].as_str(), Some("done"));
}

#[test]
fn a_python_drivers_death_mid_run_is_handled_by_its_policy() {
    let (_, src) = recorded();
    let rig = python_driver_rig(
        "drv-kill",
        &src.join("boundary.bin"),
        "stop",
        ", \"--pause-at\", \"2000\"",
    );
    let (dir, mut child) = rig.spawn_up("a", &[]);
    let t0 = Instant::now();
    let driver = loop {
        let log = std::fs::read_to_string(dir.join("driver.log")).unwrap_or_default();
        // Hung mid-run (the rig waits for its frames), then killed.
        if log.contains("replay driver: paused at tick 2000") {
            let p = rig
                .processes()
                .into_iter()
                .find(|(_, c)| c.contains("replay_driver.py"));
            break p.expect("the driver's process").0;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120) && child.try_wait().unwrap().is_none(),
            "the driver did not pause at tick 2000: {log}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    float_tests::signal(driver, "KILL");
    let status = child.wait().unwrap();
    assert!(!status.success());
    let s = summary(&dir);
    assert_eq!(s["outcome"].as_str(), Some("died"), "{s:?}");
    assert!(
        s["detail"]
            .as_str()
            .is_some_and(|d| d.starts_with("driver: killed by signal 9")),
        "{s:?}"
    );
    let out = std::fs::read_to_string(rig.dir.join("a.out")).unwrap();
    assert!(out.contains("driver died (killed by signal 9)"), "{out}");
    let order = stop_order(&s);
    assert_eq!(
        order,
        [
            "supervisor",
            "estimator",
            "psd",
            "actuator",
            "driver",
            "recorder"
        ],
        "the rest stopped in order"
    );
    println!("after the driver's kill -9: {}", s["detail"]);
    rig.assert_clean();
}
