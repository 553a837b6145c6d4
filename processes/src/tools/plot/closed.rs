//! What the closed-loop plots draw, computed from a run folder's files (no drawing
//! here, so the numbers are tested on their own): the estimate errors against the truth
//! with their 3-sigma band, the valve on-times of each nozzle per tick, the hold
//! intervals, and the capture offsets.

use std::f64::consts::{PI, TAU};

use super::data::{ActuationSample, Data, EstimateSample, PlantEvent, Run, SystemRow};

/// The quantities of an estimate, in the order of its state: x, y, theta, vx, vy, omega.
pub(super) const QUANTITIES: usize = 6;

/// One point of an estimate's error: time, estimate minus truth, and three standard
/// deviations (for x, y, theta; `None` for the rates, whose variances `estimates.csv`
/// does not carry).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct ErrorPoint {
    pub(super) t: f64,
    pub(super) error: f64,
    pub(super) three_sigma: Option<f64>,
}

/// The error of quantity `q` (0..6) of system `s` (0 RS, 1 MS, 2 AS), in SI units, cut
/// into runs of consecutive valid estimates (an invalid or non-finite estimate, one
/// outside the truth's time span, or estimates missing for more than 2.5 times their
/// usual spacing end a run). Angles are wrapped to (-pi, pi].
pub(super) fn estimate_error(data: &Data, run: &Run, s: usize, q: usize) -> Vec<Vec<ErrorPoint>> {
    let truth = &data.systems[s];
    // Estimates that did not come (a stalled estimator) are a gap too.
    let mut spacing: Vec<f64> = run.estimates.windows(2).map(|w| w[1].t - w[0].t).collect();
    spacing.sort_by(f64::total_cmp);
    let max_step = spacing
        .get(spacing.len() / 2)
        .map_or(f64::INFINITY, |d| 2.5 * d);
    let mut runs: Vec<Vec<ErrorPoint>> = Vec::new();
    let mut current: Vec<ErrorPoint> = Vec::new();
    for e in &run.estimates {
        if current.last().is_some_and(|p| e.t - p.t > max_step) {
            runs.push(std::mem::take(&mut current));
        }
        match error_point(e, truth, s, q) {
            Some(p) => current.push(p),
            None if !current.is_empty() => runs.push(std::mem::take(&mut current)),
            None => {}
        }
    }
    if !current.is_empty() {
        runs.push(current);
    }
    runs
}

fn error_point(e: &EstimateSample, truth: &[SystemRow], s: usize, q: usize) -> Option<ErrorPoint> {
    if e.valid & (1 << s) == 0 {
        return None;
    }
    let est = e.state[s][q];
    let real = truth_at(truth, e.t)?[q];
    let mut error = est - real;
    if q == 2 {
        error = wrap(error);
    }
    let three_sigma = (q < 3).then(|| 3.0 * e.sigma[s][q]);
    if !error.is_finite() || three_sigma.is_some_and(|b| !b.is_finite() || b < 0.0) {
        return None;
    }
    Some(ErrorPoint {
        t: e.t,
        error,
        three_sigma,
    })
}

/// `a` wrapped to (-pi, pi].
fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w == -PI {
        PI
    } else {
        w
    }
}

/// The truth's state `[x, y, theta, vx, vy, omega]` at `t`, linear between the rows
/// around it (the last row at `t` if there are rows at `t`); `None` outside their span.
pub(super) fn truth_at(rows: &[SystemRow], t: f64) -> Option<[f64; 6]> {
    let i = rows.partition_point(|r| r.t <= t);
    if i > 0 && rows[i - 1].t == t {
        return Some(rows[i - 1].state());
    }
    if i == 0 || i == rows.len() {
        return None;
    }
    let (a, b) = (&rows[i - 1], &rows[i]);
    let f = (t - a.t) / (b.t - a.t);
    let (sa, sb) = (a.state(), b.state());
    Some(std::array::from_fn(|k| sa[k] + f * (sb[k] - sa[k])))
}

/// The share of the points within their 3-sigma band (`None` without a band).
pub(super) fn within_band(runs: &[Vec<ErrorPoint>]) -> Option<f64> {
    let (mut n, mut inside) = (0usize, 0usize);
    for p in runs.iter().flatten() {
        let b = p.three_sigma?;
        n += 1;
        if p.error.abs() <= b {
            inside += 1;
        }
    }
    (n > 0).then(|| inside as f64 / n as f64)
}

// ------------------------------------------------------------------------ valves

/// The valve on-time of each nozzle over each tick: the tick's start and the seconds
/// each of the eight valves was open.
///
/// `nozzles.csv` of a run holds each nozzle's mean thrust over the tick (its open time
/// over the period times its thruster's full thrust `F`), `actuation.csv` the valve
/// seconds summed over the nozzles. The full thrust of each thruster is the
/// least-squares fit of `open / period = S1 / F1 + S2 / F2` over the ticks (`Sk` the
/// thrust summed over thruster k's nozzles), one `F` for both when the ticks cannot tell
/// them apart. Ticks of `actuation.csv` without a row of `nozzles.csv` at their time are
/// left out.
pub(super) fn valve_on_times(data: &Data, run: &Run) -> Vec<(f64, [f64; 8])> {
    let act = &run.actuation;
    // (t, period, open, nozzle thrusts) of the ticks found in both files.
    let mut ticks: Vec<(f64, f64, f64, [f64; 8])> = Vec::with_capacity(act.len());
    let mut j = 0;
    for (k, a) in act.iter().enumerate() {
        let period = match (act.get(k + 1), k.checked_sub(1).map(|p| &act[p])) {
            (Some(next), _) => next.t - a.t,
            (None, Some(prev)) => a.t - prev.t,
            (None, None) => 0.0,
        };
        while j < data.nozzles.len() && data.nozzles[j].0 < a.t {
            j += 1;
        }
        if let Some(&(t, n)) = data.nozzles.get(j).filter(|r| r.0 == a.t) {
            if period > 0.0 {
                ticks.push((t, period, a.valves_open_s, n));
            }
        }
    }
    let sums =
        |n: &[f64; 8]| -> (f64, f64) { (n[..4].iter().sum::<f64>(), n[4..].iter().sum::<f64>()) };
    let (mut s11, mut s12, mut s22, mut s1y, mut s2y) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (_, period, open, n) in &ticks {
        let (a, b) = sums(n);
        let y = open / period;
        s11 += a * a;
        s12 += a * b;
        s22 += b * b;
        s1y += a * y;
        s2y += b * y;
    }
    let det = s11 * s22 - s12 * s12;
    let fit = (det > 1e-6 * s11 * s22 && det > 0.0)
        .then(|| ((s1y * s22 - s2y * s12) / det, (s2y * s11 - s1y * s12) / det))
        .filter(|&(a, b)| a.is_finite() && b.is_finite() && a > 0.0 && b > 0.0);
    let (inv1, inv2) = fit.unwrap_or_else(|| {
        let s = s11 + 2.0 * s12 + s22;
        let c = if s > 0.0 { (s1y + s2y) / s } else { 0.0 };
        (c, c)
    });
    ticks
        .into_iter()
        .map(|(t, period, _, n)| {
            let on = std::array::from_fn(|i| {
                let inv = if i < 4 { inv1 } else { inv2 };
                (n[i] * inv * period).max(0.0)
            });
            (t, on)
        })
        .collect()
}

/// The tick period of the run (the median spacing of `actuation.csv`), if it has two
/// ticks.
pub(super) fn tick_period(act: &[ActuationSample]) -> Option<f64> {
    let mut d: Vec<f64> = act.windows(2).map(|w| w[1].t - w[0].t).collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

// ------------------------------------------------------------------------ holds

/// The lanes of the holds time line.
pub(super) const LANES: [&str; 4] = [
    "supervisor hold",
    "dead-man safe",
    "joints held",
    "command late",
];

/// The intervals of each lane of [`LANES`]: the supervisor's holds (from its `hold:`
/// line to the next `resume` line of `events.csv`, or the end; a `resume after S s
/// without estimates` alone covers the S seconds before it), and the ticks of
/// `actuation.csv` that were safe, held the joints, or applied no fresh command.
pub(super) fn hold_intervals(data: &Data, run: &Run) -> [Vec<(f64, f64)>; 4] {
    let (_, t_end) = data.time_range();
    let mut sup: Vec<(f64, f64)> = Vec::new();
    let mut since: Option<f64> = None;
    for e in &data.events {
        if e.event.starts_with("hold") {
            since.get_or_insert(e.t);
        } else if e.event.starts_with("resume") {
            match since.take() {
                Some(t0) => sup.push((t0, e.t)),
                None => {
                    if let Some(s) = resume_seconds(&e.event) {
                        sup.push(((e.t - s).max(0.0), e.t));
                    }
                }
            }
        }
    }
    if let Some(t0) = since {
        sup.push((t0, t_end.max(t0)));
    }
    let period = tick_period(&run.actuation).unwrap_or(0.0);
    let ticks = |f: fn(&ActuationSample) -> bool| -> Vec<(f64, f64)> {
        let mut out: Vec<(f64, f64)> = Vec::new();
        for (k, a) in run.actuation.iter().enumerate() {
            if !f(a) {
                continue;
            }
            let end = run.actuation.get(k + 1).map_or(a.t + period, |n| n.t);
            match out.last_mut() {
                Some(last) if last.1 >= a.t => last.1 = end,
                _ => out.push((a.t, end)),
            }
        }
        out
    };
    [
        sup,
        ticks(|a| a.safe),
        ticks(|a| a.joints_held),
        ticks(|a| !a.fresh),
    ]
}

/// The `S` of a supervisor line `resume after S s ...`.
fn resume_seconds(event: &str) -> Option<f64> {
    event
        .strip_prefix("resume after ")?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// The plant's captures with their centering offsets.
pub(super) fn captures(run: &Run) -> Vec<&PlantEvent> {
    run.plant_events
        .iter()
        .filter(|e| e.event == "capture" && e.offset_m.is_some())
        .collect()
}
