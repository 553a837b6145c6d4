//! `float plot DIR`: the plots of a `float plan` (or `float up`) output folder.
//!
//! [`plot`] reads the CSV files of the folder and writes, next to them, as SVG and PNG:
//!
//! * `table.svg` / `table.png`: the granite table seen from above (equal scales, metres):
//!   the outlines of every body at a few instants (older instants fainter), the paths of
//!   the centres of mass of the robot base, the tables and the robot system, and the
//!   workpieces where they end, labelled by name;
//! * `rates.svg` / `rates.png`: stacked time series sharing the time axis: the rates of
//!   the systems RS, MS, AS (vx, vy in m/s, omega in deg/s) and the eight nozzle thrusts
//!   (N), with the primitives and the impulsive events marked.
//!
//! Everything is drawn with `plotters`; the text uses an embedded DejaVu Sans font, so no
//! system font is needed.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{anyhow, bail, Context, Result};
use float_shared::records::{
    TableError, BODIES, EVENTS, NOZZLES, SHAPES, SYSTEMS as SYSTEMS_TABLE,
};
use plotters::coord::cartesian::Cartesian2d;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// The font of every text, registered as `sans-serif` for the `ab_glyph` text renderer.
static FONT_BYTES: &[u8] = include_bytes!("../../../assets/DejaVuSans.ttf");
/// The family name the font is registered under.
const FONT: &str = "sans-serif";

/// Draws the plots of a `float plan` (or `float up`) output folder.
///
/// Reads `bodies.csv`, `shapes.csv`, `systems.csv`, `nozzles.csv` and `events.csv` in
/// `dir` and writes `table.svg`, `table.png`, `rates.svg` and `rates.png` into `dir`.
/// Returns the paths written. A missing file or a malformed row gives an error naming
/// the file and the line.
pub fn plot(dir: &Path) -> Result<Vec<PathBuf>> {
    if !dir.is_dir() {
        bail!("{}: not a folder", dir.display());
    }
    register_font()?;
    let data = Data::read(dir)?;
    let name = dir
        .canonicalize()
        .ok()
        .and_then(|d| d.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_default();

    let mut written = Vec::new();

    let table = TableLayout::new(&data);
    let title = if name.is_empty() {
        "Granite table seen from above".to_string()
    } else {
        format!("{name}: granite table seen from above")
    };
    let svg = dir.join("table.svg");
    draw_table(
        SVGBackend::new(&svg, table.size).into_drawing_area(),
        &data,
        &table,
        &title,
    )
    .with_context(|| format!("cannot write {}", svg.display()))?;
    written.push(svg);
    let png = dir.join("table.png");
    draw_table(
        BitMapBackend::new(&png, table.size).into_drawing_area(),
        &data,
        &table,
        &title,
    )
    .with_context(|| format!("cannot write {}", png.display()))?;
    written.push(png);

    let title = if name.is_empty() {
        "Rates and nozzle thrusts".to_string()
    } else {
        format!("{name}: rates and nozzle thrusts")
    };
    let svg = dir.join("rates.svg");
    draw_rates(
        SVGBackend::new(&svg, RATES_SIZE).into_drawing_area(),
        &data,
        &title,
    )
    .with_context(|| format!("cannot write {}", svg.display()))?;
    written.push(svg);
    let png = dir.join("rates.png");
    draw_rates(
        BitMapBackend::new(&png, RATES_SIZE).into_drawing_area(),
        &data,
        &title,
    )
    .with_context(|| format!("cannot write {}", png.display()))?;
    written.push(png);

    Ok(written)
}

/// Registers the embedded font once per process (every plot of the crate uses it).
pub(crate) fn register_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(anyhow!("the embedded font DejaVuSans.ttf cannot be read"))
    }
}

// ------------------------------------------------------------------------ reading

/// An error on row `line` of `table`'s file in `dir`.
fn row_error(dir: &Path, file: &str, line: u64, msg: impl std::fmt::Display) -> TableError {
    TableError::Row {
        path: dir.join(file),
        line,
        msg: msg.to_string(),
    }
}

/// Checks that every value is finite.
fn finite(dir: &Path, file: &str, line: u64, values: &[(&str, f64)]) -> Result<(), TableError> {
    match values.iter().find(|(_, v)| !v.is_finite()) {
        Some((col, v)) => Err(row_error(
            dir,
            file,
            line,
            format!("column `{col}`: `{v}` is not a finite number"),
        )),
        None => Ok(()),
    }
}

/// A planar pose: centre of mass and orientation in F.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Pose {
    x: f64,
    y: f64,
    theta: f64,
}

impl Pose {
    /// The vertices of `outline` (body frame, relative to the centre of mass) in F.
    fn place(&self, outline: &[(f64, f64)]) -> Vec<(f64, f64)> {
        let (s, c) = self.theta.sin_cos();
        outline
            .iter()
            .map(|&(x, y)| (self.x + c * x - s * y, self.y + s * x + c * y))
            .collect()
    }
}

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

/// One output time of `bodies.csv`: the pose of each body (indexed as `Data::bodies`).
struct Frame {
    t: f64,
    poses: Vec<Option<Pose>>,
}

/// One row of `systems.csv` (what the plots use of it).
#[derive(Clone, Copy)]
struct SystemRow {
    t: f64,
    x: f64,
    y: f64,
    vx: f64,
    vy: f64,
    omega: f64,
}

/// One row of `events.csv` (what the plots use of it).
struct Event {
    t: f64,
    step: u64,
    primitive: String,
    event: String,
}

/// A step of the plan: a primitive between its `start` and `end` events.
struct Span {
    t0: f64,
    t1: f64,
    primitive: String,
}

/// The content of an output folder.
struct Data {
    /// Body names, in order of first appearance in `bodies.csv`.
    bodies: Vec<String>,
    frames: Vec<Frame>,
    /// Outline of each body (indexed as `bodies`), empty when `shapes.csv` has none.
    outlines: Vec<Vec<(f64, f64)>>,
    /// The granite corners in F, if `shapes.csv` gives them.
    granite: Vec<(f64, f64)>,
    /// `RS`, `MS`, `AS` rows of `systems.csv`.
    systems: [Vec<SystemRow>; 3],
    /// Rows of `nozzles.csv`: time and the eight thrusts.
    nozzles: Vec<(f64, [f64; 8])>,
    events: Vec<Event>,
}

/// The systems of `systems.csv`, in the order of `Data::systems`.
const SYSTEMS: [&str; 3] = ["RS", "MS", "AS"];

impl Data {
    fn read(dir: &Path) -> Result<Data> {
        let (bodies, frames) = read_bodies(dir)?;
        let (shapes, granite) = read_shapes(dir)?;
        let outlines = bodies
            .iter()
            .map(|b| shapes.get(b).cloned().unwrap_or_default())
            .collect();
        Ok(Data {
            bodies,
            frames,
            outlines,
            granite,
            systems: read_systems(dir)?,
            nozzles: read_nozzles(dir)?,
            events: read_events(dir)?,
        })
    }

    fn body(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b == name)
    }

    /// The time span of the run.
    fn time_range(&self) -> (f64, f64) {
        let times = self
            .frames
            .iter()
            .map(|f| f.t)
            .chain(self.systems.iter().flatten().map(|r| r.t))
            .chain(self.nozzles.iter().map(|r| r.0))
            .chain(self.events.iter().map(|e| e.t));
        let (lo, hi) = times.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), t| {
            (lo.min(t), hi.max(t))
        });
        if lo > hi {
            (0.0, 1.0)
        } else if hi - lo < 1e-9 {
            (lo, lo + 1.0)
        } else {
            (lo, hi)
        }
    }

    /// The primitives, from the `start` and `end` rows of `events.csv`.
    fn spans(&self) -> Vec<Span> {
        let (_, t_last) = self.time_range();
        let mut spans = Vec::new();
        for (i, e) in self.events.iter().enumerate() {
            if e.event != "start" {
                continue;
            }
            let t1 = self.events[i + 1..]
                .iter()
                .find(|f| f.step == e.step && (f.event == "end" || f.event == "start"))
                .filter(|f| f.event == "end")
                .map_or(t_last, |f| f.t);
            spans.push(Span {
                t0: e.t,
                t1: t1.max(e.t),
                primitive: e.primitive.clone(),
            });
        }
        spans
    }
}

fn read_bodies(dir: &Path) -> Result<(Vec<String>, Vec<Frame>)> {
    let mut names: Vec<String> = Vec::new();
    let mut index: HashMap<String, usize> = HashMap::new();
    let mut frames: Vec<Frame> = Vec::new();
    let file = BODIES.file;
    BODIES.for_each(dir, |r, line| {
        finite(
            dir,
            file,
            line,
            &[("t", r.t), ("x", r.x), ("y", r.y), ("theta", r.theta)],
        )?;
        if r.name.is_empty() {
            return Err(row_error(dir, file, line, "empty body name"));
        }
        let pose = Pose {
            x: r.x,
            y: r.y,
            theta: r.theta,
        };
        let i = match index.get(&r.name) {
            Some(&i) => i,
            None => {
                index.insert(r.name.clone(), names.len());
                names.push(r.name.clone());
                names.len() - 1
            }
        };
        match frames.last_mut() {
            // Rows at the time of the last frame refine it: a later group wins.
            Some(f) if f.t == r.t => {}
            Some(f) if r.t < f.t => {
                let msg = format!("time {} is earlier than the previous row's {}", r.t, f.t);
                return Err(row_error(dir, file, line, msg));
            }
            _ => frames.push(Frame {
                t: r.t,
                poses: Vec::new(),
            }),
        }
        let frame = frames.last_mut().expect("a frame was just pushed");
        if frame.poses.len() <= i {
            frame.poses.resize(i + 1, None);
        }
        frame.poses[i] = Some(pose);
        Ok(())
    })?;
    if frames.is_empty() {
        bail!("{}: no data rows", BODIES.path(dir).display());
    }
    for f in &mut frames {
        f.poses.resize(names.len(), None);
    }
    Ok((names, frames))
}

/// The outlines by body, and the granite corners.
type Shapes = (HashMap<String, Vec<(f64, f64)>>, Vec<(f64, f64)>);

fn read_shapes(dir: &Path) -> Result<Shapes> {
    let mut vertices: HashMap<String, Vec<(usize, f64, f64)>> = HashMap::new();
    SHAPES.for_each(dir, |r, line| {
        finite(dir, SHAPES.file, line, &[("x", r.x), ("y", r.y)])?;
        if r.body.is_empty() {
            return Err(row_error(dir, SHAPES.file, line, "empty body name"));
        }
        vertices
            .entry(r.body)
            .or_default()
            .push((r.vertex, r.x, r.y));
        Ok(())
    })?;
    let mut outlines: HashMap<String, Vec<(f64, f64)>> = vertices
        .into_iter()
        .map(|(body, mut v)| {
            v.sort_by_key(|&(i, _, _)| i);
            (body, v.into_iter().map(|(_, x, y)| (x, y)).collect())
        })
        .collect();
    let granite = outlines.remove("granite").unwrap_or_default();
    Ok((outlines, granite))
}

fn read_systems(dir: &Path) -> Result<[Vec<SystemRow>; 3]> {
    let mut systems: [Vec<SystemRow>; 3] = Default::default();
    let file = SYSTEMS_TABLE.file;
    SYSTEMS_TABLE.for_each(dir, |r, line| {
        let Some(i) = SYSTEMS.iter().position(|s| *s == r.name) else {
            let msg = format!("unknown system `{}`, expected RS, MS or AS", r.name);
            return Err(row_error(dir, file, line, msg));
        };
        let v = [
            ("t", r.t),
            ("x", r.x),
            ("y", r.y),
            ("vx", r.vx),
            ("vy", r.vy),
            ("omega", r.omega),
        ];
        finite(dir, file, line, &v)?;
        systems[i].push(SystemRow {
            t: r.t,
            x: r.x,
            y: r.y,
            vx: r.vx,
            vy: r.vy,
            omega: r.omega,
        });
        Ok(())
    })?;
    Ok(systems)
}

fn read_nozzles(dir: &Path) -> Result<Vec<(f64, [f64; 8])>> {
    let mut rows = Vec::new();
    if !NOZZLES.path(dir).exists() {
        // A run folder of a rig that records no nozzle thrusts.
        return Ok(rows);
    }
    NOZZLES.for_each(dir, |r, line| {
        finite(dir, NOZZLES.file, line, &[("t", r.t)])?;
        let v: Vec<(&str, f64)> = NOZZLES.header[1..].iter().copied().zip(r.n).collect();
        finite(dir, NOZZLES.file, line, &v)?;
        rows.push((r.t, r.n));
        Ok(())
    })?;
    Ok(rows)
}

fn read_events(dir: &Path) -> Result<Vec<Event>> {
    let mut events = Vec::new();
    EVENTS.for_each(dir, |r, line| {
        finite(dir, EVENTS.file, line, &[("t", r.t)])?;
        if r.event.is_empty() {
            return Err(row_error(dir, EVENTS.file, line, "column `event` is empty"));
        }
        let rates: Vec<(&str, f64)> = EVENTS.header[5..]
            .iter()
            .copied()
            .zip(r.rates.iter().flatten().copied())
            .collect();
        finite(dir, EVENTS.file, line, &rates)?;
        events.push(Event {
            t: r.t,
            step: r.step as u64,
            primitive: r.primitive,
            event: r.event,
        });
        Ok(())
    })?;
    Ok(events)
}

// ------------------------------------------------------------------------ style

const ROBOT_COLOR: RGBColor = RGBColor(31, 97, 180);
const MS_COLOR: RGBColor = RGBColor(30, 140, 60);
const AS_COLOR: RGBColor = RGBColor(220, 110, 10);
const WORKPIECE_COLOR: RGBColor = RGBColor(140, 60, 170);
const RS_SYSTEM_COLOR: RGBColor = RGBColor(20, 20, 20);
const GRANITE_FILL: RGBColor = RGBColor(236, 236, 232);
const GRANITE_EDGE: RGBColor = RGBColor(110, 110, 110);
const GRID: RGBColor = RGBColor(215, 215, 215);
const TEXT: RGBColor = RGBColor(30, 30, 30);

/// Colours of the four nozzles of a thruster.
const NOZZLE_COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
];

/// Colours of the systems RS, MS, AS in the rate panels.
const SYSTEM_COLORS: [RGBColor; 3] = [ROBOT_COLOR, MS_COLOR, AS_COLOR];

/// The pastel colour of a primitive.
fn primitive_color(primitive: &str) -> RGBColor {
    match primitive {
        "S" => RGBColor(174, 199, 232),
        "P" => RGBColor(255, 187, 120),
        "D" => RGBColor(152, 223, 138),
        "K" => RGBColor(255, 152, 150),
        "R" => RGBColor(197, 176, 213),
        "PDK" => RGBColor(247, 182, 210),
        "PDR" => RGBColor(219, 219, 141),
        "wait" => RGBColor(210, 210, 210),
        _ => RGBColor(225, 225, 225),
    }
}

/// An axis tick label: the shortest decimal form (to micro units), no `-0`.
fn tick(v: &f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

fn font(size: f64) -> TextStyle<'static> {
    (FONT, size).into_font().color(&TEXT)
}

fn font_at(size: f64, h: HPos, v: VPos) -> TextStyle<'static> {
    font(size).pos(Pos::new(h, v))
}

// ------------------------------------------------------------------------ decimation

/// Keeps at most about `4 * buckets` points of a time series, keeping in each of
/// `buckets` time slices its first, lowest, highest and last point, so that spikes and
/// steps survive.
fn decimate(points: &[(f64, f64)], buckets: usize) -> Vec<(f64, f64)> {
    if points.len() <= 4 * buckets || points.len() < 2 {
        return points.to_vec();
    }
    let t0 = points[0].0;
    let span = (points[points.len() - 1].0 - t0).max(1e-12);
    let mut out = Vec::with_capacity(4 * buckets + 4);
    let mut start = 0;
    while start < points.len() {
        let bucket = ((points[start].0 - t0) / span * buckets as f64) as usize;
        let mut end = start + 1;
        while end < points.len()
            && ((points[end].0 - t0) / span * buckets as f64) as usize == bucket
        {
            end += 1;
        }
        let slice = &points[start..end];
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in slice.iter().enumerate() {
            if p.1 < slice[lo].1 {
                lo = i;
            }
            if p.1 > slice[hi].1 {
                hi = i;
            }
        }
        let mut keep = [0, lo.min(hi), lo.max(hi), slice.len() - 1];
        keep.sort_unstable();
        let mut last = usize::MAX;
        for k in keep {
            if k != last {
                out.push(slice[k]);
                last = k;
            }
        }
        start = end;
    }
    out
}

/// Drops the points of a path closer than `eps` to the last kept one (keeps the ends).
fn thin_path(points: &[(f64, f64)], eps: f64) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(points.len().min(4096));
    for (i, &p) in points.iter().enumerate() {
        let far = out
            .last()
            .is_none_or(|q| (p.0 - q.0).hypot(p.1 - q.1) >= eps);
        if far || i + 1 == points.len() {
            out.push(p);
        }
    }
    out
}

// ------------------------------------------------------------------------ table plot

/// Pixel layout of the table plot.
const TABLE_WIDTH: u32 = 1600;
const TABLE_LEGEND_WIDTH: u32 = 330;
const TABLE_MARGIN: u32 = 20;
const TABLE_X_LABELS: u32 = 50;
const TABLE_Y_LABELS: u32 = 70;
/// Estimated height of the title strip (the exact one is measured when drawing).
const TITLE_HEIGHT: u32 = 44;
/// How many instants the table plot shows.
const INSTANTS: usize = 6;

/// The size and data bounds of the table plot.
struct TableLayout {
    size: (u32, u32),
    /// Bounds of the granite and of everything drawn, in F: x0, x1, y0, y1.
    bounds: (f64, f64, f64, f64),
}

impl TableLayout {
    fn new(data: &Data) -> TableLayout {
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

/// Indices of `INSTANTS` frames spread evenly in time, the first and the last included.
fn instants(frames: &[Frame]) -> Vec<usize> {
    let (t0, t1) = (frames[0].t, frames[frames.len() - 1].t);
    let mut picked: Vec<usize> = (0..INSTANTS)
        .map(|k| {
            let t = t0 + (t1 - t0) * k as f64 / (INSTANTS - 1) as f64;
            // The last frame at or before t (the last group of an impulsive time).
            frames.partition_point(|f| f.t <= t).saturating_sub(1)
        })
        .collect();
    *picked.last_mut().expect("INSTANTS > 0") = frames.len() - 1;
    picked.dedup();
    picked
}

/// A label for a time in seconds, with a precision suited to the run's length.
fn time_label(t: f64, span: f64) -> String {
    if span >= 20.0 {
        format!("{t:.0} s")
    } else if span >= 2.0 {
        format!("{t:.1} s")
    } else {
        format!("{t:.2} s")
    }
}

fn draw_table<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    data: &Data,
    layout: &TableLayout,
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let area = root.margin(8, 0, 0, 0).titled(title, font(26.0))?;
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
    let picked = instants(&data.frames);
    let (t_first, t_last) = (data.frames[0].t, data.frames[data.frames.len() - 1].t);
    let base = data.body("base");
    let mut time_labels = Vec::new();
    for (k, &fi) in picked.iter().enumerate() {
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
        chart.draw_series(picked.iter().filter_map(|&fi| {
            data.frames[fi].poses[b].map(|p| Circle::new((p.x, p.y), 3, color.filled()))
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

fn draw_table_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    data: &Data,
    picked: &[usize],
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
    for (k, &fi) in picked.iter().enumerate() {
        let alpha = if n == 1 {
            1.0
        } else {
            0.22 + 0.78 * k as f64 / (n - 1) as f64
        };
        let t = data.frames[fi].t;
        swatch(y, ROBOT_COLOR.mix(alpha), false)?;
        let mut label = format!("t = {}", time_label(t, span));
        if k + 1 == n {
            label.push_str(" (end)");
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

// ------------------------------------------------------------------------ rates plot

const RATES_SIZE: (u32, u32) = (1600, 1500);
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

fn draw_rates<DB: DrawingBackend>(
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

// ------------------------------------------------------------------------ tests

#[cfg(test)]
mod tests {
    use super::*;
    use std::fmt::Write as _;

    /// A fresh, empty folder under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> TempDir {
            static COUNT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
            let n = COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let dir =
                std::env::temp_dir().join(format!("float-plot-{tag}-{}-{n}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            TempDir(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    /// Writes a small synthetic output folder: a robot with one link drifting to a
    /// material table, picking a workpiece and carrying it to an assembly table.
    fn write_fixture(dir: &Path) {
        let mut bodies = String::from("t,body,mass,inertia,x,y,theta,vx,vy,omega\n");
        let mut systems = String::from("t,system,mass,inertia,x,y,theta,vx,vy,omega\n");
        let mut nozzles = String::from("t,n1,n2,n3,n4,n5,n6,n7,n8\n");
        let n = 400;
        let duration = 40.0;
        for k in 0..=n {
            let t = duration * k as f64 / n as f64;
            let s = t / duration;
            let (bx, by, bth) = (0.5 + 2.0 * s, 0.5 + 0.8 * s, 0.3 * s);
            let (mx, my, mth) = (1.2 - 0.1 * s, 1.5 + 0.05 * s, 0.2 * s);
            let (ax, ay, ath) = (2.8, 1.2 + 0.1 * s, -0.1 * s);
            let (lx, ly) = (bx + 0.2 * bth.cos(), by + 0.2 * bth.sin());
            let (wx, wy, wth) = if t < 20.0 {
                (mx, my, mth)
            } else {
                (ax - 0.1, ay, ath)
            };
            for (name, x, y, th) in [
                ("base", bx, by, bth),
                ("A1", lx, ly, bth + 0.5),
                ("MS", mx, my, mth),
                ("AS", ax, ay, ath),
                ("W1", wx, wy, wth),
            ] {
                writeln!(bodies, "{t},{name},1,0.1,{x},{y},{th},0.05,0.02,0.01").unwrap();
            }
            for (name, x, y, v) in [
                ("RS", bx + 0.05, by, 0.05),
                ("MS", mx, my, -0.0025),
                ("AS", ax, ay, 0.0025),
            ] {
                writeln!(systems, "{t},{name},20,0.6,{x},{y},0,{v},{},{}", v / 2.0, v).unwrap();
            }
            let on = if (t as usize / 3) & 1 == 0 { 1.0 } else { 0.0 };
            writeln!(nozzles, "{t},{on},0,{},0,0,{on},0,0.5", 1.0 - on).unwrap();
        }
        let shapes = "body,vertex,x,y\n\
            granite,0,0,0\ngranite,1,3.6,0\ngranite,2,3.6,2.4\ngranite,3,0,2.4\n\
            base,0,-0.24,-0.22\nbase,1,0.24,-0.22\nbase,2,0.24,0.22\nbase,3,-0.24,0.22\n\
            A1,0,-0.12,-0.02\nA1,1,0.12,-0.02\nA1,2,0.12,0.02\nA1,3,-0.12,0.02\n\
            MS,0,-0.3,-0.2\nMS,1,0.3,-0.2\nMS,2,0.3,0.2\nMS,3,-0.3,0.2\n\
            AS,0,-0.25,-0.25\nAS,1,0.25,-0.25\nAS,2,0.25,0.25\nAS,3,-0.25,0.25\n\
            W1,0,-0.06,-0.015\nW1,1,0.06,-0.015\nW1,2,0.06,0.015\nW1,3,-0.06,0.015\n";
        let z = "0,0,0,0,0,0,0,0,0";
        let events = format!(
            "t,step,primitive,event,node,rs_vx,rs_vy,rs_omega,ms_vx,ms_vy,ms_omega,as_vx,as_vy,as_omega\n\
             0,0,S,start,,{z}\n4,0,S,end,,{z}\n\
             4,1,PDK,start,,{z}\n18,1,PDK,dock-,1,{z}\n18,1,PDK,dock+,1,{z}\n\
             20,1,PDK,pickup+,1,{z}\n22,1,PDK,end,,{z}\n\
             22,2,PDR,start,,{z}\n36,2,PDR,release+,2,{z}\n38,2,PDR,end,,{z}\n\
             38,3,wait,start,,{z}\n40,3,wait,end,,{z}\n"
        );
        std::fs::write(dir.join("bodies.csv"), bodies).unwrap();
        std::fs::write(dir.join("systems.csv"), systems).unwrap();
        std::fs::write(dir.join("nozzles.csv"), nozzles).unwrap();
        std::fs::write(dir.join("shapes.csv"), shapes).unwrap();
        std::fs::write(dir.join("events.csv"), events).unwrap();
    }

    #[test]
    fn plot_writes_the_four_files() {
        let dir = TempDir::new("ok");
        write_fixture(&dir.0);
        let written = plot(&dir.0).unwrap();
        assert_eq!(written.len(), 4);
        for name in ["table.svg", "table.png", "rates.svg", "rates.png"] {
            let path = dir.0.join(name);
            assert!(written.contains(&path), "{name} not reported");
            let bytes = std::fs::read(&path).unwrap();
            assert!(bytes.len() > 1000, "{name} is nearly empty");
            if name.ends_with(".svg") {
                assert!(String::from_utf8_lossy(&bytes).contains("<svg"), "{name}");
            } else {
                assert_eq!(&bytes[1..4], b"PNG", "{name}");
            }
        }
    }

    /// Development aid: `FLOAT_PLOT_DIR=folder cargo test -p float-processes plot_folder
    /// -- --ignored` plots that folder, writing the synthetic fixture first when it has
    /// no `bodies.csv`.
    #[test]
    #[ignore]
    fn plot_folder() {
        let dir = PathBuf::from(std::env::var("FLOAT_PLOT_DIR").expect("set FLOAT_PLOT_DIR"));
        std::fs::create_dir_all(&dir).unwrap();
        if !dir.join("bodies.csv").exists() {
            write_fixture(&dir);
        }
        let start = std::time::Instant::now();
        let written = plot(&dir).unwrap();
        eprintln!("plotted {written:?} in {:?}", start.elapsed());
    }

    #[test]
    fn missing_events_is_an_error_naming_the_file() {
        let dir = TempDir::new("missing");
        write_fixture(&dir.0);
        std::fs::remove_file(dir.0.join("events.csv")).unwrap();
        let err = format!("{:#}", plot(&dir.0).unwrap_err());
        assert!(err.contains("events.csv"), "{err}");
    }

    #[test]
    fn malformed_row_is_an_error_naming_the_file_and_line() {
        let dir = TempDir::new("bad");
        write_fixture(&dir.0);
        let path = dir.0.join("bodies.csv");
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("40.1,base,1,0.1,oops,0,0,0,0,0\n");
        let line = text.lines().count();
        std::fs::write(&path, text).unwrap();
        let err = format!("{:#}", plot(&dir.0).unwrap_err());
        assert!(err.contains("bodies.csv"), "{err}");
        assert!(err.contains(&format!("line {line}")), "{err}");
        assert!(err.contains("`x`"), "{err}");

        write_fixture(&dir.0);
        std::fs::write(
            dir.0.join("nozzles.csv"),
            "t,n1,n2,n3,n4,n5,n6,n7,n8\n0,1,2\n",
        )
        .unwrap();
        let err = format!("{:#}", plot(&dir.0).unwrap_err());
        assert!(err.contains("nozzles.csv: line 2"), "{err}");
    }

    #[test]
    fn later_group_wins_at_an_impulsive_time() {
        let dir = TempDir::new("groups");
        std::fs::write(
            dir.0.join("bodies.csv"),
            "t,body,mass,inertia,x,y,theta,vx,vy,omega\n\
             0,base,1,1,0,0,0,0,0,0\n1,base,1,1,1,0,0,0,0,0\n1,base,1,1,2,0,0,0,0,0\n",
        )
        .unwrap();
        let (names, frames) = read_bodies(&dir.0).unwrap();
        assert_eq!(names, ["base"]);
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[1].poses[0].unwrap().x, 2.0);
    }

    #[test]
    fn decimation_keeps_extremes() {
        let pts: Vec<(f64, f64)> = (0..100_000)
            .map(|i| (i as f64, if i == 54_321 { 9.0 } else { 0.0 }))
            .collect();
        let d = decimate(&pts, 1000);
        assert!(d.len() <= 4000);
        assert!(d.contains(&(54_321.0, 9.0)));
        assert_eq!(d.first(), pts.first());
        assert_eq!(d.last(), pts.last());
    }
}
