//! The plant of the FLOAT rig: it emulates the robot by integrating its equations of
//! motion (multibody dynamics), not the planner's rate maps, so that the two can
//! cross-check each other.
//!
//! See [`dynamics`] for the coordinates, the method and the API.

#![warn(missing_docs)]

pub mod dynamics;

pub use dynamics::{
    bias_forces, computed_torque, external_gen_forces, forward_dynamics, mass_matrix, momenta,
    rk4_step, rk4_step_with, Axes, DynError, ExternalForce, GenVector, MassMatrix, Momenta,
    RobotDynState, NDOF,
};
