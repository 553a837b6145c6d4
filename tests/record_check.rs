//! The record checker: laws that every record folder obeys, whether `float plan` computed
//! it or the plant's ground truth of a `float up` run wrote it, checked from the files
//! alone (`bodies.csv`, `thrust.csv`, `events.csv` through the records module's schemas).
//!
//! - **Momentum against thrust impulse**: between two output times the total linear
//!   momentum of all bodies changes by the thrust impulse, and the angular momentum about
//!   the origin of F by the moment of that impulse taken at the thrusters' points of
//!   action; with no thrust both are constant (the latch's and the gripper's impulses
//!   are internal). How the thrust between two rows is integrated is the record's
//!   [`ThrustHold`]: a plan's thrust is continuous (trapezoids), a run's rows are the mean
//!   force of each tick (held over the tick).
//! - **Velocities are derivatives of poses**: a fourth-order central difference of every
//!   body's x, y, theta against its recorded velocity, on evenly spaced output times away
//!   from the marks given (events, thrust), where the motion is smooth.
//!
//! The checks report what they measured; the tests say what tolerance each record meets.

use std::path::Path;

use float_shared::records::{read_groups, ThrustRow, BODIES, THRUST};

use crate::BodyRow;

/// How the thrust between two rows of `thrust.csv` is integrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ThrustHold {
    /// Continuous thrust, linear between rows (a plan: trapezoids; exact for the force of
    /// a propulsion, second order for its moment).
    Linear,
    /// Each row holds until the next (a run: the row is the tick's mean force, its point
    /// of action the thrusters' at the tick's start).
    Constant,
}

/// Total linear momentum `(px, py)` and angular momentum about the origin of F of one
/// output time's bodies.
pub fn momentum(group: &[BodyRow]) -> [f64; 3] {
    let mut p = [0.0; 3];
    for b in group {
        p[0] += b.mass * b.vx;
        p[1] += b.mass * b.vy;
        p[2] += b.mass * (b.x * b.vy - b.y * b.vx) + b.inertia * b.omega;
    }
    p
}

/// The impulse of one thrust row's forces: `(Fx, Fy, moment about the origin)` per second.
fn rate(r: &ThrustRow) -> [f64; 3] {
    let m1 = r.t1x * r.f1y - r.t1y * r.f1x;
    let m2 = r.t2x * r.f2y - r.t2y * r.f2x;
    [r.f1x + r.f2x, r.f1y + r.f2y, m1 + m2]
}

/// What [`check_momentum`] measured. Mismatches are relative to the largest momentum of
/// the record (`scale_p`, `scale_l`).
#[derive(Debug, Clone, Default)]
pub struct MomentumReport {
    /// Largest |linear momentum| (kg m/s) and |angular momentum| (kg m^2/s) of the record.
    pub scale_p: f64,
    /// See `scale_p`.
    pub scale_l: f64,
    /// Steps between output times without thrust, and with.
    pub free_steps: usize,
    /// See `free_steps`.
    pub pushed_steps: usize,
    /// Largest change of the linear and the angular momentum over one free step.
    pub free_p: f64,
    /// See `free_p`.
    pub free_l: f64,
    /// Largest |change of momentum - impulse| over one pushed step.
    pub pushed_p: f64,
    /// See `pushed_p`.
    pub pushed_l: f64,
    /// Largest |change - impulse| accumulated over one propulsion (a run of pushed steps).
    pub burst_p: f64,
    /// See `burst_p`.
    pub burst_l: f64,
    /// Propulsions (runs of pushed steps) and the largest linear impulse of one (N s).
    pub bursts: usize,
    /// See `bursts`.
    pub largest_impulse: f64,
}

impl std::fmt::Display for MomentumReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} free steps: largest relative change of P {:.2e}, of L {:.2e}; {} pushed steps \
             in {} propulsions (largest impulse {:.4} N s): largest relative |dP - impulse| \
             {:.2e} per step, {:.2e} per propulsion; of L {:.2e} per step, {:.2e} per \
             propulsion",
            self.free_steps,
            self.free_p,
            self.free_l,
            self.pushed_steps,
            self.bursts,
            self.largest_impulse,
            self.pushed_p,
            self.burst_p,
            self.pushed_l,
            self.burst_l
        )
    }
}

/// The thrust's impulse from `ta` to `tb` by `hold`, from `rows` (sorted by time; rows of
/// the same time are the thrust just before, then just after, an event), the search
/// starting at `*from`; and whether any thrust acts in the interval. `jumps` (sorted):
/// times where a `Linear` thrust may jump. Panics if `Linear` rows do not reach `tb`.
fn impulse(
    rows: &[ThrustRow],
    jumps: &[f64],
    from: &mut usize,
    ta: f64,
    tb: f64,
    hold: ThrustHold,
) -> ([f64; 3], bool) {
    // From the last row at or before `ta` (the thrust just after it) ...
    while *from + 1 < rows.len() && rows[*from + 1].t <= ta {
        *from += 1;
    }
    let (mut imp, mut pushed) = ([0.0; 3], false);
    let mut i = *from;
    // ... to the first row at `tb` (the thrust just before it).
    while i < rows.len() && rows[i].t < tb {
        let (a, b) = (&rows[i], rows.get(i + 1));
        let (lo, hi) = (a.t.max(ta), b.map_or(f64::INFINITY, |b| b.t).min(tb));
        let h = hi - lo;
        let ra = rate(a);
        if h > 0.0 {
            let (va, vb) = match hold {
                ThrustHold::Constant => (ra, ra),
                ThrustHold::Linear => {
                    let b =
                        b.unwrap_or_else(|| panic!("thrust.csv ends at {} s, before {tb} s", a.t));
                    // At a jump with one row, the row is the thrust after it: up to it the
                    // thrust is as before.
                    let single = rows.get(i + 2).is_none_or(|c| c.t != b.t);
                    let jump = jumps.binary_search_by(|j| j.total_cmp(&b.t)).is_ok();
                    let rb = if jump && single { ra } else { rate(b) };
                    // The line between the rows at `lo` and `hi` (the rows' own values at
                    // their times, so that aligned records integrate the rows exactly).
                    let at = |t: f64| -> [f64; 3] {
                        if t == a.t {
                            ra
                        } else if t == b.t {
                            rb
                        } else {
                            let s = (t - a.t) / (b.t - a.t);
                            std::array::from_fn(|k| ra[k] + s * (rb[k] - ra[k]))
                        }
                    };
                    (at(lo), at(hi))
                }
            };
            for k in 0..3 {
                imp[k] += 0.5 * h * (va[k] + vb[k]);
            }
            pushed |= va.iter().chain(vb.iter()).any(|v| *v != 0.0);
        }
        i += 1;
    }
    (imp, pushed)
}

/// Checks that momentum changes by the thrust impulse only, step by step over the output
/// times of `dir`'s `bodies.csv`, the thrust of its `thrust.csv` integrated by `hold`;
/// `jumps` are the times where the thrust may jump (a propulsion's start: one row there,
/// the thrust after; a jump with two rows of the same time, before and after, needs
/// none). Panics (naming the file) on a record that cannot be read or whose thrust rows
/// do not cover the bodies' times.
pub fn check_momentum(dir: &Path, hold: ThrustHold, jumps: &[f64]) -> MomentumReport {
    let mut jumps = jumps.to_vec();
    jumps.sort_by(f64::total_cmp);
    let groups = read_groups(&BODIES, dir).unwrap_or_else(|e| panic!("{e}"));
    let mut rows = Vec::new();
    THRUST
        .for_each(dir, |r, _| {
            rows.push(r);
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(!rows.is_empty(), "{}: no thrust rows", dir.display());
    let mom: Vec<(f64, [f64; 3])> = groups.iter().map(|g| (g[0].t, momentum(g))).collect();
    let mut r = MomentumReport {
        scale_p: mom
            .iter()
            .map(|(_, m)| m[0].hypot(m[1]))
            .fold(1e-6, f64::max),
        scale_l: mom.iter().map(|(_, m)| m[2].abs()).fold(1e-6, f64::max),
        ..MomentumReport::default()
    };
    let mut from = 0;
    // The residual accumulated over the current propulsion, and its impulse.
    let mut burst: Option<([f64; 3], [f64; 3])> = None;
    for w in mom.windows(2) {
        let ((ta, a), (tb, b)) = (w[0], w[1]);
        let (imp, pushed) = impulse(&rows, &jumps, &mut from, ta, tb, hold);
        let res = [
            b[0] - a[0] - imp[0],
            b[1] - a[1] - imp[1],
            b[2] - a[2] - imp[2],
        ];
        let (rp, rl) = (res[0].hypot(res[1]) / r.scale_p, res[2].abs() / r.scale_l);
        if pushed {
            r.pushed_steps += 1;
            r.pushed_p = r.pushed_p.max(rp);
            r.pushed_l = r.pushed_l.max(rl);
            let (acc, tot) = burst.get_or_insert(([0.0; 3], [0.0; 3]));
            for k in 0..3 {
                acc[k] += res[k];
                tot[k] += imp[k];
            }
        } else {
            r.free_steps += 1;
            r.free_p = r.free_p.max(rp);
            r.free_l = r.free_l.max(rl);
            if let Some((acc, tot)) = burst.take() {
                r.close_burst(acc, tot);
            }
        }
    }
    if let Some((acc, tot)) = burst.take() {
        r.close_burst(acc, tot);
    }
    r
}

impl MomentumReport {
    fn close_burst(&mut self, acc: [f64; 3], tot: [f64; 3]) {
        self.bursts += 1;
        self.burst_p = self.burst_p.max(acc[0].hypot(acc[1]) / self.scale_p);
        self.burst_l = self.burst_l.max(acc[2].abs() / self.scale_l);
        self.largest_impulse = self.largest_impulse.max(tot[0].hypot(tot[1]));
    }
}

/// What [`check_derivatives`] measured.
#[derive(Debug, Clone, Default)]
pub struct DerivativeReport {
    /// Body samples checked.
    pub checked: usize,
    /// Largest |finite difference - recorded velocity| (m/s for x, y; rad/s for theta).
    pub worst: f64,
    /// Where (time, body index) the worst is.
    pub worst_at: (f64, usize),
    /// Each sample's largest error over x, y, theta, sorted.
    errors: Vec<f64>,
}

impl DerivativeReport {
    /// The `q` quantile (0..=1) of the samples' errors.
    pub fn quantile(&self, q: f64) -> f64 {
        let n = self.errors.len();
        if n == 0 {
            return 0.0;
        }
        self.errors[((n - 1) as f64 * q).round() as usize]
    }
}

impl std::fmt::Display for DerivativeReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} body samples: |finite difference - velocity| p50 {:.2e}, p99 {:.2e}, \
             p99.9 {:.2e}, largest {:.2e} (t = {} s, body {})",
            self.checked,
            self.quantile(0.5),
            self.quantile(0.99),
            self.quantile(0.999),
            self.worst,
            self.worst_at.0,
            self.worst_at.1
        )
    }
}

/// Checks every body's velocity against a fourth-order central difference of its pose
/// over five evenly spaced output times of `dir`'s `bodies.csv`, skipping windows that
/// overlap one of the intervals `rough` (`[from, to]`, s: where an acceleration jumps:
/// events, thrust switching, a command's step), and the bodies `skip` names.
pub fn check_derivatives(
    dir: &Path,
    rough: &[(f64, f64)],
    skip: impl Fn(&str) -> bool,
) -> DerivativeReport {
    let groups = read_groups(&BODIES, dir).unwrap_or_else(|e| panic!("{e}"));
    let mut rough = rough.to_vec();
    rough.sort_by(|a, b| a.0.total_cmp(&b.0));
    // The latest end among the intervals starting before each one (for the search).
    let mut reach = Vec::with_capacity(rough.len());
    let mut far = f64::NEG_INFINITY;
    for r in &rough {
        far = far.max(r.1);
        reach.push(far);
    }
    let near_mark = |a: f64, b: f64| {
        // Intervals that start by `b`; one of them ends at or after `a`.
        let n = rough.partition_point(|r| r.0 <= b + 1e-9);
        n > 0 && reach[n - 1] >= a - 1e-9
    };
    let mut r = DerivativeReport::default();
    for w in groups.windows(5) {
        let ts: Vec<f64> = w.iter().map(|g| g[0].t).collect();
        let h = ts[2] - ts[1];
        let even = ts.windows(2).all(|p| ((p[1] - p[0]) - h).abs() <= 1e-9);
        if h <= 0.0 || !even || near_mark(ts[0], ts[4]) {
            continue;
        }
        for i in 0..w[2].len() {
            if skip(&w[2][i].name) {
                continue;
            }
            let b: Vec<&BodyRow> = w.iter().map(|g| &g[i]).collect();
            let d = |f: fn(&BodyRow) -> f64| {
                (8.0 * (f(b[3]) - f(b[1])) - (f(b[4]) - f(b[0]))) / (12.0 * h)
            };
            let fd = [d(|b| b.x), d(|b| b.y), d(|b| b.theta)];
            let v = [b[2].vx, b[2].vy, b[2].omega];
            let e = (0..3).map(|k| (fd[k] - v[k]).abs()).fold(0.0, f64::max);
            if e > r.worst {
                r.worst = e;
                r.worst_at = (ts[2], i);
            }
            r.errors.push(e);
            r.checked += 1;
        }
    }
    r.errors.sort_by(f64::total_cmp);
    r
}

/// The times at which thrust switches in `dir`'s `thrust.csv` (a row that differs from
/// the one before): where [`check_derivatives`] skips.
pub fn thrust_switches(dir: &Path) -> Vec<f64> {
    let mut out = Vec::new();
    let mut last: Option<[f64; 3]> = None;
    THRUST
        .for_each(dir, |r, _| {
            let v = rate(&r);
            if last.is_some_and(|l| l != v) || (last.is_none() && v != [0.0; 3]) {
                out.push(r.t);
            }
            last = Some(v);
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    out
}
