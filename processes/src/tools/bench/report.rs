//! The report of `float bench`: the announcement of the run; the latency table (printed,
//! `summary.csv`), the cycles, host stalls and lockstep figures (printed, `report.txt`);
//! the raw files (`samples.csv`, `ticks.csv`, `detector.csv`, `stalls.csv`), the key
//! figures (`bench.toml`) and the latency CDF plot (`latency_cdf.svg/png`).

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

use anyhow::{bail, Context, Result};
use float_shared::records::summary::BenchSummary;
use float_shared::rig::WaitMode;
use float_shared::rig::{cpu_list_text, PIPELINE};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::baselines::HopKind;
use super::stalls::overlaps;
use super::stats::{d, Fate, RigFigures, Series, HOPS, PLANT_PARTS};
use super::{Prepared, Results, WARMUP_TICKS};
use crate::say;
use crate::tools::up::Outcome;

/// The table's quantiles and their column names.
const QUANTILES: [(f64, &str); 5] = [
    (0.5, "p50"),
    (0.9, "p90"),
    (0.99, "p99"),
    (0.999, "p99.9"),
    (1.0, "max"),
];

/// Nanoseconds as microseconds, with 2, 1 or 0 decimals as they grow.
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

/// A row of the printed table: label, samples, the baseline's p50 and p99 it is compared
/// with.
type TableRow<'a> = (String, &'a Series, Option<(u64, u64)>);

/// Prints what the bench is about to run, with the notes on the preparation and on the
/// wait strategy.
pub(super) fn announce(pr: &Prepared, dir: &Path, base_s: f64, kinds: &[HopKind]) {
    let o = &pr.opts;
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
        let t = &pr.rig.timing;
        say!(
            "  SCHED_FIFO with mlockall, priorities {} (recorder {}), the baseline peers as the stages they stand for",
            PIPELINE
                .iter()
                .map(|p| format!("{p} {}", t.priority_of(p)))
                .collect::<Vec<_>>()
                .join(", "),
            t.priority_of("recorder")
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
}

/// Prints the report and writes every file of the folder but the rig files and the
/// baselines' own.
pub(super) fn write_report(pr: &Prepared, dir: &Path, r: &Results) -> Result<()> {
    let table = latency_table(pr, r);
    let (mut out, csv) = format_table(&table)?;
    if let Some(plan) = &pr.split {
        write_split_note(&mut out, plan)?;
    }
    let cycles = Cycles::of(&r.rf);
    write_cycles(&mut out, pr, r, &cycles)?;
    write_host_stalls(&mut out, pr, r)?;
    write_kernel(&mut out, r)?;
    write_syscalls(&mut out, r)?;
    let rtf = write_lockstep(&mut out, pr, r)?;
    print!("{out}");
    std::fs::write(dir.join("summary.csv"), &csv)?;
    std::fs::write(dir.join("report.txt"), &out)?;
    write_ticks(&dir.join("ticks.csv"), &r.rf)?;
    write_raw_files(dir, r)?;
    write_bench_toml(dir, pr, r, &cycles, rtf)?;
    plot_latency_cdf(dir, pr, r)?;
    say!(
        "\nwrote {} (summary.csv, samples.csv, ticks.csv, detector.csv, stalls.csv, bench.toml, \
         latency_cdf.svg/png{}; run folders rig/{}{})",
        dir.display(),
        if r.syscalls.is_some() {
            ", strace/"
        } else {
            ""
        },
        if r.syscalls.is_some() {
            ", traced/"
        } else {
            ""
        },
        if r.lockstep.is_some() {
            ", lockstep/"
        } else {
            ""
        }
    );
    Ok(())
}

/// The rows of the latency table: end to end, hops, transports, compute, lateness,
/// baselines, each with the baseline it is compared with.
fn latency_table<'a>(pr: &'a Prepared, r: &'a Results) -> Vec<TableRow<'a>> {
    let Results {
        rf,
        bases,
        kind_of,
        chain,
        zenoh,
        ..
    } = r;
    let split = pr.split.as_ref();
    let base_of = |k: HopKind| bases.iter().find(|b| b.0.tag() == k.tag()).unwrap();
    let get = |name: &str| rf.get(name);
    let mut table: Vec<TableRow> = Vec::new();
    let e2e = get("e2e");
    let sum_base = |p: f64| -> u64 { kind_of.iter().map(|k| base_of(*k).1.q(p)).sum() };
    table.push((
        "end to end (plant tick -> its valve command at the plant)".into(),
        e2e,
        Some((chain.q(0.5), chain.q(0.99))),
    ));
    table.push((
        "bare five-stage chain, end to end (no work)".into(),
        chain,
        Some((sum_base(0.5), sum_base(0.99))),
    ));
    if let (Some(plan), Some(z)) = (split, zenoh) {
        let k = plan.crossings() as u64;
        table.push((
            format!("  the tick's {k} bridge crossings (end to end - each host's part)"),
            get("bridge"),
            Some((z.q(0.5) * k / 2, z.q(0.99) * k / 2)),
        ));
        table.push((
            "  bare zenoh round trip, same link (PSD frame out, valve command back)".into(),
            z,
            None,
        ));
    }
    let across = |i: usize| match split {
        Some(p) if p.crosses[i] => " [across hosts]",
        _ => "",
    };
    for (i, h) in HOPS.iter().enumerate() {
        let b = &base_of(kind_of[i]).1;
        table.push((
            format!("  hop {} {h} (sent -> sent){}", i + 1, across(i)),
            get(&format!("hop{}", i + 1)),
            Some((b.q(0.5), b.q(0.99))),
        ));
    }
    for (i, h) in HOPS.iter().enumerate() {
        let b = &base_of(kind_of[i]).1;
        table.push((
            format!("  transport {} {h} (sent -> taken){}", i + 1, across(i)),
            get(&format!("wake{}", i + 1)),
            Some((b.q(0.5), b.q(0.99))),
        ));
    }
    for p in PIPELINE {
        table.push((format!("compute {p}"), get(&format!("compute_{p}")), None));
    }
    for part in PLANT_PARTS {
        table.push((
            format!("  plant's {part}"),
            get(&format!("plant_{part}")),
            None,
        ));
    }
    for (label, series) in [
        ("CPU time (per tick)", "cpu"),
        ("runnable, not running", "runq"),
    ] {
        for p in PIPELINE {
            table.push((format!("{label} {p}"), get(&format!("{series}_{p}")), None));
        }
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
    for (k, iox, uds) in bases {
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
    table
}

/// The printed table with its footnote, and `summary.csv`.
fn format_table(table: &[TableRow]) -> Result<(String, String)> {
    let mut out = String::new();
    let wname = table.iter().map(|r| r.0.len()).max().unwrap_or(10);
    writeln!(
        out,
        "\n{:<wname$} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7}",
        "latency (us)", "n", "p50", "p90", "p99", "p99.9", "max", "p50 x", "p99 x"
    )?;
    let mut csv =
        String::from("series,label,n,p50_ns,p90_ns,p99_ns,p999_ns,max_ns,ref_p50_ns,ref_p99_ns\n");
    for (label, s, r) in table {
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
        "  x: ratio to the bare iceoryx2 hop of the same kind (end to end: to the bare \
         five-stage chain of the same run; the chain: to the sum of the five hops' baselines \
         at that percentile; Unix socket: to the iceoryx2 hop). A hop \
         includes the next stage's work; its transport part ends when that stage took the \
         sample. Compute: input taken -> output stamped (the plant: its busy time in the tick, \
         actuation wait excluded; its parts: frames made, frames sent, step with its \
         records), wall time, so it counts the time others preempted it. CPU time: what the \
         process's thread ran per tick, and runnable, not running: how long it waited for a \
         CPU (woken or preempted), both from the scheduler (/proc/thread-self/schedstat). Warm-up: the first {WARMUP_TICKS} ticks are left out. The bare \
         hops are paced at the rig's rate, so both ends sleep between samples (as the plant \
         and the PSD acquisition do); a later hop of the rig finds its receiver blocked \
         moments before and can beat them."
    )?;
    Ok((out, csv))
}

/// The footnote of a split rig's rows.
fn write_split_note(out: &mut String, plan: &super::split::SplitPlan) -> Result<()> {
    writeln!(
        out,
        "  across hosts ({}): the crossings are the end to end (on the plant's clock) less \
         every stage's own time and every hop that stays on one host (each on its host's \
         clock): the bridges out and in, the link and the next stage's wake-up, for the {} \
         hops that cross; x: to the bare zenoh round trip times {}/2, pinged over the same \
         link right after the rig ran (the bridges down), a PSD frame's bytes out and a valve \
         command's back. The hops marked [across hosts] subtract two hosts' stamps: right \
         only where they share a clock (namespaces on one machine).",
        plan.stage_host
            .iter()
            .zip(PIPELINE)
            .map(|(h, p)| format!("{p} on {h}"))
            .collect::<Vec<_>>()
            .join(", "),
        plan.crossings(),
        plan.crossings()
    )?;
    Ok(())
}

/// The cycles missed and late, in all and during a host stall.
struct Cycles {
    n: usize,
    missed: usize,
    late: usize,
    missed_st: usize,
    late_st: usize,
}

impl Cycles {
    fn of(rf: &RigFigures) -> Self {
        let n = rf.fates.len();
        let of_fate = |f: Fate| rf.fates.iter().filter(|x| x.0 == f).count();
        let count_st = |f: Fate| rf.fates.iter().filter(|x| x.0 == f && x.1).count();
        let (missed, late) = (of_fate(Fate::Missed), of_fate(Fate::Late));
        let (missed_st, late_st) = (count_st(Fate::Missed), count_st(Fate::Late));
        Cycles {
            n,
            missed,
            late,
            missed_st,
            late_st,
        }
    }
}

/// The cycles' paragraph: missed and late cycles, the e2e tail, and how many of each a
/// host stall overlapped.
fn write_cycles(out: &mut String, pr: &Prepared, r: &Results, c: &Cycles) -> Result<()> {
    let Results {
        rf, st, outcome, ..
    } = r;
    let Cycles {
        n,
        missed,
        late,
        missed_st,
        late_st,
    } = c;
    let e2e = rf.get("e2e");
    let p99 = e2e.q(0.99);
    let mut tail = (0usize, 0usize);
    for t in &rf.ticks {
        let p = t.r[0].unwrap();
        if let Some(v) = d(p.sent_ns, p.recv_ns) {
            if v > p99 {
                tail.0 += 1;
                if overlaps(st, p.sent_ns, p.recv_ns) {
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
        outcome_text(outcome),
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
    Ok(())
}

/// The host stalls' paragraph: per phase, the stalls, the oversleeps and each CPU's busy
/// and steal time.
fn write_host_stalls(out: &mut String, pr: &Prepared, r: &Results) -> Result<()> {
    let Results { st, logs, segs, .. } = r;
    let o = &pr.opts;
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
    for s in segs {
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
    Ok(())
}

/// The lockstep run's line, if it ran; returns its real-time factor (NaN if not).
fn write_lockstep(out: &mut String, pr: &Prepared, r: &Results) -> Result<f64> {
    let mut rtf = f64::NAN;
    if let Some((oc, s)) = &r.lockstep {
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
    Ok(rtf)
}

/// `samples.csv` (every series' samples), `detector.csv` (every oversleep) and
/// `stalls.csv` (the host stalls with their phase).
fn write_raw_files(dir: &Path, r: &Results) -> Result<()> {
    let Results {
        rf,
        bases,
        logs,
        segs,
        st,
        ..
    } = r;
    let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join("samples.csv"))?);
    writeln!(w, "series,ns")?;
    for s in rf
        .series
        .iter()
        .chain(bases.iter().flat_map(|b| [&b.1, &b.2]))
        .chain([&r.chain])
        .chain(&r.zenoh)
    {
        for v in &s.ns {
            writeln!(w, "{},{v}", s.name)?;
        }
    }
    w.flush()?;
    let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join("detector.csv"))?);
    writeln!(w, "cpu,start_ns,oversleep_ns")?;
    for l in logs {
        for (t, v) in &l.samples {
            writeln!(w, "{},{t},{v}", l.cpu)?;
        }
    }
    w.flush()?;
    let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join("stalls.csv"))?);
    writeln!(w, "cpu,start_ns,end_ns,oversleep_ns,segment")?;
    for (a, b, v, c) in st {
        let seg = segs
            .iter()
            .find(|s| *a >= s.start_ns && *a < s.end_ns)
            .map_or("between", |s| s.name.as_str());
        writeln!(w, "{c},{a},{b},{v},{seg}")?;
    }
    w.flush()?;
    Ok(())
}

/// `bench.toml`: the key figures, every series' p50 and p99, and each process's system
/// calls and switches per tick.
fn write_bench_toml(dir: &Path, pr: &Prepared, r: &Results, c: &Cycles, rtf: f64) -> Result<()> {
    let all = || {
        r.rf.series
            .iter()
            .chain(r.bases.iter().flat_map(|b| [&b.1, &b.2]))
            .chain([&r.chain])
            .chain(&r.zenoh)
    };
    let bridge_ratio = |q: f64| match (&pr.split, &r.zenoh) {
        (Some(plan), Some(z)) => {
            let (a, b) = (
                r.rf.get("bridge").q(q),
                z.q(q) * plan.crossings() as u64 / 2,
            );
            if a == 0 || b == 0 {
                -1.0
            } else {
                a as f64 / b as f64
            }
        }
        _ => -1.0,
    };
    let ratio = |q: f64| {
        let (a, b) = (r.rf.get("e2e").q(q), r.chain.q(q));
        if a == 0 || b == 0 {
            -1.0
        } else {
            a as f64 / b as f64
        }
    };
    let summary = BenchSummary {
        rate_hz: pr.rate,
        wait: pr.wait.name().to_string(),
        placement: pr.placement_text.clone(),
        outcome: outcome_text(&r.outcome),
        cycles: c.n,
        missed: c.missed,
        missed_in_stall: c.missed_st,
        late: c.late,
        late_in_stall: c.late_st,
        stalls: r.st.len(),
        lockstep_real_time_factor: if rtf.is_finite() { rtf } else { -1.0 },
        p50_ns: all().map(|s| (s.name.clone(), s.q(0.5))).collect(),
        p99_ns: all().map(|s| (s.name.clone(), s.q(0.99))).collect(),
        per_tick: r.io.clone(),
        e2e_over_chain_p50: ratio(0.5),
        e2e_over_chain_p99: ratio(0.99),
        syscalls_per_tick: r
            .syscalls
            .as_ref()
            .map(|c| {
                c.per_process
                    .iter()
                    .map(|(n, v)| (n.clone(), v.total))
                    .collect()
            })
            .unwrap_or_default(),
        bridge_over_zenoh_p50: bridge_ratio(0.5),
        bridge_over_zenoh_p99: bridge_ratio(0.99),
    };
    std::fs::write(dir.join("bench.toml"), toml::to_string(&summary)?)?;
    Ok(())
}

/// The processes' system calls and switches per tick (from their `/proc` counters).
fn write_kernel(out: &mut String, r: &Results) -> Result<()> {
    if r.io.is_empty() {
        writeln!(
            out,
            "
per tick, from /proc: not measured (the rig ended early)"
        )?;
        return Ok(());
    }
    writeln!(
        out,
        "
per tick, from /proc (read/write: the read- and write-family system calls, file \
         and pipe I/O; iceoryx2's socket calls are not in them; switches: blocked / \
         preempted):"
    )?;
    writeln!(
        out,
        "  {:<11} {:>7} {:>7} {:>9} {:>9} {:>9}",
        "process", "reads", "writes", "bytes", "blocked", "preempted"
    )?;
    for (name, t) in &r.io {
        writeln!(
            out,
            "  {:<11} {:>7.2} {:>7.2} {:>9.0} {:>9.2} {:>9.2}",
            name,
            t.read_calls,
            t.write_calls,
            t.write_bytes,
            t.voluntary_switches,
            t.involuntary_switches
        )?;
    }
    Ok(())
}

/// Every system call per tick of each process, from the traced run.
fn write_syscalls(out: &mut String, r: &Results) -> Result<()> {
    let Some(c) = &r.syscalls else {
        writeln!(
            out,
            "\nsystem calls per tick: not counted (strace is not installed)"
        )?;
        return Ok(());
    };
    writeln!(
        out,
        "\nsystem calls per tick (strace -c -f on each process, the rig run again for {:.0} \
         ticks; traced, so slowed: counts, not times):",
        c.ticks
    )?;
    writeln!(out, "  {:<11} {:>7}  of which", "process", "calls")?;
    for (name, calls) in &c.per_process {
        let top: Vec<String> = calls
            .each
            .iter()
            .take(6)
            .map(|(n, v)| format!("{n} {v:.2}"))
            .collect();
        writeln!(out, "  {name:<11} {:>7.2}  {}", calls.total, top.join(", "))?;
    }
    Ok(())
}

/// `latency_cdf.svg` and `.png`: the CDF and the tail of end to end, the hops and the
/// baselines.
fn plot_latency_cdf(dir: &Path, pr: &Prepared, r: &Results) -> Result<()> {
    let Results { rf, bases, .. } = r;
    let e2e = rf.get("e2e");
    let get = |name: &str| rf.get(name);
    crate::tools::plot::register_font()?;
    let mut plotted: Vec<(String, &Series, bool)> = vec![
        ("end to end".into(), e2e, false),
        ("bare five-stage chain".into(), &r.chain, true),
    ];
    for (i, h) in HOPS.iter().enumerate() {
        plotted.push((
            format!("hop {} {h}", i + 1),
            get(&format!("hop{}", i + 1)),
            false,
        ));
    }
    if let Some(z) = &r.zenoh {
        plotted.push(("bridge crossings of a tick".into(), get("bridge"), false));
        plotted.push(("bare zenoh round trip".into(), z, true));
    }
    for (k, iox, uds) in bases {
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
    Ok(())
}

/// `ticks.csv`: the joined per-tick records, with each tick's e2e, fate and stall.
fn write_ticks(path: &Path, f: &RigFigures) -> Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut h = String::from("tick,due_ns");
    for p in PIPELINE {
        h +=
            &format!(",{p}_start_ns,{p}_recv_ns,{p}_sent_ns,{p}_compute_ns,{p}_cpu_ns,{p}_runq_ns");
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
                    ",{},{},{},{},{},{}",
                    r.start_ns, r.recv_ns, r.sent_ns, r.compute_ns, r.cpu_ns, r.runq_ns
                )?,
                None => write!(w, ",,,,,,")?,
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

/// The plot's font family.
const FONT: &str = "sans-serif";

/// The colour of the `i`-th plotted series.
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

/// The CDF (top) and the tail (bottom, log) of the plotted series, with a legend.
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

/// A number of a summary table (NaN if absent).
fn num(t: &toml::Table, k: &str) -> f64 {
    t.get(k)
        .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
        .unwrap_or(f64::NAN)
}

/// How a run ended, for the report.
fn outcome_text(o: &Outcome) -> String {
    match o {
        Outcome::Done => "done".into(),
        Outcome::TimedOut => "stopped at the duration".into(),
        Outcome::Interrupted => "interrupted".into(),
        Outcome::Failed(m) => format!("failed: {m}"),
        Outcome::Died(n, h) => format!("{n} died ({h})"),
    }
}
