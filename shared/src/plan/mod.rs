//! The FLOAT program: runs an assembly sequence offline and records the whole motion.
//!
//! The planner walks the scenario's steps, holding the current [`World`](crate::world::World) and time. Each
//! step appends motion [`Segment`]s (drift, propulsion, self motion) that can be sampled
//! at any instant, and impulsive [`Event`]s (docking, pickup, release, join) at which the
//! rates change. PDK and PDR are constructive (Section 4.2): from the table rates the
//! strategy wants after the sequence (node 4) it inverts the pickup or release map
//! (node 3) and the docking map (node 2) and plans the propulsion that reaches that state
//! at the docking pose predicted from the table's drift.
//!
//! The module is cut by idea:
//! - [`Plan`] and what it records ([`Event`], [`NodeReport`], [`Impulse`],
//!   [`StepReport`]): `record.rs`; the motion between events ([`Segment`], [`Motion`],
//!   [`Propulsion`], [`SelfMotion`], [`Thrust`]) and its sampling: `segment.rs`;
//! - the runner ([`run`], [`run_from`]): the planner's state, its budgets and the step
//!   dispatch: `run.rs`;
//! - each primitive's planning: self motion and joins (`self_motion.rs`), propulsion
//!   (`propulsion.rs`), docking, pickup and release (`docking.rs`), the constructive
//!   PDK/PDR sequence (`sequence.rs`);
//! - the error that stops a plan, [`PlanError`]: `error.rs`.

mod docking;
mod error;
mod propulsion;
mod record;
mod run;
mod segment;
mod self_motion;
mod sequence;

pub use error::PlanError;
pub use record::{Event, Impulse, NodeReport, Plan, StepReport};
pub use run::{run, run_from};
pub use segment::{Motion, Propulsion, Segment, SelfMotion, Thrust};
