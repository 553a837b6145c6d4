//! The actuation plot of a run (`actuation.svg`, `actuation.png`), on one time axis
//! under the strip of the steps and events: the holds (the supervisor's, the dead-man's
//! safe state, the joints held, the ticks without a fresh command) as lanes of
//! intervals; the valve on-time of each nozzle per tick, one panel per thruster; and
//! the latch's centering offset at each capture.

use anyhow::Result;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::closed::{captures, hold_intervals, tick_period, valve_on_times, LANES};
use super::data::{Data, Run};
use super::style::{decimate, font_at, AS_COLOR, GRID, MS_COLOR, NOZZLE_COLORS, TEXT};
use super::timeline::{
    draw_strip, impulsive_events, mark_steps_and_events, padded_range, shade_spans, time_mesh,
    titled_page, TimeChart,
};

/// The size of the actuation plot (pixels).
pub(super) const ACTUATION_SIZE: (u32, u32) = (1600, 1350);
const LEGEND_WIDTH: u32 = 230;
const Y_LABELS: u32 = 120;
const X_LABELS: u32 = 55;
const STRIP_HEIGHT: u32 = 100;
const LANES_HEIGHT: u32 = 190;
const CAPTURES_HEIGHT: u32 = 300;

/// The colours of the lanes.
const LANE_COLORS: [RGBColor; 4] = [
    RGBColor(110, 110, 110),
    RGBColor(200, 40, 40),
    RGBColor(230, 140, 20),
    RGBColor(130, 80, 170),
];

/// Draws the actuation plot of `run` (a run folder's `data`) on `root`, titled `title`.
///
/// Long: the panels one after the other (strip, hold lanes, two thrusters' valves,
/// capture offsets), each a run of plotters calls; the numbers are computed in
/// `closed.rs`, apart from the drawing.
pub(super) fn draw_actuation<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    data: &Data,
    run: &Run,
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let area = titled_page(&root, title)?;
    let (t0, t1) = data.time_range();
    let spans = data.spans();
    let events = impulsive_events(data);
    let (w, h) = area.dim_in_pixel();
    let chart_w = w - LEGEND_WIDTH;
    let buckets = chart_w as usize;
    let (strip, rest) = area.split_vertically(STRIP_HEIGHT);
    let (strip_chart, _) = strip.split_horizontally(chart_w);
    draw_strip(&strip_chart, (t0, t1), &spans, &events, Y_LABELS)?;
    let valve_h = (h - STRIP_HEIGHT - LANES_HEIGHT - CAPTURES_HEIGHT - X_LABELS) / 2;
    let (lanes, rest) = rest.split_vertically(LANES_HEIGHT);
    let (valves1, rest) = rest.split_vertically(valve_h);
    let (valves2, caps) = rest.split_vertically(valve_h);

    let builder = |a: &DrawingArea<DB, Shift>, lo: f64, hi: f64, bottom: bool| {
        ChartBuilder::on(a)
            .margin_left(10)
            .margin_right(10)
            .margin_top(6)
            .margin_bottom(6)
            .x_label_area_size(if bottom { X_LABELS } else { 0 })
            .y_label_area_size(Y_LABELS)
            .build_cartesian_2d(t0..t1, lo..hi)
    };
    let mesh = |chart: &mut TimeChart<'_, DB>, desc: &str, bottom: bool| {
        time_mesh(chart, desc, (5, 10), 15.0, bottom)
    };
    let item = font_at(15.0, HPos::Left, VPos::Center);

    // The holds: one lane each, the first on top.
    {
        let (chart_area, legend) = lanes.split_horizontally(chart_w);
        let n = LANES.len() as f64;
        let mut chart = builder(&chart_area, 0.0, n, false)?;
        shade_spans(&mut chart, &spans, (0.0, n))?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .disable_y_axis()
            .bold_line_style(GRID.mix(0.9))
            .light_line_style(GRID.mix(0.3))
            .x_label_formatter(&|_| String::new())
            .draw()?;
        mark_steps_and_events(&mut chart, &spans, &events, (t0, t1), (0.0, n))?;
        let intervals = hold_intervals(data, run);
        let (px, _) = chart.backend_coord(&(t0, 0.0));
        let (bx, by) = chart_area.get_base_pixel();
        for (i, lane) in intervals.iter().enumerate() {
            let y = n - 1.0 - i as f64;
            chart.draw_series(std::iter::once(Rectangle::new(
                [(t0, y + 0.1), (t1, y + 0.9)],
                WHITE.mix(0.7).filled(),
            )))?;
            chart.draw_series(lane.iter().map(|&(a, b)| {
                // At least a pixel wide, so a single tick shows.
                let b = b.max(a + (t1 - t0) / buckets as f64);
                Rectangle::new([(a, y + 0.15), (b, y + 0.85)], LANE_COLORS[i].filled())
            }))?;
            let (_, py) = chart.backend_coord(&(t0, y + 0.5));
            chart_area.draw(&Text::new(
                LANES[i],
                (px - bx - 8, py - by),
                font_at(14.0, HPos::Right, VPos::Center),
            ))?;
            let total = lane.iter().map(|(a, b)| b - a).fold(0.0, |s, d| s + d);
            legend.draw(&Rectangle::new(
                [(6, py - by - 7), (36, py - by + 7)],
                LANE_COLORS[i].filled(),
            ))?;
            legend.draw(&Text::new(
                format!("{} \u{d7}, {:.2} s in all", lane.len(), total),
                (44, py - by),
                item.clone(),
            ))?;
        }
    }

    // The valve on-times per tick, one panel per thruster.
    let on = valve_on_times(data, run);
    let period = tick_period(&run.actuation);
    let nozzle_names = ["+u", "\u{2212}u", "+u\u{22a5}", "\u{2212}u\u{22a5}"];
    for (k, area) in [valves1, valves2].iter().enumerate() {
        let (chart_area, legend) = area.split_horizontally(chart_w);
        let values = on
            .iter()
            .flat_map(|r| r.1[4 * k..4 * k + 4].iter().map(|v| 1e3 * v));
        let (lo, hi) = padded_range(values, true, 1.0);
        let mut chart = builder(&chart_area, lo, hi, false)?;
        shade_spans(&mut chart, &spans, (lo, hi))?;
        let desc = format!("thruster {} valves (ms/tick)", k + 1);
        mesh(&mut chart, &desc, false)?;
        mark_steps_and_events(&mut chart, &spans, &events, (t0, t1), (lo, hi))?;
        if let Some(p) = period.filter(|p| 1e3 * p <= hi) {
            chart.draw_series(DashedLineSeries::new(
                vec![(t0, 1e3 * p), (t1, 1e3 * p)],
                8,
                5,
                TEXT.stroke_width(1),
            ))?;
        }
        for j in (0..4).rev() {
            let n = 4 * k + j;
            let points: Vec<(f64, f64)> = on.iter().map(|r| (r.0, 1e3 * r.1[n])).collect();
            chart.draw_series(LineSeries::new(
                decimate(&points, buckets),
                NOZZLE_COLORS[j].stroke_width(1),
            ))?;
        }
        let mut y = 22;
        for j in 0..4 {
            let n = 4 * k + j;
            let open = on.iter().map(|r| r.1[n]).fold(0.0, |s, v| s + v);
            legend.draw(&PathElement::new(
                vec![(6, y), (36, y)],
                NOZZLE_COLORS[j].stroke_width(3),
            ))?;
            legend.draw(&Text::new(
                format!("n{} ({}): {:.2} s open", n + 1, nozzle_names[j], open),
                (44, y),
                item.clone(),
            ))?;
            y += 24;
        }
        match period {
            Some(p) if 1e3 * p <= hi => {
                legend.draw(&DashedPathElement::new(
                    vec![(6, y), (36, y)],
                    8,
                    5,
                    TEXT.stroke_width(1),
                ))?;
                let text = format!("the whole tick ({:.1} ms)", 1e3 * p);
                legend.draw(&Text::new(text, (44, y), item.clone()))?;
            }
            Some(p) => {
                let text = format!("a tick is {:.1} ms", 1e3 * p);
                legend.draw(&Text::new(text, (6, y), item.clone()))?;
            }
            None => {}
        }
    }

    // The captures: the latch's centering offset, a stem each.
    {
        let (chart_area, legend) = caps.split_horizontally(chart_w);
        let caps_list = captures(run);
        let values = caps_list.iter().filter_map(|c| c.offset_m).map(|m| 1e3 * m);
        let (lo, mut hi) = padded_range(values, true, 1.0);
        // Room above the stems for their labels.
        hi += 0.45 * (hi - lo);
        let mut chart = builder(&chart_area, lo, hi, true)?;
        shade_spans(&mut chart, &spans, (lo, hi))?;
        mesh(&mut chart, "capture offset (mm)", true)?;
        mark_steps_and_events(&mut chart, &spans, &events, (t0, t1), (lo, hi))?;
        let label = font_at(13.0, HPos::Center, VPos::Bottom);
        let mut free_from = i32::MIN;
        let mut row = 0;
        for c in &caps_list {
            let mm = 1e3 * c.offset_m.unwrap_or(0.0);
            let deg = c.offset_rad.unwrap_or(0.0).to_degrees();
            let color = match c.table.as_deref() {
                Some("AS") => AS_COLOR,
                _ => MS_COLOR,
            };
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(c.t, 0.0), (c.t, mm)],
                color.stroke_width(3),
            )))?;
            chart.draw_series(std::iter::once(Circle::new((c.t, mm), 5, color.filled())))?;
            let what = format!(
                "{} {} ({})",
                c.table.as_deref().unwrap_or("?"),
                c.part.as_deref().unwrap_or(""),
                c.arm
            );
            let size = format!("{mm:.2} mm, {deg:+.2}\u{b0}");
            let (tw, th) = chart_area.estimate_text_size(&what, &label)?;
            let (x, y) = chart.backend_coord(&(c.t, mm));
            // Labels that would overlap the last one go one row up.
            row = if x - tw as i32 / 2 > free_from {
                0
            } else {
                row + 1
            };
            free_from = x + tw as i32 / 2 + 6;
            let (bx, by) = chart_area.get_base_pixel();
            let y = y - by - 8 - row * 2 * (th as i32 + 2);
            let (sw, _) = chart_area.estimate_text_size(&size, &label)?;
            let half = tw.max(sw) as i32 / 2 + 3;
            chart_area.draw(&Rectangle::new(
                [
                    (x - bx - half, y - 2 * th as i32 - 4),
                    (x - bx + half, y + 1),
                ],
                WHITE.mix(0.8).filled(),
            ))?;
            chart_area.draw(&Text::new(size, (x - bx, y), label.clone()))?;
            chart_area.draw(&Text::new(what, (x - bx, y - th as i32 - 2), label.clone()))?;
        }
        if caps_list.is_empty() {
            let (x, y) = chart.backend_coord(&((t0 + t1) / 2.0, (lo + hi) / 2.0));
            let (bx, by) = chart_area.get_base_pixel();
            chart_area.draw(&Text::new(
                "no captures",
                (x - bx, y - by),
                font_at(16.0, HPos::Center, VPos::Center),
            ))?;
        }
        let mut y = 22;
        for (name, color) in [("on MS", MS_COLOR), ("on AS", AS_COLOR)] {
            legend.draw(&PathElement::new(
                vec![(6, y), (36, y)],
                color.stroke_width(3),
            ))?;
            legend.draw(&Text::new(name, (44, y), item.clone()))?;
            y += 24;
        }
        legend.draw(&Text::new("label: table part (arm),", (6, y), item.clone()))?;
        y += 20;
        legend.draw(&Text::new("moved, turned", (6, y), item.clone()))?;
    }
    root.present()?;
    Ok(())
}
