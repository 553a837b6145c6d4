//! The recorder process: takes every sample of every service of the run and writes the
//! run folder ([`float_processes::stages::recorder`]), off the control path.
//!
//! Wakes on each of the plant's tick records (`float/plant/tick`, published last in a
//! tick) or every 20 ms, drains every service, records, flushes at least every 100 ms and
//! publishes its progress (`float/recorder/progress`: in lockstep the plant does not run
//! more than `RECORDER_LAG` ticks ahead of it). `float up` starts it first and stops it
//! last; on SIGTERM it drains what is left and completes `run.mcap`. A write that fails
//! (a full disk) ends it with the reason in its health: `float up` stops the run.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use float_processes::stages::recorder::inputs::{plant_tick_now, RecorderInputs};
use float_processes::stages::recorder::Recorder;
use float_shared::rig::runner::{self, NoExtra};
use float_shared::rig::sys::{self, now_ns};
use float_shared::wire::{topics, HealthState};

fn main() -> ExitCode {
    runner::run::<NoExtra>("recorder", "recorder", "recorder", |p| {
        let dir = p.args.run_dir.clone();
        let dir = dir.context("the recorder needs a run folder (--run-dir)")?;
        let sc_path = p.rig.resolve(&p.rig.scenario);
        let sc_text = std::fs::read_to_string(&sc_path)
            .with_context(|| format!("reading {}", sc_path.display()))?;
        // Off the control path: on a shared core every control process goes first.
        sys::lower_priority(10)?;
        if let Some(b) = p.rig.recorder.max_file_bytes {
            sys::limit_file_size(b)?;
        }
        let mut rec = Recorder::create(&dir, &p.scenario, &sc_text, &p.rig, p.args.restarted)?;
        let mut inputs = RecorderInputs::open(
            &p.node,
            p.rig.plant.truth == float_shared::rig::TruthRate::Physics,
        )?;
        if p.args.restarted {
            if let Some(tick) = plant_tick_now(&p.node, Duration::from_millis(200))? {
                rec.resume_at(tick);
            }
        }
        let progress = p.node.publisher(&topics::RECORDER)?;
        progress.send(rec.progress(now_ns()))?;
        p.set_health(HealthState::Ready, "recording")?;
        let mut recorded = rec.progress(0).stamp.tick;
        while p.running() {
            inputs.wait(Duration::from_millis(20))?;
            inputs.drain_into(&mut rec)?;
            let flushed = rec.flush_if_due()?;
            let now = rec.progress(now_ns());
            if now.stamp.tick != recorded || flushed {
                recorded = now.stamp.tick;
                progress.send(now)?;
            }
        }
        // `float up` stops the recorder last: what is left in the buffers is the end.
        inputs.drain_into(&mut rec)?;
        rec.finish()?;
        if let Some(g) = rec.gap() {
            eprintln!("recorder: restarted; {g}");
        }
        progress.send(rec.progress(now_ns()))?;
        p.set_health(HealthState::Stopped, &rec.stop_line())?;
        Ok(())
    })
}
