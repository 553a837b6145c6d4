//! PSD acquisition process: raw electrode voltages in, bulb positions on the granite out.
//!
//! Wakes on each PSD frame of the hardware boundary, converts it through the fitted
//! calibration (`float calibrate`), with a validity bit and a standard deviation per bulb
//! ([`Acquisition::convert`]), and publishes it. Rejected values (non-finite, out of
//! range) are counted and never passed on.

use std::process::ExitCode;

use anyhow::Context;
use float_processes::stages::psd::{Acquisition, AcquisitionConfig};
use float_shared::rig::runner::{self, Cycle, NoExtra, Take};
use float_shared::rig::sys::now_ns;
use float_shared::wire::{topics, HealthState};

fn main() -> ExitCode {
    runner::run::<NoExtra>("psd", "psd", "psd", |p| {
        let cal_path = p.rig.resolve(&p.rig.psd.calibration);
        let cal = float_processes::tools::calibrate::read(&cal_path)
            .context("run `float calibrate` to make one")?;
        let config = AcquisitionConfig::from_rig(&p.rig, &p.scenario.model.granite);
        let mut acq = Acquisition::new(cal, config);
        let frames = p.node.subscriber(&topics::HW_PSD)?;
        let bulbs = p.node.publisher(&topics::BULBS)?;
        p.set_health(HealthState::Ready, "waiting for PSD frames")?;
        p.run_on(&frames, Take::Each, |p, f| {
            let mut b = acq.convert(f);
            b.stamp.sent_ns = now_ns();
            bulbs.send(b)?;
            p.health.rejected = acq.counters().rejected;
            Ok(Cycle::sent(b.stamp.sent_ns))
        })
    })
}
