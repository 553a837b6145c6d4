//! The scenario's budgets: simulated time, integration steps and the size of the record.

use super::values::sig;
use crate::kinematics::NB;
use crate::scenario::limits::*;
use crate::scenario::text::{bytes, num, Problems};
use crate::scenario::ScenarioFile;

/// The scenario's simulated time, integration steps and record against their bounds.
pub(super) fn budgets(raw: &ScenarioFile, total: f64, integrated: f64, out: &mut Problems) {
    // A relative 1e-9 lets sums of decimal durations meet a bound exactly.
    if total > MAX_SIMULATED_TIME * (1.0 + 1e-9) {
        out.push(format!(
            "step: the steps last {} s, more than the {} s of simulated time a scenario may take (an air-bearing unit's gas lasts less)",
            sig(total),
            num(MAX_SIMULATED_TIME)
        ));
    }
    let h = raw.settings.integration_step;
    if h.is_finite()
        && h >= INTEGRATION_STEP[0]
        && integrated / h > MAX_INTEGRATION_STEPS * (1.0 + 1e-9)
    {
        out.push(format!(
            "settings.integration_step: the self motions and propulsions last {} s, {} steps of {} s, more than the {} integration steps a scenario may take; raise integration_step or shorten the steps",
            sig(integrated),
            sig(integrated / h),
            num(h),
            num(MAX_INTEGRATION_STEPS)
        ));
    }
    let dt = raw.settings.output_step;
    if dt.is_finite() && dt >= OUTPUT_STEP[0] && total <= MAX_SIMULATED_TIME * (1.0 + 1e-9) {
        if let Err(e) = check_record(raw.workpieces.len(), raw.steps.len(), total, dt) {
            out.push(format!("settings.output_step: {e}"));
        }
    }
}

/// The estimated size of `float plan`'s record (bytes) for `workpieces` parts, `steps`
/// steps, `t_end` seconds at output step `dt`: per output instant one row per body
/// (the robot's, the two tables, the parts), per system, and for the thrust and the
/// nozzles; one instant per output step and per segment start.
pub fn record_bytes(workpieces: usize, steps: usize, t_end: f64, dt: f64) -> f64 {
    let instants = t_end / dt + 3.0 * steps as f64 + 1.0;
    let rows = (NB + 2 + workpieces + 3 + 2) as f64;
    instants * rows * RECORD_ROW_BYTES
}

/// Whether a record of `t_end` seconds at output step `dt` fits [`MAX_RECORD_BYTES`].
pub fn check_record(workpieces: usize, steps: usize, t_end: f64, dt: f64) -> Result<(), String> {
    let b = record_bytes(workpieces, steps, t_end, dt);
    if b > MAX_RECORD_BYTES {
        return Err(format!(
            "a record of {} s at {} s for {} bodies would take about {}, more than the {} a record may; raise the output step",
            sig(t_end),
            num(dt),
            NB + 2 + workpieces,
            bytes(b),
            bytes(MAX_RECORD_BYTES)
        ));
    }
    Ok(())
}
