//! The typed step: everything that arrived for one estimator cycle
//! ([`EstimatorInputs`]) in, the estimate and what became of the membership
//! ([`EstimatorOutputs`]) out, with the rules of which input is applied when
//! ([`Estimator::step`]).

use float_shared::wire::{
    Bulbs, EncoderFrame, Estimate, Membership, SupervisorStatus, ValveCommand,
};

use super::Estimator;

/// Everything that arrived for one estimator cycle (the cycle of bulb sample `bulbs`).
#[derive(Debug, Clone, Copy)]
pub struct EstimatorInputs<'a> {
    /// The bulb sample of tick k: the cycle's time and measurement.
    pub bulbs: &'a Bulbs,
    /// Encoder frames received since the last cycle, oldest first.
    pub encoders: &'a [EncoderFrame],
    /// Valve commands received since the last cycle, oldest first.
    pub valves: &'a [ValveCommand],
    /// Supervisor statuses received since the last cycle, oldest first.
    pub status: &'a [SupervisorStatus],
    /// Memberships received since the last cycle, oldest first (only the newest counts).
    pub membership: &'a [Membership],
}

/// What one cycle produced.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorOutputs {
    /// The estimate of tick k (the result of [`Estimator::update`]).
    pub estimate: Estimate,
    /// What became of the newest membership offered this cycle.
    pub membership: MembershipOutcome,
}

/// What became of the newest membership offered in a cycle
/// ([`Estimator::take_membership`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MembershipOutcome {
    /// No membership arrived this cycle.
    None,
    /// The estimator awaited the membership and took it; the events up to `event_seq`
    /// count as applied.
    Taken {
        /// The membership's `event_seq`.
        event_seq: u32,
    },
    /// The estimator did not await a membership (it keeps its own).
    Ignored,
    /// The membership is inconsistent with the model (not taken; the estimator still
    /// awaits one). The reason.
    Rejected(String),
}

impl Estimator {
    /// One cycle for the bulb sample of tick k (`inputs.bulbs`), with the inputs that
    /// arrived since the last cycle, applied in this order:
    ///
    /// 1. The newest membership (the last of `inputs.membership`; it supersedes the
    ///    older ones, which are not offered) goes to [`Estimator::take_membership`];
    ///    [`EstimatorOutputs::membership`] says what became of it.
    /// 2. Each supervisor status goes to [`Estimator::set_supervisor`], unless the
    ///    estimator awaits the membership ([`Estimator::awaits_membership`]): a restarted
    ///    estimator ([`Estimator::cold_start`]) does not know the membership the events
    ///    change, and the supervisor's membership, when it comes, counts the events up to
    ///    its `event_seq` as applied. A membership taken in step 1 ends the waiting, so
    ///    the statuses of the same cycle are applied.
    /// 3. Each valve command older than tick k (`stamp.tick < k`) goes to
    ///    [`Estimator::set_valves`]. The valve command of tick k is computed from tick k's
    ///    estimate, so it answers after it: the thrust that acted during the interval
    ///    propagated to tick k's time is that of the commands of earlier ticks. A command
    ///    of tick k or later is not applied (nor kept).
    /// 4. Each encoder frame goes to [`Estimator::set_encoders`].
    /// 5. [`Estimator::update`] with the bulbs gives [`EstimatorOutputs::estimate`].
    ///
    /// These are the rules the estimator process applies per bulb sample; checks of the
    /// samples themselves (one not newer than the last) stay with the caller.
    pub fn step(&mut self, inputs: EstimatorInputs<'_>) -> EstimatorOutputs {
        let membership = match inputs.membership.last() {
            None => MembershipOutcome::None,
            Some(m) => match self.take_membership(m) {
                Ok(true) => MembershipOutcome::Taken {
                    event_seq: m.event_seq,
                },
                Ok(false) => MembershipOutcome::Ignored,
                Err(e) => MembershipOutcome::Rejected(e.0),
            },
        };
        for s in inputs.status {
            if !self.awaits_membership() {
                self.set_supervisor(s);
            }
        }
        for v in inputs.valves {
            if v.stamp.tick < inputs.bulbs.stamp.tick {
                self.set_valves(v);
            }
        }
        for e in inputs.encoders {
            self.set_encoders(e);
        }
        let estimate = self.update(inputs.bulbs);
        EstimatorOutputs {
            estimate,
            membership,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::estimator::{encoder_counts, RS};
    use float_shared::geom::Pose;
    use float_shared::model::{ArmId, TableId};
    use float_shared::rig::EstimatorConfig;
    use float_shared::scenario::Scenario;
    use float_shared::wire::{EventKind, Stamp};
    use float_shared::world::{Holder, World};

    const PERIOD_NS: u64 = 10_000_000;

    fn scenario() -> Scenario {
        Scenario::default_l_assembly().unwrap()
    }

    fn stamp(tick: u64) -> Stamp {
        Stamp {
            tick,
            tick_ns: tick * PERIOD_NS,
            sent_ns: 0,
        }
    }

    /// The bulbs of the scenario's initial world at `tick`, all seen.
    fn bulbs(sc: &Scenario, tick: u64) -> Bulbs {
        let w = World::initial(sc);
        let mut b = Bulbs {
            stamp: stamp(tick),
            ..Bulbs::default()
        };
        let units = [
            (w.robot.base, &sc.model.robot.bulbs),
            (
                w.tables[TableId::Material.index()].pose,
                &sc.model.table(TableId::Material).bulbs,
            ),
            (
                w.tables[TableId::Assembly.index()].pose,
                &sc.model.table(TableId::Assembly).bulbs,
            ),
        ];
        for (u, (pose, model)) in units.into_iter().enumerate() {
            for (k, &m) in model.iter().take(2).enumerate() {
                let p = pose.transform(m);
                let i = 2 * u + k;
                b.pos[i] = [p.x, p.y];
                b.sigma[i] = 1e-4;
                b.valid |= 1 << i;
            }
        }
        b
    }

    fn encoders(sc: &Scenario, tick: u64) -> EncoderFrame {
        EncoderFrame {
            stamp: stamp(tick),
            counts: encoder_counts(&sc.initial.robot.q, 40000.0),
            ..EncoderFrame::default()
        }
    }

    /// A command of tick `tick` that opens one valve for most of the period.
    fn valve(tick: u64) -> ValveCommand {
        let mut v = ValveCommand {
            stamp: stamp(tick),
            period_ns: PERIOD_NS as u32,
            ..ValveCommand::default()
        };
        v.on_ns[0] = 8_000_000;
        v
    }

    /// Cycles of ticks 1, 2, 3; the valve command of tick 2 is offered to the cycle of
    /// tick 2 (`same`), to that of tick 3 (`next`), or set into the estimator directly
    /// before the cycle of tick 2 (`forced`). The estimates of ticks 2 and 3.
    fn valve_run(same: bool, next: bool, forced: bool) -> [Estimate; 2] {
        let sc = scenario();
        let mut e = Estimator::new(&sc, &EstimatorConfig::default());
        let cmd = [valve(2)];
        let mut out = [Estimate::default(); 2];
        for tick in 1..=3u64 {
            let b = bulbs(&sc, tick);
            let enc = [encoders(&sc, tick)];
            let offered = (tick == 2 && same) || (tick == 3 && next);
            if tick == 2 && forced {
                e.set_valves(&cmd[0]);
            }
            let o = e.step(EstimatorInputs {
                bulbs: &b,
                encoders: &enc,
                valves: if offered { &cmd } else { &[] },
                status: &[],
                membership: &[],
            });
            assert_eq!(o.membership, MembershipOutcome::None);
            assert_eq!(&o.estimate, e.estimate());
            if tick >= 2 {
                out[tick as usize - 2] = o.estimate;
            }
        }
        out
    }

    #[test]
    fn a_valve_command_of_the_bulbs_tick_is_not_used_one_of_an_earlier_tick_is() {
        let withheld = valve_run(false, false, false);
        let forced = valve_run(false, false, true);
        // The command matters: its thrust acts over the interval from tick 2 to 3.
        assert_ne!(forced[1].xd[RS], withheld[1].xd[RS]);
        assert_ne!(forced[1].x[RS], withheld[1].x[RS]);
        // Offered in the cycle of its own tick: not used, bit for bit as if withheld.
        let same = valve_run(true, false, false);
        assert_eq!(same, withheld);
        // Offered in the next cycle (older than the bulbs): used, as if set at once.
        let next = valve_run(false, true, false);
        assert_eq!(next[0], withheld[0]);
        assert_eq!(next[1], forced[1]);
    }

    #[test]
    fn statuses_are_ignored_while_a_restarted_estimator_awaits_the_membership() {
        let sc = scenario();
        let w = World::initial(&sc);
        // Arm A picks workpiece 0 up from the material table.
        let pickup = SupervisorStatus {
            event_seq: 3,
            event_tick: 1,
            event_kind: EventKind::Pickup.into(),
            event_part: 0,
            event_arm: 0,
            event_table: 0,
            ..SupervisorStatus::default()
        };
        // Not restarted: the status is applied.
        let mut fresh = Estimator::new(&sc, &EstimatorConfig::default());
        fresh.step(EstimatorInputs {
            bulbs: &bulbs(&sc, 1),
            encoders: &[],
            valves: &[],
            status: &[pickup],
            membership: &[],
        });
        assert_eq!(fresh.counters().events_applied, 1);
        assert!(matches!(
            fresh.holders().0[0],
            Holder::Gripper { arm: ArmId::A, .. }
        ));

        let mut e = Estimator::new(&sc, &EstimatorConfig::default());
        e.cold_start();
        let out = e.step(EstimatorInputs {
            bulbs: &bulbs(&sc, 1),
            encoders: &[],
            valves: &[],
            status: &[pickup],
            membership: &[],
        });
        assert_eq!(out.membership, MembershipOutcome::None);
        assert_eq!(out.estimate.valid, 0);
        assert!(e.awaits_membership());
        let c = *e.counters();
        assert_eq!(c.events_applied + c.events_ignored + c.events_missed, 0);
        assert_eq!(e.holders().0, &w.holders[..], "the membership is untouched");

        // The membership (events up to 2) and the status again: the membership is taken
        // first, so the status of the same cycle is applied.
        let mut m = Membership::from_world(&w.holders, None).unwrap();
        m.event_seq = 2;
        let out = e.step(EstimatorInputs {
            bulbs: &bulbs(&sc, 2),
            encoders: &[],
            valves: &[],
            status: &[pickup],
            membership: &[m],
        });
        assert_eq!(out.membership, MembershipOutcome::Taken { event_seq: 2 });
        assert!(!e.awaits_membership());
        assert_eq!(e.counters().events_applied, 1);
        assert!(matches!(
            e.holders().0[0],
            Holder::Gripper { arm: ArmId::A, .. }
        ));
        assert!(!e.set_supervisor(&pickup), "event 3 was taken once");
    }

    #[test]
    fn the_newest_of_several_memberships_is_the_one_taken() {
        let sc = scenario();
        let w = World::initial(&sc);
        let mut older = Membership::from_world(&w.holders, None).unwrap();
        older.event_seq = 1;
        let mut holders = w.holders.clone();
        holders[0] = Holder::Gripper {
            arm: ArmId::B,
            rel: Pose::new(0.0, 0.1, 0.2),
        };
        let mut newest = Membership::from_world(&holders, None).unwrap();
        newest.event_seq = 7;
        let mut broken = newest;
        broken.n -= 1;
        let mut e = Estimator::new(&sc, &EstimatorConfig::default());
        e.cold_start();
        let cycle = |e: &mut Estimator, tick: u64, ms: &[Membership]| {
            e.step(EstimatorInputs {
                bulbs: &bulbs(&sc, tick),
                encoders: &[],
                valves: &[],
                status: &[],
                membership: ms,
            })
            .membership
        };
        // The newest is broken: rejected, and the older one is not tried instead.
        let reason = e.clone().take_membership(&broken).unwrap_err();
        assert_eq!(
            cycle(&mut e, 1, &[older, broken]),
            MembershipOutcome::Rejected(reason.0)
        );
        assert!(e.awaits_membership());
        assert_eq!(e.holders().0, &w.holders[..]);
        // Two good ones: the newest is taken, with its event count.
        assert_eq!(
            cycle(&mut e, 2, &[older, newest]),
            MembershipOutcome::Taken { event_seq: 7 }
        );
        assert_eq!(e.holders().0, &holders[..]);
        let seven = SupervisorStatus {
            event_seq: 7,
            event_kind: EventKind::Pickup.into(),
            ..SupervisorStatus::default()
        };
        assert!(!e.set_supervisor(&seven), "events up to 7 count as applied");
        // No longer waiting: a membership is ignored.
        assert_eq!(cycle(&mut e, 3, &[older]), MembershipOutcome::Ignored);
        assert_eq!(e.holders().0, &holders[..]);
    }
}
