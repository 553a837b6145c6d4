//! The PSD acquisition: raw electrode voltages ([`PsdFrame`]) to bulb positions on the
//! granite table ([`Bulbs`]), through the calibration.
//!
//! For each bulb the frame marks as seen, the four voltages give the intensity-free
//! ratios and the calibration a position in F ([`Calibration::position`]). Each position
//! gets a standard deviation: by default the electrode noise propagated through the ratios
//! and the calibration's local Jacobian (plus the calibration's own residual), or a fixed
//! figure. A value that is not finite, a spot whose ratios are out of range, or a position
//! off the granite is rejected and counted, never passed on; a bulb not seen, or too dim,
//! is lost and counted. The output carries the frame's stamp.
//!
//! Pure library: no IPC; the PSD process owns one [`Acquisition`] and publishes what
//! [`Acquisition::convert`] returns.

use float_shared::model::Granite;
use float_shared::psd::{Calibration, TERMS};
use float_shared::rig::RigConfig;
use float_shared::wire::{Bulbs, PsdFrame, MAX_BULBS};
use glam::DVec2;

/// How the acquisition gives each position its standard deviation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sigma {
    /// From the noise of each electrode (V, standard deviation), propagated through the
    /// ratios and the calibration's Jacobian at the spot.
    Electrode(f64),
    /// A fixed figure (m).
    Fixed(f64),
}

/// Acquisition parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct AcquisitionConfig {
    /// How positions get their standard deviation.
    pub sigma: Sigma,
    /// Positions outside this box of F (lower-left, upper-right, m) are rejected.
    /// `None`: no check.
    pub bounds: Option<(DVec2, DVec2)>,
    /// Number of bulbs expected (the rest of the frame is ignored). Default 6.
    pub bulbs: usize,
}

impl Default for AcquisitionConfig {
    fn default() -> Self {
        Self {
            sigma: Sigma::Electrode(0.0005),
            bounds: None,
            bulbs: MAX_BULBS,
        }
    }
}

/// Margin around the granite within which a bulb position is accepted (m).
pub const BOUNDS_MARGIN: f64 = 0.1;

impl AcquisitionConfig {
    /// The rig's figures: electrode noise of its PSD, positions on its granite (with
    /// [`BOUNDS_MARGIN`]).
    pub fn from_rig(rig: &RigConfig, granite: &Granite) -> Self {
        let m = DVec2::splat(BOUNDS_MARGIN);
        Self {
            sigma: Sigma::Electrode(rig.hardware.psd_noise),
            bounds: Some((granite.min - m, granite.max + m)),
            bulbs: MAX_BULBS,
        }
    }
}

/// Counters for the process's health.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AcqCounters {
    /// Frames converted.
    pub frames: u64,
    /// Bulb readings rejected: non-finite, ratios out of range, off the granite.
    pub rejected: u64,
    /// Bulb readings lost: not seen, or too dim.
    pub lost: u64,
    /// Ticks missing in the frame sequence.
    pub gaps: u64,
    /// Frames out of order or repeated (tick not after the previous one).
    pub out_of_order: u64,
    /// Rejected readings per bulb.
    pub rejected_per_bulb: [u64; MAX_BULBS],
    /// Lost readings per bulb.
    pub lost_per_bulb: [u64; MAX_BULBS],
}

/// The PSD acquisition.
#[derive(Debug, Clone)]
pub struct Acquisition {
    /// The calibration in use.
    pub calibration: Calibration,
    /// The parameters.
    pub config: AcquisitionConfig,
    counters: AcqCounters,
    last_tick: Option<u64>,
}

/// Why one reading gives no position.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reading {
    /// Not seen, or too dim: lost.
    Lost,
    /// Broken: rejected.
    Rejected,
}

fn dbasis(u: f64, v: f64) -> ([f64; TERMS], [f64; TERMS]) {
    (
        [
            0.0,
            1.0,
            0.0,
            2.0 * u,
            v,
            0.0,
            3.0 * u * u,
            2.0 * u * v,
            v * v,
            0.0,
        ],
        [
            0.0,
            0.0,
            1.0,
            0.0,
            u,
            2.0 * v,
            0.0,
            u * u,
            2.0 * u * v,
            3.0 * v * v,
        ],
    )
}

fn dot(a: &[f64; TERMS], b: &[f64; TERMS]) -> f64 {
    a.iter().zip(b.iter()).map(|(x, y)| x * y).sum()
}

impl Acquisition {
    /// An acquisition with a calibration and parameters.
    pub fn new(calibration: Calibration, config: AcquisitionConfig) -> Self {
        Self {
            calibration,
            config,
            counters: AcqCounters::default(),
            last_tick: None,
        }
    }

    /// The counters so far.
    pub fn counters(&self) -> &AcqCounters {
        &self.counters
    }

    /// One bulb's position and standard deviation from its voltages.
    pub fn reading(&self, volts: &[f32; 4]) -> Result<(DVec2, f64), Reading> {
        if volts.iter().any(|v| !v.is_finite()) {
            return Err(Reading::Rejected);
        }
        let [x1, x2, y1, y2] = volts.map(f64::from);
        let (sx, sy) = (x1 + x2, y1 + y2);
        let min = self.calibration.min_sum / 2.0;
        if sx < min || sy < min {
            return Err(Reading::Lost);
        }
        let (u, v) = ((x2 - x1) / sx, (y2 - y1) / sy);
        if u.abs() > 1.2 || v.abs() > 1.2 {
            return Err(Reading::Rejected);
        }
        let p = self.calibration.position(volts).ok_or(Reading::Rejected)?;
        if let Some((lo, hi)) = self.config.bounds {
            if p.x < lo.x || p.y < lo.y || p.x > hi.x || p.y > hi.y {
                return Err(Reading::Rejected);
            }
        }
        let sigma = match self.config.sigma {
            Sigma::Fixed(s) => s,
            Sigma::Electrode(n) => {
                let su = n * ((1.0 - u).powi(2) + (1.0 + u).powi(2)).sqrt() / sx;
                let sv = n * ((1.0 - v).powi(2) + (1.0 + v).powi(2)).sqrt() / sy;
                let (du, dv) = dbasis(u, v);
                let c = &self.calibration;
                let (xu, xv) = (dot(&du, &c.cx), dot(&dv, &c.cx));
                let (yu, yv) = (dot(&du, &c.cy), dot(&dv, &c.cy));
                let var_x = (xu * su).powi(2) + (xv * sv).powi(2);
                let var_y = (yu * su).powi(2) + (yv * sv).powi(2);
                // Isotropic figure, with the calibration's residual per axis as a floor.
                (0.5 * (var_x + var_y) + 0.5 * c.rms * c.rms).sqrt()
            }
        };
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(Reading::Rejected);
        }
        Ok((p, sigma))
    }

    /// Converts one frame: every seen bulb's position in F, with validity and a standard
    /// deviation; the stamp is the frame's.
    pub fn convert(&mut self, frame: &PsdFrame) -> Bulbs {
        let c = &mut self.counters;
        c.frames += 1;
        match self.last_tick {
            Some(t) if frame.stamp.tick <= t => c.out_of_order += 1,
            Some(t) => c.gaps += frame.stamp.tick - t - 1,
            None => {}
        }
        if self.last_tick.is_none_or(|t| frame.stamp.tick > t) {
            self.last_tick = Some(frame.stamp.tick);
        }
        let mut out = Bulbs {
            stamp: frame.stamp,
            ..Bulbs::default()
        };
        for i in 0..self.config.bulbs.min(MAX_BULBS) {
            let r = if frame.seen & (1 << i) == 0 {
                Err(Reading::Lost)
            } else {
                self.reading(&frame.volts[i])
            };
            let c = &mut self.counters;
            match r {
                Ok((p, s)) => {
                    out.pos[i] = [p.x, p.y];
                    out.sigma[i] = s;
                    out.valid |= 1 << i;
                }
                Err(Reading::Lost) => {
                    c.lost += 1;
                    c.lost_per_bulb[i] += 1;
                }
                Err(Reading::Rejected) => {
                    c.rejected += 1;
                    c.rejected_per_bulb[i] += 1;
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tools::calibrate::{measure, psd_center, synthesize, Gauss};
    use float_shared::wire::Stamp;

    fn setup() -> (RigConfig, Granite, Acquisition) {
        let rig: RigConfig = toml::from_str("").unwrap();
        let g = Granite {
            min: DVec2::ZERO,
            max: DVec2::new(3.6, 2.4),
        };
        let cal = Calibration::fit(&synthesize(&rig, &g), rig.plant.psd.min_sum).unwrap();
        let acq = Acquisition::new(cal, AcquisitionConfig::from_rig(&rig, &g));
        (rig, g, acq)
    }

    #[test]
    fn positions_and_their_sigma_match_the_noise() {
        let (rig, g, mut acq) = setup();
        let optics = &rig.plant.psd;
        let c = psd_center(optics, &g);
        let mut noise = Gauss::new(3);
        let pts = [
            DVec2::new(0.5, 0.4),
            DVec2::new(1.8, 1.2),
            DVec2::new(3.3, 2.1),
        ];
        for p in pts {
            let n = 4000;
            let mut s2 = 0.0;
            let mut sig = 0.0;
            for k in 0..n {
                let mut f = PsdFrame {
                    stamp: Stamp::of_tick(k, 10_000_000),
                    seen: 1,
                    ..PsdFrame::default()
                };
                f.volts[0] = measure(optics, c, p, &mut noise).unwrap();
                let b = acq.convert(&f);
                assert_eq!(b.valid, 1);
                assert_eq!(b.stamp, f.stamp);
                let d = DVec2::from(b.pos[0]) - p;
                s2 += d.length_squared() / 2.0;
                sig += b.sigma[0];
            }
            let emp = (s2 / n as f64).sqrt();
            let sig = sig / n as f64;
            println!(
                "bulb at {p}: empirical sd per axis {:.4} mm, reported {:.4} mm",
                emp * 1e3,
                sig * 1e3
            );
            assert!((emp / sig - 1.0).abs() < 0.15, "{emp} vs {sig}");
        }
        assert_eq!(acq.counters().rejected, 0);
        assert_eq!(acq.counters().lost, 5 * 3 * 4000);
    }

    #[test]
    fn broken_readings_are_rejected_and_counted_and_never_passed_on() {
        let (_, _, mut acq) = setup();
        let mut f = PsdFrame {
            seen: 0b11_1111,
            ..PsdFrame::default()
        };
        f.volts[0] = [f32::NAN, 1.2, 1.2, 1.3];
        f.volts[1] = [f32::INFINITY, 1.2, 1.2, 1.3];
        f.volts[2] = [0.01, 0.01, 0.01, 0.01]; // dim: lost
        f.volts[3] = [-1.0, 4.0, 1.2, 1.3]; // ratio out of range
        f.volts[4] = [1.25, 1.25, 1.25, 1.25]; // centre: fine
        f.volts[5] = [0.0, 2.5, 0.0, 2.5]; // corner of the detector: off the granite
        let b = acq.convert(&f);
        assert_eq!(b.valid, 0b01_0000);
        assert!(b.pos.iter().flatten().all(|v| v.is_finite()));
        assert!(b.sigma.iter().all(|v| v.is_finite()));
        let c = acq.counters();
        assert_eq!((c.rejected, c.lost), (4, 1));
        assert_eq!(c.rejected_per_bulb, [1, 1, 0, 1, 0, 1]);
        let p = DVec2::from(b.pos[4]);
        assert!((p - DVec2::new(1.8, 1.2)).length() < 1e-3, "{p}");
        // Gaps and reordering are counted.
        f.stamp.tick = 5;
        acq.convert(&f);
        f.stamp.tick = 4;
        acq.convert(&f);
        assert_eq!(acq.counters().gaps, 4);
        assert_eq!(acq.counters().out_of_order, 1);
    }
}
