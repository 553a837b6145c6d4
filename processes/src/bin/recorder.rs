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
use float_processes::stages::recorder::Recorder;
use float_shared::rig::runner::{self, NoExtra};
use float_shared::rig::sys::now_ns;
use float_shared::rig::PIPELINE;
use float_shared::wire::{topics, HealthState};

fn main() -> ExitCode {
    runner::run::<NoExtra>("recorder", "recorder", "recorder", |p| {
        let dir = p
            .args
            .run_dir
            .clone()
            .context("the recorder needs a run folder (--run-dir)")?;
        let sc_path = p.rig.resolve(&p.rig.scenario);
        let sc_text = std::fs::read_to_string(&sc_path)
            .with_context(|| format!("reading {}", sc_path.display()))?;
        // Off the control path: on a shared core every control process goes first.
        float_shared::rig::sys::lower_priority(10)?;
        if let Some(b) = p.rig.recorder.max_file_bytes {
            float_shared::rig::sys::limit_file_size(b)?;
        }
        let mut rec = Recorder::create(&dir, &p.scenario, &sc_text, &p.rig, p.args.restarted)?;
        let n = &p.node;
        let plant_tick = n.subscriber(&topics::PLANT_TICK)?;
        let (psd, enc) = (n.reader(&topics::HW_PSD)?, n.reader(&topics::HW_ENCODERS)?);
        let (valves, servos) = (n.reader(&topics::HW_VALVES)?, n.reader(&topics::HW_SERVOS)?);
        let (bulbs, state) = (n.reader(&topics::BULBS)?, n.reader(&topics::STATE)?);
        let (command, status) = (n.reader(&topics::COMMAND)?, n.reader(&topics::SUPERVISOR)?);
        let membership = n.reader(&topics::MEMBERSHIP)?;
        let truth = n.reader(&topics::TRUTH)?;
        let (events, log) = (
            n.reader(&topics::PLANT_EVENTS)?,
            n.reader(&topics::STEP_LOG)?,
        );
        let mut health = Vec::new();
        let mut timing = Vec::new();
        for name in PIPELINE {
            health.push(n.reader(&topics::health(name))?);
            timing.push(n.reader(&topics::timing(name))?);
        }
        if p.args.restarted {
            // The plant's tick now: a lockstep plant must not wait for the ticks the
            // recorder that died had not recorded (they are the gap).
            let plant = n.reader(&topics::health("plant"))?;
            let t0 = std::time::Instant::now();
            while t0.elapsed() < Duration::from_millis(200) {
                if let Some(h) = plant.latest()? {
                    rec.resume_at(h.stamp.tick);
                    break;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        let progress = n.publisher(&topics::RECORDER)?;
        progress.send(rec.progress(now_ns()))?;
        p.set_health(HealthState::Ready, "recording")?;
        let mut ticks = Vec::new();
        let mut drain = |rec: &mut Recorder| -> anyhow::Result<()> {
            // The plant's tick records first: what every process published for a tick
            // came before its tick record, so it is in the buffers drained next.
            plant_tick.drain_into(&mut ticks)?;
            macro_rules! take {
                ($sub:expr, $f:ident) => {
                    while let Some(s) = $sub.try_recv()? {
                        rec.$f(&s, now_ns())?;
                    }
                };
            }
            take!(enc, encoders);
            take!(psd, psd);
            take!(truth, truth);
            take!(bulbs, bulbs);
            take!(state, estimate);
            take!(status, status);
            take!(command, command);
            take!(membership, membership);
            take!(log, step_log);
            take!(valves, valves);
            take!(servos, servos);
            take!(events, plant_event);
            for (i, (h, t)) in health.iter().zip(&timing).enumerate() {
                while let Some(s) = h.try_recv()? {
                    rec.health(i, &s, now_ns())?;
                }
                while let Some(s) = t.try_recv()? {
                    rec.timing(i, &s, now_ns())?;
                }
            }
            for t in &ticks {
                rec.plant_tick(t, now_ns())?;
            }
            Ok(())
        };
        let mut recorded = rec.progress(0).stamp.tick;
        while p.running() {
            plant_tick.wait(Duration::from_millis(20))?;
            drain(&mut rec)?;
            let flushed = rec.flush_if_due()?;
            let now = rec.progress(now_ns());
            if now.stamp.tick != recorded || flushed {
                recorded = now.stamp.tick;
                progress.send(now)?;
            }
        }
        // `float up` stops the recorder last: what is left in the buffers is the end.
        drain(&mut rec)?;
        rec.finish()?;
        if let Some(g) = rec.gap() {
            eprintln!(
                "recorder: restarted; {} ticks missing from tick {:?} (t = {:?} s) to tick {} \
                 (t = {:.3} s)",
                g.missing_ticks, g.after_tick, g.after_t, g.resumed_tick, g.resumed_t
            );
        }
        progress.send(rec.progress(now_ns()))?;
        let (samples, lost) = {
            let s = rec.progress(0);
            (s.samples, s.lost)
        };
        p.set_health(
            HealthState::Stopped,
            &format!("recorded {samples} samples ({lost} missing ticks)"),
        )?;
        Ok(())
    })
}
