//! The joints: encoder counts to angles and back, the constant-velocity filter of each
//! joint's angle and rate, and [`Estimator::set_encoders`] (which also sees a latch
//! close).

use float_shared::model::ArmId;
use float_shared::wire::{EncoderFrame, JOINTS};

use super::Estimator;

/// Joint angles from encoder counts: `counts * 2 pi / counts_per_rev`.
pub fn joint_angles(counts: &[i32; JOINTS], counts_per_rev: f64) -> [f64; JOINTS] {
    counts.map(|c| f64::from(c) * std::f64::consts::TAU / counts_per_rev)
}

/// Encoder counts of joint angles (the inverse of [`joint_angles`], rounded): for the
/// plant and for tests.
pub fn encoder_counts(q: &[f64; JOINTS], counts_per_rev: f64) -> [i32; JOINTS] {
    q.map(|a| (a * counts_per_rev / std::f64::consts::TAU).round() as i32)
}

/// A constant-velocity Kalman filter of one joint.
#[derive(Debug, Clone, Copy)]
pub(super) struct JointKf {
    q: f64,
    pub(super) qd: f64,
    p: [[f64; 2]; 2],
}

impl JointKf {
    pub(super) fn new(q: f64) -> Self {
        Self {
            q,
            qd: 0.0,
            p: [[1e-6, 0.0], [0.0, 1.0]],
        }
    }
    fn step(&mut self, z: f64, dt: f64, qn: f64, r: f64) {
        if dt > 0.0 {
            self.q += self.qd * dt;
            let [[a, b], [_, d]] = self.p;
            let a1 = a + 2.0 * dt * b + dt * dt * d + qn * dt * dt * dt / 3.0;
            let b1 = b + dt * d + qn * dt * dt / 2.0;
            let d1 = d + qn * dt;
            self.p = [[a1, b1], [b1, d1]];
        }
        let [[a, b], [_, d]] = self.p;
        let s = a + r;
        let (k0, k1) = (a / s, b / s);
        let nu = z - self.q;
        self.q += k0 * nu;
        self.qd += k1 * nu;
        self.p = [
            [(1.0 - k0) * a, (1.0 - k0) * b],
            [(1.0 - k0) * b, d - k1 * b],
        ];
    }
}

impl Estimator {
    /// Encoder counts of this tick.
    pub fn set_encoders(&mut self, enc: &EncoderFrame) {
        let rose = enc.latched & !self.latched & 3;
        self.latched = enc.latched;
        if rose != 0 {
            let arm = if rose & 1 != 0 { ArmId::A } else { ArmId::B };
            self.latch_rise = Some((arm, enc.stamp.tick));
        }
        let q = joint_angles(&enc.counts, self.opts.encoder_counts);
        if !q.iter().all(|v| v.is_finite()) {
            self.counters.encoder_rejected += 1;
            return;
        }
        let t = enc.stamp.tick_ns;
        let dt = match self.enc_ns {
            Some(t0) if t <= t0 => {
                self.counters.out_of_order += 1;
                return;
            }
            Some(t0) => (t - t0) as f64 * 1e-9,
            None => 0.0,
        };
        if self.enc_ns.is_some() {
            let jump = q
                .iter()
                .zip(self.q_meas.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            if jump > self.opts.max_joint_rate * dt.max(1e-3) {
                self.counters.encoder_rejected += 1;
                return;
            }
        }
        let res = std::f64::consts::TAU / self.opts.encoder_counts;
        let r = res * res / 12.0;
        let qn = self.opts.joint_accel_noise.powi(2);
        let first = self.enc_ns.is_none();
        for (kf, &qj) in self.joints.iter_mut().zip(q.iter()) {
            if first {
                *kf = JointKf::new(qj);
            } else {
                kf.step(qj, dt, qn, r);
            }
        }
        self.q_meas = q;
        self.enc_ns = Some(t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoder_counts_round_trip() {
        let q = [0.1, -1.2, 3.0, -3.1, 0.0, 2.2];
        let c = encoder_counts(&q, 40000.0);
        let back = joint_angles(&c, 40000.0);
        for j in 0..JOINTS {
            assert!((back[j] - q[j]).abs() <= std::f64::consts::PI / 40000.0 + 1e-12);
        }
    }
}
