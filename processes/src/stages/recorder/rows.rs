//! The rows of the run's CSV files from the samples, in the schemas of
//! [`float_shared::records`] (the same as `float plan`'s where the file is the same).

use float_shared::model::Model;
use float_shared::records::{
    ActuationRow, BodyRow, EstimateRow, EventRow, NozzleRow, PlantEventRow, SystemEstimate,
    ThrustRow,
};
use float_shared::wire::{
    Estimate, PlantEventCode, PlantEventMsg, PlantTick, StepLog, Truth, UnknownCode, NO_INDEX,
};

/// The names of `systems.csv`'s rows.
pub const SYSTEM_NAMES: [&str; 3] = ["RS", "MS", "AS"];

/// The rows of `bodies.csv` of a truth sample (`names`: the bodies' names).
pub fn bodies<'a>(t: &'a Truth, names: &'a [String]) -> impl Iterator<Item = BodyRow> + 'a {
    names
        .iter()
        .zip(t.bodies.iter())
        .take(t.n as usize)
        .map(|(name, b)| BodyRow::from_values(t.t_s, name, b))
}

/// The rows of `systems.csv` of a truth sample.
pub fn systems(t: &Truth) -> impl Iterator<Item = BodyRow> + '_ {
    SYSTEM_NAMES
        .iter()
        .zip(t.systems.iter())
        .map(|(name, b)| BodyRow::from_values(t.t_s, name, b))
}

/// The row of `thrust.csv` of a tick: each thruster's mean force at its position at the
/// tick's start.
pub fn thrust(p: &PlantTick) -> ThrustRow {
    let ([f1, f2], [p1, p2]) = (p.thrust, p.point);
    ThrustRow {
        t: p.t_s,
        f1x: f1[0],
        f1y: f1[1],
        f2x: f2[0],
        f2y: f2[1],
        t1x: p1[0],
        t1y: p1[1],
        t2x: p2[0],
        t2y: p2[1],
    }
}

/// The row of `nozzles.csv` of a tick.
pub fn nozzles(p: &PlantTick) -> NozzleRow {
    NozzleRow {
        t: p.t_s,
        n: p.nozzle_n,
    }
}

/// The row of `actuation.csv` of a tick.
pub fn actuation(p: &PlantTick) -> ActuationRow {
    ActuationRow {
        tick: p.stamp.tick,
        t: p.t_s,
        cmd_tick: p.valves.stamp.tick,
        fresh: p.fresh,
        safe: p.valves.safe,
        valves_open_s: p.valves_open_s,
        joints_held: p.joints_held,
    }
}

/// The row of `estimates.csv` of an estimate.
pub fn estimate(e: &Estimate) -> EstimateRow {
    let sys = |i: usize| {
        let [x, y, th] = e.x[i];
        let [vx, vy, w] = e.xd[i];
        SystemEstimate {
            state: [x, y, th, vx, vy, w],
            sigma: [0, 1, 2].map(|k| e.var[i][k].sqrt()),
        }
    };
    EstimateRow {
        t: e.stamp.tick_ns as f64 * 1e-9,
        tick: e.stamp.tick,
        valid: e.valid,
        systems: [sys(0), sys(1), sys(2)],
        bulbs_lost: e.bulbs_lost,
        outliers: e.outliers,
    }
}

/// The row of `events.csv` of a step-log line.
pub fn event(l: &StepLog) -> Result<EventRow, UnknownCode> {
    Ok(EventRow {
        t: l.t_s,
        step: l.step as usize,
        primitive: l.primitive_name()?.to_string(),
        event: float_shared::wire::msg(&l.event),
        node: (l.node != 0).then_some(l.node),
        rates: l.rates,
    })
}

/// The row of `plant_events.csv` of a plant event (workpieces by name).
pub fn plant_event(e: &PlantEventMsg, model: &Model) -> Result<PlantEventRow, UnknownCode> {
    let code = e.code()?;
    let part = |i: u32| {
        (i != NO_INDEX).then(|| {
            model
                .workpieces
                .get(i as usize)
                .map_or_else(|| format!("#{i}"), |w| w.name.clone())
        })
    };
    let energy = |v: f64| (e.has_energy != 0).then_some(v);
    let capture = code == PlantEventCode::Capture;
    Ok(PlantEventRow {
        t: e.t_s,
        tick: e.stamp.tick,
        event: code.name().into(),
        arm: if e.arm == 0 { "A" } else { "B" }.into(),
        table: match e.table {
            0 => Some("MS".into()),
            1 => Some("AS".into()),
            _ => None,
        },
        part: part(e.part),
        slot: (e.slot != NO_INDEX).then_some(e.slot),
        to: part(e.to),
        offset_m: capture.then_some(e.offset_m),
        offset_rad: capture.then_some(e.offset_rad),
        ke_before_j: energy(e.ke_before),
        ke_after_j: energy(e.ke_after),
    })
}
