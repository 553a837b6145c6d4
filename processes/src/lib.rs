//! The `float` command line and the rig's processes.
pub mod plot;
