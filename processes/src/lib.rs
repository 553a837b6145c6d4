//! The `float` command line and the rig's processes.
pub mod acquire;
pub mod actuator;
pub mod bench;
pub mod calibrate;
pub mod closed_loop;
pub mod console;
pub mod estimator;
pub mod plot;
pub mod replay;
pub mod summary;
pub mod supervisor;
pub mod up;
