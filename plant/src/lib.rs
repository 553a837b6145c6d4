//! The plant of the FLOAT rig: it emulates the robot by integrating its equations of
//! motion (multibody dynamics), not the planner's rate maps, so that the two can
//! cross-check each other.
//!
//! See [`dynamics`] for the coordinates, the method and the API, [`sim`] for the whole
//! facility's simulation (actuators, latches, events) and [`sensors`] for the emulated
//! PSD and encoders.

#![warn(missing_docs)]

pub mod dynamics;
pub mod sensors;
pub mod serve;
pub mod sim;

pub use dynamics::{
    base_rates_from_momentum, bias_forces, computed_torque, external_gen_forces, forward_dynamics,
    mass_matrix, momenta, rk4_step, rk4_step_damped, rk4_step_with, robot_momentum, Axes, DynError,
    ExternalForce, GenVector, MassMatrix, Momenta, Momentum, MomentumForm, MomentumState,
    RobotDynState, NDOF,
};
pub use sensors::{counts_to_angle, encoder_counts, NoiseRng, PsdSensor};
pub use sim::{
    EventBodies, Latch, LatchTarget, PhysicsStep, PlantEvent, PlantEventKind, PlantSim, SimError,
};
