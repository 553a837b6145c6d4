//! The control path's stages, in the order data flows through them: the PSD acquisition,
//! the estimator, the supervisor, the actuator; and, on the hardware side of the
//! boundary, the replay source; and, beside them, the recorder. Each is a pure library
//! (no IPC): what the process does per tick is its step.

pub mod actuator;
pub mod estimator;
pub mod psd;
pub mod recorder;
pub mod replay;
pub mod supervisor;
