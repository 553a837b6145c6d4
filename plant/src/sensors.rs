//! The plant's sensors: the overhead PSD and the joint encoders, and the seeded random
//! numbers of their noise.
//!
//! - PSD: every bulb's position on the granite table goes through the optics of
//!   [`float_shared::psd::PsdOptics`] (`detector`, then `volts`), plus independent
//!   Gaussian noise of standard deviation `noise` on each electrode. A bulb whose image
//!   falls off the detector (or whose voltage sum is below `min_sum`) is not seen: its bit
//!   of `seen` is 0 and its voltages are 0.
//! - Encoders: `counts = round(q * counts_per_rev / 2 pi)`, of the unwrapped joint angle.
//! - Noise: [`NoiseRng`] (of `float_shared::rng`): xoshiro256++ seeded through
//!   splitmix64, with Box-Muller normals.
//!   The same seed gives the same sequence on every platform (integer arithmetic and
//!   IEEE `ln`, `sqrt`, `sin_cos` of the same inputs).

use float_shared::psd::PsdOptics;
pub use float_shared::rng::NoiseRng;
use float_shared::wire::{PsdFrame, Stamp, MAX_BULBS};
use glam::DVec2;

/// The overhead PSD as the plant emulates it: optics, the point of the table on the
/// optical axis, and the electrode noise.
#[derive(Debug, Clone, PartialEq)]
pub struct PsdSensor {
    /// The optics and electronics.
    pub optics: PsdOptics,
    /// The point of the table on the optical axis, in F (m): `optics.center`, or the
    /// granite's centre when that is not given.
    pub center: DVec2,
}

impl PsdSensor {
    /// The sensor for `optics`, looking at the granite whose centre is `granite_center`
    /// unless the optics name their own centre.
    pub fn new(optics: &PsdOptics, granite_center: DVec2) -> Self {
        let center = optics
            .center
            .map(|[x, y]| DVec2::new(x, y))
            .unwrap_or(granite_center);
        Self {
            optics: optics.clone(),
            center,
        }
    }

    /// Noise-free electrode voltages of a bulb at `p` (F, m), or `None` when the bulb is
    /// not seen (off the detector, or dimmer than `min_sum`).
    pub fn ideal_volts(&self, p: DVec2) -> Option<[f64; 4]> {
        let s = self.optics.detector(self.center, p)?;
        let v = self.optics.volts(s);
        (v.iter().sum::<f64>() >= self.optics.min_sum).then_some(v)
    }

    /// One frame for bulbs at `bulbs` (F, m; `None`: no such bulb), with electrode noise
    /// from `rng` (four normals per seen bulb, in bulb order). Voltages are rounded to
    /// `f32` after the noise is added.
    pub fn frame(
        &self,
        bulbs: &[Option<DVec2>; MAX_BULBS],
        rng: &mut NoiseRng,
        stamp: Stamp,
    ) -> PsdFrame {
        let mut f = PsdFrame {
            stamp,
            ..PsdFrame::default()
        };
        for (i, b) in bulbs.iter().enumerate() {
            let Some(v) = b.and_then(|p| self.ideal_volts(p)) else {
                continue;
            };
            for (k, vk) in v.iter().enumerate() {
                let n = if self.optics.noise > 0.0 {
                    self.optics.noise * rng.normal()
                } else {
                    0.0
                };
                f.volts[i][k] = (vk + n) as f32;
            }
            f.seen |= 1 << i;
        }
        f
    }
}

/// Encoder counts of a joint angle: `round(q * counts_per_rev / 2 pi)` (saturating at
/// the `i32` range).
#[inline]
pub fn encoder_counts(q: f64, counts_per_rev: f64) -> i32 {
    (q * counts_per_rev / std::f64::consts::TAU).round() as i32
}

/// The joint angle a count stands for (the inverse of [`encoder_counts`] up to the
/// quantisation `pi / counts_per_rev`).
#[inline]
pub fn counts_to_angle(counts: i32, counts_per_rev: f64) -> f64 {
    counts as f64 * std::f64::consts::TAU / counts_per_rev
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_generator_is_reproducible_and_normal() {
        let mut a = NoiseRng::new(7);
        let mut b = NoiseRng::new(7);
        let mut c = NoiseRng::new(8);
        let xa: Vec<u64> = (0..100).map(|_| a.next_u64()).collect();
        let xb: Vec<u64> = (0..100).map(|_| b.next_u64()).collect();
        let xc: Vec<u64> = (0..100).map(|_| c.next_u64()).collect();
        assert_eq!(xa, xb);
        assert_ne!(xa, xc);
        let mut r = NoiseRng::new(1);
        let n = 200_000;
        let (mut s1, mut s2, mut s4) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let z = r.normal();
            s1 += z;
            s2 += z * z;
            s4 += z * z * z * z;
        }
        let (m, v, k) = (s1 / n as f64, s2 / n as f64, s4 / n as f64);
        // Standard errors: mean 0.0022, variance 0.0032, fourth moment 0.022.
        assert!(m.abs() < 0.01, "mean {m}");
        assert!((v - 1.0).abs() < 0.015, "variance {v}");
        assert!((k - 3.0).abs() < 0.1, "kurtosis {k}");
        let u: f64 = (0..n).map(|_| r.uniform()).sum::<f64>() / n as f64;
        assert!((u - 0.5).abs() < 0.003, "uniform mean {u}");
    }

    #[test]
    fn encoder_counts_are_quantised_to_half_a_count() {
        let n = 40000.0;
        for k in -50..50 {
            let q = 0.0123 * k as f64 + 1e-3 * (k as f64).sin();
            let c = encoder_counts(q, n);
            let back = counts_to_angle(c, n);
            assert!((back - q).abs() <= std::f64::consts::PI / n + 1e-15);
        }
        assert_eq!(encoder_counts(std::f64::consts::PI, n), 20000);
        assert_eq!(encoder_counts(-std::f64::consts::FRAC_PI_2, n), -10000);
        // Unwrapped: two turns are two turns of counts.
        assert_eq!(encoder_counts(2.0 * std::f64::consts::TAU, n), 80000);
    }

    #[test]
    fn a_bulb_off_the_field_is_not_seen() {
        let optics = PsdOptics::default();
        let psd = PsdSensor::new(&optics, DVec2::new(1.8, 1.2));
        let half = optics.field_half_width();
        let mut bulbs = [None; MAX_BULBS];
        bulbs[0] = Some(DVec2::new(1.0, 1.0));
        bulbs[1] = Some(DVec2::new(1.8 + 1.2 * half, 1.2));
        bulbs[3] = Some(DVec2::new(1.8, 1.2 - 1.05 * half));
        let mut rng = NoiseRng::new(3);
        let f = psd.frame(&bulbs, &mut rng, Stamp::default());
        assert_eq!(f.seen, 0b1);
        assert_eq!(f.volts[1], [0.0; 4]);
        assert_eq!(f.volts[3], [0.0; 4]);
        let sum: f32 = f.volts[0].iter().sum();
        assert!((sum - optics.gain as f32).abs() < 0.01, "sum {sum}");
        // Without noise the volts are the optics' exactly (to f32).
        let quiet = PsdSensor::new(
            &PsdOptics {
                noise: 0.0,
                ..optics.clone()
            },
            DVec2::new(1.8, 1.2),
        );
        let f = quiet.frame(&bulbs, &mut rng, Stamp::default());
        let s = optics
            .detector(DVec2::new(1.8, 1.2), DVec2::new(1.0, 1.0))
            .unwrap();
        assert_eq!(f.volts[0], optics.volts(s).map(|v| v as f32));
    }
}
