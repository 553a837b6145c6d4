//! `float plot DIR`: the plots of a `float plan` or `float up` output folder.
//!
//! [`plot`] reads the CSV files of the folder and writes, next to them, as SVG and PNG:
//!
//! * `table.svg` / `table.png`: the granite table seen from above (equal scales, metres):
//!   the outlines of every body at the start, at each docking, pickup, release and join
//!   (from `plant_events.csv` in a run folder, from `events.csv` otherwise; at evenly
//!   spaced instants when there are none) and at the end, older instants fainter; the
//!   paths of the centres of mass of the robot base, the tables and the robot system,
//!   and the workpieces where they end, labelled by name;
//! * `rates.svg` / `rates.png`: stacked time series sharing the time axis: the rates of
//!   the robot system RS (vx, vy in m/s, omega in deg/s), those of the tables MS and AS
//!   on their own axes (mm/s, deg/s), and the eight nozzle thrusts (N, the range fitted
//!   to the data), with the primitives and the events marked.
//!
//! In a run folder of `float up` (one with `estimates.csv`, `actuation.csv` and
//! `plant_events.csv`) also the closed-loop plots:
//!
//! * `estimate.svg` / `estimate.png`: for RS, MS and AS (a column each) the estimate
//!   minus the truth (`systems.csv`) of x, y (mm), theta (deg) with the filter's ±3σ band
//!   (from the standard deviations in `estimates.csv`) and the share of the samples
//!   inside it, and of the rates vx, vy (mm/s), omega (deg/s) (no band: the file has no
//!   variance of the rates);
//! * `actuation.svg` / `actuation.png`: the holds as lanes of intervals (the
//!   supervisor's hold/resume lines of `events.csv`, and the dead-man's safe ticks, the
//!   joints held and the ticks without a fresh command of `actuation.csv`), each
//!   nozzle's valve on-time per tick (ms, from `nozzles.csv` and the valve-seconds of
//!   `actuation.csv`), and each capture's centering offset (mm and degrees, from
//!   `plant_events.csv`).
//!
//! Every time-series plot has the strip of the steps (primitives) and events of
//! `events.csv` above its panels and marks them across every panel. The titles name the
//! scenario (`summary.toml` of a run, or a `scenario.toml` in the folder; a plan's
//! record names none, so its folder's name) and the folder.
//!
//! Everything is drawn with `plotters`; the text uses an embedded DejaVu Sans font, so no
//! system font is needed.
//!
//! The module is cut by concern: `data` reads and checks the CSV files, `closed`
//! computes what the closed-loop plots show, `style` holds the font, the colours, the
//! labels and the thinning of long series, `timeline` the strip and marks of the steps
//! and events, and `table`, `rates`, `estimate`, `actuation` draw one plot each.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use plotters::prelude::*;

mod actuation;
mod closed;
mod data;
mod estimate;
mod rates;
mod style;
mod table;
#[cfg(test)]
mod tests;
mod timeline;

use actuation::{draw_actuation, ACTUATION_SIZE};
use data::Data;
use estimate::{draw_estimate, ESTIMATE_SIZE};
use rates::{draw_rates, RATES_SIZE};
pub(crate) use style::register_font;
use table::{draw_table, TableLayout};

/// The scenario's name of a folder: `scenario` of its `summary.toml` (a run), else
/// `name` of a `scenario.toml` in it; `None` when neither says (a plan's record).
pub fn scenario_name(dir: &Path) -> Option<String> {
    let key = |file: &str, key: &str| -> Option<String> {
        let text = std::fs::read_to_string(dir.join(file)).ok()?;
        let table: toml::Table = toml::from_str(&text).ok()?;
        let name = table.get(key)?.as_str()?.trim();
        (!name.is_empty()).then(|| name.to_string())
    };
    key("summary.toml", "scenario").or_else(|| key("scenario.toml", "name"))
}

/// What the titles call the folder `dir`: the scenario and the folder's name
/// (`l_assembly (run-3)`), the one of them known, or nothing.
fn folder_title(dir: &Path) -> String {
    let folder = dir
        .canonicalize()
        .ok()
        .and_then(|d| d.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_default();
    match scenario_name(dir) {
        Some(s) if folder.is_empty() || folder == s => s,
        Some(s) => format!("{s} ({folder})"),
        None => folder,
    }
}

/// Draws one plot as `NAME.svg` and `NAME.png` in `dir`: `draw(area, args..)` on each
/// backend, the paths pushed onto `written`.
macro_rules! svg_and_png {
    ($dir:expr, $name:expr, $size:expr, $written:expr, $draw:ident($($arg:expr),*)) => {{
        let svg = $dir.join(format!("{}.svg", $name));
        $draw(SVGBackend::new(&svg, $size).into_drawing_area(), $($arg),*)
            .with_context(|| format!("cannot write {}", svg.display()))?;
        $written.push(svg);
        let png = $dir.join(format!("{}.png", $name));
        $draw(BitMapBackend::new(&png, $size).into_drawing_area(), $($arg),*)
            .with_context(|| format!("cannot write {}", png.display()))?;
        $written.push(png);
    }};
}
/// For the other plots of the crate (the campaign's).
pub(crate) use svg_and_png;

/// Draws the plots of a `float plan` or `float up` output folder.
///
/// Reads `bodies.csv`, `shapes.csv`, `systems.csv`, `nozzles.csv` and `events.csv` in
/// `dir` and writes `table.svg`, `table.png`, `rates.svg` and `rates.png` into `dir`;
/// when `dir` also has a run's `estimates.csv`, `actuation.csv` and `plant_events.csv`,
/// also `estimate.svg`, `estimate.png`, `actuation.svg` and `actuation.png`. Returns the
/// paths written. A missing file or a malformed row gives an error naming the file and
/// the line.
pub fn plot(dir: &Path) -> Result<Vec<PathBuf>> {
    if !dir.is_dir() {
        bail!("{}: not a folder", dir.display());
    }
    register_font()?;
    let data = Data::read(dir)?;
    let name = folder_title(dir);
    let title = |what: &str| {
        if name.is_empty() {
            let mut w = what.to_string();
            w[..1].make_ascii_uppercase();
            w
        } else {
            format!("{name}: {what}")
        }
    };
    let mut written = Vec::new();

    let table = TableLayout::new(&data);
    let t = title("granite table seen from above");
    svg_and_png!(
        dir,
        "table",
        table.size,
        written,
        draw_table(&data, &table, &t)
    );
    let t = title("rates and nozzle thrusts");
    svg_and_png!(dir, "rates", RATES_SIZE, written, draw_rates(&data, &t));
    if let Some(run) = &data.run {
        let t = title("estimate \u{2212} truth per system, with the filter's \u{b1}3\u{3c3}");
        svg_and_png!(
            dir,
            "estimate",
            ESTIMATE_SIZE,
            written,
            draw_estimate(&data, run, &t)
        );
        let t = title("holds, valve on-times and capture offsets");
        svg_and_png!(
            dir,
            "actuation",
            ACTUATION_SIZE,
            written,
            draw_actuation(&data, run, &t)
        );
    }
    Ok(written)
}
