//! `float bench` end to end: the real process set in realtime with its timing records,
//! the baselines, the stall detector and the lockstep run, in an iceoryx2 domain of its
//! own. That it completes and writes its files is checked, and the processes' write calls
//! per tick (a count); no timing is asserted.

use std::path::Path;
use std::process::Command;

use float_tests::{float, repo};

#[test]
fn float_bench_completes_and_writes_its_files() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bench");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let domain = format!("fb{}", std::process::id());
    let rig = dir.join("rig.toml");
    std::fs::write(
        &rig,
        format!(
            "scenario = {:?}\ndomain = {domain:?}\n[psd]\ncalibration = {:?}\n",
            repo().join("config/l_assembly.toml").display().to_string(),
            repo()
                .join("config/psd_calibration.toml")
                .display()
                .to_string()
        ),
    )
    .unwrap();
    let out_dir = dir.join("out");
    let out = float(&[
        "bench",
        rig.to_str().unwrap(),
        "--duration",
        "2",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "float bench failed: {}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "summary.csv",
        "samples.csv",
        "ticks.csv",
        "detector.csv",
        "stalls.csv",
        "bench.toml",
        "report.txt",
        "latency_cdf.svg",
        "latency_cdf.png",
        "base_iox_unpinned.csv",
        "base_uds_unpinned.csv",
        "chain.csv",
        "rig/summary.toml",
        "lockstep/summary.toml",
    ] {
        let p = out_dir.join(f);
        let len = std::fs::metadata(&p)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            .len();
        assert!(len > 0, "{} is empty", p.display());
    }
    for p in ["plant", "psd", "estimator", "supervisor", "actuator"] {
        let f = out_dir.join(format!("rig/timing_{p}.bin"));
        assert!(std::fs::metadata(&f).unwrap().len() > 8, "{}", f.display());
    }
    let bench: toml::Table = std::fs::read_to_string(out_dir.join("bench.toml"))
        .unwrap()
        .parse()
        .unwrap();
    assert!(bench["cycles"].as_integer().unwrap() > 0);
    assert!(bench["lockstep_real_time_factor"].as_float().unwrap() > 0.0);
    // The bare five-stage chain ran and took every tick back: the rig's end to end has a
    // ratio to it (a ratio, not a speed: any positive value).
    let chain = std::fs::read_to_string(out_dir.join("chain.csv")).unwrap();
    assert!(chain.lines().count() > 10, "{chain}");
    assert!(bench["e2e_over_chain_p50"].as_float().unwrap() > 0.0);
    assert!(bench["p50_ns"]["chain"].as_integer().unwrap() > 0);
    // Every process's CPU time per tick was recorded.
    for p in ["plant", "psd", "estimator", "supervisor", "actuator"] {
        assert!(
            bench["p50_ns"][format!("cpu_{p}").as_str()]
                .as_integer()
                .unwrap()
                > 0,
            "{p}"
        );
    }
    // Every process's kernel counters per tick were taken; the control path writes
    // nothing on the tick (its records go to the recorder over iceoryx2), the recorder
    // does (a count, not a timing: the same on any machine).
    let per_tick = bench["per_tick"]
        .as_table()
        .expect("per_tick in bench.toml");
    let writes = |p: &str| {
        per_tick
            .get(p)
            .and_then(|t| t["write_calls"].as_float())
            .unwrap_or_else(|| panic!("no per_tick.{p}: {per_tick:?}"))
    };
    for p in ["plant", "psd", "estimator", "supervisor", "actuator"] {
        assert!(writes(p) < 0.05, "{p} writes {} times a tick", writes(p));
    }
    assert!(writes("recorder") > 0.05, "the recorder writes the records");
    assert!(stdout.contains("per tick, from /proc"));
    // Every system call of each stage per tick, from the traced run (`.ci/run` installs
    // strace): each stage at least notifies the next once a tick (a count, not a timing).
    let has_strace = Command::new("strace")
        .arg("-V")
        .output()
        .is_ok_and(|o| o.status.success());
    if has_strace {
        let calls = bench["syscalls_per_tick"]
            .as_table()
            .expect("syscalls_per_tick in bench.toml");
        for p in ["plant", "psd", "estimator", "supervisor", "actuator"] {
            let n = calls.get(p).and_then(|v| v.as_float()).unwrap_or(0.0);
            assert!(n > 0.5, "{p}: {n} system calls a tick ({calls:?})");
        }
        assert!(
            stdout.contains("system calls per tick (strace -c"),
            "{stdout}"
        );
    } else {
        assert!(stdout.contains("system calls per tick: not counted (strace is not installed)"));
    }
    let samples = std::fs::read_to_string(out_dir.join("samples.csv")).unwrap();
    for s in [
        "e2e",
        "hop1",
        "hop5",
        "compute_plant",
        "base_iox_unpinned",
        "base_uds_unpinned",
    ] {
        assert!(
            samples.lines().any(|l| l.starts_with(&format!("{s},"))),
            "no {s} samples"
        );
    }
    assert!(stdout.contains("p99.9") && stdout.contains("real-time factor"));

    // Nothing is left behind: no shared memory of the domain (but iceoryx2's small global
    // management file, kept by design), no process started from the bench's rig files.
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&domain) && !n.ends_with(".global_mgmt"))
                .collect()
        })
        .unwrap_or_default();
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
    let folder = out_dir.to_string_lossy().into_owned();
    let alive: Vec<String> = std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok())
        .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
        .filter(|c| c.contains(&folder))
        .collect();
    assert!(alive.is_empty(), "processes left behind: {alive:?}");
}
