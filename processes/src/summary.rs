//! The `summary.toml` of a run folder: outcome, final placement errors, final table rates
//! against the strategy, timing figures, how each process ended.

use std::fmt::Write as _;
use std::path::Path;

use float_shared::geom::{wrap_angle, Pose};
use float_shared::rig::RigConfig;
use float_shared::scenario::{Scenario, Step};
use float_shared::wire::Health;

/// The rows of one time of a bodies-format CSV: name and `[mass, inertia, x, y, theta,
/// vx, vy, omega]`.
pub type Rows = Vec<(String, [f64; 8])>;

/// The last time of a bodies-format CSV (`t,name,mass,inertia,x,y,theta,vx,vy,omega`) and
/// its rows.
pub fn last_rows(path: &Path) -> anyhow::Result<(f64, Rows)> {
    let text =
        std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut t_last = f64::NAN;
    let mut rows: Rows = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 10 {
            continue;
        }
        let Ok(t) = f[0].parse::<f64>() else { continue };
        if t != t_last {
            t_last = t;
            rows.clear();
        }
        let mut v = [0.0; 8];
        for (i, x) in f[2..].iter().enumerate() {
            v[i] = x.parse().unwrap_or(f64::NAN);
        }
        rows.push((f[1].to_string(), v));
    }
    Ok((t_last, rows))
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The supervisor finished the scenario.
    Done,
    /// The supervisor stopped on an error.
    Failed(String),
    /// A process died (name, how).
    Died(String, String),
    /// Ctrl-C or SIGTERM.
    Interrupted,
    /// The wall-time limit passed.
    TimedOut,
}

/// Writes `text` to `path`, creating it, synced to disk.
fn write_text(path: &Path, text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::fs::File::create(path)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()
}

/// Writes `summary.toml` into `dir` and returns a human-readable version.
#[allow(clippy::too_many_arguments)]
pub fn write(
    dir: &Path,
    sc: &Scenario,
    rig: &RigConfig,
    outcome: &Outcome,
    wall: f64,
    exits: &[(String, String)],
    restarts: &[(String, String)],
    healths: &[(String, Health)],
) -> anyhow::Result<String> {
    let mut t = String::new();
    let (oc, detail) = match outcome {
        Outcome::Done => ("done", String::new()),
        Outcome::Failed(m) => ("failed", m.clone()),
        Outcome::Died(n, how) => ("died", format!("{n}: {how}")),
        Outcome::Interrupted => ("interrupted", String::new()),
        Outcome::TimedOut => ("timed_out", String::new()),
    };
    writeln!(t, "outcome = {oc:?}")?;
    writeln!(t, "detail = {detail:?}")?;
    writeln!(t, "scenario = {:?}", sc.name)?;
    writeln!(t, "clock = {:?}", format!("{:?}", rig.clock).to_lowercase())?;
    writeln!(t, "wall_s = {wall}")?;
    let bodies = dir.join("bodies.csv");
    let mut sim_t = 0.0;
    if bodies.exists() {
        let (tl, rows) = last_rows(&bodies)?;
        sim_t = tl;
        let get = |n: &str| rows.iter().find(|(m, _)| m == n).map(|(_, v)| *v);
        writeln!(t, "sim_s = {tl}")?;
        writeln!(t, "real_time_factor = {}", tl / wall.max(1e-9))?;
        // Placement: each PDR's part against its slot on the assembly table.
        writeln!(t, "\n[placement]")?;
        let ast = sc.model.table(float_shared::model::TableId::Assembly);
        for st in &sc.steps {
            if let Step::PDR { part, slot, .. } = st {
                let name = slot.strip_prefix("AS:").unwrap_or(slot);
                let (Some(w), Some(a), Some(k)) = (get(part), get("AS"), ast.slot_index(name))
                else {
                    continue;
                };
                let frame = Pose::new(a[2], a[3], a[4]).compose(&Pose {
                    p: -ast.com,
                    theta: 0.0,
                });
                let target = frame.compose(&ast.slots[k].pose);
                let dp = ((w[2] - target.p.x).powi(2) + (w[3] - target.p.y).powi(2)).sqrt();
                let da = wrap_angle(w[4] - target.theta).abs().to_degrees();
                writeln!(
                    t,
                    "{part} = {{ slot = {name:?}, error_m = {dp}, error_deg = {da} }}"
                )?;
            }
        }
    }
    let systems = dir.join("systems.csv");
    if systems.exists() {
        let (_, rows) = last_rows(&systems)?;
        let get = |n: &str| rows.iter().find(|(m, _)| m == n).map(|(_, v)| *v);
        writeln!(t, "\n[final_rates]")?;
        let mut want_ms = None;
        let mut want_as = None;
        for st in &sc.steps {
            match st {
                Step::PDK { ms_rates, .. } => want_ms = Some(*ms_rates),
                Step::PDR { as_rates, .. } => want_as = Some(*as_rates),
                _ => {}
            }
        }
        for (sys, want) in [("MS", want_ms), ("AS", want_as)] {
            let (Some(v), Some(w)) = (get(sys), want) else {
                continue;
            };
            let dv = ((v[5] - w[0]).powi(2) + (v[6] - w[1]).powi(2)).sqrt();
            let dw = (v[7] - w[2]).abs().to_degrees();
            writeln!(
                t,
                "{sys} = {{ vx = {}, vy = {}, omega_deg = {}, want = [{}, {}, {}], error_mps = {dv}, error_degps = {dw} }}",
                v[5],
                v[6],
                v[7].to_degrees(),
                w[0],
                w[1],
                w[2].to_degrees()
            )?;
        }
    }
    writeln!(t, "\n[processes]")?;
    // The order they were stopped in (the supervisor first, the hardware last).
    let order: Vec<String> = exits.iter().map(|(n, _)| format!("{n:?}")).collect();
    writeln!(t, "stop_order = [{}]", order.join(", "))?;
    for (n, how) in exits {
        let h = healths
            .iter()
            .find(|(m, _)| m == n)
            .map(|(_, h)| *h)
            .unwrap_or_default();
        writeln!(
            t,
            "{n} = {{ exit = {how:?}, cycles = {}, missed_deadlines = {}, gaps = {}, stale = {}, rejected = {}, last_compute_ns = {} }}",
            h.cycles, h.missed_deadlines, h.gaps, h.stale, h.rejected, h.compute_ns
        )?;
    }
    writeln!(t, "\n[restarts]")?;
    writeln!(t, "count = {}", restarts.len())?;
    for (i, (n, how)) in restarts.iter().enumerate() {
        writeln!(t, "r{i} = {{ process = {n:?}, died = {how:?} }}")?;
    }
    let _ = sim_t;
    write_text(&dir.join("summary.toml"), &t)?;
    Ok(format!(
        "summary ({}):\n{t}",
        dir.join("summary.toml").display()
    ))
}
