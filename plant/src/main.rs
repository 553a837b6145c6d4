//! The plant process: emulates the air-bearing units behind the hardware boundary.
//!
//! It serves exactly what a testbed driver serves (raw PSD frames on `float/hw/psd`,
//! encoder counts and switches on `float/hw/encoders`) and consumes exactly what a driver
//! consumes (valve timings on `float/hw/valves`, servo, prismatic and gripper commands on
//! `float/hw/servos`). Separately it publishes its ground truth on `float/plant/truth`,
//! for tests and evaluation only. The loop is [`float_plant::serve`]; the tick clock and
//! the driver's dead-man are [`float_shared::rig::hardware`].

use std::process::ExitCode;

use float_plant::PlantSim;
use float_shared::rig::runner::{self, NoExtra};

fn main() -> ExitCode {
    runner::run::<NoExtra>("plant", "plant", "plant", |p| {
        let mut sim = PlantSim::new(&p.scenario, &p.rig).map_err(|e| anyhow::anyhow!("{e}"))?;
        float_plant::serve::serve(p, &mut sim)
    })
}
