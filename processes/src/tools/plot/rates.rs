//! The rates plot (`rates.svg`, `rates.png`): the strip of primitives and impulsive
//! events above stacked panels of the system rates and the nozzle thrusts, sharing the
//! time axis.

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::data::{Data, SystemRow};
use super::style::{
    decimate, font, font_at, primitive_color, tick, GRID, NOZZLE_COLORS, SYSTEM_COLORS, TEXT,
};

pub(super) const RATES_SIZE: (u32, u32) = (1600, 1500);
const RATES_LEGEND_WIDTH: u32 = 190;
const RATES_Y_LABELS: u32 = 95;
const RATES_X_LABELS: u32 = 55;
const STRIP_HEIGHT: u32 = 100;

/// A time series of a panel: legend label, colour and points.
type Series = (String, RGBColor, Vec<(f64, f64)>);

/// One stacked panel: a y description and its series.
struct Panel {
    y_desc: &'static str,
    series: Vec<Series>,
    /// Whether the range starts at zero (thrusts).
    from_zero: bool,
}

fn rate_panels(data: &Data) -> Vec<Panel> {
    let sys = |f: fn(&SystemRow) -> f64| -> Vec<Series> {
        ["RS (robot)", "MS (material)", "AS (assembly)"]
            .iter()
            .zip(&data.systems)
            .zip(SYSTEM_COLORS)
            .map(|((name, rows), color)| {
                (
                    name.to_string(),
                    color,
                    rows.iter().map(|r| (r.t, f(r))).collect(),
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
    vec![
        Panel {
            y_desc: "vx (m/s)",
            series: sys(|r| r.vx),
            from_zero: false,
        },
        Panel {
            y_desc: "vy (m/s)",
            series: sys(|r| r.vy),
            from_zero: false,
        },
        Panel {
            y_desc: "\u{3c9} (deg/s)",
            series: sys(|r| r.omega.to_degrees()),
            from_zero: false,
        },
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

/// The y range of a panel, padded.
fn y_range(panel: &Panel) -> (f64, f64) {
    let (mut lo, mut hi) = panel
        .series
        .iter()
        .flat_map(|s| s.2.iter().map(|p| p.1))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        (lo, hi) = (0.0, 0.0);
    }
    if panel.from_zero {
        lo = lo.min(0.0);
        hi = hi.max(0.0);
    }
    let span = hi - lo;
    let pad = if span > 1e-12 {
        0.08 * span
    } else {
        (hi.abs() * 0.1).max(if panel.from_zero { 1.0 } else { 1e-3 })
    };
    (lo - pad, hi + pad)
}

/// Impulsive events grouped by time: time and label, the `-`/`+` sides of an event
/// (before/after the impulse) merged: `dock-`, `dock+` at one time give `dock`.
fn impulsive_events(data: &Data) -> Vec<(f64, String)> {
    let mut out: Vec<(f64, String)> = Vec::new();
    for e in &data.events {
        if e.event == "start" || e.event == "end" {
            continue;
        }
        let name = e.event.trim_end_matches(['-', '+']);
        let name = if name.is_empty() {
            e.event.as_str()
        } else {
            name
        };
        match out.last_mut() {
            Some((t, label)) if (*t - e.t).abs() < 1e-9 => {
                if !label.split('/').any(|l| l == name) {
                    label.push('/');
                    label.push_str(name);
                }
            }
            _ => out.push((e.t, name.to_string())),
        }
    }
    out
}

pub(super) fn draw_rates<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    data: &Data,
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let area = root.margin(8, 0, 0, 0).titled(title, font(26.0))?;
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

    // The strip of primitives (top half) and impulsive events (bottom half).
    {
        let (strip_chart, strip_legend) = strip.split_horizontally(chart_w);
        let chart = ChartBuilder::on(&strip_chart)
            .margin_left(10)
            .margin_right(10)
            .margin_top(4)
            .margin_bottom(4)
            .y_label_area_size(RATES_Y_LABELS)
            .build_cartesian_2d(t0..t1, 0.0..1.0)?;
        let plotting = chart.plotting_area();
        for s in &spans {
            plotting.draw(&Rectangle::new(
                [(s.t0, 0.62), (s.t1, 0.98)],
                primitive_color(&s.primitive).filled(),
            ))?;
            plotting.draw(&Rectangle::new(
                [(s.t0, 0.62), (s.t1, 0.98)],
                WHITE.stroke_width(1),
            ))?;
            let style = font_at(15.0, HPos::Center, VPos::Center);
            let (tw, _) = strip_chart.estimate_text_size(&s.primitive, &style)?;
            let px = chart.backend_coord(&(s.t1, 0.0)).0 - chart.backend_coord(&(s.t0, 0.0)).0;
            if px > tw as i32 + 4 {
                plotting.draw(&Text::new(
                    s.primitive.clone(),
                    ((s.t0 + s.t1) / 2.0, 0.8),
                    style,
                ))?;
            }
        }
        // Event labels on two rows; a label that fits on neither is left out.
        let style = font_at(13.0, HPos::Center, VPos::Center);
        let mut free_from = [i32::MIN; 2];
        for (t, label) in &events {
            let (tw, _) = strip_chart.estimate_text_size(label, &style)?;
            let x = chart.backend_coord(&(*t, 0.0)).0;
            let (left, right) = (x - tw as i32 / 2, x + tw as i32 / 2);
            let row = (0..2).find(|&r| left > free_from[r]);
            plotting.draw(&PathElement::new(
                vec![(*t, 0.5), (*t, 0.6)],
                TEXT.stroke_width(1),
            ))?;
            if let Some(r) = row {
                let y = if r == 0 { 0.36 } else { 0.13 };
                plotting.draw(&Text::new(label.clone(), (*t, y), style.clone()))?;
                free_from[r] = right + 6;
            }
        }
        let (px, _) = chart.backend_coord(&(t0, 0.0));
        let label = font_at(15.0, HPos::Right, VPos::Center);
        let y_top = chart.backend_coord(&(t0, 0.8)).1;
        let y_bot = chart.backend_coord(&(t0, 0.3)).1;
        let (sx, sy) = strip_chart.get_base_pixel();
        strip_chart.draw(&Text::new(
            "primitives",
            (px - sx - 8, y_top - sy),
            label.clone(),
        ))?;
        strip_chart.draw(&Text::new("events", (px - sx - 8, y_bot - sy), label))?;
        let _ = strip_legend;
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
        chart.draw_series(spans.iter().map(|s| {
            Rectangle::new(
                [(s.t0, lo), (s.t1, hi)],
                primitive_color(&s.primitive).mix(0.28).filled(),
            )
        }))?;
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(panel.y_desc)
            .label_style(font(15.0))
            .axis_desc_style(font(17.0))
            .bold_line_style(GRID.mix(0.9))
            .light_line_style(GRID.mix(0.3))
            .y_labels(6)
            .y_label_formatter(&tick);
        if bottom {
            mesh.x_desc("t (s)").x_label_formatter(&tick);
        } else {
            mesh.x_label_formatter(&|_| String::new());
        }
        mesh.draw()?;
        for s in &spans {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(s.t0, lo), (s.t0, hi)],
                RGBColor(150, 150, 150).stroke_width(1),
            )))?;
        }
        for (t, _) in &events {
            chart.draw_series(DashedLineSeries::new(
                vec![(*t, lo), (*t, hi)],
                4,
                4,
                RGBColor(90, 90, 90).stroke_width(1),
            ))?;
        }
        if lo < 0.0 && hi > 0.0 {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(t0, 0.0), (t1, 0.0)],
                RGBColor(120, 120, 120).stroke_width(1),
            )))?;
        }
        for (_, color, points) in panel.series.iter().rev() {
            chart.draw_series(LineSeries::new(
                decimate(points, buckets),
                color.stroke_width(2),
            ))?;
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
