//! What the supervisor tells the others: the lines of its step log ([`LogLine`]), the
//! events it announces on its status (dock, pickup, release, join) and the membership
//! as announced.

use float_shared::model::ArmId;
use float_shared::wire::{
    set_msg, Estimate, EventKind, Membership, Primitive, Stamp, StepLog, NO_PRIMITIVE,
};

use super::Supervisor;

/// A line of the supervisor's step log (`events.csv` of a run).
#[derive(Debug, Clone, PartialEq)]
pub struct LogLine {
    /// Time (s).
    pub t: f64,
    /// Step index.
    pub step: usize,
    /// Step command.
    pub primitive: &'static str,
    /// What happened.
    pub event: String,
    /// RS, MS, AS rates estimated at that moment.
    pub rates: [[f64; 3]; 3],
}

impl LogLine {
    /// The line as published on `float/sup/log`, stamped with the estimate's `stamp`.
    pub fn to_msg(&self, stamp: Stamp) -> StepLog {
        let mut m = StepLog {
            stamp,
            t_s: self.t,
            rates: self.rates,
            step: self.step as u32,
            primitive: Primitive::from_name(self.primitive).map_or(NO_PRIMITIVE, u8::from),
            ..StepLog::default()
        };
        set_msg(&mut m.event, &self.event);
        m
    }
}

impl Supervisor {
    /// The membership as announced so far (where each workpiece is, the docking), on the
    /// wire: what a restarted estimator starts from.
    pub fn membership(&self) -> Option<Membership> {
        let mut m = Membership::from_world(&self.members.holders, self.members.dock)?;
        m.stamp = self.status.stamp;
        m.event_seq = self.status.event_seq;
        Some(m)
    }

    /// Writes a line of the step log.
    pub(super) fn note(&mut self, t: f64, est: &Estimate, event: impl Into<String>) {
        self.log.push(LogLine {
            t,
            step: self.step,
            primitive: self.name(),
            event: event.into(),
            rates: est.xd,
        });
    }

    /// Announces an event on the status (a new `event_seq`), for the estimator.
    pub(super) fn announce(
        &mut self,
        tick: u64,
        kind: EventKind,
        part: usize,
        arm: ArmId,
        table: u8,
        slot: u8,
    ) {
        let s = &mut self.status;
        s.event_seq += 1;
        s.event_kind = kind.into();
        s.event_part = part as u8;
        s.event_arm = arm.index() as u8;
        s.event_table = table;
        s.event_slot = slot;
        s.event_tick = tick;
    }
}
