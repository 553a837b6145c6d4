//! The rig's processes and the `float` command line.
//!
//! - [`stages`]: the control path, one library per process, each with a typed step and no
//!   IPC: PSD acquisition ([`stages::psd`]), estimator, supervisor, actuator, and the replay
//!   source on the boundary side. The process binaries (`src/bin/`) are wiring around them
//!   on the shared runner ([`float_shared::rig::runner`]).
//! - [`tools`]: the `float` commands: `up` (the process set), `bench`, `plot`, `calibrate`
//!   and the run's summary.

#![warn(missing_docs)]

pub mod stages;
pub mod tools;
