//! The look shared by both plots: the embedded font, the colours, the text styles, the
//! tick and time labels, and the thinning of long series and paths.

use std::sync::OnceLock;

use anyhow::{anyhow, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// The font of every text, registered as `sans-serif` for the `ab_glyph` text renderer.
static FONT_BYTES: &[u8] = include_bytes!("../../../assets/DejaVuSans.ttf");
/// The family name the font is registered under.
const FONT: &str = "sans-serif";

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

pub(super) const ROBOT_COLOR: RGBColor = RGBColor(31, 97, 180);
pub(super) const MS_COLOR: RGBColor = RGBColor(30, 140, 60);
pub(super) const AS_COLOR: RGBColor = RGBColor(220, 110, 10);
pub(super) const WORKPIECE_COLOR: RGBColor = RGBColor(140, 60, 170);
pub(super) const RS_SYSTEM_COLOR: RGBColor = RGBColor(20, 20, 20);
pub(super) const GRANITE_FILL: RGBColor = RGBColor(236, 236, 232);
pub(super) const GRANITE_EDGE: RGBColor = RGBColor(110, 110, 110);
pub(super) const GRID: RGBColor = RGBColor(215, 215, 215);
pub(super) const TEXT: RGBColor = RGBColor(30, 30, 30);

/// Colours of the four nozzles of a thruster.
pub(super) const NOZZLE_COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
];

/// Colours of the systems RS, MS, AS in the rate panels.
pub(super) const SYSTEM_COLORS: [RGBColor; 3] = [ROBOT_COLOR, MS_COLOR, AS_COLOR];

/// The pastel colour of a primitive.
pub(super) fn primitive_color(primitive: &str) -> RGBColor {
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
pub(super) fn tick(v: &f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

/// A label for a time in seconds, with a precision suited to the run's length.
pub(super) fn time_label(t: f64, span: f64) -> String {
    if span >= 20.0 {
        format!("{t:.0} s")
    } else if span >= 2.0 {
        format!("{t:.1} s")
    } else {
        format!("{t:.2} s")
    }
}

pub(super) fn font(size: f64) -> TextStyle<'static> {
    (FONT, size).into_font().color(&TEXT)
}

pub(super) fn font_at(size: f64, h: HPos, v: VPos) -> TextStyle<'static> {
    font(size).pos(Pos::new(h, v))
}

// ------------------------------------------------------------------------ decimation

/// Keeps at most about `4 * buckets` points of a time series, keeping in each of
/// `buckets` time slices its first, lowest, highest and last point, so that spikes and
/// steps survive.
pub(super) fn decimate(points: &[(f64, f64)], buckets: usize) -> Vec<(f64, f64)> {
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
pub(super) fn thin_path(points: &[(f64, f64)], eps: f64) -> Vec<(f64, f64)> {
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

#[cfg(test)]
mod tests {
    use super::*;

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
