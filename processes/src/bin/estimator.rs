//! Estimator process: bulb positions, encoder counts, the commanded thrust and the
//! supervisor's announced events in; estimates of X and rates of RS, MS, AS out.
//!
//! Wakes on each bulb sample (tick k) and runs [`Estimator::step`] on what came since the
//! last one (its input rules are there). Started again by `float up` after a crash
//! (`--restarted`), it knows nothing of the run: it publishes invalid estimates (the
//! supervisor holds) until the supervisor's membership arrives. Its estimates, with
//! their variances and counters, are the recorder's `estimates.csv`.

use std::process::ExitCode;

use float_processes::stages::estimator::{Estimator, EstimatorInputs, MembershipOutcome};
use float_shared::rig::runner::{self, Cycle, NoExtra, Take};
use float_shared::rig::sys::now_ns;
use float_shared::wire::{topics, HealthState};

fn main() -> ExitCode {
    runner::run::<NoExtra>("estimator", "estimator", "estimator", |p| {
        let mut est = Estimator::from_rig(&p.scenario, &p.rig);
        if p.args.restarted {
            est.cold_start();
        }
        let bulbs = p.node.subscriber(&topics::BULBS)?;
        let (encoders, valves) = (
            p.node.reader(&topics::HW_ENCODERS)?,
            p.node.reader(&topics::HW_VALVES)?,
        );
        let (status, membership) = (
            p.node.reader(&topics::SUPERVISOR)?,
            p.node.reader(&topics::MEMBERSHIP)?,
        );
        let state = p.node.publisher(&topics::STATE)?;
        p.set_health(HealthState::Ready, "waiting for bulbs")?;
        let (mut e, mut v, mut s, mut m) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut members_rejected = 0u64;
        p.run_on(&bulbs, Take::Each, |p, b| {
            membership.drain_into(&mut m)?;
            status.drain_into(&mut s)?;
            valves.drain_into(&mut v)?;
            encoders.drain_into(&mut e)?;
            let inputs = EstimatorInputs { bulbs: b, encoders: &e, valves: &v, status: &s, membership: &m };
            let mut out = est.step(inputs);
            out.estimate.stamp.sent_ns = now_ns();
            state.send(out.estimate)?;
            match out.membership {
                MembershipOutcome::Taken { event_seq } => {
                    eprintln!("estimator: took the supervisor's membership at tick {} (event {event_seq})", b.stamp.tick);
                    p.set_health(HealthState::Running, "membership from the supervisor")?;
                }
                MembershipOutcome::Rejected(why) => {
                    members_rejected += 1;
                    eprintln!("estimator: membership rejected: {why}");
                }
                MembershipOutcome::None | MembershipOutcome::Ignored => {}
            }
            let c = *est.counters();
            p.health.rejected = c.rejected + c.outliers + c.encoder_rejected + members_rejected;
            Ok(Cycle::sent(out.estimate.stamp.sent_ns))
        })
    })
}
