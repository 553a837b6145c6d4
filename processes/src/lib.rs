//! The `float` command line and the rig's processes.
pub mod actuator;
pub mod plot;
pub mod summary;
pub mod supervisor;
pub mod up;
pub mod acquire;
pub mod estimator;
pub mod calibrate;
pub mod closed_loop;
