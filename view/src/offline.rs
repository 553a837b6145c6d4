//! Recorded sources: a run (its `run.mcap`, streamed) and a plan's folder (its CSV
//! tables and `scenario.toml`).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use float_processes::tools::mcap_in::{Item, RunReader};
use float_shared::records::{BodyRow, EVENTS, NOZZLES, SYSTEMS as SYSTEMS_TABLE};
use float_shared::rig::PIPELINE;
use float_shared::scenario::Scenario;
use float_shared::wire::{
    services, Bulbs, Estimate, PlantTick, StepLog, SupervisorStatus, TickRecord, Truth,
};

use crate::draw::Drawer;
use crate::scene::Scene;

/// What a source path is.
pub enum Source {
    /// A run's MCAP file.
    Run(PathBuf),
    /// A plan's folder.
    Plan(PathBuf),
}

/// What `path` names: a `.mcap` file, a run folder (it has `run.mcap`), or a plan's
/// folder (it has `bodies.csv`).
pub fn classify(path: &Path) -> Result<Source> {
    if path.is_file() {
        return Ok(Source::Run(path.to_path_buf()));
    }
    if !path.is_dir() {
        bail!("{}: no such file or folder", path.display());
    }
    let mcap = path.join("run.mcap");
    if mcap.is_file() {
        return Ok(Source::Run(mcap));
    }
    if path.join("bodies.csv").is_file() {
        return Ok(Source::Plan(path.to_path_buf()));
    }
    bail!(
        "{}: neither a run folder (no run.mcap) nor a plan's folder (no bodies.csv)",
        path.display()
    )
}

/// Counts of what was drawn.
#[derive(Debug, Default)]
pub struct Drawn {
    /// Ticks (a plan: output samples) drawn.
    pub frames: u64,
    /// Messages read (a run).
    pub messages: u64,
    /// Where the file is damaged, if it is (everything before was drawn).
    pub damage: Option<String>,
}

/// The scene of a run's MCAP file: the scenario it carries.
pub fn run_scene(mcap: &Path) -> Result<(Scene, RunReader)> {
    let mut reader = RunReader::open(mcap)?;
    match reader.next_item()? {
        Some(Item::Scenario(sc)) => Ok((Scene::new(&sc), reader)),
        _ => bail!("{}: no scenario at its start", mcap.display()),
    }
}

/// Draws every sample of a run's MCAP file, in file order, with `progress` called every
/// thousand messages.
pub fn draw_run(
    reader: &mut RunReader,
    d: &mut Drawer,
    until: Option<f64>,
    progress: &mut dyn FnMut(&Drawn),
) -> Result<Drawn> {
    let timing: Vec<String> = PIPELINE.iter().map(|p| services::timing(p)).collect();
    let mut drawn = Drawn::default();
    while let Some(item) = reader.next_item()? {
        let (topic, data) = match item {
            Item::Message { topic, data, .. } => (topic, data),
            Item::Damage(why, at) => {
                drawn.damage = Some(format!("{why} (at byte {at})"));
                break;
            }
            Item::Scenario(_) => continue,
        };
        drawn.messages += 1;
        if drawn.messages.is_multiple_of(1000) {
            progress(&drawn);
        }
        // Ok(false): past `until`.
        let r = (|| -> Result<bool> {
            use serde_json::from_slice as de;
            match topic.as_str() {
                services::TRUTH => {
                    let m = de::<Truth>(&data)?;
                    if until.is_some_and(|u| m.t_s > u) {
                        return Ok(false);
                    }
                    d.truth_msg(&m)?;
                    drawn.frames += 1;
                }
                services::PLANT_TICK => d.plant_tick(&de::<PlantTick>(&data)?)?,
                services::STATE => d.estimate(&de::<Estimate>(&data)?)?,
                services::BULBS => d.bulbs(&de::<Bulbs>(&data)?)?,
                services::SUPERVISOR => d.status(&de::<SupervisorStatus>(&data)?)?,
                services::STEP_LOG => d.step_log(&de::<StepLog>(&data)?)?,
                t => {
                    if let Some(p) = timing.iter().position(|s| s == t) {
                        d.timing(PIPELINE[p], &de::<TickRecord>(&data)?)?;
                    }
                }
            }
            Ok(true)
        })();
        match r {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => bail!("{topic}: message {}: {e:#}", drawn.messages),
        }
    }
    Ok(drawn)
}

/// The scenario of a plan's folder: its `scenario.toml` (which `float plan` writes), or
/// the file given.
pub fn plan_scene(dir: &Path, scenario: Option<&Path>) -> Result<Scene> {
    let file = scenario
        .map(Path::to_path_buf)
        .unwrap_or_else(|| dir.join("scenario.toml"));
    if !file.is_file() {
        bail!(
            "{}: no scenario.toml (a plan record of an older float plan): give the scenario \
             it was planned from with --scenario FILE",
            dir.display()
        );
    }
    let sc = Scenario::from_file(&file).with_context(|| format!("{}", file.display()))?;
    Ok(Scene::new(&sc))
}

/// Draws a plan's folder: every output time of `bodies.csv` (streamed) as a frame, its
/// tick the sample's index, with the systems, the nozzles and the step events of the
/// same times.
pub fn draw_plan(
    dir: &Path,
    d: &mut Drawer,
    until: Option<f64>,
    progress: &mut dyn FnMut(&Drawn),
) -> Result<Drawn> {
    let until = until.unwrap_or(f64::INFINITY);
    let mut systems: Vec<(f64, [[f64; 8]; 3])> = Vec::new();
    SYSTEMS_TABLE.for_each(dir, |r: BodyRow, _| {
        let k = match r.name.as_str() {
            "RS" => 0,
            "MS" => 1,
            "AS" => 2,
            _ => return Ok(()),
        };
        if systems.last().is_none_or(|s| s.0 != r.t) {
            systems.push((r.t, [[0.0; 8]; 3]));
        }
        systems.last_mut().expect("pushed").1[k] = r.values();
        Ok(())
    })?;
    let mut nozzles: Vec<(f64, [f64; 8])> = Vec::new();
    if dir.join(NOZZLES.file).is_file() {
        NOZZLES.for_each(dir, |r, _| {
            nozzles.push((r.t, r.n));
            Ok(())
        })?;
    }
    let names = d.body_names().to_vec();
    let mut times: Vec<f64> = Vec::new();
    let mut drawn = Drawn::default();
    let mut group: Vec<BodyRow> = Vec::new();
    let flush = |group: &mut Vec<BodyRow>, d: &mut Drawer, times: &mut Vec<f64>| -> Result<()> {
        let Some(first) = group.first() else {
            return Ok(());
        };
        let t = first.t;
        let tick = times.len() as u64;
        times.push(t);
        let mut bodies = vec![[0.0; 8]; names.len()];
        for r in group.iter() {
            if let Some(i) = names.iter().position(|n| *n == r.name) {
                bodies[i] = r.values();
            }
        }
        let sys = systems
            .iter()
            .rev()
            .find(|s| s.0 <= t)
            .map(|s| s.1)
            .unwrap_or([[0.0; 8]; 3]);
        d.truth(tick, t, &bodies, &sys)?;
        // The nozzles' thrust at this time: the last row at or before it.
        let i = nozzles.partition_point(|n| n.0 <= t);
        if i > 0 {
            let duty = d.ideal_duty(&nozzles[i - 1].1);
            d.nozzles(tick, t, &nozzles[i - 1].1, duty)?;
        }
        group.clear();
        Ok(())
    };
    float_shared::records::BODIES.for_each(dir, |r, _| {
        if r.t > until {
            return Ok(());
        }
        if group.first().is_some_and(|g| g.t != r.t) {
            flush(&mut group, d, &mut times).map_err(|e| {
                float_shared::records::TableError::Row {
                    path: dir.join("bodies.csv"),
                    line: 0,
                    msg: format!("{e:#}"),
                }
            })?;
            drawn.frames += 1;
            if drawn.frames.is_multiple_of(1000) {
                progress(&drawn);
            }
        }
        group.push(r);
        Ok(())
    })?;
    if !group.is_empty() {
        flush(&mut group, d, &mut times)?;
        drawn.frames += 1;
    }
    if dir.join(EVENTS.file).is_file() {
        EVENTS.for_each(dir, |r, _| {
            if r.t > until {
                return Ok(());
            }
            let tick = times.partition_point(|t| *t < r.t - 1e-12) as u64;
            d.step_event(tick, r.t, r.step, &r.primitive, &r.event)
                .map_err(|e| float_shared::records::TableError::Row {
                    path: dir.join(EVENTS.file),
                    line: 0,
                    msg: format!("{e:#}"),
                })
        })?;
    }
    Ok(drawn)
}
