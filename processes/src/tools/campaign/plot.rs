//! A campaign's plots: `histograms.svg/png` (the rate errors when each table was let go, the capture offsets
//! and the valve time over the runs, each with its tolerance) and `success.svg/png`
//! (every drawn value against the run's margin, success and failure apart: what the
//! success depends on).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::results::RunResult;
use crate::tools::plot::svg_and_png;

const FONT: &str = "sans-serif";
const BAR: RGBColor = RGBColor(31, 119, 180);
const OK: RGBColor = RGBColor(44, 160, 44);
const FAIL: RGBColor = RGBColor(214, 39, 40);

/// The histograms: title, unit, the value of a run, the index of its tolerance in
/// [`RunResult::tolerance`].
type Figure = (&'static str, fn(&RunResult) -> f64, Option<usize>);

const HISTOGRAMS: [Figure; 6] = [
    (
        "MS rate error when let go (mm/s)",
        |r| r.rate_err_mmps[0],
        Some(0),
    ),
    (
        "AS rate error when let go (mm/s)",
        |r| r.rate_err_mmps[1],
        Some(2),
    ),
    ("capture offset, largest (mm)", |r| r.capture_mm, Some(4)),
    (
        "MS turn-rate error when let go (deg/s)",
        |r| r.turn_err_degps[0],
        Some(1),
    ),
    (
        "AS turn-rate error when let go (deg/s)",
        |r| r.turn_err_degps[1],
        Some(3),
    ),
    ("valve time (s, all nozzles)", |r| r.valve_s, None),
];

/// Draws both plots of `rows` (finished runs; `columns` name their drawn values) into
/// `dir`; returns the files written.
pub fn plot(
    dir: &Path,
    title: &str,
    columns: &[String],
    rows: &[RunResult],
) -> Result<Vec<PathBuf>> {
    crate::tools::plot::register_font()?;
    let hist_size = (1500, 340 * HISTOGRAMS.len().div_ceil(3) as u32 + 50);
    let per_row = columns.len().clamp(1, 4);
    let success_size = (
        1500,
        320 * columns.len().max(1).div_ceil(per_row) as u32 + 50,
    );
    let mut out = Vec::new();
    svg_and_png!(
        dir,
        "histograms",
        hist_size,
        out,
        draw_histograms(title, rows)
    );
    svg_and_png!(
        dir,
        "success",
        success_size,
        out,
        draw_success(title, columns, rows, per_row)
    );
    Ok(out)
}

/// `lo..hi` padded so that a constant series still has a range.
fn range_of(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return None;
    }
    let pad = ((hi - lo) * 0.05)
        .max(hi.abs().max(lo.abs()) * 1e-3)
        .max(1e-12);
    Some((lo - pad, hi + pad))
}

fn draw_histograms<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    rows: &[RunResult],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let area = root.margin(8, 8, 8, 8).titled(
        &format!("{title}: {} runs", rows.len()),
        (FONT, 22.0).into_font(),
    )?;
    let panels = area.split_evenly((HISTOGRAMS.len().div_ceil(3), 3));
    for ((name, value, tol), panel) in HISTOGRAMS.iter().zip(panels.iter()) {
        let v: Vec<f64> = rows.iter().map(value).filter(|x| x.is_finite()).collect();
        let tol = tol.and_then(|k| rows.iter().map(|r| r.tolerance[k]).find(|t| t.is_finite()));
        let Some((lo, hi)) = range_of(v.iter().copied().chain(tol)) else {
            panel.titled(&format!("{name}: no value"), (FONT, 16.0).into_font())?;
            continue;
        };
        let lo = lo.min(0.0);
        let bins = 20usize;
        let w = (hi - lo) / bins as f64;
        let mut counts = vec![0u32; bins];
        for x in &v {
            counts[(((x - lo) / w) as usize).min(bins - 1)] += 1;
        }
        let top = f64::from(counts.iter().copied().max().unwrap_or(1).max(1)) * 1.1;
        let mut chart = ChartBuilder::on(panel)
            .caption(*name, (FONT, 16.0))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(44)
            .build_cartesian_2d(lo..hi, 0.0..top)?;
        chart
            .configure_mesh()
            .y_desc("runs")
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style((FONT, 12.0))
            .axis_desc_style((FONT, 13.0))
            .draw()?;
        chart.draw_series(counts.iter().enumerate().map(|(i, &c)| {
            let a = lo + w * i as f64;
            Rectangle::new([(a, 0.0), (a + w, f64::from(c))], BAR.mix(0.75).filled())
        }))?;
        if let Some(t) = tol {
            chart
                .draw_series(std::iter::once(DashedPathElement::new(
                    vec![(t, 0.0), (t, top)],
                    6,
                    4,
                    FAIL.stroke_width(2),
                )))?
                .label("tolerance")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], FAIL.stroke_width(2)));
            chart
                .configure_series_labels()
                .label_font((FONT, 12.0))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK.mix(0.3))
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
        }
    }
    root.present()?;
    Ok(())
}

fn draw_success<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    columns: &[String],
    rows: &[RunResult],
    per_row: usize,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let ok = rows.iter().filter(|r| r.success).count();
    let area = root.margin(8, 8, 8, 8).titled(
        &format!(
            "{title}: margin (largest error / tolerance) against each drawn value; {ok} of {} met the strategy (green), the others red",
            rows.len()
        ),
        (FONT, 20.0).into_font(),
    )?;
    if columns.is_empty() {
        area.titled(
            "nothing drawn: only the sensor noise's seed varies",
            (FONT, 18.0).into_font(),
        )?;
        root.present()?;
        return Ok(());
    }
    let judged: Vec<&RunResult> = rows.iter().filter(|r| r.margin.is_finite()).collect();
    let (m_lo, m_hi) = judged.iter().fold((1.0f64, 1.0f64), |(lo, hi), r| {
        (lo.min(r.margin), hi.max(r.margin))
    });
    let (m_lo, m_hi) = ((m_lo.max(1e-3)) / 1.5, m_hi * 1.5);
    let panels = area.split_evenly((columns.len().div_ceil(per_row), per_row));
    for (i, (name, panel)) in columns.iter().zip(panels.iter()).enumerate() {
        let Some((lo, hi)) = range_of(judged.iter().map(|r| r.values[i])) else {
            continue;
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(name, (FONT, 15.0))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(lo..hi, (m_lo..m_hi).log_scale())?;
        chart
            .configure_mesh()
            .y_desc("margin")
            .y_label_formatter(&|v| format!("{v}"))
            .label_style((FONT, 11.0))
            .axis_desc_style((FONT, 12.0))
            .draw()?;
        chart.draw_series(std::iter::once(DashedPathElement::new(
            vec![(lo, 1.0), (hi, 1.0)],
            6,
            4,
            BLACK.mix(0.6).stroke_width(1),
        )))?;
        chart.draw_series(judged.iter().map(|r| {
            let c = if r.success { OK } else { FAIL };
            Circle::new((r.values[i], r.margin.max(m_lo)), 3, c.mix(0.8).filled())
        }))?;
    }
    root.present()?;
    Ok(())
}
