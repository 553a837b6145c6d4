//! Holding and resuming: a cycle holds (no thrust, the joints held) while the estimate
//! is rejected, stale, invalid or too uncertain; estimates that did not come count as a
//! hold of the missing time; after a hold the step picks up where it stopped.

use float_shared::wire::{valid, Estimate};

use super::phase::{Fix, Phase};
use super::Supervisor;

impl Supervisor {
    /// Whether this cycle holds: an estimate with a non-finite number or a negative
    /// variance is rejected (counted) and held on as if stale; estimates missing for more
    /// than a tick resume the step as after a hold of the missing time; a stale, invalid
    /// or too uncertain estimate holds, and the next good one resumes. Each hold and
    /// resume is logged.
    pub(super) fn hold_or_resume(&mut self, t: f64, tick: u64, est: &Estimate) {
        // A sample with a non-finite number is rejected (counted): hold as if stale.
        let finite = est
            .x
            .iter()
            .chain(est.xd.iter())
            .flatten()
            .chain(est.var.iter().flatten())
            .chain(est.q.iter())
            .chain(est.qd.iter())
            .all(|v| v.is_finite());
        // A negative variance is as broken as a non-finite one.
        let finite = finite && est.var.iter().flatten().all(|v| *v >= 0.0);
        if !finite {
            self.rejected += 1;
        }
        // Estimates that did not come (a dead or frozen estimator or PSD acquisition, or
        // this process frozen): the actuator's watchdog held the hardware safe meanwhile,
        // so the step resumes as after a hold of the missing time. One missing tick is
        // within the watchdog and changes nothing.
        if let Some((t_last, tick_last)) = self.last_cycle {
            let gap = tick.saturating_sub(tick_last);
            if gap > 2 && !self.holding && !self.finished() {
                let period = (t - t_last) / gap as f64;
                let missing = t - t_last - period;
                self.resume(t, est, missing);
                self.note(
                    t,
                    est,
                    format!(
                        "resume after {missing:.2} s without estimates ({} ticks)",
                        gap - 1
                    ),
                );
            }
        }
        self.last_cycle = Some((t, tick));
        let stale = est.valid & valid::ALL != valid::ALL || !finite;
        let sigma = (0..3)
            .map(|i| est.var[i][0].max(est.var[i][1]).sqrt())
            .fold(0.0, f64::max);
        let rate_sigma = (0..3)
            .map(|i| est.var[i][3].max(est.var[i][4]).sqrt())
            .fold(0.0, f64::max);
        let uncertain = !sigma.is_finite()
            || sigma > self.cfg.max_sigma
            || !rate_sigma.is_finite()
            || rate_sigma > self.cfg.max_rate_sigma;
        let was_holding = self.holding;
        self.holding = (stale || uncertain) && !self.finished();
        if self.holding != was_holding {
            let why = if self.holding {
                self.hold_since = Some(t);
                format!(
                    "hold: estimate {}",
                    if stale {
                        "stale or invalid"
                    } else {
                        "too uncertain"
                    }
                )
            } else {
                let held = self.hold_since.take().map_or(0.0, |t0| t - t0);
                self.resume(t, est, held);
                format!("resume after {held:.2} s")
            };
            self.note(t, est, why);
        }
    }

    /// Picks the step up again after a hold of `held` seconds: every deadline of the
    /// phase moves on by the hold (the joints were held, nothing of the step was done);
    /// a propulsion is re-planned from the estimate for the time it had left, since the
    /// robot coasted while its thrusters were off.
    fn resume(&mut self, t: f64, est: &Estimate, held: f64) {
        if held <= 0.0 {
            return;
        }
        if let Some(p) = self.plan.as_mut() {
            for s in p.segments.iter_mut() {
                s.t0 += held;
                s.t1 += held;
            }
        }
        match &mut self.phase {
            Phase::SelfMotion { t0, t1, .. } => {
                *t0 += held;
                *t1 += held;
            }
            Phase::Dwell { until, fix, .. } => {
                // A push cut short by the hold: measure again.
                *until += held;
                *fix = Fix::Measure;
                self.settle.clear();
                self.twist.clear();
            }
            Phase::Join { until, .. } | Phase::Grip { until, .. } | Phase::Wait { until } => {
                *until += held
            }
            Phase::AwaitLatch { deadline, .. } | Phase::Lift { deadline, .. } => *deadline += held,
            Phase::Propel {
                t1, next_replan, ..
            } => {
                *t1 += held;
                *next_replan = t;
            }
            // A step waiting for its plan: the plan's times move on by all it waited
            // (held or not) when it is used, on a cycle after this resume.
            Phase::Start | Phase::Planning | Phase::Done | Phase::Failed(_) => {}
        }
        if let Phase::Propel { t1, dock, .. } = self.phase.clone() {
            if t1 - t > 1.0 {
                self.deferred = Some((t, *est, t1, dock));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use float_shared::rig::SupervisorConfig;
    use float_shared::scenario::Scenario;
    use float_shared::wire::{EncoderFrame, Estimate, Stamp};
    use float_shared::world::World;

    use super::super::phase::Phase;
    use super::Supervisor;

    fn scenario() -> Scenario {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/l_assembly.toml");
        Scenario::from_file(&p).unwrap()
    }

    /// The estimate of the scenario's initial state at tick `tick` (the robot at rest, as
    /// it is while the joints are held), with position and rate sigmas `s`, `sv`.
    fn estimate(sc: &Scenario, tick: u64, s: f64, sv: f64) -> Estimate {
        let w = World::initial(sc);
        let sys = w.systems(&sc.model);
        let mut e = Estimate {
            stamp: Stamp::of_tick(tick, 10_000_000),
            valid: 7,
            q: w.robot.q,
            ..Estimate::default()
        };
        for (i, st) in [sys.rs, sys.ms, sys.as_].iter().enumerate() {
            e.x[i] = [st.com.x, st.com.y, st.theta];
            e.xd[i] = [st.v.x, st.v.y, st.omega];
            e.var[i] = [s * s, s * s, 1e-8, sv * sv, sv * sv, 1e-8];
        }
        e
    }

    #[test]
    fn a_hold_pauses_the_self_motion_and_it_resumes_where_it_stopped() {
        let sc = scenario();
        let mut sup = Supervisor::new(&sc, &SupervisorConfig::default(), 0.3);
        let enc = EncoderFrame::default();
        let mut path = Vec::new();
        // 1 s of motion, a hold of 2 s (position sigma 5 cm), then 1 s more.
        for tick in 0..400u64 {
            let held = (100..300).contains(&tick);
            let est = estimate(&sc, tick, if held { 0.05 } else { 1e-4 }, 1e-4);
            let c = sup.update(&est, &enc);
            if held {
                assert_eq!(c.active, 0, "tick {tick}: active while holding");
                assert!(c.nozzle_n.iter().all(|&n| n == 0.0));
                assert_eq!(sup.status().state, 1);
            } else {
                path.push(c.q_set);
            }
        }
        // The setpoints after the hold continue from the last before it: no jump of the
        // 2 s that passed (one tick's step at most).
        let (before, after) = (path[99], path[100]);
        let step = before
            .iter()
            .zip(path[98].iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let jump = before
            .iter()
            .zip(after.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(step > 0.0, "the joints moved before the hold");
        assert!(
            jump <= 1.5 * step,
            "jump {jump} after the hold, step {step}"
        );
        let log: Vec<String> = sup.take_log().into_iter().map(|l| l.event).collect();
        assert!(log.iter().any(|e| e == "resume after 2.00 s"), "{log:?}");
    }

    #[test]
    fn missing_estimates_count_as_a_hold() {
        let sc = scenario();
        let mut sup = Supervisor::new(&sc, &SupervisorConfig::default(), 0.3);
        let enc = EncoderFrame::default();
        let mut path = Vec::new();
        // 1 s of motion, 2 s without any estimate, 1 s more.
        for tick in (0..100u64).chain(300..400) {
            let c = sup.update(&estimate(&sc, tick, 1e-4, 1e-4), &enc);
            path.push(c.q_set);
        }
        let d = |a: &[f64; 6], b: &[f64; 6]| {
            a.iter()
                .zip(b.iter())
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max)
        };
        let (step, jump) = (d(&path[99], &path[98]), d(&path[100], &path[99]));
        assert!(step > 0.0);
        assert!(jump <= 1.5 * step, "jump {jump} after the gap, step {step}");
        let log: Vec<String> = sup.take_log().into_iter().map(|l| l.event).collect();
        assert!(
            log.iter()
                .any(|e| e == "resume after 2.00 s without estimates (200 ticks)"),
            "{log:?}"
        );
    }

    /// The self motion's start after a step waited for its plan through a gap or a hold
    /// of `missing` (ticks 3 to 30) that ends past its lead (0.05 s): the wait is counted
    /// once, the motion starts at the first cycle after it (0.31 s), from where it was.
    fn plan_waited_through(hold: bool) {
        let sc = scenario();
        let mut sup = Supervisor::new(&sc, &SupervisorConfig::default(), 0.3);
        let enc = EncoderFrame::default();
        let q0 = World::initial(&sc).robot.q;
        for tick in (0..3u64).chain(if hold { 3..31 } else { 31..31 }) {
            let sigma = if tick >= 3 { 0.05 } else { 1e-4 };
            let c = sup.update(&estimate(&sc, tick, sigma, 1e-4), &enc);
            // Waiting for its plan: no thrust, the joints held where they are.
            assert!(c.nozzle_n.iter().all(|&n| n == 0.0), "tick {tick}");
            assert_eq!((c.q_set, c.qd_ff), (q0, [0.0; 6]), "tick {tick}");
            assert!(matches!(sup.phase, Phase::Planning), "tick {tick}");
        }
        let c = sup.update(&estimate(&sc, 31, 1e-4, 1e-4), &enc);
        assert_eq!(sup.plan_from(), Some(0.0));
        match sup.phase {
            Phase::SelfMotion { t0, .. } => assert!((t0 - 0.31).abs() < 1e-9, "starts at {t0}"),
            ref p => panic!("{p:?}"),
        }
        assert_eq!(c.q_set, q0, "the motion starts where the joints are");
    }

    #[test]
    fn a_gap_while_a_step_waits_for_its_plan_is_counted_once() {
        plan_waited_through(false);
    }

    #[test]
    fn a_hold_while_a_step_waits_for_its_plan_is_counted_once() {
        plan_waited_through(true);
    }

    #[test]
    fn non_finite_or_uncertain_rates_make_it_hold_and_are_counted() {
        let sc = scenario();
        let mut sup = Supervisor::new(&sc, &SupervisorConfig::default(), 0.3);
        let enc = EncoderFrame::default();
        let mut est = estimate(&sc, 0, 1e-4, 1e-4);
        est.xd[1][0] = f64::NAN;
        assert_eq!(sup.update(&est, &enc).active, 0);
        assert_eq!(sup.rejected(), 1);
        let mut est = estimate(&sc, 1, 1e-4, 1e-4);
        est.var[2][4] = -1e-6;
        assert_eq!(sup.update(&est, &enc).active, 0, "negative variance");
        assert_eq!(sup.rejected(), 2);
        // Rates known only to 1 cm/s: too uncertain.
        let est = estimate(&sc, 2, 1e-4, 0.01);
        assert_eq!(sup.update(&est, &enc).active, 0);
        let est = estimate(&sc, 3, 1e-4, 1e-4);
        assert_eq!(sup.update(&est, &enc).active, 1);
        assert_eq!(sup.rejected(), 2);
        // The last command ends the stream.
        let last = sup.final_command();
        assert_eq!((last.active, last.end), (0, 1));
    }
}
