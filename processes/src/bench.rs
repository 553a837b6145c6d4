//! `float bench`: latency of the real process set against bare transports, measured in
//! one invocation, with the host's stalls told apart from the rig's own cost.
//!
//! One run does, in this order, on the same wait strategy and CPU placement:
//!
//! 1. **The rig** in `realtime` for `--duration` seconds, started by [`crate::up::up`] from
//!    a rig file derived from the user's (`bench_rig.toml`: clock, rate, `[timing]` with
//!    `record = true`), so it is exactly what `float up` runs with that file. Every process
//!    writes one [`TickRecord`] per tick; they are joined by tick into the end-to-end
//!    latency (the plant's tick published -> the valve command of that tick taken by the
//!    plant), each hop (`sent_ns` of a stage -> `sent_ns` of the next, the next stage's
//!    work included) and its transport part (-> the next stage took the sample), each
//!    process's compute time and period lateness, and the cycles missed or late.
//! 2. **Baselines**: a bare one-way hop (`bench_peer`) over the rig's own iceoryx2
//!    `Pub`/`Sub` and over a Unix datagram socket, paced at the rig's rate, with the same
//!    wait strategy, on the CPUs of the rig's hops (one pair per kind of hop in the
//!    placement: same CPU, across CPUs, or unpinned).
//! 3. **Lockstep**: the L assembly (the rig file's scenario) in `lockstep`, as the tests
//!    run it; its real-time factor (simulated time / wall time, start-up included).
//!
//! Beside all three, a **stall detector** thread per CPU (pinned, `SCHED_FIFO` when
//! permitted) sleeps 1 ms in a loop and records every oversleep; an oversleep above
//! `--stall-us` is a host stall, and a late or missed cycle (or a tail sample) that
//! overlaps one is attributed to the host. Each CPU's busy and steal time of `/proc/stat`
//! per phase tell how much other work shared the host.
//!
//! The folder gets: `summary.csv` (the printed table), `samples.csv` (every raw sample,
//! `series,ns`), `ticks.csv` (the joined per-tick records), `detector.csv` (every
//! oversleep), `stalls.csv`, `bench.toml` (the key figures), `report.txt` (the printed
//! report), `latency_cdf.svg/png`, the
//! baselines' raw CSV files, and the run folders `rig/` and `lockstep/`.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::say;
use anyhow::{bail, Context, Result};
use float_shared::ipc::{self, TickRecord, WaitMode};
use float_shared::records::folder;
use float_shared::rig::{cpu_list_text, Boundary, Placement, RigConfig, PIPELINE};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use crate::up::{self, Outcome, UpOptions};

/// Ticks left out at the start of the rig run (page faults, cold caches, connections).
pub const WARMUP_TICKS: u64 = 10;
/// Baseline samples left out at the start, likewise.
const WARMUP_SAMPLES: u64 = 10;

/// The options of `float bench`.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// The rig file (its scenario, domain, process parameters and `[timing]`).
    pub rig: PathBuf,
    /// Control rate (Hz); default the rig's `control_rate_hz`.
    pub rate: Option<f64>,
    /// Seconds of the realtime rig run.
    pub duration: f64,
    /// Seconds of each baseline; default `duration`.
    pub baseline_duration: Option<f64>,
    /// Wait strategy; default the rig's `[timing] wait`.
    pub wait: Option<WaitMode>,
    /// Placement (`none`, `one-core`, `spread`, a CPU list); default the rig's.
    pub placement: Option<String>,
    /// An oversleep of the stall detector above this is a host stall (us).
    pub stall_us: f64,
    /// The folder; default `runs/bench-<unix time>`.
    pub out: Option<PathBuf>,
    /// Skip the lockstep run.
    pub skip_lockstep: bool,
    /// SCHED_FIFO priority (with mlockall) of every process and baseline peer; default
    /// the rig's `[timing] fifo_priority`.
    pub fifo: Option<u8>,
}

/// A checked bench: the derived rig files' contents and what they resolve to.
pub struct Prepared {
    opts: BenchOptions,
    rig: RigConfig,
    realtime: toml::Table,
    lockstep: toml::Table,
    rate: f64,
    physics: f64,
    wait: WaitMode,
    spin_us: f64,
    placement_text: String,
    cpus: Option<[usize; 5]>,
    allowed: Vec<usize>,
    notes: Vec<String>,
}

fn abs_string(p: &Path) -> String {
    std::fs::canonicalize(p)
        .unwrap_or_else(|_| p.to_path_buf())
        .display()
        .to_string()
}

/// Checks the options and the rig file and derives the bench's rig files; errors are bad
/// input (exit code 2).
pub fn prepare(opts: &BenchOptions) -> Result<Prepared, String> {
    let file = opts.rig.display().to_string();
    let (rig, _) = up::check(&opts.rig)?;
    if let Some(o) = &opts.out {
        folder::check(o, folder::Kind::Bench).map_err(|e| e.to_string())?;
    }
    if rig.boundary != Boundary::Plant {
        return Err(format!(
            "{file}: boundary.source: float bench runs the emulated plant (got {:?})",
            rig.boundary
        ));
    }
    if !(opts.duration.is_finite() && opts.duration > 0.0 && opts.duration <= 3600.0) {
        return Err(format!(
            "--duration must be within 0..3600 s (got {})",
            opts.duration
        ));
    }
    if let Some(b) = opts.baseline_duration {
        if !(b.is_finite() && b > 0.0 && b <= 3600.0) {
            return Err(format!(
                "--baseline-duration must be within 0..3600 s (got {b})"
            ));
        }
    }
    if !(opts.stall_us.is_finite() && opts.stall_us > 0.0) {
        return Err(format!("--stall-us must be > 0 (got {})", opts.stall_us));
    }
    let rate = opts.rate.unwrap_or(rig.control_rate_hz);
    if !(rate.is_finite() && rate > 0.0 && rate <= 20_000.0) {
        return Err(format!("--rate must be within 0..20000 Hz (got {rate})"));
    }
    let mut notes = Vec::new();
    let physics = {
        let r = rig.physics_rate_hz / rate;
        if (r - r.round()).abs() < 1e-9 && r >= 1.0 {
            rig.physics_rate_hz
        } else {
            let p = rate * r.round().max(1.0);
            notes.push(format!(
                "physics_rate_hz {} is not a multiple of {rate} Hz: the plant integrates at {p} Hz",
                rig.physics_rate_hz
            ));
            p
        }
    };
    let text = std::fs::read_to_string(&opts.rig).map_err(|e| format!("{file}: {e}"))?;
    let mut base: toml::Table = text.parse().map_err(|e| format!("{file}: {e}"))?;
    base.insert(
        "scenario".into(),
        toml::Value::String(abs_string(&rig.resolve(&rig.scenario))),
    );
    let psd = base
        .entry("psd")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let toml::Value::Table(t) = psd {
        t.insert(
            "calibration".into(),
            toml::Value::String(abs_string(&rig.resolve(&rig.psd.calibration))),
        );
    }
    let wait = opts.wait.unwrap_or(rig.timing.wait);
    let fifo = opts.fifo.unwrap_or(rig.timing.fifo_priority);
    let placement_value = match &opts.placement {
        Some(p) => toml::Value::String(p.clone()),
        None => match &rig.timing.placement {
            Placement::Named(s) => toml::Value::String(s.clone()),
            Placement::Cpus(v) => {
                toml::Value::Array(v.iter().map(|c| toml::Value::Integer(*c)).collect())
            }
        },
    };
    let placement_text = match &placement_value {
        toml::Value::String(s) => s.clone(),
        v => v.to_string(),
    };
    let timing = |record: bool| {
        let mut t = toml::Table::new();
        t.insert("wait".into(), toml::Value::String(wait.name().into()));
        t.insert(
            "hybrid_spin_us".into(),
            toml::Value::Float(rig.timing.hybrid_spin_us),
        );
        t.insert("placement".into(), placement_value.clone());
        t.insert("record".into(), toml::Value::Boolean(record));
        t.insert(
            "fifo_priority".into(),
            toml::Value::Integer(i64::from(fifo)),
        );
        t.insert(
            "lock_memory".into(),
            toml::Value::Boolean(fifo > 0 || rig.timing.lock_memory),
        );
        toml::Value::Table(t)
    };
    let mut realtime = base.clone();
    realtime.insert("clock".into(), toml::Value::String("realtime".into()));
    realtime.insert("control_rate_hz".into(), toml::Value::Float(rate));
    realtime.insert("physics_rate_hz".into(), toml::Value::Float(physics));
    realtime.insert("timing".into(), timing(true));
    let period_ms = 1e3 / rate;
    if rig.actuator.min_on_ms >= period_ms {
        let m = 0.2 * period_ms;
        notes.push(format!(
            "actuator.min_on_ms {} ms does not fit in the {period_ms} ms period: {m} ms",
            rig.actuator.min_on_ms
        ));
        let a = realtime
            .entry("actuator")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if let toml::Value::Table(t) = a {
            t.insert("min_on_ms".into(), toml::Value::Float(m));
        }
    }
    let mut lockstep = base;
    lockstep.insert("clock".into(), toml::Value::String("lockstep".into()));
    lockstep.insert("timing".into(), timing(false));
    // Both must be valid rig files: check them as the processes will.
    let check = |t: &toml::Table, what: &str| -> Result<RigConfig, String> {
        let cfg: RigConfig = toml::from_str(&toml::to_string(t).map_err(|e| e.to_string())?)
            .map_err(|e| format!("{file} ({what} derivation): {e}"))?;
        let p = cfg.validate();
        if p.is_empty() {
            Ok(cfg)
        } else {
            Err(p
                .iter()
                .map(|m| {
                    let m = match &opts.placement {
                        Some(_) => m.replace("timing.placement", "--placement"),
                        None => m.clone(),
                    };
                    format!("{file} ({what}): {m}")
                })
                .collect::<Vec<_>>()
                .join("\n"))
        }
    };
    let rt = check(&realtime, "bench")?;
    check(&lockstep, "lockstep")?;
    let allowed = ipc::allowed_cpus();
    let cpus = rt.timing.placement.resolve(&allowed)?;
    Ok(Prepared {
        opts: opts.clone(),
        rig: rt,
        realtime,
        lockstep,
        rate,
        physics,
        wait,
        spin_us: rig.timing.hybrid_spin_us,
        placement_text,
        cpus,
        allowed,
        notes,
    })
}

// ------------------------------------------------------------------ stall detector

/// The oversleeps of one detector thread: `(sleep start, oversleep)` (ns) per 1 ms sleep.
struct DetectorLog {
    cpu: usize,
    fifo: bool,
    samples: Vec<(u64, u64)>,
}

struct Detectors {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<DetectorLog>>,
}

impl Detectors {
    /// One detector thread per CPU, pinned, under SCHED_FIFO at `priority`: above the
    /// rig's own (its `fifo_priority` + 1), so that the rig's processes do not count as
    /// host stalls.
    fn start(cpus: &[usize], priority: u8) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = cpus
            .iter()
            .map(|&cpu| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let pinned = ipc::pin_to_cpu(cpu).is_ok();
                    let fifo = pinned && ipc::set_fifo(priority).is_ok();
                    let mut samples = Vec::with_capacity(1 << 16);
                    while !stop.load(Ordering::Relaxed) {
                        let t0 = ipc::now_ns();
                        std::thread::sleep(Duration::from_millis(1));
                        let t1 = ipc::now_ns();
                        samples.push((t0, (t1 - t0).saturating_sub(1_000_000)));
                    }
                    DetectorLog { cpu, fifo, samples }
                })
            })
            .collect();
        Self { stop, threads }
    }

    fn finish(self) -> Vec<DetectorLog> {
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
    extern "C" {
        fn sysconf(name: i32) -> i64;
    }
    const SC_CLK_TCK: i32 = 2;
    // SAFETY: sysconf only reads a constant of the system.
    let hz = unsafe { sysconf(SC_CLK_TCK) }.max(1) as u64;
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
struct Segment {
    name: String,
    start_ns: u64,
    end_ns: u64,
    /// Per CPU: busy fraction, steal (ns).
    cpus: Vec<(usize, f64, u64)>,
}

fn segment<T>(name: &str, segs: &mut Vec<Segment>, f: impl FnOnce() -> Result<T>) -> Result<T> {
    let s0 = cpu_times();
    let start_ns = ipc::now_ns();
    let r = f();
    let end_ns = ipc::now_ns();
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
fn stalls(logs: &[DetectorLog], threshold_ns: u64) -> Vec<(u64, u64, u64, usize)> {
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
fn overlaps(stalls: &[(u64, u64, u64, usize)], a: u64, b: u64) -> bool {
    let i = stalls.partition_point(|s| s.0 <= b);
    stalls[..i].iter().any(|s| s.1 >= a)
}

// ------------------------------------------------------------------ statistics

/// A named set of samples (ns), sorted.
struct Series {
    name: String,
    ns: Vec<u64>,
}

impl Series {
    fn new(name: impl Into<String>, mut ns: Vec<u64>) -> Self {
        ns.sort_unstable();
        Self {
            name: name.into(),
            ns,
        }
    }

    /// The nearest-rank quantile `p` (0..1); 0 when empty.
    fn q(&self, p: f64) -> u64 {
        if self.ns.is_empty() {
            return 0;
        }
        let n = self.ns.len();
        let i = ((p * n as f64).ceil() as usize).clamp(1, n) - 1;
        self.ns[i]
    }
}

const QUANTILES: [(f64, &str); 5] = [
    (0.5, "p50"),
    (0.9, "p90"),
    (0.99, "p99"),
    (0.999, "p99.9"),
    (1.0, "max"),
];

fn us(ns: u64) -> String {
    let u = ns as f64 * 1e-3;
    if u < 10.0 {
        format!("{u:.2}")
    } else if u < 1000.0 {
        format!("{u:.1}")
    } else {
        format!("{u:.0}")
    }
}

// ------------------------------------------------------------------ the rig run

/// The joined records of one tick.
#[derive(Clone, Copy)]
struct Tick {
    r: [Option<TickRecord>; 5],
}

/// The hops of the ring: stage i -> stage i + 1 (the last back to the plant).
const HOPS: [&str; 5] = [
    "plant->psd",
    "psd->estimator",
    "estimator->supervisor",
    "supervisor->actuator",
    "actuator->plant",
];

fn read_ticks(dir: &Path) -> Result<Vec<Tick>> {
    let mut maps: Vec<HashMap<u64, TickRecord>> = Vec::new();
    for p in PIPELINE {
        let path = dir.join(format!("timing_{p}.bin"));
        let recs = ipc::read_tick_log(&path)
            .with_context(|| format!("{} (see {}/{p}.log)", path.display(), dir.display()))?;
        maps.push(recs.into_iter().map(|r| (r.tick, r)).collect());
    }
    let mut ticks: Vec<u64> = maps[0].keys().copied().collect();
    ticks.sort_unstable();
    Ok(ticks
        .into_iter()
        .map(|k| Tick {
            r: std::array::from_fn(|i| maps[i].get(&k).copied()),
        })
        .collect())
}

/// What became of one cycle.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Fate {
    Ok,
    /// The actuation came after the tick's period had ended.
    Late,
    /// The plant got no actuation for the tick, or the actuator no command for it.
    Missed,
}

struct RigFigures {
    series: Vec<Series>,
    ticks: Vec<Tick>,
    fates: Vec<(Fate, bool)>,
    measured_s: f64,
}

fn d(a: u64, b: u64) -> Option<u64> {
    if a == 0 || b == 0 {
        None
    } else {
        b.checked_sub(a)
    }
}

/// The figures of ticks `WARMUP_TICKS .. WARMUP_TICKS + count`.
fn rig_figures(
    ticks: Vec<Tick>,
    count: u64,
    period_ns: u64,
    stalls: &[(u64, u64, u64, usize)],
) -> RigFigures {
    let ticks: Vec<Tick> = ticks
        .into_iter()
        .filter(|t| t.r[0].is_some_and(|p| p.tick >= WARMUP_TICKS && p.tick < WARMUP_TICKS + count))
        .collect();
    let mut e2e = Vec::new();
    let mut hop: [Vec<u64>; 5] = Default::default();
    let mut wake: [Vec<u64>; 5] = Default::default();
    let mut compute: [Vec<u64>; 5] = Default::default();
    let mut late: [Vec<u64>; 5] = Default::default();
    let mut fates = Vec::with_capacity(ticks.len());
    for t in &ticks {
        let p = t.r[0].expect("filtered");
        let sent = |i: usize| t.r[i].map_or(0, |r| r.sent_ns);
        let recv = |i: usize| t.r[i].map_or(0, |r| r.recv_ns);
        let plant_recv = p.recv_ns;
        if let Some(v) = d(p.sent_ns, plant_recv) {
            e2e.push(v);
        }
        for i in 0..5 {
            let (from, to) = (i, (i + 1) % 5);
            let to_sent = if to == 0 { plant_recv } else { sent(to) };
            // A hop ends when its output left; the actuator's only counts with the command
            // of this tick (otherwise it answered with an older one).
            if to != 4 || recv(4) != 0 {
                if let Some(v) = d(sent(from), to_sent) {
                    hop[i].push(v);
                }
            }
            if let Some(v) = d(sent(from), if to == 0 { plant_recv } else { recv(to) }) {
                wake[i].push(v);
            }
        }
        for (i, r) in t.r.iter().enumerate() {
            let Some(r) = r else { continue };
            compute[i].push(r.compute_ns);
            let at = if i == 0 { r.start_ns } else { r.sent_ns };
            if let Some(v) = d(p.due_ns, at) {
                late[i].push(v);
            }
        }
        let fate = if plant_recv == 0 || recv(4) == 0 {
            Fate::Missed
        } else if plant_recv > p.due_ns + period_ns {
            Fate::Late
        } else {
            Fate::Ok
        };
        let end = if plant_recv > 0 {
            plant_recv
        } else {
            p.due_ns + 2 * period_ns
        };
        let stalled = fate != Fate::Ok && overlaps(stalls, p.due_ns, end);
        fates.push((fate, stalled));
    }
    let measured_s = match (ticks.first(), ticks.last()) {
        (Some(a), Some(b)) => {
            (b.r[0].unwrap().due_ns - a.r[0].unwrap().due_ns + period_ns) as f64 * 1e-9
        }
        _ => 0.0,
    };
    let mut series = vec![Series::new("e2e", e2e)];
    for (i, v) in hop.into_iter().enumerate() {
        series.push(Series::new(format!("hop{}", i + 1), v));
    }
    for (i, v) in wake.into_iter().enumerate() {
        series.push(Series::new(format!("wake{}", i + 1), v));
    }
    for (i, v) in compute.into_iter().enumerate() {
        series.push(Series::new(format!("compute_{}", PIPELINE[i]), v));
    }
    for (i, v) in late.into_iter().enumerate() {
        series.push(Series::new(format!("lateness_{}", PIPELINE[i]), v));
    }
    RigFigures {
        series,
        ticks,
        fates,
        measured_s,
    }
}

fn write_ticks(path: &Path, f: &RigFigures) -> Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut h = String::from("tick,due_ns");
    for p in PIPELINE {
        h += &format!(",{p}_start_ns,{p}_recv_ns,{p}_sent_ns,{p}_compute_ns");
    }
    h += ",e2e_ns,fate,stall";
    writeln!(w, "{h}")?;
    for (t, (fate, stall)) in f.ticks.iter().zip(&f.fates) {
        let p = t.r[0].unwrap();
        write!(w, "{},{}", p.tick, p.due_ns)?;
        for r in &t.r {
            match r {
                Some(r) => write!(
                    w,
                    ",{},{},{},{}",
                    r.start_ns, r.recv_ns, r.sent_ns, r.compute_ns
                )?,
                None => write!(w, ",,,,")?,
            }
        }
        let e2e = d(p.sent_ns, p.recv_ns)
            .map(|v| v.to_string())
            .unwrap_or_default();
        let fate = match fate {
            Fate::Ok => "ok",
            Fate::Late => "late",
            Fate::Missed => "missed",
        };
        writeln!(w, ",{e2e},{fate},{}", u8::from(*stall))?;
    }
    w.flush()?;
    Ok(())
}

// ------------------------------------------------------------------ baselines

/// A kind of hop in the placement, with the CPUs of its first hop.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum HopKind {
    Unpinned,
    SameCpu(usize),
    CrossCpu(usize, usize),
}

impl HopKind {
    fn tag(self) -> &'static str {
        match self {
            HopKind::Unpinned => "unpinned",
            HopKind::SameCpu(_) => "same-cpu",
            HopKind::CrossCpu(..) => "cross-cpu",
        }
    }
    fn describe(self) -> String {
        match self {
            HopKind::Unpinned => "unpinned".into(),
            HopKind::SameCpu(c) => format!("same CPU ({c} -> {c})"),
            HopKind::CrossCpu(a, b) => format!("across CPUs ({a} -> {b})"),
        }
    }
    fn cpus(self) -> (Option<usize>, Option<usize>) {
        match self {
            HopKind::Unpinned => (None, None),
            HopKind::SameCpu(c) => (Some(c), Some(c)),
            HopKind::CrossCpu(a, b) => (Some(a), Some(b)),
        }
    }
}

/// The kind of each hop of the ring, and the distinct kinds (first occurrence's CPUs).
fn hop_kinds(cpus: Option<[usize; 5]>) -> ([HopKind; 5], Vec<HopKind>) {
    let kinds: [HopKind; 5] = std::array::from_fn(|i| match cpus {
        None => HopKind::Unpinned,
        Some(c) => {
            let (a, b) = (c[i], c[(i + 1) % 5]);
            if a == b {
                HopKind::SameCpu(a)
            } else {
                HopKind::CrossCpu(a, b)
            }
        }
    });
    let mut distinct: Vec<HopKind> = Vec::new();
    for k in kinds {
        if !distinct.iter().any(|x| x.tag() == k.tag()) {
            distinct.push(k);
        }
    }
    let of = kinds.map(|k| *distinct.iter().find(|x| x.tag() == k.tag()).unwrap());
    (of, distinct)
}

fn bin_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the float binary")?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

struct Peer(Child);

impl Drop for Peer {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

fn peer(args: &[String], log: &Path) -> Result<Peer> {
    let path = bin_dir()?.join("bench_peer");
    if !path.exists() {
        bail!(
            "{} not found beside float (build the workspace: cargo build --release)",
            path.display()
        );
    }
    let out = std::fs::File::create(log)?;
    let err = out.try_clone()?;
    let child = Command::new(&path)
        .args(args)
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .with_context(|| format!("starting {}", path.display()))?;
    Ok(Peer(child))
}

fn wait_exit(p: &mut Peer, limit: Duration, what: &str, log: &Path) -> Result<()> {
    let t = Instant::now();
    loop {
        if let Some(st) = p.0.try_wait()? {
            if st.success() {
                return Ok(());
            }
            bail!("{what} failed ({st}; see {})", log.display());
        }
        if t.elapsed() > limit || ipc::termination_requested() {
            let _ = p.0.kill();
            bail!("{what} did not finish (see {})", log.display());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// One baseline: a bare one-way hop of `transport` on the CPUs of `kind`.
fn baseline(
    pr: &Prepared,
    dir: &Path,
    transport: &str,
    kind: HopKind,
    seconds: f64,
) -> Result<Series> {
    let name = format!("base_{transport}_{}", kind.tag());
    let out = dir.join(format!("{name}.csv"));
    let ready = dir.join(format!("{name}.csv.ready"));
    let _ = std::fs::remove_file(&ready);
    let socket = std::env::temp_dir().join(format!("float-bench-{}.sock", std::process::id()));
    let count = ((seconds * pr.rate).round() as u64).max(WARMUP_SAMPLES + 10);
    let (cs, cr) = kind.cpus();
    let cpu = |c: Option<usize>| c.map_or("none".to_string(), |c| c.to_string());
    let common = |role: &str, c: Option<usize>| -> Vec<String> {
        [
            "--role",
            role,
            "--transport",
            transport,
            "--out",
            &out.display().to_string(),
            "--domain",
            &pr.rig.domain,
            "--socket",
            &socket.display().to_string(),
            "--rate",
            &pr.rate.to_string(),
            "--count",
            &count.to_string(),
            "--wait",
            pr.wait.name(),
            "--spin-us",
            &pr.spin_us.to_string(),
            "--cpu",
            &cpu(c),
            "--fifo",
            &pr.rig.timing.fifo_priority.to_string(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let rlog = dir.join(format!("{name}_recv.log"));
    let slog = dir.join(format!("{name}_send.log"));
    let mut recv = peer(&common("recv", cr), &rlog)?;
    let t = Instant::now();
    while !ready.exists() {
        if let Some(st) = recv.0.try_wait()? {
            bail!(
                "baseline receiver exited early ({st}; see {})",
                rlog.display()
            );
        }
        if t.elapsed() > Duration::from_secs(20) || ipc::termination_requested() {
            bail!("baseline receiver not ready (see {})", rlog.display());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = std::fs::remove_file(&ready);
    let mut send = peer(&common("send", cs), &slog)?;
    let limit = Duration::from_secs_f64(count as f64 / pr.rate + 30.0);
    let r = wait_exit(&mut send, limit, "baseline sender", &slog).and_then(|_| {
        wait_exit(
            &mut recv,
            Duration::from_secs(25),
            "baseline receiver",
            &rlog,
        )
    });
    drop(send);
    drop(recv);
    if transport == "iox" {
        let _ = ipc::clean_dead_nodes(&pr.rig.domain);
    }
    let _ = std::fs::remove_file(&socket);
    r?;
    let text = std::fs::read_to_string(&out).with_context(|| out.display().to_string())?;
    let mut v = Vec::new();
    for l in text.lines().skip(1) {
        let f: Vec<u64> = l.split(',').filter_map(|x| x.parse().ok()).collect();
        if f.len() == 3 && f[0] >= WARMUP_SAMPLES {
            if let Some(x) = f[2].checked_sub(f[1]) {
                v.push(x);
            }
        }
    }
    Ok(Series::new(name, v))
}

// ------------------------------------------------------------------ the plot

const FONT: &str = "sans-serif";

fn series_color(i: usize) -> RGBColor {
    const C: [RGBColor; 10] = [
        RGBColor(0, 0, 0),
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(23, 190, 207),
    ];
    C[i % C.len()]
}

/// Up to `m` points `(value us, rank / n)` of a sorted series.
fn cdf_points(s: &Series, m: usize) -> Vec<(f64, f64, f64)> {
    let n = s.ns.len();
    if n == 0 {
        return Vec::new();
    }
    let m = m.min(n).max(2);
    let mut v: Vec<(f64, f64, f64)> = (0..m)
        .map(|j| {
            let i = if m == 1 { 0 } else { j * (n - 1) / (m - 1) };
            (
                (s.ns[i] as f64 * 1e-3).max(0.01),
                (i + 1) as f64 / n as f64,
                (n - i) as f64 / n as f64,
            )
        })
        .collect();
    v.dedup_by(|a, b| a.1 == b.1);
    v
}

fn draw_cdf<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    plotted: &[(String, &Series, bool)],
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let area = root
        .margin(8, 8, 8, 8)
        .titled(title, (FONT, 22.0).into_font())?;
    let (lo, hi) = plotted.iter().filter(|(_, s, _)| !s.ns.is_empty()).fold(
        (f64::MAX, 0.0f64),
        |(lo, hi), (_, s, _)| {
            (
                lo.min(s.ns[0] as f64 * 1e-3),
                hi.max(*s.ns.last().unwrap() as f64 * 1e-3),
            )
        },
    );
    if hi <= 0.0 {
        bail!("no samples to plot");
    }
    let (lo, hi) = ((lo.max(0.01) / 1.5), hi * 1.5);
    let min_frac = plotted
        .iter()
        .map(|(_, s, _)| 1.0 / s.ns.len().max(1) as f64)
        .fold(1.0f64, f64::min)
        .min(1e-2)
        / 2.0;
    let (w, _) = area.dim_in_pixel();
    let (charts, legend) = area.split_horizontally(w - 300);
    let (top, bottom) = charts.split_vertically(charts.dim_in_pixel().1 / 2);
    let mut cdf = ChartBuilder::on(&top)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((lo..hi).log_scale(), 0.0..1.0)?;
    let label = |v: &f64| format!("{v}");
    cdf.configure_mesh()
        .x_label_formatter(&label)
        .x_desc("latency (us)")
        .y_desc("fraction <= x")
        .label_style((FONT, 14.0))
        .axis_desc_style((FONT, 15.0))
        .draw()?;
    let mut tail = ChartBuilder::on(&bottom)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((lo..hi).log_scale(), (min_frac..1.0).log_scale())?;
    tail.configure_mesh()
        .x_label_formatter(&label)
        .y_label_formatter(&label)
        .x_desc("latency (us)")
        .y_desc("fraction > x")
        .label_style((FONT, 14.0))
        .axis_desc_style((FONT, 15.0))
        .draw()?;
    for (i, (_, s, dashed)) in plotted.iter().enumerate() {
        let pts = cdf_points(s, 1500);
        let style = series_color(i).stroke_width(if i == 0 { 3 } else { 2 });
        let c: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1)).collect();
        let t: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.2)).collect();
        if *dashed {
            cdf.draw_series(DashedLineSeries::new(c, 6, 4, style))?;
            tail.draw_series(DashedLineSeries::new(t, 6, 4, style))?;
        } else {
            cdf.draw_series(LineSeries::new(c, style))?;
            tail.draw_series(LineSeries::new(t, style))?;
        }
    }
    let item = (FONT, 14.0).into_font();
    let mut y = 30;
    for (i, (label, _, dashed)) in plotted.iter().enumerate() {
        let style = series_color(i).stroke_width(3);
        if *dashed {
            legend.draw(&DashedPathElement::new(vec![(6, y), (40, y)], 6, 4, style))?;
        } else {
            legend.draw(&PathElement::new(vec![(6, y), (40, y)], style))?;
        }
        legend.draw(&Text::new(label.clone(), (48, y - 8), item.clone()))?;
        y += 24;
    }
    root.present()?;
    Ok(())
}

// ------------------------------------------------------------------ the bench

fn run_summary(dir: &Path) -> Result<toml::Table> {
    let p = dir.join("summary.toml");
    let text = std::fs::read_to_string(&p).with_context(|| p.display().to_string())?;
    text.parse::<toml::Table>()
        .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
}

fn num(t: &toml::Table, k: &str) -> f64 {
    t.get(k)
        .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
        .unwrap_or(f64::NAN)
}

fn outcome_text(o: &Outcome) -> String {
    match o {
        Outcome::Done => "done".into(),
        Outcome::TimedOut => "stopped at the duration".into(),
        Outcome::Interrupted => "interrupted".into(),
        Outcome::Failed(m) => format!("failed: {m}"),
        Outcome::Died(n, h) => format!("{n} died ({h})"),
    }
}

fn write_rig(path: &Path, t: &toml::Table, what: &str) -> Result<()> {
    let text = format!(
        "# Written by float bench: {what}.\n{}",
        toml::to_string(t).map_err(|e| anyhow::anyhow!("{e}"))?
    );
    std::fs::write(path, text).with_context(|| path.display().to_string())
}

/// A row of the printed table: label, samples, the baseline's p50 and p99 it is compared
/// with.
type TableRow<'a> = (String, &'a Series, Option<(u64, u64)>);

/// Runs the bench; returns the folder it wrote.
pub fn run(pr: &Prepared) -> Result<PathBuf> {
    let o = &pr.opts;
    let dir = o
        .out
        .clone()
        .unwrap_or_else(|| crate::up::default_run_dir("bench"));
    let dir = folder::create_in_place(&dir, folder::Kind::Bench)?;
    let period_ns = pr.rig.period_ns();
    let base_s = o.baseline_duration.unwrap_or(o.duration);
    let (kind_of, kinds) = hop_kinds(pr.cpus);
    let placement = match pr.cpus {
        None => "none (not pinned)".to_string(),
        Some(c) => format!(
            "{} ({})",
            pr.placement_text,
            PIPELINE
                .iter()
                .zip(c)
                .map(|(p, c)| format!("{p} {c}"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    say!(
        "float bench: {}, realtime {} Hz (physics {} Hz), wait {}{}, placement {}",
        o.rig.display(),
        pr.rate,
        pr.physics,
        pr.wait.name(),
        if pr.wait == WaitMode::Hybrid {
            format!(" (spin {} us)", pr.spin_us)
        } else {
            String::new()
        },
        placement
    );
    if pr.rig.timing.fifo_priority > 0 {
        say!(
            "  SCHED_FIFO priority {} with mlockall for every process and baseline peer",
            pr.rig.timing.fifo_priority
        );
    }
    say!(
        "  rig {} s, baselines {} s each ({}), lockstep L assembly{}; folder {}",
        o.duration,
        base_s,
        kinds
            .iter()
            .map(|k| k.describe())
            .collect::<Vec<_>>()
            .join(", "),
        if o.skip_lockstep { " skipped" } else { "" },
        dir.display()
    );
    for n in &pr.notes {
        say!("  note: {n}");
    }
    if pr.wait != WaitMode::Event {
        let cpus_used = match pr.cpus {
            Some(c) => {
                let mut v = c.to_vec();
                v.sort();
                v.dedup();
                v.len()
            }
            None => pr.allowed.len(),
        };
        say!(
            "  note: {} waits keep a CPU busy for every waiting process: they are for hosts with \
             cores to spare (one per process).{}",
            pr.wait.name(),
            if cpus_used < PIPELINE.len() {
                format!(
                    " Here {} processes share {cpus_used} CPU(s): they take turns at the \
                     scheduler's time slice, and the figures show it.",
                    PIPELINE.len()
                )
            } else {
                String::new()
            }
        );
    }
    let rt_rig = dir.join("bench_rig.toml");
    write_rig(&rt_rig, &pr.realtime, "the realtime rig of the bench")?;
    let lk_rig = dir.join("lockstep_rig.toml");
    write_rig(&lk_rig, &pr.lockstep, "the lockstep run of the bench")?;

    let detectors = Detectors::start(
        &pr.allowed,
        pr.rig.timing.fifo_priority.saturating_add(1).min(99),
    );
    let mut segs = Vec::new();
    let result = (|| -> Result<_> {
        // 1. The rig.
        say!("  running the rig ...");
        let rig_dir = dir.join("rig");
        let (_, outcome) = segment("rig", &mut segs, || {
            up::up(
                &rt_rig,
                &UpOptions {
                    out: Some(rig_dir.clone()),
                    // Start-up (about 0.3 s here), warm-up and the duration measured.
                    max_wall: Some(Duration::from_secs_f64(
                        o.duration + (WARMUP_TICKS + 5) as f64 / pr.rate + 2.0,
                    )),
                    quiet: true,
                    ..Default::default()
                },
            )
        })?;
        if outcome == Outcome::Interrupted {
            bail!("interrupted");
        }
        let ticks = read_ticks(&rig_dir)?;
        // 2. Baselines.
        let mut bases: Vec<(HopKind, Series, Series)> = Vec::new();
        for k in &kinds {
            say!("  baselines {} ...", k.describe());
            let iox = segment(&format!("iox {}", k.tag()), &mut segs, || {
                baseline(pr, &dir, "iox", *k, base_s)
            })?;
            let uds = segment(&format!("uds {}", k.tag()), &mut segs, || {
                baseline(pr, &dir, "uds", *k, base_s)
            })?;
            bases.push((*k, iox, uds));
        }
        // 3. Lockstep.
        let lockstep = if o.skip_lockstep {
            None
        } else {
            say!("  lockstep L assembly ...");
            let lk_dir = dir.join("lockstep");
            let (_, oc) = segment("lockstep", &mut segs, || {
                up::up(
                    &lk_rig,
                    &UpOptions {
                        out: Some(lk_dir.clone()),
                        max_wall: Some(Duration::from_secs(600)),
                        quiet: true,
                        ..Default::default()
                    },
                )
            })?;
            if oc == Outcome::Interrupted {
                bail!("interrupted");
            }
            Some((oc, run_summary(&lk_dir)?))
        };
        Ok((outcome, ticks, bases, lockstep))
    })();
    let logs = detectors.finish();
    let (outcome, ticks, bases, lockstep) = result?;

    let threshold = (o.stall_us * 1e3) as u64;
    let st = stalls(&logs, threshold);
    let count = (o.duration * pr.rate).round().max(1.0) as u64;
    let rf = rig_figures(ticks, count, period_ns, &st);
    let base_of = |k: HopKind| bases.iter().find(|b| b.0.tag() == k.tag()).unwrap();
    let get = |name: &str| rf.series.iter().find(|s| s.name == name).unwrap();

    // ---- the table
    let mut table: Vec<TableRow> = Vec::new();
    let e2e = get("e2e");
    let sum_base = |p: f64| -> u64 { kind_of.iter().map(|k| base_of(*k).1.q(p)).sum() };
    table.push((
        "end to end (plant tick -> its valve command at the plant)".into(),
        e2e,
        Some((sum_base(0.5), sum_base(0.99))),
    ));
    for (i, h) in HOPS.iter().enumerate() {
        let b = &base_of(kind_of[i]).1;
        table.push((
            format!("  hop {} {h} (sent -> sent)", i + 1),
            get(&format!("hop{}", i + 1)),
            Some((b.q(0.5), b.q(0.99))),
        ));
    }
    for (i, h) in HOPS.iter().enumerate() {
        let b = &base_of(kind_of[i]).1;
        table.push((
            format!("  transport {} {h} (sent -> taken)", i + 1),
            get(&format!("wake{}", i + 1)),
            Some((b.q(0.5), b.q(0.99))),
        ));
    }
    for p in PIPELINE {
        table.push((format!("compute {p}"), get(&format!("compute_{p}")), None));
    }
    for p in PIPELINE {
        let what = if p == "plant" {
            "tick start - due"
        } else {
            "output sent - tick due"
        };
        table.push((
            format!("lateness {p} ({what})"),
            get(&format!("lateness_{p}")),
            None,
        ));
    }
    for (k, iox, uds) in &bases {
        table.push((
            format!("baseline iceoryx2 hop, {}", k.describe()),
            iox,
            Some((iox.q(0.5), iox.q(0.99))),
        ));
        table.push((
            format!("baseline Unix socket hop, {}", k.describe()),
            uds,
            Some((iox.q(0.5), iox.q(0.99))),
        ));
    }
    let mut out = String::new();
    let wname = table.iter().map(|r| r.0.len()).max().unwrap_or(10);
    writeln!(
        out,
        "\n{:<wname$} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7}",
        "latency (us)", "n", "p50", "p90", "p99", "p99.9", "max", "p50 x", "p99 x"
    )?;
    let mut csv =
        String::from("series,label,n,p50_ns,p90_ns,p99_ns,p999_ns,max_ns,ref_p50_ns,ref_p99_ns\n");
    for (label, s, r) in &table {
        write!(out, "{label:<wname$} {:>7}", s.ns.len())?;
        for (p, _) in QUANTILES {
            write!(out, " {:>8}", us(s.q(p)))?;
        }
        let ratio = |a: u64, b: u64| {
            if b == 0 || a == 0 {
                "-".to_string()
            } else {
                format!("{:.2}", a as f64 / b as f64)
            }
        };
        match r {
            Some((b50, b99)) => writeln!(
                out,
                " {:>7} {:>7}",
                ratio(s.q(0.5), *b50),
                ratio(s.q(0.99), *b99)
            )?,
            None => writeln!(out)?,
        }
        writeln!(
            csv,
            "{},{:?},{},{},{},{},{},{},{},{}",
            s.name,
            label.trim(),
            s.ns.len(),
            s.q(0.5),
            s.q(0.9),
            s.q(0.99),
            s.q(0.999),
            s.q(1.0),
            r.map_or(String::new(), |r| r.0.to_string()),
            r.map_or(String::new(), |r| r.1.to_string())
        )?;
    }
    writeln!(
        out,
        "  x: ratio to the bare iceoryx2 hop of the same kind (end to end: to the sum of the \
         five hops' baselines at that percentile; Unix socket: to the iceoryx2 hop). A hop \
         includes the next stage's work; its transport part ends when that stage took the \
         sample. Compute: input taken -> output stamped (the plant: its busy time in the tick, \
         actuation wait excluded). Warm-up: the first {WARMUP_TICKS} ticks are left out. The bare \
         hops are paced at the rig's rate, so both ends sleep between samples (as the plant \
         and the PSD acquisition do); a later hop of the rig finds its receiver blocked \
         moments before and can beat them."
    )?;

    // ---- cycles and stalls
    let n = rf.fates.len();
    let of_fate = |f: Fate| rf.fates.iter().filter(|x| x.0 == f).count();
    let count_st = |f: Fate| rf.fates.iter().filter(|x| x.0 == f && x.1).count();
    let (missed, late) = (of_fate(Fate::Missed), of_fate(Fate::Late));
    let (missed_st, late_st) = (count_st(Fate::Missed), count_st(Fate::Late));
    let p99 = e2e.q(0.99);
    let mut tail = (0usize, 0usize);
    for t in &rf.ticks {
        let p = t.r[0].unwrap();
        if let Some(v) = d(p.sent_ns, p.recv_ns) {
            if v > p99 {
                tail.0 += 1;
                if overlaps(&st, p.sent_ns, p.recv_ns) {
                    tail.1 += 1;
                }
            }
        }
    }
    writeln!(
        out,
        "\ncycles: {n} in {:.1} s at {} Hz ({}); missed {missed} ({missed_st} during a host \
         stall), late {late} ({late_st} during a host stall); of the {} above the e2e p99 \
         ({} us), {} during a host stall",
        rf.measured_s,
        pr.rate,
        outcome_text(&outcome),
        tail.0,
        us(p99),
        tail.1
    )?;
    writeln!(
        out,
        "  missed: the plant got no valve command for the tick within a period, or the actuator \
         no supervisor command within half a period; late: the valve command came after the \
         tick's period ended"
    )?;
    let fifo = logs.iter().all(|l| l.fifo);
    writeln!(
        out,
        "host stalls (detector: a thread per CPU {}, {}sleeping 1 ms; stall = oversleep > {} us):",
        cpu_list_text(&pr.allowed),
        if fifo {
            "SCHED_FIFO, "
        } else {
            "SCHED_OTHER (not permitted SCHED_FIFO: oversleeps include CPU contention), "
        },
        o.stall_us
    )?;
    for s in &segs {
        let inside: Vec<&(u64, u64, u64, usize)> = st
            .iter()
            .filter(|x| x.0 >= s.start_ns && x.0 < s.end_ns)
            .collect();
        let max = inside.iter().map(|x| x.2).max().unwrap_or(0);
        let over_ms = inside.iter().filter(|x| x.2 > 1_000_000).count();
        let secs = (s.end_ns - s.start_ns) as f64 * 1e-9;
        let all: Vec<u64> = logs
            .iter()
            .flat_map(|l| l.samples.iter())
            .filter(|x| x.0 >= s.start_ns && x.0 < s.end_ns)
            .map(|x| x.1)
            .collect();
        let os = Series::new("", all);
        writeln!(
            out,
            "  {:<18} {:>6.1} s: {:>4} stalls ({} over 1 ms), longest {} us; oversleep p50 {} \
             p99 {} us; CPU busy (all work, the rig's too) and steal: {}",
            s.name,
            secs,
            inside.len(),
            over_ms,
            us(max),
            us(os.q(0.5)),
            us(os.q(0.99)),
            s.cpus
                .iter()
                .filter(|(c, _, _)| pr.allowed.contains(c))
                .map(|(c, b, st)| format!("cpu{c} {:.0}% {:.0} ms", b * 100.0, *st as f64 * 1e-6))
                .collect::<Vec<_>>()
                .join(", ")
        )?;
    }

    // ---- lockstep
    let mut rtf = f64::NAN;
    if let Some((oc, s)) = &lockstep {
        rtf = num(s, "real_time_factor");
        writeln!(
            out,
            "\nlockstep L assembly (the tests' mode, wait {}, same placement): {:.2} s simulated \
             in {:.2} s wall (start-up included): real-time factor {:.1} ({})",
            pr.wait.name(),
            num(s, "sim_s"),
            num(s, "wall_s"),
            rtf,
            outcome_text(oc)
        )?;
    }
    print!("{out}");

    // ---- files
    std::fs::write(dir.join("summary.csv"), &csv)?;
    std::fs::write(dir.join("report.txt"), &out)?;
    write_ticks(&dir.join("ticks.csv"), &rf)?;
    {
        let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join("samples.csv"))?);
        writeln!(w, "series,ns")?;
        for s in rf
            .series
            .iter()
            .chain(bases.iter().flat_map(|b| [&b.1, &b.2]))
        {
            for v in &s.ns {
                writeln!(w, "{},{v}", s.name)?;
            }
        }
        w.flush()?;
        let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join("detector.csv"))?);
        writeln!(w, "cpu,start_ns,oversleep_ns")?;
        for l in &logs {
            for (t, v) in &l.samples {
                writeln!(w, "{},{t},{v}", l.cpu)?;
            }
        }
        w.flush()?;
        let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join("stalls.csv"))?);
        writeln!(w, "cpu,start_ns,end_ns,oversleep_ns,segment")?;
        for (a, b, v, c) in &st {
            let seg = segs
                .iter()
                .find(|s| *a >= s.start_ns && *a < s.end_ns)
                .map_or("between", |s| s.name.as_str());
            writeln!(w, "{c},{a},{b},{v},{seg}")?;
        }
        w.flush()?;
    }
    let mut bt = String::new();
    writeln!(bt, "rate_hz = {}", pr.rate)?;
    writeln!(bt, "wait = {:?}", pr.wait.name())?;
    writeln!(bt, "placement = {:?}", pr.placement_text)?;
    writeln!(bt, "outcome = {:?}", outcome_text(&outcome))?;
    writeln!(bt, "cycles = {n}")?;
    writeln!(bt, "missed = {missed}")?;
    writeln!(bt, "missed_in_stall = {missed_st}")?;
    writeln!(bt, "late = {late}")?;
    writeln!(bt, "late_in_stall = {late_st}")?;
    writeln!(bt, "stalls = {}", st.len())?;
    writeln!(
        bt,
        "lockstep_real_time_factor = {}",
        if rtf.is_finite() { rtf } else { -1.0 }
    )?;
    writeln!(bt, "\n[p50_ns]")?;
    for s in rf
        .series
        .iter()
        .chain(bases.iter().flat_map(|b| [&b.1, &b.2]))
    {
        writeln!(bt, "{} = {}", s.name, s.q(0.5))?;
    }
    writeln!(bt, "\n[p99_ns]")?;
    for s in rf
        .series
        .iter()
        .chain(bases.iter().flat_map(|b| [&b.1, &b.2]))
    {
        writeln!(bt, "{} = {}", s.name, s.q(0.99))?;
    }
    std::fs::write(dir.join("bench.toml"), bt)?;

    crate::plot::register_font()?;
    let mut plotted: Vec<(String, &Series, bool)> = vec![("end to end".into(), e2e, false)];
    for (i, h) in HOPS.iter().enumerate() {
        plotted.push((
            format!("hop {} {h}", i + 1),
            get(&format!("hop{}", i + 1)),
            false,
        ));
    }
    for (k, iox, uds) in &bases {
        plotted.push((format!("bare iceoryx2, {}", k.tag()), iox, true));
        plotted.push((format!("bare Unix socket, {}", k.tag()), uds, true));
    }
    let title = format!(
        "float bench: {} Hz, wait {}, placement {}",
        pr.rate,
        pr.wait.name(),
        pr.placement_text
    );
    let svg = dir.join("latency_cdf.svg");
    draw_cdf(
        SVGBackend::new(&svg, (1200, 900)).into_drawing_area(),
        &plotted,
        &title,
    )
    .with_context(|| svg.display().to_string())?;
    let png = dir.join("latency_cdf.png");
    draw_cdf(
        BitMapBackend::new(&png, (1200, 900)).into_drawing_area(),
        &plotted,
        &title,
    )
    .with_context(|| png.display().to_string())?;
    say!(
        "\nwrote {} (summary.csv, samples.csv, ticks.csv, detector.csv, stalls.csv, bench.toml, \
         latency_cdf.svg/png; run folders rig/{})",
        dir.display(),
        if lockstep.is_some() {
            ", lockstep/"
        } else {
            ""
        }
    );
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_nearest_rank() {
        let s = Series::new("x", (1..=1000).rev().collect());
        assert_eq!(s.q(0.5), 500);
        assert_eq!(s.q(0.99), 990);
        assert_eq!(s.q(0.999), 999);
        assert_eq!(s.q(1.0), 1000);
        assert_eq!(Series::new("e", vec![]).q(0.5), 0);
    }

    #[test]
    fn hop_kinds_follow_the_placement() {
        let (of, kinds) = hop_kinds(Some([0, 1, 0, 1, 0]));
        assert_eq!(kinds, vec![HopKind::CrossCpu(0, 1), HopKind::SameCpu(0)]);
        assert_eq!(of[4], HopKind::SameCpu(0));
        assert_eq!(of[1], HopKind::CrossCpu(0, 1));
        let (_, kinds) = hop_kinds(None);
        assert_eq!(kinds, vec![HopKind::Unpinned]);
    }

    #[test]
    fn cycles_are_joined_by_tick_and_judged() {
        let period = 10_000_000;
        let rec = |tick, due, start, recv, sent| TickRecord {
            tick,
            due_ns: due,
            start_ns: start,
            recv_ns: recv,
            sent_ns: sent,
            compute_ns: 1,
        };
        let mut ticks = Vec::new();
        for k in 0..20u64 {
            let due = 1_000_000_000 + k * period;
            // Tick 15: the valve command came a period and a half late; tick 16 none.
            let back = match k {
                15 => due + 15_000_000,
                16 => 0,
                _ => due + 100_000,
            };
            ticks.push(Tick {
                r: [
                    Some(rec(k, due, due + 5_000, back, due + 10_000)),
                    Some(rec(k, 0, due + 20_000, due + 20_000, due + 30_000)),
                    Some(rec(k, 0, due + 40_000, due + 40_000, due + 50_000)),
                    Some(rec(k, 0, due + 60_000, due + 60_000, due + 70_000)),
                    Some(rec(k, 0, due + 12_000, due + 80_000, due + 90_000)),
                ],
            });
        }
        // A stall after tick 15's valve command came, within tick 16's window.
        let t16 = 1_000_000_000 + 16 * period;
        let stall = [(t16 + 6_000_000, t16 + 9_000_000, 2_000_000, 0)];
        let f = rig_figures(ticks, 1000, period, &stall);
        assert_eq!(f.ticks.len(), 10);
        let e2e = f.series.iter().find(|s| s.name == "e2e").unwrap();
        assert_eq!(e2e.q(0.5), 90_000);
        let hop1 = f.series.iter().find(|s| s.name == "hop1").unwrap();
        assert_eq!(hop1.q(0.5), 20_000);
        let wake4 = f.series.iter().find(|s| s.name == "wake4").unwrap();
        assert_eq!(wake4.q(0.5), 10_000);
        let late = f
            .series
            .iter()
            .find(|s| s.name == "lateness_plant")
            .unwrap();
        assert_eq!(late.q(1.0), 5_000);
        let fates: Vec<(Fate, bool)> = f.fates[5..7].to_vec();
        assert!(fates == vec![(Fate::Late, false), (Fate::Missed, true)]);
        assert!(f.fates[..5].iter().all(|x| x.0 == Fate::Ok));
    }
}
