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
//!
//! The module is cut by concern: `data` reads and checks the CSV files, `style` holds the
//! font, the colours, the labels and the thinning of long series, `table` draws the table
//! plot and `rates` the rates plot.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use plotters::prelude::*;

mod data;
mod rates;
mod style;
mod table;
#[cfg(test)]
mod tests;

use data::Data;
use rates::{draw_rates, RATES_SIZE};
pub(crate) use style::register_font;
use table::{draw_table, TableLayout};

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
