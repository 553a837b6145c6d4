//! What a plan records: the whole computed assembly ([`Plan`]), its events, the node
//! rates of each PDK/PDR, the bodies around each impulsive event and a progress line per
//! step.

use crate::model::{Model, TableId};
use crate::world::{BodyState, World};

use super::Segment;

/// An event of the record: a primitive's start or end, or an impulsive event.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Time (s).
    pub t: f64,
    /// Step index.
    pub step: usize,
    /// Step command.
    pub primitive: &'static str,
    /// `start`, `end`, `dock-`, `dock+`, `pickup-`, `pickup+`, `release-`, `release+`,
    /// `join`.
    pub event: &'static str,
    /// Node of Fig. 8 (1-4) for PDK/PDR events.
    pub node: Option<u8>,
    /// Rates of RS, MS, AS at this event.
    pub rates: [[f64; 3]; 3],
}

/// The node rates of one PDK or PDR (Fig. 8): RS and the target table's rates at node 1
/// (start), 2 (just before docking), 3 (just before pickup/release), 4 (just after).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeReport {
    /// Step index.
    pub step: usize,
    /// `PDK` or `PDR`.
    pub primitive: &'static str,
    /// The table docked with.
    pub table: TableId,
    /// Per node: time, RS rates, table rates.
    pub nodes: [(f64, [f64; 3], [f64; 3]); 4],
    /// The strategy's table rates for node 4.
    pub desired: [f64; 3],
    /// Requested and planned propulsion durations (s).
    pub duration: (f64, f64),
}

/// The bodies just before and just after an impulsive event (for checks of the maps).
#[derive(Debug, Clone, PartialEq)]
pub struct Impulse {
    /// Time (s).
    pub t: f64,
    /// Step index.
    pub step: usize,
    /// `dock`, `pickup`, `release` or `join`.
    pub kind: &'static str,
    /// All bodies before, in the order of [`crate::world::body_names`].
    pub before: Vec<BodyState>,
    /// All bodies after.
    pub after: Vec<BodyState>,
}

/// One line of progress per step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// Step index.
    pub step: usize,
    /// Number of steps.
    pub of: usize,
    /// Step command.
    pub primitive: &'static str,
    /// Start and end time (s).
    pub t: (f64, f64),
    /// What happened, for a person.
    pub summary: String,
}

/// The whole computed assembly.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The scenario's facility.
    pub model: Model,
    /// The motion, in time order, covering `[0, t_end]`.
    pub segments: Vec<Segment>,
    /// Events in time order.
    pub events: Vec<Event>,
    /// Node rates of each PDK/PDR.
    pub nodes: Vec<NodeReport>,
    /// Progress lines.
    pub reports: Vec<StepReport>,
    /// Bodies before and after each impulsive event.
    pub impulses: Vec<Impulse>,
    /// The state at the end.
    pub end: World,
    /// End time (s).
    pub t_end: f64,
}
