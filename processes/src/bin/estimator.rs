//! Estimator process: bulb positions, encoder counts, the commanded thrust and the
//! supervisor's announced events in; estimates of X and rates of RS, MS, AS out.
//!
//! Wakes on each bulb sample (tick k). The encoder frame of tick k was published by the
//! hardware before its PSD frame, so it is already buffered; the valve command and the
//! supervisor status of tick k-1 arrived before the hardware advanced to tick k, so the
//! inputs of every update are fixed by the tick: lockstep runs are deterministic.
//!
//! Started again by `float up` after a crash (`--restarted 1`), it knows nothing of the
//! run: it publishes invalid estimates (the supervisor holds) until the supervisor's
//! membership arrives, then fixes every unit from its bulbs with its rates unknown. Its
//! record (`estimates.csv`, with the running counts of lost and outlying bulbs) is flushed
//! every tick; a restarted process appends to it.

use std::time::Duration;

use float_processes::estimator::Estimator;
use float_shared::ipc::{self, health_state, HealthPub, ProcArgs, RigNode, TickLog, TickRecord};
use float_shared::rig::RigConfig;
use float_shared::scenario::Scenario;
use float_shared::wire::{
    services, Bulbs, EncoderFrame, Estimate, Membership, SupervisorStatus, ValveCommand,
};

fn main() {
    ipc::die_with_parent();
    ipc::install_termination_handler();
    let args = ProcArgs::parse("estimator");
    if let Err(e) = run(&args) {
        eprintln!("estimator: {e:#}");
        std::process::exit(1);
    }
}

fn run(args: &ProcArgs) -> anyhow::Result<()> {
    let rig = RigConfig::from_file(&args.rig).map_err(anyhow::Error::msg)?;
    let sc = Scenario::from_file(&rig.resolve(&rig.scenario)).map_err(anyhow::Error::msg)?;
    let mut est = Estimator::from_rig(&sc, &rig);
    let restarted = args.extra.iter().any(|(k, v)| k == "restarted" && v == "1");
    if restarted {
        est.cold_start();
    }
    let node = RigNode::for_process(&rig, "estimator")?;
    let mut ticks = TickLog::create(&rig, args.run_dir.as_deref(), "estimator")?;
    let bulbs = node.subscriber::<Bulbs>(services::BULBS)?;
    let encoders = node.reader::<EncoderFrame>(services::HW_ENCODERS)?;
    let valves = node.reader::<ValveCommand>(services::HW_VALVES)?;
    let status = node.reader::<SupervisorStatus>(services::SUPERVISOR)?;
    let membership = node.reader::<Membership>(services::MEMBERSHIP)?;
    let state = node.publisher::<Estimate>(services::STATE)?;
    let mut health = HealthPub::new(&node, "estimator", 10)?;
    // The estimates, for evaluation against the plant's ground truth.
    let mut record = match &args.run_dir {
        Some(d) => {
            use std::io::Write;
            let p = d.join("estimates.csv");
            // A restarted estimator appends to the record of the run.
            let file = float_shared::output::record_file(&p, restarted)?;
            let empty = file.metadata()?.len() == 0;
            let mut f = std::io::BufWriter::new(file);
            if empty {
                let mut h = String::from("t,tick,valid");
                for s in ["rs", "ms", "as"] {
                    for c in ["x", "y", "theta", "vx", "vy", "omega", "sx", "sy", "stheta"] {
                        h += &format!(",{s}_{c}");
                    }
                }
                h += ",bulbs_lost,outliers";
                writeln!(f, "{h}")?;
            }
            Some(f)
        }
        None => None,
    };
    health.set(health_state::READY, "waiting for bulbs")?;
    let mut last: Option<u64> = None;
    let mut members_rejected = 0u64;
    while !ipc::termination_requested() {
        if !bulbs.wait(Duration::from_millis(100))? {
            continue;
        }
        while let Some(b) = bulbs.try_recv()? {
            let t0 = ipc::now_ns();
            if let Some(l) = last {
                if b.stamp.tick <= l {
                    health.health.stale += 1;
                    continue;
                }
                health.health.gaps += b.stamp.tick - l - 1;
            }
            last = Some(b.stamp.tick);
            // The newest membership is the one that holds.
            if let Some(m) = membership.drain()?.pop() {
                match est.take_membership(&m) {
                    Ok(true) => {
                        eprintln!(
                            "estimator: took the supervisor's membership at tick {} (event {})",
                            b.stamp.tick, m.event_seq
                        );
                        health.set(health_state::RUNNING, "membership from the supervisor")?;
                    }
                    Ok(false) => {}
                    Err(e) => {
                        members_rejected += 1;
                        eprintln!("estimator: membership rejected: {e}");
                    }
                }
            }
            for s in status.drain()? {
                if !est.awaits_membership() {
                    est.set_supervisor(&s);
                }
            }
            for v in valves.drain()? {
                if v.stamp.tick < b.stamp.tick {
                    est.set_valves(&v);
                }
            }
            for e in encoders.drain()? {
                est.set_encoders(&e);
            }
            let mut out = est.update(&b);
            out.stamp.sent_ns = ipc::now_ns();
            state.send(out)?;
            if let Some(f) = record.as_mut() {
                use std::io::Write;
                write!(
                    f,
                    "{},{},{}",
                    out.stamp.tick_ns as f64 * 1e-9,
                    out.stamp.tick,
                    out.valid
                )?;
                for i in 0..3 {
                    for v in out.x[i].iter().chain(out.xd[i].iter()) {
                        write!(f, ",{v}")?;
                    }
                    for v in &out.var[i][..3] {
                        write!(f, ",{}", v.sqrt())?;
                    }
                }
                let c = est.counters();
                writeln!(f, ",{},{}", c.bulbs_lost, c.outliers)?;
                f.flush()?;
            }
            let c = *est.counters();
            let h = &mut health.health;
            h.stamp = b.stamp;
            h.cycles += 1;
            h.rejected = c.rejected + c.outliers + c.encoder_rejected + members_rejected;
            h.compute_ns = ipc::now_ns() - t0;
            h.state = health_state::RUNNING;
            ticks.push(&TickRecord {
                tick: b.stamp.tick,
                due_ns: 0,
                start_ns: t0,
                recv_ns: t0,
                sent_ns: out.stamp.sent_ns,
                compute_ns: out.stamp.sent_ns - t0,
            })?;
            health.tick()?;
        }
    }
    ticks.flush()?;
    if let Some(mut f) = record {
        use std::io::Write;
        f.flush()?;
    }
    health.set(health_state::STOPPED, "stopped")?;
    Ok(())
}
