//! `float bench`: latency of the real process set against bare transports, measured in
//! one invocation, with the host's stalls told apart from the rig's own cost.
//!
//! One run does, in this order, on the same wait strategy and CPU placement:
//!
//! 1. **The rig** in `realtime` for `--duration` seconds, started by [`crate::tools::up::up`] from
//!    a rig file derived from the user's (`bench_rig.toml`: clock, rate, `[timing]` with
//!    `record = true`), so it is exactly what `float up` runs with that file. Every process
//!    writes one [`TickRecord`] per tick; they are joined by tick into the end-to-end
//!    latency (the plant's tick published -> the valve command of that tick taken by the
//!    plant), each hop (`sent_ns` of a stage -> `sent_ns` of the next, the next stage's
//!    work included) and its transport part (-> the next stage took the sample), each
//!    process's compute time and period lateness, and the cycles missed or late.
//!    Meanwhile each process's read and write system calls, bytes written and context
//!    switches per tick are taken from its `/proc` counters (`procio.rs`).
//! 2. **The rig again**, for a few seconds, with `strace -c` on each process: every system
//!    call per tick (`syscalls.rs`; skipped without strace; its latencies not taken).
//! 3. With `--split`, **the bare zenoh round trip** over the bridges' link (`split.rs`).
//! 4. **Baselines**: the bare five-stage chain (`bench_peer --role chain`, a process per
//!    stage on the rig's CPUs at its priorities, the rig's payload on each hop, its wait,
//!    no work: what five processes in a chain can do on this host, the end to end's
//!    reference), then a bare one-way hop (`bench_peer`) over the rig's own iceoryx2
//!    `Pub`/`Sub` and over a Unix datagram socket, paced at the rig's rate, with the same
//!    wait strategy, on the CPUs of the rig's hops (one pair per kind of hop in the
//!    placement: same CPU, across CPUs, or unpinned).
//! 5. **Lockstep**: the L assembly (the rig file's scenario) in `lockstep`, as the tests
//!    run it; its real-time factor (simulated time / wall time, start-up included).
//!
//! With `--split` every run of the rig is each host's side through `float up --host`
//! (`split.rs`: how, and how the bridge crossings are taken without a shared clock).
//!
//! Beside all of them, a **stall detector** thread per CPU (pinned, `SCHED_FIFO` when
//! permitted) sleeps 1 ms in a loop and records every oversleep; an oversleep above
//! `--stall-us` is a host stall, and a late or missed cycle (or a tail sample) that
//! overlaps one is attributed to the host. Each CPU's busy and steal time of `/proc/stat`
//! per phase tell how much other work shared the host.
//!
//! The folder gets: `summary.csv` (the printed table), `samples.csv` (every raw sample,
//! `series,ns`), `ticks.csv` (the joined per-tick records), `detector.csv` (every
//! oversleep), `stalls.csv`, `bench.toml` (the key figures), `report.txt` (the printed
//! report), `latency_cdf.svg/png`, the baselines' raw CSV files, `strace/` (the traced
//! run's summaries), `zenoh_rtt.csv` (split), and the run folders `rig/`, `traced/` and
//! `lockstep/` (split: a folder per host in each).
//!
//! The run's phases are here ([`run`]); [`prepare`](fn@prepare) and the derived rig files in
//! `prepare.rs`, the stall detector in `stalls.rs`, the statistics in `stats.rs`, the
//! baselines in `baselines.rs`, the traced run in `syscalls.rs`, the split rig in
//! `split.rs`, and the printed report and the files in `report.rs`.
//!
//! [`TickRecord`]: float_shared::rig::timing::TickRecord

mod baselines;
pub mod peer;
mod prepare;
mod procio;
mod report;
pub mod split;
mod stalls;
mod stats;
mod syscalls;

pub use prepare::prepare;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::say;
use anyhow::{bail, Context, Result};
use float_shared::records::folder;
use float_shared::rig::sys::termination_requested;
use float_shared::rig::RigConfig;
use float_shared::rig::WaitMode;

use crate::tools::up::{self, Outcome, UpOptions};
use baselines::{hop_kinds, run_baselines, run_chain, HopKind};
use procio::{IoProbe, PerTick};
use stalls::{segment, stalls, DetectorLog, Detectors, Segment};
use stats::{first_measured, read_ticks, rig_figures, RigFigures, Series, Tick};

/// Ticks left out at the start of the rig run (page faults, cold caches, connections).
pub const WARMUP_TICKS: u64 = 10;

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
    /// `--split`: run a split rig as deployed, each host's side through its `--via`
    /// command, and measure the bridge crossings beside a bare zenoh round trip.
    pub split: bool,
    /// `--via HOST=COMMAND`: how a host's side is started (none: here).
    pub via: Vec<(String, Vec<String>)>,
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
    /// With `--split`: the hosts, how each is reached, where each stage runs.
    split: Option<split::SplitPlan>,
}

/// What the three phases measured.
struct Phases {
    /// How the rig run ended.
    outcome: Outcome,
    /// The rig's tick records, joined by tick.
    ticks: Vec<Tick>,
    /// Per kind of hop: the iceoryx2 and the Unix socket baselines.
    bases: Vec<(HopKind, Series, Series)>,
    /// The bare five-stage chain's end to end.
    chain: Series,
    /// How the lockstep run ended and its summary, unless skipped.
    lockstep: Option<(Outcome, toml::Table)>,
    /// Per process of the rig run: what it asked of the kernel per tick.
    io: BTreeMap<String, PerTick>,
    /// With `--split`: the bare zenoh round trips over the link.
    zenoh: Option<Series>,
    /// Every system call per tick of each process, from a traced run (none: no strace).
    syscalls: Option<syscalls::SyscallCounts>,
}

/// Everything the report shows: the phases' figures joined with the detector's stalls.
struct Results {
    /// The rig's figures.
    rf: RigFigures,
    /// Per kind of hop: the iceoryx2 and the Unix socket baselines.
    bases: Vec<(HopKind, Series, Series)>,
    /// The bare five-stage chain's end to end.
    chain: Series,
    /// The kind of each hop of the ring.
    kind_of: [HopKind; 5],
    /// How the rig run ended.
    outcome: Outcome,
    /// How the lockstep run ended and its summary, unless skipped.
    lockstep: Option<(Outcome, toml::Table)>,
    /// The detector threads' oversleeps.
    logs: Vec<DetectorLog>,
    /// The phases, with their CPU times.
    segs: Vec<Segment>,
    /// The host stalls: (start, end, oversleep, cpu), sorted by start.
    st: Vec<(u64, u64, u64, usize)>,
    /// Per process of the rig run: what it asked of the kernel per tick.
    io: BTreeMap<String, PerTick>,
    /// With `--split`: the bare zenoh round trips over the link.
    zenoh: Option<Series>,
    /// Every system call per tick of each process, from a traced run (none: no strace).
    syscalls: Option<syscalls::SyscallCounts>,
}

/// Runs the bench; returns the folder it wrote.
pub fn run(pr: &Prepared) -> Result<PathBuf> {
    let o = &pr.opts;
    let dir = o
        .out
        .clone()
        .unwrap_or_else(|| crate::tools::up::default_run_dir("bench"));
    let dir = folder::create_in_place(&dir, folder::Kind::Bench)?;
    let base_s = o.baseline_duration.unwrap_or(o.duration);
    let (kind_of, kinds) = hop_kinds(pr.cpus);
    report::announce(pr, &dir, base_s, &kinds);
    let (rt_rig, lk_rig) = prepare::write_rig_files(pr, &dir)?;
    // The detector watches every phase and is stopped whether they succeed or not.
    let detectors = Detectors::start(
        &pr.allowed,
        pr.rig.timing.highest_priority().saturating_add(1).min(99),
    );
    let mut segs = Vec::new();
    let phases = run_phases(pr, &dir, &rt_rig, &lk_rig, &kinds, base_s, &mut segs);
    let logs = detectors.finish();
    // The baselines' nodes ran in the rig's domain: its management segment goes with
    // them, as after `float up` (the lockstep run, when there is one, did so already).
    float_shared::rig::transport::remove_domain_management(&pr.rig.ipc);
    let results = judge(pr, phases?, kind_of, logs, segs);
    report::write_report(pr, &dir, &results)?;
    Ok(dir)
}

/// The rig, the baselines and the lockstep run, in this order, each a segment.
fn run_phases(
    pr: &Prepared,
    dir: &Path,
    rt_rig: &Path,
    lk_rig: &Path,
    kinds: &[HopKind],
    base_s: f64,
    segs: &mut Vec<Segment>,
) -> Result<Phases> {
    let (outcome, ticks, io) = run_rig(pr, dir, rt_rig, segs)?;
    let syscalls = run_traced(pr, dir, rt_rig, segs)?;
    let zenoh = match &pr.split {
        Some(plan) => Some(run_zenoh(pr, plan, dir, rt_rig, base_s, segs)?),
        None => None,
    };
    let chain = run_chain(pr, dir, base_s, segs)?;
    let bases = run_baselines(pr, dir, kinds, base_s, segs)?;
    let lockstep = run_lockstep(pr, dir, lk_rig, segs)?;
    Ok(Phases {
        outcome,
        ticks,
        bases,
        chain,
        lockstep,
        io,
        zenoh,
        syscalls,
    })
}

/// Phase 1: the rig in `realtime` through `float up` for the duration (a split rig:
/// each host's side); its tick records and each process's system calls and switches per
/// tick (over the duration's middle).
fn run_rig(
    pr: &Prepared,
    dir: &Path,
    rt_rig: &Path,
    segs: &mut Vec<Segment>,
) -> Result<(Outcome, Vec<Tick>, BTreeMap<String, PerTick>)> {
    let o = &pr.opts;
    say!("  running the rig ...");
    let rig_dir = dir.join("rig");
    // Start-up (about 0.3 s here), warm-up and the duration measured; a split rig's
    // plant starts once the bridges have joined (about a second between namespaces).
    let join_slack = if pr.split.is_some() { 5.0 } else { 0.0 };
    let (expect, settle) = expected_processes(pr);
    let max_wall = Duration::from_secs_f64(
        o.duration + (WARMUP_TICKS + 5) as f64 / pr.rate + 2.0 + join_slack,
    );
    let probe = IoProbe::start(
        std::fs::canonicalize(rt_rig)?,
        expect,
        settle,
        Duration::from_secs_f64((o.duration * 0.8).max(0.2)),
        pr.rate,
    );
    let launch = Launch::of(pr);
    let (outcome, records) = segment("rig", segs, || launch.run(rt_rig, &rig_dir, max_wall))?;
    let io = probe.finish();
    if outcome == Outcome::Interrupted {
        bail!("interrupted");
    }
    let ticks = read_ticks(&records)?;
    Ok((outcome, ticks, io))
}

/// How many of the rig's programs the `/proc` probes should find on this machine, and
/// how long after they appear the rig has settled (a split rig's plant starts once the
/// bridges have joined).
fn expected_processes(pr: &Prepared) -> (usize, Duration) {
    match &pr.split {
        // The probes know a process by its program's name: the bridges share one.
        Some(_) => {
            let list = pr.rig.process_list();
            let programs: std::collections::BTreeSet<&str> =
                list.iter().map(|e| e.command.as_str()).collect();
            (programs.len(), Duration::from_secs(6))
        }
        None => (
            float_shared::rig::PIPELINE.len() + 1,
            Duration::from_secs(1),
        ),
    }
}

/// Phase 1a: the rig again, briefly, with `strace -c` on each of its processes here:
/// every system call per tick (none if strace is not installed).
fn run_traced(
    pr: &Prepared,
    dir: &Path,
    rt_rig: &Path,
    segs: &mut Vec<Segment>,
) -> Result<Option<syscalls::SyscallCounts>> {
    if !syscalls::available() {
        say!("  system calls per tick: not counted (strace is not installed)");
        return Ok(None);
    }
    say!("  the rig again under strace -c, for its system calls ...");
    let (expect, settle) = expected_processes(pr);
    let max_wall = settle + Duration::from_secs_f64(syscalls::WINDOW_S + 3.0);
    let (rig, run_dir) = (rt_rig.to_path_buf(), dir.join("traced"));
    let launch = Launch::of(pr);
    let counts = segment("traced", segs, || {
        syscalls::count(
            &std::fs::canonicalize(rt_rig)?,
            &dir.join("strace"),
            expect,
            settle,
            pr.rate,
            move || {
                if launch.run(&rig, &run_dir, max_wall)?.0 == Outcome::Interrupted {
                    bail!("interrupted");
                }
                Ok(())
            },
        )
    })?;
    Ok(Some(counts))
}

/// How long a split rig's bridges wait for each other (`[bridge] join_timeout_s`).
fn join_timeout(pr: &Prepared) -> Duration {
    Duration::from_secs_f64(pr.rig.bridge.as_ref().map_or(0.0, |b| b.join_timeout_s))
}

/// Phase 1b, split rigs: the bare zenoh round trip over the bridges' link, as many pings
/// at the rig's rate as the baselines' duration holds.
fn run_zenoh(
    pr: &Prepared,
    plan: &split::SplitPlan,
    dir: &Path,
    rt_rig: &Path,
    base_s: f64,
    segs: &mut Vec<Segment>,
) -> Result<Series> {
    say!("  bare zenoh round trip over the link ...");
    let count = (base_s * pr.rate).round().max(1.0) as u64;
    let s = segment("zenoh", segs, || {
        split::run_zenoh(plan, rt_rig, dir, pr.rate, count, join_timeout(pr))
    })?;
    if termination_requested() {
        bail!("interrupted");
    }
    Ok(s)
}

/// Phase 3: the lockstep L assembly, unless skipped; how it ended and its summary.
fn run_lockstep(
    pr: &Prepared,
    dir: &Path,
    lk_rig: &Path,
    segs: &mut Vec<Segment>,
) -> Result<Option<(Outcome, toml::Table)>> {
    let o = &pr.opts;
    let lockstep = if o.skip_lockstep {
        None
    } else {
        say!("  lockstep L assembly ...");
        let lk_dir = dir.join("lockstep");
        let limit = Duration::from_secs(600);
        // The recorder's summary has the simulated time.
        let launch = Launch::of(pr);
        let (oc, summary_dir) = segment("lockstep", segs, || launch.run(lk_rig, &lk_dir, limit))?;
        if oc == Outcome::Interrupted {
            bail!("interrupted");
        }
        Some((oc, run_summary(&summary_dir)?))
    };
    Ok(lockstep)
}

/// Where a run of the rig goes: `float up` on this host, or each host's side of a split
/// rig (its plan and the bridges' join timeout).
#[derive(Clone)]
struct Launch(Option<(split::SplitPlan, Duration)>);

impl Launch {
    /// The bench's way of running its rig.
    fn of(pr: &Prepared) -> Self {
        Self(pr.split.clone().map(|p| (p, join_timeout(pr))))
    }

    /// Runs `rig` into `out` for at most `max_wall`; how it ended and the recorder's run
    /// folder (where every stage's tick records and the summary with the simulated time
    /// are).
    fn run(&self, rig: &Path, out: &Path, max_wall: Duration) -> Result<(Outcome, PathBuf)> {
        match &self.0 {
            Some((plan, join)) => {
                let (oc, folders) = split::run_up(plan, rig, out, max_wall, *join)?;
                Ok((oc, folders[&plan.recorder_host].clone()))
            }
            None => {
                let (_, oc) = up::up(
                    rig,
                    &UpOptions {
                        out: Some(out.to_path_buf()),
                        max_wall: Some(max_wall),
                        quiet: true,
                        ..Default::default()
                    },
                )?;
                Ok((oc, out.to_path_buf()))
            }
        }
    }
}

/// A run folder's `summary.toml`.
fn run_summary(dir: &Path) -> Result<toml::Table> {
    let p = dir.join("summary.toml");
    let text = std::fs::read_to_string(&p).with_context(|| p.display().to_string())?;
    text.parse::<toml::Table>()
        .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
}

/// The rig's figures of the measured ticks, with the detector's host stalls.
fn judge(
    pr: &Prepared,
    phases: Phases,
    kind_of: [HopKind; 5],
    logs: Vec<DetectorLog>,
    segs: Vec<Segment>,
) -> Results {
    let o = &pr.opts;
    let threshold = (o.stall_us * 1e3) as u64;
    let st = stalls(&logs, threshold);
    let count = (o.duration * pr.rate).round().max(1.0) as u64;
    let first = first_measured(&phases.ticks, pr.split.is_some());
    let mut rf = rig_figures(phases.ticks, first, count, pr.rig.period_ns(), &st);
    if (rf.ticks.len() as u64) < count {
        say!(
            "  note: {} of the {count} ticks of the duration were run and measured (from tick \
             {first}); see the rig's run folder",
            rf.ticks.len()
        );
    }
    if let Some(plan) = &pr.split {
        let crossing = split::crossing_series(&rf.ticks, &plan.crosses);
        rf.series.push(crossing);
    }
    Results {
        rf,
        bases: phases.bases,
        chain: phases.chain,
        kind_of,
        outcome: phases.outcome,
        lockstep: phases.lockstep,
        logs,
        segs,
        st,
        io: phases.io,
        zenoh: phases.zenoh,
        syscalls: phases.syscalls,
    }
}
