//! The bridge process of a split rig's host: `bridge --rig RIG.toml --host NAME` (`float
//! up --host NAME` starts it, its name in the process list in `FLOAT_PROCESS`, under
//! which it publishes its health).

use std::process::ExitCode;

use float_shared::rig::runner::{self, NoExtra};

fn main() -> ExitCode {
    let name = std::env::var("FLOAT_PROCESS").unwrap_or_else(|_| "bridge".into());
    // The runner's names live as long as the process.
    let name: &'static str = Box::leak(name.into_boxed_str());
    runner::run::<NoExtra>("bridge", name, "bridge", float_bridge::serve)
}
