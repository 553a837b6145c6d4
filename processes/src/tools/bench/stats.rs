//! The statistics of `float bench`: sorted series of samples with nearest-rank
//! quantiles, the per-tick records of the five processes joined by tick, what became of
//! each cycle, and the rig's series (end to end, hops, transports, compute, lateness).

use std::collections::HashMap;
use std::path::Path;

use anyhow::{Context, Result};
use float_shared::rig::timing::{self, TickRecord};
use float_shared::rig::PIPELINE;

use super::stalls::overlaps;
use super::WARMUP_TICKS;

/// A named set of samples (ns), sorted.
pub(super) struct Series {
    /// The series' name (in samples.csv, bench.toml, summary.csv).
    pub(super) name: String,
    /// The samples (ns), sorted.
    pub(super) ns: Vec<u64>,
}

impl Series {
    /// The series of the samples `ns`, sorted.
    pub(super) fn new(name: impl Into<String>, mut ns: Vec<u64>) -> Self {
        ns.sort_unstable();
        Self {
            name: name.into(),
            ns,
        }
    }

    /// The nearest-rank quantile `p` (0..1); 0 when empty.
    pub(super) fn q(&self, p: f64) -> u64 {
        if self.ns.is_empty() {
            return 0;
        }
        let n = self.ns.len();
        let i = ((p * n as f64).ceil() as usize).clamp(1, n) - 1;
        self.ns[i]
    }
}

/// The joined records of one tick.
#[derive(Clone, Copy)]
pub(super) struct Tick {
    /// Per stage of `PIPELINE`, its record of the tick.
    pub(super) r: [Option<TickRecord>; 5],
}

/// The plant's parts of a tick, as in [`TickRecord::parts_ns`].
pub(super) const PLANT_PARTS: [&str; 3] = ["frames", "sends", "step"];

/// The hops of the ring: stage i -> stage i + 1 (the last back to the plant).
pub(super) const HOPS: [&str; 5] = [
    "plant->psd",
    "psd->estimator",
    "estimator->supervisor",
    "supervisor->actuator",
    "actuator->plant",
];

/// The tick records of the rig run in `dir` (the recorder's), joined by the plant's
/// ticks.
pub(super) fn read_ticks(dir: &Path) -> Result<Vec<Tick>> {
    let mut maps: Vec<HashMap<u64, TickRecord>> = Vec::new();
    for p in PIPELINE {
        let path = dir.join(format!("timing_{p}.bin"));
        let recs = timing::read_tick_log(&path)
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
pub(super) enum Fate {
    /// Actuated within the tick's period.
    Ok,
    /// The actuation came after the tick's period had ended.
    Late,
    /// The plant got no actuation for the tick, or the actuator no command for it.
    Missed,
}

/// The figures of the rig run.
pub(super) struct RigFigures {
    /// `e2e`, `hop1..5`, `wake1..5`, `compute_<stage>`, `lateness_<stage>`.
    pub(super) series: Vec<Series>,
    /// The ticks measured (warm-up left out).
    pub(super) ticks: Vec<Tick>,
    /// Per tick: its fate, and whether a host stall overlapped it (not `Ok` only).
    pub(super) fates: Vec<(Fate, bool)>,
    /// The time the measured ticks span (s).
    pub(super) measured_s: f64,
}

impl RigFigures {
    /// The series `name` (one of those of [`RigFigures::series`]).
    pub(super) fn get(&self, name: &str) -> &Series {
        self.series.iter().find(|s| s.name == name).unwrap()
    }
}

/// `b - a`, when both are set (non-zero) and `b` is not before `a`.
pub(super) fn d(a: u64, b: u64) -> Option<u64> {
    if a == 0 || b == 0 {
        None
    } else {
        b.checked_sub(a)
    }
}

/// The first tick measured: `WARMUP_TICKS` after the first; with `after_first_actuated`
/// (a split rig, whose plant may start ticking before the far side is up), after the
/// first tick whose valve command reached the plant.
pub(super) fn first_measured(ticks: &[Tick], after_first_actuated: bool) -> u64 {
    let first = if after_first_actuated {
        ticks
            .iter()
            .filter_map(|t| t.r[0])
            .find(|p| p.recv_ns != 0)
            .map_or(0, |p| p.tick)
    } else {
        0
    };
    first + WARMUP_TICKS
}

/// The figures of ticks `first .. first + count`.
pub(super) fn rig_figures(
    ticks: Vec<Tick>,
    first: u64,
    count: u64,
    period_ns: u64,
    stalls: &[(u64, u64, u64, usize)],
) -> RigFigures {
    let ticks: Vec<Tick> = ticks
        .into_iter()
        .filter(|t| t.r[0].is_some_and(|p| p.tick >= first && p.tick < first + count))
        .collect();
    let mut e2e = Vec::new();
    let mut hop: [Vec<u64>; 5] = Default::default();
    let mut wake: [Vec<u64>; 5] = Default::default();
    let mut compute: [Vec<u64>; 5] = Default::default();
    let mut cpu: [Vec<u64>; 5] = Default::default();
    let mut runq: [Vec<u64>; 5] = Default::default();
    let mut parts: [Vec<u64>; 3] = Default::default();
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
            // Zero: no scheduler statistics on this host (or a first-version record).
            if r.cpu_ns > 0 {
                cpu[i].push(r.cpu_ns);
                runq[i].push(r.runq_ns);
            }
            if i == 0 && r.parts_ns.iter().any(|x| *x > 0) {
                for (k, v) in r.parts_ns.iter().enumerate() {
                    parts[k].push(*v);
                }
            }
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
    for (i, v) in cpu.into_iter().enumerate() {
        series.push(Series::new(format!("cpu_{}", PIPELINE[i]), v));
    }
    for (i, v) in runq.into_iter().enumerate() {
        series.push(Series::new(format!("runq_{}", PIPELINE[i]), v));
    }
    for (k, v) in parts.into_iter().enumerate() {
        series.push(Series::new(format!("plant_{}", PLANT_PARTS[k]), v));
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
    fn cycles_are_joined_by_tick_and_judged() {
        let period = 10_000_000;
        let rec = |tick, due, start, recv, sent| TickRecord {
            tick,
            due_ns: due,
            start_ns: start,
            recv_ns: recv,
            sent_ns: sent,
            compute_ns: 1,
            ..TickRecord::default()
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
        assert_eq!(first_measured(&ticks, false), WARMUP_TICKS);
        assert_eq!(first_measured(&ticks, true), WARMUP_TICKS);
        let mut late_start = ticks.clone();
        for t in &mut late_start[..3] {
            t.r[0].as_mut().unwrap().recv_ns = 0;
        }
        assert_eq!(first_measured(&late_start, true), 3 + WARMUP_TICKS);
        assert_eq!(first_measured(&late_start, false), WARMUP_TICKS);
        let f = rig_figures(ticks, WARMUP_TICKS, 1000, period, &stall);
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
