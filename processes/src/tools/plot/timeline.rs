//! The time axis shared by the time-series plots (rates, estimate, actuation): the strip
//! of the steps (primitives) and of the events above the panels, and the marks of the
//! steps and events drawn across every panel.

use anyhow::Result;
use plotters::coord::cartesian::Cartesian2d;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::data::{Data, Span};
use super::style::{font, font_at, primitive_color, tick, GRID, TEXT};

/// A panel's chart on the time axis.
pub(super) type TimeChart<'a, DB> =
    ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The white page of a plot with its title: the area below the title.
pub(super) fn titled_page<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<DrawingArea<DB, Shift>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    Ok(root.margin(8, 0, 0, 0).titled(title, font(26.0))?)
}

/// The grid and labels of a time-series panel: `y_desc` with `labels` (y, x) labels in
/// text of `size` points, the time axis labelled only on the `bottom` panel.
pub(super) fn time_mesh<DB: DrawingBackend>(
    chart: &mut TimeChart<'_, DB>,
    y_desc: &str,
    labels: (usize, usize),
    size: f64,
    bottom: bool,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let mut m = chart.configure_mesh();
    m.y_desc(y_desc)
        .label_style(font(size))
        .axis_desc_style(font(size + 2.0))
        .bold_line_style(GRID.mix(0.9))
        .light_line_style(GRID.mix(0.3))
        .y_labels(labels.0)
        .x_labels(labels.1)
        .y_label_formatter(&tick);
    if bottom {
        m.x_desc("t (s)").x_label_formatter(&tick);
    } else {
        m.x_label_formatter(&|_| String::new());
    }
    m.draw()?;
    Ok(())
}

/// The events of `events.csv` that are not a step's start or end, grouped by time: time
/// and label. The `-`/`+` sides of an event (before/after the impulse) are merged
/// (`dock-`, `dock+` at one time give `dock`), and a supervisor's line is shortened to
/// a label: `hold: estimate stale or invalid` gives `hold`, `resume after 2.00 s` gives
/// `resume`, a longer line keeps its first words up to `LABEL_CHARS` characters
/// (`let go of W2 to join` gives `let go of W2`).
pub(super) fn impulsive_events(data: &Data) -> Vec<(f64, String)> {
    let mut out: Vec<(f64, String)> = Vec::new();
    for e in &data.events {
        if e.event == "start" || e.event == "end" {
            continue;
        }
        let name = event_label(&e.event);
        match out.last_mut() {
            Some((t, label)) if (*t - e.t).abs() < 1e-9 => {
                if !label.split('/').any(|l| l == name) {
                    label.push('/');
                    label.push_str(&name);
                }
            }
            _ => out.push((e.t, name)),
        }
    }
    out
}

/// The longest event label kept whole (characters).
const LABEL_CHARS: usize = 14;

/// The label of an event line of `events.csv` (see [`impulsive_events`]).
pub(super) fn event_label(event: &str) -> String {
    let head = event.split(':').next().unwrap_or(event).trim();
    let head = if head.starts_with("resume") {
        "resume"
    } else {
        head
    };
    let mut label = String::new();
    for word in head.split_whitespace() {
        let word = word.trim_end_matches(['-', '+']);
        let word = if word.is_empty() { "?" } else { word };
        if !label.is_empty() && label.len() + 1 + word.len() > LABEL_CHARS {
            break;
        }
        if !label.is_empty() {
            label.push(' ');
        }
        label.push_str(word);
    }
    if label.is_empty() {
        event.to_string()
    } else {
        label
    }
}

/// Draws the strip of the primitives (top half, labelled where they fit) and of the
/// events (bottom half, labels on two rows; a label that fits on neither is left out)
/// over `t0..t1`, with `y_labels` pixels on the left for its row names, as the panels
/// below it.
pub(super) fn draw_strip<DB: DrawingBackend>(
    strip: &DrawingArea<DB, Shift>,
    (t0, t1): (f64, f64),
    spans: &[Span],
    events: &[(f64, String)],
    y_labels: u32,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let chart = ChartBuilder::on(strip)
        .margin_left(10)
        .margin_right(10)
        .margin_top(4)
        .margin_bottom(4)
        .y_label_area_size(y_labels)
        .build_cartesian_2d(t0..t1, 0.0..1.0)?;
    let plotting = chart.plotting_area();
    for s in spans {
        plotting.draw(&Rectangle::new(
            [(s.t0, 0.62), (s.t1, 0.98)],
            primitive_color(&s.primitive).filled(),
        ))?;
        plotting.draw(&Rectangle::new(
            [(s.t0, 0.62), (s.t1, 0.98)],
            WHITE.stroke_width(1),
        ))?;
        let style = font_at(15.0, HPos::Center, VPos::Center);
        let (tw, _) = strip.estimate_text_size(&s.primitive, &style)?;
        let px = chart.backend_coord(&(s.t1, 0.0)).0 - chart.backend_coord(&(s.t0, 0.0)).0;
        if px > tw as i32 + 4 {
            plotting.draw(&Text::new(
                s.primitive.clone(),
                ((s.t0 + s.t1) / 2.0, 0.8),
                style,
            ))?;
        }
    }
    // Labels stay within the chart: one at either end is moved inwards.
    let style = font_at(13.0, HPos::Center, VPos::Center);
    let (x_min, _) = chart.backend_coord(&(t0, 0.0));
    let (x_max, _) = chart.backend_coord(&(t1, 0.0));
    let (sx, sy) = strip.get_base_pixel();
    let mut free_from = [i32::MIN; 2];
    for (t, label) in events {
        let (tw, _) = strip.estimate_text_size(label, &style)?;
        let half = tw as i32 / 2;
        let x = chart
            .backend_coord(&(*t, 0.0))
            .0
            .clamp(x_min + half, (x_max - half).max(x_min + half));
        let (left, right) = (x - half, x + half);
        let row = (0..2).find(|&r| left > free_from[r]);
        plotting.draw(&PathElement::new(
            vec![(*t, 0.5), (*t, 0.6)],
            TEXT.stroke_width(1),
        ))?;
        if let Some(r) = row {
            let y = chart
                .backend_coord(&(t0, if r == 0 { 0.36 } else { 0.13 }))
                .1;
            strip.draw(&Text::new(label.clone(), (x - sx, y - sy), style.clone()))?;
            free_from[r] = right + 6;
        }
    }
    let (px, _) = chart.backend_coord(&(t0, 0.0));
    let label = font_at(15.0, HPos::Right, VPos::Center);
    let y_top = chart.backend_coord(&(t0, 0.8)).1;
    let y_bot = chart.backend_coord(&(t0, 0.3)).1;
    strip.draw(&Text::new(
        "primitives",
        (px - sx - 8, y_top - sy),
        label.clone(),
    ))?;
    strip.draw(&Text::new("events", (px - sx - 8, y_bot - sy), label))?;
    Ok(())
}

/// Shades each step's span of a panel in its primitive's colour (drawn first).
pub(super) fn shade_spans<DB: DrawingBackend>(
    chart: &mut TimeChart<'_, DB>,
    spans: &[Span],
    (lo, hi): (f64, f64),
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    chart.draw_series(spans.iter().map(|s| {
        Rectangle::new(
            [(s.t0, lo), (s.t1, hi)],
            primitive_color(&s.primitive).mix(0.28).filled(),
        )
    }))?;
    Ok(())
}

/// Marks each step's start (a grey line) and each event (a dashed line) across a panel,
/// and the zero line when the range holds it.
pub(super) fn mark_steps_and_events<DB: DrawingBackend>(
    chart: &mut TimeChart<'_, DB>,
    spans: &[Span],
    events: &[(f64, String)],
    (t0, t1): (f64, f64),
    (lo, hi): (f64, f64),
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    for s in spans {
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(s.t0, lo), (s.t0, hi)],
            RGBColor(150, 150, 150).stroke_width(1),
        )))?;
    }
    for (t, _) in events {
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
    Ok(())
}

/// The y range of a panel from its values, padded by 8 % (at least `min_pad` around a
/// constant), with zero inside when `from_zero`.
pub(super) fn padded_range(
    values: impl IntoIterator<Item = f64>,
    from_zero: bool,
    min_pad: f64,
) -> (f64, f64) {
    let (mut lo, mut hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        (lo, hi) = (0.0, 0.0);
    }
    if from_zero {
        lo = lo.min(0.0);
        hi = hi.max(0.0);
    }
    let span = hi - lo;
    let pad = if span > 1e-12 {
        0.08 * span
    } else {
        (hi.abs() * 0.1).max(min_pad)
    };
    (lo - pad, hi + pad)
}
