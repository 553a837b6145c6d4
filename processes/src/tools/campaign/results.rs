//! What a campaign keeps of each run (one row of `results.csv`, read from the run
//! folder), whether it met the strategy, and the campaign's figures (`summary.toml`).
//!
//! A run **succeeds** when the supervisor finished the scenario (`done`), each table's
//! rate just after it was let go for the last time (`delivered_rates`) is within
//! [`RATE_SHARE`] of the strategy's or [`RATE_FLOOR_MPS`] and [`RATE_FLOOR_DEGPS`],
//! whichever is larger, and every capture's centering offset is
//! under half the latch tolerance. Its **margin** is the largest of the errors over
//! their tolerances: a run succeeds when it is done with a margin of at most 1.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Result;
use float_shared::records::summary::Summary;
use float_shared::records::{ACTUATION, EVENTS, PLANT_EVENTS};
use serde::Serialize;

/// A final rate may be off by this share of the strategy's rate.
pub const RATE_SHARE: f64 = 0.05;
/// ... or by this (m/s), whichever is larger.
pub const RATE_FLOOR_MPS: f64 = 0.2e-3;
/// ... and a turn rate by this (deg/s), whichever is larger.
pub const RATE_FLOOR_DEGPS: f64 = 0.02;

/// The criteria in the order a run is judged (the first failed is its `failed_on`).
pub const CRITERIA: [&str; 6] = [
    "outcome",
    "MS rate",
    "MS turn",
    "AS rate",
    "AS turn",
    "capture offset",
];

/// One run, as kept in `results.csv` (with the drawn values before these columns).
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// Run index.
    pub run: usize,
    /// `done`, `failed`, `died` or `timed_out` (of `summary.toml`).
    pub outcome: String,
    /// Why it failed, died or timed out.
    pub detail: String,
    /// Met the strategy (see the module documentation).
    pub success: bool,
    /// The first criterion of [`CRITERIA`] it failed; empty on success.
    pub failed_on: String,
    /// The largest error over its tolerance (NaN when nothing was measured; the outcome
    /// is not in it).
    pub margin: f64,
    /// Final rate error of MS and AS (mm/s), against the strategy.
    pub rate_err_mmps: [f64; 2],
    /// Final turn-rate error of MS and AS (deg/s).
    pub turn_err_degps: [f64; 2],
    /// Largest centering offset of a capture (mm) and turn (deg).
    pub capture_mm: f64,
    /// Largest centering turn of a capture (deg).
    pub capture_deg: f64,
    /// Largest placement error of a released part (mm).
    pub placement_mm: f64,
    /// Valve-seconds open over the run (sum of the nozzles).
    pub valve_s: f64,
    /// The supervisor's holds.
    pub holds: usize,
    /// Simulated time (s).
    pub sim_s: f64,
    /// Wall time (s).
    pub wall_s: f64,
    /// The tolerances of the MS rate and turn, the AS rate and turn (mm/s, deg/s) and
    /// of the capture offset (mm); NaN when not judged.
    pub tolerance: [f64; 5],
    /// The drawn values, in the campaign's column order.
    pub values: Vec<f64>,
}

/// The columns of `results.csv` after the drawn values.
pub const RESULT_COLUMNS: [&str; 17] = [
    "outcome",
    "success",
    "failed_on",
    "margin",
    "ms_rate_err_mmps",
    "ms_turn_err_degps",
    "as_rate_err_mmps",
    "as_turn_err_degps",
    "capture_mm",
    "capture_deg",
    "placement_mm",
    "valve_s",
    "holds",
    "sim_s",
    "wall_s",
    "detail",
    "run_dir",
];

/// The tolerance of a final rate error against the strategy's rate `want`.
fn tolerance(want: f64, floor: f64) -> f64 {
    (RATE_SHARE * want.abs()).max(floor)
}

/// Reads run `run`'s folder `dir` (its `summary.toml`, `events.csv`, `actuation.csv`,
/// `plant_events.csv`) and judges it; `latch_tolerance` (m) is the rig's. `None`: the run
/// did not finish (no summary, a torn one, or interrupted).
pub fn read_run(
    run: usize,
    dir: &Path,
    values: Vec<f64>,
    latch_tolerance: f64,
) -> Result<Option<RunResult>> {
    let path = dir.join("summary.toml");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    // A summary that does not parse was torn by a kill of its `float up`: run it again.
    let Ok(s) = toml::from_str::<Summary>(&text) else {
        return Ok(None);
    };
    if s.outcome == "interrupted" {
        return Ok(None);
    }
    let mut r = RunResult {
        run,
        outcome: s.outcome.clone(),
        detail: s.detail.clone(),
        success: false,
        failed_on: String::new(),
        margin: f64::NAN,
        rate_err_mmps: [f64::NAN; 2],
        turn_err_degps: [f64::NAN; 2],
        capture_mm: 0.0,
        capture_deg: 0.0,
        placement_mm: s
            .placement
            .values()
            .map(|p| p.error_m * 1e3)
            .fold(0.0, f64::max),
        valve_s: 0.0,
        holds: 0,
        sim_s: s.sim_s.unwrap_or(f64::NAN),
        wall_s: s.wall_s,
        tolerance: [f64::NAN; 5],
        values,
    };
    // Each measured criterion's error over its tolerance, in the order of CRITERIA (the
    // outcome is no ratio: a run not done failed whatever its errors).
    let mut ratios = [f64::NAN; 6];
    for (k, sys) in ["MS", "AS"].into_iter().enumerate() {
        // What the closed loop gave the table (drag and tilt change it afterwards).
        let Some(f) = s.delivered_rates.get(sys) else {
            continue;
        };
        let want_v = f.want[0].hypot(f.want[1]);
        let (tol_v, tol_w) = (
            tolerance(want_v, RATE_FLOOR_MPS),
            tolerance(f.want[2], RATE_FLOOR_DEGPS),
        );
        r.rate_err_mmps[k] = f.error_mps * 1e3;
        r.turn_err_degps[k] = f.error_degps;
        r.tolerance[2 * k] = tol_v * 1e3;
        r.tolerance[2 * k + 1] = tol_w;
        ratios[1 + 2 * k] = f.error_mps / tol_v;
        ratios[2 + 2 * k] = f.error_degps / tol_w;
    }
    if PLANT_EVENTS.path(dir).exists() {
        for e in PLANT_EVENTS.read(dir)? {
            if e.event == "capture" {
                r.capture_mm = r.capture_mm.max(e.offset_m.unwrap_or(0.0) * 1e3);
                r.capture_deg = r
                    .capture_deg
                    .max(e.offset_rad.unwrap_or(0.0).abs().to_degrees());
            }
        }
    }
    r.tolerance[4] = 0.5 * latch_tolerance * 1e3;
    ratios[5] = r.capture_mm / r.tolerance[4];
    if ACTUATION.path(dir).exists() {
        ACTUATION.for_each(dir, |a, _| {
            r.valve_s += a.valves_open_s;
            Ok(())
        })?;
    }
    if EVENTS.path(dir).exists() {
        r.holds = EVENTS
            .read(dir)?
            .iter()
            .filter(|e| e.event.starts_with("hold"))
            .count();
    }
    let finite: Vec<f64> = ratios.iter().copied().filter(|v| !v.is_nan()).collect();
    r.margin = finite.iter().copied().fold(f64::NAN, f64::max);
    r.failed_on = if s.outcome != "done" {
        CRITERIA[0].to_string()
    } else {
        CRITERIA
            .iter()
            .zip(ratios)
            .find(|(_, v)| *v > 1.0)
            .map(|(c, _)| c.to_string())
            .unwrap_or_default()
    };
    r.success = r.failed_on.is_empty() && s.outcome == "done";
    Ok(Some(r))
}

/// Writes `results.csv`: `run`, `seed`, the drawn `columns`, then [`RESULT_COLUMNS`].
pub fn write_csv(
    path: &Path,
    columns: &[String],
    seeds: &[u64],
    rows: &[RunResult],
    run_dir: impl Fn(usize) -> String,
) -> Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    let mut header = vec!["run".to_string(), "seed".to_string()];
    header.extend(columns.iter().cloned());
    header.extend(RESULT_COLUMNS.iter().map(|s| s.to_string()));
    w.write_record(&header)?;
    let num = |v: f64| {
        if v.is_nan() {
            String::new()
        } else {
            format!("{v}")
        }
    };
    for r in rows {
        let mut rec = vec![r.run.to_string(), seeds[r.run].to_string()];
        rec.extend(r.values.iter().map(|&v| num(v)));
        rec.extend([
            r.outcome.clone(),
            u8::from(r.success).to_string(),
            r.failed_on.clone(),
            num(r.margin),
            num(r.rate_err_mmps[0]),
            num(r.turn_err_degps[0]),
            num(r.rate_err_mmps[1]),
            num(r.turn_err_degps[1]),
            num(r.capture_mm),
            num(r.capture_deg),
            num(r.placement_mm),
            num(r.valve_s),
            r.holds.to_string(),
            num(r.sim_s),
            num(r.wall_s),
            r.detail.clone(),
            run_dir(r.run),
        ]);
        w.write_record(&rec)?;
    }
    w.flush()?;
    Ok(())
}

/// One figure of a run.
type Figure = fn(&RunResult) -> f64;

/// Percentiles of one figure over the runs that measured it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Spread {
    /// Runs with a value.
    pub n: usize,
    /// 5th percentile.
    pub p5: f64,
    /// Median.
    pub p50: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Largest.
    pub max: f64,
}

/// How strongly a drawn value goes with a run's failure and with its margin.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Influence {
    /// The drawn value's column.
    pub parameter: String,
    /// Spearman's rank correlation with failing (1 failed, 0 met the strategy), over the
    /// finished runs (-1 to 1; NaN when every run ended alike).
    pub with_failure: f64,
    /// Spearman's rank correlation with not completing the scenario (1: not `done`),
    /// over the finished runs (NaN when every run ended alike).
    pub with_incomplete: f64,
    /// Spearman's rank correlation with the margin, over the runs with one.
    pub with_margin: f64,
}

impl Influence {
    /// The correlation that says most, and with what: with failing when some runs
    /// failed and some did not, else with not completing, else with the margin.
    pub fn strongest(&self) -> (&'static str, f64) {
        if self.with_failure.is_finite() {
            ("failing", self.with_failure)
        } else if self.with_incomplete.is_finite() {
            ("not completing", self.with_incomplete)
        } else {
            ("the margin", self.with_margin)
        }
    }

    /// The value of [`strongest`](Self::strongest).
    pub fn strength(&self) -> f64 {
        self.strongest().1
    }
}

/// `summary.toml` of a campaign.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CampaignSummary {
    /// The rig file.
    pub rig: String,
    /// Runs asked for.
    pub runs: usize,
    /// Runs finished (every outcome but an interruption).
    pub finished: usize,
    /// Runs the supervisor completed (`done`).
    pub done: usize,
    /// Runs that met the strategy.
    pub success: usize,
    /// `success / finished`.
    pub success_rate: f64,
    /// Its 95 % confidence interval (Wilson score).
    pub success_ci95: [f64; 2],
    /// Failed runs per first failed criterion.
    pub failed_on: BTreeMap<String, usize>,
    /// The figures over the finished runs.
    pub spread: BTreeMap<String, Spread>,
    /// The drawn values by the strength of their rank correlation with failing (or,
    /// when no run met the strategy, with not completing; or with the margin),
    /// strongest first.
    pub influence: Vec<Influence>,
    /// What limits the success rate, in a sentence.
    pub limit: String,
}

/// The Wilson score interval of `k` successes in `n` trials at 95 %.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (z, n, p) = (1.959_963_985, n as f64, k as f64 / n as f64);
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// The percentile `q` (0-100) of sorted `v`, interpolated linearly.
fn percentile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let x = q / 100.0 * (v.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    if i + 1 < v.len() {
        v[i] + f * (v[i + 1] - v[i])
    } else {
        v[i]
    }
}

fn spread(values: impl Iterator<Item = f64>) -> Spread {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    Spread {
        n: v.len(),
        p5: percentile(&v, 5.0),
        p50: percentile(&v, 50.0),
        p95: percentile(&v, 95.0),
        max: v.last().copied().unwrap_or(f64::NAN),
    }
}

/// Ranks of `v` (average ranks for ties), 0-based.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        for &k in &idx[i..=j] {
            r[k] = (i + j) as f64 / 2.0;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation of `x` and `y` (NaN with fewer than 3 pairs or a constant).
pub fn spearman(x: &[f64], y: &[f64]) -> f64 {
    if x.len() < 3 || x.len() != y.len() {
        return f64::NAN;
    }
    let (rx, ry) = (ranks(x), ranks(y));
    let n = rx.len() as f64;
    let (mx, my) = (rx.iter().sum::<f64>() / n, ry.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in rx.iter().zip(&ry) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    if sxx == 0.0 || syy == 0.0 {
        return f64::NAN;
    }
    sxy / (sxx * syy).sqrt()
}

/// The campaign's figures over `rows` (the finished runs) of `runs` asked for.
pub fn summarize(
    rig: &str,
    runs: usize,
    columns: &[String],
    rows: &[RunResult],
) -> CampaignSummary {
    let finished = rows.len();
    let done = rows.iter().filter(|r| r.outcome == "done").count();
    let success = rows.iter().filter(|r| r.success).count();
    let mut failed_on = BTreeMap::new();
    for r in rows.iter().filter(|r| !r.success) {
        *failed_on.entry(r.failed_on.clone()).or_insert(0) += 1;
    }
    let mut sp = BTreeMap::new();
    let figures: [(&str, Figure); 10] = [
        ("margin", |r| r.margin),
        ("ms_rate_err_mmps", |r| r.rate_err_mmps[0]),
        ("ms_turn_err_degps", |r| r.turn_err_degps[0]),
        ("as_rate_err_mmps", |r| r.rate_err_mmps[1]),
        ("as_turn_err_degps", |r| r.turn_err_degps[1]),
        ("capture_mm", |r| r.capture_mm),
        ("placement_mm", |r| r.placement_mm),
        ("valve_s", |r| r.valve_s),
        ("holds", |r| r.holds as f64),
        ("wall_s", |r| r.wall_s),
    ];
    for (name, f) in figures {
        sp.insert(name.to_string(), spread(rows.iter().map(f)));
    }
    let judged: Vec<&RunResult> = rows.iter().filter(|r| r.margin.is_finite()).collect();
    let margins: Vec<f64> = judged.iter().map(|r| r.margin).collect();
    let failed: Vec<f64> = rows
        .iter()
        .map(|r| f64::from(u8::from(!r.success)))
        .collect();
    let incomplete: Vec<f64> = rows
        .iter()
        .map(|r| f64::from(u8::from(r.outcome != "done")))
        .collect();
    let mut influence: Vec<Influence> = columns
        .iter()
        .enumerate()
        .map(|(i, c)| Influence {
            parameter: c.clone(),
            with_failure: spearman(
                &rows.iter().map(|r| r.values[i]).collect::<Vec<_>>(),
                &failed,
            ),
            with_incomplete: spearman(
                &rows.iter().map(|r| r.values[i]).collect::<Vec<_>>(),
                &incomplete,
            ),
            with_margin: spearman(
                &judged.iter().map(|r| r.values[i]).collect::<Vec<_>>(),
                &margins,
            ),
        })
        .filter(|i| i.strength().is_finite())
        .collect();
    influence.sort_by(|a, b| b.strength().abs().total_cmp(&a.strength().abs()));
    let limit = limit_sentence(finished, success, &failed_on, &influence, &sp);
    CampaignSummary {
        rig: rig.to_string(),
        runs,
        finished,
        done,
        success,
        success_rate: if finished > 0 {
            success as f64 / finished as f64
        } else {
            f64::NAN
        },
        success_ci95: wilson95(success, finished),
        failed_on,
        spread: sp,
        influence,
        limit,
    }
}

/// What limits the success rate: the criterion most runs failed on, and the drawn value
/// that goes most with failing (or with the margin), only when the correlation is clear
/// (|rho| >= 0.3).
fn limit_sentence(
    finished: usize,
    success: usize,
    failed_on: &BTreeMap<String, usize>,
    influence: &[Influence],
    sp: &BTreeMap<String, Spread>,
) -> String {
    if finished == 0 {
        return "no run finished".into();
    }
    let mut s = match failed_on.iter().max_by_key(|(_, n)| **n) {
        None => format!(
            "every run met the strategy (margin median {:.2}, largest {:.2} of the tolerance)",
            sp["margin"].p50, sp["margin"].max
        ),
        Some((c, n)) => format!(
            "{} of {finished} runs failed; most on {c} ({n})",
            finished - success
        ),
    };
    let what = influence.first().map_or("the margin", |i| i.strongest().0);
    match influence.first() {
        Some(i) if i.strength().abs() >= 0.3 => {
            s += &format!(
                "; {what} goes most with {} (rank correlation {:+.2})",
                i.parameter,
                i.strength()
            )
        }
        _ => s += &format!("; no drawn value goes clearly with {what} (|rank correlation| < 0.3)"),
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_the_closed_form() {
        // 90 of 100 at 95 %: [0.8256, 0.9448] (Wilson 1927; e.g. Newcombe 1998, table I).
        let [lo, hi] = wilson95(90, 100);
        assert!(
            (lo - 0.8256).abs() < 5e-4 && (hi - 0.9448).abs() < 5e-4,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson95(10, 10);
        assert!(
            lo > 0.72 && lo < 0.73 && (hi - 1.0).abs() < 1e-12,
            "{lo} {hi}"
        );
        assert_eq!(wilson95(0, 0), [0.0, 1.0]);
    }

    #[test]
    fn spearman_of_monotone_and_reversed_and_ties() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        let y = [1.0, 8.0, 27.0, 64.0, 125.0];
        assert!((spearman(&x, &y) - 1.0).abs() < 1e-12);
        let rev: Vec<f64> = y.iter().rev().copied().collect();
        assert!((spearman(&x, &rev) + 1.0).abs() < 1e-12);
        assert!(spearman(&x, &[1.0; 5]).is_nan());
        // With ties: ranks (0, 1.5, 1.5, 3) against (0, 1, 2, 3): rho = 0.9487.
        let r = spearman(&[1.0, 2.0, 2.0, 3.0], &[1.0, 2.0, 3.0, 4.0]);
        assert!((r - 0.948_683).abs() < 1e-6, "{r}");
    }

    #[test]
    fn percentiles_interpolate() {
        let v: Vec<f64> = (0..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 5.0), 5.0);
        assert_eq!(percentile(&v, 50.0), 50.0);
        assert_eq!(percentile(&[1.0, 3.0], 50.0), 2.0);
        assert!(percentile(&[], 50.0).is_nan());
    }

    #[test]
    fn tolerance_is_the_larger_of_share_and_floor() {
        assert_eq!(tolerance(0.001, RATE_FLOOR_MPS), RATE_FLOOR_MPS);
        assert!((tolerance(0.01, RATE_FLOOR_MPS) - 5e-4).abs() < 1e-15);
        assert!((tolerance(-1.0, RATE_FLOOR_DEGPS) - 0.05).abs() < 1e-15);
    }
}
