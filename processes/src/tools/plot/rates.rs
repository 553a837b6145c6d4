//! The rates plot (`rates.svg`, `rates.png`): the strip of primitives and impulsive
//! events above stacked panels sharing the time axis: the robot system's rates, the
//! tables' rates on their own axes (mm/s), and the nozzle thrusts.

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::data::{Data, SystemRow};
use super::style::{decimate, font_at, NOZZLE_COLORS, SYSTEM_COLORS};
use super::timeline::{
    draw_strip, impulsive_events, mark_steps_and_events, padded_range, shade_spans, time_mesh,
    titled_page,
};

/// The size of the rates plot (pixels).
pub(super) const RATES_SIZE: (u32, u32) = (1600, 1900);
const RATES_LEGEND_WIDTH: u32 = 190;
const RATES_Y_LABELS: u32 = 95;
const RATES_X_LABELS: u32 = 55;
const STRIP_HEIGHT: u32 = 100;

/// A time series of a panel: legend label, colour and points.
type Series = (String, RGBColor, Vec<(f64, f64)>);

/// One stacked panel: a y description and its series.
pub(super) struct Panel {
    pub(super) y_desc: &'static str,
    pub(super) series: Vec<Series>,
    /// Whether the range starts at zero (thrusts).
    pub(super) from_zero: bool,
}

/// The panels of the rates plot: the robot system's rates (m/s, deg/s), the tables'
/// rates on their own axes (mm/s, deg/s: they are slower by an order of magnitude or
/// more), and the thrusts of the two thrusters' nozzles.
pub(super) fn rate_panels(data: &Data) -> Vec<Panel> {
    let names = ["RS (robot)", "MS (material)", "AS (assembly)"];
    let sys = |which: &[usize], f: &dyn Fn(&SystemRow) -> f64| -> Vec<Series> {
        which
            .iter()
            .map(|&i| {
                (
                    names[i].to_string(),
                    SYSTEM_COLORS[i],
                    data.systems[i].iter().map(|r| (r.t, f(r))).collect(),
                )
            })
            .collect()
    };
    let nozzle_names = ["+u", "\u{2212}u", "+u\u{22a5}", "\u{2212}u\u{22a5}"];
    let thruster = |k: usize| -> Vec<Series> {
        (0..4)
            .map(|j| {
                let n = 4 * k + j;
                (
                    format!("n{} ({})", n + 1, nozzle_names[j]),
                    NOZZLE_COLORS[j],
                    data.nozzles.iter().map(|r| (r.0, r.1[n])).collect(),
                )
            })
            .collect()
    };
    let panel = |y_desc, series| Panel {
        y_desc,
        series,
        from_zero: false,
    };
    let (rs, tables) = (&[0][..], &[1, 2][..]);
    vec![
        panel("RS vx (m/s)", sys(rs, &|r| r.vx)),
        panel("RS vy (m/s)", sys(rs, &|r| r.vy)),
        panel("RS \u{3c9} (deg/s)", sys(rs, &|r| r.omega.to_degrees())),
        panel("tables vx (mm/s)", sys(tables, &|r| 1e3 * r.vx)),
        panel("tables vy (mm/s)", sys(tables, &|r| 1e3 * r.vy)),
        panel(
            "tables \u{3c9} (deg/s)",
            sys(tables, &|r| r.omega.to_degrees()),
        ),
        Panel {
            y_desc: "thruster 1 (N)",
            series: thruster(0),
            from_zero: true,
        },
        Panel {
            y_desc: "thruster 2 (N)",
            series: thruster(1),
            from_zero: true,
        },
    ]
}

/// The y range of a panel: every value of its series inside, padded.
pub(super) fn y_range(panel: &Panel) -> (f64, f64) {
    padded_range(
        panel.series.iter().flat_map(|s| s.2.iter().map(|p| p.1)),
        panel.from_zero,
        if panel.from_zero { 1.0 } else { 1e-3 },
    )
}

/// Draws the rates plot of `data` on `root`, titled `title`.
pub(super) fn draw_rates<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    data: &Data,
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let area = titled_page(&root, title)?;
    let (t0, t1) = data.time_range();
    let spans = data.spans();
    let events = impulsive_events(data);
    let panels = rate_panels(data);

    let (w, h) = area.dim_in_pixel();
    let (strip, rest) = area.split_vertically(STRIP_HEIGHT);
    let panel_h = (h - STRIP_HEIGHT - RATES_X_LABELS) / panels.len() as u32;
    let mut rest = rest;
    let chart_w = w - RATES_LEGEND_WIDTH;
    let buckets = chart_w as usize;

    {
        let (strip_chart, _) = strip.split_horizontally(chart_w);
        draw_strip(&strip_chart, (t0, t1), &spans, &events, RATES_Y_LABELS)?;
    }

    for (i, panel) in panels.iter().enumerate() {
        let bottom = i + 1 == panels.len();
        let this_h = if bottom {
            panel_h + RATES_X_LABELS
        } else {
            panel_h
        };
        let (row, below) = rest.split_vertically(this_h);
        rest = below;
        let (chart_area, legend_area) = row.split_horizontally(chart_w);
        let (lo, hi) = y_range(panel);
        let mut chart = ChartBuilder::on(&chart_area)
            .margin_left(10)
            .margin_right(10)
            .margin_top(6)
            .margin_bottom(6)
            .x_label_area_size(if bottom { RATES_X_LABELS } else { 0 })
            .y_label_area_size(RATES_Y_LABELS)
            .build_cartesian_2d(t0..t1, lo..hi)?;
        shade_spans(&mut chart, &spans, (lo, hi))?;
        time_mesh(&mut chart, panel.y_desc, (6, 10), 15.0, bottom)?;
        mark_steps_and_events(&mut chart, &spans, &events, (t0, t1), (lo, hi))?;
        for (_, color, points) in panel.series.iter().rev() {
            let points = decimate(points, buckets);
            // A jagged series (a run's thrusts, jumping from tick to tick) is drawn one
            // pixel wide: a wider line's mitred joins at its reversals spike far out of
            // the panel.
            let width = if jagged(&points) { 1 } else { 2 };
            chart.draw_series(LineSeries::new(points, color.stroke_width(width)))?;
        }

        // The legend, beside the panel.
        let item = font_at(15.0, HPos::Left, VPos::Center);
        let mut y = 22;
        for (label, color, _) in &panel.series {
            legend_area.draw(&PathElement::new(
                vec![(6, y), (36, y)],
                color.stroke_width(3),
            ))?;
            legend_area.draw(&Text::new(label.clone(), (44, y), item.clone()))?;
            y += 24;
        }
    }
    root.present()?;
    Ok(())
}

/// Whether more than one point in twenty of `points` turns the series back (a local
/// extremum): a series that a wide line cannot draw cleanly.
pub(super) fn jagged(points: &[(f64, f64)]) -> bool {
    let reversals = points
        .windows(3)
        .filter(|w| (w[1].1 - w[0].1) * (w[2].1 - w[1].1) < 0.0)
        .count();
    reversals * 20 > points.len()
}
