//! FLOAT: the model, the assembly primitives and the planner of the free-floating
//! assembly rig, shared by every process.
//!
//! The physics follows "Free-floating Dual-arm Robots for Space Assembly" (Ohio
//! University) with the corrections listed in the README: counter-clockwise angles, the
//! Jacobian of Eq. (31) with the counter-clockwise sign, Eq. (9) with `J_P'^T`, and the
//! pickup and release maps with their third rows `(0 0 1)`.
//!
//! No IPC code lives in the physics modules; the process side (configuration, transport
//! over iceoryx2, the process runner) is [`rig`], the file records are [`records`].

#![warn(missing_docs)]

pub mod alloc;
pub mod boundary;
pub mod geom;
pub mod kinematics;
pub mod model;
pub mod plan;
pub mod primitives;
pub mod psd;
pub mod records;
pub mod rig;
pub mod rng;
pub mod scenario;
pub mod tomlpath;
pub mod wire;
pub mod world;
