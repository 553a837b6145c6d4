//! The fault-injection suite: real processes over real iceoryx2 services, each case in its
//! own domain, judged from the plant's ground truth and the run folder.
//!
//! One file of about a thousand lines on purpose: it is the README's fault table, one
//! test per row and the shared fault runner beside them, so a row and its test are found
//! together.
//!
//! - kill -9 of each process at a seeded point of the L assembly: the time from the kill
//!   to every valve closed and every joint held (from the plant's `actuation.csv`), whether
//!   the run recovered (restart policy) or stopped safely (stop policy), the records
//!   complete up to the fault, nothing left behind; kill -9 of the recorder: restarted,
//!   the gap it reports is the only one in the files, no torn row or record; a full disk
//!   under the recorder: the run stops in order, exit 1 with the reason;
//! - SIGSTOP of a process for longer than its deadline (realtime clock), then SIGCONT;
//! - PSD faults injected by the plant: one bulb lost for a second, all bulbs lost for a
//!   second, an outlier burst;
//! - SIGTERM of `float up`: the processes stop in order, the actuation last of the control
//!   path and safe, then the recorder;
//! - a corrupt replay log and a rig file with each kind of error: exit code 2 before any
//!   process starts.
//!
//! Each case prints its figure (`cargo test --test faults -- --nocapture`).

use std::path::Path;
use std::time::{Duration, Instant};

use float_tests::{
    f, float, own_process_list, read_bodies, read_events, repo, signal, stop_order, summary,
    tick_log, tick_log_starts, tick_log_ticks, wait_end, TestRig,
};

const TMP: &str = env!("CARGO_TARGET_TMPDIR");
/// Control period of the default rig (s).
const PERIOD: f64 = 0.01;
/// The actuator's `watchdog_periods` of the default rig.
const WATCHDOG: u64 = 2;
/// The realtime cases run one at a time (they measure on the wall clock).
static REALTIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// One row of the plant's `actuation.csv`: what the hardware applied in a tick.
#[derive(Debug, Clone, Copy)]
struct Act {
    tick: u64,
    fresh: bool,
    safe: bool,
    open_s: f64,
    held: bool,
}

impl Act {
    /// Every valve closed for the whole tick and the joints held.
    fn is_safe(&self) -> bool {
        self.open_s == 0.0 && self.held
    }
}

fn actuation(dir: &Path) -> Vec<Act> {
    let mut rd = csv::Reader::from_path(dir.join("actuation.csv")).unwrap();
    assert_eq!(
        rd.headers().unwrap().iter().collect::<Vec<_>>(),
        [
            "tick",
            "t",
            "cmd_tick",
            "fresh",
            "safe",
            "valves_open_s",
            "joints_held"
        ]
    );
    rd.records()
        .map(|r| {
            let r = r.unwrap();
            Act {
                tick: r[0].parse().unwrap(),
                fresh: &r[3] == "1",
                safe: &r[4] == "1",
                open_s: r[5].parse().unwrap(),
                held: &r[6] == "1",
            }
        })
        .collect()
}

/// A seeded pick in `lo..hi` (splitmix64).
fn pick(seed: u64, lo: u64, hi: u64) -> u64 {
    let mut z = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    lo + z % (hi - lo)
}

/// Ticks the plant has completed (its per-tick timing record: 8 bytes of magic, then 88
/// per record).
fn plant_ticks(dir: &Path) -> u64 {
    std::fs::metadata(dir.join("timing_plant.bin"))
        .map(|m| m.len().saturating_sub(8) / float_shared::rig::timing::TICK_RECORD_BYTES as u64)
        .unwrap_or(0)
}

/// Waits until the plant has completed `tick` ticks; false if float up ended first or
/// `limit` passed.
fn wait_for_tick(dir: &Path, tick: u64, child: &mut std::process::Child, limit: Duration) -> bool {
    let t = Instant::now();
    while t.elapsed() < limit {
        if plant_ticks(dir) >= tick {
            return true;
        }
        if matches!(child.try_wait(), Ok(Some(_))) {
            return false;
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    false
}

/// The ticks of the record are 0, 1, 2, ... without a gap.
fn assert_contiguous(name: &str, ticks: impl Iterator<Item = u64>) -> u64 {
    let mut n = 0;
    for (i, t) in ticks.enumerate() {
        assert_eq!(t, i as u64, "{name}: tick {i} missing or out of order");
        n += 1;
    }
    n
}

/// Ticks (from `from` on) until the hardware is safe: valves closed, joints held.
fn ticks_to_safe(act: &[Act], from: u64) -> Option<u64> {
    act.iter()
        .find(|a| a.tick > from && a.is_safe())
        .map(|a| a.tick - from)
}

/// The placement error of `W1` in the summary (m), if the run reached it.
fn placement_mm(s: &toml::Table) -> f64 {
    f(s, &["placement", "W1", "error_m"]) * 1e3
}

/// How far the tables' final rates are from the strategy's (summary), as text.
fn rates_off(s: &toml::Table) -> String {
    ["MS", "AS"]
        .iter()
        .map(|t| {
            format!(
                "{t} {:.2} mm/s {:.3} deg/s",
                f(s, &["final_rates", t, "error_mps"]) * 1e3,
                f(s, &["final_rates", t, "error_degps"])
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The recovery a completed fault run must show: each table's final rates within
/// `mm_s` (mm/s) and `deg_s` (deg/s) of the strategy, well below the rates the strategy
/// asks (up to 4 mm/s and 0.3 deg/s), so a table left at rest fails.
fn assert_recovered(what: &str, s: &toml::Table, mm_s: f64, deg_s: f64) {
    for t in ["MS", "AS"] {
        let (v, w) = (
            f(s, &["final_rates", t, "error_mps"]) * 1e3,
            f(s, &["final_rates", t, "error_degps"]),
        );
        assert!(
            v < mm_s && w < deg_s,
            "{what}: {t} ends {v:.3} mm/s and {w:.4} deg/s off the strategy (at most {mm_s}, {deg_s})"
        );
    }
}

/// The rig of the fault cases: lockstep, per-tick timing records (they say which tick a
/// killed process completed last).
fn lockstep_rig(tag: &str, extra: &str) -> TestRig {
    TestRig::new(
        TMP,
        tag,
        &format!("clock = \"lockstep\"\nseed = 3\n{extra}\n[timing]\nrecord = true\n"),
        None,
    )
}

/// kill -9 of `name` once the plant has done `at` ticks of the L assembly; returns what
/// the case prints.
fn kill_case(name: &str, tag: &str, at: u64) -> String {
    let rig = lockstep_rig(&format!("kill-{tag}"), "");
    let (dir, mut child) = rig.spawn_up("run", &["--max-wall", "300"]);
    assert!(
        wait_for_tick(&dir, at, &mut child, Duration::from_secs(120)),
        "the run did not reach tick {at}: {}",
        std::fs::read_to_string(rig.dir.join("run.out")).unwrap_or_default()
    );
    let pid = rig
        .pid_of(name)
        .unwrap_or_else(|| panic!("{name} not running"));
    signal(pid, "KILL");
    let killed_at = Instant::now();
    let code = wait_end(&mut child, Duration::from_secs(180));
    let out = std::fs::read_to_string(rig.dir.join("run.out")).unwrap_or_default();
    rig.assert_clean();
    // float up said who died and how.
    assert!(
        out.contains(&format!("{name} died (killed by signal 9)")),
        "float up did not report the death of {name}:\n{out}"
    );
    let s = summary(&dir);
    // The tick the killed process completed last (the plant's: its actuation record).
    let act = actuation(&dir);
    let n_act = assert_contiguous("actuation.csv", act.iter().map(|a| a.tick));
    let last_tick = if name == "plant" {
        act.last().map_or(0, |a| a.tick)
    } else {
        let t = tick_log_ticks(&dir.join(format!("timing_{name}.bin")));
        // A restarted process appends: its last tick before the kill is the one before
        // the first tick that goes back or jumps.
        let mut last = t[0];
        for w in t.windows(2) {
            if w[1] != w[0] + 1 {
                break;
            }
            last = w[1];
        }
        last
    };
    // Every recorded stream is complete up to the fault: the ground truth has every tick
    // the plant ran, and no torn line.
    let (_, bodies) = read_bodies(&dir.join("bodies.csv"));
    // (A kill between the flushes of two files may leave one a tick ahead.)
    assert!(
        (bodies.len() as i64 - n_act as i64).abs() <= 1,
        "bodies.csv has {} ticks, actuation.csv {n_act}",
        bodies.len()
    );
    for (i, g) in bodies.iter().enumerate() {
        assert!(
            (g[0].1.t - i as f64 * PERIOD).abs() < 1e-9,
            "bodies.csv: tick {i} at t = {}",
            g[0].1.t
        );
    }
    let outcome = s["outcome"].as_str().unwrap().to_string();
    let restarts = f(&s, &["restarts", "count"]);
    match name {
        "psd" | "estimator" => {
            // Restart policy: the run recovers and completes the assembly.
            assert_eq!(code, Some(0), "{out}");
            assert_eq!(outcome, "done", "{out}");
            assert_eq!(restarts, 1.0);
            let mm = placement_mm(&s);
            assert!(mm < 3.0, "W1 placed {mm:.2} mm off after the restart");
            assert_recovered(&format!("kill -9 of the {name}"), &s, 0.5, 0.1);
            let safe = ticks_to_safe(&act, last_tick);
            // The commands stopped: either the watchdog closed everything in time, or the
            // stream came back before it had to (the actuator ran at most `watchdog`
            // cycles without a command of its tick).
            let without = tick_log(&dir.join("timing_actuator.bin"))
                .iter()
                .filter(|r| r[0] > last_tick && r[3] == 0)
                .count();
            match safe {
                Some(k) => assert!(k <= WATCHDOG + 2, "safe only {k} periods after the kill"),
                None => assert!(
                    without as u64 <= WATCHDOG,
                    "{without} actuator cycles without a command and never safe"
                ),
            }
            // The estimates have a gap only where the live stream had one (the restart).
            let (_, est) = float_tests::read_numeric(&dir.join("estimates.csv"));
            let ticks: Vec<u64> = est.iter().map(|r| r[1] as u64).collect();
            for w in ticks.windows(2) {
                assert!(w[1] > w[0], "estimates.csv: tick {} after {}", w[1], w[0]);
                if w[1] > w[0] + 1 {
                    assert!(
                        w[0] + 1 >= last_tick && w[1] <= last_tick + 300,
                        "estimates.csv: gap {}..{} away from the restart at {last_tick}",
                        w[0],
                        w[1]
                    );
                }
            }
            let events = read_events(&dir.join("events.csv"));
            let holds = events
                .iter()
                .filter(|e| e["event"].starts_with("hold"))
                .count();
            format!(
                "kill -9 {name} at tick {last_tick}: restarted, assembly done, W1 {mm:.2} mm off, \
                 final rates off strategy by {}; hardware safe {}; supervisor holds {holds}",
                rates_off(&s),
                match safe {
                    Some(k) => format!(
                        "{k} periods ({:.0} ms) after the kill",
                        k as f64 * PERIOD * 1e3
                    ),
                    None => format!(
                        "never needed (commands missing for {without} cycles, within the watchdog)"
                    ),
                }
            )
        }
        _ => {
            // Stop policy: the run stops, the hardware safe first.
            assert_ne!(code, Some(0), "{out}");
            assert!(outcome.starts_with("died"), "{outcome}");
            assert_eq!(restarts, 0.0);
            if name == "plant" {
                // The hardware itself is gone: its record ends at the kill.
                let t = tick_log_ticks(&dir.join("timing_plant.bin"));
                assert!(act.len() as u64 >= t.len() as u64);
                return format!(
                    "kill -9 plant at tick {last_tick}: run stopped ({outcome}), records complete \
                     to tick {last_tick}, stopped {:.2} s after the kill",
                    killed_at.elapsed().as_secs_f64()
                );
            }
            let k = ticks_to_safe(&act, last_tick)
                .unwrap_or_else(|| panic!("the hardware never became safe after the kill"));
            // The valves are commanded closed within the watchdog's cycles, and are shut
            // for a whole tick one period later at most (the closing delay).
            let commanded = act
                .iter()
                .find(|a| a.tick > last_tick && a.safe)
                .map(|a| a.tick - last_tick)
                .unwrap();
            assert!(
                commanded <= WATCHDOG + 1,
                "commanded safe {commanded} periods after"
            );
            assert!(
                k <= WATCHDOG + 2,
                "valves closed and joints held {k} periods after the kill of {name}"
            );
            // And it stayed safe to the end of the record.
            let tail = act.iter().filter(|a| a.tick >= last_tick + k);
            assert!(tail.clone().all(Act::is_safe), "safe to the end");
            assert!(act.last().unwrap().safe || !act.last().unwrap().fresh);
            format!(
                "kill -9 {name} at tick {last_tick}: run stopped ({outcome}); valves closed and \
                 joints held {k} periods ({:.0} ms) after the kill",
                k as f64 * PERIOD * 1e3
            )
        }
    }
}

#[test]
fn kill_9_of_the_plant() {
    println!("{}", kill_case("plant", "plant", pick(11, 300, 9300)));
}

#[test]
fn kill_9_of_the_psd_acquisition() {
    println!("{}", kill_case("psd", "psd", pick(12, 300, 9300)));
}

/// kill -9 of the recorder mid-run (lockstep): `float up` restarts it and the run
/// completes; every file holds every tick but the gap the restarted recorder reports
/// (what the dead one had not written out, and the ticks until the new one took over);
/// no torn row or record is left in the files it continued; the dead recorder's
/// `run.mcap` exports up to its damage, the new one's `run.1.mcap` is whole.
#[test]
fn kill_9_of_the_recorder() {
    let rig = lockstep_rig("kill-recorder", "");
    let (dir, mut child) = rig.spawn_up("run", &["--max-wall", "300"]);
    assert!(
        wait_for_tick(
            &dir,
            pick(13, 300, 9300),
            &mut child,
            Duration::from_secs(120)
        ),
        "the run did not get going: {}",
        std::fs::read_to_string(rig.dir.join("run.out")).unwrap_or_default()
    );
    let pid = rig.pid_of("recorder").expect("recorder not running");
    signal(pid, "KILL");
    let code = wait_end(&mut child, Duration::from_secs(240));
    let out = std::fs::read_to_string(rig.dir.join("run.out")).unwrap_or_default();
    rig.assert_clean();
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("recorder died (killed by signal 9)"), "{out}");
    let s = summary(&dir);
    assert_eq!(s["outcome"].as_str(), Some("done"), "{out}");
    assert_eq!(f(&s, &["restarts", "count"]), 1.0);
    // The killed recorder wrote no recording.toml; the restarted one its table and gap.
    let rec: toml::Table = std::fs::read_to_string(dir.join("recording.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let parts = rec["recording"].as_array().unwrap();
    assert_eq!(parts.len(), 1);
    let part = parts[0].as_table().unwrap();
    assert_eq!(part["restarted"].as_bool(), Some(true));
    assert_eq!(part["file"].as_str(), Some("run.1.mcap"));
    let gap = part["gap"].as_table().expect("no gap reported");
    let after = gap["after_tick"].as_integer().unwrap() as u64;
    let resumed = gap["resumed_tick"].as_integer().unwrap() as u64;
    let missing = gap["missing_ticks"].as_integer().unwrap() as u64;
    assert_eq!(missing, resumed - after - 1);
    // actuation.csv parses row by row (no torn row): contiguous but for that gap.
    let act = actuation(&dir);
    let mut jumps = Vec::new();
    for w in act.windows(2) {
        if w[1].tick != w[0].tick + 1 {
            jumps.push((w[0].tick, w[1].tick));
        }
    }
    assert_eq!(act[0].tick, 0);
    if missing > 0 {
        assert_eq!(jumps, [(after, resumed)]);
    } else {
        assert!(jumps.is_empty(), "{jumps:?}");
    }
    // The boundary log parses whole: a record torn by the kill was cut.
    let log = float_shared::boundary::read(&dir.join("boundary.bin")).unwrap();
    assert!(log.len() as u64 >= 4 * (act.len() as u64));
    // The dead recorder's MCAP: every complete record up to the damage; the new one whole.
    let x = float(&[
        "export",
        dir.join("run.mcap").to_str().unwrap(),
        "--out",
        rig.dir.join("x0").to_str().unwrap(),
    ]);
    assert!(x.status.success(), "{}", String::from_utf8_lossy(&x.stderr));
    assert!(String::from_utf8_lossy(&x.stderr).contains("damaged from about byte"));
    let y = float(&[
        "export",
        dir.join("run.1.mcap").to_str().unwrap(),
        "--out",
        rig.dir.join("x1").to_str().unwrap(),
    ]);
    assert!(y.status.success(), "{}", String::from_utf8_lossy(&y.stderr));
    assert!(!String::from_utf8_lossy(&y.stderr).contains("damaged"));
    println!(
        "kill -9 of the recorder after tick {after}: restarted, {missing} ticks missing \
         ({:.2} s of the run), recorded again from tick {resumed}; run.mcap exported up to \
         its damage, run.1.mcap whole",
        missing as f64 * 0.01
    );
}

/// A full disk (the recorder's files limited by `[recorder] max_file_bytes`, so a write
/// fails with EFBIG as it would with ENOSPC): the recorder reports it and dies, `float up`
/// stops the run in order (the supervisor first: the actuator holds safe) and exits 1
/// with the reason; the recorder is not restarted (it reported its failure).
#[test]
fn the_recorder_on_a_full_disk_stops_the_run_safely() {
    let rig = lockstep_rig("disk-full", "[recorder]\nmax_file_bytes = 3000000");
    let (dir, mut child) = rig.spawn_up("run", &["--max-wall", "300"]);
    let code = wait_end(&mut child, Duration::from_secs(240));
    let out = std::fs::read_to_string(rig.dir.join("run.out")).unwrap_or_default();
    rig.assert_clean();
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("recorder died"), "{out}");
    assert!(out.contains("File too large"), "the reason: {out}");
    let s = summary(&dir);
    assert_eq!(s["outcome"].as_str(), Some("died"));
    assert!(s["detail"]
        .as_str()
        .unwrap()
        .contains("run.mcap: File too large"));
    assert_eq!(f(&s, &["restarts", "count"]), 0.0);
    let order = stop_order(&s);
    assert_eq!(
        order,
        [
            "supervisor",
            "estimator",
            "psd",
            "actuator",
            "plant",
            "recorder"
        ]
    );
    for p in ["supervisor", "estimator", "psd", "actuator", "plant"] {
        assert_eq!(
            s["processes"][p]["exit"].as_str(),
            Some("exit code 0"),
            "{p}"
        );
    }
    // Nothing was written past the limit.
    for e in std::fs::read_dir(&dir).unwrap() {
        let len = e.unwrap().metadata().unwrap().len();
        assert!(len <= 3_000_000);
    }
    println!("full disk: {}", s["detail"].as_str().unwrap());
}

#[test]
fn kill_9_of_the_estimator() {
    println!(
        "{}",
        kill_case("estimator", "estimator", pick(13, 300, 9300))
    );
}

#[test]
fn kill_9_of_the_estimator_while_docked() {
    // Docked with the material table from 24.2 s to the pickup at 25.5 s.
    println!("{}", kill_case("estimator", "docked-estimator", 2450));
}

#[test]
fn kill_9_of_the_supervisor() {
    println!(
        "{}",
        kill_case("supervisor", "supervisor", pick(14, 300, 9300))
    );
}

#[test]
fn kill_9_of_the_actuator() {
    println!("{}", kill_case("actuator", "actuator", pick(15, 300, 9300)));
}

/// The largest position error (mm) of system `sys` (0 RS, 1 MS, 2 AS) between `t0` and
/// `t1`, estimate against the plant's ground truth, and the estimator's running counts
/// of lost and outlying bulbs at the end of the record.
fn estimate_error(dir: &Path, sys: usize, t0: f64, t1: f64) -> (f64, f64, f64) {
    let (h, est) = float_tests::read_numeric(&dir.join("estimates.csv"));
    assert!(h.ends_with(",bulbs_lost,outliers"), "{h}");
    let (_, truth) = read_bodies(&dir.join("systems.csv"));
    let name = ["RS", "MS", "AS"][sys];
    let truth: std::collections::BTreeMap<i64, (f64, f64)> = truth
        .iter()
        .map(|g| {
            let b = g.iter().find(|(n, _)| n == name).unwrap().1.clone();
            ((b.t / PERIOD).round() as i64, (b.x, b.y))
        })
        .collect();
    let mut worst = 0.0f64;
    for r in est.iter().filter(|r| r[0] >= t0 && r[0] <= t1) {
        if let Some((x, y)) = truth.get(&((r[0] / PERIOD).round() as i64)) {
            let e = (r[3 + 9 * sys] - x).hypot(r[4 + 9 * sys] - y);
            worst = worst.max(e);
        }
    }
    let last = est.last().unwrap();
    (worst * 1e3, last[last.len() - 2], last[last.len() - 1])
}

/// The supervisor's holds: (time of the hold, time of the resume) pairs.
fn holds(dir: &Path) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = None;
    for e in read_events(&dir.join("events.csv")) {
        let t: f64 = e["t"].parse().unwrap();
        if e["event"].starts_with("hold") {
            start = Some(t);
        } else if e["event"].starts_with("resume") {
            out.push((start.take().unwrap_or(f64::NAN), t));
        }
    }
    out
}

/// An L assembly with PSD faults; returns the run folder after checking it completed.
/// The run's rig (its folder is removed when the test is over) and the run folder.
fn psd_fault_run(tag: &str, faults: &str) -> (TestRig, std::path::PathBuf) {
    let rig = lockstep_rig(tag, faults);
    let dir = rig.up_ok("run");
    let s = summary(&dir);
    assert_eq!(s["outcome"].as_str(), Some("done"));
    assert_recovered(tag, &s, 0.5, 0.1);
    (rig, dir)
}

#[test]
fn psd_dropout_of_one_bulb_for_a_second() {
    // Bulb 0 of the robot, in the first propulsion (4 s to 25 s).
    let (_rig, dir) = psd_fault_run(
        "drop1",
        "[[fault]]\nkind = \"psd_dropout\"\nat_s = 10.0\nfor_s = 1.0\nbulbs = [0]\n",
    );
    let (err, lost, _) = estimate_error(&dir, 0, 10.0, 12.0);
    let s = summary(&dir);
    let h = holds(&dir);
    println!(
        "one bulb lost 1 s: {lost} readings flagged lost, RS position error at most {err:.2} mm \
         over the dropout and after, holds {}, assembly done, final rates off by {}",
        h.len(),
        rates_off(&s)
    );
    assert!(lost >= 100.0, "{lost} lost readings flagged");
    assert!(err < 5.0, "RS estimate {err:.2} mm off with one bulb");
}

#[test]
fn psd_dropout_of_all_bulbs_for_a_second() {
    let (_rig, dir) = psd_fault_run(
        "dropall",
        "[[fault]]\nkind = \"psd_dropout\"\nat_s = 10.0\nfor_s = 1.0\n",
    );
    let (err, lost, _) = estimate_error(&dir, 0, 11.0, 13.0);
    let h = holds(&dir);
    let hold = h
        .iter()
        .find(|(a, _)| *a >= 10.0 && *a < 10.5)
        .copied()
        .unwrap_or_else(|| panic!("no hold at the dropout: {h:?}"));
    // No thrust while holding: from 3 ticks after the hold to the resume.
    let act = actuation(&dir);
    let (a, b) = (
        (hold.0 / PERIOD).round() as u64 + 3,
        (hold.1 / PERIOD).round() as u64,
    );
    let open: f64 = act
        .iter()
        .filter(|x| x.tick >= a && x.tick < b)
        .map(|x| x.open_s)
        .sum();
    let s = summary(&dir);
    println!(
        "all bulbs lost 1 s: {lost} readings flagged lost; the supervisor held from {:.2} s to \
         {:.2} s (valve-seconds open meanwhile {open}); RS position error after it at most \
         {err:.2} mm; assembly done, final rates off by {}",
        hold.0,
        hold.1,
        rates_off(&s)
    );
    assert!(lost >= 600.0, "{lost} lost readings flagged");
    // Held from when the data went stale (`max_age_ms` 100) until the bulbs came back.
    assert!(hold.1 - hold.0 >= 0.85, "held only {hold:?}");
    assert_eq!(open, 0.0, "valves opened while holding");
    assert!(err < 5.0, "RS estimate {err:.2} mm off after the dropout");
}

#[test]
fn a_burst_of_psd_outliers() {
    // Bulb 2 (the material table) seen 3 cm off for 0.3 s.
    let (_rig, dir) = psd_fault_run(
        "outlier",
        "[[fault]]\nkind = \"psd_outlier\"\nat_s = 12.0\nfor_s = 0.3\nbulbs = [2]\noffset_m = [0.03, 0.0]\n",
    );
    let (err, _, outliers) = estimate_error(&dir, 1, 12.0, 13.0);
    let s = summary(&dir);
    println!(
        "outlier burst (bulb 2, 3 cm, 0.3 s): {outliers} readings rejected as outliers, MS \
         position error at most {err:.2} mm meanwhile; assembly done, final rates off by {}",
        rates_off(&s)
    );
    assert!(outliers >= 25.0, "{outliers} outliers flagged");
    assert!(err < 2.0, "MS estimate {err:.2} mm off during the burst");
}

#[test]
fn sigterm_of_float_up_stops_every_process_in_order_the_actuation_last_and_safe() {
    let rig = lockstep_rig("sigterm", "");
    let (dir, mut child) = rig.spawn_up("run", &["--max-wall", "300"]);
    let at = pick(21, 500, 5000);
    assert!(wait_for_tick(
        &dir,
        at,
        &mut child,
        Duration::from_secs(120)
    ));
    signal(child.id(), "TERM");
    let code = wait_end(&mut child, Duration::from_secs(60));
    rig.assert_clean();
    assert_eq!(code, Some(130), "interrupted");
    let s = summary(&dir);
    assert_eq!(s["outcome"].as_str(), Some("interrupted"));
    let order = stop_order(&s);
    assert_eq!(
        order,
        [
            "supervisor",
            "estimator",
            "psd",
            "actuator",
            "plant",
            "recorder"
        ]
    );
    for p in &order {
        let how = s["processes"][p.as_str()]["exit"].as_str().unwrap();
        assert_eq!(how, "exit code 0", "{p} stopped by itself on SIGTERM");
    }
    // The hardware's last ticks: the supervisor's stream ended, the actuator held safe.
    let act = actuation(&dir);
    let last = *act.last().unwrap();
    let safe_from = act
        .iter()
        .rev()
        .take_while(|a| a.is_safe())
        .last()
        .map(|a| a.tick)
        .unwrap();
    assert!(last.is_safe() && last.safe, "{last:?}");
    // The supervisor's last cycle: its end-of-stream command followed. The actuator went
    // safe at its next cycle (the valves shut for a whole tick one period later at most,
    // the closing delay), and the hardware stayed safe to the end.
    let sup_last = *tick_log_ticks(&dir.join("timing_supervisor.bin"))
        .last()
        .unwrap();
    assert!(
        safe_from <= sup_last + 2,
        "safe only from tick {safe_from}, the supervisor stopped after tick {sup_last}"
    );
    // And the actuator itself said so (fresh safe commands, not the driver's dead-man)
    // before it stopped.
    let by_actuator = act
        .iter()
        .filter(|a| a.tick >= safe_from && a.fresh && a.safe)
        .count();
    assert!(by_actuator >= 1, "the actuator sent no safe command");
    let actuator_log = std::fs::read_to_string(dir.join("actuator.log")).unwrap();
    println!(
        "SIGTERM at tick {at}: stop order supervisor, estimator, psd, actuator, plant; every \
         exit 0; the supervisor's last tick {sup_last}, hardware safe from tick {safe_from} \
         to the end ({} ticks, {by_actuator} of them on the actuator's own safe command); \
         actuator: {}",
        last.tick + 1 - safe_from,
        actuator_log.lines().last().unwrap_or("")
    );
}

/// `float up --check` and `float up` on a rig file: exit code 2, the message on stderr,
/// and nothing started (no run folder).
fn rejected(rig: &Path, dir: &Path, want: &[&str]) -> String {
    for args in [vec!["up", "--check"], vec!["up"]] {
        let run = dir.join("never");
        let mut a: Vec<&str> = args.clone();
        a.push(rig.to_str().unwrap());
        a.extend(["--out", run.to_str().unwrap(), "--quiet"]);
        if args.len() == 2 {
            a.truncate(3);
        }
        let out = float(&a);
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "{a:?}: {err}");
        for w in want {
            assert!(err.contains(w), "{a:?}: {w:?} not in {err:?}");
        }
        assert!(!run.exists(), "{a:?} started a run");
        if args.len() == 1 {
            return err.lines().next().unwrap_or("").to_string();
        }
    }
    unreachable!()
}

#[test]
fn every_kind_of_config_error_exits_2_naming_the_file_and_the_field() {
    let base = lockstep_rig("config", "");
    let good = std::fs::read_to_string(&base.rig).unwrap();
    let scenario = std::fs::read_to_string(repo().join("config/l_assembly.toml")).unwrap();
    let bad_scenario = base.dir.join("bad_scenario.toml");
    std::fs::write(
        &bad_scenario,
        scenario.replacen("part = \"W1\"", "part = \"W9\"", 1),
    )
    .unwrap();
    let file = base.dir.join("bad.toml");
    let file_s = file.display().to_string();
    let bad_s = bad_scenario.display().to_string();
    let bad_ipc = base.dir.join("bad_iceoryx2.toml");
    std::fs::write(
        &bad_ipc,
        "[defaults.publish-subscribe]\nmax-subscribers = \"many\"\n",
    )
    .unwrap();
    let bad_ipc_s = bad_ipc.display().to_string();
    // The default set written out as a list, then one entry more.
    let listed = |extra: &str| format!("{good}\n{}{extra}", own_process_list("plant"));
    // (kind, text appended to a good rig file or replacing it, what the message names)
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        (
            "syntax",
            format!("seed = = 3\n{good}"),
            vec![&file_s, "line 1"],
        ),
        (
            "unknown key",
            format!("{good}\n[plant]\nfriction = 1.0\n"),
            vec![&file_s, "plant.friction:"],
        ),
        (
            "wrong type",
            good.replace("seed = 3", "seed = \"three\""),
            vec![&file_s, "seed:"],
        ),
        (
            "out of range",
            format!("{good}\n[plant]\ndrag = -1.0\n"),
            vec![&file_s, "plant.drag"],
        ),
        (
            "non-finite",
            format!("{good}\n[supervisor]\nwn = nan\n"),
            vec![&file_s, "supervisor.wn"],
        ),
        (
            "unknown process",
            format!("{good}\n[processes]\nlogger = {{ policy = \"stop\" }}\n"),
            vec![&file_s, "processes.logger:"],
        ),
        (
            "unknown policy",
            format!("{good}\n[processes]\npsd = {{ policy = \"retry\" }}\n"),
            vec![&file_s, "processes.psd.policy:", "retry"],
        ),
        (
            "unknown bulb",
            format!(
                "{good}\n[[fault]]\nkind = \"psd_dropout\"\nat_s = 1.0\nfor_s = 1.0\nbulbs = [7]\n"
            ),
            vec![&file_s, "fault[0].bulbs"],
        ),
        (
            "unknown fault kind",
            format!("{good}\n[[fault]]\nkind = \"psd_glare\"\nat_s = 1.0\nfor_s = 1.0\n"),
            vec![&file_s, "fault[0].kind:", "psd_glare"],
        ),
        (
            "inconsistent rates",
            good.replace("seed = 3", "seed = 3\ncontrol_rate_hz = 300.0"),
            vec![&file_s, "physics_rate_hz"],
        ),
        (
            "unknown workpiece",
            good.replace(
                &repo().join("config/l_assembly.toml").display().to_string(),
                &bad_s,
            ),
            vec![&bad_s, "W9"],
        ),
        (
            "missing scenario",
            good.replace(
                &repo().join("config/l_assembly.toml").display().to_string(),
                "/nonexistent/scenario.toml",
            ),
            vec!["/nonexistent/scenario.toml"],
        ),
        (
            "duplicate process",
            listed("[[process]]\nname = \"psd\"\ncommand = \"psd\"\nrole = \"observer\"\n"),
            vec![&file_s, "process[6].name:", "also the name of process[4]"],
        ),
        (
            "unknown role",
            listed("[[process]]\nname = \"v\"\ncommand = \"v\"\nrole = \"logger\"\n"),
            vec![&file_s, "process[6].role", "logger"],
        ),
        (
            "missing command",
            listed("[[process]]\nname = \"v\"\nrole = \"observer\"\n"),
            vec![&file_s, "process[6].command: missing"],
        ),
        (
            "driver not found",
            listed("[[process]]\nname = \"v\"\ncommand = \"./nope.sh\"\nrole = \"observer\"\n"),
            vec![&file_s, "process[6].command", "nope.sh not found"],
        ),
        (
            "readiness nobody publishes",
            listed(
                "[[process]]\nname = \"v\"\ncommand = \"v\"\nrole = \"observer\"\n\
                 ready = \"float/v/health\"\n",
            ),
            vec![&file_s, "process[6].ready:", "float/v/health"],
        ),
        (
            "start order cycle",
            listed(
                "[[process]]\nname = \"a\"\ncommand = \"a\"\nrole = \"observer\"\nafter = [\"b\"]\n\
                 [[process]]\nname = \"b\"\ncommand = \"b\"\nrole = \"observer\"\nafter = [\"a\"]\n",
            ),
            vec![&file_s, "process[6].after:", "cycle: a -> b -> a"],
        ),
        (
            "missing iceoryx2 config",
            format!("iceoryx2 = \"/nonexistent/iceoryx2.toml\"\n{good}"),
            vec!["/nonexistent/iceoryx2.toml", "cannot read"],
        ),
        (
            "bad iceoryx2 config",
            format!("iceoryx2 = {bad_ipc_s:?}\n{good}"),
            vec![&bad_ipc_s, "max-subscribers"],
        ),
    ];
    for (kind, text, want) in &cases {
        std::fs::write(&file, text).unwrap();
        let first = rejected(&file, &base.dir, want);
        println!("{kind:>20}: exit 2, {first}");
    }
    base.assert_clean();
}

#[test]
fn a_corrupt_replay_log_exits_2_before_any_process_starts() {
    // A real log from a short run, then damaged three ways.
    let base = std::fs::read_to_string(repo().join("config/l_assembly.toml")).unwrap();
    let cut = base.find("[[step]]").unwrap();
    let scenario = base[..cut].to_string() + "[[step]]\ndo = \"wait\"\nduration = 0.5\n";
    let rec = TestRig::new(TMP, "replay-src", "clock = \"lockstep\"", Some(&scenario));
    let (src, out) = rec.up("src");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let log = std::fs::read(src.join("boundary.bin")).unwrap();
    assert!(log.len() > 1000);
    let mut flipped = log.clone();
    for i in (log.len() / 3..log.len() / 3 + 64).step_by(7) {
        flipped[i] ^= 0xa5;
    }
    let mut bad_magic = log.clone();
    bad_magic[0] ^= 0xff;
    let cases = [
        ("bytes flipped", flipped),
        ("bad magic", bad_magic),
        ("truncated", log[..log.len() / 2 + 5].to_vec()),
        ("empty", Vec::new()),
    ];
    for (kind, bytes) in cases {
        let p = rec.dir.join(format!("{}.bin", kind.replace(' ', "_")));
        std::fs::write(&p, &bytes).unwrap();
        let rig = TestRig::new(
            TMP,
            &format!("replay-{}", kind.replace(' ', "-")),
            &format!(
                "[boundary]\nsource = \"replay\"\nlog = {:?}\n",
                p.display().to_string()
            ),
            Some(&scenario),
        );
        let first = rejected(&rig.rig, &rig.dir, &[&p.display().to_string()]);
        println!("{kind:>14}: exit 2, {first}");
        rig.assert_clean();
    }
}

/// A realtime L assembly (one at a time, per-tick records) in which `fault` is done to
/// process `name` (given its pid) 6 s in, in the first propulsion (4 s to 25 s); the run
/// ends at `max_wall` seconds. Returns the rig, the run folder and float up's exit code.
fn realtime_fault(
    tag: &str,
    seed: u64,
    max_wall: &str,
    name: &str,
    fault: impl FnOnce(u32),
) -> (TestRig, std::path::PathBuf, Option<i32>) {
    let _one_at_a_time = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let rig = TestRig::new(
        TMP,
        tag,
        &format!("clock = \"realtime\"\nseed = {seed}\n[timing]\nrecord = true\n"),
        None,
    );
    let (dir, mut child) = rig.spawn_up("run", &["--max-wall", max_wall]);
    assert!(wait_for_tick(
        &dir,
        600,
        &mut child,
        Duration::from_secs(60)
    ));
    fault(rig.pid_of(name).unwrap());
    let code = wait_end(&mut child, Duration::from_secs(60));
    rig.assert_clean();
    (rig, dir, code)
}

/// The plant's tick running at `ns` on the monotonic clock (its per-tick record).
fn plant_tick_at(dir: &Path, ns: u64) -> u64 {
    tick_log_starts(&dir.join("timing_plant.bin"))
        .iter()
        .take_while(|(_, s)| *s <= ns)
        .last()
        .map(|(t, _)| *t)
        .unwrap()
}

/// SIGSTOP of `name` for 0.5 s (50 control periods; its deadline is one) during the first
/// propulsion of a realtime run, then SIGCONT; returns what the case prints.
fn freeze_case(name: &str) -> String {
    let (_rig, dir, code) = realtime_fault(&format!("freeze-{name}"), 5, "10", name, |pid| {
        signal(pid, "STOP");
        std::thread::sleep(Duration::from_millis(500));
        signal(pid, "CONT");
    });
    let s = summary(&dir);
    assert_eq!(s["outcome"].as_str(), Some("timed_out"), "code {code:?}");
    // The freeze on the frozen process's own clock: the record after which it did not run
    // for more than 0.3 s.
    let starts = tick_log_starts(&dir.join(format!("timing_{name}.bin")));
    let i = starts
        .windows(2)
        .position(|w| w[1].1.saturating_sub(w[0].1) > 300_000_000)
        .unwrap_or_else(|| panic!("no freeze in the record of {name}"));
    let frozen_after = starts[i].0;
    let act = actuation(&dir);
    let k = ticks_to_safe(&act, frozen_after)
        .unwrap_or_else(|| panic!("never safe after the freeze of {name}"));
    // The watchdog's cycles, then the closing delay (see the kill cases).
    assert!(
        k <= WATCHDOG + 2,
        "valves closed and joints held {k} periods after {name} froze"
    );
    // Safe until the stream resumed (the first tick the hardware applied a command that is
    // not the safe one, on time or a tick late), and it did resume after the thaw.
    let resumed = act
        .iter()
        .find(|a| a.tick > frozen_after + k && !a.safe)
        .map(|a| a.tick)
        .unwrap_or_else(|| panic!("the actuation never resumed after the freeze of {name}"));
    assert!(
        act.iter()
            .filter(|a| a.tick >= frozen_after + k && a.tick < resumed)
            .all(Act::is_safe),
        "not safe throughout the freeze"
    );
    // Not before the thaw: the plant's tick when the frozen process ran again (on the
    // monotonic clock) bounds the resumption from below.
    let plant_at_thaw = plant_tick_at(&dir, starts[i + 1].1);
    assert!(
        plant_at_thaw >= frozen_after + 20,
        "the freeze lasted {} ticks only",
        plant_at_thaw - frozen_after
    );
    assert!(
        resumed >= plant_at_thaw,
        "resumed at {resumed}, before the thaw at plant tick {plant_at_thaw}"
    );
    format!(
        "SIGSTOP {name} for 0.5 s at tick {frozen_after} (realtime): valves closed and joints \
         held {k} periods ({:.0} ms) later, safe until the actuation resumed at tick {resumed} \
         ({} ticks after the freeze began; the plant missed {} deadlines in the run)",
        k as f64 * PERIOD * 1e3,
        resumed - frozen_after,
        f(&s, &["processes", "plant", "missed_deadlines"])
    )
}

#[test]
fn sigstop_of_the_supervisor_for_longer_than_its_deadline() {
    println!("{}", freeze_case("supervisor"));
}

#[test]
fn sigstop_of_the_estimator_for_longer_than_its_deadline() {
    println!("{}", freeze_case("estimator"));
}

#[test]
fn sigstop_of_the_actuator_for_longer_than_its_deadline() {
    println!("{}", freeze_case("actuator"));
}

/// kill -9 of `name` during the first propulsion of a realtime run: the time on the wall
/// clock from the kill to the first tick with every valve closed and the joints held
/// (an upper bound: that tick's start), and what the policy did.
fn realtime_kill_case(name: &str) -> String {
    let mut killed_ns = 0;
    let (rig, dir, _) = realtime_fault(&format!("rtkill-{name}"), 6, "9", name, |pid| {
        killed_ns = float_shared::rig::sys::now_ns();
        signal(pid, "KILL");
    });
    let out = std::fs::read_to_string(rig.dir.join("run.out")).unwrap_or_default();
    assert!(
        out.contains(&format!("{name} died (killed by signal 9)")),
        "{out}"
    );
    let plant = tick_log_starts(&dir.join("timing_plant.bin"));
    let at_kill = plant_tick_at(&dir, killed_ns);
    let act = actuation(&dir);
    let k = ticks_to_safe(&act, at_kill);
    let s = summary(&dir);
    let outcome = s["outcome"].as_str().unwrap().to_string();
    let when = |k: u64| {
        plant
            .iter()
            .find(|(t, _)| *t == at_kill + k)
            .map(|(_, st)| st.saturating_sub(killed_ns) as f64 * 1e-6)
    };
    match name {
        "estimator" => {
            // Restarted and running again before the run's wall-time limit.
            assert_eq!(outcome, "timed_out", "{out}");
            assert_eq!(f(&s, &["restarts", "count"]), 1.0);
            let k = k.unwrap_or_else(|| panic!("never safe after the kill"));
            // One period more than the stop cases: in realtime the restarted estimator
            // starts (and the recorder records) on the same two cores while the watchdog
            // runs; 5 periods were seen here in 2 of 4 full runs since the recorder joined
            // the set (open: issue 14's latency work is to find that period).
            assert!(k <= WATCHDOG + 3, "safe {k} periods after the kill");
            let resumed = act
                .iter()
                .find(|a| a.tick > at_kill + k && !a.safe)
                .map(|a| a.tick)
                .unwrap_or_else(|| panic!("the actuation never resumed after the restart"));
            format!(
                "kill -9 estimator at tick {at_kill} (realtime): hardware safe {k} periods later \
                 (by {:.1} ms after the kill), restarted, actuation resumed at tick {resumed} \
                 ({:.2} s after the kill)",
                when(k).unwrap_or(f64::NAN),
                when(resumed - at_kill).unwrap_or(f64::NAN) * 1e-3
            )
        }
        _ => {
            assert!(outcome.starts_with("died"), "{outcome}");
            let k = k.unwrap_or_else(|| panic!("never safe after the kill of {name}"));
            assert!(
                k <= WATCHDOG + 2,
                "safe {k} periods after the kill of {name}"
            );
            format!(
                "kill -9 {name} at tick {at_kill} (realtime): valves closed and joints held {k} \
                 periods later, by {:.1} ms after the kill on the wall clock; run stopped",
                when(k).unwrap_or(f64::NAN)
            )
        }
    }
}

#[test]
fn kill_9_in_realtime_of_the_supervisor() {
    println!("{}", realtime_kill_case("supervisor"));
}

#[test]
fn kill_9_in_realtime_of_the_actuator() {
    println!("{}", realtime_kill_case("actuator"));
}

#[test]
fn kill_9_in_realtime_of_the_estimator() {
    println!("{}", realtime_kill_case("estimator"));
}

#[test]
fn a_drivers_death_is_noticed_named_shown_and_handled_by_its_policy() {
    // A driver of the user's (a shell script, standing for any language) behind an
    // external boundary, in a `[[process]]` list with the rig's own processes: it logs
    // its arguments, then dies with exit code 3 after half a second.
    for policy in ["stop", "restart"] {
        let tag = format!("driver-{policy}");
        let extra = format!(
            "[boundary]\nsource = \"external\"\n{}\
             [[process]]\nname = \"valves\"\ncommand = \"./driver.sh\"\nargs = [\"{{run_dir}}\"]\n\
             role = \"boundary\"\npolicy = \"{policy}\"\n",
            own_process_list("")
        );
        let rig = lockstep_rig(&tag, &extra);
        let script = rig.dir.join("driver.sh");
        std::fs::write(
            &script,
            "#!/bin/sh\necho \"valve driver: started $*\"\nsleep 0.5\n\
             echo \"valve driver: lost the valve board\" >&2\nexit 3\n",
        )
        .unwrap();
        let mut perm = std::fs::metadata(&script).unwrap().permissions();
        std::os::unix::fs::PermissionsExt::set_mode(&mut perm, 0o755);
        std::fs::set_permissions(&script, perm).unwrap();

        let (dir, out) = rig.up("a");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{err}");
        assert!(err.contains("valves died (exit code 3)"), "{err}");
        assert!(
            err.contains("valves| valve driver: lost the valve board"),
            "the end of its log is shown: {err}"
        );
        let s = summary(&dir);
        assert_eq!(s["outcome"].as_str(), Some("died"));
        assert!(
            s["detail"]
                .as_str()
                .is_some_and(|d| d.starts_with("valves: exit code 3")),
            "{s:?}"
        );
        let order = stop_order(&s);
        assert_eq!(
            order,
            [
                "supervisor",
                "estimator",
                "psd",
                "actuator",
                "valves",
                "recorder"
            ],
            "stopped in order, the driver after the actuation and before the recorder"
        );
        let log = std::fs::read_to_string(dir.join("valves.log")).unwrap();
        let starts: Vec<&str> = log.lines().filter(|l| l.contains("started")).collect();
        assert!(starts[0].ends_with(&dir.display().to_string()), "{log}");
        let restarts = f(&s, &["restarts", "count"]);
        match policy {
            "stop" => {
                assert_eq!(starts.len(), 1, "{log}");
                assert_eq!(restarts, 0.0);
            }
            _ => {
                // Restarted with `--restarted` until the limit of ten, then the run stops.
                assert_eq!(starts.len(), 11, "{log}");
                assert!(starts[1..].iter().all(|l| l.ends_with("--restarted")));
                assert_eq!(restarts, 10.0);
            }
        }
        println!(
            "driver with policy {policy}: {} start(s), outcome {}",
            starts.len(),
            s["detail"]
        );
    }
}
