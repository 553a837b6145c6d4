//! The `summary.toml` of a run folder ([`float_shared::records::summary::Summary`]):
//! outcome, final placement errors, final table rates against the strategy, timing
//! figures, how each process ended.

use std::collections::BTreeMap;
use std::path::Path;

use float_shared::geom::{wrap_angle, Pose};
use float_shared::records::summary::{
    FinalRates, Placement, ProcessEnd, Processes, Restart, Restarts, Summary,
};
use float_shared::records::{last_group, BodyRow, BODIES, PLANT_EVENTS, SYSTEMS};
use float_shared::rig::RigConfig;
use float_shared::scenario::{Scenario, Step};
use float_shared::wire::Health;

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

impl Outcome {
    /// The outcome's name in `summary.toml` and its detail.
    fn describe(&self) -> (&'static str, String) {
        match self {
            Outcome::Done => ("done", String::new()),
            Outcome::Failed(m) => ("failed", m.clone()),
            Outcome::Died(n, how) => ("died", format!("{n}: {how}")),
            Outcome::Interrupted => ("interrupted", String::new()),
            Outcome::TimedOut => ("timed_out", String::new()),
        }
    }
}

/// How a run ended, from its `summary.toml` (`outcome` and `detail`); `None` if it
/// names none of [`Outcome`]'s.
pub fn outcome_of(summary: &toml::Table) -> Option<Outcome> {
    let detail = summary
        .get("detail")
        .and_then(|v| v.as_str())
        .unwrap_or_default()
        .to_string();
    Some(match summary.get("outcome")?.as_str()? {
        "done" => Outcome::Done,
        "failed" => Outcome::Failed(detail),
        "died" => {
            let (n, how) = detail.split_once(": ").unwrap_or((detail.as_str(), ""));
            Outcome::Died(n.to_string(), how.to_string())
        }
        "interrupted" => Outcome::Interrupted,
        "timed_out" => Outcome::TimedOut,
        _ => return None,
    })
}

/// Writes `text` to `path`, creating it, synced to disk.
fn write_text(path: &Path, text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::fs::File::create(path)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()
}

/// Each PDR's part against its slot on the assembly table, from the last rows of
/// `bodies.csv`.
fn placements(sc: &Scenario, rows: &[BodyRow]) -> BTreeMap<String, Placement> {
    let get = |n: &str| rows.iter().find(|r| r.name == n);
    let ast = sc.model.table(float_shared::model::TableId::Assembly);
    let mut out = BTreeMap::new();
    for st in &sc.steps {
        let Step::PDR { part, slot, .. } = st else {
            continue;
        };
        let name = slot.strip_prefix("AS:").unwrap_or(slot);
        let (Some(w), Some(a), Some(k)) = (get(part), get("AS"), ast.slot_index(name)) else {
            continue;
        };
        let frame = Pose::new(a.x, a.y, a.theta).compose(&Pose {
            p: -ast.com,
            theta: 0.0,
        });
        let target = frame.compose(&ast.slots[k].pose);
        let error_m = ((w.x - target.p.x).powi(2) + (w.y - target.p.y).powi(2)).sqrt();
        let error_deg = wrap_angle(w.theta - target.theta).abs().to_degrees();
        out.insert(
            part.clone(),
            Placement {
                slot: name.to_string(),
                error_m,
                error_deg,
            },
        );
    }
    out
}

/// The final rates of MS and AS (last rows of `systems.csv`) against the strategy's
/// (the last PDK's `ms_rates`, the last PDR's `as_rates`).
fn final_rates(sc: &Scenario, rows: &[BodyRow]) -> BTreeMap<String, FinalRates> {
    let (mut want_ms, mut want_as) = (None, None);
    for st in &sc.steps {
        match st {
            Step::PDK { ms_rates, .. } => want_ms = Some(*ms_rates),
            Step::PDR { as_rates, .. } => want_as = Some(*as_rates),
            _ => {}
        }
    }
    let mut out = BTreeMap::new();
    for (sys, want) in [("MS", want_ms), ("AS", want_as)] {
        let (Some(v), Some(w)) = (rows.iter().find(|r| r.name == sys), want) else {
            continue;
        };
        out.insert(
            sys.to_string(),
            FinalRates {
                vx: v.vx,
                vy: v.vy,
                omega_deg: v.omega.to_degrees(),
                want: [w[0], w[1], w[2].to_degrees()],
                error_mps: ((v.vx - w[0]).powi(2) + (v.vy - w[1]).powi(2)).sqrt(),
                error_degps: (v.omega - w[2]).abs().to_degrees(),
            },
        );
    }
    out
}

/// The rows of `systems.csv` of MS and AS at the first tick after the robot let go of
/// each for the last time (MS's last pickup, AS's last release, from `plant_events.csv`);
/// none for a table never let go. Streamed (bounded memory).
fn delivered(dir: &Path) -> Result<Vec<BodyRow>, float_shared::records::TableError> {
    let mut last: BTreeMap<String, f64> = BTreeMap::new();
    if PLANT_EVENTS.path(dir).exists() {
        PLANT_EVENTS.for_each(dir, |e, _| {
            if let (Some(table), "pickup" | "release") = (&e.table, e.event.as_str()) {
                if (table == "MS") == (e.event == "pickup") {
                    last.insert(table.clone(), e.t);
                }
            }
            Ok(())
        })?;
    }
    let mut out: Vec<BodyRow> = Vec::new();
    SYSTEMS.for_each(dir, |r, _| {
        if let Some(&t) = last.get(&r.name) {
            if r.t > t + 1e-9 && !out.iter().any(|o| o.name == r.name) {
                out.push(r);
            }
        }
        Ok(())
    })?;
    Ok(out)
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
    let (oc, detail) = outcome.describe();
    let mut summary = Summary {
        outcome: oc.to_string(),
        detail,
        scenario: sc.name.clone(),
        clock: format!("{:?}", rig.clock).to_lowercase(),
        wall_s: wall,
        sim_s: None,
        real_time_factor: None,
        placement: BTreeMap::new(),
        final_rates: BTreeMap::new(),
        delivered_rates: BTreeMap::new(),
        processes: Processes {
            stop_order: exits.iter().map(|(n, _)| n.clone()).collect(),
            each: BTreeMap::new(),
        },
        restarts: Restarts {
            count: restarts.len(),
            each: restarts
                .iter()
                .enumerate()
                .map(|(i, (n, how))| {
                    let r = Restart {
                        process: n.clone(),
                        died: how.clone(),
                    };
                    (format!("r{i}"), r)
                })
                .collect(),
        },
    };
    if BODIES.path(dir).exists() {
        let rows = last_group(&BODIES, dir)?;
        if let Some(t) = rows.first().map(|r| r.t) {
            summary.sim_s = Some(t);
            summary.real_time_factor = Some(t / wall.max(1e-9));
        }
        summary.placement = placements(sc, &rows);
    }
    if SYSTEMS.path(dir).exists() {
        summary.final_rates = final_rates(sc, &last_group(&SYSTEMS, dir)?);
        summary.delivered_rates = final_rates(sc, &delivered(dir)?);
    }
    for (n, how) in exits {
        let h = healths
            .iter()
            .find(|(m, _)| m == n)
            .map(|(_, h)| *h)
            .unwrap_or_default();
        summary.processes.each.insert(
            n.clone(),
            ProcessEnd {
                exit: how.clone(),
                cycles: h.cycles,
                missed_deadlines: h.missed_deadlines,
                gaps: h.gaps,
                stale: h.stale,
                rejected: h.rejected,
                last_compute_ns: h.compute_ns,
            },
        );
    }
    let text = summary.to_toml();
    write_text(&dir.join("summary.toml"), &text)?;
    Ok(format!(
        "summary ({}):\n{text}",
        dir.join("summary.toml").display()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_outcome_reads_back_from_its_summary_fields() {
        for o in [
            Outcome::Done,
            Outcome::Failed("docking missed".into()),
            Outcome::Died("plant".into(), "killed by signal 9".into()),
            Outcome::Interrupted,
            Outcome::TimedOut,
        ] {
            let (name, detail) = o.describe();
            let mut t = toml::Table::new();
            t.insert("outcome".into(), name.into());
            t.insert("detail".into(), detail.into());
            assert_eq!(outcome_of(&t), Some(o));
        }
        let mut t = toml::Table::new();
        t.insert("outcome".into(), "exploded".into());
        assert_eq!(outcome_of(&t), None);
    }
}
