//! The estimate plot of a run (`estimate.svg`, `estimate.png`): for each system (RS, MS,
//! AS, a column each) the estimator's error against the ground truth of x, y, theta and
//! of the rates vx, vy, omega, with the filter's ±3σ band where `estimates.csv` carries
//! the standard deviation (x, y, theta), under the strip of the steps and events.

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::closed::{estimate_error, within_band, ErrorPoint, QUANTITIES};
use super::data::{Data, Run};
use super::style::{decimate, font_at, SYSTEM_COLORS, TEXT};
use super::timeline::{
    draw_strip, impulsive_events, mark_steps_and_events, padded_range, shade_spans, time_mesh,
    titled_page,
};

/// The size of the estimate plot (pixels).
pub(super) const ESTIMATE_SIZE: (u32, u32) = (1800, 1650);
const Y_LABELS: u32 = 90;
const X_LABELS: u32 = 50;
const STRIP_HEIGHT: u32 = 80;
const HEADER_HEIGHT: u32 = 58;

/// The column headers.
const SYSTEMS: [&str; 3] = [
    "RS (robot system)",
    "MS (material table)",
    "AS (assembly table)",
];

/// Each quantity's axis label and the factor from SI to its unit.
const QUANTITY_AXES: [(&str, f64); QUANTITIES] = [
    ("x error (mm)", 1e3),
    ("y error (mm)", 1e3),
    ("\u{3b8} error (deg)", 180.0 / std::f64::consts::PI),
    ("vx error (mm/s)", 1e3),
    ("vy error (mm/s)", 1e3),
    ("\u{3c9} error (deg/s)", 180.0 / std::f64::consts::PI),
];

/// The band's colour, from the system's.
fn band_color(c: RGBColor) -> RGBAColor {
    c.mix(0.18)
}

/// Draws the estimate plot of `run` (a run folder's `data`) on `root`, titled `title`.
///
/// Long: three columns of six panels drawn in one loop with their bands and counts; the
/// errors and bands are computed in `closed.rs`.
pub(super) fn draw_estimate<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    data: &Data,
    run: &Run,
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let area = titled_page(&root, title)?;
    let (key, area) = area.split_vertically(32);
    key.draw(&Text::new(
        "line: estimate \u{2212} truth (systems.csv);  band: \u{b1}3\u{3c3} of the filter \
         (from the standard deviations rs_sx.. of estimates.csv: x, y, \u{3b8} only, none \
         is recorded for the rates);  gaps: no valid estimate, or none came",
        (20, 12),
        font_at(15.0, HPos::Left, VPos::Center),
    ))?;
    let (t0, t1) = data.time_range();
    let spans = data.spans();
    let events = impulsive_events(data);
    let (w, h) = area.dim_in_pixel();
    let columns = area.split_evenly((1, 3));
    let col_w = w / 3;
    let buckets = col_w as usize;
    let panel_h = (h - HEADER_HEIGHT - STRIP_HEIGHT - X_LABELS) / QUANTITIES as u32;

    for (s, column) in columns.iter().enumerate() {
        let (header, rest) = column.split_vertically(HEADER_HEIGHT);
        header.draw(&Text::new(
            SYSTEMS[s],
            (
                (col_w / 2 + Y_LABELS / 2) as i32,
                (HEADER_HEIGHT / 2) as i32,
            ),
            font_at(20.0, HPos::Center, VPos::Center).color(&SYSTEM_COLORS[s]),
        ))?;
        let (strip, mut rest) = rest.split_vertically(STRIP_HEIGHT);
        draw_strip(&strip, (t0, t1), &spans, &events, Y_LABELS)?;

        for (q, &(desc, unit)) in QUANTITY_AXES.iter().enumerate() {
            let bottom = q + 1 == QUANTITIES;
            let this_h = if bottom { panel_h + X_LABELS } else { panel_h };
            let (panel, below) = rest.split_vertically(this_h);
            rest = below;
            let runs = estimate_error(data, run, s, q);
            // The errors from their 0.1th to their 99.9th percentile, and the band up to
            // its 99th: the few samples of the filter's first ticks (its wide prior) do
            // not squash the rest; the samples off the scale are counted in the panel.
            let (e_lo, e_hi) = error_extent(&runs);
            let band = band_extent(&runs);
            let values = [unit * e_lo, unit * e_hi, unit * band, -unit * band];
            let (lo, hi) = padded_range(values, false, 1e-3);
            let off_scale = runs
                .iter()
                .flatten()
                .filter(|p| !(lo..=hi).contains(&(unit * p.error)))
                .count();
            let mut chart = ChartBuilder::on(&panel)
                .margin_left(6)
                .margin_right(14)
                .margin_top(6)
                .margin_bottom(6)
                .x_label_area_size(if bottom { X_LABELS } else { 0 })
                .y_label_area_size(Y_LABELS)
                .build_cartesian_2d(t0..t1, lo..hi)?;
            shade_spans(&mut chart, &spans, (lo, hi))?;
            time_mesh(&mut chart, desc, (5, 6), 13.0, bottom)?;
            mark_steps_and_events(&mut chart, &spans, &events, (t0, t1), (lo, hi))?;
            let color = SYSTEM_COLORS[s];
            for points in &runs {
                draw_band(&mut chart, points, unit, buckets, band_color(color))?;
            }
            for points in &runs {
                let line: Vec<(f64, f64)> = points.iter().map(|p| (p.t, unit * p.error)).collect();
                chart.draw_series(LineSeries::new(
                    decimate(&line, buckets),
                    color.stroke_width(1),
                ))?;
            }
            let mut note = match (within_band(&runs), runs.is_empty()) {
                (_, true) => Some("no valid estimate".to_string()),
                (Some(f), false) => Some(format!("within \u{b1}3\u{3c3}: {:.1} %", 100.0 * f)),
                (None, false) => None,
            };
            if off_scale > 0 {
                let more = format!("{off_scale} off scale");
                note = Some(match note {
                    Some(n) => format!("{n}, {more}"),
                    None => more,
                });
            }
            if let Some(note) = note {
                let style = font_at(13.0, HPos::Right, VPos::Top).color(&TEXT);
                let (px, py) = chart.backend_coord(&(t1, hi));
                let (bx, by) = panel.get_base_pixel();
                let (tw, th) = panel.estimate_text_size(&note, &style)?;
                let (x, y) = (px - bx - 4, py - by + 3);
                panel.draw(&Rectangle::new(
                    [(x - tw as i32 - 3, y - 1), (x + 2, y + th as i32 + 1)],
                    WHITE.mix(0.8).filled(),
                ))?;
                panel.draw(&Text::new(note, (x, y), style))?;
            }
        }
    }
    root.present()?;
    Ok(())
}

/// The 0.1th and 99.9th percentiles of the errors (0 without points).
fn error_extent(runs: &[Vec<ErrorPoint>]) -> (f64, f64) {
    let mut e: Vec<f64> = runs.iter().flatten().map(|p| p.error).collect();
    if e.is_empty() {
        return (0.0, 0.0);
    }
    e.sort_by(f64::total_cmp);
    let at = |q: f64| e[((e.len() - 1) as f64 * q).round() as usize];
    (at(0.001), at(0.999))
}

/// The 99th percentile of the band's half-width (0 without a band).
fn band_extent(runs: &[Vec<ErrorPoint>]) -> f64 {
    let mut b: Vec<f64> = runs
        .iter()
        .flatten()
        .filter_map(|p| p.three_sigma)
        .collect();
    if b.is_empty() {
        return 0.0;
    }
    b.sort_by(f64::total_cmp);
    b[((b.len() - 1) as f64 * 0.99) as usize]
}

/// The ±3σ band of a run of points, filled.
fn draw_band<DB: DrawingBackend>(
    chart: &mut super::timeline::TimeChart<'_, DB>,
    points: &[ErrorPoint],
    unit: f64,
    buckets: usize,
    color: RGBAColor,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let upper: Vec<(f64, f64)> = points
        .iter()
        .filter_map(|p| p.three_sigma.map(|b| (p.t, unit * b)))
        .collect();
    if upper.len() < 2 {
        return Ok(());
    }
    let upper = decimate(&upper, buckets);
    let mut outline = upper.clone();
    outline.extend(upper.iter().rev().map(|&(t, b)| (t, -b)));
    chart.draw_series(std::iter::once(Polygon::new(outline, color.filled())))?;
    Ok(())
}
