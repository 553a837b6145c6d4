//! Estimator process: bulb positions, encoder counts, the commanded thrust and the
//! supervisor's announced events in; estimates of X and rates of RS, MS, AS out.
//!
//! Wakes on each bulb sample (tick k). The encoder frame of tick k was published by the
//! hardware before its PSD frame, so it is already buffered; the valve command and the
//! supervisor status of tick k-1 arrived before the hardware advanced to tick k, so the
//! inputs of every update are fixed by the tick: lockstep runs are deterministic.
//!
//! Started again by `float up` after a crash (`--restarted`), it knows nothing of the
//! run: it publishes invalid estimates (the supervisor holds) until the supervisor's
//! membership arrives, then fixes every unit from its bulbs with its rates unknown. Its
//! record (`estimates.csv`, with the running counts of lost and outlying bulbs) is flushed
//! every tick; a restarted process appends to it.

use std::io::Write;
use std::process::ExitCode;

use float_processes::estimator::Estimator;
use float_shared::rig::runner::{self, Cycle, NoExtra, Take};
use float_shared::rig::sys::now_ns;
use float_shared::wire::{topics, Estimate, HealthState};

fn main() -> ExitCode {
    runner::run::<NoExtra>("estimator", "estimator", "estimator", |p| {
        let mut est = Estimator::from_rig(&p.scenario, &p.rig);
        if p.args.restarted {
            est.cold_start();
        }
        let bulbs = p.node.subscriber(&topics::BULBS)?;
        let encoders = p.node.reader(&topics::HW_ENCODERS)?;
        let valves = p.node.reader(&topics::HW_VALVES)?;
        let status = p.node.reader(&topics::SUPERVISOR)?;
        let membership = p.node.reader(&topics::MEMBERSHIP)?;
        let state = p.node.publisher(&topics::STATE)?;
        // The estimates, for evaluation against the plant's ground truth.
        let mut record = match &p.args.run_dir {
            Some(d) => Some(open_record(&d.join("estimates.csv"), p.args.restarted)?),
            None => None,
        };
        p.set_health(HealthState::Ready, "waiting for bulbs")?;
        let mut members_rejected = 0u64;
        p.run_on(&bulbs, Take::Each, |p, b| {
            // The newest membership is the one that holds.
            if let Some(m) = membership.latest()? {
                match est.take_membership(&m) {
                    Ok(true) => {
                        eprintln!(
                            "estimator: took the supervisor's membership at tick {} (event {})",
                            b.stamp.tick, m.event_seq
                        );
                        p.set_health(HealthState::Running, "membership from the supervisor")?;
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
            let mut out = est.update(b);
            out.stamp.sent_ns = now_ns();
            state.send(out)?;
            if let Some(f) = record.as_mut() {
                write_row(f, &out, &est)?;
            }
            let c = *est.counters();
            p.health.rejected = c.rejected + c.outliers + c.encoder_rejected + members_rejected;
            Ok(Cycle::sent(out.stamp.sent_ns))
        })
    })
}

/// Opens `estimates.csv`: a restarted estimator appends to the record of the run.
fn open_record(
    path: &std::path::Path,
    restarted: bool,
) -> std::io::Result<std::io::BufWriter<std::fs::File>> {
    let file = float_shared::output::record_file(path, restarted)?;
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
    Ok(f)
}

/// One row of `estimates.csv`, flushed.
fn write_row(f: &mut impl Write, out: &Estimate, est: &Estimator) -> std::io::Result<()> {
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
    f.flush()
}
