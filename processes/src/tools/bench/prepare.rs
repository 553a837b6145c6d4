//! The preparation of `float bench`: the options and the rig file checked, and the two
//! rig files derived from the user's (`bench_rig.toml`, the realtime rig with `[timing]
//! record = true`; `lockstep_rig.toml`, the lockstep run), checked as the processes will
//! check them, then written into the bench's folder.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use float_shared::records::folder;
use float_shared::rig::processes::Role;
use float_shared::rig::{sys, WaitMode};
use float_shared::rig::{Boundary, Placement, RigConfig};

use super::{BenchOptions, Prepared};
use crate::tools::up;

/// `p` made absolute (as given when that fails).
fn abs_string(p: &Path) -> String {
    std::fs::canonicalize(p)
        .unwrap_or_else(|_| p.to_path_buf())
        .display()
        .to_string()
}

/// Checks the options and the rig file and derives the bench's rig files; errors are bad
/// input (exit code 2).
pub fn prepare(opts: &BenchOptions) -> Result<Prepared, String> {
    let file = opts.rig.display().to_string();
    let (rig, _) = up::check(&opts.rig).map_err(|e| e.to_string())?;
    let rate = check_options(opts, &rig, &file)?;
    let mut notes = Vec::new();
    let physics = physics_rate(&rig, rate, &mut notes);
    let base = base_table(opts, &rig, &file)?;
    let wait = opts.wait.unwrap_or(rig.timing.wait);
    let fifo = opts.fifo.unwrap_or(rig.timing.fifo_priority);
    let placement_value = match &opts.placement {
        Some(p) => toml::Value::String(p.clone()),
        None => match &rig.timing.placement {
            Placement::Named(s) => toml::Value::String(s.clone()),
            Placement::Cpus(v) => {
                toml::Value::Array(v.iter().map(|c| toml::Value::Integer(*c)).collect())
            }
        },
    };
    let placement_text = match &placement_value {
        toml::Value::String(s) => s.clone(),
        v => v.to_string(),
    };
    let timing = |record: bool| timing_table(&rig, wait, &placement_value, fifo, record);
    let mut realtime = base.clone();
    realtime.insert("clock".into(), toml::Value::String("realtime".into()));
    realtime.insert("control_rate_hz".into(), toml::Value::Float(rate));
    realtime.insert("physics_rate_hz".into(), toml::Value::Float(physics));
    realtime.insert("timing".into(), timing(true));
    fit_min_on(&rig, rate, &mut realtime, &mut notes);
    let split = match opts.split {
        true => {
            let plan = super::split::plan(&rig, &opts.via, &file)?;
            bridge_timing(&rig, &plan, &mut realtime);
            Some(plan)
        }
        false if !opts.via.is_empty() => return Err("--via needs --split".into()),
        false => None,
    };
    let mut lockstep = base;
    lockstep.insert("clock".into(), toml::Value::String("lockstep".into()));
    lockstep.insert("timing".into(), timing(false));
    // Both must be valid rig files: check them as the processes will.
    let mut rt = check_derived(opts, &file, &realtime, "bench")?;
    check_derived(opts, &file, &lockstep, "lockstep")?;
    rt.ipc = rig.ipc.clone();
    if let Some(plan) = &split {
        // Each host's side as `float up --host` will check it.
        for h in &plan.hosts {
            up::check_on(&opts.rig, Some(h)).map_err(|e| e.to_string())?;
        }
    }
    let allowed = sys::allowed_cpus();
    let cpus = rt.timing.placement.resolve(&allowed).map_err(|e| e.0)?;
    Ok(Prepared {
        opts: opts.clone(),
        rig: rt,
        realtime,
        lockstep,
        rate,
        physics,
        wait,
        spin_us: rig.timing.hybrid_spin_us,
        placement_text,
        cpus,
        allowed,
        notes,
        split,
    })
}

/// The options' ranges, the output folder and the boundary; returns the control rate.
fn check_options(opts: &BenchOptions, rig: &RigConfig, file: &str) -> Result<f64, String> {
    if let Some(o) = &opts.out {
        folder::check(o, folder::Kind::Bench).map_err(|e| e.to_string())?;
    }
    if rig.boundary != Boundary::Plant {
        return Err(format!(
            "{file}: boundary.source: float bench runs the emulated plant (got {:?})",
            rig.boundary
        ));
    }
    if !(opts.duration.is_finite() && opts.duration > 0.0 && opts.duration <= 3600.0) {
        return Err(format!(
            "--duration must be within 0..3600 s (got {})",
            opts.duration
        ));
    }
    if let Some(b) = opts.baseline_duration {
        if !(b.is_finite() && b > 0.0 && b <= 3600.0) {
            return Err(format!(
                "--baseline-duration must be within 0..3600 s (got {b})"
            ));
        }
    }
    if !(opts.stall_us.is_finite() && opts.stall_us > 0.0) {
        return Err(format!("--stall-us must be > 0 (got {})", opts.stall_us));
    }
    let rate = opts.rate.unwrap_or(rig.control_rate_hz);
    if !(rate.is_finite() && rate > 0.0 && rate <= 20_000.0) {
        return Err(format!("--rate must be within 0..20000 Hz (got {rate})"));
    }
    Ok(rate)
}

/// The physics rate: the rig file's physics steps per tick at `rate` (at the rig's own
/// rate its `physics_rate_hz`; at `--rate 1000` on the shipped rig, 10 kHz), with a note
/// when it differs from the file's.
fn physics_rate(rig: &RigConfig, rate: f64, notes: &mut Vec<String>) -> f64 {
    let substeps = (rig.physics_rate_hz / rig.control_rate_hz).round().max(1.0);
    let p = rate * substeps;
    if (p - rig.physics_rate_hz).abs() > 1e-9 * p {
        notes.push(format!(
            "the plant integrates at {p} Hz: the rig file's {substeps} physics steps a tick"
        ));
    }
    p
}

/// The user's rig file with its scenario and PSD calibration as absolute paths (the
/// derived files are written elsewhere).
fn base_table(opts: &BenchOptions, rig: &RigConfig, file: &str) -> Result<toml::Table, String> {
    let text = std::fs::read_to_string(&opts.rig).map_err(|e| format!("{file}: {e}"))?;
    let mut base: toml::Table = text.parse().map_err(|e| format!("{file}: {e}"))?;
    base.insert(
        "scenario".into(),
        toml::Value::String(abs_string(&rig.resolve(&rig.scenario))),
    );
    // The domain as resolved (the iceoryx2 file's prefix when the rig names none), and
    // the iceoryx2 file the rig found beside it, which the derived files are not.
    base.insert("domain".into(), toml::Value::String(rig.domain.clone()));
    if let Some(f) = &rig.iceoryx2 {
        base.insert("iceoryx2".into(), toml::Value::String(abs_string(f)));
    }
    // A `[[process]]` command given as a path is relative to the rig file.
    if let Some(toml::Value::Array(list)) = base.get_mut("process") {
        for e in list.iter_mut() {
            if let Some(toml::Value::String(c)) = e.get_mut("command") {
                if c.contains('/') {
                    *c = abs_string(&rig.resolve(Path::new(c.as_str())));
                }
            }
        }
    }
    // A split rig's certificates, keys and CA are relative to the rig file too.
    if let Some(toml::Value::Table(b)) = base.get_mut("bridge") {
        let abs_in = |t: &mut toml::Table, k: &str| {
            if let Some(toml::Value::String(p)) = t.get_mut(k) {
                *p = abs_string(&rig.resolve(Path::new(p.as_str())));
            }
        };
        if let Some(toml::Value::Table(tls)) = b.get_mut("tls") {
            abs_in(tls, "ca");
        }
        if let Some(toml::Value::Table(hosts)) = b.get_mut("hosts") {
            for (_, h) in hosts.iter_mut() {
                if let toml::Value::Table(h) = h {
                    abs_in(h, "cert");
                    abs_in(h, "key");
                }
            }
        }
    }
    let psd = base
        .entry("psd")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let toml::Value::Table(t) = psd {
        t.insert(
            "calibration".into(),
            toml::Value::String(abs_string(&rig.resolve(&rig.psd.calibration))),
        );
    }
    Ok(base)
}

/// The `[timing]` table of a derived rig file.
fn timing_table(
    rig: &RigConfig,
    wait: WaitMode,
    placement_value: &toml::Value,
    fifo: u8,
    record: bool,
) -> toml::Value {
    let mut t = toml::Table::new();
    t.insert("wait".into(), toml::Value::String(wait.name().into()));
    t.insert(
        "hybrid_spin_us".into(),
        toml::Value::Float(rig.timing.hybrid_spin_us),
    );
    t.insert(
        "hybrid_lead_us".into(),
        toml::Value::Float(rig.timing.hybrid_lead_us),
    );
    t.insert("placement".into(), placement_value.clone());
    t.insert("record".into(), toml::Value::Boolean(record));
    t.insert(
        "fifo_priority".into(),
        toml::Value::Integer(i64::from(fifo)),
    );
    t.insert(
        "lock_memory".into(),
        toml::Value::Boolean(fifo > 0 || rig.timing.lock_memory),
    );
    if fifo > 0 && !rig.timing.priorities.is_empty() {
        let own = rig
            .timing
            .priorities
            .iter()
            .map(|(k, v)| (k.clone(), toml::Value::Integer(i64::from(*v))))
            .collect::<toml::Table>();
        t.insert("priorities".into(), toml::Value::Table(own));
    }
    toml::Value::Table(t)
}

/// A split rig's realtime run: the tick records of the stages away from the recorder's
/// host cross to it too (`float/<stage>/timing` added to `[bridge] services`).
fn bridge_timing(rig: &RigConfig, plan: &super::split::SplitPlan, realtime: &mut toml::Table) {
    let list = rig.process_list();
    let Some(rec) = list.iter().find(|e| e.role == Role::Recorder) else {
        return;
    };
    let Some(toml::Value::Table(b)) = realtime.get_mut("bridge") else {
        return;
    };
    let services = b
        .entry("services")
        .or_insert_with(|| toml::Value::Array(Vec::new()));
    let toml::Value::Array(services) = services else {
        return;
    };
    for (i, p) in float_shared::rig::PIPELINE.iter().enumerate() {
        let name = float_shared::wire::services::timing(p);
        let listed = services.iter().any(|v| match v {
            toml::Value::String(s) => *s == name,
            toml::Value::Table(t) => t.get("name").and_then(|n| n.as_str()) == Some(&name),
            _ => false,
        });
        if plan.stage_host[i] != rec.host && !listed {
            services.push(toml::Value::String(name));
        }
    }
}

/// An actuator minimum on-time that does not fit in the period becomes a fifth of it
/// (with a note).
fn fit_min_on(rig: &RigConfig, rate: f64, realtime: &mut toml::Table, notes: &mut Vec<String>) {
    let period_ms = 1e3 / rate;
    if rig.actuator.min_on_ms >= period_ms {
        let m = 0.2 * period_ms;
        notes.push(format!(
            "actuator.min_on_ms {} ms does not fit in the {period_ms} ms period: {m} ms",
            rig.actuator.min_on_ms
        ));
        let a = realtime
            .entry("actuator")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if let toml::Value::Table(t) = a {
            t.insert("min_on_ms".into(), toml::Value::Float(m));
        }
    }
}

/// A derived rig file parsed and validated as the processes will; its problems name the
/// user's file (and `--placement` where that option set it).
fn check_derived(
    opts: &BenchOptions,
    file: &str,
    t: &toml::Table,
    what: &str,
) -> Result<RigConfig, String> {
    let cfg: RigConfig = toml::from_str(&toml::to_string(t).map_err(|e| e.to_string())?)
        .map_err(|e| format!("{file} ({what} derivation): {e}"))?;
    let p = cfg.validate();
    if p.is_empty() {
        Ok(cfg)
    } else {
        Err(p
            .iter()
            .map(|m| {
                let m = match &opts.placement {
                    Some(_) => m.replace("timing.placement", "--placement"),
                    None => m.clone(),
                };
                format!("{file} ({what}): {m}")
            })
            .collect::<Vec<_>>()
            .join("\n"))
    }
}

/// Writes the derived rig files into the bench's folder; returns their paths (realtime,
/// lockstep).
pub(super) fn write_rig_files(pr: &Prepared, dir: &Path) -> Result<(PathBuf, PathBuf)> {
    let rt_rig = dir.join("bench_rig.toml");
    write_rig(&rt_rig, &pr.realtime, "the realtime rig of the bench")?;
    let lk_rig = dir.join("lockstep_rig.toml");
    write_rig(&lk_rig, &pr.lockstep, "the lockstep run of the bench")?;
    Ok((rt_rig, lk_rig))
}

/// Writes one rig file, with a comment saying what it is.
fn write_rig(path: &Path, t: &toml::Table, what: &str) -> Result<()> {
    let text = format!(
        "# Written by float bench: {what}.\n{}",
        toml::to_string(t).map_err(|e| anyhow::anyhow!("{e}"))?
    );
    std::fs::write(path, text).with_context(|| path.display().to_string())
}
