//! What each process of the rig asks of the kernel per tick, from its counters in `/proc`:
//! the read- and write-family system calls and the bytes written (`/proc/PID/io`:
//! `syscr`, `syscw`, `wchar`) and the context switches (`/proc/PID/status`: voluntary,
//! when it blocked; involuntary, when it was preempted).
//!
//! `syscr` and `syscw` count `read`, `readv`, `pread64`, `write`, `writev`, `pwrite64`
//! and the like on any file, pipe or terminal: what writing records costs. iceoryx2's
//! samples go through shared memory (no call) and its notifications through a Unix
//! datagram socket (`sendto`, `recvfrom`: not in these counters, but every blocking wait
//! that sleeps is a voluntary switch).
//!
//! [`IoProbe`] finds the rig's processes by their `--rig` argument, takes the counters
//! once the rig has warmed up and again before it stops, and gives the difference per
//! tick of the control rate.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use float_shared::records::summary::PerTick;

/// One process's kernel counters at one time.
#[derive(Debug, Clone, Copy, Default)]
struct Counters {
    syscr: u64,
    syscw: u64,
    wchar: u64,
    voluntary: u64,
    involuntary: u64,
}

/// The counters of a process `pid` now, if it still runs.
fn counters(pid: u32) -> Option<Counters> {
    let io = std::fs::read_to_string(format!("/proc/{pid}/io")).ok()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |text: &str, key: &str| -> Option<u64> {
        text.lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.trim().parse().ok())
    };
    Some(Counters {
        syscr: field(&io, "syscr:")?,
        syscw: field(&io, "syscw:")?,
        wchar: field(&io, "wchar:")?,
        voluntary: field(&status, "voluntary_ctxt_switches:")?,
        involuntary: field(&status, "nonvoluntary_ctxt_switches:")?,
    })
}

/// The processes whose command line has `--rig <rig>`, by the name of their binary.
pub(super) fn rig_processes(rig: &Path) -> BTreeMap<String, u32> {
    let rig = rig.to_string_lossy();
    let mut out = BTreeMap::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in dir.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let is_ours = args.windows(2).any(|w| w[0] == "--rig" && w[1] == rig);
        if let (true, Some(bin)) = (is_ours, args.first()) {
            let name = Path::new(bin)
                .file_name()
                .map_or_else(|| bin.clone(), |n| n.to_string_lossy().into_owned());
            out.insert(name, pid);
        }
    }
    out
}

/// A thread that measures the rig's processes over a window of the run.
pub struct IoProbe {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<BTreeMap<String, PerTick>>,
}

impl IoProbe {
    /// Starts measuring the processes of `rig` (`expect` of them: waits up to 10 s for
    /// them to start): from `warmup` after they are all there, for `window`, at `rate_hz`.
    pub fn start(
        rig: PathBuf,
        expect: usize,
        warmup: Duration,
        window: Duration,
        rate_hz: f64,
    ) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            let sleep = |d: Duration| {
                let end = Instant::now() + d;
                while Instant::now() < end && !flag.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(20));
                }
                !flag.load(Ordering::Relaxed)
            };
            let t0 = Instant::now();
            let mut procs = rig_processes(&rig);
            while procs.len() < expect && t0.elapsed() < Duration::from_secs(10) {
                if !sleep(Duration::from_millis(50)) {
                    return BTreeMap::new();
                }
                procs = rig_processes(&rig);
            }
            if !sleep(warmup) {
                return BTreeMap::new();
            }
            let first: Vec<(String, u32, Counters, Instant)> = procs
                .into_iter()
                .filter_map(|(n, p)| Some((n, p, counters(p)?, Instant::now())))
                .collect();
            sleep(window);
            first
                .into_iter()
                .filter_map(|(name, pid, a, ta)| {
                    let b = counters(pid)?;
                    let ticks = ta.elapsed().as_secs_f64() * rate_hz;
                    let per = |x: u64, y: u64| y.saturating_sub(x) as f64 / ticks.max(1.0);
                    Some((
                        name,
                        PerTick {
                            read_calls: per(a.syscr, b.syscr),
                            write_calls: per(a.syscw, b.syscw),
                            write_bytes: per(a.wchar, b.wchar),
                            voluntary_switches: per(a.voluntary, b.voluntary),
                            involuntary_switches: per(a.involuntary, b.involuntary),
                        },
                    ))
                })
                .collect()
        });
        Self { stop, thread }
    }

    /// The figures per process (none if the window was cut short or a process was gone).
    pub fn finish(self) -> BTreeMap<String, PerTick> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_has_counters_and_writing_counts() {
        let pid = std::process::id();
        let a = counters(pid).expect("/proc/self/io is readable");
        let f = std::env::temp_dir().join(format!("procio-{pid}"));
        for _ in 0..10 {
            std::fs::write(&f, b"0123456789").unwrap();
        }
        let b = counters(pid).unwrap();
        let _ = std::fs::remove_file(&f);
        assert!(b.syscw >= a.syscw + 10, "{a:?} -> {b:?}");
        assert!(b.wchar >= a.wchar + 100, "{a:?} -> {b:?}");
    }

    #[test]
    fn a_process_started_with_a_rig_argument_is_found_by_its_binary_name() {
        let rig = std::env::temp_dir().join(format!("procio-rig-{}.toml", std::process::id()));
        // `sh -c SCRIPT NAME ARGS...`: the arguments stay on sh's command line (the `:`
        // after the sleep keeps sh from replacing itself with it).
        let mut child = std::process::Command::new("/bin/sh")
            .args(["-c", "sleep 5; :", "sh", "--rig"])
            .arg(&rig)
            .spawn()
            .expect("/bin/sh");
        let t0 = Instant::now();
        let mut found = rig_processes(&rig);
        // Until sh is seen: its child is also `sh` between its fork and its exec of sleep.
        while found.get("sh") != Some(&child.id()) && t0.elapsed() < Duration::from_secs(2) {
            std::thread::sleep(Duration::from_millis(10));
            found = rig_processes(&rig);
        }
        let _ = child.kill();
        let _ = child.wait();
        assert_eq!(found.get("sh"), Some(&child.id()), "{found:?}");
        assert!(
            counters(child.id()).is_none(),
            "a process that ended has no counters"
        );
    }
}
