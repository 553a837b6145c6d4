//! The table plot (`table.svg`, `table.png`): the granite table seen from above, the
//! outlines of the bodies at the start, at each docking, pickup, release and join, and
//! at the end (at evenly spaced instants when the folder has no events), the
//! centre-of-mass paths, the workpieces where they end, and the legend.

use anyhow::Result;
use plotters::coord::cartesian::Cartesian2d;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use super::data::{Data, Frame};
use super::style::{
    font, font_at, thin_path, tick, time_label, AS_COLOR, GRANITE_EDGE, GRANITE_FILL, GRID,
    MS_COLOR, ROBOT_COLOR, RS_SYSTEM_COLOR, TEXT, WORKPIECE_COLOR,
};
use super::timeline::titled_page;

/// What a body belongs to, which decides its colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Robot,
    Ms,
    As,
    Workpiece,
}

impl Kind {
    fn of(body: &str) -> Kind {
        match body {
            "base" | "A1" | "A2" | "A3" | "B1" | "B2" | "B3" => Kind::Robot,
            "MS" => Kind::Ms,
            "AS" => Kind::As,
            _ => Kind::Workpiece,
        }
    }

    fn color(self) -> RGBColor {
        match self {
            Kind::Robot => ROBOT_COLOR,
            Kind::Ms => MS_COLOR,
            Kind::As => AS_COLOR,
            Kind::Workpiece => WORKPIECE_COLOR,
        }
    }
}

/// Pixel layout of the table plot.
const TABLE_WIDTH: u32 = 1600;
const TABLE_LEGEND_WIDTH: u32 = 330;
const TABLE_MARGIN: u32 = 20;
const TABLE_X_LABELS: u32 = 50;
const TABLE_Y_LABELS: u32 = 70;
/// Estimated height of the title strip (the exact one is measured when drawing).
const TITLE_HEIGHT: u32 = 44;
/// How many instants the table plot shows when the folder has no events.
const INSTANTS: usize = 6;

/// The size and data bounds of the table plot.
pub(super) struct TableLayout {
    pub(super) size: (u32, u32),
    /// Bounds of the granite and of everything drawn, in F: x0, x1, y0, y1.
    bounds: (f64, f64, f64, f64),
}

impl TableLayout {
    pub(super) fn new(data: &Data) -> TableLayout {
        let mut b = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        let mut grow = |(x, y): (f64, f64)| {
            b = (b.0.min(x), b.1.max(x), b.2.min(y), b.3.max(y));
        };
        data.granite.iter().copied().for_each(&mut grow);
        for frame in &data.frames {
            for (pose, outline) in frame.poses.iter().zip(&data.outlines) {
                if let Some(pose) = pose {
                    grow((pose.x, pose.y));
                    pose.place(outline).into_iter().for_each(&mut grow);
                }
            }
        }
        for r in data.systems.iter().flatten() {
            grow((r.x, r.y));
        }
        if b.0 > b.1 {
            b = (0.0, 1.0, 0.0, 1.0);
        }
        let pad = 0.03 * (b.1 - b.0).max(b.3 - b.2).max(0.1);
        let bounds = (b.0 - pad, b.1 + pad, b.2 - pad, b.3 + pad);
        let plot_w = TABLE_WIDTH - TABLE_LEGEND_WIDTH - 2 * TABLE_MARGIN - TABLE_Y_LABELS;
        let plot_h = plot_w as f64 * (bounds.3 - bounds.2) / (bounds.1 - bounds.0);
        let height =
            (plot_h as u32 + TITLE_HEIGHT + 2 * TABLE_MARGIN + TABLE_X_LABELS).clamp(700, 1800);
        TableLayout {
            size: (TABLE_WIDTH, height),
            bounds,
        }
    }
}

/// The instants the table plot draws the outlines at: a frame index and what happened
/// there (empty for the first and last frames and the evenly spaced fallback).
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Instant {
    pub(super) frame: usize,
    pub(super) label: String,
}

/// The events that change what is joined to what, by time: `(t, label)`.
///
/// In a run folder, the plant's `capture`, `pickup`, `release` and `join` rows of
/// `plant_events.csv` (what happened to the bodies drawn); otherwise the `dock`,
/// `pickup`, `release` and `join` rows of `events.csv` (a plan's, `-`/`+` sides
/// merged). Events within 1 % of the run's length of each other share an instant.
pub(super) fn outline_events(data: &Data) -> Vec<(f64, String)> {
    let kind = |name: &str| -> Option<&'static str> {
        match name.trim_end_matches(['-', '+']) {
            "dock" | "capture" => Some("dock"),
            "pickup" => Some("pickup"),
            "release" => Some("release"),
            "join" => Some("join"),
            _ => None,
        }
    };
    let mut found: Vec<(f64, &'static str)> = match &data.run {
        Some(run) => run
            .plant_events
            .iter()
            .filter_map(|e| kind(&e.event).map(|k| (e.t, k)))
            .collect(),
        None => data
            .events
            .iter()
            .filter_map(|e| kind(&e.event).map(|k| (e.t, k)))
            .collect(),
    };
    found.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (t0, t1) = data.time_range();
    let near = 0.01 * (t1 - t0);
    let mut out: Vec<(f64, String)> = Vec::new();
    for (t, k) in found {
        match out.last_mut() {
            Some((t_last, label)) if t - *t_last <= near => {
                if !label.split('/').any(|l| l == k) {
                    label.push('/');
                    label.push_str(k);
                }
            }
            _ => out.push((t, k.to_string())),
        }
    }
    out
}

/// The frame of `bodies.csv` for an event at `t`: the last frame at `t` when there is
/// one (the last group of an impulsive time: after the impulse), otherwise the nearer of
/// the frames around `t`.
fn frame_at(frames: &[Frame], t: f64) -> usize {
    let i = frames.partition_point(|f| f.t <= t);
    if i > 0 && frames[i - 1].t == t {
        return i - 1;
    }
    match (i.checked_sub(1), frames.get(i)) {
        (Some(b), Some(a)) if a.t - t < t - frames[b].t => i,
        (Some(b), _) => b,
        (None, _) => 0,
    }
}

/// The instants of the outlines: the first frame, one at each event of
/// [`outline_events`], and the last frame; without events, `INSTANTS` frames spread
/// evenly in time, the first and the last included.
pub(super) fn instants(data: &Data) -> Vec<Instant> {
    let frames = &data.frames;
    let events = outline_events(data);
    let mut picked: Vec<Instant> = if events.is_empty() {
        let (t0, t1) = (frames[0].t, frames[frames.len() - 1].t);
        (0..INSTANTS)
            .map(|k| {
                let t = t0 + (t1 - t0) * k as f64 / (INSTANTS - 1) as f64;
                // The last frame at or before t (the last group of an impulsive time).
                Instant {
                    frame: frames.partition_point(|f| f.t <= t).saturating_sub(1),
                    label: String::new(),
                }
            })
            .collect()
    } else {
        let mut v = vec![Instant {
            frame: 0,
            label: "start".into(),
        }];
        v.extend(events.into_iter().map(|(t, label)| Instant {
            frame: frame_at(frames, t),
            label,
        }));
        v
    };
    let last = frames.len() - 1;
    match picked.last_mut() {
        Some(p) if p.frame == last => {}
        _ => picked.push(Instant {
            frame: last,
            label: String::new(),
        }),
    }
    // One instant per frame: the labels of instants that fall on one frame are joined.
    let mut out: Vec<Instant> = Vec::with_capacity(picked.len());
    for p in picked {
        match out.last_mut() {
            Some(q) if q.frame == p.frame => {
                if q.label.is_empty() {
                    q.label = p.label;
                } else if !p.label.is_empty() && !q.label.split('/').any(|l| l == p.label) {
                    q.label.push('/');
                    q.label.push_str(&p.label);
                }
            }
            _ => out.push(p),
        }
    }
    out
}

/// Draws the table plot of `data` on `root` in `layout`, titled `title`.
///
/// Long: the layers one after the other (granite, outlines at the chosen instants,
/// paths, end markers), each a run of plotters calls.
pub(super) fn draw_table<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    data: &Data,
    layout: &TableLayout,
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let area = titled_page(&root, title)?;
    let (w, _) = area.dim_in_pixel();
    let (plot_area, legend_area) = area.split_horizontally(w - TABLE_LEGEND_WIDTH);

    // Equal scales: widen the bounds along the axis with room to spare.
    let (pw, ph) = plot_area.dim_in_pixel();
    let inner_w = pw.saturating_sub(2 * TABLE_MARGIN + TABLE_Y_LABELS).max(1) as f64;
    let inner_h = ph.saturating_sub(2 * TABLE_MARGIN + TABLE_X_LABELS).max(1) as f64;
    let (mut x0, mut x1, mut y0, mut y1) = layout.bounds;
    let scale = ((x1 - x0) / inner_w).max((y1 - y0) / inner_h); // metres per pixel
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    (x0, x1) = (cx - scale * inner_w / 2.0, cx + scale * inner_w / 2.0);
    (y0, y1) = (cy - scale * inner_h / 2.0, cy + scale * inner_h / 2.0);

    let mut chart = ChartBuilder::on(&plot_area)
        .margin(TABLE_MARGIN)
        .x_label_area_size(TABLE_X_LABELS)
        .y_label_area_size(TABLE_Y_LABELS)
        .build_cartesian_2d(x0..x1, y0..y1)?;

    if data.granite.len() >= 3 {
        chart.draw_series(std::iter::once(Polygon::new(
            data.granite.clone(),
            GRANITE_FILL.filled(),
        )))?;
    }
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .label_style(font(16.0))
        .axis_desc_style(font(18.0))
        .bold_line_style(GRID.mix(0.9))
        .light_line_style(GRID.mix(0.35))
        .draw()?;
    if data.granite.len() >= 3 {
        chart.draw_series(std::iter::once(PathElement::new(
            closed(&data.granite),
            GRANITE_EDGE.stroke_width(2),
        )))?;
    }

    // Outlines at the chosen instants, older ones fainter; the last one lightly filled.
    let picked = instants(data);
    let (t_first, t_last) = (data.frames[0].t, data.frames[data.frames.len() - 1].t);
    let base = data.body("base");
    let mut time_labels = Vec::new();
    for (k, instant) in picked.iter().enumerate() {
        let fi = instant.frame;
        let last = k + 1 == picked.len();
        let alpha = if picked.len() == 1 {
            1.0
        } else {
            0.22 + 0.78 * k as f64 / (picked.len() - 1) as f64
        };
        let frame = &data.frames[fi];
        for (b, (pose, outline)) in frame.poses.iter().zip(&data.outlines).enumerate() {
            let (Some(pose), true) = (pose, outline.len() >= 2) else {
                continue;
            };
            let kind = Kind::of(&data.bodies[b]);
            if kind == Kind::Workpiece && (last || rests_as_at_end(data, fi, b)) {
                continue; // drawn filled and labelled below
            }
            let pts = pose.place(outline);
            if last && outline.len() >= 3 {
                chart.draw_series(std::iter::once(Polygon::new(
                    pts.clone(),
                    kind.color().mix(0.12).filled(),
                )))?;
            }
            let width = if last { 2 } else { 1 };
            chart.draw_series(std::iter::once(PathElement::new(
                closed(&pts),
                kind.color().mix(alpha).stroke_width(width),
            )))?;
        }
        // The instant's time, just above the robot base (drawn last, on top).
        if let Some(b) = base {
            if let Some(pose) = frame.poses[b] {
                let top = pose
                    .place(&data.outlines[b])
                    .into_iter()
                    .fold((pose.x, pose.y), |a, p| if p.1 > a.1 { p } else { a });
                time_labels.push((time_label(frame.t, t_last - t_first), top, alpha));
            }
        }
    }

    // Centre-of-mass paths.
    let eps = scale * 0.7;
    for (name, color) in [("base", ROBOT_COLOR), ("MS", MS_COLOR), ("AS", AS_COLOR)] {
        let Some(b) = data.body(name) else { continue };
        let path: Vec<(f64, f64)> = data
            .frames
            .iter()
            .filter_map(|f| f.poses[b].map(|p| (p.x, p.y)))
            .collect();
        draw_path(&mut chart, &path, eps, color, false)?;
        // Dots where the outlines are drawn.
        chart.draw_series(picked.iter().filter_map(|i| {
            data.frames[i.frame].poses[b].map(|p| Circle::new((p.x, p.y), 3, color.filled()))
        }))?;
    }
    let rs: Vec<(f64, f64)> = data.systems[0].iter().map(|r| (r.x, r.y)).collect();
    draw_path(&mut chart, &rs, eps, RS_SYSTEM_COLOR, true)?;

    // The workpieces where they end, filled and labelled.
    let final_frame = &data.frames[data.frames.len() - 1];
    let mut labels = Vec::new();
    for (b, (pose, outline)) in final_frame.poses.iter().zip(&data.outlines).enumerate() {
        let Some(pose) = pose else { continue };
        if Kind::of(&data.bodies[b]) != Kind::Workpiece {
            continue;
        }
        if outline.len() >= 3 {
            let pts = pose.place(outline);
            chart.draw_series(std::iter::once(Polygon::new(
                pts.clone(),
                WORKPIECE_COLOR.mix(0.55).filled(),
            )))?;
            chart.draw_series(std::iter::once(PathElement::new(
                closed(&pts),
                WORKPIECE_COLOR.stroke_width(1),
            )))?;
        }
        labels.push((data.bodies[b].clone(), *pose));
    }
    for (name, pose) in labels {
        chart.draw_series(std::iter::once(Text::new(
            name,
            (pose.x, pose.y),
            font_at(13.0, HPos::Center, VPos::Center).color(&BLACK),
        )))?;
    }

    // Labels that would overlap an earlier one move up.
    let mut placed: Vec<(f64, f64, f64, f64)> = Vec::new();
    for (text, (x, y), alpha) in time_labels {
        let color = ROBOT_COLOR.mix(alpha.max(0.6));
        let style = font_at(15.0, HPos::Center, VPos::Bottom).color(&color);
        let (tw, th) = plot_area.estimate_text_size(&text, &style)?;
        let (hw, h) = (scale * (tw as f64 / 2.0 + 3.0), scale * (th as f64 + 3.0));
        let mut y = y + scale * 4.0;
        for _ in 0..8 {
            let clash = placed
                .iter()
                .any(|b| x - hw < b.1 && x + hw > b.0 && y - scale < b.3 && y + h > b.2);
            if !clash {
                break;
            }
            y += h + scale * 2.0;
        }
        placed.push((x - hw, x + hw, y - scale, y + h));
        chart.draw_series(std::iter::once(Rectangle::new(
            [(x - hw, y - scale), (x + hw, y + h - scale)],
            WHITE.mix(0.75).filled(),
        )))?;
        chart.draw_series(std::iter::once(Text::new(text, (x, y), style)))?;
    }

    draw_table_legend(&legend_area, data, &picked, t_last - t_first)?;
    root.present()?;
    Ok(())
}

/// Whether workpiece `w` sits at frame `fi` where it ends, on MS or AS: then it is drawn
/// only at the end, to keep the older instants readable.
fn rests_as_at_end(data: &Data, fi: usize, w: usize) -> bool {
    let (now, end) = (&data.frames[fi], &data.frames[data.frames.len() - 1]);
    let relative = |frame: &Frame, t: usize| -> Option<(f64, f64, f64)> {
        let (p, q) = (frame.poses[t]?, frame.poses[w]?);
        let (s, c) = p.theta.sin_cos();
        let (dx, dy) = (q.x - p.x, q.y - p.y);
        Some((c * dx + s * dy, -s * dx + c * dy, q.theta - p.theta))
    };
    ["MS", "AS"].iter().filter_map(|n| data.body(n)).any(|t| {
        match (relative(now, t), relative(end, t)) {
            (Some(a), Some(b)) => {
                let dth = (a.2 - b.2 + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                (a.0 - b.0).hypot(a.1 - b.1) < 1e-3 && dth.abs() < 1e-3
            }
            _ => false,
        }
    })
}

/// `points` with the first point repeated at the end.
fn closed(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut v = points.to_vec();
    if let Some(&p) = points.first() {
        v.push(p);
    }
    v
}

/// The table plot's chart.
type Chart2d<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws a centre-of-mass path with a hollow circle at its start and a cross at its end.
fn draw_path<DB: DrawingBackend>(
    chart: &mut Chart2d<'_, DB>,
    path: &[(f64, f64)],
    eps: f64,
    color: RGBColor,
    dashed: bool,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (Some(&first), Some(&last)) = (path.first(), path.last()) else {
        return Ok(());
    };
    let thin = thin_path(path, eps);
    if dashed {
        chart.draw_series(DashedLineSeries::new(
            thin,
            7,
            5,
            color.mix(0.8).stroke_width(1),
        ))?;
    } else {
        chart.draw_series(LineSeries::new(thin, color.stroke_width(2)))?;
        chart.draw_series(std::iter::once(Circle::new(
            first,
            6,
            color.stroke_width(2),
        )))?;
        chart.draw_series(std::iter::once(Cross::new(last, 6, color.stroke_width(3))))?;
    }
    Ok(())
}

/// The table plot's legend: a swatch and a label per body class and path, drawn row by
/// row (long for the rows, not for logic).
fn draw_table_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    data: &Data,
    picked: &[Instant],
    span: f64,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let x = 12;
    let mut y = TABLE_MARGIN as i32 + 10;
    let head = font_at(17.0, HPos::Left, VPos::Center);
    let item = font_at(15.0, HPos::Left, VPos::Center);
    let swatch = |y: i32, color: RGBAColor, fill: bool| -> Result<()> {
        let style = if fill {
            color.filled()
        } else {
            color.stroke_width(2)
        };
        area.draw(&Rectangle::new([(x, y - 7), (x + 30, y + 7)], style))?;
        Ok(())
    };
    let row = 24;

    area.draw(&Text::new("Bodies", (x, y), head.clone()))?;
    y += row;
    for (label, color) in [
        ("robot: base and arm links", ROBOT_COLOR),
        ("material table MS", MS_COLOR),
        ("assembly table AS", AS_COLOR),
    ] {
        swatch(y, color.to_rgba(), false)?;
        area.draw(&Text::new(label, (x + 40, y), item.clone()))?;
        y += row;
    }
    swatch(y, WORKPIECE_COLOR.mix(0.55), true)?;
    area.draw(&Text::new(
        "workpieces where they end",
        (x + 40, y),
        item.clone(),
    ))?;
    y += row;
    swatch(y, WORKPIECE_COLOR.mix(0.6), false)?;
    area.draw(&Text::new(
        "workpieces before (if moved)",
        (x + 40, y),
        item.clone(),
    ))?;
    y += row;
    if data.granite.len() >= 3 {
        swatch(y, GRANITE_FILL.to_rgba(), true)?;
        swatch(y, GRANITE_EDGE.to_rgba(), false)?;
        area.draw(&Text::new("granite surface", (x + 40, y), item.clone()))?;
        y += row;
    }

    y += row / 2;
    area.draw(&Text::new("Outlines at", (x, y), head.clone()))?;
    y += row;
    let n = picked.len();
    for (k, instant) in picked.iter().enumerate() {
        let alpha = if n == 1 {
            1.0
        } else {
            0.22 + 0.78 * k as f64 / (n - 1) as f64
        };
        let t = data.frames[instant.frame].t;
        swatch(y, ROBOT_COLOR.mix(alpha), false)?;
        // Events a second apart need the tenth.
        let mut label = if instant.label.is_empty() {
            format!("t = {}", time_label(t, span))
        } else {
            format!("t = {t:.1} s")
        };
        if k + 1 == n {
            label.push_str(" (end)");
        } else if !instant.label.is_empty() {
            label.push_str(&format!(" {}", instant.label));
        }
        area.draw(&Text::new(label, (x + 40, y), item.clone()))?;
        y += row;
    }
    area.draw(&Text::new("older instants fainter;", (x, y), item.clone()))?;
    y += row - 4;
    area.draw(&Text::new(
        "time written above the base",
        (x, y),
        item.clone(),
    ))?;
    y += row;

    y += row / 2;
    area.draw(&Text::new("Centre-of-mass paths", (x, y), head.clone()))?;
    y += row;
    for (label, color) in [
        ("robot base", ROBOT_COLOR),
        ("material table MS", MS_COLOR),
        ("assembly table AS", AS_COLOR),
    ] {
        area.draw(&PathElement::new(
            vec![(x, y), (x + 30, y)],
            color.stroke_width(2),
        ))?;
        area.draw(&Text::new(label, (x + 40, y), item.clone()))?;
        y += row;
    }
    area.draw(&DashedPathElement::new(
        vec![(x, y), (x + 30, y)],
        7,
        5,
        RS_SYSTEM_COLOR.stroke_width(1),
    ))?;
    area.draw(&Text::new("robot system RS", (x + 40, y), item.clone()))?;
    y += row;
    area.draw(&Circle::new((x + 15, y), 6, TEXT.stroke_width(2)))?;
    area.draw(&Text::new("start", (x + 40, y), item.clone()))?;
    area.draw(&Cross::new((x + 115, y), 6, TEXT.stroke_width(3)))?;
    area.draw(&Text::new("end", (x + 135, y), item.clone()))?;
    area.draw(&Circle::new((x + 195, y), 3, TEXT.filled()))?;
    area.draw(&Text::new("instants", (x + 205, y), item.clone()))?;
    Ok(())
}
