//! The stall detector of `float bench`: a thread per CPU, pinned and under `SCHED_FIFO`
//! above the rig's priority, sleeping 1 ms in a loop and recording every oversleep; the
//! host stalls (oversleeps above the threshold) and whether one overlaps an interval; and
//! the bench's phases ("segments") with each CPU's busy and steal time of `/proc/stat`.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Result;
use float_shared::rig::sys;

/// The oversleeps of one detector thread: `(sleep start, oversleep)` (ns) per 1 ms sleep.
pub(super) struct DetectorLog {
    /// The CPU the thread ran on.
    pub(super) cpu: usize,
    /// It ran under SCHED_FIFO (pinned and permitted).
    pub(super) fifo: bool,
    /// `(sleep start, oversleep)` (ns).
    pub(super) samples: Vec<(u64, u64)>,
}

/// The running detector threads.
pub(super) struct Detectors {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<DetectorLog>>,
}

impl Detectors {
    /// One detector thread per CPU, pinned, under SCHED_FIFO at `priority`: above the
    /// rig's own (its `fifo_priority` + 1), so that the rig's processes do not count as
    /// host stalls.
    pub(super) fn start(cpus: &[usize], priority: u8) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = cpus
            .iter()
            .map(|&cpu| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let pinned = sys::pin_to_cpu(cpu).is_ok();
                    let fifo = pinned && sys::set_fifo(priority).is_ok();
                    let mut samples = Vec::with_capacity(1 << 16);
                    while !stop.load(Ordering::Relaxed) {
                        let t0 = sys::now_ns();
                        std::thread::sleep(Duration::from_millis(1));
                        let t1 = sys::now_ns();
                        samples.push((t0, (t1 - t0).saturating_sub(1_000_000)));
                    }
                    DetectorLog { cpu, fifo, samples }
                })
            })
            .collect();
        Self { stop, threads }
    }

    /// Stops the threads and collects their logs.
    pub(super) fn finish(self) -> Vec<DetectorLog> {
        self.stop.store(true, Ordering::Relaxed);
        self.threads
            .into_iter()
            .filter_map(|t| t.join().ok())
            .collect()
    }
}

/// Per CPU, from `/proc/stat` (ns): `[busy, all, steal]`, busy counting every state but
/// idle and iowait (steal included).
fn cpu_times() -> HashMap<usize, [u64; 3]> {
    let hz = float_shared::rig::sys::clock_ticks_per_second();
    let mut m = HashMap::new();
    if let Ok(t) = std::fs::read_to_string("/proc/stat") {
        for l in t.lines() {
            let mut f = l.split_whitespace();
            let Some(name) = f.next() else { continue };
            let Some(cpu) = name
                .strip_prefix("cpu")
                .and_then(|c| c.parse::<usize>().ok())
            else {
                continue;
            };
            // user nice system idle iowait irq softirq steal
            let v: Vec<u64> = f.take(8).filter_map(|x| x.parse().ok()).collect();
            if v.len() == 8 {
                let ns = |j: u64| j * 1_000_000_000 / hz;
                let all: u64 = v.iter().sum();
                m.insert(cpu, [ns(all - v[3] - v[4]), ns(all), ns(v[7])]);
            }
        }
    }
    m
}

/// A phase of the bench, for counting stalls, busy and steal time per phase.
pub(super) struct Segment {
    /// The phase's name.
    pub(super) name: String,
    /// Its start and end (ns, the clock of the tick records).
    pub(super) start_ns: u64,
    pub(super) end_ns: u64,
    /// Per CPU: busy fraction, steal (ns).
    pub(super) cpus: Vec<(usize, f64, u64)>,
}

/// Runs `f` as the phase `name`, appending it to `segs`.
pub(super) fn segment<T>(
    name: &str,
    segs: &mut Vec<Segment>,
    f: impl FnOnce() -> Result<T>,
) -> Result<T> {
    let s0 = cpu_times();
    let start_ns = sys::now_ns();
    let r = f();
    let end_ns = sys::now_ns();
    let s1 = cpu_times();
    let mut cpus: Vec<(usize, f64, u64)> = s1
        .iter()
        .filter_map(|(c, v)| {
            let w = s0.get(c)?;
            let all = v[1].saturating_sub(w[1]).max(1);
            Some((
                *c,
                v[0].saturating_sub(w[0]) as f64 / all as f64,
                v[2].saturating_sub(w[2]),
            ))
        })
        .collect();
    cpus.sort_by_key(|c| c.0);
    segs.push(Segment {
        name: name.to_string(),
        start_ns,
        end_ns,
        cpus,
    });
    r
}

/// The host stalls: intervals (start, end, oversleep, cpu) of oversleeps above the
/// threshold, sorted by start.
pub(super) fn stalls(logs: &[DetectorLog], threshold_ns: u64) -> Vec<(u64, u64, u64, usize)> {
    let mut v: Vec<(u64, u64, u64, usize)> = logs
        .iter()
        .flat_map(|l| {
            l.samples
                .iter()
                .filter(|(_, o)| *o > threshold_ns)
                .map(move |(t0, o)| (*t0, t0 + 1_000_000 + o, *o, l.cpu))
        })
        .collect();
    v.sort();
    v
}

/// Whether a stall overlaps `[a, b]`.
pub(super) fn overlaps(stalls: &[(u64, u64, u64, usize)], a: u64, b: u64) -> bool {
    let i = stalls.partition_point(|s| s.0 <= b);
    stalls[..i].iter().any(|s| s.1 >= a)
}
