//! The overhead PSD sensor: its optics (used by the plant to emulate it) and the
//! calibration that maps electrode voltages back to positions on the granite table (used
//! by the PSD acquisition).
//!
//! Optics: a lens at height `height` above the table, looking down along the axis through
//! `center`, images the table onto a square duo-lateral PSD of half side `half_size` at
//! focal distance `focal`, with a radial distortion `k1` and the detector turned by
//! `rotation`. A spot at detector coordinates `(sx, sy)` gives electrode voltages
//! `Vx1,2 = G/2 (1 -+ sx/half)`, `Vy1,2 = G/2 (1 -+ sy/half)` plus noise.
//!
//! The acquisition does not know the optics: it forms the intensity-free ratios
//! `u = (Vx2 - Vx1)/(Vx2 + Vx1)`, `v = ...` and maps them to F with a calibration fitted
//! against known positions (a cubic polynomial in `u, v` for each coordinate), as the
//! paper's facility calibrates the voltages against known bulb positions.

use glam::DVec2;
use serde::{Deserialize, Serialize};

use crate::geom::rotate;

fn default_height() -> f64 {
    3.0
}
fn default_focal() -> f64 {
    0.006
}
fn default_half() -> f64 {
    0.005
}
fn default_gain() -> f64 {
    5.0
}
fn default_noise() -> f64 {
    0.0005
}
fn default_k1() -> f64 {
    0.02
}
fn default_min_sum() -> f64 {
    0.5
}

/// The PSD's optics and electronics (plant side).
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PsdOptics {
    /// Point of the table on the optical axis, in F (m). Default: the granite's centre.
    #[serde(default)]
    pub center: Option<[f64; 2]>,
    /// Lens height above the table (m). Default 3.
    #[serde(default = "default_height")]
    pub height: f64,
    /// Focal distance (m). Default 0.006.
    #[serde(default = "default_focal")]
    pub focal: f64,
    /// Half side of the detector (m). Default 0.005.
    #[serde(default = "default_half")]
    pub half_size: f64,
    /// Sum of the electrode voltages for one bulb (V). Default 5.
    #[serde(default = "default_gain")]
    pub gain: f64,
    /// Noise per electrode, standard deviation (V). Default 0.0005.
    #[serde(default = "default_noise")]
    pub noise: f64,
    /// Radial distortion coefficient (relative at the detector edge). Default 0.02.
    #[serde(default = "default_k1")]
    pub k1: f64,
    /// Detector rotation about the optical axis (`rotation_deg`). Default 0.
    #[serde(
        rename = "rotation_deg",
        default,
        deserialize_with = "crate::model::deg",
        serialize_with = "ser_deg"
    )]
    pub rotation: f64,
    /// Smallest voltage sum of a seen spot (V); dimmer spots are lost. Default 0.5.
    #[serde(default = "default_min_sum")]
    pub min_sum: f64,
}

fn ser_deg<S: serde::Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(v.to_degrees())
}

impl Default for PsdOptics {
    fn default() -> Self {
        Self {
            center: None,
            height: default_height(),
            focal: default_focal(),
            half_size: default_half(),
            gain: default_gain(),
            noise: default_noise(),
            k1: default_k1(),
            rotation: 0.0,
            min_sum: default_min_sum(),
        }
    }
}

impl PsdOptics {
    /// Detector coordinates of a table point, or `None` outside the detector.
    pub fn detector(&self, center: DVec2, p: DVec2) -> Option<DVec2> {
        let s = rotate(-self.rotation, p - center) * (-self.focal / self.height);
        let r2 = s.length_squared() / (self.half_size * self.half_size);
        let s = s * (1.0 + self.k1 * r2);
        (s.x.abs() < self.half_size && s.y.abs() < self.half_size).then_some(s)
    }

    /// Noise-free electrode voltages `[x1, x2, y1, y2]` for a spot at detector
    /// coordinates `s`.
    pub fn volts(&self, s: DVec2) -> [f64; 4] {
        let g = self.gain / 2.0;
        let (u, v) = (s.x / self.half_size, s.y / self.half_size);
        [
            g * (1.0 - u) / 2.0,
            g * (1.0 + u) / 2.0,
            g * (1.0 - v) / 2.0,
            g * (1.0 + v) / 2.0,
        ]
    }

    /// The half width of the table area the detector sees (m), ignoring distortion.
    pub fn field_half_width(&self) -> f64 {
        self.half_size * self.height / self.focal
    }
}

/// Intensity-free detector ratios `(u, v)` from electrode voltages, or `None` if the
/// spot is too dim or a value is not finite.
pub fn ratios(v: &[f32; 4], min_sum: f64) -> Option<(f64, f64)> {
    let [x1, x2, y1, y2] = v.map(f64::from);
    if !(x1.is_finite() && x2.is_finite() && y1.is_finite() && y2.is_finite()) {
        return None;
    }
    let (sx, sy) = (x1 + x2, y1 + y2);
    if sx < min_sum / 2.0 || sy < min_sum / 2.0 {
        return None;
    }
    let (u, v) = ((x2 - x1) / sx, (y2 - y1) / sy);
    (u.abs() <= 1.2 && v.abs() <= 1.2).then_some((u, v))
}

/// Number of polynomial terms of the calibration (total degree 3).
pub const TERMS: usize = 10;

fn basis(u: f64, v: f64) -> [f64; TERMS] {
    [
        1.0,
        u,
        v,
        u * u,
        u * v,
        v * v,
        u * u * u,
        u * u * v,
        u * v * v,
        v * v * v,
    ]
}

/// The calibration from detector ratios to table positions.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Coefficients of x over `[1, u, v, u^2, uv, v^2, u^3, u^2 v, u v^2, v^3]`.
    pub cx: [f64; TERMS],
    /// Coefficients of y.
    pub cy: [f64; TERMS],
    /// Root-mean-square residual of the fit (m).
    pub rms: f64,
    /// Smallest voltage sum of a valid spot (V).
    pub min_sum: f64,
    /// Number of points fitted.
    pub points: usize,
}

/// Why a calibration cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// Fewer points than terms, or points that do not span the field.
    #[error("the calibration needs at least {TERMS} well-spread points (got {0} usable)")]
    TooFewPoints(usize),
}

impl Calibration {
    /// Fits the calibration by least squares to `(voltages, known position)` pairs.
    pub fn fit(points: &[([f32; 4], DVec2)], min_sum: f64) -> Result<Self, CalibrationError> {
        let rows: Vec<(f64, f64, DVec2)> = points
            .iter()
            .filter_map(|(v, p)| ratios(v, min_sum).map(|(u, w)| (u, w, *p)))
            .collect();
        if rows.len() < TERMS {
            return Err(CalibrationError::TooFewPoints(rows.len()));
        }
        let a =
            nalgebra::DMatrix::from_fn(rows.len(), TERMS, |i, j| basis(rows[i].0, rows[i].1)[j]);
        let bx = nalgebra::DVector::from_iterator(rows.len(), rows.iter().map(|r| r.2.x));
        let by = nalgebra::DVector::from_iterator(rows.len(), rows.iter().map(|r| r.2.y));
        let svd = a.clone().svd(true, true);
        let smax = svd.singular_values.max();
        if svd.singular_values.min() < 1e-9 * smax {
            return Err(CalibrationError::TooFewPoints(rows.len()));
        }
        let sx = svd
            .solve(&bx, 1e-12)
            .map_err(|_| CalibrationError::TooFewPoints(rows.len()))?;
        let sy = svd
            .solve(&by, 1e-12)
            .map_err(|_| CalibrationError::TooFewPoints(rows.len()))?;
        let mut cx = [0.0; TERMS];
        let mut cy = [0.0; TERMS];
        cx.copy_from_slice(sx.as_slice());
        cy.copy_from_slice(sy.as_slice());
        let rx = &a * &sx - &bx;
        let ry = &a * &sy - &by;
        let rms = ((rx.norm_squared() + ry.norm_squared()) / rows.len() as f64).sqrt();
        Ok(Self {
            cx,
            cy,
            rms,
            min_sum,
            points: rows.len(),
        })
    }

    /// The table position of a spot, or `None` if it is invalid.
    pub fn position(&self, volts: &[f32; 4]) -> Option<DVec2> {
        let (u, v) = ratios(volts, self.min_sum)?;
        let b = basis(u, v);
        let x: f64 = b.iter().zip(self.cx.iter()).map(|(a, c)| a * c).sum();
        let y: f64 = b.iter().zip(self.cy.iter()).map(|(a, c)| a * c).sum();
        (x.is_finite() && y.is_finite()).then_some(DVec2::new(x, y))
    }

    /// The position's sensitivity to the detector ratios (m per unit of u, v), used with
    /// the ratio noise to give each position a standard deviation.
    pub fn scale(&self) -> f64 {
        self.cx[1]
            .hypot(self.cx[2])
            .max(self.cy[1].hypot(self.cy[2]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fit_on_a_grid_inverts_the_optics_to_well_below_a_millimetre() {
        let optics = PsdOptics::default();
        let c = DVec2::new(1.8, 1.2);
        let mut pts = Vec::new();
        for i in 0..=12 {
            for j in 0..=8 {
                let p = DVec2::new(0.1 + 3.4 * i as f64 / 12.0, 0.1 + 2.2 * j as f64 / 8.0);
                if let Some(s) = optics.detector(c, p) {
                    pts.push((optics.volts(s).map(|x| x as f32), p));
                }
            }
        }
        assert!(
            pts.len() > 80,
            "the field covers the granite: {}",
            pts.len()
        );
        let cal = Calibration::fit(&pts, optics.min_sum).unwrap();
        // Off-grid points: f32 voltages and a cubic model of a distorted lens.
        let mut worst: f64 = 0.0;
        for k in 0..50 {
            let p = DVec2::new(0.3 + 0.06 * k as f64, 0.2 + 0.04 * k as f64);
            let s = optics.detector(c, p).unwrap();
            let q = cal.position(&optics.volts(s).map(|x| x as f32)).unwrap();
            worst = worst.max((q - p).length());
        }
        assert!(worst < 2e-4, "calibration error {worst} m");
    }

    #[test]
    fn dim_or_broken_spots_are_invalid() {
        assert!(ratios(&[0.0, 0.0, 0.0, 0.0], 0.5).is_none());
        assert!(ratios(&[f32::NAN, 1.0, 1.0, 1.0], 0.5).is_none());
        assert!(ratios(&[1.0, 1.0, 1.0, 1.0], 0.5).is_some());
    }

    #[test]
    fn too_few_points_is_an_error() {
        let r = Calibration::fit(&[([1.0, 1.0, 1.0, 1.0], DVec2::ZERO)], 0.5);
        assert!(matches!(r, Err(CalibrationError::TooFewPoints(1))));
    }
}
