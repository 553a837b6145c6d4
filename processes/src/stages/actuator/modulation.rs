//! The valve modulation: each nozzle's demand to one pulse per period, by PWM or PWPF,
//! with the minimum on-time and the owed on-time carried from period to period; and the
//! compensation of the valves' opening and closing delays.

use float_shared::rig::Modulation;
use float_shared::wire::NOZZLES;

use super::Actuator;

/// PWPF trigger thresholds, in units of the minimum on-time: on at `+`, off at `-`.
pub const PWPF_THRESHOLD: f64 = 0.75;

impl Actuator {
    /// Forgets the owed on-time and the valve runs (entering or leaving the safe state).
    pub(super) fn reset_modulators(&mut self) {
        self.owed = [0.0; NOZZLES];
        self.pulsing = [false; NOZZLES];
        self.open_at_end = [false; NOZZLES];
        self.lag_owed = [0; NOZZLES];
    }

    /// Turns the modulated (delivered) on-times into commanded ones for valves with an
    /// opening delay `open` and a closing delay `close`. A run of open periods (a valve
    /// open across a period boundary is not closed in between) delivers its commanded
    /// length plus `close - open`, so each run is lengthened by `open - close`: at its
    /// start, or, when the run fills the period, at its end (carried in `lag_owed`).
    pub(super) fn compensate(&mut self, on_ns: &mut [u32; NOZZLES]) {
        let p = self.period_ns as i64;
        let lag = self.open_ns - self.close_ns;
        if lag == 0 {
            return;
        }
        for (k, slot) in on_ns.iter_mut().enumerate() {
            let on = *slot as i64;
            let mut cmd = if on == 0 {
                // The run (if any) ends at the period start: extend it by what it is owed.
                if self.open_at_end[k] {
                    self.lag_owed[k]
                } else {
                    0
                }
            } else if self.open_at_end[k] {
                on + self.lag_owed[k]
            } else {
                on + lag
            };
            self.lag_owed[k] = (cmd - p).max(0);
            if on == 0 && !self.open_at_end[k] {
                self.lag_owed[k] = 0;
            }
            cmd = cmd.clamp(0, p);
            *slot = cmd as u32;
            self.open_at_end[k] = cmd >= p;
        }
    }

    /// The on-times of this period from the demands, carrying the owed on-time.
    #[inline]
    pub(super) fn modulate(&mut self, on_ns: &mut [u32; NOZZLES]) {
        let p = self.period;
        let m = self.min_on;
        let nozzles = on_ns.iter_mut().zip(&mut self.owed).zip(&self.demand);
        match self.modulation {
            Modulation::Pwm => {
                for ((on, owed), &d) in nozzles {
                    let x = *owed + d;
                    let u = if x >= m {
                        x.min(p)
                    } else if x >= 0.5 * m && m > 0.0 {
                        m
                    } else {
                        0.0
                    };
                    let u = u.round();
                    *owed = x - u;
                    *on = u as u32;
                }
            }
            Modulation::Pwpf => {
                let u_on = PWPF_THRESHOLD * m;
                let u_off = -PWPF_THRESHOLD * m;
                for (((on, owed), &d), pulsing) in nozzles.zip(&mut self.pulsing) {
                    let x = *owed + d;
                    let want = x - u_off;
                    let fire = if *pulsing { want >= m } else { x >= u_on };
                    let u = if fire {
                        want.min(p).max(m).round()
                    } else {
                        0.0
                    };
                    *owed = x - u;
                    *pulsing = u >= p && *owed > u_off;
                    *on = u as u32;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use float_shared::rig::Modulation;

    use super::super::tests::act;

    #[test]
    fn pwm_levels_below_min_on_round_to_the_nearer_level() {
        let mut a = act(Modulation::Pwm);
        // 0.09 N of 1 N over 10 ms: 0.9 ms demanded, below half of min_on (1 ms): dropped.
        a.demand = [0.9e6; 8];
        let mut on = [0; 8];
        a.modulate(&mut on);
        assert_eq!(on, [0; 8]);
        assert_eq!(a.owed[0], 0.9e6);
        // Next period: 1.8 ms owed: raised to 2 ms, 0.2 ms over-delivered.
        a.modulate(&mut on);
        assert_eq!(on, [2_000_000; 8]);
        assert!((a.owed[0] + 0.2e6).abs() < 1e-6);
        // Full demand: the 0.2 ms over-delivered is taken back, then the whole period.
        a.demand = [1e7; 8];
        a.modulate(&mut on);
        assert_eq!(on, [9_800_000; 8]);
        a.modulate(&mut on);
        assert_eq!(on, [10_000_000; 8]);
        assert_eq!(a.owed[0], 0.0);
    }

    #[test]
    fn pwpf_fires_at_the_upper_threshold_and_empties_to_the_lower() {
        let mut a = act(Modulation::Pwpf);
        a.demand = [1.0e6; 8];
        let mut on = [0; 8];
        a.modulate(&mut on); // owed 1.0 ms < 1.5 ms: off
        assert_eq!(on[0], 0);
        a.modulate(&mut on); // owed 2.0 ms >= 1.5 ms: pulse down to -1.5 ms: 3.5 ms
        assert_eq!(on[0], 3_500_000);
        assert!((a.owed[0] + 1.5e6).abs() < 1e-6);
        assert!(!a.pulsing[0]);
    }

    #[test]
    fn pwpf_pulse_spans_periods_when_saturated() {
        let mut a = act(Modulation::Pwpf);
        a.owed = [12e6; 8];
        a.demand = [0.0; 8];
        let mut on = [0; 8];
        a.modulate(&mut on);
        assert_eq!(on[0], 10_000_000);
        assert!(a.pulsing[0]);
        // 2 ms owed, 3.5 ms to the lower threshold: continues for 3.5 ms.
        a.modulate(&mut on);
        assert_eq!(on[0], 3_500_000);
        assert!(!a.pulsing[0]);
    }
}
