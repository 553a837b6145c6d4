//! Replay source: a second implementation of the hardware boundary that plays a recorded
//! boundary log back into the pipeline.
//!
//! For each recorded tick it publishes the encoder frame and then the PSD frame (as the
//! plant does), waits for the live actuation of that tick (lockstep), and compares it
//! with the recorded one. It writes `replay.csv` (per tick: whether valves and servos
//! matched) and `replay_summary.toml` into the run folder and exits 0 at the end of the
//! log. It reports its health as `plant`, the name of the boundary.

use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::time::{Duration, Instant};

use anyhow::Context;
use float_shared::boundary::{self, Record};
use float_shared::ipc::{self, health_state, HealthPub, ProcArgs, RigNode};
use float_shared::rig::{Boundary, RigConfig};
use float_shared::wire::{services, EncoderFrame, PsdFrame, ServoCommand, ValveCommand};

fn main() {
    ipc::die_with_parent();
    ipc::install_termination_handler();
    let args = ProcArgs::parse("replay");
    if let Err(e) = run(&args) {
        eprintln!("replay: {e:#}");
        std::process::exit(1);
    }
}

#[derive(Default)]
struct TickRecs {
    psd: Option<PsdFrame>,
    enc: Option<EncoderFrame>,
    valves: Option<ValveCommand>,
    servos: Option<ServoCommand>,
}

fn same_valves(a: &ValveCommand, b: &ValveCommand) -> bool {
    a.on_ns == b.on_ns && a.safe == b.safe && a.stamp.tick == b.stamp.tick
}

fn same_servos(a: &ServoCommand, b: &ServoCommand) -> bool {
    a.q_set == b.q_set
        && a.qd_ff == b.qd_ff
        && a.hold == b.hold
        && a.prismatic == b.prismatic
        && a.gripper == b.gripper
}

fn run(args: &ProcArgs) -> anyhow::Result<()> {
    let rig = RigConfig::from_file(&args.rig).map_err(anyhow::Error::msg)?;
    let log_path = match (&rig.boundary, args.get("log")) {
        (_, Some(l)) => std::path::PathBuf::from(l),
        (Boundary::Replay { log }, None) => rig.resolve(log),
        _ => {
            anyhow::bail!("no log: set boundary.source = \"replay\" with log = ..., or pass --log")
        }
    };
    let recs =
        boundary::read(&log_path).map_err(|e| anyhow::anyhow!("{}: {e}", log_path.display()))?;
    let mut ticks: BTreeMap<u64, TickRecs> = BTreeMap::new();
    for r in recs {
        let e = ticks.entry(r.tick()).or_default();
        match r {
            Record::Psd(x) => e.psd = Some(x),
            Record::Encoders(x) => e.enc = Some(x),
            Record::Valves(x) => e.valves = Some(x),
            Record::Servos(x) => e.servos = Some(x),
        }
    }
    // The replay source stands where the plant stands: its CPU and wait strategy.
    let node = RigNode::for_process(&rig, "plant")?;
    let psd = node.publisher::<PsdFrame>(services::HW_PSD)?;
    let enc = node.publisher::<EncoderFrame>(services::HW_ENCODERS)?;
    let valves_sub = node.subscriber::<ValveCommand>(services::HW_VALVES)?;
    let servos_sub = node.reader::<ServoCommand>(services::HW_SERVOS)?;
    let mut health = HealthPub::new(&node, "plant", 10)?;
    health.set(
        health_state::RUNNING,
        &format!("replaying {} ticks of {}", ticks.len(), log_path.display()),
    )?;
    let mut out = match &args.run_dir {
        Some(d) => {
            let p = d.join("replay.csv");
            let mut f =
                BufWriter::new(std::fs::File::create(&p).with_context(|| p.display().to_string())?);
            writeln!(f, "tick,valves_match,servos_match")?;
            Some(f)
        }
        None => None,
    };
    let timeout = Duration::from_secs_f64(rig.lockstep_timeout_ms * 1e-3);
    let (mut n, mut bad_v, mut bad_s, mut missing) = (0u64, 0u64, 0u64, 0u64);
    let mut first_bad: Option<u64> = None;
    for (&tick, r) in &ticks {
        if ipc::termination_requested() {
            break;
        }
        let (Some(mut e), Some(mut p)) = (r.enc, r.psd) else {
            continue;
        };
        let now = ipc::now_ns();
        e.stamp.sent_ns = now;
        p.stamp.sent_ns = now;
        enc.send(e)?;
        psd.send(p)?;
        let deadline = Instant::now() + timeout;
        let (mut got_v, mut got_s) = (None, None);
        while got_v.is_none() || got_s.is_none() {
            for s in servos_sub.drain()? {
                if s.stamp.tick == tick {
                    got_s = Some(s);
                }
            }
            for v in valves_sub.drain()? {
                if v.stamp.tick == tick {
                    got_v = Some(v);
                }
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if (got_v.is_some() && got_s.is_some())
                || left.is_zero()
                || ipc::termination_requested()
            {
                break;
            }
            valves_sub.wait(left.min(Duration::from_millis(50)))?;
        }
        n += 1;
        let vm = matches!((&got_v, &r.valves), (Some(a), Some(b)) if same_valves(a, b));
        let sm = matches!((&got_s, &r.servos), (Some(a), Some(b)) if same_servos(a, b));
        if got_v.is_none() || got_s.is_none() {
            missing += 1;
        }
        bad_v += u64::from(!vm);
        bad_s += u64::from(!sm);
        if (!vm || !sm) && first_bad.is_none() {
            first_bad = Some(tick);
        }
        if let Some(f) = out.as_mut() {
            writeln!(f, "{tick},{},{}", u8::from(vm), u8::from(sm))?;
        }
        let h = &mut health.health;
        h.stamp = e.stamp;
        h.cycles += 1;
        h.stale = missing;
        health.tick()?;
    }
    if let Some(mut f) = out {
        f.flush()?;
    }
    if let Some(d) = &args.run_dir {
        let text = format!(
            "log = {:?}\nticks = {n}\nvalves_mismatch = {bad_v}\nservos_mismatch = {bad_s}\nmissing_actuation = {missing}\nfirst_mismatch_tick = {}\n",
            log_path.display().to_string(),
            first_bad.map(|t| t as i64).unwrap_or(-1)
        );
        std::fs::write(d.join("replay_summary.toml"), text)?;
    }
    health.set(
        health_state::STOPPED,
        &format!("replay done: {n} ticks, {bad_v} valve and {bad_s} servo mismatches"),
    )?;
    println!("replay: {n} ticks, {bad_v} valve and {bad_s} servo mismatches, {missing} missing");
    Ok(())
}
