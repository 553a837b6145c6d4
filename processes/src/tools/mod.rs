//! The `float` commands other than `plan` (which is the planner of `float_shared`):
//! `float up` starts and supervises the process set, `float bench` measures it, `float
//! plot` draws a record folder, `float export` writes a run's CSV files from its MCAP, `float calibrate` fits the PSD calibration, `float campaign` runs a Monte-Carlo campaign; the run's
//! summary and the command line's printing.

pub mod bench;
pub mod calibrate;
pub mod campaign;
pub mod console;
pub mod export;
pub mod mcap_in;
pub mod plot;
pub mod summary;
pub mod up;
pub mod view;
