//! Every system call each process of the rig makes per tick, counted by `strace -c`.
//!
//! The `/proc` counters (`procio.rs`) see only the read and write families; iceoryx2's
//! waits and notifications are socket and `fcntl` calls. So after the measured rig run
//! the bench runs the same rig again for a short window with `strace -c -f -p PID`
//! attached to each of its processes on this machine, and divides each call's count by
//! the ticks of the window. ptrace makes every call far slower, so this run's latencies
//! are not taken; the counts are those of the untraced rig unless a wait polls (`spin`
//! and `hybrid` poll more while slowed: their counts are upper bounds). Skipped, with a
//! note, where `strace` is not installed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use float_shared::rig::sys::{send_signal, Signal};

use super::procio::rig_processes;

/// How long the calls are counted (s), after the rig has settled.
pub(super) const WINDOW_S: f64 = 3.0;

/// One process's calls per tick: in all, and per call (most first).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Calls {
    /// All calls per tick.
    pub(super) total: f64,
    /// Each call per tick, most first.
    pub(super) each: Vec<(String, f64)>,
}

/// The counts of a traced run: per process (by program name), and the ticks they are
/// divided by.
pub(super) struct SyscallCounts {
    /// Per process.
    pub(super) per_process: BTreeMap<String, Calls>,
    /// The ticks of the window (its length times the control rate).
    pub(super) ticks: f64,
}

/// Whether `strace` can be run here.
pub(super) fn available() -> bool {
    Command::new("strace")
        .arg("-V")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Runs `start` (which starts the rig of `rig` and returns when it stopped) on a thread,
/// waits for `expect` of its processes and `settle`, counts their calls for
/// [`WINDOW_S`], then lets the rig end. The strace summaries go to `dir`.
pub(super) fn count<F>(
    rig: &Path,
    dir: &Path,
    expect: usize,
    settle: Duration,
    rate_hz: f64,
    start: F,
) -> Result<SyscallCounts>
where
    F: FnOnce() -> Result<()> + Send + 'static,
{
    std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
    let run = std::thread::spawn(start);
    let t0 = Instant::now();
    let mut procs = rig_processes(rig);
    while procs.len() < expect && t0.elapsed() < Duration::from_secs(30) && !run.is_finished() {
        std::thread::sleep(Duration::from_millis(50));
        procs = rig_processes(rig);
    }
    std::thread::sleep(settle);
    let mut tracers: Vec<(String, PathBuf, Child)> = Vec::new();
    for (name, pid) in &procs {
        let out = dir.join(format!("strace_{name}.txt"));
        let child = Command::new("strace")
            .args(["-c", "-f", "-q", "-o"])
            .arg(&out)
            .args(["-p", &pid.to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .context("starting strace")?;
        tracers.push((name.clone(), out, child));
    }
    let traced = Instant::now();
    std::thread::sleep(Duration::from_secs_f64(WINDOW_S));
    // strace detaches on SIGTERM and writes its summary.
    for (_, _, c) in &tracers {
        send_signal(c.id(), Signal::Term);
    }
    let window = traced.elapsed().as_secs_f64();
    for (_, _, c) in &mut tracers {
        let _ = c.wait();
    }
    let ended = run.join();
    let ticks = window * rate_hz;
    let mut per_process = BTreeMap::new();
    for (name, out, _) in &tracers {
        let text = std::fs::read_to_string(out).unwrap_or_default();
        if let Some(calls) = parse_summary(&text, ticks) {
            per_process.insert(name.clone(), calls);
        }
    }
    match ended {
        Ok(r) => r?,
        Err(_) => anyhow::bail!("the traced rig run panicked"),
    }
    Ok(SyscallCounts { per_process, ticks })
}

/// The calls per tick of a `strace -c` summary (`% time seconds usecs/call calls
/// [errors] syscall` rows between dashed lines, then `total`); `None` if it has no row.
pub(super) fn parse_summary(text: &str, ticks: f64) -> Option<Calls> {
    let mut each: Vec<(String, f64)> = Vec::new();
    for line in text.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        // A row: percent, seconds, usecs/call, calls, [errors,] name.
        if !(f.len() == 5 || f.len() == 6) || f[0].parse::<f64>().is_err() {
            continue;
        }
        let name = f[f.len() - 1];
        if name == "total" {
            continue;
        }
        let Ok(calls) = f[3].parse::<u64>() else {
            continue;
        };
        each.push((name.to_string(), calls as f64 / ticks.max(1.0)));
    }
    if each.is_empty() {
        return None;
    }
    each.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    Some(Calls {
        total: each.iter().map(|e| e.1).sum(),
        each,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_strace_summary_gives_each_call_per_tick() {
        let text = "\
% time     seconds  usecs/call     calls    errors syscall
------ ----------- ----------- --------- --------- ----------------
 40.00    0.000400           1      1200           fcntl
 30.00    0.000300           1       600       300 recvfrom
 20.00    0.000200           1       300           sendto
 10.00    0.000100           1       300           setsockopt
------ ----------- ----------- --------- --------- ----------------
100.00    0.001000           0      2400       300 total
";
        let c = parse_summary(text, 300.0).unwrap();
        assert_eq!(c.total, 8.0);
        assert_eq!(
            c.each,
            vec![
                ("fcntl".to_string(), 4.0),
                ("recvfrom".to_string(), 2.0),
                ("sendto".to_string(), 1.0),
                ("setsockopt".to_string(), 1.0),
            ]
        );
        assert_eq!(
            parse_summary("strace: attach: ptrace(...): No such process\n", 300.0),
            None
        );
    }

    #[test]
    fn the_calls_of_a_real_process_are_counted() {
        if !available() {
            eprintln!("strace is not installed: skipped");
            return;
        }
        // A shell that writes to /dev/null in a loop, traced by strace -c for a moment.
        let mut sh = Command::new("/bin/sh")
            .args(["-c", "while :; do echo x > /dev/null; sleep 0.01; done"])
            .spawn()
            .unwrap();
        let out = std::env::temp_dir().join(format!("syscalls-test-{}.txt", std::process::id()));
        let mut tr = Command::new("strace")
            .args(["-c", "-f", "-q", "-o"])
            .arg(&out)
            .args(["-p", &sh.id().to_string()])
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(500));
        send_signal(tr.id(), Signal::Term);
        let _ = tr.wait();
        let _ = sh.kill();
        let _ = sh.wait();
        let text = std::fs::read_to_string(&out).unwrap_or_default();
        let _ = std::fs::remove_file(&out);
        let c = parse_summary(&text, 1.0).unwrap_or_else(|| panic!("no rows in {text:?}"));
        assert!(c.total > 0.0);
        assert!(
            c.each
                .iter()
                .any(|(n, _)| n.contains("write") || n.contains("open") || n == "dup2"),
            "{c:?}"
        );
    }
}
