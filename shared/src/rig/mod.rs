//! The rig: the process side of FLOAT. Its configuration, the transport over iceoryx2,
//! the operating system calls, the process runner every process is built on, the
//! per-tick timing records, and the hardware side of the boundary (the tick clock and the
//! driver's dead-man).
//!
//! The physics modules of this crate never import anything from here.

pub mod bridge;
pub mod campaign;
pub mod config;
pub mod domain;
pub mod hardware;
pub mod processes;
pub mod runner;
pub mod sys;
pub mod timing;
pub mod transport;

pub use config::*;
pub use sys::cpu_list_text;
