//! Whether a docked robot and table have settled into one body: the joints' rates fitted
//! over a short window of the estimated angles, and their largest over a longer one
//! ([`JointRates`]).
//!
//! The estimator's joint rates follow the encoder counts closely (its filter must keep up
//! with self motions), so at rest they jump by a count per tick (0.9 deg/s at 40 000
//! counts per revolution and 100 Hz) — far above the swing a docking leaves (tenths of a
//! degree per second, which moves the released table by as much as the strategy's whole
//! tolerance). A least-squares slope over [`FIT_WINDOW_S`] of angles sees through the
//! quantization: its noise is `sigma_q sqrt(12 / n) / T`, 0.01 deg/s for 21 samples of a
//! count's uniform quantization over 0.2 s. Settled means every fitted rate stayed below
//! the threshold for [`HOLD_S`], not only at a swing's turning point.
//!
//! The encoders set a floor: a swing whose angle stays within a count (0.009 deg) is
//! not seen at all, i.e. a rate amplitude below `count * omega`, 0.02 deg/s for a swing of
//! 2.4 s. A threshold below that is met by any swing that small.

use std::collections::VecDeque;

use float_shared::kinematics::NJ;

/// The window each joint rate is fitted over (s): short enough to follow a swing of a
/// second or more (it lags by half of it), long enough to see through the encoder counts.
pub(super) const FIT_WINDOW_S: f64 = 0.2;

/// How long every fitted rate must stay below the threshold to count as settled (s):
/// longer than half a swing, so that a swing's turning point does not pass for rest.
pub(super) const HOLD_S: f64 = 1.5;

/// The most samples kept of each kind (bounds the memory whatever the control rate).
const MAX_SAMPLES: usize = 4096;

/// The docked joints: the angles of the last [`FIT_WINDOW_S`], the rates fitted to them,
/// and the largest fitted rate over the last [`HOLD_S`].
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct JointRates {
    angles: VecDeque<(f64, [f64; NJ])>,
    /// `(t, largest |rate|)` of each fit.
    peaks: VecDeque<(f64, f64)>,
    rates: Option<[f64; NJ]>,
}

impl JointRates {
    /// Forgets every sample (a new docking).
    pub(super) fn clear(&mut self) {
        *self = Self::default();
    }

    /// Adds the angles `q` at time `t` and fits the rates again; a sample not newer than
    /// the last is ignored.
    pub(super) fn push(&mut self, t: f64, q: [f64; NJ]) {
        if self.angles.back().is_some_and(|&(tb, _)| t <= tb) {
            return;
        }
        self.angles.push_back((t, q));
        trim(&mut self.angles, t, FIT_WINDOW_S);
        self.rates = fit(&self.angles);
        if let Some(r) = self.rates {
            self.peaks
                .push_back((t, r.iter().fold(0.0_f64, |m, v| m.max(v.abs()))));
            trim(&mut self.peaks, t, HOLD_S);
        }
    }

    /// The joint rates fitted over the last [`FIT_WINDOW_S`] (rad/s), once it is full.
    pub(super) fn rates(&self) -> Option<[f64; NJ]> {
        self.rates
    }

    /// The largest fitted joint rate over the last [`HOLD_S`] (rad/s), once the fits span
    /// it.
    pub(super) fn max_rate(&self) -> Option<f64> {
        let (&(t0, _), &(t1, _)) = (self.peaks.front()?, self.peaks.back()?);
        (t1 - t0 >= 0.9 * HOLD_S).then(|| self.peaks.iter().fold(0.0_f64, |m, p| m.max(p.1)))
    }
}

/// Drops from the front what is more than `span` older than `t`, and beyond
/// [`MAX_SAMPLES`].
fn trim<T>(d: &mut VecDeque<(f64, T)>, t: f64, span: f64) {
    while d.len() > MAX_SAMPLES || d.front().is_some_and(|s| t - s.0 > span + 1e-9) {
        d.pop_front();
    }
}

/// The least-squares slope of each joint's angle, once the samples span 90 % of
/// [`FIT_WINDOW_S`].
fn fit(s: &VecDeque<(f64, [f64; NJ])>) -> Option<[f64; NJ]> {
    let (&(t0, _), &(t1, _)) = (s.front()?, s.back()?);
    (t1 - t0 >= 0.9 * FIT_WINDOW_S).then(|| slope(s).1)
}

/// The least-squares line through each component of the samples: the mean time, and the
/// slope of each component (time-weighted; at least two samples of different times).
pub(super) fn slope<const N: usize>(s: &VecDeque<(f64, [f64; N])>) -> (f64, [f64; N]) {
    let n = s.len() as f64;
    let tm = s.iter().map(|x| x.0).sum::<f64>() / n;
    let stt: f64 = s.iter().map(|x| (x.0 - tm).powi(2)).sum();
    (
        tm,
        std::array::from_fn(|j| {
            let qm = s.iter().map(|x| x.1[j]).sum::<f64>() / n;
            s.iter().map(|x| (x.0 - tm) * (x.1[j] - qm)).sum::<f64>() / stt
        }),
    )
}

/// The docked table's pose (its system's centre of mass and angle, estimated) over the
/// last [`TWIST_WINDOW_S`] of coasting, and the twist fitted to it: the estimator's own
/// rates of a coasting table scatter by ~0.05 deg/s and 0.3 mm/s (its process noise must
/// let it follow the impacts), the slope of its poses over 3 s by ~0.1 mm/s and
/// ~0.015 deg/s (the estimated poses drift slowly against the truth).
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct TwistFit {
    poses: VecDeque<(f64, [f64; 3])>,
}

/// The window the docked table's twist is fitted over (s).
pub(super) const TWIST_WINDOW_S: f64 = 3.0;

impl TwistFit {
    /// Forgets every sample (a new docking, or after a correction).
    pub(super) fn clear(&mut self) {
        self.poses.clear();
    }

    /// Adds the pose `(x, y, theta)` at time `t`, the angle unwrapped against the last
    /// sample; a sample not newer than the last is ignored.
    pub(super) fn push(&mut self, t: f64, pose: [f64; 3]) {
        let mut p = pose;
        if let Some(&(tb, last)) = self.poses.back() {
            if t <= tb {
                return;
            }
            p[2] = last[2] + float_shared::geom::wrap_angle(pose[2] - last[2]);
        }
        self.poses.push_back((t, p));
        trim(&mut self.poses, t, TWIST_WINDOW_S);
    }

    /// `(mean time, [vx, vy, omega])` fitted over the window, once the samples span 90 %
    /// of it.
    pub(super) fn twist(&self) -> Option<(f64, [f64; 3])> {
        let (&(t0, _), &(t1, _)) = (self.poses.front()?, self.poses.back()?);
        (t1 - t0 >= 0.9 * TWIST_WINDOW_S).then(|| slope(&self.poses))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Angles quantized to a count of 40 000 per revolution, as the encoders give them.
    fn quantized(q: f64) -> f64 {
        let res = std::f64::consts::TAU / 40_000.0;
        (q / res).round() * res
    }

    #[test]
    fn a_steady_rate_is_fitted_through_the_quantization() {
        let mut j = JointRates::default();
        let w = [0.002, -0.001, 0.0, 0.004, 0.01, -0.02];
        for k in 0..300 {
            let t = k as f64 * 0.01;
            j.push(t, std::array::from_fn(|i| quantized(0.3 + w[i] * t)));
        }
        let r = j.rates().unwrap();
        for i in 0..NJ {
            // A count's uniform quantization (sigma 4.5e-5 rad) over 21 samples and
            // 0.2 s: sigma_q sqrt(12 / n) / T = 1.7e-4 rad/s; the bound is 3 sigma. (A
            // rate that moves less than a count over the window, below 8e-4 rad/s, may
            // fit as zero: the encoders' limit, see the module's text.)
            assert!(
                (r[i] - w[i]).abs() < 5e-4,
                "joint {i}: {} vs {}",
                r[i],
                w[i]
            );
        }
        let peak = j.max_rate().unwrap();
        assert!((peak - 0.02).abs() < 5e-4, "{peak}");
    }

    #[test]
    fn a_swing_at_its_turning_point_is_not_rest() {
        // A swing of 0.005 rad/s amplitude and a 2.4 s period: at each turning point the
        // fitted rate passes zero, but over the hold the largest stays near the amplitude.
        let mut j = JointRates::default();
        let w = std::f64::consts::TAU / 2.4;
        for k in 0..1000 {
            let t = k as f64 * 0.01;
            j.push(t, [quantized(0.005 / w * (w * t).sin()); NJ]);
            if t > 2.0 {
                let m = j.max_rate().unwrap();
                assert!(m > 0.003, "t = {t}: {m}");
            }
        }
    }

    #[test]
    fn a_twist_is_fitted_across_the_angle_wrap() {
        let mut f = TwistFit::default();
        for k in 0..400 {
            let t = k as f64 * 0.01;
            let th = float_shared::geom::wrap_angle(3.1 + 0.05 * t);
            f.push(t, [0.1 + 0.004 * t, -0.2 - 0.003 * t, th]);
        }
        let (tm, w) = f.twist().unwrap();
        assert!((tm - 2.49).abs() < 1e-9, "{tm}");
        assert!((w[0] - 0.004).abs() < 1e-12 && (w[1] + 0.003).abs() < 1e-12);
        assert!((w[2] - 0.05).abs() < 1e-12, "{}", w[2]);
        f.clear();
        assert!(f.twist().is_none());
    }

    #[test]
    fn the_fits_must_span_the_hold_and_only_it() {
        let mut j = JointRates::default();
        for k in 0..150 {
            j.push(k as f64 * 0.01, [0.0; NJ]);
        }
        assert!(j.max_rate().is_none(), "1.49 s of a 1.5 s hold");
        // 1 rad/s long ago, then rest: the hold sees the rest only.
        j.clear();
        for k in 0..500 {
            let t = k as f64 * 0.01;
            j.push(t, [t.min(1.0); NJ]);
        }
        assert!(j.max_rate().unwrap() < 1e-12);
        assert!(j.angles.len() <= 21 && j.peaks.len() <= 151);
        // Out of order: ignored.
        j.push(0.5, [9.0; NJ]);
        assert!(j.max_rate().unwrap() < 1e-12);
    }
}
